"""Forward kinematics of a serial chain of revolute joints (paper eq. 1–2, Table 1).

An :class:`Arm` is a chain ``world → base → link_1 → … → link_n → tool``. Joint ``i`` sits at the
fixed transform ``T_parent_joint[i]`` in the frame of link ``i-1`` and rotates link ``i`` about the unit
``axis[i]`` (expressed in that joint frame)::

    T_world_link[i] = T_world_link[i-1] @ T_parent_joint[i] @ Rot(axis[i], q[i])

so the body frame of link ``i`` has joint ``i``'s axis through its origin. D-H tables are one way to
build such a chain (:func:`from_dh`); URDF is another (:func:`jaxplan.arms.from_urdf`).

Collision geometry is a set of spheres fixed to links (``sphere_link`` = 0 for the base, ``i`` for
link ``i``), the representation pyroki, VAMP and cuRobo use for arms: cheap, exact to export to MJCF
and easy to bound.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import as_float_array, check_joint_angles
from .errors import ConfigError, RobotModelError

Array = jax.Array


_META = ("name", "joint_names", "link_names", "self_blocks", "collision_kernel")


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        "T_world_base",
        "T_parent_joint",
        "axis",
        "lower",
        "upper",
        "velocity_limit",
        "acceleration_limit",
        "T_link_tool",
        "sphere_center",
        "sphere_radius",
        "sphere_link",
        "self_pair",
    ],
    meta_fields=list(_META),
)
@dataclasses.dataclass(frozen=True)
class Arm:
    """A serial chain of ``n`` revolute joints with sphere collision geometry.

    Attributes:
      T_world_base: [4, 4] pose of the base link in the world.
      T_parent_joint: [n, 4, 4] fixed transform of joint ``i`` in the frame of link ``i-1``.
      axis: [n, 3] unit rotation axis of joint ``i`` in its joint frame.
      lower, upper: [n] joint limits, rad.
      velocity_limit: [n] rad/s; acceleration_limit: [n] rad/s² (used by time scaling).
      T_link_tool: [4, 4] tool (picking point) frame in the frame of link ``n``.
      sphere_center: [S, 3] sphere centres in the frame of their link, m.
      sphere_radius: [S] sphere radii, m.
      sphere_link: [S] int32, link index of each sphere (0 = base, ``i`` = link ``i``).
      self_pair: [P, 2] int32, sphere index pairs checked for self-collision.
      name: robot name; joint_names: n names; link_names: n + 1 names (base first).
      self_blocks: static rectangles ``(r0, r1, c0, c1)`` of the S × S sphere table holding every pair
        of ``self_pair`` (:func:`jaxplan.geometry.self_contact` tests them instead of all S² entries).
        None derives them (:func:`self_pair_blocks`) from concrete pairs; given ones are checked to
        hold every pair. An arm rebuilt from traced pairs keeps None: the whole table.
      collision_kernel: None, or the arm's numbers baked into :mod:`jaxplan.fused`'s one-kernel
        collision test (:func:`jaxplan.fused.with_kernel`); then :func:`jaxplan.geometry.is_free`
        runs that kernel, also where the arm is traced (inside the planner's programs). ``replace``
        of any array field drops it.
    """

    T_world_base: Array
    T_parent_joint: Array
    axis: Array
    lower: Array
    upper: Array
    velocity_limit: Array
    acceleration_limit: Array
    T_link_tool: Array
    sphere_center: Array
    sphere_radius: Array
    sphere_link: Array
    self_pair: Array
    name: str = "arm"
    joint_names: tuple[str, ...] = ()
    link_names: tuple[str, ...] = ()
    self_blocks: tuple[tuple[int, int, int, int], ...] | None = None
    collision_kernel: ArmKernel | None = None  # noqa: F821 - jaxplan.fused.ArmKernel (fused imports this module)

    def __post_init__(self):
        if self.self_blocks is not None:  # static metadata: a hashable tuple of 4-int tuples
            try:
                blocks = tuple(tuple(int(v) for v in b) for b in self.self_blocks)
            except (TypeError, ValueError):
                blocks = None
            if blocks is None or any(len(b) != 4 or b[0] < 0 or b[2] < 0 for b in blocks):
                raise RobotModelError(f"self_blocks must be rectangles (r0, r1, c0, c1) of sphere indices >= 0, got {self.self_blocks!r}")
            object.__setattr__(self, "self_blocks", blocks)
        pairs = self.self_pair  # a leaf: JAX also rebuilds arms from tracers and placeholders, not checked
        if not isinstance(pairs, (np.ndarray, jax.Array)) or isinstance(pairs, jax.core.Tracer) or pairs.ndim != 2:
            return
        pairs = np.asarray(pairs)
        if self.self_blocks is None:
            object.__setattr__(self, "self_blocks", self_pair_blocks(pairs))
            return
        lo, hi = pairs.min(1), pairs.max(1)
        table = np.zeros((int(hi.max(initial=0)) + 1,) * 2, bool)
        for r0, r1, c0, c1 in self.self_blocks:
            table[r0:r1, c0:c1] = True
        out = ~table[lo, hi]
        if out.any():
            k = int(np.argmax(out))
            raise RobotModelError(f"self_blocks {self.self_blocks} leave out the self pair ({lo[k]}, {hi[k]}); every pair "
                                  "(min(i, j), max(i, j)) must lie in a rectangle (r0, r1, c0, c1), or pass None to derive them")

    @property
    def n_joints(self) -> int:
        """Number of revolute joints ``n``."""
        return self.axis.shape[-2]

    @property
    def n_spheres(self) -> int:
        """Number of collision spheres ``S``."""
        return self.sphere_radius.shape[-1]

    def replace(self, **kw) -> Arm:
        """Returns a copy with fields replaced (new ``self_pair`` get their own ``self_blocks`` unless given;
        new arrays drop the ``collision_kernel`` baked from the old ones unless one is given)."""
        if "self_pair" in kw:
            kw.setdefault("self_blocks", None)
        if set(kw) & {f.name for f in dataclasses.fields(self)} - set(_META):
            kw.setdefault("collision_kernel", None)
        return dataclasses.replace(self, **kw)


# ---------------------------------------------------------------------------------------------
# Small SE(3) helpers (numpy for building, jax for the traced path).


def rot_x(a: float) -> np.ndarray:
    """[4, 4] rotation about x by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_z(a: float) -> np.ndarray:
    """[4, 4] rotation about z by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def translation(x: float, y: float, z: float) -> np.ndarray:
    """[4, 4] pure translation, m."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """[3, 3] rotation of URDF roll-pitch-yaw (fixed-axis X, then Y, then Z): ``Rz(y) Ry(p) Rx(r)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _mm(a: Array, b: Array) -> Array:
    """``a @ b`` for small matrices [..., i, k] × [..., k, j] as broadcast products and a sum.

    XLA:CPU runs a batched dot of 3×3/4×4 matrices as many tiny GEMMs: FK of 8192 configurations of
    the orchard UR5 took 81 ms that way and takes 3.1 ms in this form (2-core CPU, jaxlib 0.10).
    """
    nd = max(a.ndim, b.ndim)
    a, b = (x.reshape((1,) * (nd - x.ndim) + x.shape) for x in (a, b))
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def joint_rodrigues(arm: Arm, dtype=jnp.float32) -> tuple[Array, Array, Array]:
    """The joints' fixed transforms folded into Rodrigues' formula: ``P, P·K, P·K²``, each [n, 4, 4].

    ``arm`` is anything with the :class:`Arm` fields ``axis`` and ``T_parent_joint``.

    With ``K`` the cross-product matrix of ``axis[i]`` (in the upper-left 3×3 of a 4×4 of zeros),
    ``T_parent_joint[i] @ Rot(axis[i], q) = P + sin q · (P K) + (1 − cos q) · (P K²)``: one joint's
    motion is an elementwise sum of three constants, so a chain step costs one matrix product
    instead of two, and no rotation matrix is built per configuration.
    """
    ax = arm.axis.astype(dtype)
    z = jnp.zeros_like(ax[:, 0])
    K = jnp.stack(
        [
            jnp.stack([z, -ax[:, 2], ax[:, 1], z], -1),
            jnp.stack([ax[:, 2], z, -ax[:, 0], z], -1),
            jnp.stack([-ax[:, 1], ax[:, 0], z, z], -1),
            jnp.stack([z, z, z, z], -1),
        ],
        -2,
    )  # [n, 4, 4]
    P = arm.T_parent_joint.astype(dtype)
    hi = jax.lax.Precision.HIGHEST  # float32 on GPUs, whose default for float32 products may be TF32
    PK = jnp.matmul(P, K, precision=hi)
    return P, PK, jnp.matmul(PK, K, precision=hi)


# ---------------------------------------------------------------------------------------------
# Forward kinematics.


def fk(arm: Arm, q: Array) -> Array:
    """Forward kinematics, eq. 1–2: poses of every frame of the chain.

    Args:
      arm: the arm.
      q: [..., n] joint angles, rad.

    Returns:
      [..., n + 2, 4, 4] ``T_world_frame`` for the frames ``base, link_1, …, link_n, tool``.

    Each step is ``T @ A_i(q_i)`` with ``A_i`` from :func:`joint_rodrigues` (one 4×4 product a joint,
    not two): on a 2-core CPU, 4,096 configurations of the 40-sphere UR5 took 2.3–2.6 → 1.5–1.7 ms and
    ``jax.grad`` of the potential (eq. 12) through them 104–117 → 71–74 ms.

    Example:
      >>> T = jp.fk(jp.arms.ur5(), jnp.zeros(6))   # [8, 4, 4]; T[-1] is the tool
    """
    q = jnp.asarray(q)
    n = arm.n_joints
    check_joint_angles(q, n)
    dtype = jnp.result_type(q.dtype, arm.T_parent_joint.dtype)
    q = q.astype(dtype)
    P, PK, PK2 = (M.reshape((1,) * (q.ndim - 1) + M.shape) for M in joint_rodrigues(arm, dtype))
    A = P + jnp.sin(q)[..., None, None] * PK + (1.0 - jnp.cos(q))[..., None, None] * PK2  # [..., n, 4, 4]
    T = jnp.broadcast_to(arm.T_world_base.astype(dtype), q.shape[:-1] + (4, 4))
    frames = [T]
    for i in range(n):
        T = _mm(T, A[..., i, :, :])
        frames.append(T)
    frames.append(_mm(T, arm.T_link_tool.astype(dtype)))
    out = jnp.stack(frames, axis=-3)
    assert out.shape == q.shape[:-1] + (n + 2, 4, 4)
    return out


def joint_positions(arm: Arm, q: Array) -> Array:
    """Positions ``C_i`` of the joints (the origins of link frames 1…n), eq. 6's control points.

    Args:
      q: [..., n] rad.

    Returns:
      [..., n, 3] world positions, m.
    """
    return fk(arm, q)[..., 1:-1, :3, 3]


def point_gradients(arm: Arm, frames: Array, points: Array, links: Array, w: Array) -> Array:
    """Gradients in q of ``w_m · p_m`` for points ``p_m`` fixed to links, from the joint axes (no autodiff).

    Revolute joint j (world axis ``ω_j``, origin ``o_j``) moves a point p of link l ≥ j at
    ``∂p/∂q_j = ω_j × (p − o_j)``, the columns of the positional geometric Jacobian ``J_p``, so
    ``∂(w·p)/∂q_j = w · (ω_j × (p − o_j))`` for j ≤ l and 0 for the joints after l: the rows ``wᵀ J_p``.
    The same values as differentiating :func:`fk`, from a few products of the frames instead.

    Args:
      frames: [..., n + 2, 4, 4] ``fk(arm, q)``.
      points: [..., m, 3] world positions, m. links: [m] int, each point's link (0 = base … n).
      w: [..., m, 3] directions.

    Returns:
      [..., m, n].
    """
    n = arm.n_joints
    lead = (1,) * (frames.ndim - 3)
    R, origin = frames[..., 1 : n + 1, :3, :3], frames[..., 1 : n + 1, :3, 3]  # link j's frame: joint j's axis through its origin
    omega = jnp.sum(R * arm.axis.astype(R.dtype).reshape(lead + (n, 1, 3)), -1)  # [..., n, 3] world axes
    r = points[..., :, None, :] - origin[..., None, :, :]  # [..., m, n, 3]
    g = jnp.sum(omega[..., None, :, :] * jnp.cross(r, w[..., :, None, :]), -1)  # ω·(r × w) = w·(ω × r)
    moves = jnp.arange(1, n + 1)[None, :] <= jnp.asarray(links)[:, None]  # [m, n]
    return jnp.where(moves.reshape(lead + moves.shape), g, 0.0)


def tool_pose(arm: Arm, q: Array) -> Array:
    """[..., 4, 4] ``T_world_tool`` (the picking point)."""
    return fk(arm, q)[..., -1, :, :]


def reach_sphere(arm: Arm) -> tuple[np.ndarray, float]:
    """A sphere the tool point never leaves (host): ``(centre [3] m, radius m)``.

    The centre is joint 1's origin (on its axis, so it never moves); the radius is the sum of the
    fixed offsets from there to the tool (triangle inequality). A target outside it is unreachable
    in any configuration, which is cheap to say before running IK.
    """
    center = np.asarray(fk(arm, jnp.zeros(arm.n_joints)))[1, :3, 3]
    radius = float(np.linalg.norm(np.asarray(arm.T_parent_joint)[1:, :3, 3], axis=-1).sum() + np.linalg.norm(np.asarray(arm.T_link_tool)[:3, 3]))
    return center, radius


def sphere_centers(arm: Arm, q: Array, frames: Array | None = None) -> Array:
    """World positions of the collision spheres.

    Args:
      q: [..., n] rad.
      frames: optional precomputed ``fk(arm, q)``.

    Returns:
      [..., S, 3] m.

    One matrix product places every sphere at once: ``c[..., r, s] = Σ_(l, j) T_l[r, j] · W[(l, j), s]``
    with ``W`` the spheres' homogeneous local centres ``(c_s, 1)`` in the rows of their own link (zeros
    elsewhere). It replaces a gather of each sphere's 4×4 frame, which XLA fused into every consumer
    of the centres: :func:`jaxplan.geometry.is_free` of the 40-sphere UR5 against 20 spheres, 4,096
    configurations, 12.6 → 3.7 ms on a 2-core CPU together with that function's own changes (the
    optimisation log in BENCHMARKS.md). ``HIGHEST`` precision keeps the product in float32 on GPUs
    (whose default for float32 products may be TF32).
    """
    if frames is None:
        frames = fk(arm, q)
    L, S = frames.shape[-3], arm.sphere_center.shape[0]
    dtype = frames.dtype
    local = jnp.concatenate([arm.sphere_center.astype(dtype), jnp.ones((S, 1), dtype)], axis=-1)  # [S, 4]
    on_link = (arm.sphere_link[None, :] == jnp.arange(L)[:, None]).astype(dtype)  # [L, S]
    W = (on_link[:, None, :] * local.T[None, :, :]).reshape(L * 4, S)  # [(l, j), S]
    T = jnp.swapaxes(frames[..., :3, :], -3, -2).reshape(frames.shape[:-3] + (3, L * 4))  # [..., r, (l, j)]
    return jnp.swapaxes(jnp.matmul(T, W, precision=jax.lax.Precision.HIGHEST), -1, -2)


# ---------------------------------------------------------------------------------------------
# Builders.


def segment_spheres(p0: np.ndarray, p1: np.ndarray, radius: float) -> np.ndarray:
    """Centres of spheres of ``radius`` along the segment p0→p1, spaced at most ``radius`` apart.

    Consecutive spheres then overlap by at least half a radius, so the chain covers a capsule of
    radius ``radius·√3/2`` around the segment.
    """
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    L = float(np.linalg.norm(p1 - p0))
    k = max(1, int(np.ceil(L / radius)))
    t = np.linspace(0.0, 1.0, k + 1)
    return p0[None] + t[:, None] * (p1 - p0)[None]


def default_self_pairs(
    sphere_link: np.ndarray,
    n_links: int,
    allowed_links: Sequence[tuple[int, int]] = (),
    *,
    centers_at_home: np.ndarray | None = None,
    radii: np.ndarray | None = None,
    touch_tol: float = 0.01,
) -> np.ndarray:
    """Sphere pairs to check for self-collision.

    A pair of spheres is checked when their links are not adjacent in the chain (|i − j| > 1), the
    link pair is not in ``allowed_links`` (the SRDF's ``disable_collisions``), and — when home-pose
    centres are given — the two links do not already touch at the home pose (MoveIt's
    "default collision" rule: such links are built to touch). Links closer than ``touch_tol`` (m)
    at home count as touching: compact wrists (the UR5's links 4 and 6) sit a few millimetres apart
    in every pose, and checking them would only ever eat the clearance margin.

    Returns:
      [P, 2] int32 sphere index pairs.
    """
    sphere_link = np.asarray(sphere_link)
    allowed = {(min(a, b), max(a, b)) for a, b in allowed_links}
    if centers_at_home is not None:
        for a in range(n_links):
            for b in range(a + 2, n_links):
                ia, ib = np.where(sphere_link == a)[0], np.where(sphere_link == b)[0]
                if len(ia) == 0 or len(ib) == 0:
                    continue
                d = np.linalg.norm(centers_at_home[ia, None] - centers_at_home[None, ib], axis=-1)
                if np.any(d - radii[ia, None] - radii[None, ib] < touch_tol):
                    allowed.add((a, b))
    pairs = [
        (i, j)
        for i in range(len(sphere_link))
        for j in range(i + 1, len(sphere_link))
        if abs(int(sphere_link[i]) - int(sphere_link[j])) > 1
        and (min(sphere_link[i], sphere_link[j]), max(sphere_link[i], sphere_link[j])) not in allowed
    ]
    return np.asarray(pairs, dtype=np.int32).reshape(-1, 2)


#: Entries of the sphere table a merged rectangle of :func:`self_pair_blocks` may test beyond its
#: two parts (one rectangle less is one slice and product less in the check). On the 40-sphere
#: MotionBenchMaker UR5 (383 pairs) 0 gives 5 rectangles of 383 entries, 16 gives 3 of 458, a large
#: slack one of 722, against the whole table's 1,600: ``is_free`` against 20 spheres on the 2-core
#: CPU, 4,096 / 16,384 / 65,536 configurations, 2.51 / 11.7 / 83.5 ms with the 3 rectangles against
#: 3.06 / 28.4 / 116.4 ms for the whole table (median of 9 alternated calls; 1 or 5 rectangles
#: within 10 % of 3).
SELF_BLOCK_SLACK = 16


def self_pair_blocks(self_pair: np.ndarray, slack: int = SELF_BLOCK_SLACK) -> tuple[tuple[int, int, int, int], ...]:
    """Rectangles ``(r0, r1, c0, c1)`` of the S × S sphere table (rows ``r0:r1``, columns ``c0:c1``)
    holding every pair ``(min(i, j), max(i, j))`` of ``self_pair`` [P, 2].

    Each row i spans the columns of its partners ``j > i``; consecutive rows merge while the merged
    rectangle tests at most ``slack`` entries more than the two apart. Spheres listed link by link and
    pairs between non-adjacent links give a few tall rectangles over the upper triangle's far corner.
    """
    pairs = np.asarray(self_pair, np.int64).reshape(-1, 2)
    lo, hi = pairs.min(1), pairs.max(1)
    blocks: list[tuple[int, int, int, int]] = []
    for r in np.unique(lo):
        c0, c1 = int(hi[lo == r].min()), int(hi[lo == r].max()) + 1
        if blocks:
            a, b, d0, d1 = blocks[-1]
            merged = (a, int(r) + 1, min(d0, c0), max(d1, c1))
            if (merged[1] - a) * (merged[3] - merged[2]) <= (b - a) * (d1 - d0) + (c1 - c0) + slack:
                blocks[-1] = merged
                continue
        blocks.append((int(r), int(r) + 1, c0, c1))
    return tuple(blocks)


def make_arm(
    *,
    T_parent_joint: np.ndarray,
    axis: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    sphere_center: np.ndarray,
    sphere_radius: np.ndarray,
    sphere_link: np.ndarray,
    T_world_base: np.ndarray | None = None,
    T_link_tool: np.ndarray | None = None,
    velocity_limit: np.ndarray | None = None,
    acceleration_limit: np.ndarray | None = None,
    allowed_links: Sequence[tuple[int, int]] = (),
    self_pair: np.ndarray | None = None,
    name: str = "arm",
    joint_names: Sequence[str] | None = None,
    link_names: Sequence[str] | None = None,
) -> Arm:
    """Validates numpy inputs and builds an :class:`Arm` (float32 leaves; x64 callers may cast).

    When ``self_pair`` is None it is derived with :func:`default_self_pairs`, including the
    home-pose (q = 0 clipped to limits) default-collision rule.

    Raises:
      RobotModelError: shapes disagree, axes are not unit, limits are inverted, radii not > 0.
    """
    T_parent_joint = np.asarray(T_parent_joint, float)
    n = T_parent_joint.shape[0]
    if T_parent_joint.shape != (n, 4, 4) or n == 0:
        raise RobotModelError(f"T_parent_joint must be [n, 4, 4] with n >= 1, got {T_parent_joint.shape}")
    axis = np.asarray(axis, float).reshape(n, 3)
    norms = np.linalg.norm(axis, axis=-1)
    if np.any(norms < 1e-9):
        raise RobotModelError(f"joint axes must be non-zero, got {axis[norms < 1e-9][0]}")
    axis = axis / norms[:, None]
    lower = np.broadcast_to(np.asarray(lower, float), (n,)).copy()
    upper = np.broadcast_to(np.asarray(upper, float), (n,)).copy()
    if np.any(lower >= upper):
        i = int(np.argmax(lower >= upper))
        raise RobotModelError(f"joint {i}: lower limit {lower[i]} must be < upper limit {upper[i]}")
    sphere_center = np.asarray(sphere_center, float).reshape(-1, 3)
    sphere_radius = np.asarray(sphere_radius, float).reshape(-1)
    sphere_link = np.asarray(sphere_link, np.int32).reshape(-1)
    if not (len(sphere_center) == len(sphere_radius) == len(sphere_link)) or len(sphere_radius) == 0:
        raise RobotModelError(
            f"sphere_center {sphere_center.shape}, sphere_radius {sphere_radius.shape} and sphere_link "
            f"{sphere_link.shape} must have the same length >= 1"
        )
    if np.any(sphere_radius <= 0):
        raise RobotModelError(f"sphere radii must be > 0, got {sphere_radius[sphere_radius <= 0][0]}")
    if np.any((sphere_link < 0) | (sphere_link > n)):
        raise RobotModelError(f"sphere_link must be in [0, {n}], got {sphere_link.min()}..{sphere_link.max()}")
    T_world_base = np.eye(4) if T_world_base is None else np.asarray(T_world_base, float)
    T_link_tool = np.eye(4) if T_link_tool is None else np.asarray(T_link_tool, float)
    vel = np.full(n, np.pi) if velocity_limit is None else np.broadcast_to(velocity_limit, (n,)).astype(float)
    acc = np.full(n, 2 * np.pi) if acceleration_limit is None else np.broadcast_to(acceleration_limit, (n,)).astype(float)
    if np.any(vel <= 0) or np.any(acc <= 0):
        raise RobotModelError(f"velocity/acceleration limits must be > 0, got {vel}, {acc}")
    joint_names = tuple(joint_names) if joint_names is not None else tuple(f"joint_{i + 1}" for i in range(n))
    link_names = tuple(link_names) if link_names is not None else ("base",) + tuple(f"link_{i + 1}" for i in range(n))
    if len(joint_names) != n or len(link_names) != n + 1:
        raise RobotModelError(f"need {n} joint names and {n + 1} link names, got {len(joint_names)}, {len(link_names)}")

    def f32(x):
        return jnp.asarray(x, jnp.float32)

    arm = Arm(
        T_world_base=f32(T_world_base),
        T_parent_joint=f32(T_parent_joint),
        axis=f32(axis),
        lower=f32(lower),
        upper=f32(upper),
        velocity_limit=f32(vel),
        acceleration_limit=f32(acc),
        T_link_tool=f32(T_link_tool),
        sphere_center=f32(sphere_center),
        sphere_radius=f32(sphere_radius),
        sphere_link=jnp.asarray(sphere_link, jnp.int32),
        self_pair=jnp.zeros((0, 2), jnp.int32),
        name=name,
        joint_names=joint_names,
        link_names=link_names,
    )
    if self_pair is None:
        home = np.clip(np.zeros(n), lower, upper)
        c_home = np.asarray(sphere_centers(arm, jnp.asarray(home, jnp.float32)), float)
        self_pair = default_self_pairs(
            sphere_link, n + 1, allowed_links, centers_at_home=c_home, radii=sphere_radius
        )
    return arm.replace(self_pair=jnp.asarray(np.asarray(self_pair, np.int32).reshape(-1, 2)))


_CONVENTIONS = ("standard", "modified")


def dh_transforms(table: np.ndarray, convention: str) -> tuple[np.ndarray, np.ndarray]:
    """Chain transforms of a D-H table.

    Args:
      table: [n, 4] rows ``(a, alpha, d, theta_offset)`` in m and rad. For ``"standard"`` a row i holds
        ``a_i, α_i, d_i, θ_i``; for ``"modified"`` (Craig; the paper's Table 1) it holds
        ``a_{i-1}, α_{i-1}, d_i, θ_i``.
      convention: ``"standard"`` (``T = Rz(θ) Tz(d) Tx(a) Rx(α)``) or ``"modified"``
        (``T = Rx(α) Tx(a) Rz(θ) Tz(d)``), eq. 1.

    Returns:
      ``(T_parent_joint [n, 4, 4], T_link_flange [4, 4])``: the standard form's last
      ``Tz(d_n) Tx(a_n) Rx(α_n)`` becomes the fixed flange offset of link n.
    """
    if convention not in _CONVENTIONS:
        raise ConfigError(f"convention must be one of {_CONVENTIONS}, got {convention!r}")
    table = as_float_array(table, "D-H table", (4,))
    if table.ndim != 2 or len(table) == 0:
        raise RobotModelError(f"D-H table must be [n, 4] with n >= 1, got {table.shape}")
    n = len(table)
    T = np.zeros((n, 4, 4))
    if convention == "modified":
        for i, (a, alpha, d, off) in enumerate(table):
            T[i] = rot_x(alpha) @ translation(a, 0, 0) @ rot_z(off) @ translation(0, 0, d)
        return T, np.eye(4)
    # Standard: link frame i := DH frame i-1 rotated by θ_i, so joint i's axis is its z axis.
    T[0] = rot_z(table[0, 3])
    for i in range(1, n):
        a, alpha, d, _ = table[i - 1]
        T[i] = translation(0, 0, d) @ translation(a, 0, 0) @ rot_x(alpha) @ rot_z(table[i, 3])
    a, alpha, d, _ = table[-1]
    return T, translation(0, 0, d) @ translation(a, 0, 0) @ rot_x(alpha)


def from_dh(
    table: np.ndarray,
    convention: str = "standard",
    *,
    lower: float | np.ndarray = -np.pi,
    upper: float | np.ndarray = np.pi,
    link_radius: float | Sequence[float] = 0.05,
    base_radius: float = 0.08,
    tool_offset: float = 0.0,
    tool_radius: float = 0.04,
    T_world_base: np.ndarray | None = None,
    name: str = "dh_arm",
    **kw,
) -> Arm:
    """Builds an :class:`Arm` from a D-H table (eq. 1–2).

    Collision geometry is generated: each link is covered by spheres of ``link_radius[i]`` along the
    two legs of its D-H offset (z by d, x by a for the standard form; x by a, then z for the
    modified one), the base by one sphere of ``base_radius``, and a tool of length ``tool_offset``
    along the flange z axis by spheres of ``tool_radius`` (attached to link n).

    Args:
      table: [n, 4] rows ``(a, alpha, d, theta_offset)``; see :func:`dh_transforms`.
      convention: ``"standard"`` or ``"modified"``.
      lower, upper: joint limits, rad (scalar or [n]).
      link_radius: sphere radius per link, m.
      tool_offset: distance from the flange to the picking point along flange z, m.

    Raises:
      ConfigError: unknown convention. RobotModelError: malformed table.
    """
    T_pj, T_flange = dh_transforms(table, convention)
    n = len(T_pj)
    radii = np.broadcast_to(np.asarray(link_radius, float), (n,))
    table = np.asarray(table, float)
    centers, rad, link = [np.zeros((1, 3))], [np.array([base_radius])], [np.array([0])]
    for i in range(n):
        # Offset from link i's origin to the next joint (or the flange for the last link).
        T_next = T_pj[i + 1] if i + 1 < n else T_flange
        p_end = T_next[:3, 3]
        if convention == "standard":
            p_mid = np.array([0.0, 0.0, table[i, 2]])
        else:
            p_mid = np.array([table[i + 1, 0], 0.0, 0.0]) if i + 1 < n else p_end
        pts = np.concatenate([segment_spheres(np.zeros(3), p_mid, radii[i]), segment_spheres(p_mid, p_end, radii[i])])
        pts = np.unique(np.round(pts, 9), axis=0)
        centers.append(pts)
        rad.append(np.full(len(pts), radii[i]))
        link.append(np.full(len(pts), i + 1))
    T_tool = T_flange @ translation(0, 0, tool_offset)
    if tool_offset > 0:
        pts = segment_spheres(T_flange[:3, 3], T_tool[:3, 3], tool_radius)[1:]
        centers.append(pts)
        rad.append(np.full(len(pts), tool_radius))
        link.append(np.full(len(pts), n))
    return make_arm(
        T_parent_joint=T_pj,
        axis=np.tile([0.0, 0.0, 1.0], (n, 1)),
        lower=lower,
        upper=upper,
        sphere_center=np.concatenate(centers),
        sphere_radius=np.concatenate(rad),
        sphere_link=np.concatenate(link),
        T_world_base=T_world_base,
        T_link_tool=T_tool,
        name=name,
        **kw,
    )
