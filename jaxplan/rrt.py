"""Improved RRT-APF (IRRT) re-planner, paper §III.C, Fig. 7–8: an RRT whose sampling is biased by the field.

One problem, pure JAX, fixed buffers, explicit PRNG key; :func:`rrt_batch` vmaps it once. The tree is
``nodes [C, n]`` rad, ``parent [C]`` int32 (root 0 is its own parent) and a ``count``; a
``lax.while_loop`` grows it until a new node connects straight to the goal, or ``max_iters`` or the
capacity runs out.

The paper only says that for each sample "the nearest obstacle, random point effect area and random
effect intensity are calculated", so that new nodes are better "in path length and direction"
(Fig. 7). jaxplan reads that as three biases, all traced gains of :class:`RRTParams` (all zero =
plain RRT, :func:`plain_rrt_params`):

1. **Goal bias**: with probability ``goal_bias`` the sample is ``q_goal``.
2. **Random-point effect area**: a uniform sample whose nearest obstacle is closer than
   ``effect_radius`` m (``min_i d(link_i, C_obs)``, :func:`jaxplan.geometry.link_clearance`, over the
   links q can move) lies in that obstacle's effect area. It is pushed away along ``unit(∇_q d_i)`` by
   ``effect_strength · (1 − d_i/effect_radius)`` rad (full strength at contact, 0 at the edge), so
   fewer samples pile up on obstacle surfaces (the paper: plain RRT's "sampling points stay near
   obstacles").
3. **APF-guided extension**: ``q_new = q_near + min(step, ‖q_rand − q_near‖) · unit(u)``, with
   ``u = unit(q_rand − q_near) + w_att · unit(a) + w_rep · unit(−∇_q Σ_i U_rep(q_near))``. The
   attraction ``a`` is by default (``attraction="joint"``) the joint-space ``q_goal − q_near``: exact,
   free, and it sees the wrist roll that eq. 6's joint positions miss. ``attraction="workspace"``
   uses ``−∇_q Σ_i U_att(C_i)`` (eq. 6) instead. ``U_rep`` is eq. 11 (or eq. 7,
   ``repulsive="classic"``) with radius ``d0``. Every term is normalised, so ``k_a, k_r`` drop out
   and only the weights ``w_*`` matter.

The gradients in q of biases 2 and 3 are the chain rule through the joint axes: ``∂U/∂d`` of each
link's distances (autodiff of the potentials' scalar formulas) times their ``∇_q d``
(:func:`jaxplan.geometry.link_clearance_gradient`, :func:`jaxplan.kinematics.point_gradients`),
the values of ``jax.grad`` through the kinematics and every sphere without differentiating them. On
a 2-core CPU (one table-top tree, 600 passes, one process) that cut a pass 0.145 → 0.123 ms and its
loop body 289 → 224 kernels (the optimisation log in BENCHMARKS.md).

Every edge is checked densely: ``⌈‖Δ‖∞/resolution⌉`` evenly spaced samples, each
:func:`jaxplan.geometry.is_free` with ``margin``. The sample buffers are static
(:attr:`RRTConfig.edge_samples`), so a traced ``step`` above ``edge_samples · resolution`` is cut
to that. After each new node (and once, at pass 0, from the start) the straight segment to the goal
is tried if it is within ``connect_range`` (∞-norm, rad; also capped at ``connect_samples ·
resolution``). :func:`jaxplan.smoothing.motion_bound` gives the margin that makes a dense check a
certificate.

**Several extensions per pass** (``RRTConfig(extensions=K)``, K > 1; jaxplan's, not the paper's): a
pass draws K samples, biases and extends each from its own nearest node as above, checks the K edges
in one collision call and adds every free one; the straight connection is tried from the new node
nearest (∞-norm) to the other tree, so a pass checks ``K · edge_samples + connect_samples``
configurations. On 64 table-top trees (``experiments/17_rrt_extensions.py``, 1,500 passes) K = 1 /
4 / 16 solved 75 / 83 / 80 % with a median of 54 / 29 / 17 passes over the solved ones; on a 2-core
CPU a pass of one tree costs 0.16 / 0.26 / 0.66 ms and the batch 6.3 / 17 / 53 s, since there a pass
costs its rows. K > 1 is meant for machines where a pass costs its launches: on an H200 one tree's
pass costs 0.116 / 0.128 / 0.132 ms at K = 1 / 16 / 64 and ``plan`` one problem at a time took a
median of 201 / 147 / 124 ms (8 problems), though a batch whose failing trees run every pass is
slower at 1,500 passes. K = 1 grows the paper's one-sample tree; the planner's trees default to 16
extensions (:class:`jaxplan.PlannerConfig`: on the CPU the same batch time as 1,500 passes of one,
more problems solved), IRRT for 64 passes and the RRT-Connect fallback for 375.

**Bidirectional** (``RRTConfig(bidirectional=True)``, the RRT-Connect idea, Kuffner & LaValle 2000):
a second tree grows from the goal, the two taking turns (pass 1, 3, … the start tree, 2, 4, … the
goal tree), each drawn by its own field (attraction to the other tree's root, goal bias sampling
it). The straight connection is tried from each new node to the other tree's nearest node instead
of to the goal only, with the same samples, so a pass costs what it costs one tree. A goal whose
way out is narrow (a grasp pose inside a cage) is found from both ends. The connection is
RRT-Connect's CONNECT in one straight move: checked from the other tree's node toward the new one
and cut at ``connect_range``, its free prefix becomes a node of the other tree when the trees do
not meet. The single tree is the same loop with the goal tree left as its root, and a bidirectional
program runs it too: ``rrt_init(..., two_trees=False)`` (traced, per problem) grows exactly the
tree of a one-tree config, so IRRT and an RRT-Connect of the same buffers share one compilation.

Example:
  >>> from jaxplan.rrt import rrt, plain_rrt_params
  >>> res = rrt(arm, scene, q_start, q_goal, jax.random.key(0))        # IRRT
  >>> base = rrt(arm, scene, q_start, q_goal, jax.random.key(0), plain_rrt_params())
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import as_float_array, check_count
from .compiling import jit
from .errors import ConfigError, InputError
from .geometry import is_free, link_clearance_gradient, safe_norm, within_limits
from .kinematics import Arm, fk, joint_positions, point_gradients
from .potentials import REPULSIVE_FORMS, attractive_potential, repulsive_potential
from .scene import Scene
from .types import Status

Array = jax.Array

__all__ = ["RRTParams", "RRTConfig", "RRTResult", "plain_rrt_params", "rrt", "rrt_batch", "rrt_core"]

ATTRACTIONS = ("joint", "workspace")
_EPS = 1e-9


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["step", "goal_bias", "w_att", "w_rep", "effect_radius", "effect_strength", "resolution", "margin", "d0"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class RRTParams:
    """Traced knobs of the IRRT (pytree leaves: changing them never recompiles).

    Attributes:
      step: extension step, rad (2-norm in joint space); capped at ``edge_samples · resolution``.
      goal_bias: probability of sampling ``q_goal``, in [0, 1].
      w_att: weight of the attraction direction in the extension (bias 3).
      w_rep: weight of the eq. 11 repulsion direction in the extension (bias 3).
      effect_radius: obstacle effect area of a random point, m of link clearance (bias 2).
      effect_strength: largest push of a random point out of the effect area, rad (bias 2).
      resolution: largest joint change between dense collision samples (∞-norm), rad.
      margin: required clearance at every checked configuration, m (≥ 0).
      d0: repulsive radius of eq. 11 / 7 used for ``U_rep``, m.

    Leaves may be Python floats or arrays; :func:`rrt_batch` also takes [B] leaves (one per problem).
    """

    step: Any = 0.3
    goal_bias: Any = 0.2
    w_att: Any = 1.0
    w_rep: Any = 0.5
    effect_radius: Any = 0.08
    effect_strength: Any = 0.3
    resolution: Any = 0.05
    margin: Any = 0.01
    d0: Any = 0.15

    def replace(self, **kw) -> RRTParams:
        """Returns a copy with fields replaced."""
        return dataclasses.replace(self, **kw)


def plain_rrt_params(**kw) -> RRTParams:
    """The paper's plain-RRT baseline: every bias (goal, attraction, repulsion, effect area) zero."""
    return RRTParams(**{"goal_bias": 0.0, "w_att": 0.0, "w_rep": 0.0, "effect_strength": 0.0, **kw})


