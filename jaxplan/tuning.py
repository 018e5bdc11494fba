"""Gradient-based tuning of the potential-field gains (:class:`~jaxplan.potentials.APFParams`) with optax.

The planner itself is not differentiable in its gains: each APF step moves to the *argmin* over a
candidate neighbourhood (§III.B), and success is a yes/no. Tuning therefore works on a smooth
surrogate that keeps what the planner does, softened:

**Soft APF rollout** (:func:`soft_rollout`). From ``q_start``, ``n_steps`` steps (of ``step_scale``
times the planner's step δ, so that a few dozen cover a whole path) of the APF rule
with the planner's neighbourhood (:func:`jaxplan.apf.neighbourhood_offsets`, the paper's 36
candidates plus the step towards the goal), where "move to the collision-free candidate of least
potential" becomes the softmax-weighted mean of the candidates,

``w_c ∝ exp(−z_c / τ) · σ((d_c − margin) / κ)``,  ``z_c = (U_c − mean U) / std U``,

with ``U_c`` the total potential of eq. 12 (:func:`jaxplan.potentials.potential_terms`), ``d_c`` the
candidate's obstacle clearance (the least :func:`jaxplan.geometry.link_clearance`, which the field
uses too; self-collision is left to the planner) and σ the logistic function: a soft feasibility mask. Standardising ``U`` over the candidates keeps the planner's invariance — the
argmin does not change when every gain is scaled by one factor — so only the gains' ratios, the
radius ``d0`` and the clamp matter, as in the planner. τ → 0 and κ → 0 give back the planner's step.

**Score** (:func:`surrogate_terms`), per problem: the soft goal distance
``√(‖x(q_K) − x(q_goal)‖² + ε²)`` of the tool point after the rollout, m, plus ``w_clear`` times the
clearance hinge ``mean_k relu(margin + band − d(q_k))² / band²`` (``d`` the least link clearance) along it (the soft rollout can cut
a corner the real one would not). The loss is the mean over a batch of problems; it is smooth in
every field of :class:`APFParams` it uses (``k_a``, ``k_r``, ``d0``, ``k_q``, ``d_min``, ``step``).

:func:`tune` minimises it with ``optax.adam`` over the logarithms of the chosen gains (so they stay
positive and move by ratios), with global-norm gradient clipping, and returns the gains of the
lowest loss seen (a host loop over one jitted value-and-gradient call,
:func:`log_gain_value_and_grad`). Whether that helps the real planner is an empirical question: evaluate the tuned
gains with :func:`jaxplan.plan_batch` on held-out problems (``experiments/32_tune_gains.py``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._checks import as_float_array
from .apf import neighbourhood_offsets, tool_point
from .compiling import jit
from .errors import ConfigError, InputError
from .geometry import link_clearance
from .kinematics import Arm, fk
from .potentials import REPULSIVE_FORMS, APFParams, potential_terms
from .scene import Scene

Array = jax.Array

__all__ = ["SURROGATE_FIELDS", "SurrogateConfig", "TuneConfig", "TuneResult", "log_gain_value_and_grad", "soft_rollout", "surrogate_loss", "surrogate_terms", "tune"]

# APFParams fields the surrogate depends on (the rest are thresholds of the planner's stopping tests).
SURROGATE_FIELDS = ("k_a", "k_r", "d0", "k_q", "d_min", "step")


@dataclasses.dataclass(frozen=True)
class SurrogateConfig:
    """Static knobs of the surrogate (module docstring).

    Attributes:
      n_steps: rollout length K.
      step_scale: the rollout steps by ``step_scale · params.step``: a coarse rollout, so that K steps
        cover a whole start-to-goal path (the planner's APF needs ~ ℓ1 path length / step, hundreds).
      neighbourhood, goal_step, repulsive: as :class:`jaxplan.apf.APFConfig`.
      temperature: τ of the softmax over standardised candidate potentials (0.1: close to the argmin).
      feasibility_width: κ of the soft feasibility mask, m.
      band: clearance the hinge asks for above the margin, m.
      w_clear: weight of the clearance hinge against the goal distance (m).
      goal_eps: ε of the soft goal distance, m.
    """

    n_steps: int = 32
    step_scale: float = 4.0
    neighbourhood: str = "paper36"
    goal_step: bool = True
    repulsive: str = "improved"
    temperature: float = 0.1
    feasibility_width: float = 0.005
    band: float = 0.02
    w_clear: float = 0.1
    goal_eps: float = 0.01

    def __post_init__(self):
        if int(self.n_steps) < 1:
            raise ConfigError(f"n_steps must be >= 1, got {self.n_steps}")
        if self.repulsive not in REPULSIVE_FORMS:
            raise ConfigError(f"repulsive must be one of {REPULSIVE_FORMS}, got {self.repulsive!r}")
        for name in ("step_scale", "temperature", "feasibility_width", "band", "goal_eps"):
            if not float(getattr(self, name)) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if not float(self.w_clear) >= 0:
            raise ConfigError(f"w_clear must be >= 0, got {self.w_clear}")
        neighbourhood_offsets(1, self.neighbourhood)  # raises ConfigError for an unknown neighbourhood


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Static knobs of :func:`tune`.

    Attributes:
      fields: the :class:`APFParams` fields to tune (a subset of :data:`SURROGATE_FIELDS`). ``k_a``
        is left out by default: with the standardised softmax only the ratios of the gains matter.
      n_iters: Adam iterations.
      learning_rate: Adam step on the log-gains (0.05: a gain moves by about 5 % a step).
      clip_norm: global-norm clip of the log-gain gradient.
      surrogate: :class:`SurrogateConfig`.
    """

    fields: tuple[str, ...] = ("k_r", "d0", "k_q")
    n_iters: int = 30
    learning_rate: float = 0.05
    clip_norm: float = 1.0
    surrogate: SurrogateConfig = SurrogateConfig()

    def __post_init__(self):
        bad = [f for f in self.fields if f not in SURROGATE_FIELDS]
        if not self.fields or bad or len(set(self.fields)) != len(self.fields):
            raise ConfigError(f"fields must be distinct names from {SURROGATE_FIELDS}, got {self.fields!r}")
        if int(self.n_iters) < 0 or not self.learning_rate > 0 or not self.clip_norm > 0:
            raise ConfigError(f"need n_iters >= 0, learning_rate > 0, clip_norm > 0; got {self.n_iters}, {self.learning_rate}, {self.clip_norm}")


class TuneResult(NamedTuple):
    """Output of :func:`tune`.

    Attributes:
      params: :class:`APFParams` of the lowest surrogate loss seen (the input's other fields kept).
      loss: [n_iters + 1] surrogate loss at each iterate (index 0: the initial gains).
      values: dict field -> [n_iters + 1] the tuned gains at each iterate.
      best: [] int, the iterate ``params`` comes from.
    """

    params: APFParams
    loss: np.ndarray
    values: dict[str, np.ndarray]
    best: int


def soft_rollout(
    arm: Arm, scene: Scene, q_start: Array, q_goal: Array, params: APFParams, margin: Array | float = 0.01,
    *, config: SurrogateConfig = SurrogateConfig(),
) -> Array:
    """The soft APF rollout of the module docstring for one problem.

    Args:
      arm: the arm. scene: one (unbatched) scene.
      q_start, q_goal: [n] rad. params: gains (traced; differentiable). margin: m.
      config: static surrogate knobs.

    Returns:
      [n_steps + 1, n] rad, the configurations visited (row 0 = ``q_start``).
    """
    n = arm.n_joints
    dtype = jnp.result_type(float)
    q_start, q_goal = jnp.asarray(q_start, dtype), jnp.asarray(q_goal, dtype)
    offsets = jnp.asarray(neighbourhood_offsets(n, config.neighbourhood), dtype)
    margin = jnp.asarray(margin, dtype)
    lo, hi = arm.lower.astype(dtype)[None], arm.upper.astype(dtype)[None]

    delta = config.step_scale * params.step

    def step(q, _):
        cands = q[None] + delta * offsets
        if config.goal_step:  # the planner's straight step towards the goal, ℓ1 length δ
            dq = q_goal - q
            size = jnp.sum(jnp.abs(dq))
            cands = jnp.concatenate([cands, (q + dq * jnp.minimum(1.0, delta / jnp.maximum(size, 1e-12)))[None]])
        cands = jnp.clip(cands, lo, hi)
        frames = fk(arm, cands)
        d_link = link_clearance(arm, scene, cands, frames)  # [K, n + 1], shared by the field and the mask
        U = sum(potential_terms(arm, scene, cands, jnp.broadcast_to(q_goal, cands.shape), params, config.repulsive,
                                frames=frames, d_link=d_link))  # [K], eq. 12
        z = (U - jnp.mean(U)) / (jnp.std(U) + 1e-9 * (1.0 + jnp.abs(jnp.mean(U))))
        feas = jax.nn.log_sigmoid((jnp.min(d_link, -1) - margin) / config.feasibility_width)
        w = jax.nn.softmax(-z / config.temperature + feas)
        q_next = jnp.sum(w[:, None] * cands, 0)
        return q_next, q_next

    _, traj = jax.lax.scan(step, q_start, None, length=config.n_steps)
    return jnp.concatenate([q_start[None], traj])


def surrogate_terms(
    arm: Arm, scene: Scene, q_start: Array, q_goal: Array, params: APFParams, margin: Array | float = 0.01,
    *, config: SurrogateConfig = SurrogateConfig(),
) -> tuple[Array, Array]:
    """``(goal, clear)`` for one problem: soft goal distance of the tool point, m, and the clearance hinge.

    Args: as :func:`soft_rollout`.

    Returns:
      two [] arrays; the surrogate loss of the problem is ``goal + config.w_clear · clear``.
    """
    traj = soft_rollout(arm, scene, q_start, q_goal, params, margin, config=config)
    diff = tool_point(arm, traj[-1]) - tool_point(arm, jnp.asarray(q_goal, traj.dtype))
    goal = jnp.sqrt(jnp.sum(diff * diff) + config.goal_eps**2)
    viol = jax.nn.relu(margin + config.band - jnp.min(link_clearance(arm, scene, traj[1:]), -1)) / config.band
    return goal, jnp.mean(viol * viol)


def surrogate_loss(
    arm: Arm, scene: Scene, q_starts: Array, q_goals: Array, params: APFParams, margin: Array | float = 0.01,
    *, config: SurrogateConfig = SurrogateConfig(),
) -> Array:
    """[] the mean surrogate loss over B problems (``q_starts``, ``q_goals`` [B, n] rad); smooth in ``params``.

    Example:
      >>> g = jax.grad(lambda p: surrogate_loss(arm, scene, qs, qg, p))(jp.APFParams())   # APFParams of grads
    """
    goal, clear = jax.vmap(lambda a, b: surrogate_terms(arm, scene, a, b, params, margin, config=config))(q_starts, q_goals)
    return jnp.mean(goal + config.w_clear * clear)


def _with_logs(params: APFParams, theta: dict[str, Array]) -> APFParams:
    return params.replace(**{k: jnp.exp(v) for k, v in theta.items()})


@jit(static_argnames=("config",))
def _log_value_and_grad(arm, scene, qs, qg, params, theta, margin, *, config: SurrogateConfig):
    return jax.value_and_grad(lambda t: surrogate_loss(arm, scene, qs, qg, _with_logs(params, t), margin, config=config))(theta)


def log_gain_value_and_grad(
    arm: Arm, scene: Scene, q_starts: Array, q_goals: Array, params: APFParams, log_gains: dict[str, Array],
    margin: Array | float = 0.01, *, config: SurrogateConfig = SurrogateConfig(),
) -> tuple[Array, dict[str, Array]]:
    """:func:`surrogate_loss` and its gradient with respect to the logarithms of some gains (jitted).

    Args:
      params: the other gains. log_gains: ``{field: log value}`` replacing those fields of ``params``.
      q_starts, q_goals: [B, n] rad. margin: m. config: static.

    Returns:
      ``(loss [], {field: d loss / d log field})`` — what :func:`tune` descends.
    """
    dtype = jnp.result_type(float)
    theta = {k: jnp.asarray(v, dtype) for k, v in log_gains.items()}
    return _log_value_and_grad(arm, scene, jnp.asarray(q_starts, dtype), jnp.asarray(q_goals, dtype), params, theta,
                               jnp.asarray(margin, dtype), config=config)


def tune(
    arm: Arm, scene: Scene, q_starts: Any, q_goals: Any, params: APFParams | None = None, *,
    margin: float = 0.01, config: TuneConfig = TuneConfig(),
) -> TuneResult:
    """Tunes ``config.fields`` of ``params`` by Adam on :func:`surrogate_loss` over B problems of one scene.

    Args:
      arm: the arm. scene: one (unbatched) scene.
      q_starts, q_goals: [B, n] rad, training problems.
      params: initial gains (default :class:`APFParams`); fields not tuned are kept.
      margin: the planner's clearance margin, m.
      config: static knobs (:class:`TuneConfig`).

    Returns:
      :class:`TuneResult` (the gains of the lowest loss seen, the loss and gain history).

    Raises:
      InputError: malformed problems, a batched scene, or a tuned gain that is not > 0.

    Example:
      >>> out = jp.tuning.tune(arm, scene, probs.q_start[:16], probs.q_goal[:16])
      >>> res = jp.plan_batch(arm, scene, qs_test, qg_test, key=key, params=out.params)
    """
    params = APFParams() if params is None else params
    n = arm.n_joints
    qs = as_float_array(q_starts, "q_starts", (n,))
    qg = as_float_array(q_goals, "q_goals", (n,))
    if qs.ndim != 2 or qs.shape != qg.shape or len(qs) == 0:
        raise InputError(f"q_starts and q_goals must both be [B, {n}] with the same B >= 1, got {qs.shape} and {qg.shape}")
    if np.ndim(scene.ground_z) != 0:
        raise InputError("tune takes one (unbatched) scene")
    for k in config.fields:
        v = np.asarray(getattr(params, k))
        if v.ndim != 0 or not v > 0:
            raise InputError(f"the tuned gain {k} must be a scalar > 0, got {v}")
    opt = optax.chain(optax.clip_by_global_norm(config.clip_norm), optax.adam(config.learning_rate))
    theta = {k: jnp.log(jnp.asarray(getattr(params, k), jnp.result_type(float))) for k in config.fields}
    state = opt.init(theta)
    values, history = [], {k: [] for k in config.fields}
    for it in range(config.n_iters + 1):  # host loop over one jitted value-and-gradient call
        value, g = log_gain_value_and_grad(arm, scene, qs, qg, params, theta, margin, config=config.surrogate)
        values.append(float(value))
        for k in config.fields:
            history[k].append(float(np.exp(np.asarray(theta[k]))))
        if it == config.n_iters:
            break
        g = {k: jnp.where(jnp.isfinite(v), v, 0.0) for k, v in g.items()}  # a non-finite gradient never moves a gain
        upd, state = opt.update(g, state, theta)
        theta = optax.apply_updates(theta, upd)
    values = np.asarray(values)
    gains = {k: np.asarray(v) for k, v in history.items()}
    finite = np.where(np.isfinite(values), values, np.inf)
    best = int(np.argmin(finite))
    dt = np.asarray(params.k_a).dtype
    best_params = params.replace(**{k: jnp.asarray(gains[k][best], dt) for k in config.fields})
    return TuneResult(params=best_params, loss=values, values=gains, best=best)
