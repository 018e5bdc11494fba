"""Signed distances between the arm's spheres and the scene's primitives; clearance and free tests.

Each ``point_<kind>`` kernel returns the signed distance from points to a primitive (negative
inside), broadcasting over leading axes; a sphere's distance is that minus its radius. All are
exact except the ellipsoid, where the exact distance has no closed form: :func:`point_ellipsoid`
returns a *lower bound* (``(s − 1)·a_min`` outside, ``(s − 1)·a_max`` inside, with ``s`` the
ellipsoid-normalised radius), so a configuration free in JAX is free in MuJoCo (DESIGN §2).

The kernels are differentiable everywhere the distance is (norms use a safe square root, so the
gradient at a zero vector is 0, not NaN).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import fused
from ._checks import check_clearance_margin
from .kinematics import Arm, fk, point_gradients, sphere_centers
from .scene import Scene

Array = jax.Array

# Distance reported for padded (masked-out) primitives and pairs, m: far beyond any d0.
FAR = 1.0e3


# Points travel through the kernels as their three coordinate arrays ``(x, y, z)`` (a structure of
# arrays): a batch of spheres against N obstacles then builds [..., S, N] intermediates, never
# [..., S, N, 3] ones whose minor axis of 3 wastes vector lanes and memory traffic (the 40-sphere UR5
# against 20 spheres: 2–2.7x faster on a 2-core CPU, 1.8x on an H100 at 2^16 configurations, same
# compile time; the optimisation log in BENCHMARKS.md).
Vec = tuple[Array, Array, Array]


def _xyz(p: Array) -> Vec:
    return p[..., 0], p[..., 1], p[..., 2]


def _sub(p: Vec, c: Array) -> Vec:
    """``p − c`` with ``c`` [..., 3] an array."""
    return p[0] - c[..., 0], p[1] - c[..., 1], p[2] - c[..., 2]


def _sqrt0(sq: Array) -> Array:
    """``sqrt`` with a zero (not NaN) gradient at 0."""
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _dot(v: Vec, c: Array) -> Array:
    """``v · c`` with ``c`` [..., 3] an array."""
    return v[0] * c[..., 0] + v[1] * c[..., 1] + v[2] * c[..., 2]


def _sq(v: Vec) -> Array:
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def _norm(v: Vec) -> Array:
    return _sqrt0(_sq(v))


def safe_norm(x: Array, axis: int = -1) -> Array:
    """Euclidean norm with a zero (not NaN) gradient at the origin."""
    return _sqrt0(jnp.sum(x * x, axis=axis))


# Each primitive's distance comes from one of two forms, which the yes/no contact tests
# (:func:`obstacle_contact`) compare without the square root of the first:
# round (sphere, capsule): ``sqrt(sq) − R``, with ``sq`` the squared distance to the core (a point, a segment);
# box-like (box, cylinder): ``sqrt(Σ max(d_k, 0)²) + min(max_k d_k, 0)`` of per-axis excesses ``d`` (> 0 outside).


def _round_within(sq: Array, t: Array) -> Array:
    """``sqrt(sq) <= t`` without the root."""
    return (t >= 0.0) & (sq <= t * t)


def _boxlike_within(d: tuple[Array, ...], t: Array) -> Array:
    """``_outside_inside(d) <= t`` without the root: outside (or ``t`` >= 0) the squared excess, inside the depth."""
    return jnp.where(t >= 0.0, sum(jnp.square(jnp.maximum(di, 0.0)) for di in d) <= t * t, functools.reduce(jnp.maximum, d) <= t)


def point_sphere(p: Array, center: Array, radius: Array) -> Array:
    """p [..., 3]; center [..., 3]; radius [...] -> [...] signed distance, m."""
    return _norm(_sub(_xyz(p), center)) - radius


def _capsule_local(l: Vec, half_length: Array, radius: Array) -> Array:
    """Capsule along local z from −half_length to +half_length."""
    return _norm((l[0], l[1], l[2] - jnp.clip(l[2], -half_length, half_length))) - radius


def _outside_inside(d: tuple[Array, ...]) -> Array:
    """Signed distance of a convex box-like shape from its per-axis excesses ``d`` (> 0 outside)."""
    out = _sqrt0(sum(jnp.square(jnp.maximum(di, 0.0)) for di in d))
    return out + jnp.minimum(functools.reduce(jnp.maximum, d), 0.0)


def _box_excess(l: Vec, half: Array) -> tuple[Array, ...]:
    return tuple(jnp.abs(l[k]) - half[..., k] for k in range(3))


def _cylinder_excess(l: Vec, radius: Array, half_length: Array) -> tuple[Array, ...]:
    return _sqrt0(l[0] * l[0] + l[1] * l[1]) - radius, jnp.abs(l[2]) - half_length


def _box_local(l: Vec, half: Array) -> Array:
    return _outside_inside(_box_excess(l, half))


def _cylinder_local(l: Vec, radius: Array, half_length: Array) -> Array:
    return _outside_inside(_cylinder_excess(l, radius, half_length))


def _ellipsoid_local(l: Vec, radii: Array) -> Array:
    s = _norm(tuple(l[k] / radii[..., k] for k in range(3)))
    return jnp.where(s >= 1.0, (s - 1.0) * jnp.min(radii, -1), (s - 1.0) * jnp.max(radii, -1))


def _segment_offset(p: Vec, a: Array, b: Array) -> Vec:
    """Offset of ``p`` from the nearest point of segment a–b."""
    ab = b - a
    pa = _sub(p, a)
    t = jnp.clip(_dot(pa, ab) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
    return tuple(pa[k] - t * ab[..., k] for k in range(3))


def _ellipsoid_within(l: Vec, radii: Array, t: Array) -> Array:
    """``_ellipsoid_local(l, radii) <= t`` without the root or divisions a point: with ``s = ‖l / radii‖``,
    ``(s − 1)·a_min <= t`` outside and ``(s − 1)·a_max <= t`` inside become ``s² <= u²`` with
    ``u = 1 + t / a_min`` (``t >= 0``) or ``1 + t / a_max`` (``t < 0``), ``u >= 0``; the inverse
    semi-axes are per slot."""
    inv = 1.0 / radii
    s2 = sum(jnp.square(l[k] * inv[..., k]) for k in range(3))
    u = 1.0 + t * jnp.where(t >= 0.0, jnp.max(inv, -1), jnp.min(inv, -1))
    return (u >= 0.0) & (s2 <= u * u)


def point_capsule(p: Array, a: Array, b: Array, radius: Array) -> Array:
    """Signed distance to the capsule of segment a–b and ``radius``. Shapes broadcast, [..., 3]."""
    return _norm(_segment_offset(_xyz(p), a, b)) - radius


def _to_local(p: Vec, center: Array, rot: Array) -> Vec:
    """World point(s) into a primitive's frame: ``Rᵀ (p − c)``, coordinate by coordinate."""
    d = _sub(p, center)
    return tuple(_dot(d, rot[..., :, k]) for k in range(3))


