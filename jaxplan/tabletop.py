"""Table-top problem generator: a table in front of the arm, random obstacles above it, hard problems.

``tabletop(seed, n_obstacles)`` is the common ground of jaxplan and the peer planners (OMPL, VAMP)
in the benchmarks: the same scene, robot model, joint limits and motion-check resolution for all.

Layout (:class:`TabletopLayout`, in the arm's *base* frame, x = "front"): the front direction is
the horizontal direction from the base to the tool at ``q = 0`` (so the generator works for
``arms.ur5()``, which reaches along −x, and the MotionBenchMaker UR5, which reaches along +x of a
base yawed π/2). The table is an axis-aligned slab (box) whose top is ``table_top`` metres from the
base origin; obstacles (spheres by default; boxes and capsules on request) are drawn uniformly in
a region above it.

Problems: every start and goal configuration is drawn uniformly within the joint limits and kept
only when

* the tool point (the hand) lies in the obstacle region, i.e. among the obstacles;
* it is collision-free with a margin: :func:`jaxplan.geometry.is_free` with ``margin + buffer``
  (obstacle clearance, m) and no self-contact;

and a (start, goal) pair is kept only when

* the two are at least ``min_separation`` rad apart in the **Euclidean (L2) joint-space norm**
  (OMPL's distance on ``RealVectorStateSpace``), and
* the straight joint-space motion between them is in collision: at samples at most
  ``resolution`` rad apart (∞-norm), some sample has :func:`jaxplan.clearance` below
  ``-min_penetration`` (a real penetration, not just a thin margin), so no problem is trivial.

Each configuration is used in at most one problem. Everything is drawn from
``numpy.random.default_rng(seed)``, so the result is a deterministic function of the arguments
(JAX only evaluates the clearance; a configuration within float32 rounding of a threshold could
in principle be judged differently on another device — the buffers make that unlikely).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import check_arm, check_count
from .compiling import jit
from .errors import InputError, SceneError
from .geometry import clearance, is_free
from .kinematics import Arm, fk
from .scene import Scene, from_primitives, stack

__all__ = ["TabletopLayout", "TabletopProblems", "front_direction", "hand_in_region", "straight_line_clearance", "tabletop", "tabletop_set"]

KINDS = ("sphere", "box", "capsule")
_CHUNK = 4096  # configurations per clearance call (one compiled shape per arm and scene capacity)


@dataclasses.dataclass(frozen=True)
class TabletopLayout:
    """Geometry of the table-top scene, metres, in the arm's base frame (x = front, z = up).

    Attributes:
      table_near, table_far: the table's extent along the front direction.
      table_half_width: half its extent sideways.
      table_top: height of the table top above the base origin (negative: below it).
      table_thickness: thickness of the slab.
      region_near, region_far, region_half_width: horizontal extent of the obstacle (and hand) region.
      region_low, region_high: height of the region above the table top.
      sphere_radius: (min, max) obstacle sphere radius.
      box_half: (min, max) half-extent of an obstacle box (each axis drawn apart; random rotation).
      capsule_radius, capsule_half_length: (min, max) of the capsules (random axis).
    """

    table_near: float = 0.25
    table_far: float = 0.95
    table_half_width: float = 0.6
    table_top: float = -0.05
    table_thickness: float = 0.04
    region_near: float = 0.3
    region_far: float = 0.8
    region_half_width: float = 0.45
    region_low: float = 0.03
    region_high: float = 0.55
    sphere_radius: tuple[float, float] = (0.03, 0.07)
    box_half: tuple[float, float] = (0.02, 0.05)
    capsule_radius: tuple[float, float] = (0.02, 0.035)
    capsule_half_length: tuple[float, float] = (0.05, 0.12)

    def __post_init__(self):
        for lo, hi, name in (
            (self.table_near, self.table_far, "table_near < table_far"),
            (self.region_near, self.region_far, "region_near < region_far"),
            (self.region_low, self.region_high, "region_low < region_high"),
            (*self.sphere_radius, "sphere_radius (min < max)"),
            (*self.box_half, "box_half (min < max)"),
            (*self.capsule_radius, "capsule_radius (min < max)"),
            (*self.capsule_half_length, "capsule_half_length (min < max)"),
        ):
            if not lo < hi:
                raise InputError(f"TabletopLayout needs {name}, got {lo} and {hi}")
        if min(self.table_half_width, self.region_half_width, self.table_thickness, self.sphere_radius[0],
               self.box_half[0], self.capsule_radius[0], self.capsule_half_length[0]) <= 0:
            raise InputError("TabletopLayout widths, thickness and sizes must be > 0")


class TabletopProblems(NamedTuple):
    """``q_start [P, n]`` and ``q_goal [P, n]`` rad (float64), ``scene_index [P]`` (into a scene list/stack)."""

    q_start: np.ndarray
    q_goal: np.ndarray
    scene_index: np.ndarray


def front_direction(arm: Arm) -> np.ndarray:
    """[3] world unit vector: the horizontal direction from the base to the tool at ``q = 0``."""
    T = np.asarray(fk(arm, jnp.zeros(arm.n_joints)))
    v = T[-1, :3, 3] - T[0, :3, 3]
    v[2] = 0.0
    if np.linalg.norm(v) < 1e-6:  # tool straight above the base at q = 0: use the base x axis
        v = T[0, :3, 0].copy()
        v[2] = 0.0
    return v / np.linalg.norm(v)


def _frame(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """``(origin [3], R [3, 3])``: the layout frame in the world (x = front, z = world up)."""
    x = front_direction(arm)
    z = np.array([0.0, 0.0, 1.0])
    return np.asarray(arm.T_world_base, float)[:3, 3], np.stack([x, np.cross(z, x), z], axis=-1)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation matrix (QR of a Gaussian matrix, sign-fixed)."""
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def _obstacles(rng: np.random.Generator, n: int, kinds: Sequence[str], L: TabletopLayout, origin, R) -> dict[str, Any]:
    """The table plus ``n`` obstacles, kinds taken round-robin; arguments of :func:`from_primitives`."""
    counts = {k: len(range(i, n, len(kinds))) for i, k in enumerate(kinds)}

    def world(p_local: np.ndarray) -> np.ndarray:
        return origin + p_local @ R.T

    def region_points(m: int, lift: np.ndarray) -> np.ndarray:
        lo = np.stack([np.full(m, L.region_near), np.full(m, -L.region_half_width), L.table_top + np.maximum(L.region_low, lift)], -1)
        hi = np.stack([np.full(m, L.region_far), np.full(m, L.region_half_width), np.full(m, L.table_top + L.region_high)], -1)
        return world(lo + rng.uniform(size=(m, 3)) * (hi - lo))

    table_c = np.array([0.5 * (L.table_near + L.table_far), 0.0, L.table_top - 0.5 * L.table_thickness])
    table_h = np.array([0.5 * (L.table_far - L.table_near), L.table_half_width, 0.5 * L.table_thickness])
    box_c, box_R, box_h = [world(table_c)], [R], [table_h]
    out: dict[str, Any] = {}
    if counts.get("sphere"):
        r = rng.uniform(*L.sphere_radius, counts["sphere"])
        out["spheres"] = (region_points(len(r), r), r)  # resting on or above the table
    if counts.get("box"):
        m = counts["box"]
        half = rng.uniform(*L.box_half, (m, 3))
        box_c += list(region_points(m, np.linalg.norm(half, axis=-1)))
        box_R += [_rotation(rng) for _ in range(m)]
        box_h += list(half)
    if counts.get("capsule"):
        m = counts["capsule"]
        r = rng.uniform(*L.capsule_radius, m)
        hl = rng.uniform(*L.capsule_half_length, m)
        c = region_points(m, r + hl)
        u = rng.normal(size=(m, 3))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        out["capsules"] = (c - hl[:, None] * u, c + hl[:, None] * u, r)
    out["boxes"] = (np.stack(box_c), np.stack(box_R), np.stack(box_h))
    return out