@dataclasses.dataclass(frozen=True)
class RRTConfig:
    """Static (shape-setting) configuration; a change recompiles.

    Attributes:
      capacity: tree buffer size C (nodes, root included).
      max_iters: iteration budget (one sample per iteration).
      max_path: waypoint capacity W of the returned path.
      max_step: largest ``step`` the edge buffer is sized for, rad.
      connect_range: largest ∞-norm distance to the goal at which a straight connection is tried, rad.
      min_resolution: smallest ``resolution`` the buffers are sized for, rad (the host wrappers reject
        a finer one). Every buffer entry is checked under ``vmap`` whether it is needed or not, so
        the default matches :class:`RRTParams`' default ``resolution``: 10 edge + 30 connection
        samples per pass instead of 20 + 60 (same trees, half the collision work).
      attraction: ``"joint"`` (``q_goal − q``) or ``"workspace"`` (−∇ eq. 6).
      repulsive: one of :data:`jaxplan.potentials.REPULSIVE_FORMS` (eq. 11 continuous / as printed, eq. 7).
      bidirectional: grow a second tree from the goal, in turns with the start tree (module docstring).
      extensions: samples drawn and extended per pass, K (module docstring, "Several extensions per
        pass"). 1 is the paper's IRRT; K > 1 checks K edges in one collision call, which costs a GPU
        little more than one, and needs fewer passes.
    """

    capacity: int = 2048
    max_iters: int = 4096
    max_path: int = 256
    max_step: float = 0.5
    connect_range: float = 1.5
    min_resolution: float = 0.05
    attraction: str = "joint"
    repulsive: str = "improved"
    bidirectional: bool = False
    extensions: int = 1

    def __post_init__(self):
        for name, lo in (("capacity", 2), ("max_iters", 1), ("max_path", 2), ("extensions", 1)):
            check_count(getattr(self, name), f"RRTConfig.{name}", lo, ConfigError)
        for name in ("max_step", "connect_range", "min_resolution"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"RRTConfig.{name} must be a finite float > 0, got {v!r}")
        if self.attraction not in ATTRACTIONS:
            raise ConfigError(f"RRTConfig.attraction must be one of {ATTRACTIONS}, got {self.attraction!r}")
        if self.repulsive not in REPULSIVE_FORMS:
            raise ConfigError(f"RRTConfig.repulsive must be one of {REPULSIVE_FORMS}, got {self.repulsive!r}")
        if not isinstance(self.bidirectional, bool):
            raise ConfigError(f"RRTConfig.bidirectional must be a bool, got {self.bidirectional!r}")

    @property
    def edge_samples(self) -> int:
        """Static samples per tree edge: ``⌈max_step / min_resolution⌉``."""
        return max(1, math.ceil(self.max_step / self.min_resolution - 1e-9))

    @property
    def connect_samples(self) -> int:
        """Static samples of the goal connection: ``⌈connect_range / min_resolution⌉``."""
        return max(1, math.ceil(self.connect_range / self.min_resolution - 1e-9))

    @property
    def rows_per_pass(self) -> int:
        """Configurations one pass checks: ``extensions · edge_samples + connect_samples``."""
        return self.extensions * self.edge_samples + self.connect_samples