def point_box(p: Array, center: Array, rot: Array, half: Array) -> Array:
    """Signed distance to an oriented box (``rot`` [..., 3, 3] box→world, ``half`` [..., 3])."""
    return _box_local(_to_local(_xyz(p), center, rot), half)


def point_cylinder(p: Array, center: Array, rot: Array, radius: Array, half_length: Array) -> Array:
    """Signed distance to a solid cylinder with axis = local z, ``radius``, ``half_length``."""
    return _cylinder_local(_to_local(_xyz(p), center, rot), radius, half_length)


def point_ellipsoid(p: Array, center: Array, rot: Array, radii: Array) -> Array:
    """A lower bound of the signed distance to an ellipsoid with semi-axes ``radii`` [..., 3].

    With ``s = ‖Rᵀ(p − c) / radii‖``, the map to the unit sphere scales lengths by between
    ``1/a_max`` and ``1/a_min``, so ``(s − 1)·a_min ≤ d`` outside and ``(s − 1)·a_max ≤ d`` inside.
    Exact for spheres; conservative (never larger than the true distance) otherwise.
    """
    return _ellipsoid_local(_to_local(_xyz(p), center, rot), radii)


def point_ground(p: Array, ground_z: Array) -> Array:
    """Signed distance to the half-space ``z <= ground_z``."""
    return p[..., 2] - ground_z


