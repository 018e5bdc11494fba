"""A* escape over a joint-space lattice (paper §III.B, eq. 13, Fig. 6), batched across problems.

The search runs on the host: one Open table (a ``heapq`` heap keyed on ``f = g + h``) and one Closed
table (a dict of integer lattice coordinates) per problem. Each *round*, every unfinished problem pops
its ``expansions_per_round`` best nodes, and every configuration that needs a collision test — the new
neighbours, the interior points of their edges and the goal-segment samples of popped nodes near the
target — across **all** problems goes to the device in **one** jitted call (:func:`_rows_free`): a flat
list of rows, each with the index of its problem's scene, padded to a power-of-two bucket so the call
compiles for a handful of shapes. The arm, the scene(s) and the margins are arguments of that
function, never closed-over constants, so a new scene or margin of the same capacity does not
recompile, and no knob of :class:`AStarConfig` reaches the traced code except the bucket sizes.
The host side of a round is array code over the popped nodes of *all* problems at once (neighbour
lattice keys, limits, edge samples, ``g`` and ``h``); only the Open/Closed/known-bad membership tests
and the heap pushes run per neighbour in Python.

Choices where the paper is vague (DESIGN §1):

* The lattice is anchored at each problem's ``q_from`` with spacing ``step`` rad; neighbours are the
  ``2n`` axis moves (``"axes"``) or all ``3^n − 1`` sign combinations (``"full"``).
* Eq. 13 writes ``h(n) = max[d(P_n, P_goal)]``; we use the Euclidean joint-space distance to the
  target, which is admissible and consistent for Euclidean step costs ``g``.
* Edges are checked at ``edge_samples`` equally spaced interior points, the final segment to the
  (off-lattice) target densely (samples ≤ ``resolution`` rad apart). Sparse edge checks are only
  conservative with a clearance ``margin``: a joint-space gap ``δ`` moves any arm point by at most
  ``δ · Σᵢ rᵢ`` (``rᵢ`` = reach beyond joint i, ≈ 1.5 m for a UR5), so with the defaults (gap ≤
  0.0125 rad on an axis edge) a margin of ~0.02 m makes the lattice path free in a dense re-check.
* ``expansions_per_round > 1`` trades strict A* pop order for fewer host↔device round trips: the
  nodes popped in one round do not see each other's neighbours, so paths can be slightly longer than
  the lattice optimum.

Used alone, ``astar_batch(arm, scene, q_start, q_goal)`` is the paper's "joint-space A* only"
baseline: the whole problem is one escape from ``q_start`` to ``q_goal``.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import itertools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import geometry
from ._checks import as_float_array
from .errors import ConfigError, InputError
from .kinematics import Arm
from .scene import Scene
from .types import Status

Array = jax.Array

__all__ = ["AStarConfig", "AStarResult", "astar_batch"]


@dataclasses.dataclass(frozen=True)
class AStarConfig:
    """Static knobs of the A* escape (frozen and hashable).

    Attributes:
      step: lattice spacing, rad.
      neighbours: ``"axes"`` (2n moves of ±step on one joint) or ``"full"`` (3^n − 1 moves).
      edge_samples: interior points checked on each lattice edge (equally spaced; 0 = end points only).
      goal_radius: a popped node within this ∞-norm distance of the target (rad) may connect to it;
        None = ``step`` (there is always a lattice node within ``step / 2``).
      resolution: largest spacing of the samples on the final segment to the target, rad.
      max_nodes: expansion budget per problem (popped nodes) before ``Status.MAX_STEPS``.
      max_path: waypoint capacity ``W`` of the returned padded path.
      expansions_per_round: nodes each problem pops per device call.
      min_bucket: smallest padded row count of a device call (a power of two).
      chunk: rows evaluated at once inside a device call (a power of two); bigger buckets loop over
        chunks with ``lax.map`` so memory stays bounded.
    """

    step: float = 0.1
    neighbours: str = "axes"
    edge_samples: int = 3
    goal_radius: float | None = None
    resolution: float = 0.02
    max_nodes: int = 3000
    max_path: int = 256
    expansions_per_round: int = 4
    min_bucket: int = 64
    chunk: int = 4096

    def __post_init__(self):
        def pos(name, integer=False, minimum=0.0):
            v = getattr(self, name)
            ok = isinstance(v, (int, np.integer)) if integer else isinstance(v, (int, float, np.number))
            if not ok or isinstance(v, bool) or not math.isfinite(v) or v < minimum or (not integer and v <= 0):
                kind = f"an int >= {minimum}" if integer else "a finite float > 0"
                raise ConfigError(f"AStarConfig.{name} must be {kind}, got {v!r}")

        pos("step"), pos("resolution")
        pos("edge_samples", True, 0), pos("max_nodes", True, 1), pos("max_path", True, 2)
        pos("expansions_per_round", True, 1), pos("min_bucket", True, 1), pos("chunk", True, 1)
        if self.goal_radius is not None:
            pos("goal_radius")
        if self.neighbours not in ("axes", "full"):
            raise ConfigError(f"AStarConfig.neighbours must be 'axes' or 'full', got {self.neighbours!r}")
        for name in ("min_bucket", "chunk"):
            v = getattr(self, name)
            if v & (v - 1):
                raise ConfigError(f"AStarConfig.{name} must be a power of two, got {v}")

    @property
    def radius(self) -> float:
        """The effective goal radius (∞-norm), rad."""
        return self.step if self.goal_radius is None else float(self.goal_radius)


class AStarResult(NamedTuple):
    """Result of :func:`astar_batch` for B problems.

    Attributes:
      path: [B, W, n] rad, lattice path from ``q_from`` plus the target; past ``n_waypoints`` the last
        waypoint repeats. Failed problems hold ``q_from`` repeated.
      n_waypoints: [B] int32.
      success: [B] bool.
      status: [B] int32 :class:`~jaxplan.types.Status`.
      nodes_expanded: [B] int32, nodes popped from the Open table.
      wall_time: [B] float32 s, from the call's start until that problem finished.
      n_device_calls: int, batched validity calls made (one per round).
    """

    path: Array
    n_waypoints: Array
    success: Array
    status: Array
    nodes_expanded: Array
    wall_time: Array
    n_device_calls: int


_TRACES = [0]  # incremented at trace time of _rows_free; tests pin "no recompile" with it


@functools.partial(jax.jit, static_argnames=("n_chunks",))
def _rows_free(arm: Arm, scene: Scene, q: Array, row_scene: Array, margin: Array, *, n_chunks: int) -> Array:
    """Batched validity of a flat list of configurations.

    Args:
      arm: the arm (pytree argument). scene: unbatched, or batched [Bs, ...] (pytree argument).
      q: [R, n] rad. row_scene: [R] int32 scene index of each row (ignored for an unbatched scene).
      margin: [R] m, clearance a row must exceed. n_chunks: static, R is split into n_chunks chunks.

    Returns:
      [R] bool, :func:`jaxplan.geometry.is_free` of each row.
    """
    _TRACES[0] += 1
    batched = scene.ground_z.ndim == 1

    def check(args):
        qc, ic, mc = args
        if batched:
            one = lambda qi, ii, mi: geometry.is_free(arm, jax.tree.map(lambda x: x[ii], scene), qi, mi)
            return jax.vmap(one)(qc, ic, mc)
        return geometry.is_free(arm, scene, qc, mc)

    R, n = q.shape
    if n_chunks == 1:
        return check((q, row_scene, margin))
    c = R // n_chunks
    out = jax.lax.map(check, (q.reshape(n_chunks, c, n), row_scene.reshape(n_chunks, c), margin.reshape(n_chunks, c)))
    return out.reshape(R)


def _next_pow2(x: int) -> int:
    return 1 << max(0, (int(x) - 1).bit_length())


def _next_pow4(x: int) -> int:
    b = max(0, (int(x) - 1).bit_length())
    return 1 << (b + (b & 1))


@dataclasses.dataclass
class _Search:
    """Host state of one problem (private; mutated only by :func:`astar_batch`'s loop)."""

    b: int
    q0: np.ndarray  # [n] float64, lattice anchor
    target: np.ndarray  # [n]
    heap: list = dataclasses.field(default_factory=list)  # Open table: (f, h, counter, key)
    closed: dict = dataclasses.field(default_factory=dict)  # Closed table: key -> parent key
    best_g: dict = dataclasses.field(default_factory=dict)
    parent: dict = dataclasses.field(default_factory=dict)
    good: set = dataclasses.field(default_factory=set)  # lattice nodes known free
    bad: set = dataclasses.field(default_factory=set)  # lattice nodes known in collision
    expanded: int = 0
    status: int = int(Status.NOT_RUN)
    done: bool = False
    goal_key: tuple | None = None
    finish_time: float = 0.0


def _validate(arm, scenes, q_from, q_target, margin):
    if not isinstance(arm, Arm):
        raise InputError(f"arm must be a jaxplan Arm, got {type(arm).__name__}")
    if not isinstance(scenes, Scene):
        raise InputError(f"scenes must be a jaxplan Scene, got {type(scenes).__name__}")
    n = arm.n_joints
    qs = []
    for name, q in (("q_from", q_from), ("q_target", q_target)):
        a = as_float_array(q, name, (n,))
        if a.ndim != 2 or a.shape[0] < 1:
            raise InputError(f"{name} must have shape [B, {n}] with B >= 1, got {a.shape}")
        qs.append(a)
    if qs[0].shape != qs[1].shape:
        raise InputError(f"q_from {qs[0].shape} and q_target {qs[1].shape} must have the same shape [B, {n}]")
    B = qs[0].shape[0]
    gz = np.shape(scenes.ground_z)
    if len(gz) > 1 or (len(gz) == 1 and gz[0] != B):
        raise InputError(f"scenes must be unbatched or batched with leading axis B = {B}, got batch shape {gz}")
    m = as_float_array(margin, "margin")
    if m.ndim > 1 or (m.ndim == 1 and m.shape[0] != B):
        raise InputError(f"margin must be a scalar or [{B}] m, got shape {m.shape}")
    return qs[0], qs[1], np.broadcast_to(m, (B,)).astype(np.float32)


def _offsets(n: int, kind: str) -> np.ndarray:
    if kind == "axes":
        eye = np.eye(n, dtype=np.int64)
        return np.concatenate([eye, -eye])
    offs = np.array(list(itertools.product((-1, 0, 1), repeat=n)), np.int64)
    return offs[np.any(offs != 0, axis=1)]


def _lattice_path(s: _Search, cfg: AStarConfig) -> np.ndarray:
    keys = [s.goal_key]
    while s.closed[keys[-1]] is not None:
        keys.append(s.closed[keys[-1]])
    k = np.array(keys[::-1], np.int64)
    if len(k) + 1 > cfg.max_path and len(k) > 2:  # merge collinear lattice moves (same free point set)
        d = np.diff(k, axis=0)
        keep = np.concatenate([[True], np.any(d[1:] != d[:-1], axis=1), [True]])
        k = k[keep]
    path = s.q0 + cfg.step * k
    if np.any(path[-1] != s.target):
        path = np.concatenate([path, s.target[None]])
    return path


def astar_batch(
    arm: Arm,
    scenes: Scene,
    q_from: Array,
    q_target: Array,
    *,
    config: AStarConfig = AStarConfig(),
    margin: Array | float = 0.0,
) -> AStarResult:
    """Plans B joint-space A* searches at once (eq. 13: ``g`` = Σ Euclidean step lengths, ``h`` = ‖q − q_target‖).

    Each round, every unfinished problem pops its best ``config.expansions_per_round`` nodes; all the
    collision tests of the round (neighbour nodes, edge interior points, goal segments; the start and
    target in the first round) go to the device in one call. A problem finishes when a popped node is
    within ``config.radius`` (∞-norm) of its target and the straight segment to it is free (then the
    target is appended), when its Open table empties (``NO_ESCAPE``) or after ``config.max_nodes``
    expansions (``MAX_STEPS``). ``OUT_OF_LIMITS`` if a start or target is outside the joint limits,
    ``START_IN_COLLISION`` / ``GOAL_IN_COLLISION`` if it is not free. A path longer than
    ``config.max_path`` has its collinear lattice moves merged; if it still does not fit, the problem
    reports ``MAX_STEPS``.

    Args:
      arm: the arm.
      scenes: one unbatched scene shared by all problems, or a batched scene with leading axis B
        (:func:`jaxplan.scene.stack`).
      q_from: [B, n] rad, lattice anchors (the configurations to escape from).
      q_target: [B, n] rad, targets (temporary targets of the escape, or the goals).
      config: static knobs, :class:`AStarConfig`.
      margin: scalar or [B] m, clearance every checked configuration must exceed.

    Returns:
      :class:`AStarResult`.

    Raises:
      InputError: shapes not [B, n] with B >= 1, NaN/inf, scene batch size or margin shape not B.

    Example:
      >>> res = astar_batch(arm, scene, q_stuck, q_temp, margin=0.02)   # escapes, [B, 6] each
      >>> res = astar_batch(arm, scene, q_start, q_goal)                # "joint-space A* alone" baseline
    """
    t0 = time.perf_counter()
    q_from, q_target, margin = _validate(arm, scenes, q_from, q_target, margin)
    B, n = q_from.shape
    cfg, W, E = config, config.max_path, config.expansions_per_round
    offs = _offsets(n, cfg.neighbours)
    step_len = cfg.step * np.linalg.norm(offs, axis=1)
    t_edge = np.arange(1, cfg.edge_samples + 1)[:, None] / (cfg.edge_samples + 1)  # [E_s, 1]
    lower, upper = np.asarray(arm.lower, float), np.asarray(arm.upper, float)
    batched = np.ndim(scenes.ground_z) == 1
    if batched:  # pad the scene batch to a power of two so the call compiles for few batch sizes
        Bp = _next_pow2(B)
        scenes = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], Bp - B, 0)]), scenes)
    tie = itertools.count()

    searches = []
    for b in range(B):
        s = _Search(b, q_from[b], q_target[b])
        inside = lambda q: bool(np.all((q >= lower) & (q <= upper)))
        if not (inside(s.q0) and inside(s.target)):
            s.status, s.done = int(Status.OUT_OF_LIMITS), True
        root = (0,) * n
        s.best_g[root], s.parent[root] = 0.0, None
        h0 = float(np.linalg.norm(s.q0 - s.target))
        heapq.heappush(s.heap, (h0, h0, next(tie), root))
        searches.append(s)

    n_calls, first = 0, True
    active = [s for s in searches if not s.done]
    O, Es = len(offs), cfg.edge_samples
    while active:
        rows, row_b = [], []  # blocks of [k, n] configurations and their problem index
        n_rows = [0]

        def add(q, b):
            """Appends rows q [k, n] of problem(s) b (one index, or [k]); returns the first row's index."""
            rows.append(q), row_b.append(np.broadcast_to(np.asarray(b, np.int32), (len(q),)))
            n_rows[0] += len(q)
            return n_rows[0] - len(q)

        # Pop: every active problem takes its best E open nodes (per-problem heaps, host).
        start_row, goals, popped = {}, {}, []  # popped: (search, key) in problem then pop order
        for s in active:
            start_row[s.b] = add(np.stack([s.q0, s.target]), s.b) if first else -1
            budget = min(E, cfg.max_nodes - s.expanded)
            while budget > 0 and s.heap:
                _, _, _, key = heapq.heappop(s.heap)
                if key in s.closed:
                    continue
                s.closed[key], budget, s.expanded = s.parent[key], budget - 1, s.expanded + 1
                popped.append((s, key))
        # Expand: the neighbours of every popped node of every problem as [M, O, n] arrays.
        M = len(popped)
        K = np.array([key for _, key in popped], np.int64).reshape(M, n)
        q0 = np.array([s.q0 for s, _ in popped]).reshape(M, n)
        tg = np.array([s.target for s, _ in popped]).reshape(M, n)
        g = np.array([s.best_g[key] for s, key in popped])
        q = q0 + cfg.step * K
        nk = K[:, None, :] + offs[None]
        nq = q0[:, None, :] + cfg.step * nk
        inside = np.all((nq >= lower) & (nq <= upper), axis=2).tolist()
        gn = (g[:, None] + step_len[None]).tolist()
        for m in np.flatnonzero(np.max(np.abs(q - tg), axis=1) <= cfg.radius):  # near the target: goal segment
            s, key = popped[m]
            c = math.ceil(np.linalg.norm(q[m] - tg[m]) / cfg.resolution)
            t = np.arange(1, c)[:, None] / max(c, 1)
            r0 = add(q[m] + t * (tg[m] - q[m]), s.b) if c > 1 else n_rows[0]
            goals.setdefault(s.b, []).append((key, r0, n_rows[0]))
        cand = []  # (m, o, key): neighbours not closed, not known bad, and improving g (membership tests only)
        for m, row in enumerate(nk.tolist()):
            s = popped[m][0]
            for o in range(O):
                if inside[m][o]:
                    nkey = tuple(row[o])
                    if nkey not in s.closed and nkey not in s.bad and gn[m][o] < s.best_g.get(nkey, math.inf) - 1e-12:
                        cand.append((m, o, nkey))
        cm = np.array([c[0] for c in cand], np.int64)
        co = np.array([c[1] for c in cand], np.int64)
        cb = np.array([popped[m][0].b for m in cm], np.int32)
        unknown = np.array([c[2] not in popped[c[0]][0].good for c in cand], bool)  # nodes not yet known free get a row
        r_node = np.full(len(cand), -1)
        r_node[unknown] = add(nq[cm[unknown], co[unknown]], cb[unknown]) + np.arange(int(unknown.sum()))
        qm = q[cm][:, None, :]
        r_edge = add((qm + t_edge[None] * (nq[cm, co][:, None, :] - qm)).reshape(-1, n), np.repeat(cb, Es))

        # One batched device call for every row of every active problem, padded to a bucket.
        R = n_rows[0]
        Rp = max(cfg.min_bucket, _next_pow4(max(R, 1)))  # powers of 4: few distinct shapes, few compiles
        q_rows = np.zeros((Rp, n), np.float32)
        b_rows = np.zeros(Rp, np.int32)
        if R:
            q_rows[:R], b_rows[:R] = np.concatenate(rows), np.concatenate(row_b)
        n_chunks = max(1, Rp // cfg.chunk)
        free = np.asarray(
            _rows_free(arm, scenes, jnp.asarray(q_rows), jnp.asarray(b_rows), jnp.asarray(margin[b_rows]), n_chunks=n_chunks)
        )
        n_calls += 1

        # Update: start/goal checks, then every candidate in pop order (Closed, Open, known free/bad).
        node_ok = np.where(r_node >= 0, free[np.maximum(r_node, 0)], True).tolist()
        edge_ok = (free[r_edge : r_edge + len(cand) * Es].reshape(len(cand), Es).all(1) if Es else np.ones(len(cand), bool)).tolist()
        d = nq[cm, co] - tg[cm]
        h = [math.sqrt(x.dot(x)) for x in d]  # as np.linalg.norm of one vector: the Open table's ties break as before
        now = time.perf_counter()
        for s in active:
            if first and not free[start_row[s.b] : start_row[s.b] + 2].all():
                bad_start = not free[start_row[s.b]]
                s.status = int(Status.START_IN_COLLISION if bad_start else Status.GOAL_IN_COLLISION)
                s.done, s.expanded = True, 0
            for key, r0, r1 in ([] if s.done else goals.get(s.b, [])):  # in pop order: the best popped goal wins
                if free[r0:r1].all():
                    s.status, s.done, s.goal_key = int(Status.SUCCESS), True, key
                    break
            if s.done:
                s.finish_time = now - t0
        for j, (m, o, nkey) in enumerate(cand):
            s, pkey = popped[m]
            if s.done:
                continue
            if r_node[j] >= 0:
                if not node_ok[j]:
                    s.bad.add(nkey)
                    continue
                s.good.add(nkey)
            if not edge_ok[j] or nkey in s.closed or gn[m][o] >= s.best_g.get(nkey, math.inf) - 1e-12:
                continue
            s.best_g[nkey], s.parent[nkey] = gn[m][o], pkey
            heapq.heappush(s.heap, (gn[m][o] + h[j], h[j], next(tie), nkey))
        for s in (s for s in active if not s.done):
            while s.heap and s.heap[0][3] in s.closed:
                heapq.heappop(s.heap)
            if not s.heap:
                s.status, s.done = int(Status.NO_ESCAPE), True
            elif s.expanded >= cfg.max_nodes:
                s.status, s.done = int(Status.MAX_STEPS), True
            if s.done:
                s.finish_time = now - t0
        first = False
        active = [s for s in active if not s.done]

    path = np.repeat(q_from[:, None, :], W, axis=1)
    n_wp = np.ones(B, np.int32)
    for s in searches:
        if s.status == Status.SUCCESS:
            p = _lattice_path(s, cfg)
            if len(p) > W:
                s.status = int(Status.MAX_STEPS)
                continue
            path[s.b, : len(p)], path[s.b, len(p) :], n_wp[s.b] = p, p[-1], len(p)
    status = np.array([s.status for s in searches], np.int32)
    return AStarResult(
        path=jnp.asarray(path, jnp.float32),
        n_waypoints=jnp.asarray(n_wp),
        success=jnp.asarray(status == Status.SUCCESS),
        status=jnp.asarray(status),
        nodes_expanded=jnp.asarray([s.expanded for s in searches], jnp.int32),
        wall_time=jnp.asarray([s.finish_time for s in searches], jnp.float32),
        n_device_calls=n_calls,
    )