class RRTResult(NamedTuple):
    """Result of :func:`rrt` (leading axis B for :func:`rrt_batch`).

    Attributes:
      path: [W, n] rad, start → goal; entries at/after ``n_waypoints`` repeat ``q_goal``
        (on failure every entry is ``q_goal`` and ``n_waypoints`` is 0).
      n_waypoints: [] int32.
      success: [] bool.
      status: [] int32 :class:`jaxplan.types.Status` (SUCCESS, RRT_FAILED, START_IN_COLLISION,
        GOAL_IN_COLLISION, OUT_OF_LIMITS).
      iterations: [] int32, loop passes (pass 0 only tries the straight start → goal segment).
      tree_size: [] int32, nodes in the tree (root included; both trees when bidirectional).

    A tree that reaches the goal along a chain longer than ``max_path`` waypoints reads RRT_FAILED.
    """

    path: Array
    n_waypoints: Array
    success: Array
    status: Array
    iterations: Array
    tree_size: Array


class _Carry(NamedTuple):
    """Loop state: key (fixed; pass i draws from ``fold_in(key, i)``), nodes [C, n], parent [C], side [C]
    (0: start tree rooted at node 0, 1: goal tree rooted at node 1), count, pass, done (trees joined),
    last [2] (the joined nodes: start side, goal side), q_rand [K, n] (this pass's samples, biased in
    the pass before: see :func:`rrt_grow`)."""

    key: Array
    nodes: Array
    parent: Array
    side: Array
    count: Array
    it: Array
    done: Array
    last: Array
    q_rand: Array


def _unit(x: Array) -> Array:
    """x / ‖x‖ over the last axis, 0 for a (near-)zero vector."""
    n = jnp.sqrt(jnp.sum(x * x, -1, keepdims=True))
    return jnp.where(n > _EPS, x / jnp.maximum(n, _EPS), 0.0)


def _segment_points(qa: Array, qb: Array, res: Array, k_max: int) -> Array:
    """[k_max, n]: ``⌈‖qb − qa‖∞/res⌉`` (≤ k_max) evenly spaced points of qa→qb, qa excluded, qb repeated."""
    span = jnp.max(jnp.abs(qb - qa))
    k_need = jnp.clip(jnp.ceil(span / res), 1.0, float(k_max))
    t = jnp.minimum(jnp.arange(1, k_max + 1, dtype=qa.dtype), k_need) / k_need
    return qa[None, :] + t[:, None] * (qb - qa)[None, :]