def n_obstacle_slots(scene: Scene) -> int:
    """Number of columns of :func:`obstacle_distances`: every padded primitive slot, plus the ground."""
    return (
        scene.sphere_mask.shape[-1]
        + scene.capsule_mask.shape[-1]
        + scene.box_mask.shape[-1]
        + scene.cylinder_mask.shape[-1]
        + scene.ellipsoid_mask.shape[-1]
        + 1
    )


def obstacle_distances(scene: Scene, centers: Array, radii: Array) -> Array:
    """Signed distances from spheres to every obstacle slot of an unbatched scene.

    Args:
      scene: unbatched scene.
      centers: [..., S, 3] sphere centres, m.
      radii: [S] sphere radii, m.

    Returns:
      [..., S, K] with K = :func:`n_obstacle_slots`, columns ordered sphere, capsule, box,
      cylinder, ellipsoid slots, then the ground; masked slots read :data:`FAR`.
    """
    cols = _distance_columns(scene, centers)
    d = jnp.concatenate([jnp.where(m, dist, FAR) for dist, m in cols], axis=-1)
    return d - radii.reshape((1,) * (d.ndim - 2) + radii.shape + (1,))


def nearest_obstacle_distances(scene: Scene, centers: Array, radii: Array) -> Array:
    """[..., S] each sphere's distance to its nearest obstacle: ``min`` over :func:`obstacle_distances`' columns.

    Reduced kind by kind, so the [..., S, K] table is never built (on a 2-core CPU the table costs
    more memory traffic than the distances themselves).
    """
    cols = _distance_columns(scene, centers)
    d = functools.reduce(jnp.minimum, [jnp.min(jnp.where(m, dist, FAR), axis=-1) for dist, m in cols])
    return d - radii.reshape((1,) * (d.ndim - 1) + radii.shape)


def _lifted(scene: Scene, centers: Array) -> tuple[Array, Scene]:
    """The centres as [..., S, 1, 3] and the scene's fields as [1.., 1, N, ...], aligned (no implicit rank promotion)."""
    p = centers[..., :, None, :]
    lead = (1,) * (p.ndim - 2)
    return p, jax.tree.map(lambda x: x.reshape(lead + x.shape), scene)


def _distance_columns(scene: Scene, centers: Array) -> list[tuple[Array, Array]]:
    """Per primitive kind (and the ground): the point distances [..., S, N_kind] of the centres and the slot mask."""
    p, s = _lifted(scene, centers)
    kernels = [
        (s.sphere_mask, lambda: point_sphere(p, s.sphere_center, s.sphere_radius)),
        (s.capsule_mask, lambda: point_capsule(p, s.capsule_a, s.capsule_b, s.capsule_radius)),
        (s.box_mask, lambda: point_box(p, s.box_center, s.box_rot, s.box_half)),
        (s.cylinder_mask, lambda: point_cylinder(p, s.cylinder_center, s.cylinder_rot, s.cylinder_radius, s.cylinder_half_length)),
        (s.ellipsoid_mask, lambda: point_ellipsoid(p, s.ellipsoid_center, s.ellipsoid_rot, s.ellipsoid_radii)),
        (s.has_ground[..., None], lambda: point_ground(p, s.ground_z[..., None])),
    ]
    return [(f(), m) for m, f in kernels if m.shape[-1]]  # a kind without slots adds no code to the program