@jit
def _config_terms(arm: Arm, scene: Scene, q: jax.Array, margin: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """[C] free with margin, [C] clearance (m), [C, 3] tool point (m) of [C, n] configurations."""
    return is_free(arm, scene, q, margin), clearance(arm, scene, q), fk(arm, q)[..., -1, :3, 3]


def _evaluate(arm: Arm, scene: Scene, q: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_config_terms` of any number of configurations, in fixed-size chunks (one compile)."""
    out = [], [], []
    m = jnp.float32(margin)
    for i in range(0, len(q), _CHUNK):
        part = q[i : i + _CHUNK]
        pad = np.concatenate([part, np.repeat(part[-1:], _CHUNK - len(part), 0)]) if len(part) < _CHUNK else part
        for acc, v in zip(out, _config_terms(arm, scene, jnp.asarray(pad, jnp.float32), m)):
            acc.append(np.asarray(v)[: len(part)])
    return tuple(np.concatenate(a) if a else np.zeros((0,)) for a in out)  # type: ignore[return-value]


def hand_in_region(arm: Arm, tool_xyz: np.ndarray, layout: TabletopLayout = TabletopLayout()) -> np.ndarray:
    """[...] bool: the tool points ``tool_xyz [..., 3]`` (world, m) lie in the layout's obstacle region."""
    origin, R = _frame(arm)
    p = (np.asarray(tool_xyz, float) - origin) @ R  # base-layout coordinates
    L = layout
    return (
        (p[..., 0] >= L.region_near) & (p[..., 0] <= L.region_far) & (np.abs(p[..., 1]) <= L.region_half_width)
        & (p[..., 2] >= L.table_top + L.region_low) & (p[..., 2] <= L.table_top + L.region_high)
    )


def straight_line_clearance(arm: Arm, scene: Scene, q_a: np.ndarray, q_b: np.ndarray, resolution: float = 0.02) -> np.ndarray:
    """[P] the minimum :func:`jaxplan.clearance` (m) along straight joint-space motions ``q_a → q_b`` ([P, n]).

    Each motion is sampled with ends included and consecutive samples at most ``resolution`` rad
    apart (∞-norm), as the planners' motion checks are.
    """
    q_a, q_b = np.atleast_2d(q_a), np.atleast_2d(q_b)
    k = np.maximum(1, np.ceil(np.max(np.abs(q_b - q_a), axis=-1) / resolution - 1e-9).astype(int))
    M = int(k.max()) + 1
    s = np.minimum(np.arange(M)[None, :] / k[:, None], 1.0)[..., None]  # [P, M, 1]; past k repeat the end
    q = (1.0 - s) * q_a[:, None, :] + s * q_b[:, None, :]
    _, d, _ = _evaluate(arm, scene, q.reshape(-1, q.shape[-1]), 0.0)
    return d.reshape(len(q_a), M).min(axis=-1)


def tabletop(
    seed: int,
    n_obstacles: int = 20,
    *,
    arm: Arm | None = None,
    n_problems: int = 1,
    kinds: Sequence[str] = ("sphere",),
    layout: TabletopLayout = TabletopLayout(),
    margin: float = 0.01,
    buffer: float = 0.005,
    resolution: float = 0.02,
    min_separation: float = 1.0,
    min_penetration: float = 0.005,
    max_rounds: int = 40,
) -> tuple[Scene, TabletopProblems]:
    """A table-top scene and ``n_problems`` non-trivial planning problems in it (module docstring).

    Args:
      seed: seed of ``numpy.random.default_rng``, an int >= 0; the result is a deterministic function
        of the arguments.
      n_obstacles: obstacles above the table (the table itself is one more box), >= 0.
      arm: a jaxplan :class:`Arm` (default :func:`jaxplan.arms.ur5`). The MotionBenchMaker sphere model
        (``arms.from_urdf(".../ur5_spherized.urdf", srdf=".../ur5.srdf")``) is the benchmarks' arm.
      n_problems: number of (start, goal) pairs, >= 1.
      kinds: obstacle kinds drawn round-robin, from ``("sphere", "box", "capsule")``.
      layout: the :class:`TabletopLayout`.
      margin: obstacle clearance the planners keep, m; starts and goals keep ``margin + buffer``.
      buffer: extra clearance of starts and goals, m (robust to float rounding across devices).
      resolution: motion-check resolution, rad (∞-norm step between samples).
      min_separation: least Euclidean (L2) joint-space distance between start and goal, rad.
      min_penetration: how deep (m) the straight motion must penetrate somewhere, at least.
      max_rounds: rounds of 8192 random configurations before giving up.

    Returns:
      ``(scene, problems)``: the :class:`Scene` (obstacles as spheres/capsules, the table and obstacle
      boxes) and :class:`TabletopProblems` with ``q_start``, ``q_goal`` [n_problems, n] and
      ``scene_index`` (zeros).

    Raises:
      InputError: a bad seed, arm, count, kind or distance (naming the value and what is allowed).
      SceneError: fewer than ``n_problems`` problems found within ``max_rounds`` (too crowded a
        scene, or too strict conditions); the message says how many were found.

    Example:
      >>> scene, probs = jp.scenes.tabletop(0, 20, n_problems=8)
      >>> res = jp.plan_batch(arm, scene, probs.q_start, probs.q_goal, key=jax.random.PRNGKey(0))
    """
    from .arms import ur5

    check_count(seed, "seed", 0)  # numpy's default_rng would raise its own TypeError/ValueError
    arm = ur5() if arm is None else check_arm(arm)
    check_count(n_obstacles, "n_obstacles", 0)
    check_count(n_problems, "n_problems", 1)
    kinds = tuple(kinds)
    if not kinds or any(k not in KINDS for k in kinds):
        raise InputError(f"kinds must be a non-empty subset of {KINDS}, got {kinds!r}")
    for name, v in (("resolution", resolution), ("min_separation", min_separation)):
        if not v > 0:
            raise InputError(f"{name} must be > 0, got {v}")
    for name, v in (("margin", margin), ("buffer", buffer), ("min_penetration", min_penetration)):
        if not v >= 0:
            raise InputError(f"{name} must be >= 0, got {v}")
    rng = np.random.default_rng(seed)
    origin, R = _frame(arm)
    scene = from_primitives(**_obstacles(rng, int(n_obstacles), kinds, layout, origin, R))
    lo, hi = np.asarray(arm.lower, float), np.asarray(arm.upper, float)

    pool = np.zeros((0, arm.n_joints))
    starts, goals = [], []
    for _ in range(max_rounds):
        q = rng.uniform(lo, hi, (2 * _CHUNK, arm.n_joints))
        free, _, tool = _evaluate(arm, scene, q, margin + buffer)
        pool = np.concatenate([pool, q[free & hand_in_region(arm, tool, layout)]])
        # Pair the pool at random; keep pairs far enough apart whose straight motion collides.
        pool = pool[rng.permutation(len(pool))]
        m = len(pool) // 2
        a, b = pool[:m], pool[m : 2 * m]
        far = np.linalg.norm(b - a, axis=-1) >= min_separation
        hard = np.zeros(m, bool)
        if far.any():
            hard[far] = straight_line_clearance(arm, scene, a[far], b[far], resolution) < -min_penetration
        take = np.where(hard)[0][: n_problems - len(starts)]
        starts += list(a[take])
        goals += list(b[take])
        used = np.zeros(len(pool), bool)
        used[take] = used[m + take] = True
        pool = pool[~used]
        if len(starts) >= n_problems:
            break
    if len(starts) < n_problems:
        raise SceneError(
            f"tabletop(seed={seed}, n_obstacles={n_obstacles}): found {len(starts)} of {n_problems} problems in "
            f"{max_rounds} rounds (hand region too crowded, or min_separation/min_penetration too strict)"
        )
    return scene, TabletopProblems(q_start=np.stack(starts), q_goal=np.stack(goals), scene_index=np.zeros(n_problems, np.int64))


def tabletop_set(
    n_scenes: int, n_obstacles: int = 20, *, n_per_scene: int = 1, seed: int = 0, **kw: Any
) -> tuple[Scene, TabletopProblems, list[Scene]]:
    """A problem set over several table-top scenes: ``tabletop(seed + s, ...)`` for s < ``n_scenes``.

    Args:
      n_scenes: number of scenes (seeds ``seed … seed + n_scenes − 1``), an int >= 1.
      n_per_scene: problems per scene.
      seed: the first scene's seed, an int >= 0.
      kw: passed to :func:`tabletop` (``arm``, ``kinds``, ``margin``, ...).

    Returns:
      ``(stacked, problems, scenes)``: ``stacked`` holds one scene *per problem* (leading axis
      P = n_scenes · n_per_scene, for :func:`jaxplan.plan_batch`), ``problems.scene_index`` [P]
      indexes ``scenes`` (the list of the n_scenes unbatched scenes).
    """
    check_count(n_scenes, "n_scenes", 1)
    check_count(seed, "seed", 0)  # before seed + s, which would hide a bad seed's type
    scenes, qs, qg, idx = [], [], [], []
    for s in range(n_scenes):
        sc, p = tabletop(seed + s, n_obstacles, n_problems=n_per_scene, **kw)
        scenes.append(sc)
        qs.append(p.q_start)
        qg.append(p.q_goal)
        idx.append(np.full(n_per_scene, s))
    index = np.concatenate(idx)
    stacked_scenes = stack(scenes)
    per_problem = jax.tree.map(lambda x: x[jnp.asarray(index)], stacked_scenes)
    return per_problem, TabletopProblems(np.concatenate(qs), np.concatenate(qg), index), scenes