def _moving_clearance(arm: Arm, scene: Scene, q: Array) -> tuple[Array, Array, Array]:
    """FK frames, link clearance d [..., n] m and its gradient J [..., n, n] of links 1 … n at q [..., n]
    (link 0, the base, never moves): what biases 2 and 3 need, one pass for a whole batch of q."""
    frames = fk(arm, q)
    d, J = link_clearance_gradient(arm, scene, q, frames)
    return frames, d[..., 1:], J[..., 1:, :]


def _effect_push(arm: Arm, scene: Scene, q: Array, p: RRTParams, clearance: tuple[Array, Array] | None = None) -> Array:
    """Bias 2: a sample inside its nearest obstacle's effect area is pushed away from it, [n] rad.

    "Nearest" is over the links whose clearance changes with q (the Jacobian row is non-zero): the
    base, or a shoulder turning about its own axis above the ground, cannot move away and is skipped.
    ``clearance`` (d, J of :func:`_moving_clearance` at q) may be passed in when computed with other rows.
    """
    d, J = _moving_clearance(arm, scene, q)[1:] if clearance is None else clearance  # [n], [n, n]
    d = jnp.where(jnp.sum(J * J, -1) > 1e-12, d, jnp.inf)
    i = jnp.argmin(d)
    depth = 1.0 - jnp.clip(d[i] / jnp.maximum(p.effect_radius, _EPS), 0.0, 1.0)  # 1 at contact, 0 at the edge
    push = jnp.where(d[i] < p.effect_radius, p.effect_strength * depth, 0.0)
    return jnp.clip(q + push * _unit(J[i]), arm.lower.astype(q.dtype), arm.upper.astype(q.dtype))


def _field_directions(
    arm: Arm, scene: Scene, q: Array, q_goal: Array, p: RRTParams, config: RRTConfig, C_goal: Array | None = None,
    clearance: tuple[Array, Array, Array] | None = None,
):
    """Bias 3: unit attraction and repulsion directions at q, each [n] (0 where the field is flat).

    Repulsion is ``−∇_q Σ_i U_rep`` (eq. 11, or eq. 7) with ``k_r = 1``; workspace attraction is
    ``−∇_q Σ_i U_att`` (eq. 6) with ``k_a = 1`` — one FK/distance pass and one gradient for both.
    ``C_goal`` [n, 3] m (the joints at q_goal) may be passed in to keep its FK out of the loop, and
    ``clearance`` (:func:`_moving_clearance` at q) when computed with other rows.
    """
    C_goal = joint_positions(arm, q_goal) if C_goal is None else C_goal
    n = arm.n_joints
    frames, d_obs, J_obs = _moving_clearance(arm, scene, q) if clearance is None else clearance  # [n], [n, n]: link i's body
    C = frames[1:-1, :3, 3]  # [n, 3] the joints C_i (on their own axes)
    d_goal = safe_norm(C - C_goal)  # [n]
    J_goal = point_gradients(arm, frames, C, jnp.arange(1, n + 1), jax.grad(lambda x: jnp.sum(safe_norm(x)))(C - C_goal))  # ∇_q d_goal_i
    chain = lambda dU_obs, dU_goal: jnp.sum(dU_obs[:, None] * J_obs + dU_goal[:, None] * J_goal, 0)  # Σ_i ∂U/∂d · ∇_q d
    g_rep = chain(*jax.grad(lambda a, b: jnp.sum(repulsive_potential(a, b, 1.0, p.d0, form=config.repulsive)), (0, 1))(d_obs, d_goal))
    if config.attraction == "joint":
        return _unit(q_goal - q), _unit(-g_rep)
    g_att = chain(jnp.zeros_like(d_obs), jax.grad(lambda b: jnp.sum(attractive_potential(b, 1.0)))(d_goal))
    return _unit(-g_att), _unit(-g_rep)


class RRTState(NamedTuple):
    """Resumable IRRT state of one problem: the loop carry, the input checks and whether the goal
    tree grows (``two_trees``, [] bool; always False under a one-tree config)."""

    carry: _Carry
    in_limits: Array
    start_ok: Array
    goal_ok: Array
    two_trees: Array


def _derived(params: RRTParams, config: RRTConfig, dtype) -> tuple[RRTParams, Array, Array]:
    p = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    step = jnp.minimum(p.step, config.edge_samples * p.resolution)  # keeps the edge check dense
    reach = jnp.minimum(config.connect_range, config.connect_samples * p.resolution)
    return p, step, reach