def _contact_columns(scene: Scene, centers: Array, t: Array) -> list[tuple[Array, Array]]:
    """Per primitive kind (and the ground): [..., S, N_kind] whether each centre's distance is ``<= t``
    ([..., S, 1]: the sphere's radius plus the margin), and the slot mask. The comparisons of
    :func:`_distance_columns`' distances without their square roots (but the cylinder's radial one)
    and without divisions a point: on the 2-core CPU, ``is_free`` of the 40-sphere UR5 at 4,096
    configurations 1.09–1.12x faster against 20 spheres and a table, 1.21–1.26x against the orchard's
    31 spheres, 15 capsules and 100 ellipsoids (the optimisation log)."""
    p, s = _lifted(scene, centers)
    P = _xyz(p)
    kernels = [
        (s.sphere_mask, lambda: _round_within(_sq(_sub(P, s.sphere_center)), s.sphere_radius + t)),
        (s.capsule_mask, lambda: _round_within(_sq(_segment_offset(P, s.capsule_a, s.capsule_b)), s.capsule_radius + t)),
        (s.box_mask, lambda: _boxlike_within(_box_excess(_to_local(P, s.box_center, s.box_rot), s.box_half), t)),
        (s.cylinder_mask, lambda: _boxlike_within(_cylinder_excess(_to_local(P, s.cylinder_center, s.cylinder_rot), s.cylinder_radius,
                                                                   s.cylinder_half_length), t)),
        (s.ellipsoid_mask, lambda: _ellipsoid_within(_to_local(P, s.ellipsoid_center, s.ellipsoid_rot), s.ellipsoid_radii, t)),
        (s.has_ground[..., None], lambda: point_ground(p, s.ground_z[..., None]) <= t),
    ]
    return [(f(), m) for m, f in kernels if m.shape[-1]]


def _pair_norms_rows(centers: Array, i: Array, j: Array) -> Array:
    """[..., P] ``|c_i − c_j|``, the pairs gathered as [..., P, 3] rows (the GPU's layout)."""
    return safe_norm(jnp.take(centers, i, axis=-2) - jnp.take(centers, j, axis=-2))


def _pair_norms_coords(centers: Array, i: Array, j: Array) -> Array:
    """[..., P] ``|c_i − c_j|``, gathered coordinate by coordinate as [..., P] (the CPU's layout)."""
    x, y, z = _xyz(centers)
    return _norm((jnp.take(x, i, -1) - jnp.take(x, j, -1), jnp.take(y, i, -1) - jnp.take(y, j, -1),
                  jnp.take(z, i, -1) - jnp.take(z, j, -1)))


def self_distances(arm: Arm, centers: Array) -> Array:
    """[..., P] signed distances of the arm's self-collision sphere pairs (``arm.self_pair``).

    The pair gathers take the layout each backend runs fastest (``lax.platform_dependent``; same
    values): per-coordinate [..., P] gathers on the CPU, [..., P, 3] rows elsewhere. On the 2-core CPU,
    the 40-sphere UR5's :func:`is_free` (383 pairs; before it took :func:`self_contact`) took 10.7
    against 13.1 ms at 4,096 configurations
    and 50 against 87 ms at 16,384 (0.37 against 0.32 ms at 64); on an H200 per-coordinate gathers ran
    3.5x slower at 2^20 configurations (XLA laid them out pair-major).
    """
    if arm.self_pair.shape[0] == 0:
        return jnp.full(centers.shape[:-2] + (1,), FAR, centers.dtype)
    i, j = arm.self_pair[:, 0], arm.self_pair[:, 1]
    d = jax.lax.platform_dependent(centers, i, j, cpu=_pair_norms_coords, default=_pair_norms_rows)
    r = arm.sphere_radius[i] + arm.sphere_radius[j]
    return d - r.reshape((1,) * (d.ndim - 1) + r.shape)


def sphere_clearance(arm: Arm, scene: Scene, q: Array) -> Array:
    """[..., S] distance from each arm sphere to its nearest obstacle, m (self-collision excluded)."""
    c = sphere_centers(arm, q)
    return nearest_obstacle_distances(scene, c, arm.sphere_radius.astype(c.dtype))


def link_clearance(arm: Arm, scene: Scene, q: Array, frames: Array | None = None) -> Array:
    """Per-link obstacle distance ``d(C_i, C_obs)`` of eq. 7–8 / 11: link i's body to its nearest obstacle.

    Args:
      q: [..., n] rad.
      frames: optional precomputed ``fk(arm, q)``.

    Returns:
      [..., n + 1] m, index 0 = base, i = link i (links without spheres read :data:`FAR`).
    """
    if frames is None:
        frames = fk(arm, q)
    c = sphere_centers(arm, q, frames)
    return per_link_min(arm, nearest_obstacle_distances(scene, c, arm.sphere_radius.astype(c.dtype)))


