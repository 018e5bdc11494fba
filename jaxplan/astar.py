"""A* escape over a joint-space lattice (paper §III.B, eq. 13, Fig. 6), batched across problems.

Two backends run the same search (``AStarConfig.backend``):

* ``"host"``: one Open table (a ``heapq`` heap keyed on ``f = g + h``) per problem, and one node
  table for all of them (:class:`_Nodes`: each node's lattice key packed with its problem into an
  integer code, found by binary search in a sorted array; per node ``g``, parent and the Closed /
  known-free / known-in-collision flags). Each *round*, every unfinished problem pops its
  ``expansions_per_round`` best nodes, and every configuration that needs a collision test — the new
  neighbours, the interior points of their edges and the goal-segment samples of popped nodes near the
  target — across **all** problems goes to the device in **one** jitted call (:func:`_rows_free`): a
  flat list of rows, each with the index of its problem's scene, padded to a power-of-two bucket so
  the call compiles for a handful of shapes. The arm, the scene(s) and the margins are arguments of
  that function, never closed-over constants, so a new scene or margin of the same capacity does not
  recompile. The host side of a round is array code over the popped nodes of *all* problems at once,
  the membership tests included; only the pops and pushes of the heaps (and a node two popped
  nodes reach in one round) run per node in Python.
  It checks only the neighbours that pass those tests and remembers nodes known free, so it does the
  least collision work: the right choice where collision arithmetic is the limit (the CPU).
* ``"device"``: the Open and Closed tables of each problem are fixed-capacity arrays (``1 +
  max_nodes · O`` slots: key, ``g``, ``h``, parent, push order, state) inside a jitted
  ``lax.while_loop``, vmapped over the problems: a round pops the best open slots by (f, h, push
  order) — the host heap's order —, tests every neighbour (node and edge samples) and pushes the new
  or improved ones, for every problem at once. The loop runs in a few calls (:data:`DEVICE_ROUNDS`
  popped nodes): between two, the finished searches are read out and the rest regrouped into a
  smaller batch, so the short searches do not step in lockstep with the ones that spend the whole
  budget. A handful of host round trips instead of one per round, at the price of testing every
  neighbour of every popped node: the right choice on a GPU, where a host round costs far more than
  the device's share of it.
  ``"auto"`` picks ``"device"`` on a GPU/TPU and ``"host"`` on the CPU (and for ``"full"`` neighbours).

The backends return the same statuses, popped-node counts and paths except where equal ``f`` values
tie differently in the device's float32 and the host's float64 (tested on recorded escapes).

Choices where the paper is vague (DESIGN §1):

* The lattice is anchored at each problem's ``q_from`` with spacing ``step`` rad; neighbours are the
  ``2n`` axis moves (``"axes"``) or all ``3^n − 1`` sign combinations (``"full"``).
* Eq. 13 writes ``h(n) = max[d(P_n, P_goal)]``; we use the Euclidean joint-space distance to the
  target, which is admissible and consistent for Euclidean step costs ``g``.
* A popped node within ``radius`` (∞-norm, with 1e-5 rad for the rounding of a lattice node one step
  from the target) may connect to the target.
* Edges are checked at ``edge_samples`` equally spaced interior points, the final segment to the
  (off-lattice) target densely (samples ≤ ``resolution`` rad apart). Sparse edge checks are only
  conservative with a clearance ``margin``: a joint-space gap ``δ`` moves any arm point by at most
  ``δ · Σᵢ rᵢ`` (``rᵢ`` = reach beyond joint i, ≈ 1.5 m for a UR5), so with the defaults (gap ≤
  0.0125 rad on an axis edge) a margin of ~0.02 m makes the lattice path free in a dense re-check.
* ``expansions_per_round > 1`` trades strict A* pop order for fewer host↔device round trips: the
  nodes popped in one round do not see each other's neighbours, so paths can be slightly longer than
  the lattice optimum.

Used alone, ``astar_batch(arm, scene, q_start, q_goal)`` is the paper's "joint-space A* only"
baseline: the whole problem is one escape from ``q_start`` to ``q_goal``. Its paths come as
[B, ``max_path``, n] device arrays; :func:`host_search` is the same search with numpy results and
the paths only as long as the longest (the planner reads them on the host).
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

from . import compiling, geometry
from ._checks import as_float_array, check_arm
from .compiling import jit
from .errors import ConfigError, InputError
from .kinematics import Arm
from .scene import Scene
from .sharding import take_rows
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
      backend: where the search runs. ``"host"``: per-problem heaps in Python, one batched collision
        call per round. ``"device"``: per-problem Open/Closed arrays of ``1 + max_nodes · O`` slots
        inside a jitted ``lax.while_loop`` (every problem advances one round per iteration), in a few
        calls with the unfinished searches regrouped between them (:data:`DEVICE_ROUNDS`).
        ``"auto"``: ``"device"`` on a GPU/TPU, ``"host"`` on the CPU and for ``neighbours="full"``
        (3^n − 1 = 728 neighbours per pop for n = 6: a round would compare ``E · 728`` keys with
        ``1 + max_nodes · 728`` slots per problem).
    """

    step: float = 0.1
    neighbours: str = "axes"
    edge_samples: int = 3
    goal_radius: float | None = None
    resolution: float = 0.02
    max_nodes: int = 3000
    max_path: int = 256
    expansions_per_round: int = 4
    min_bucket: int = 256
    chunk: int = 4096
    backend: str = "auto"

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
        if self.backend not in ("auto", "host", "device"):
            raise ConfigError(f"AStarConfig.backend must be 'auto', 'host' or 'device', got {self.backend!r}")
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

    def resolved_backend(self) -> str:
        """``backend`` with ``"auto"`` resolved for JAX's default device."""
        if self.backend != "auto":
            return self.backend
        return "host" if jax.default_backend() == "cpu" or self.neighbours == "full" else "device"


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
      n_device_calls: int, device calls made: one per round on the host backend, one per
        :data:`DEVICE_ROUNDS` step the slowest search reached (and the last) on the device backend.
    """

    path: Array
    n_waypoints: Array
    success: Array
    status: Array
    nodes_expanded: Array
    wall_time: Array
    n_device_calls: int


#: Slack of the goal-radius test, rad: a node exactly ``step`` from a target on the lattice sits at
#: 0.1 ± 1e-7 (float64) or ± 1e-6 (float32) and was missed by rounding (a test's wall escape popped 312
#: nodes instead of 137). Escapes to off-lattice temporary targets are unchanged (114 recorded table-top escapes).
_RADIUS_TOL = 1e-5

_TRACES = [0]  # incremented at trace time of _rows_free; tests pin "no recompile" with it


@jit(static_argnames=("n_chunks",))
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


#: Node codes of one host search are int64 below this (with room); a batch whose codes would pass it
#: (a fine lattice over wide joint ranges) codes its nodes as Python integers instead: the same search,
#: slower.
_CODE_LIMIT = 2**62


class _Nodes:
    """The host search's lattice nodes of every problem (private): one table, array code.

    A node is a problem's integer lattice key; its code packs the problem and the key into one integer
    (:meth:`codes`: int64, or Python integers past :data:`_CODE_LIMIT`), and a sorted array of the
    codes finds each node's row. Per row: the key, the best ``g`` so far, the parent row (-1 for a
    root), and three flags: Closed, known free ("good"), known in collision ("bad"). Rows are added,
    never removed, so a row number names a node for the whole search.

    ``lo`` [B, n]: each problem's smallest key within the joint limits, less one; ``span`` [n]: the
    number of keys per joint that covers every problem's keys within the limits.
    """

    def __init__(self, n: int, lo: np.ndarray, span: np.ndarray):
        per = int(np.prod(span.astype(object)))  # codes per problem (exact)
        self.dtype = np.int64 if len(lo) * per < _CODE_LIMIT else object
        self.lo, self.per = lo.astype(self.dtype), per
        self.stride = np.array([int(np.prod(span[j + 1 :].astype(object))) for j in range(n)], self.dtype)
        self.sorted_codes, self.sorted_rows = np.zeros(0, self.dtype), np.zeros(0, np.int64)
        self.size, cap = 0, 1024
        self.key = np.zeros((cap, n), np.int64)
        self.g, self.parent = np.full(cap, np.inf), np.full(cap, -1, np.int64)
        self.closed, self.good, self.bad = (np.zeros(cap, bool) for _ in range(3))

    def codes(self, b: np.ndarray, keys: np.ndarray) -> np.ndarray:
        """[...] codes of problems ``b`` [...] and keys [..., n] within the joint limits."""
        return b.astype(self.dtype) * self.per + ((keys.astype(self.dtype) - self.lo[b]) * self.stride).sum(-1)

    def find(self, codes: np.ndarray) -> np.ndarray:
        """Rows of ``codes`` (any shape), -1 where the node is new."""
        if not self.size:
            return np.full(codes.shape, -1, np.int64)
        i = np.minimum(np.searchsorted(self.sorted_codes, codes), self.size - 1)
        return np.where(self.sorted_codes[i] == codes, self.sorted_rows[i], -1)

    def add(self, codes: np.ndarray, keys: np.ndarray) -> np.ndarray:
        """Adds the nodes ``codes`` [k] (keys [k, n]), none of them in the table yet but some perhaps
        repeated; returns every entry's row.

        Sorting and merging by hand: ``np.unique`` and ``np.insert`` cost several times more for the
        few dozen nodes of a small round."""
        order = np.argsort(codes, kind="stable")
        s = codes[order]
        head = np.ones(len(s), bool)
        head[1:] = s[1:] != s[:-1]
        new = s[head]  # sorted, distinct
        group = np.cumsum(head) - 1
        rows = self.size + np.arange(len(new))
        if self.size + len(new) > len(self.g):  # grow the per-row arrays
            cap = max(2 * len(self.g), self.size + len(new))
            grow = lambda a, fill: np.concatenate([a, np.full((cap - len(a),) + a.shape[1:], fill, a.dtype)])
            self.key, self.g, self.parent = grow(self.key, 0), grow(self.g, np.inf), grow(self.parent, -1)
            self.closed, self.good, self.bad = grow(self.closed, False), grow(self.good, False), grow(self.bad, False)
        self.key[rows] = keys[order[head]]
        at = np.searchsorted(self.sorted_codes, new) + np.arange(len(new))  # their places in the merged order
        old = np.ones(self.size + len(new), bool)
        old[at] = False
        merged_codes, merged_rows = np.empty(len(old), self.dtype), np.empty(len(old), np.int64)
        merged_codes[at], merged_rows[at] = new, rows
        merged_codes[old], merged_rows[old] = self.sorted_codes, self.sorted_rows
        self.sorted_codes, self.sorted_rows = merged_codes, merged_rows
        self.size += len(new)
        out = np.empty(len(codes), np.int64)
        out[order] = rows[group]
        return out


@dataclasses.dataclass
class _Search:
    """Host state of one problem (private; mutated only by :func:`_host_run`'s loop): its Open table,
    a heap of ``(f, h, push order, node row)``; the nodes are in the run's :class:`_Nodes`."""

    b: int
    heap: list = dataclasses.field(default_factory=list)
    expanded: int = 0
    status: int = int(Status.NOT_RUN)
    done: bool = False
    goal: int = -1  # row of the popped node the target connects to
    finish_time: float = 0.0


def _validate(arm, scenes, q_from, q_target, margin, scene_index=None):
    check_arm(arm)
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
    if scene_index is None:
        if len(gz) > 1 or (len(gz) == 1 and gz[0] != B):
            raise InputError(f"scenes must be unbatched or batched with leading axis B = {B}, got batch shape {gz}")
    else:
        if len(gz) != 1:
            raise InputError(f"scene_index needs a batched scene (leading axis: the scenes indexed), got batch shape {gz}")
        idx = np.asarray(scene_index)
        if idx.shape != (B,) or not np.issubdtype(idx.dtype, np.integer):
            raise InputError(f"scene_index must be [{B}] integers (one scene per problem), got {idx.dtype} of shape {idx.shape}")
        if idx.min() < 0 or idx.max() >= gz[0]:  # (B >= 1 was checked above)
            raise InputError(f"scene_index values must lie in [0, {gz[0]}) (the scene batch), got {idx.min()} ... {idx.max()}")
        scene_index = idx.astype(np.int32)
    m = as_float_array(margin, "margin")
    if m.ndim > 1 or (m.ndim == 1 and m.shape[0] != B):
        raise InputError(f"margin must be a scalar or [{B}] m, got shape {m.shape}")
    return qs[0], qs[1], np.broadcast_to(m, (B,)).astype(np.float32), scene_index


def _offsets(n: int, kind: str) -> np.ndarray:
    if kind == "axes":
        eye = np.eye(n, dtype=np.int64)
        return np.concatenate([eye, -eye])
    offs = np.array(list(itertools.product((-1, 0, 1), repeat=n)), np.int64)
    return offs[np.any(offs != 0, axis=1)]


def _lattice_paths(keys: np.ndarray, length: np.ndarray, q0: np.ndarray, target: np.ndarray,
                   cfg: AStarConfig) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints of B lattice paths at once: path b is ``q0[b] + step · keys[b, :length[b]]`` (root to
    the goal node; [B, L, n] keys, ``length`` >= 1), plus ``target[b]`` where its last node is not on
    it. A path longer than ``cfg.max_path`` first has its collinear lattice moves merged (the same free
    point set). Returns [B, L + 1, n] paths (past its count a path's last row repeats) and [B] counts
    (above ``cfg.max_path``: the path does not fit)."""
    B, L, _ = keys.shape
    k = np.asarray(keys, np.int64)
    keep = np.arange(L) < length[:, None]
    merge = (length + 1 > cfg.max_path) & (length > 2)
    if merge.any():
        turn = np.ones((B, L), bool)  # node i (0 < i < length - 1) kept where the move changes there
        turn[:, 1:-1] = np.any(np.diff(k[:, 1:], axis=1) != np.diff(k[:, :-1], axis=1), axis=2)
        turn[np.arange(B), length - 1] = True
        keep &= ~merge[:, None] | turn
        k = np.take_along_axis(k, np.argsort(~keep, axis=1, kind="stable")[..., None], axis=1)
    count = keep.sum(axis=1)
    wide = np.concatenate([q0[:, None] + cfg.step * k, target[:, None]], axis=1)  # [B, L + 1, n]
    last = wide[np.arange(B), count - 1]
    add = np.flatnonzero(np.any(last != target, axis=1))  # the paths the target ends
    wide[add, count[add]] = target[add]
    count[add] += 1
    return np.take_along_axis(wide, np.minimum(np.arange(L + 1), count[:, None] - 1)[..., None], axis=1), count


def astar_batch(
    arm: Arm,
    scenes: Scene,
    q_from: Array,
    q_target: Array,
    *,
    config: AStarConfig = AStarConfig(),
    margin: Array | float = 0.0,
    scene_index: Array | None = None,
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
      scene_index: optional [B] ints: problem ``b`` searches in ``scenes[scene_index[b]]`` of a batched
        scene of any size. A planner escaping a subset of its problems passes its whole scene batch
        and the subset's indices: nothing is copied, and the host search's collision call keeps one
        scene shape for every subset (one compile per row bucket, not per subset size).

    Returns:
      :class:`AStarResult`.

    Raises:
      InputError: shapes not [B, n] with B >= 1, NaN/inf, scene batch size or margin shape not B,
        ``scene_index`` not [B] ints within the scene batch or given with an unbatched scene.

    Example:
      >>> res = astar_batch(arm, scene, q_stuck, q_temp, margin=0.02)   # escapes, [B, 6] each
      >>> res = astar_batch(arm, scene, q_start, q_goal)                # "joint-space A* alone" baseline
    """
    r = host_search(arm, scenes, q_from, q_target, config=config, margin=margin, scene_index=scene_index)
    path = np.take(r.path, np.minimum(np.arange(config.max_path), r.path.shape[1] - 1), axis=1)  # padded with the last row
    arrays = (path, r.n_waypoints, r.success, r.status, r.nodes_expanded, r.wall_time)
    return AStarResult(*map(jax.device_put, arrays), r.n_device_calls)  # device_put: jnp.asarray would compile a copy per shape


def host_search(arm, scenes, q_from, q_target, *, config: AStarConfig = AStarConfig(), margin=0.0, scene_index=None):
    """:func:`astar_batch` with an :class:`AStarResult` of numpy arrays on the host, its paths not
    padded to ``max_path`` but [B, L, n] with L the longest path's (the planner's escapes read them
    there; at B = 16,384 the padded [B, 256, n] paths and their copies to the device and back were a
    tenth of a second)."""
    t0 = time.perf_counter()
    q_from, q_target, margin, scene_index = _validate(arm, scenes, q_from, q_target, margin, scene_index)
    B = q_from.shape[0]
    backend = config.resolved_backend()
    if np.ndim(scenes.ground_z) == 1 and scene_index is None:  # one scene per problem
        scene_index = np.arange(B, dtype=np.int32)
        if backend == "host":  # padded to a power of two: few scene shapes, few compiles (the device run gathers its own)
            scenes = take_rows(scenes, np.minimum(np.arange(_next_pow2(B)), B - 1))
    search = _device_run if backend == "device" else _host_run
    status, keys, key_len, expanded, finish, n_calls = search(arm, scenes, scene_index, q_from, q_target, margin, config, t0)

    f = np.flatnonzero(status == Status.SUCCESS)
    n_wp, path = np.ones(B, np.int32), q_from[:, None]
    if len(f):
        p, c = _lattice_paths(keys[f, : key_len[f].max()], key_len[f], q_from[f], q_target[f], config)
        fits = c <= config.max_path
        status[f[~fits]] = Status.MAX_STEPS
        f, p, c = f[fits], p[fits], c[fits]
        if len(f):
            L = int(c.max())
            path = np.repeat(path, L, axis=1)
            path[f], n_wp[f] = p[:, :L], c
    return AStarResult(path.astype(np.float32), n_wp, status == Status.SUCCESS, status, np.asarray(expanded, np.int32),
                       np.asarray(finish, np.float32), n_calls)


def _host_run(arm, scenes, scene_index, q_from, q_target, margin, cfg: AStarConfig, t0: float):
    """The host search: per-problem heaps over one table of nodes (:class:`_Nodes`), one batched
    :func:`_rows_free` call per round (``scene_index``: [B] scene of each problem in a batched
    ``scenes``, None for one shared scene).

    Returns (status [B] int32, [B, L, n] lattice keys root→goal, [B] their counts (0 unless
    SUCCESS), nodes expanded [B], finish times [B] s, device calls).
    """
    B, n = q_from.shape
    lower, upper = np.asarray(arm.lower, float), np.asarray(arm.upper, float)
    anchor = np.clip(q_from, lower, upper)  # (a start outside the limits is never searched)
    lo = np.floor((lower - anchor) / cfg.step).astype(np.int64) - 1  # [B, n] key bounds within the limits
    hi = np.ceil((upper - anchor) / cfg.step).astype(np.int64) + 1
    span = (hi - lo + 1).max(0)  # [n] keys per joint that hold every problem's
    E = cfg.expansions_per_round
    offs = _offsets(n, cfg.neighbours)
    Es = cfg.edge_samples
    step_len = cfg.step * np.linalg.norm(offs, axis=1)
    t_edge = np.arange(1, Es + 1)[:, None] / (Es + 1)  # [E_s, 1]
    tie = itertools.count()
    nodes = _Nodes(n, lo, span)

    searches = [_Search(b) for b in range(B)]
    inside = lambda q: bool(np.all((q >= lower) & (q <= upper)))
    for s in searches:
        if not (inside(q_from[s.b]) and inside(q_target[s.b])):
            s.status, s.done = int(Status.OUT_OF_LIMITS), True
    active = [s for s in searches if not s.done]
    origin = np.zeros((len(active), n), np.int64)
    roots = nodes.add(nodes.codes(np.array([s.b for s in active], np.int64), origin), origin)
    nodes.g[roots] = 0.0
    for s, r in zip(active, roots.tolist()):
        h0 = float(np.linalg.norm(q_from[s.b] - q_target[s.b]))
        heapq.heappush(s.heap, (h0, h0, next(tie), r))

    n_calls, first = 0, True
    while active:
        rows, row_b = [], []  # blocks of [k, n] configurations and their problem index
        n_rows = [0]

        def add(q, b):
            """Appends rows q [k, n] of problem(s) b (one index, or [k]); returns the first row's index."""
            rows.append(q), row_b.append(np.broadcast_to(np.asarray(b, np.int32), (len(q),)))
            n_rows[0] += len(q)
            return n_rows[0] - len(q)

        # Pop: every active problem takes its best E open nodes (per-problem heaps, host).
        start_row, goals, popped, owner = {}, {}, [], []  # popped node rows and their search, in problem then pop order
        for s in active:
            start_row[s.b] = add(np.stack([q_from[s.b], q_target[s.b]]), s.b) if first else -1
            budget = min(E, cfg.max_nodes - s.expanded)
            while budget > 0 and s.heap:
                r = heapq.heappop(s.heap)[3]
                if nodes.closed[r]:
                    continue
                nodes.closed[r], budget, s.expanded = True, budget - 1, s.expanded + 1
                popped.append(r), owner.append(s)
        # Expand: the neighbours of every popped node of every problem as [M, O, n] arrays.
        pr = np.array(popped, np.int64)
        pb = np.array([s.b for s in owner], np.int64)
        K, g, q0, tg = nodes.key[pr], nodes.g[pr], q_from[pb], q_target[pb]
        q = q0 + cfg.step * K
        nk = K[:, None, :] + offs[None]
        nq = q0[:, None, :] + cfg.step * nk
        gn = g[:, None] + step_len[None]  # [M, O]
        for m in np.flatnonzero(np.max(np.abs(q - tg), axis=1) <= cfg.radius + _RADIUS_TOL):  # near the target: goal segment
            c = math.ceil(np.linalg.norm(q[m] - tg[m]) / cfg.resolution)
            t = np.arange(1, c)[:, None] / max(c, 1)
            r0 = add(q[m] + t * (tg[m] - q[m]), pb[m]) if c > 1 else n_rows[0]
            goals.setdefault(int(pb[m]), []).append((int(pr[m]), r0, n_rows[0]))
        # Candidates: neighbours inside the limits, not closed, not known bad, improving g; (m, o) order.
        ok_in = np.all((nq >= lower) & (nq <= upper), axis=2)
        cm, co = np.nonzero(ok_in)
        code = nodes.codes(pb[cm], nk[cm, co])
        row = nodes.find(code)
        known = row >= 0
        rk = np.maximum(row, 0)
        keep = ~(known & (nodes.closed[rk] | nodes.bad[rk])) & (gn[cm, co] < np.where(known, nodes.g[rk], np.inf) - 1e-12)
        cm, co, code, row, known = cm[keep], co[keep], code[keep], row[keep], known[keep]
        if not known.all():
            row[~known] = nodes.add(code[~known], nk[cm[~known], co[~known]])
        cb = pb[cm].astype(np.int32)
        unknown = ~nodes.good[row]  # nodes not yet known free get a row
        r_node = np.full(len(cm), -1)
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
            _rows_free(arm, scenes, q_rows, b_rows if scene_index is None else scene_index[b_rows],
                       np.asarray(margin[b_rows], np.float32), n_chunks=n_chunks)
        )
        n_calls += 1

        # Update: start/goal checks, then the candidates (known free/bad, then Open in pop order).
        now = time.perf_counter()
        for s in active:
            if first and not free[start_row[s.b] : start_row[s.b] + 2].all():
                bad_start = not free[start_row[s.b]]
                s.status = int(Status.START_IN_COLLISION if bad_start else Status.GOAL_IN_COLLISION)
                s.done, s.expanded = True, 0
            for r, r0, r1 in ([] if s.done else goals.get(s.b, [])):  # in pop order: the best popped goal wins
                if free[r0:r1].all():
                    s.status, s.done, s.goal = int(Status.SUCCESS), True, r
                    break
            if s.done:
                s.finish_time = now - t0
        live = ~np.array([s.done for s in owner], bool).reshape(-1)[cm]  # candidates of problems still searching (reshape: none popped)
        node_ok = np.where(r_node >= 0, free[np.maximum(r_node, 0)], True)
        tested = live & (r_node >= 0)
        nodes.bad[row[tested & ~node_ok]] = True
        nodes.good[row[tested & node_ok]] = True
        edge_ok = free[r_edge : r_edge + len(cm) * Es].reshape(len(cm), Es).all(1) if Es else np.ones(len(cm), bool)
        j_ok = np.flatnonzero(live & node_ok & edge_ok)
        d = nq[cm[j_ok], co[j_ok]] - tg[cm[j_ok]]
        h = np.sqrt(np.sum(d * d, axis=1))  # (for n <= 7 bit for bit the scalar norm of earlier versions; ties may break apart past it)
        gj = gn[cm[j_ok], co[j_ok]]
        rj = row[j_ok]
        # A node reached twice this round takes its pushes in candidate order, each one a strict
        # improvement on the last (the others are one push each: the filter above compared them).
        srt = np.sort(rj)
        again = srt[1:][srt[1:] == srt[:-1]]
        twice = np.isin(rj, again) if len(again) else np.zeros(len(rj), bool)  # nodes two popped nodes of one problem share
        once = np.flatnonzero(~twice)
        nodes.g[rj[once]], nodes.parent[rj[once]] = gj[once], pr[cm[j_ok[once]]]  # distinct rows
        push = ~twice
        for i in np.flatnonzero(twice).tolist():  # in candidate order, as the pushes
            r = int(rj[i])
            if gj[i] < nodes.g[r] - 1e-12:
                nodes.g[r], nodes.parent[r], push[i] = gj[i], pr[cm[j_ok[i]]], True
        i_push = np.flatnonzero(push)
        if len(i_push):
            rp = rj[i_push]
            heaps = [owner[m].heap for m in cm[j_ok[i_push]].tolist()]
            for hp, f, hh, r in zip(heaps, (gj[i_push] + h[i_push]).tolist(), h[i_push].tolist(), rp.tolist()):
                heapq.heappush(hp, (f, hh, next(tie), r))
        for s in (s for s in active if not s.done):
            while s.heap and nodes.closed[s.heap[0][3]]:
                heapq.heappop(s.heap)
            if not s.heap:
                s.status, s.done = int(Status.NO_ESCAPE), True
            elif s.expanded >= cfg.max_nodes:
                s.status, s.done = int(Status.MAX_STEPS), True
            if s.done:
                s.finish_time = now - t0
        first = False
        active = [s for s in active if not s.done]

    status = np.array([s.status for s in searches], np.int32)
    key_len, blocks = np.zeros(B, np.int64), []
    for s in searches:
        if s.status == Status.SUCCESS:
            blocks.append((np.array([s.b]), _lattice_keys(nodes, s.goal)[None]))
            key_len[s.b] = blocks[-1][1].shape[1]
    return status, _padded_keys(blocks, key_len, n), key_len, [s.expanded for s in searches], [s.finish_time for s in searches], n_calls


def _padded_keys(blocks: list, key_len: np.ndarray, n: int) -> np.ndarray:
    """[B, L, n] lattice keys (L the longest path's, >= 1; zeros past each one's ``key_len``) from
    blocks of (problems [k], their keys [k, l, n])."""
    keys = np.zeros((len(key_len), max(1, int(key_len.max(initial=0))), n), np.int64)
    for b, k in blocks:
        keys[b, : k.shape[1]] = k
    return keys


def _lattice_keys(nodes: _Nodes, goal: int) -> np.ndarray:
    """[L, n] keys of the lattice path root → ``goal`` (a node row), through the parent rows."""
    path = [goal]
    while nodes.parent[path[-1]] >= 0:
        path.append(int(nodes.parent[path[-1]]))
    return nodes.key[path[::-1]]


#: Popped nodes after which the device search reads out its finished problems and regroups the rest
#: into a smaller batch (:data:`DEVICE_LADDER`; then ``max_nodes``), instead of running every search in
#: lockstep with the slowest: escapes of 128 table-top problems popped a median of 9–21 nodes, while
#: a quarter of them spent the whole 200-node budget.
DEVICE_ROUNDS = (16, 32, 64, 128)

#: Padded batch sizes of the device search: the smallest ``floor · growth^k`` that holds the
#: searches (at first, and after each regrouping), at most the first call's power of two. Each
#: size is a compile of the search's program (~9 s on an H200), so a search regroups no smaller
#: than 256 rows, as the planner's stage subsets on an accelerator (:data:`jaxplan.batch.SUBSET_GROWTH`).
DEVICE_LADDER = {"floor": 256, "growth": 2}


def _device_rows(n: int, most: int | None = None) -> int:
    size = DEVICE_LADDER["floor"]
    while size < n:
        size *= DEVICE_LADDER["growth"]
    return size if most is None else min(size, most)


def _device_run(arm, scenes, scene_index, q_from, q_target, margin, cfg: AStarConfig, t0: float):
    """The device search for B problems padded to a power of two, each with its own scene (one gather
    of ``scenes`` at ``scene_index``) or one shared scene (``scene_index`` None), in calls of
    :data:`DEVICE_ROUNDS` popped nodes: after each, the finished searches are read out and the rest
    regrouped into the smallest size of :data:`DEVICE_LADDER` that holds them (the same searches as one call). Same
    returns as :func:`_host_run` (a problem's finish time is that of the call it finished in)."""
    B = len(q_from)
    cfg = dataclasses.replace(cfg, max_path=2, min_bucket=1, chunk=1, backend="device")  # only the search's knobs compile
    batched = scene_index is not None
    most = _next_pow2(B)
    rows = np.minimum(np.arange(_device_rows(B, most)), B - 1)  # padded rows repeat the last problem's, marked not live
    put = lambda x: jax.device_put(np.asarray(x, np.float32))
    scene = take_rows(scenes, scene_index[rows]) if batched else scenes
    per_row = (put(q_from[rows]), put(q_target[rows]), put(margin[rows]))  # q0, target, margin
    t = _device_init(arm, scene, *per_row, jax.device_put(np.arange(len(rows)) < B), cfg=cfg, scene_batched=batched)
    kw = {"cfg": cfg, "scene_batched": batched}
    smaller, size = [], _device_rows(1, most)
    while size < len(rows):  # the sizes the regrouped searches reach, compiled ahead (jaxplan.compiling)
        smaller.append(size)
        size = _device_rows(size + 1, most)
    compiling.compile_rows_ahead(_device_advance, (arm, scene, *per_row, t, jnp.int32(0)), kw,
                                 (False, batched, True, True, True, True, False), smaller)
    status, expanded, finish = np.zeros(B, np.int32), np.zeros(B, np.int64), np.zeros(B)
    key_len, blocks = np.zeros(B, np.int64), []  # [B] lattice path lengths; (problems, [k, l, n] root-to-goal keys)
    todo, pos, calls = np.arange(B), np.arange(B), 0  # unfinished problems and their rows
    for until in [u for u in DEVICE_ROUNDS if u < cfg.max_nodes] + [cfg.max_nodes]:
        args = (arm, scene, *per_row, t, jnp.int32(until))
        compiling.wait_ahead(_device_advance, args, kw)
        t, out = _device_advance(*args, **kw)
        st, ex, chain, on, done = (np.asarray(x) for x in out)
        calls += 1
        fin = done[pos]
        b, r = todo[fin], pos[fin]
        status[b], expanded[b], finish[b] = st[r], ex[r], time.perf_counter() - t0
        b, r = b[st[r] == Status.SUCCESS], r[st[r] == Status.SUCCESS]
        if len(b):  # the chain runs goal -> root, its first on[r].sum() entries: reversed
            c = on[r].sum(axis=1)
            blocks.append((b, chain[r[:, None], np.maximum(c[:, None] - 1 - np.arange(c.max()), 0)]))
            key_len[b] = c
        todo, pos = todo[~fin], pos[~fin]
        if not len(todo):
            break
        P = _device_rows(len(todo), most)
        if P < len(done):  # one gather of the unfinished rows, padded as above
            keep = pos[np.minimum(np.arange(P), len(pos) - 1)]
            if batched:
                t, per_row, scene = take_rows((t, per_row, scene), keep)
            else:
                t, per_row = take_rows((t, per_row), keep)
            pos = np.arange(len(todo))
    return status, _padded_keys(blocks, key_len, q_from.shape[1]), key_len, expanded, finish, calls


# ---------------------------------------------------------------------------------------------
# The same search on the device: fixed-capacity tables per problem inside one ``lax.while_loop``.

_EMPTY, _OPEN, _CLOSED, _BAD = 0, 1, 2, 3
_DEVICE_TRACES = [0]  # incremented at trace time of _device_search; tests pin "no recompile" with it


class _Tables(NamedTuple):
    """Open and Closed tables of one problem as arrays of ``C = 1 + max_nodes · O`` slots (private).

    A slot holds a lattice node (``key`` relative to the anchor), its ``g`` and ``h``, the slot of its
    parent, its push order (Open's tie-break, as the host heap's counter) and its state: empty, open,
    closed, or known in collision (a node's collision test is then never repeated).
    """

    key: Array  # [C, n] int32
    g: Array  # [C] float32
    h: Array  # [C]
    parent: Array  # [C] int32, -1 at the root
    order: Array  # [C] int32
    state: Array  # [C] int32: _EMPTY, _OPEN, _CLOSED, _BAD
    count: Array  # int32, slots used
    pushes: Array  # int32, pushes so far (the next push order)
    expanded: Array  # int32, nodes popped
    status: Array  # int32 Status
    done: Array  # bool
    goal: Array  # int32, slot of the popped node that connected to the target (-1 until then)


def _pop(t: _Tables, budget: Array, E: int) -> tuple[_Tables, Array, Array]:
    """Closes the open table's E best nodes by (f, h, push order), as the host heap pops them."""
    slots, valid = [], []
    state = t.state
    for e in range(E):
        is_open = state == _OPEN
        f = jnp.where(is_open, t.g + t.h, jnp.inf)
        tie = is_open & (f == jnp.min(f))
        tie &= t.h == jnp.min(jnp.where(tie, t.h, jnp.inf))
        slot = jnp.argmin(jnp.where(tie, t.order, jnp.iinfo(jnp.int32).max)).astype(jnp.int32)
        ok = jnp.any(is_open) & (e < budget)
        state = state.at[slot].set(jnp.where(ok, _CLOSED, state[slot]))
        slots.append(slot), valid.append(ok)
    slots, valid = jnp.stack(slots), jnp.stack(valid)
    return t._replace(state=state, expanded=t.expanded + valid.sum(dtype=jnp.int32)), slots, valid


def device_rows(cfg: AStarConfig, n: int) -> tuple[int, int, int]:
    """Per problem of the device backend, for n joints: (configurations a round checks, table slots,
    entries of a round's key lookup: each of its ``E · O`` neighbours against every slot)."""
    O = len(_offsets(n, cfg.neighbours))
    E = cfg.expansions_per_round
    slots = 1 + cfg.max_nodes * O
    return E * O * (1 + cfg.edge_samples) + E * (_goal_samples(cfg, n) - 1), slots, E * O * slots


def _goal_samples(cfg: AStarConfig, n: int) -> int:
    """Segments of the device backend's goal connection: as many as the farthest node within ``radius`` needs."""
    return max(2, math.ceil((cfg.radius + _RADIUS_TOL) * math.sqrt(n) / cfg.resolution))


def _pack(k: Array, max_nodes: int) -> Array:
    """Lattice keys [..., n] as [..., ⌈n/2⌉] int32 words of two 16-bit coordinates (half the words to
    compare in the Open/Closed lookup). Exact: a key is at most ``max_nodes + 1`` steps from the anchor."""
    if max_nodes + 1 >= 1 << 15:
        return k
    if k.shape[-1] % 2:
        k = jnp.concatenate([k, jnp.zeros_like(k[..., :1])], axis=-1)
    return (k[..., 0::2] & 0xFFFF) | (k[..., 1::2] << 16)


def _device_start(arm: Arm, scene: Scene, q0: Array, target: Array, margin: Array, live: Array, *, cfg: AStarConfig) -> _Tables:
    """One problem's tables before its first round: the root open, the start and target checked
    (limits, collisions); a problem not ``live`` (a padded row) starts done."""
    n = q0.shape[-1]
    C = 1 + cfg.max_nodes * len(_offsets(n, cfg.neighbours))
    ends = geometry.is_free(arm, scene, jnp.stack([q0, target]), margin)
    inside = geometry.within_limits(arm, jnp.stack([q0, target])).all()
    status0 = jnp.where(~inside, Status.OUT_OF_LIMITS, jnp.where(~ends[0], Status.START_IN_COLLISION,
                        jnp.where(~ends[1], Status.GOAL_IN_COLLISION, Status.NOT_RUN)))
    done0 = ~live | (status0 != Status.NOT_RUN)
    return _Tables(
        key=jnp.zeros((C, n), jnp.int32), g=jnp.zeros(C, jnp.float32),
        h=jnp.zeros(C, jnp.float32).at[0].set(jnp.linalg.norm(q0 - target)),
        parent=jnp.full(C, -1, jnp.int32), order=jnp.zeros(C, jnp.int32),
        state=jnp.zeros(C, jnp.int32).at[0].set(_OPEN), count=jnp.int32(1), pushes=jnp.int32(1),
        expanded=jnp.int32(0), status=jnp.where(live, status0, Status.NOT_RUN).astype(jnp.int32), done=done0,
        goal=jnp.int32(-1),
    )


def _device_search(arm: Arm, scene: Scene, q0: Array, target: Array, margin: Array, t: _Tables, until: Array, *, cfg: AStarConfig):
    """One problem's A* search (eq. 13) as a ``lax.while_loop`` of rounds, continued from the tables
    ``t`` until it finishes or has popped ``until`` nodes; vmapped by :func:`_device_advance`.

    Each round mirrors a host round: pop the ``expansions_per_round`` best open nodes, try the goal
    segment of those near the target (the first free one wins), test every neighbour of every popped
    node (node, edge samples) and push the ones that are new or improve ``g`` (among duplicates of the
    round, the lowest ``g``, then the first). The goal segment uses a fixed number of samples, as many
    as the farthest node within ``radius`` needs at ``resolution``, so it is at least as dense as the host's.
    A round depends on the problem's own tables only, so a search paused at ``until`` and continued
    runs the rounds of one uninterrupted search.

    Returns:
      The tables, and (status, nodes popped, the [N + 1, n] key chain from the connecting node back
      to the root, [N + 1] which chain entries are real, finished).
    """
    _DEVICE_TRACES[0] += 1
    n = q0.shape[-1]
    offs = _offsets(n, cfg.neighbours)
    O, E, Es, N = len(offs), cfg.expansions_per_round, cfg.edge_samples, cfg.max_nodes
    C = 1 + N * O
    step_len = jnp.asarray(cfg.step * np.linalg.norm(offs, axis=1), jnp.float32)
    offs = jnp.asarray(offs, jnp.int32)
    t_edge = jnp.arange(1, Es + 1, dtype=jnp.float32)[:, None] / (Es + 1)  # [Es, 1]
    c_goal = _goal_samples(cfg, n)
    t_goal = jnp.arange(1, c_goal, dtype=jnp.float32)[:, None] / c_goal  # [c_goal - 1, 1]
    eps = 1e-4 * cfg.step  # g ties: float32 sums of the same step lengths in other orders
    step = jnp.float32(cfg.step)
    at = lambda k: q0[None] + step * k.astype(jnp.float32)  # lattice keys [k, n] -> configurations

    def round_(t: _Tables) -> _Tables:
        t, slots, popped = _pop(t, N - t.expanded, E)
        pk = t.key[slots]  # [E, n]
        q = at(pk)
        # Goal segments of the popped nodes near the target, in pop order.
        near = popped & (jnp.max(jnp.abs(q - target[None]), axis=-1) <= cfg.radius + _RADIUS_TOL)
        seg = q[:, None] + t_goal[None] * (target[None] - q)[:, None]  # [E, c_goal - 1, n]
        # Neighbours of the popped nodes: [K = E·O] candidates in the host's (pop, offset) order.
        nk = (pk[:, None] + offs[None]).reshape(E * O, n)
        nq = at(nk)
        gn = (t.g[slots][:, None] + step_len[None]).reshape(-1)
        src = jnp.repeat(slots, O)
        cand = jnp.repeat(popped, O) & geometry.within_limits(arm, nq)
        match = jnp.all(_pack(t.key, N)[None] == _pack(nk, N)[:, None], axis=-1) & (t.state != _EMPTY)[None]  # [K, C]
        found = jnp.any(match, axis=1)
        fslot = jnp.argmax(match, axis=1).astype(jnp.int32)
        fstate, fg = t.state[fslot], t.g[fslot]
        cand &= ~(found & ((fstate == _CLOSED) | (fstate == _BAD)))
        cand &= ~(found & (gn >= fg - eps))
        qa = jnp.repeat(q, O, axis=0)
        edge = qa[:, None] + t_edge[None] * (nq - qa)[:, None]  # [K, Es, n]
        # One collision call for the round: goal segments, neighbour nodes, edge samples.
        K, G = E * O, E * (c_goal - 1)
        free = geometry.is_free(arm, scene, jnp.concatenate([seg.reshape(G, n), nq, edge.reshape(K * Es, n)]), margin)
        reach = near & free[:G].reshape(E, c_goal - 1).all(-1)
        hit = jnp.any(reach)
        node_ok = free[G : G + K]
        edge_ok = free[G + K :].reshape(K, Es).all(-1)
        push = cand & node_ok & edge_ok
        bad = cand & ~node_ok & ~found
        same = jnp.all(nk[:, None] == nk[None], axis=-1)  # [K, K]
        idx = jnp.arange(E * O)
        earlier = idx[None] < idx[:, None]  # [i, j]: j comes before i
        beaten = same & push[None] & ((gn[None] < gn[:, None] - eps) | ((jnp.abs(gn[None] - gn[:, None]) <= eps) & earlier))
        push &= ~jnp.any(beaten, axis=1)
        bad &= ~jnp.any(same & bad[None] & earlier, axis=1)
        new = (push & ~found) | bad
        slot = jnp.where(push & found, fslot, jnp.where(new, t.count + jnp.cumsum(new) - 1, C))
        order = t.pushes + jnp.cumsum(push) - 1
        keep = ~hit  # a round that reaches the target pushes nothing
        slot = jnp.where(keep, slot, C)
        put = lambda a, v: a.at[slot].set(v, mode="drop")
        t = t._replace(
            key=put(t.key, nk), g=put(t.g, gn), h=put(t.h, jnp.linalg.norm(nq - target[None], axis=-1)),
            parent=put(t.parent, src), order=put(t.order, order),
            state=put(t.state, jnp.where(push, _OPEN, _BAD)),
            count=t.count + jnp.where(keep, new.sum(dtype=jnp.int32), 0),
            pushes=t.pushes + jnp.where(keep, push.sum(dtype=jnp.int32), 0),
        )
        empty = ~jnp.any(t.state == _OPEN)
        status = jnp.where(hit, Status.SUCCESS, jnp.where(empty, Status.NO_ESCAPE,
                           jnp.where(t.expanded >= N, Status.MAX_STEPS, t.status)))
        return t._replace(status=status.astype(jnp.int32), done=hit | empty | (t.expanded >= N),
                          goal=jnp.where(hit, slots[jnp.argmax(reach)], -1))

    t = jax.lax.while_loop(lambda t: ~t.done & (t.expanded < until), round_, t)

    def walk(cur, _):  # goal -> root through the parent slots
        ok = cur >= 0
        c = jnp.maximum(cur, 0)
        return jnp.where(ok, t.parent[c], -1), (t.key[c], ok)

    _, (chain, on) = jax.lax.scan(walk, t.goal, None, length=N + 1)
    return t, (t.status, t.expanded, chain, on, t.done)


@jit(static_argnames=("cfg", "scene_batched"))
def _device_init(arm, scene, q0, target, margin, live, *, cfg: AStarConfig, scene_batched: bool):
    """:func:`_device_start` vmapped over problems (and their scenes when ``scene_batched``)."""
    one = functools.partial(_device_start, cfg=cfg)
    return jax.vmap(one, in_axes=(None, 0 if scene_batched else None, 0, 0, 0, 0))(arm, scene, q0, target, margin, live)


@jit(static_argnames=("cfg", "scene_batched"))
def _device_advance(arm, scene, q0, target, margin, t, until, *, cfg: AStarConfig, scene_batched: bool):
    """:func:`_device_search` vmapped over problems (and their scenes when ``scene_batched``)."""
    one = functools.partial(_device_search, cfg=cfg)
    return jax.vmap(one, in_axes=(None, 0 if scene_batched else None, 0, 0, 0, 0, None))(arm, scene, q0, target, margin, t, until)