def rrt_init(
    arm: Arm, scene: Scene, q_start: Array, q_goal: Array, key: Array, params: RRTParams, config: RRTConfig,
    two_trees: Array | bool | None = None,
) -> RRTState:
    """The state before pass 0: the start tree's root (node 0) and the goal tree's (node 1); start/goal checked.

    ``two_trees`` ([] bool, traced; default ``config.bidirectional``): whether the goal tree grows. Under
    a bidirectional config, False grows the single tree of the one-tree config with the same key, so
    one compiled program serves both; a one-tree config grows one tree whatever it says.
    """
    n, C = arm.n_joints, config.capacity
    dtype = q_start.dtype
    p, _, _ = _derived(params, config, dtype)
    in_limits = within_limits(arm, q_start) & within_limits(arm, q_goal)
    start_ok, goal_ok = is_free(arm, scene, jnp.stack([q_start, q_goal]), p.margin)
    nodes0 = jnp.broadcast_to(q_start, (C, n)).astype(dtype).at[1].set(q_goal.astype(dtype))
    roots = jnp.zeros(C, jnp.int32).at[1].set(1)  # each root is its own parent; node 1 is the goal side
    zero = jnp.array(0, jnp.int32)
    q_rand0 = jnp.broadcast_to(q_goal, (config.extensions, n)).astype(dtype)  # pass 0 samples nothing
    carry = _Carry(key, nodes0, roots, roots, zero + 2, zero, jnp.array(False), jnp.array([0, 1], jnp.int32), q_rand0)
    two = config.bidirectional if two_trees is None else two_trees
    return RRTState(carry, in_limits, start_ok, goal_ok, jnp.asarray(two, bool) & config.bidirectional)


def rrt_running(state: RRTState, config: RRTConfig) -> Array:
    """[] bool: the tree may still grow (inputs valid, goal not reached, budget and capacity left)."""
    c = state.carry
    return state.start_ok & state.goal_ok & ~c.done & (c.it < config.max_iters) & (c.count < config.capacity)