def link_clearance_gradient(arm: Arm, scene: Scene, q: Array, frames: Array | None = None) -> tuple[Array, Array]:
    """:func:`link_clearance` and its gradient in q: ``d(C_i, C_obs)`` [..., n + 1] m and ∇_q [..., n + 1, n] m/rad.

    Link i's clearance is that of its nearest sphere to that sphere's nearest obstacle, so (almost
    everywhere) ``∇_q d_i = n̂ᵀ J_p(c)``: ``n̂`` the distance's gradient in the sphere centre c (autodiff
    of the distance kernels, at each link's nearest sphere only) and ``J_p`` the positional Jacobian
    (:func:`jaxplan.kinematics.point_gradients`). The values of ``jax.jacfwd(link_clearance)``,
    without differentiating the kinematics and every sphere (the IRRT biases use it; module
    docstring of :mod:`jaxplan.rrt`). Links without spheres: FAR, a zero row.
    """
    if frames is None:
        frames = fk(arm, q)
    c = sphere_centers(arm, q, frames)
    table = _link_table(arm, nearest_obstacle_distances(scene, c, arm.sphere_radius.astype(c.dtype)))
    d = jnp.min(table, axis=-2)
    k = jnp.argmin(table, axis=-2)[..., :, None]  # [..., n + 1, 1] each link's nearest sphere
    c_k = jnp.take_along_axis(c, k, axis=-2)  # [..., n + 1, 3]
    # The normals of those n + 1 spheres only (a radius shifts a distance, not its gradient).
    normals = jax.grad(lambda x: jnp.sum(nearest_obstacle_distances(scene, x, jnp.zeros(x.shape[-2], x.dtype))))(c_k)
    g = point_gradients(arm, frames, c_k, jnp.arange(arm.n_joints + 1), normals)
    return d, jnp.where((d < FAR)[..., None], g, 0.0)  # FAR: no spheres (or no obstacle slot, where the normal is 0 anyway)


def clearance(arm: Arm, scene: Scene, q: Array) -> Array:
    """Minimum signed distance of the arm to the scene and to itself, m (< 0 = penetration).

    Args:
      arm: the arm. scene: unbatched scene (vmap for a batch of scenes).
      q: [..., n] rad.

    Returns:
      [...] m.

    Example:
      >>> d = jp.clearance(arm, scene, q)          # q [1000, 6] -> d [1000]
    """
    c = sphere_centers(arm, q)
    d_obs = jnp.min(nearest_obstacle_distances(scene, c, arm.sphere_radius.astype(c.dtype)), axis=-1)
    return jnp.minimum(d_obs, jnp.min(self_distances(arm, c), axis=-1))


def within_limits(arm: Arm, q: Array) -> Array:
    """[...] bool: every joint inside [lower, upper]."""
    lo, hi = (x.reshape((1,) * (q.ndim - 1) + x.shape) for x in (arm.lower, arm.upper))
    return jnp.all((q >= lo) & (q <= hi), axis=-1)


def obstacle_contact(scene: Scene, centers: Array, radii: Array, margin: Array | float = 0.0) -> Array:
    """[...] bool: some sphere comes within ``margin`` of an obstacle (``obstacle_distances <= margin``).

    The yes/no of ``min(nearest_obstacle_distances) <= margin``, the same comparisons without the
    minima: any-reductions of each kind's [..., S, N] comparisons, which XLA fuses with the distance
    kernels (masked slots never count), and without square roots (squared distances against squared
    thresholds, :func:`_contact_columns`; one root remains, the cylinder's radial distance). ``margin``
    broadcasts against the leading axes ``...``.
    """
    lead = (1,) * (centers.ndim - 2)
    r = radii.reshape(lead + radii.shape + (1,))
    m = jnp.asarray(margin, centers.dtype)
    m = m.reshape((1,) * (centers.ndim - 2 - m.ndim) + m.shape + (1, 1))  # [..., 1, 1] at the distances' rank
    hits = [jnp.any(mask & hit, axis=(-2, -1)) for hit, mask in _contact_columns(scene, centers, r + m)]
    return functools.reduce(jnp.logical_or, hits)


