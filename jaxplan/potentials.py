"""The paper's potential field, eq. 6–12, as pure differentiable functions.

Notation: ``C_i`` is the position of joint i now, ``C_goal,i`` the same joint at the goal
configuration, ``d_goal,i = d(C_i, C_goal,i)`` and ``d_obs,i = d(C_i, C_obs)`` the clearance of link
i's body (:func:`jaxplan.geometry.link_clearance`).

* eq. 6 — attractive: ``U_att(C_i) = ½ k_a d_goal,i²``.
* eq. 7 — classic repulsive: ``½ k_r (1/d_obs − 1/d0)²`` for ``d_obs ≤ d0``, else 0.
* eq. 11 — improved repulsive, two bands:
  ``½ k_r (d_goal/d_obs − 1/d0)²`` on ``(d0/2, d0]`` and ``½ k_r (d_goal/d_obs − d_goal/d0)²`` on
  ``[0, d0/2]``, 0 beyond d0. Implemented as printed. Note what that implies: at ``d_obs = d0`` the
  outer band is ``½ k_r (d_goal − 1)²/d0²``, not 0, and the two bands disagree at ``d0/2``; the field
  jumps there (the gradient is that of the band the point lies in; band membership follows the
  paper's closed/open ends). Inside each band it is smooth.
* jaxplan's default ``"improved"`` form is eq. 11's continuous reading,
  :func:`weighted_repulsive_potential` — the inner band ``½ k_r d_goal² (1/d − 1/d0)²`` over the
  whole range. Measured on 32 orchard problems (ratio 0.25, UR5): APF alone reaches the goal range in
  29 with it and in 10 with the printed form, whose jump at d0 walls off goals inside foliage.
* eq. 12 — total: ``U = Σ_i U_att(C_i) + Σ_i U_rep(C_i)`` over the six joints.

Two documented additions make the field usable for a real arm; both default to values that keep
the paper's form dominant and both are gains in :class:`APFParams`:

* ``k_q`` — a joint-space attraction ``½ k_q ‖q − q_goal‖²``. Joint positions alone do not see the
  last joint's roll (joint 6 rotates about its own axis), so eq. 6 alone has a valley, not a point,
  at the goal.
* ``d_min`` — distances are clamped below at ``d_min`` (default 1 mm) inside the repulsive terms, so
  at zero or negative distance (contact, penetration) the potential is large and finite and its
  gradient is zero instead of NaN. The planner never steps into collision anyway.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from .errors import ConfigError, InputError
from .geometry import link_clearance
from .kinematics import Arm, fk
from .scene import Scene

Array = jax.Array

REPULSIVE_FORMS = ("improved", "improved_printed", "classic")


class TracedGains:
    """Base of the frozen gain dataclasses (:class:`APFParams`, :class:`jaxplan.refine.RefineParams`):
    Python numbers become arrays (default float dtype: float32, or float64 under x64), so every field
    is a pytree leaf and a new value never recompiles; :meth:`replace` copies with fields replaced."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (str, bytes)):
                raise InputError(f"{type(self).__name__}.{f.name} must be a number or an array, got {v!r}")
            if isinstance(v, (int, float)):
                object.__setattr__(self, f.name, jnp.asarray(float(v)))

    def replace(self, **kw):
        """Returns a copy with fields replaced."""
        return dataclasses.replace(self, **kw)


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["k_a", "k_r", "d0", "k_q", "d_min", "step", "eta", "d1", "m", "goal_tol"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class APFParams(TracedGains):
    """Gains, radii and thresholds of the potential field and its stepping (all traced arrays).

    Attributes:
      k_a: attractive gain of eq. 6, 1/m².
      k_r: repulsive gain of eq. 7 / 11.
      d0: repulsive radius of an obstacle, m.
      k_q: joint-space attraction, 1/rad² (see module docstring).
      d_min: lower clamp of obstacle distance in the repulsive terms, m.
      step: APF joint step δ, rad.
      eta: eq. 9's η — least motion of the end joint over the test window, m.
      d1: eq. 9's d1 — goal range inside which a stall is not a local minimum, m.
      m: eq. 10's temporary-target distance factor.
      goal_tol: joint-space goal tolerance ‖q − q_goal‖∞, rad.

    Changing any value never recompiles (they are pytree leaves). Construct with Python floats or
    arrays; a sweep stacks them on a leading axis.
    """

    k_a: Array = 1.0
    k_r: Array = 0.002
    d0: Array = 0.10
    k_q: Array = 0.05
    d_min: Array = 1e-3
    step: Array = 0.04
    eta: Array = 0.01
    d1: Array = 0.15
    m: Array = 1.5
    goal_tol: Array = 0.02


def attractive_potential(d_goal: Array, k_a: Array) -> Array:
    """Eq. 6: ``½ k_a d²(C_i, C_goal,i)``; d_goal [...] m -> [...]."""
    return 0.5 * k_a * d_goal**2


def classic_repulsive_potential(d_obs: Array, k_r: Array, d0: Array, d_min: Array = 1e-3) -> Array:
    """Eq. 7: ``½ k_r (1/d − 1/d0)²`` for ``d ≤ d0``, 0 beyond; d clamped below at ``d_min``."""
    d = jnp.maximum(d_obs, d_min)
    inside = d_obs <= d0
    return jnp.where(inside, 0.5 * k_r * (1.0 / d - 1.0 / jnp.where(inside, d0, 1.0)) ** 2, 0.0)


def improved_repulsive_potential(
    d_obs: Array, d_goal: Array, k_r: Array, d0: Array, d_min: Array = 1e-3
) -> Array:
    """Eq. 11, the goal-distance-weighted repulsive potential with bands ``(d0/2, d0]`` and ``[0, d0/2]``.

    Args:
      d_obs: [...] link-to-obstacle distance, m (clamped below at ``d_min``).
      d_goal: [...] joint-to-goal distance, m.
      k_r, d0, d_min: gain, repulsive radius (m), clamp (m).

    Returns:
      [...] potential; 0 for ``d_obs > d0``. See the module docstring for the jumps at the band edges.
    """
    d = jnp.maximum(d_obs, d_min)
    outer = 0.5 * k_r * (d_goal / d - 1.0 / d0) ** 2
    inner = 0.5 * k_r * (d_goal / d - d_goal / d0) ** 2
    return jnp.where(d_obs > d0, 0.0, jnp.where(d_obs > 0.5 * d0, outer, inner))


def weighted_repulsive_potential(d_obs: Array, d_goal: Array, k_r: Array, d0: Array, d_min: Array = 1e-3) -> Array:
    """Eq. 11's inner band, ``½ k_r d_goal² (1/d − 1/d0)²``, over the whole range ``d ≤ d0`` (0 beyond).

    The continuous reading of eq. 11: it is what the paper's text says the improvement does (the
    shrinking goal distance "constrains the growth of U_rep", so U_rep → 0 at the goal even when the
    goal lies inside d0 of an obstacle — fruit in foliage always does), it is continuous at d0 and
    d0/2, and it is the goal-weighted repulsion of Ge & Cui (2000) with n = 2.
    """
    d = jnp.maximum(d_obs, d_min)
    inside = d_obs <= d0
    return jnp.where(inside, 0.5 * k_r * (d_goal * (1.0 / d - 1.0 / jnp.where(inside, d0, 1.0))) ** 2, 0.0)


def repulsive_potential(d_obs: Array, d_goal: Array, k_r: Array, d0: Array, d_min: Array = 1e-3, form: str = "improved") -> Array:
    """The repulsive term of one of :data:`REPULSIVE_FORMS` (see :func:`potential`)."""
    if form == "improved":
        return weighted_repulsive_potential(d_obs, d_goal, k_r, d0, d_min)
    if form == "improved_printed":
        return improved_repulsive_potential(d_obs, d_goal, k_r, d0, d_min)
    if form == "classic":
        return classic_repulsive_potential(d_obs, k_r, d0, d_min)
    from .errors import ConfigError

    raise ConfigError(f"repulsive must be one of {REPULSIVE_FORMS}, got {form!r}")


def potential_terms(
    arm: Arm,
    scene: Scene,
    q: Array,
    q_goal: Array,
    params: APFParams,
    repulsive: str = "improved",
    *,
    frames: Array | None = None,
    d_link: Array | None = None,
) -> tuple[Array, Array, Array]:
    """The terms of eq. 12 for configurations ``q``.

    Args:
      q, q_goal: [..., n] rad (broadcast).
      repulsive: ``"improved"`` (eq. 11, continuous reading), ``"improved_printed"`` or ``"classic"`` (eq. 7).
      frames, d_link: optional precomputed ``fk(arm, q)`` and
        :func:`~jaxplan.geometry.link_clearance` [..., n + 1] (the APF loop shares them with its
        collision test).

    Returns:
      ``(U_att, U_rep, U_q)`` each [...]: Σ_i eq. 6, Σ_i eq. 11 (or 7), and the joint-space term.
    """
    if repulsive not in REPULSIVE_FORMS:
        raise ConfigError(f"repulsive must be one of {REPULSIVE_FORMS}, got {repulsive!r}")
    if not isinstance(params, APFParams):
        raise InputError(f"params must be a jaxplan APFParams (e.g. jp.APFParams()), got {type(params).__name__}")
    q, q_goal = jnp.asarray(q), jnp.asarray(q_goal)
    n = arm.n_joints
    for name, x in (("q", q), ("q_goal", q_goal)):  # static shapes: raising is fine under jit and grad too
        if x.ndim == 0 or x.shape[-1] != n:
            raise InputError(f"{name} must be [..., {n}] rad (one angle per joint), got shape {x.shape}")
    try:
        q, q_goal = jnp.broadcast_arrays(q, q_goal)
    except ValueError:
        raise InputError(f"q {q.shape} and q_goal {q_goal.shape} must broadcast to one batch shape") from None
    if frames is None:
        frames = fk(arm, q)
    C = frames[..., 1:-1, :3, 3]  # [..., n, 3]
    C_goal = fk(arm, q_goal)[..., 1:-1, :3, 3]
    # Joint 1's origin lies on its axis and never moves; its terms are constant 0 and kept for eq. 12's Σ over six.
    diff = C - C_goal
    d_goal = jnp.sqrt(jnp.sum(diff * diff, -1) + 1e-18)
    d_obs = (link_clearance(arm, scene, q, frames) if d_link is None else d_link)[..., 1:]  # [..., n]
    U_att = jnp.sum(attractive_potential(d_goal, params.k_a), -1)
    U_rep = repulsive_potential(d_obs, d_goal, params.k_r, params.d0, params.d_min, repulsive)
    U_rep = jnp.sum(U_rep, -1)
    dq = q - q_goal
    U_q = 0.5 * params.k_q * jnp.sum(dq * dq, -1)
    return U_att, U_rep, U_q


def potential(
    arm: Arm, scene: Scene, q: Array, q_goal: Array, params: APFParams, repulsive: str = "improved"
) -> Array:
    """Total potential of eq. 12, ``Σ U_att + Σ U_rep`` (+ the joint-space term ``k_q``).

    Args:
      arm: the arm. scene: unbatched scene.
      q: [..., n] rad. q_goal: [..., n] rad.
      params: :class:`APFParams` (broadcasting leaves allowed).
      repulsive: ``"improved"`` (eq. 11, default: its continuous reading,
        :func:`weighted_repulsive_potential`), ``"improved_printed"`` (eq. 11 exactly as printed,
        :func:`improved_repulsive_potential`) or ``"classic"`` (eq. 7–8).

    Returns:
      [...] potential (scalar for one configuration), differentiable in ``q`` and in ``params``.

    Raises:
      InputError: ``q`` or ``q_goal`` not ``[..., n]`` or not broadcasting together, ``params`` not
        an :class:`APFParams`. Values are not checked (the function is traced under ``jit`` and
        ``grad``): NaN in gives NaN out, and a negative gain gives the field it defines;
        :func:`jaxplan.plan_batch` and :func:`jaxplan.sweep` validate the gains they plan with.

    Example:
      >>> g = jax.grad(jp.potential, argnums=2)(arm, scene, q, q_goal, jp.APFParams())
    """
    U_att, U_rep, U_q = potential_terms(arm, scene, q, q_goal, params, repulsive)
    return U_att + U_rep + U_q