def rrt_grow(
    arm: Arm, scene: Scene, q_start: Array, q_goal: Array, params: RRTParams, config: RRTConfig, state: RRTState,
    until: Array | int | None = None,
) -> RRTState:
    """Grows the tree until it reaches the goal, its budget or capacity runs out, or pass ``until``.

    Growing in several calls (``until`` = 64, then 256, ...) gives exactly the tree of one call:
    the host can set aside the problems already solved between calls instead of running them in
    lockstep with the slowest (:func:`jaxplan.batch.plan_batch` does).

    A pass draws and biases (bias 1, 2) the samples of the next pass: they depend on no node, so their
    clearance gradients go into one :func:`_moving_clearance` call with those of this pass's nearest
    nodes (bias 3) — one chain of kernels for both biases, where a pass costs its kernel launches.
    """
    n = arm.n_joints
    dtype = q_start.dtype
    p, step, reach = _derived(params, config, dtype)
    lo, hi = arm.lower.astype(dtype), arm.upper.astype(dtype)
    k_edge, k_conn, K = config.edge_samples, config.connect_samples, config.extensions
    C_root = jnp.stack([joint_positions(arm, q_goal), joint_positions(arm, q_start)])  # [2, n, 3]: each tree's target, loop-invariant
    until = config.max_iters if until is None else until
    two = state.two_trees

    def side_and_target(it: Array) -> tuple[Array, Array]:  # the side pass it grows, and the other tree's root (goal bias, attraction)
        s = jnp.where(two, (it + 1) % 2, 0)
        return s, jnp.where(s == 0, q_goal, q_start)

    def sample(it: Array, q_unif: Array, use_goal: Array, d: Array, J: Array) -> Array:  # pass it's [K, n] samples: biases 1, 2
        target = side_and_target(it)[1]
        pushed = jax.vmap(lambda q, d, J: _effect_push(arm, scene, q, p, (d, J)))(q_unif, d, J)
        return jnp.where(use_goal[:, None], target[None], pushed)

    def body(c: _Carry) -> _Carry:
        s, target = side_and_target(c.it)
        q_rand = c.q_rand
        i_near = jax.vmap(lambda q: _nearest(c.nodes, c.count, c.side == s, q))(q_rand)  # [K]
        q_near = c.nodes[i_near]
        draws = jax.random.uniform(jax.random.fold_in(c.key, c.it + 1), (K, n + 1), dtype)  # the next pass's
        q_unif, use_goal = lo[None] + draws[:, :n] * (hi - lo)[None], draws[:, n] < p.goal_bias
        frames, d, J = _moving_clearance(arm, scene, jnp.concatenate([q_near, q_unif]))  # [2K, ...]: both biases, one call
        att, rep = jax.vmap(lambda q, f, d_, J_: _field_directions(arm, scene, q, target, p, config, C_root[s], (f, d_, J_)))(
            q_near, frames[:K], d[:K], J[:K])
        diff = q_rand - q_near
        u = _unit(_unit(diff) + p.w_att * att + p.w_rep * rep)
        q_new = jnp.clip(q_near + jnp.minimum(step, jnp.sqrt(jnp.sum(diff * diff, -1, keepdims=True))) * u, lo[None], hi[None])  # [K, n]
        first = c.it == 0  # iteration 0 only tries the straight start -> goal segment
        if config.bidirectional:  # each new node's nearest in the other tree (the goal root for a single tree)
            j_all = jnp.where(two, jax.vmap(lambda q: _nearest(c.nodes, c.count, c.side != s, q))(q_new), 1)
        else:
            j_all = jnp.ones(K, jnp.int32)
        cand = jnp.argmin(jnp.max(jnp.abs(q_new - c.nodes[j_all]), -1)) if K > 1 else 0  # the extension that tries to connect
        q_from = jnp.where(first, q_start, q_new[cand])
        j = jnp.where(first, 1, j_all[cand])
        q_j = c.nodes[j]
        if config.bidirectional:  # from the other tree's node toward q_from, cut at reach: its free prefix is a move of that tree
            gap = jnp.max(jnp.abs(q_from - q_j))
            conn = jnp.where(two, _segment_points(q_j, q_j + jnp.minimum(1.0, reach / jnp.maximum(gap, _EPS)) * (q_from - q_j), p.resolution, k_conn),
                             _segment_points(q_from, q_j, p.resolution, k_conn))  # one tree: the samples of the one-tree config
        else:  # a single tree: the other side is the goal root alone
            conn = _segment_points(q_from, q_j, p.resolution, k_conn)
        edges = jax.vmap(lambda a, b: _segment_points(a, b, p.resolution, k_edge))(q_near, q_new)  # [K, k_edge, n]
        free = is_free(arm, scene, jnp.concatenate([edges.reshape(K * k_edge, n), conn]), p.margin)
        free_conn = free[K * k_edge:]
        ok = ~first & (jnp.max(jnp.abs(q_new - q_near), -1) > 1e-6) & jnp.all(free[: K * k_edge].reshape(K, k_edge), -1)
        at = c.count + jnp.cumsum(ok.astype(jnp.int32)) - 1  # the new nodes' indices, in order
        ok = ok & (at < config.capacity)  # count < C by the loop condition, so K = 1 always fits
        at = jnp.where(ok, at, config.capacity)  # out of range: dropped
        done = (ok[cand] | first) & (jnp.max(jnp.abs(q_j - q_from)) <= reach) & jnp.all(free_conn)
        nodes = c.nodes.at[at].set(q_new, mode="drop")
        parent = c.parent.at[at].set(i_near, mode="drop")
        side = c.side.at[at].set(s, mode="drop")
        count = c.count + jnp.sum(ok, dtype=jnp.int32)
        if config.bidirectional:  # RRT-Connect's CONNECT, one straight move: the other tree keeps the free prefix
            k_free = jnp.where(jnp.all(free_conn), k_conn, jnp.argmin(free_conn))  # leading free samples
            q_pre = conn[jnp.maximum(k_free - 1, 0)]
            grow = two & ok[cand] & ~done & (k_free > 0) & (count < config.capacity) & (jnp.max(jnp.abs(q_pre - q_j)) > 1e-6)
            nodes = nodes.at[count].set(jnp.where(grow, q_pre, nodes[count]))
            parent = parent.at[count].set(jnp.where(grow, j, parent[count]))
            side = side.at[count].set(jnp.where(grow, 1 - s, side[count]))
            count = count + grow.astype(jnp.int32)
        new = jnp.where(first, 0, at[cand])  # pass 0 joins the start root itself to the goal root
        last = jnp.where(done, jnp.where(first | (s == 0), jnp.stack([new, j]), jnp.stack([j, new])), c.last)
        return _Carry(c.key, nodes, parent, side, count, c.it + 1, done, last, sample(c.it + 1, q_unif, use_goal, d[K:], J[K:]))

    def cond(c: _Carry) -> Array:
        return rrt_running(state._replace(carry=c), config) & (c.it < until)

    return state._replace(carry=jax.lax.while_loop(cond, body, state.carry))