def self_contact(arm: Arm, centers: Array) -> Array:
    """[...] bool: some self-collision pair (``arm.self_pair``) touches, ``|c_i − c_j|² <= (r_i + r_j)²``.

    The yes/no of ``min(self_distances) <= 0``, computed as dense rectangles of the S × S table of
    squared distances (``arm.self_blocks``, the whole table when None) from the centres' coordinate
    arrays, against a table of squared radius sums (−1 off the pairs): one elementwise fusion and a
    reduction, with no per-pair gathers and no square roots. On the 2-core CPU (40-sphere UR5, 383
    pairs, centres given) 4,096 configurations took 4.8 ms through the pair gathers. The rectangles
    (458 of the 1,600 entries for that arm, :data:`jaxplan.kinematics.SELF_BLOCK_SLACK`) took
    ``is_free`` of 16,384 configurations from 28.4 to 11.7 ms on that CPU and of 2²⁰ from 4.66 to
    3.99 ms on an H200; ``plan_batch`` of 4,096 table-top problems on the H200 3.31 → 3.13 s.
    """
    if arm.self_pair.shape[0] == 0:
        return jnp.zeros(centers.shape[:-2], bool)
    i, j = arm.self_pair[:, 0], arm.self_pair[:, 1]
    S = centers.shape[-2]
    r = (arm.sphere_radius[i] + arm.sphere_radius[j]).astype(centers.dtype)
    R2 = jnp.full((S, S), -1.0, centers.dtype).at[jnp.minimum(i, j), jnp.maximum(i, j)].set(r * r)
    x, lead = _xyz(centers), centers.shape[:-2]
    R2 = R2.reshape((1,) * len(lead) + (S, S))
    hits = [
        (sum((a[..., r0:r1, None] - a[..., None, c0:c1]) ** 2 for a in x) <= R2[..., r0:r1, c0:c1]).reshape(lead + (-1,))
        for r0, r1, c0, c1 in arm.self_blocks or ((0, S, 0, S),)
    ]
    return jnp.any(jnp.concatenate(hits, -1), -1)


def is_free(arm: Arm, scene: Scene, q: Array, margin: Array | float = 0.0) -> Array:
    """[...] bool: inside joint limits, obstacle clearance ``> margin`` (m) and no self-contact.

    The margin guards against obstacles (whose pose and the arm's motion between checks are
    uncertain); self-collision is checked against 0, since some built-in link pairs of real arms sit
    a few millimetres apart in every pose (the UR5's wrists, MotionBenchMaker's base sphere).

    The same answer as ``clearance > margin`` with self-distances above 0 (up to rounding at the
    boundary), from yes/no tests (:func:`obstacle_contact`, :func:`self_contact`) instead of the
    minimum distances: the 40-sphere UR5 against the tabletop20 scene on a 2-core CPU, 4,096
    configurations, 12.6 → 3.7 ms (640: 2.4 → 1.0 ms) with :func:`jaxplan.kinematics.sphere_centers`'
    matrix product (the optimisation log in BENCHMARKS.md).

    An arm with a ``collision_kernel`` (:func:`jaxplan.fused.with_kernel`) runs the same test as one
    kernel (:func:`jaxplan.fused.is_free`) against an unbatched scene, for calls of at least
    :data:`jaxplan.fused.MIN_ROWS` configurations.

    Raises:
      InputError: a Python or numpy ``margin`` below 0 or NaN (a traced margin is not checked).
    """
    check_clearance_margin(margin)
    if arm.collision_kernel is not None and np.ndim(scene.ground_z) == 0 and int(np.prod(np.shape(q)[:-1])) >= fused.MIN_ROWS:
        return fused.is_free(arm, scene, q, margin)
    c = sphere_centers(arm, q)
    hit = obstacle_contact(scene, c, arm.sphere_radius.astype(c.dtype), margin) | self_contact(arm, c)
    return within_limits(arm, q) & ~hit


