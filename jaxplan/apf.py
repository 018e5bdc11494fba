"""APF stepping through joint space (paper §III.B), the local-minimum test (eq. 9) and the
temporary target (eq. 10, Fig. 4).

One problem at a time, pure and jit-able; :mod:`jaxplan.batch` vmaps it once. Each step evaluates
the total potential (eq. 12) of a neighbourhood of candidate configurations around the current one
in one vectorised call and moves to the collision-free candidate of least potential — even when
that is uphill, so a trap shows up as a stall, which eq. 9 then detects.

Neighbourhoods (static choice, ``APFConfig.neighbourhood``):

* ``"paper36"`` (default) — the paper's 36 candidates. The paper does not say which 36; jaxplan
  reads them as every joint moved alone by one of six steps ``{±δ/3, ±2δ/3, ±δ}`` (6 × 6 = 36): the
  field picks the joint *and* the step length, so the arm slows down near obstacles by itself.
* ``"axes"`` — the 2n moves ±δ of one joint.
* ``"full"`` — all 3ⁿ − 1 combinations of {−δ, 0, +δ} (728 for six joints).

With ``goal_step=True`` the candidate set also holds the step straight towards the goal whose joint
changes sum to δ (ℓ1 norm), which lets the field run straight where nothing is in the way.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .errors import ConfigError
from .geometry import (
    FAR,
    KIND_ID,
    is_free,
    n_obstacle_slots,
    near_distances,
    near_obstacles,
    nearest_obstacle_distances,
    obstacle_contact,
    obstacle_distances,
    obstacle_table,
    per_link_min,
    present_kinds,
    self_contact,
    within_limits,
)
from .kinematics import Arm, fk, point_gradients, sphere_centers
from .potentials import REPULSIVE_FORMS, APFParams, potential, potential_terms
from .scene import Scene
from .smoothing import lever_arms
from .types import Status

Array = jax.Array

NEIGHBOURHOODS = ("paper36", "axes", "full")
BROAD_PHASES = ("auto", "near", "all")


@dataclasses.dataclass(frozen=True)
class APFConfig:
    """Static knobs of the APF stage (they set shapes or code paths; changing one recompiles).

    Attributes:
      max_steps: step budget of one APF run (path buffer = max_steps + 2).
      neighbourhood: ``"paper36"``, ``"axes"`` or ``"full"`` (see the module docstring).
      goal_step: add the straight step towards the goal to the candidates.
      repulsive: ``"improved"`` (eq. 11) or ``"classic"`` (eq. 7–8).
      window: eq. 9's n — steps over which the stall test looks back.
      edge_checks: interior samples checked on every step (besides the candidate itself).
      near_k: broad phase — obstacles kept per arm sphere at each step
        (:func:`jaxplan.geometry.near_obstacles`); a step that finds more within reach refuses to move
        (a local minimum, which the A* escape then handles against the full scene).
      broad_phase: ``"near"`` — each step keeps every sphere's ``near_k`` nearest obstacles;
        ``"all"`` — each step checks every obstacle slot, kind by kind (no selection, never a
        refusal), the edges' interior samples by the yes/no contact test without square roots
        (:func:`jaxplan.geometry.obstacle_contact`; 64 APF runs on the 2-core CPU, the same steps:
        table-top 1.03 → 0.79 s, the demo orchard 8.20 → 7.77 s); ``"auto"`` (default) — ``"all"``
        on the CPU, and on an accelerator ``"near"`` only where the scene has more than
        :data:`NEAR_RATIO` · ``near_k`` slots (see :func:`keeps_near`).
        The steps are the same either way but for the refusal: an obstacle the selection drops is out
        of reach, neither repelling nor colliding.
    """

    max_steps: int = 300
    neighbourhood: str = "paper36"
    goal_step: bool = True
    repulsive: str = "improved"
    window: int = 12
    edge_checks: int = 1
    near_k: int = 16
    broad_phase: str = "auto"

    def __post_init__(self):
        if self.broad_phase not in BROAD_PHASES:
            raise ConfigError(f"broad_phase must be one of {BROAD_PHASES}, got {self.broad_phase!r}")
        if self.neighbourhood not in NEIGHBOURHOODS:
            raise ConfigError(f"neighbourhood must be one of {NEIGHBOURHOODS}, got {self.neighbourhood!r}")
        if self.repulsive not in REPULSIVE_FORMS:
            raise ConfigError(f"repulsive must be one of {REPULSIVE_FORMS}, got {self.repulsive!r}")
        for name in ("max_steps", "window"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")


def neighbourhood_offsets(n: int, kind: str) -> np.ndarray:
    """[K, n] candidate offsets in units of the step δ (see the module docstring)."""
    if kind == "axes":
        return np.concatenate([np.eye(n), -np.eye(n)])
    if kind == "paper36":
        steps = np.array([1 / 3, 2 / 3, 1.0, -1 / 3, -2 / 3, -1.0])
        return (np.eye(n)[:, None, :] * steps[None, :, None]).reshape(-1, n)
    if kind == "full":
        return np.array([c for c in itertools.product((-1.0, 0.0, 1.0), repeat=n) if any(c)])
    raise ConfigError(f"neighbourhood must be one of {NEIGHBOURHOODS}, got {kind!r}")


class APFResult(NamedTuple):
    """One APF run. ``path [max_steps + 2, n]`` rad padded with its last entry; ``n_waypoints``;
    ``status`` (REACHED, LOCAL_MINIMUM, MAX_STEPS, START_IN_COLLISION); ``steps``; ``potential``
    (final U); ``q_prev`` — the configuration one step before the end (eq. 10's history)."""

    path: Array
    n_waypoints: Array
    status: Array
    steps: Array
    potential: Array
    q_prev: Array


class _Carry(NamedTuple):
    q: Array
    i: Array
    path: Array
    count: Array
    status: Array
    U: Array


def tool_point(arm: Arm, q: Array) -> Array:
    """[..., 3] the end point ``C_end`` (tool frame origin), m."""
    return fk(arm, q)[..., -1, :3, 3]


def apf(
    arm: Arm,
    scene: Scene,
    q_start: Array,
    q_goal: Array,
    params: APFParams,
    margin: Array | float = 0.0,
    *,
    config: APFConfig = APFConfig(),
) -> APFResult:
    """Plans by steepest descent of the potential field over a candidate neighbourhood (§III.B).

    Stops when the goal is reached: ``‖q − q_goal‖∞ ≤ goal_tol`` (the path then ends exactly at
    ``q_goal``) or the end point is within ``d1`` of the goal's (status REACHED, the path ends short
    of the goal; the pipeline connects the rest, see :mod:`jaxplan.batch`); at a local minimum
    (eq. 9: over the last ``window`` steps the end point moved less than ``η`` while farther than
    ``d1`` from the goal; or no candidate is collision-free), or when ``max_steps`` run out.

    Args:
      arm, scene: the arm and one (unbatched) scene.
      q_start, q_goal: [n] rad.
      params: gains and thresholds (traced).
      margin: clearance every visited configuration keeps, m.
      config: static knobs.

    Returns:
      :class:`APFResult`.

    Example:
      >>> res = jax.jit(apf, static_argnames="config")(arm, scene, q0, q1, jp.APFParams())
    """
    c = apf_init(arm, scene, q_start, q_goal, params, margin, config=config)
    c = apf_advance(arm, scene, c, q_goal, params, margin, config.max_steps, config=config)
    return apf_result(c)


def apf_init(arm: Arm, scene: Scene, q_start: Array, q_goal: Array, params: APFParams, margin: Array | float = 0.0,
             *, config: APFConfig = APFConfig()) -> _Carry:
    """The state of an APF run before its first step (:func:`apf` = init, advance to ``max_steps``, result)."""
    dtype = jnp.result_type(float)
    q_start, q_goal = jnp.asarray(q_start, dtype), jnp.asarray(q_goal, dtype)
    margin = jnp.asarray(margin, dtype)
    start_ok = is_free(arm, scene, q_start, margin)
    return _Carry(
        q=q_start,
        i=jnp.int32(0),
        path=jnp.broadcast_to(q_start, (config.max_steps + 2, arm.n_joints)),
        count=jnp.int32(1),
        status=jnp.where(start_ok, jnp.int32(Status.NOT_RUN), jnp.int32(Status.START_IN_COLLISION)),
        U=potential(arm, scene, q_start, q_goal, params, config.repulsive),
    )


NEAR_RATIO = 1.5


def keeps_near(scene: Scene, config: APFConfig) -> bool:
    """Whether an APF step keeps each sphere's ``near_k`` nearest obstacles (static: ``broad_phase``,
    the scene's slot count and JAX's default device).

    ``"auto"`` keeps them only on an accelerator and only where the scene has more than
    :data:`NEAR_RATIO` · ``near_k`` slots. On the 2-core CPU the selection (a sort per sphere) never paid:
    64 table-top problems, the default step, checking every slot ran 3.4x faster against 20 spheres
    and a table, 4.0x against 64 spheres and 1.45x against the demo orchard's 155 primitives, with the
    same steps. On an H200 checking every slot made ``plan_batch`` of 4,096 table-top problems 1.07x
    faster, and keeping the nearest 16 made 1,024 orchard problems 1.19x faster (the optimisation log).
    """
    if config.broad_phase != "auto":
        return config.broad_phase == "near"
    return jax.default_backend() != "cpu" and n_obstacle_slots(scene) - 1 > NEAR_RATIO * config.near_k


def apf_running(c: _Carry, config: APFConfig = APFConfig()) -> Array:
    """Whether the run has steps left to take (not finished, budget not spent)."""
    return (c.status == Status.NOT_RUN) & (c.i < config.max_steps)


def apf_advance(arm: Arm, scene: Scene, c: _Carry, q_goal: Array, params: APFParams, margin: Array | float,
                until: Array | int, *, config: APFConfig = APFConfig()) -> _Carry:
    """Steps the run until it finishes or has taken ``until`` steps in all (a traced int): a batch can
    set its finished runs aside between calls and regroup the rest; the steps are the same as one call's."""
    n = arm.n_joints
    dtype = jnp.result_type(float)
    q_goal = jnp.asarray(q_goal, dtype)
    offsets = jnp.asarray(neighbourhood_offsets(n, config.neighbourhood), dtype)
    margin = jnp.asarray(margin, dtype)
    C_goal = tool_point(arm, q_goal)

    # [S] m: how far each sphere can move in one step. A candidate that turns one joint by ≤ δ moves
    # sphere s by ≤ δ max_j R_j; so does the goal step, whose joint changes sum to ≤ δ (ℓ1); "full"
    # moves every joint at once (δ Σ_j R_j).
    R = lever_arms(arm)
    slack = params.step * (jnp.sum(R, -1) if config.neighbourhood == "full" else jnp.max(R, -1))
    reach = params.d0 + margin  # beyond d0 an obstacle neither repels nor (with the margin) collides

    def cond(c: _Carry) -> Array:
        return apf_running(c, config) & (c.i < until)

    def body(c: _Carry) -> _Carry:
        cands = c.q[None] + params.step * offsets
        if config.goal_step:
            dq = q_goal - c.q
            size = jnp.sum(jnp.abs(dq))  # ℓ1, see the slack above
            toward = c.q + dq * jnp.minimum(1.0, params.step / jnp.maximum(size, 1e-12))
            cands = jnp.concatenate([cands, toward[None]])
        cands = jnp.clip(cands, arm.lower[None], arm.upper[None])
        # One FK of everything the step looks at: the arm now (broad phase), the candidates, their
        # edges' interior samples and the stall test's earlier waypoint (eq. 9).
        K, E = cands.shape[0], config.edge_checks
        back = jnp.maximum(c.count - config.window, 0)  # < c.count (window >= 1): a stored waypoint
        ts = [k / (E + 1) for k in range(1, E + 1)]
        q_all = jnp.concatenate([c.q[None], cands] + [c.q[None] + t * (cands - c.q[None]) for t in ts] + [c.path[back][None]])
        frames_all = fk(arm, q_all)
        sc_all = sphere_centers(arm, q_all, frames_all)
        frames, C_back = frames_all[1 : K + 1], frames_all[-1, -1, :3, 3]
        tested = sc_all[1 : K * (E + 1) + 1]  # candidates, then each interior sample of every edge
        if keeps_near(scene, config):
            # Broad phase once per step: each sphere keeps the few obstacles it can reach within one step.
            near = near_obstacles(scene, sc_all[0], slack + arm.sphere_radius, reach, config.near_k, margin)
            d = near_distances(near, tested, arm.sphere_radius, present_kinds(scene))
            clear, d = jnp.min(d, -1) > margin, d[:K]
            overflow = near.overflow
        else:  # the same minima (beyond reach they neither repel nor collide), kind by kind; the edges'
            # interior samples need only the yes/no of contact, without square roots
            r = arm.sphere_radius.astype(tested.dtype)
            d = nearest_obstacle_distances(scene, tested[:K], r)
            clear = jnp.concatenate([jnp.min(d, -1) > margin, ~obstacle_contact(scene, tested[K:], r, margin)])
            overflow = jnp.bool_(False)
        ok = clear & ~self_contact(arm, tested)
        d_link = per_link_min(arm, d)  # [K, n+1], shared by field and test
        free = within_limits(arm, cands) & jnp.all(ok.reshape(E + 1, K), axis=0) & ~overflow
        U_att, U_rep, U_q = potential_terms(
            arm, scene, cands, jnp.broadcast_to(q_goal, cands.shape), params, config.repulsive, frames=frames, d_link=d_link
        )
        U = jnp.where(free, U_att + U_rep + U_q, jnp.inf)
        best = jnp.argmin(U)
        q_new = cands[best]
        any_free = jnp.any(free)
        path = c.path.at[c.count].set(q_new)
        count = c.count + 1
        # Goal tests: the joint-space tolerance (then step onto the goal), or the effective range d1
        # of the end point (the caller connects the last stretch: a dense check under vmap would
        # cost every problem every step).
        C_new = frames[best, -1, :3, 3]
        d_goal = jnp.linalg.norm(C_new - C_goal)
        close = jnp.max(jnp.abs(q_new - q_goal)) <= params.goal_tol
        reached = any_free & (close | (d_goal <= params.d1))
        path = jnp.where(close, path.at[count].set(q_goal), path)
        count = jnp.where(close & any_free, count + 1, count)
        # Eq. 9: d(C_i, C_{i-n}) <= η while d(C_i, C_goal) > d1.
        moved = jnp.linalg.norm(C_new - C_back)
        stalled = (c.i + 1 >= config.window) & (moved <= params.eta) & (d_goal > params.d1)
        status = jnp.where(
            ~any_free,
            Status.LOCAL_MINIMUM,
            jnp.where(reached, Status.REACHED, jnp.where(stalled, Status.LOCAL_MINIMUM, Status.NOT_RUN)),
        ).astype(jnp.int32)
        # With no free candidate the arm stays where it is.
        keep = ~any_free
        return _Carry(
            q=jnp.where(keep, c.q, q_new),
            i=c.i + 1,
            path=jnp.where(keep, c.path, path),
            count=jnp.where(keep, c.count, count),
            status=status,
            U=jnp.where(keep, c.U, U[best]),
        )

    return jax.lax.while_loop(cond, body, c)


def apf_result(c: _Carry) -> APFResult:
    """The :class:`APFResult` of a run (MAX_STEPS if it is still running)."""
    status = jnp.where(c.status == Status.NOT_RUN, jnp.int32(Status.MAX_STEPS), c.status)
    idx = jnp.arange(c.path.shape[-2])
    last = c.path[c.count - 1]
    path = jnp.where((idx < c.count)[:, None], c.path, last[None])
    q_prev = c.path[jnp.maximum(c.count - 2, 0)]
    return APFResult(path, c.count, status, c.i, c.U, q_prev)


# ---------------------------------------------------------------------------------------------
# Eq. 10 / Fig. 4: the temporary target.


def obstacle_envelopes(scene: Scene) -> tuple[Array, Array]:
    """Bounding spheres of every obstacle slot, in :func:`jaxplan.geometry.obstacle_distances`'s column order.

    Returns:
      ``(centers [K, 3], radii [K])`` m; the ground column has radius :data:`FAR` (never chosen).
    """
    t = obstacle_table(scene)
    r = jnp.select(
        [t.kind == KIND_ID["sphere"], t.kind == KIND_ID["capsule"], t.kind == KIND_ID["cylinder"], t.kind == KIND_ID["ellipsoid"]],
        [t.size[:, 0], t.size[:, 0] + t.size[:, 1], jnp.linalg.norm(t.size[:, :2], axis=-1), jnp.max(t.size, axis=-1)],
        jnp.linalg.norm(t.size, axis=-1),  # box: half-diagonal
    )
    return jnp.concatenate([t.center, jnp.zeros((1, 3))]), jnp.concatenate([r, jnp.full((1,), FAR)])


def _unit(v: Array) -> Array:
    return v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def temporary_target_point(
    arm: Arm, scene: Scene, q: Array, q_goal: Array, params: APFParams, side: Array | float = 1.0, scale: Array | float = 1.0
) -> Array:
    """Eq. 10 / Fig. 4: the workspace temporary target ``C_temp`` of the end point, m.

    Reading of Fig. 4 (the paper's text is terse): ``C_i`` is the end point (tool), ``C_{i-1}`` the
    joint before it in the chain (the last joint's origin), ``O`` the centre of the obstacle nearest to
    the last two links, whose envelope is its bounding sphere grown by ``d0``. The normal of the plane
    ``C_{i-1} C_i C_goal`` through ``O`` meets the envelope at ``D``; the temporary target lies on the ray
    ``C_{i-1} → D`` at distance ``m · d(C_{i-1}, C_i)`` from ``C_{i-1}`` — with m = 1 the last link
    simply swings to point at D, out of the plane in which the field is trapped.

    Args:
      q, q_goal: [n] rad. params: uses ``m`` and ``d0``.
      side: +1 takes the envelope point on the side of the plane where the end point already is,
        −1 the other one. scale: multiplies ``m`` (the caller tries a few when a target is blocked).

    Returns:
      [3] m.
    """
    frames = fk(arm, q)
    C_prev, C = frames[-2, :3, 3], frames[-1, :3, 3]
    C_goal = tool_point(arm, q_goal)
    centers, radii = obstacle_envelopes(scene)
    sc = sphere_centers(arm, q, frames)
    d = obstacle_distances(scene, sc, arm.sphere_radius.astype(sc.dtype))  # [S, K]
    near_end = (arm.sphere_link >= arm.n_joints - 1)[:, None]
    k = jnp.argmin(jnp.min(jnp.where(near_end, d, FAR), axis=0))
    O, R = centers[k], radii[k] + params.d0
    normal = jnp.cross(C - C_prev, C_goal - C_prev)
    # Collinear points leave the plane undefined: use the horizontal normal of the last link instead.
    fallback = jnp.cross(C - C_prev, jnp.array([0.0, 0.0, 1.0], C.dtype))
    normal = _unit(jnp.where(jnp.linalg.norm(normal) > 1e-6, normal, fallback))
    here = jnp.where(jnp.dot(C - O, normal) >= 0, 1.0, -1.0)
    D = O + side * here * R * normal
    return C_prev + scale * params.m * jnp.linalg.norm(C - C_prev) * _unit(D - C_prev)


def reach_point(arm: Arm, q: Array, target: Array, iters: int = 40, damping: float = 0.05) -> Array:
    """Local position IK: damped least squares from ``q`` moving the end point to ``target``.

    It stays near ``q`` (the temporary target must be a small detour, not a new posture), clips to
    the joint limits, and returns the last iterate. For global, multi-seed IK use :mod:`jaxplan.ik`.

    Args:
      q: [n] rad (the seed). target: [3] m.

    Returns:
      [n] rad.
    """

    eye = jnp.eye(3, dtype=q.dtype)
    on_last = jnp.full((3,), arm.n_joints)  # the tool is fixed to the last link

    def step(qi, _):
        frames = fk(arm, qi)
        C = frames[-1, :3, 3]
        J = point_gradients(arm, frames, jnp.broadcast_to(C, (3, 3)), on_last, eye)  # [3, n] positional Jacobian
        e = target - C
        dq = J.T @ jnp.linalg.solve(J @ J.T + damping**2 * eye, e)
        dq = dq / jnp.maximum(1.0, jnp.max(jnp.abs(dq)) / 0.2)  # at most 0.2 rad a joint per iteration
        return jnp.clip(qi + dq, arm.lower, arm.upper), None

    q_out, _ = jax.lax.scan(step, q, None, length=iters)
    return q_out


# Tried in this order until one is collision-free: (side, scale of m).
_TEMP_TRIES = ((1.0, 1.0), (-1.0, 1.0), (1.0, 0.5), (-1.0, 0.5), (1.0, 1.5), (-1.0, 1.5))


def temporary_target(
    arm: Arm, scene: Scene, q: Array, q_goal: Array, params: APFParams, margin: Array | float = 0.0
) -> tuple[Array, Array, Array]:
    """Eq. 10 and its IK: ``(q_temp [n] rad, C_temp [3] m, ok [])`` for an arm stuck at ``q``.

    A temporary target whose configuration would collide is no use to the A* escape, so both sides of
    the plane and m scaled by ½ and 1½ are tried too; the first collision-free one wins (``ok`` False
    when none is free; then the first try is returned).
    """
    tries = jnp.asarray(_TEMP_TRIES, q.dtype)
    C = jax.vmap(lambda t: temporary_target_point(arm, scene, q, q_goal, params, t[0], t[1]))(tries)
    Q = jax.vmap(lambda c: reach_point(arm, q, c))(C)
    free = is_free(arm, scene, Q, margin)
    i = jnp.where(jnp.any(free), jnp.argmax(free), 0)
    return Q[i], C[i], jnp.any(free)