def rrt_result(state: RRTState, q_goal: Array, config: RRTConfig) -> RRTResult:
    """The :class:`RRTResult` of grown trees: start root → joined node of the start tree, then the goal
    tree's joined node → goal root (just the goal for a single tree), padded with the goal."""
    c, W, n = state.carry, config.max_path, q_goal.shape[-1]

    def chain(last: Array, root: int):  # [W] node indices walking parents from last (a root is its own parent)
        _, ch = jax.lax.scan(lambda i, _: (c.parent[i], i), last, None, length=W)
        at_root = ch == root
        return ch, jnp.any(at_root), jnp.argmax(at_root).astype(jnp.int32) + 1  # chain, reaches root, nodes on it

    ch0, fit0, d0 = chain(c.last[0], 0)
    ch1, fit1, d1 = chain(c.last[1], 1)
    dup = jnp.all(c.nodes[c.last[0]] == c.nodes[c.last[1]]).astype(jnp.int32)  # joined exactly (a goal sample landed): once
    total = d0 + d1 - dup
    j = jnp.arange(W, dtype=jnp.int32)
    src = jnp.where(j < d0, ch0[jnp.clip(d0 - 1 - j, 0, W - 1)], ch1[jnp.clip(j - d0 + dup, 0, W - 1)])
    success = c.done & fit0 & fit1 & (total <= W)
    path = jnp.where((j < total)[:, None] & success, c.nodes[src], q_goal[None, :])
    n_wp = jnp.where(success, total, 0)
    assert path.shape == (W, n)
    status = jnp.select(
        [~state.in_limits, ~state.start_ok, ~state.goal_ok, success],
        [Status.OUT_OF_LIMITS, Status.START_IN_COLLISION, Status.GOAL_IN_COLLISION, Status.SUCCESS],
        Status.RRT_FAILED,
    ).astype(jnp.int32)
    return RRTResult(path, n_wp.astype(jnp.int32), success, status, c.it, c.count - 1 + state.two_trees.astype(jnp.int32))  # a lone goal root is no tree


def rrt_core(
    arm: Arm, scene: Scene, q_start: Array, q_goal: Array, key: Array, params: RRTParams, config: RRTConfig
) -> RRTResult:
    """Traceable IRRT for one problem, no host checks (for composition under jit/vmap; see :func:`rrt`)."""
    state = rrt_init(arm, scene, q_start, q_goal, key, params, config)
    state = rrt_grow(arm, scene, q_start, q_goal, params, config, state)
    return rrt_result(state, q_goal, config)


def _nearest(nodes: Array, count: Array, mask: Array, q: Array) -> Array:
    """[] int32 index of the node nearest to q (2-norm) among the first ``count`` with ``mask`` (one tree), brute force."""
    d2 = jnp.where((jnp.arange(nodes.shape[0]) < count) & mask, jnp.sum((nodes - q[None, :]) ** 2, -1), jnp.inf)
    return jnp.argmin(d2).astype(jnp.int32)


_rrt_jit = jit(rrt_core, static_argnames=("config",))


@jit(static_argnames=("config", "scene_batched"))
def _rrt_batch_jit(arm, scene, q_starts, q_goals, key, params, config, scene_batched):
    keys = jax.random.split(key, q_starts.shape[0])
    f = functools.partial(rrt_core, config=config)
    return jax.vmap(f, in_axes=(None, 0 if scene_batched else None, 0, 0, 0, 0))(arm, scene, q_starts, q_goals, keys, params)


# ---------------------------------------------------------------------------------------------
# Host wrappers: validate, convert, call the jitted core (STYLE §7, §11).

_PARAM_RANGES = {  # field -> (lower bound, strict, upper bound)
    "step": (0.0, True, None), "goal_bias": (0.0, False, 1.0), "w_att": (0.0, False, None),
    "w_rep": (0.0, False, None), "effect_radius": (0.0, False, None), "effect_strength": (0.0, False, None),
    "resolution": (0.0, True, None), "margin": (0.0, False, None), "d0": (0.0, True, None),
}  # fmt: skip


def _check(arm: Any, scene: Any, config: Any, key: Any, scene_ndim: int) -> Array:
    """Checks types and the scene's batch rank; returns the key as a typed key."""
    for name, v, cls in (("arm", arm, Arm), ("scene", scene, Scene), ("config", config, RRTConfig)):
        if not isinstance(v, cls):
            raise InputError(f"{name} must be a jaxplan {cls.__name__}, got {type(v).__name__}")
    if scene.ground_z.ndim > scene_ndim:
        allowed = "unbatched" + " or batched over one axis" * scene_ndim
        raise InputError(f"scene must be {allowed}, got ground_z shape {scene.ground_z.shape}")
    try:
        key = jnp.asarray(key)
    except TypeError as e:
        raise InputError(f"key must be a jax.random.key or PRNGKey, got {type(key).__name__}: {e}") from None
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) and key.shape == ():
        return key
    if key.dtype == jnp.uint32 and key.shape == (2,):
        return jax.random.wrap_key_data(key)
    raise InputError(f"key must be one jax.random.key or PRNGKey, got dtype {key.dtype} shape {key.shape}")