# ---------------------------------------------------------------------------------------------
# Narrow-phase table: every obstacle slot as (centre, rotation, size, kind), for per-sphere gathers.

KIND_ID = {"sphere": 0, "capsule": 1, "box": 2, "cylinder": 3, "ellipsoid": 4}


class ObstacleTable(NamedTuple):
    """Every obstacle slot of a scene in :func:`obstacle_distances`'s column order (ground excluded).

    ``center [..., 3]`` m, ``rot [..., 3, 3]`` local→world, ``size [..., 3]`` (sphere ``(r, ·, ·)``,
    capsule ``(r, half_length, ·)`` along local z, box half-extents, cylinder ``(r, half_length, ·)``,
    ellipsoid semi-axes), ``kind [...]`` (:data:`KIND_ID`), ``mask [...]``.
    """

    center: Array
    rot: Array
    size: Array
    kind: Array
    mask: Array


def _frame_z(axis: Array) -> Array:
    """[N, 3, 3] rotations whose z column is the unit ``axis`` [N, 3]."""
    z = axis / jnp.maximum(jnp.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    helper = jnp.where(jnp.abs(z[:, :1]) < 0.9, jnp.array([[1.0, 0.0, 0.0]]), jnp.array([[0.0, 1.0, 0.0]]))
    x = jnp.cross(helper, z)
    x = x / jnp.linalg.norm(x, axis=-1, keepdims=True)
    return jnp.stack([x, jnp.cross(z, x), z], axis=-1)


def obstacle_table(scene: Scene) -> ObstacleTable:
    """The :class:`ObstacleTable` of an unbatched scene."""
    ab = scene.capsule_b - scene.capsule_a
    L = jnp.linalg.norm(ab, axis=-1)
    cap_axis = jnp.where((L > 1e-9)[:, None], ab, jnp.array([[0.0, 0.0, 1.0]]))

    def pad3(*cols):
        return jnp.stack(list(cols) + [jnp.zeros_like(cols[0])] * (3 - len(cols)), -1)

    parts = [
        (scene.sphere_center, jnp.broadcast_to(jnp.eye(3), scene.sphere_center.shape[:1] + (3, 3)), pad3(scene.sphere_radius), scene.sphere_mask),
        (0.5 * (scene.capsule_a + scene.capsule_b), _frame_z(cap_axis), pad3(scene.capsule_radius, 0.5 * L), scene.capsule_mask),
        (scene.box_center, scene.box_rot, scene.box_half, scene.box_mask),
        (scene.cylinder_center, scene.cylinder_rot, pad3(scene.cylinder_radius, scene.cylinder_half_length), scene.cylinder_mask),
        (scene.ellipsoid_center, scene.ellipsoid_rot, scene.ellipsoid_radii, scene.ellipsoid_mask),
    ]
    kinds = [jnp.full(m.shape, KIND_ID[k], jnp.int32) for k, (_, _, _, m) in zip(KIND_ID, parts)]
    return ObstacleTable(
        center=jnp.concatenate([p[0] for p in parts]),
        rot=jnp.concatenate([p[1] for p in parts]),
        size=jnp.concatenate([p[2] for p in parts]),
        kind=jnp.concatenate(kinds),
        mask=jnp.concatenate([p[3] for p in parts]),
    )


def present_kinds(scene: Scene) -> tuple[int, ...]:
    """The :data:`KIND_ID` of every primitive kind the scene has slots for (static: from its shapes)."""
    return tuple(i for k, i in KIND_ID.items() if scene.capacity(k))


def table_distance(p: Array, t: ObstacleTable, kinds: tuple[int, ...] = tuple(KIND_ID.values())) -> Array:
    """Signed distance from points ``p [..., 3]`` to table rows broadcasting with them (same kernels).

    ``kinds`` (static) are the :data:`KIND_ID` the rows may hold (:func:`present_kinds`); only their
    kernels are built.
    """
    l = _to_local(_xyz(p), t.center, t.rot)
    size = t.size
    kernel = {
        0: lambda: _norm(l) - size[..., 0],
        1: lambda: _capsule_local(l, size[..., 1], size[..., 0]),
        2: lambda: _box_local(l, size),
        3: lambda: _cylinder_local(l, size[..., 0], size[..., 1]),
        4: lambda: _ellipsoid_local(l, jnp.maximum(size, 1e-9)),
    }
    *first, last = kinds
    d = jnp.select([t.kind == k for k in first], [kernel[k]() for k in first], kernel[last]()) if first else kernel[last]()
    return jnp.where(t.mask, d, FAR)


class NearObstacles(NamedTuple):
    """Per-sphere nearest obstacles: ``table`` rows [S, k], ``ground_z``, ``has_ground``, ``overflow``."""

    table: ObstacleTable
    ground_z: Array
    has_ground: Array
    overflow: Array


def near_obstacles(
    scene: Scene, centers: Array, slack: Array, reach: Array | float, k: int, contact_reach: Array | float = 0.0
) -> NearObstacles:
    """Broad phase for small steps: each sphere's ``k`` nearest obstacles that it can come within ``reach`` of.

    With ``centers`` [S, 3] the sphere centres now and ``slack`` [S] (m) how far each may move plus its
    radius, an obstacle farther than ``reach + slack`` from a centre can neither touch that sphere nor
    repel it (for ``reach = d0 + margin``) before the next call, so only the ``k`` nearest per sphere
    are kept. Dropping the farther ones never changes a collision answer unless they, too, could come
    within ``contact_reach`` (the clearance margin) of the sphere: ``overflow`` is True exactly then,
    and callers must not trust a "free" answer. (The field itself uses the per-link *nearest* obstacle,
    which the kept ones hold whenever the sphere moves less than the gap to the (k+1)-th.)
    """
    n_slots = n_obstacle_slots(scene) - 1
    d = obstacle_distances(scene, centers, jnp.zeros(centers.shape[-2], centers.dtype))[:, :n_slots] - slack[:, None]
    kk = min(k, n_slots)
    neg, idx = jax.lax.top_k(-d, min(kk + 1, n_slots))
    overflow = jnp.any(-neg[:, kk] <= contact_reach) if kk < n_slots else jnp.bool_(False)
    table = jax.tree.map(lambda x: x[idx[:, :kk]], obstacle_table(scene))
    table = table._replace(mask=table.mask & (-neg[:, :kk] <= reach))
    return NearObstacles(table, scene.ground_z, scene.has_ground, overflow)


def near_distances(near: NearObstacles, centers: Array, radii: Array, kinds: tuple[int, ...] = tuple(KIND_ID.values())) -> Array:
    """[..., S] each sphere's distance to its near obstacles and the ground, m (``centers`` [..., S, 3]).

    ``kinds`` (static): the kinds the near rows may hold, :func:`present_kinds` of their scene.
    """
    lead = (1,) * (centers.ndim - 2)
    t = jax.tree.map(lambda x: x.reshape(lead + x.shape), near.table)
    d = jnp.min(table_distance(centers[..., :, None, :], t, kinds), axis=-1)
    d = jnp.minimum(d, jnp.where(near.has_ground, point_ground(centers, near.ground_z), FAR))
    return d - radii.reshape(lead + radii.shape)


def _link_table(arm: Arm, d_sphere: Array) -> Array:
    """[..., S, n + 1]: per-sphere values [..., S] in their link's column, FAR elsewhere."""
    onehot = arm.sphere_link[:, None] == jnp.arange(arm.n_joints + 1)[None, :]  # [S, n+1]
    onehot = onehot.reshape((1,) * (d_sphere.ndim - 1) + onehot.shape)
    return jnp.where(onehot, d_sphere[..., :, None], FAR)


def per_link_min(arm: Arm, d_sphere: Array) -> Array:
    """[..., n + 1] the minimum of per-sphere values [..., S] over each link's spheres (FAR if none)."""
    return jnp.min(_link_table(arm, d_sphere), axis=-2)