def _check_params(params: Any, batch: int | None, config: RRTConfig | None = None) -> RRTParams:
    """Validates ranges (and, with ``config``, ``resolution >= config.min_resolution``); returns
    default-float leaves of shape () (or [B] broadcast when batch is set)."""
    if not isinstance(params, RRTParams):
        raise InputError(f"params must be an RRTParams, got {type(params).__name__}")
    out = {}
    for name, (lo, strict, hi) in _PARAM_RANGES.items():
        a = as_float_array(getattr(params, name), f"params.{name}")
        if a.shape != () and (batch is None or a.shape != (batch,)):
            raise InputError(f"params.{name} must have shape (){'' if batch is None else f' or ({batch},)'}, got {a.shape}")
        bad = ((a <= lo) if strict else (a < lo)) | (a > hi if hi is not None else False)
        if np.any(bad):
            allowed = f"{'>' if strict else '>='} {lo}" + (f" and <= {hi}" if hi is not None else "")
            raise InputError(f"params.{name} must be {allowed}, got {np.ravel(a)[np.ravel(bad)][0]}")
        if name == "resolution" and config is not None and np.any(a < config.min_resolution - 1e-12):
            raise InputError(f"params.resolution = {np.min(a)} rad is finer than RRTConfig.min_resolution = {config.min_resolution} "
                             "rad, which sizes the sample buffers; pass an RRTConfig with min_resolution <= resolution")
        out[name] = np.asarray(a if batch is None else np.broadcast_to(a, (batch,)), jnp.result_type(float))
    return RRTParams(**out)


def _check_q(q: Any, name: str, shape: tuple[int, ...]) -> Array:
    a = as_float_array(q, name)
    if a.shape != shape:
        raise InputError(f"{name} must have shape {list(shape)}, got {list(a.shape)}")
    return jnp.asarray(a, jnp.result_type(float))


def rrt(
    arm: Arm, scene: Scene, q_start: Any, q_goal: Any, key: Any, params: RRTParams = RRTParams(), *,
    config: RRTConfig = RRTConfig(),
) -> RRTResult:
    """Plans one problem with the improved RRT-APF of §III.C (Fig. 7–8); see the module docstring.

    Args:
      arm: the arm. scene: an unbatched scene.
      q_start, q_goal: [n] rad.
      key: a ``jax.random.key`` (or legacy ``PRNGKey``); the same key gives the same tree.
      params: traced gains (:class:`RRTParams`; :func:`plain_rrt_params` for the RRT baseline).
      config: static sizes (:class:`RRTConfig`).

    Returns:
      :class:`RRTResult` with ``path [W, n]``; failures are a status, never an exception.

    Raises:
      InputError: wrong shapes, NaN/inf, a batched scene, a bad key or a parameter out of range.

    Example:
      >>> res = rrt(arm, scene, q_start, q_goal, jax.random.key(0))
      >>> res.path[: res.n_waypoints]          # q_start ... q_goal
    """
    key = _check(arm, scene, config, key, 0)
    n = arm.n_joints
    qs, qg = _check_q(q_start, "q_start", (n,)), _check_q(q_goal, "q_goal", (n,))
    return _rrt_jit(arm, scene, qs, qg, key, _check_params(params, None, config), config=config)


def rrt_batch(
    arm: Arm, scene: Scene, q_starts: Any, q_goals: Any, key: Any, params: RRTParams = RRTParams(), *,
    config: RRTConfig = RRTConfig(),
) -> RRTResult:
    """Plans B problems at once: :func:`rrt_core` vmapped once and jitted with static ``config``.

    Problem b uses key ``jax.random.split(key, B)[b]``, so it equals ``rrt(..., keys[b], ...)``.

    Args:
      arm: the arm.
      scene: one scene shared by all problems, or a batch (every leaf with leading axis B).
      q_starts, q_goals: [B, n] rad.
      key: one key for the whole batch.
      params: :class:`RRTParams` with scalar leaves (shared) or [B] leaves (one per problem).
      config: static sizes.

    Returns:
      :class:`RRTResult` with a leading B axis on every field.

    Raises:
      InputError: as :func:`rrt`, or batch sizes that disagree.
    """
    key = _check(arm, scene, config, key, 1)
    n, B = arm.n_joints, (np.shape(q_starts)[0] if np.ndim(q_starts) >= 1 else 0)
    qs, qg = _check_q(q_starts, "q_starts", (B, n)), _check_q(q_goals, "q_goals", (B, n))
    if B == 0:
        raise InputError("q_starts must hold at least one problem, got B = 0")
    batched = scene.ground_z.ndim == 1
    if batched and any(x.shape[:1] != (B,) for x in jax.tree.leaves(scene)):
        raise InputError(f"a batched scene needs leading axis B = {B} on every field, got {scene.ground_z.shape[0]}")
    return _rrt_batch_jit(arm, scene, qs, qg, key, _check_params(params, B, config), config=config, scene_batched=batched)
