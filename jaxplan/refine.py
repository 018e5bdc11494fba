"""Trajectory refinement after the planner: gradient descent (optax) over the interior waypoints.

The planner's paths are collision-free but not optimal: APF steps wander, A* moves on a lattice,
IRRT paths are random, and the B-spline smoothing of §III.C (eq. 14–15) only fits what it is given.
:func:`refine` improves each solved path by minimising, over its interior waypoints (start and goal
fixed, joint limits enforced by projection),

``J(q) = w_length · L + w_smooth · S + w_clear · H``

* ``L = Σ_i ‖q_{i+1} − q_i‖`` — joint-space length, rad (:func:`jaxplan.smoothing.path_length`).
* ``S = (c − 1)³ Σ_i ‖q_{i+1} − 2 q_i + q_{i−1}‖²`` — squared second differences, scaled so that it
  approximates ``∫₀¹ ‖q''(u)‖² du`` for the waypoints at uniform ``u`` and does not depend on the
  count ``c`` (0 for a straight, evenly spaced path), rad².
* ``H = ∫₀¹ Σ_links relu(margin + band − d_link(q(u)))² du / band²`` — a clearance hinge on every
  link's obstacle distance (:func:`jaxplan.geometry.link_clearance`, eq. 7–8's ``d(C_i, C_obs)``),
  sampled at the waypoints and ``n_sub`` points inside each segment: zero where every link keeps
  ``margin + band`` from every obstacle, quadratic below. Self-collision is not in ``J`` (some link
  pairs of real arms sit millimetres apart in every pose, so a hinge on them would never vanish);
  the re-checks below catch it.

The optimiser is ``optax.adam`` for ``n_iters`` steps, one ``lax.scan`` per path, ``jax.vmap`` over the
paths (one compile per batch bucket). Refinement never loses a success: the refined path ``q*`` is
tried as the blends ``q₀ + α (q* − q₀)`` for α in ``RefineConfig.alphas`` (largest first); a blend is
accepted only if it passes the planner's dense JAX check (:func:`jaxplan.smoothing.path_free`, the
same margin and resolution), is no longer than the original (``L`` is convex in the waypoints, so if
``q*`` is no longer every blend is not either) and has a lower ``J``; then it is re-checked in MuJoCo
(:func:`jaxplan.validate.validate`, native backend by default). Wherever a check fails the original
path is kept, so success, start, goal and limits are what the planner produced.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .batch import bucket
from .compiling import jit
from .errors import ConfigError, InputError
from .geometry import link_clearance
from .kinematics import Arm
from .potentials import TracedGains
from .scene import Scene
from .smoothing import _canonical, ee_path_length, path_free, path_length, resample, time_scale
from .types import PlanResult

Array = jax.Array

__all__ = ["RefineConfig", "RefineInfo", "RefineParams", "RefineTerms", "objective", "refine", "refine_path", "refine_paths", "smoothing_basis"]


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["w_length", "w_smooth", "w_clear", "band", "learning_rate"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class RefineParams(TracedGains):
    """Weights of the refinement objective ``J`` and the step size (traced: changing one never recompiles).

    Attributes:
      w_length: weight of the joint-space length ``L``, 1/rad.
      w_smooth: weight of the smoothness term ``S``, 1/rad².
      w_clear: weight of the clearance hinge ``H`` (dimensionless).
      band: clearance the hinge asks for above the planner's margin, m.
      learning_rate: Adam step size, rad.
    """

    w_length: Array = 1.0
    w_smooth: Array = 0.01
    w_clear: Array = 10.0
    band: Array = 0.02
    learning_rate: Array = 0.003


@dataclasses.dataclass(frozen=True)
class RefineConfig:
    """Static knobs of :func:`refine` (they set shapes or loop lengths; changing one recompiles).

    Attributes:
      n_iters: Adam iterations per path.
      n_sub: clearance samples inside each segment for ``H`` (besides the waypoints).
      n_points: resample each path to this many waypoints evenly spaced in arc length before refining
        (more free waypoints for a short RRT/A* path); None keeps the planner's waypoints. At most
        the path capacity W.
      alphas: blend factors tried, largest first, for the accepted path ``q₀ + α (q* − q₀)``.
      resolution: joint-space resolution of the dense JAX re-check, rad (the planner's default).
      max_samples: sample capacity of that re-check (a path needing more is rejected: conservative).
      validate: ``"native"`` (MuJoCo, default), ``"mjx"``, or ``"none"`` (JAX check only).
      validate_resolution: resolution of the MuJoCo re-check, rad.
    """

    n_iters: int = 150
    n_sub: int = 1
    n_points: int | None = None
    alphas: tuple[float, ...] = (1.0, 0.5, 0.25)
    resolution: float = 0.02
    max_samples: int = 2048
    validate: str = "native"
    validate_resolution: float = 0.01

    def __post_init__(self):
        if int(self.n_iters) < 0 or int(self.n_sub) < 0:
            raise ConfigError(f"n_iters and n_sub must be >= 0, got {self.n_iters}, {self.n_sub}")
        if not self.alphas or any(not 0.0 < a <= 1.0 for a in self.alphas):
            raise ConfigError(f"alphas must be a non-empty tuple of values in (0, 1], got {self.alphas!r}")
        if self.n_points is not None and int(self.n_points) < 2:
            raise ConfigError(f"n_points must be None or >= 2, got {self.n_points}")
        if self.validate not in ("native", "mjx", "none"):
            raise ConfigError(f"validate must be 'native', 'mjx' or 'none', got {self.validate!r}")
        if not self.resolution > 0 or not self.validate_resolution > 0:
            raise ConfigError(f"resolutions must be > 0, got {self.resolution}, {self.validate_resolution}")


class RefineTerms(NamedTuple):
    """The terms of ``J`` for one path (each []): ``length`` rad, ``smoothness`` rad², ``clearance`` (H), ``total``."""

    length: Array
    smoothness: Array
    clearance: Array
    total: Array


class RefineInfo(NamedTuple):
    """Output of :func:`refine_path` (add a leading batch axis for :func:`refine_paths`).

    Attributes:
      path: [W, n] rad, the accepted path (the input, canonicalised, where nothing was accepted).
      n_waypoints: [] int32.
      accepted: [] bool, a blend passed the JAX checks (MuJoCo has not been asked yet).
      alpha: [] the accepted blend factor (0 where none).
      before, after: :class:`RefineTerms` of the input and of the returned path.
      free: [] bool, the returned path passes the dense JAX check.
    """

    path: Array
    n_waypoints: Array
    accepted: Array
    alpha: Array
    before: RefineTerms
    after: RefineTerms
    free: Array


def smoothing_basis(n_waypoints: Array, W: int, dtype: Any = jnp.float32) -> Array:
    """[W, W] the basis ``G`` of the waypoint displacements, ``δq = G z`` (CHOMP's covariant step).

    ``G`` is the inverse of the second-difference matrix ``A = KᵀK`` on the ``m = c − 2`` interior
    waypoints with both ends fixed, in closed form ``A⁻¹_ij = i (m + 1 − j) / (m + 1)`` for
    ``i ≤ j`` (1-based interior positions), scaled so that its largest row sum is 1. A gradient step
    in ``z`` is then the smoothness-preconditioned step ``A⁻¹ ∇J`` of CHOMP (Ratliff et al. 2009):
    one coordinate moves a whole smooth bump of the path, so a global detour shortens in tens of
    iterations instead of the O(c²) of plain waypoint descent, which behaves like a heat equation.
    Rows and columns of the ends and of the padding are 0, so those waypoints never move.
    """
    c = jnp.clip(jnp.asarray(n_waypoints, jnp.int32), 1, W)
    m = jnp.maximum(c - 2, 0).astype(dtype)
    i = jnp.arange(W, dtype=dtype)  # row r is interior position r (1-based) for 1 <= r <= c - 2
    inner = (jnp.arange(W) >= 1) & (jnp.arange(W) <= c - 2)
    lo_, hi_ = jnp.minimum(i[:, None], i[None, :]), jnp.maximum(i[:, None], i[None, :])
    G = lo_ * (m + 1.0 - hi_) / (m + 1.0)
    G = jnp.where(inner[:, None] & inner[None, :], G, 0.0)
    return G / jnp.maximum((m + 1.0) ** 2 / 8.0, 1.0)


def objective(
    arm: Arm, scene: Scene, path: Array, n_waypoints: Array, params: RefineParams = RefineParams(),
    margin: Array | float = 0.01, *, n_sub: int = 1,
) -> RefineTerms:
    """The refinement objective ``J = w_length L + w_smooth S + w_clear H`` (module docstring) of one path.

    Differentiable in ``path`` (and in ``params``, ``margin``); rows at or past ``n_waypoints`` must
    repeat the last waypoint (:func:`refine_path` keeps them so) and contribute nothing.

    Args:
      arm: the arm. scene: one (unbatched) scene.
      path: [W, n] rad. n_waypoints: [] int.
      params: :class:`RefineParams`. margin: the planner's clearance margin, m.
      n_sub: static number of clearance samples inside each segment.

    Returns:
      :class:`RefineTerms` of scalars.

    Example:
      >>> g = jax.grad(lambda p: objective(arm, scene, p, n).total)(path)   # [W, n]
    """
    W = path.shape[0]
    c = jnp.clip(jnp.asarray(n_waypoints, jnp.int32), 1, W)
    L = path_length(path, c)
    if W >= 3:
        d2 = path[2:] - 2.0 * path[1:-1] + path[:-2]  # [W-2, n], centred at rows 1..W-2
        inner = jnp.arange(1, W - 1) <= c - 2
        S = (c - 1).astype(path.dtype) ** 3 * jnp.sum(jnp.where(inner, jnp.sum(d2 * d2, -1), 0.0))
    else:
        S = jnp.zeros((), path.dtype)
    if W >= 2:
        t = jnp.arange(n_sub + 1, dtype=path.dtype)[None, :, None] / (n_sub + 1)  # [1, n_sub+1, 1]
        q = path[:-1, None, :] + t * (path[1:] - path[:-1])[:, None, :]  # [W-1, n_sub+1, n]
        d = link_clearance(arm, scene, q)[..., 1:]  # [W-1, n_sub+1, n] (the base link never moves)
        viol = jax.nn.relu(margin + params.band - d) / params.band
        per_seg = jnp.mean(jnp.sum(viol * viol, -1), -1)  # [W-1]
        valid = jnp.arange(W - 1) < c - 1
        H = jnp.sum(jnp.where(valid, per_seg, 0.0)) / jnp.maximum(c - 1, 1).astype(path.dtype)
    else:
        H = jnp.zeros((), path.dtype)
    total = params.w_length * L + params.w_smooth * S + params.w_clear * H
    return RefineTerms(L, S, H, total)


def refine_path(
    arm: Arm, scene: Scene, path: Array, n_waypoints: Array, params: RefineParams = RefineParams(),
    margin: Array | float = 0.01, *, config: RefineConfig = RefineConfig(),
) -> RefineInfo:
    """Refines one path in JAX (no MuJoCo): Adam on ``J``, then the accepted blend (module docstring).

    Args:
      arm: the arm. scene: one (unbatched) scene.
      path: [W, n] rad, a collision-free path from the planner. n_waypoints: [] int.
      params: weights and step size (traced). margin: clearance of the dense re-check, m.
      config: static knobs (``n_iters``, ``n_sub``, ``n_points``, ``alphas``, ``resolution``, ``max_samples``).

    Returns:
      :class:`RefineInfo`; where no blend is accepted, ``path`` is the input (resampled when
      ``config.n_points`` is set only if accepted) and ``accepted`` is False.
    """
    W, n = path.shape
    dtype = path.dtype
    path0, c0 = _canonical(path, n_waypoints)
    margin = jnp.asarray(margin, dtype)
    before = objective(arm, scene, path0, c0, params, margin, n_sub=config.n_sub)
    if config.n_points is not None:
        if config.n_points > W:
            raise ConfigError(f"n_points = {config.n_points} exceeds the path capacity W = {W}")
        m = int(config.n_points)
        rs = resample(path0, c0, m)
        rs = jnp.concatenate([rs, jnp.broadcast_to(rs[-1:], (W - m, n))])
        start, c = jnp.where(c0 >= 2, rs, path0), jnp.where(c0 >= 2, jnp.int32(m), c0)
    else:
        start, c = path0, c0
    idx = jnp.arange(W)
    movable = ((idx >= 1) & (idx <= c - 2))[:, None]  # interior waypoints only: ends and padding fixed
    lo, hi = arm.lower.astype(dtype)[None], arm.upper.astype(dtype)[None]

    G = smoothing_basis(c, W, dtype)  # [W, W], zero outside the interior rows/columns

    def assemble(z: Array) -> Array:  # start + G z, then the limits; ends and padding stay fixed
        return jnp.clip(start + G @ z, lo, hi)

    def loss(z: Array) -> Array:
        return objective(arm, scene, assemble(z), c, params, margin, n_sub=config.n_sub).total

    opt = optax.adam(params.learning_rate)

    def step(carry, _):
        z, state = carry
        g = jax.grad(loss)(z)
        g = jnp.where(jnp.isfinite(g), g, 0.0)  # a non-finite gradient never moves a waypoint
        upd, state = opt.update(g, state, z)
        return (optax.apply_updates(z, upd), state), None

    z0 = jnp.zeros_like(start)
    (z, _), _ = jax.lax.scan(step, (z0, opt.init(z0)), None, length=config.n_iters)
    q_star = assemble(z)

    alphas = jnp.asarray(config.alphas, dtype)
    res = jnp.asarray(config.resolution, dtype)

    def candidate(a):
        p = jnp.where(movable, start + a * (q_star - start), start)
        p = jnp.clip(p, lo, hi)
        t = objective(arm, scene, p, c, params, margin, n_sub=config.n_sub)
        free = path_free(arm, scene, p, c, res, margin, max_samples=config.max_samples)
        ok = free & jnp.all(jnp.isfinite(p)) & (t.length <= before.length) & (t.total < before.total)
        return p, t, ok

    cands, terms, oks = jax.vmap(candidate)(alphas)  # [A, W, n], [A], [A]
    first = jnp.argmax(oks)  # largest alpha that passes (alphas are tried in order)
    accepted = jnp.any(oks)
    out = jnp.where(accepted, cands[first], path0)
    c_out = jnp.where(accepted, c, c0).astype(jnp.int32)
    after = jax.tree.map(lambda tc, tb: jnp.where(accepted, tc[first], tb), terms, before)
    free0 = path_free(arm, scene, path0, c0, res, margin, max_samples=config.max_samples)
    return RefineInfo(out, c_out, accepted, jnp.where(accepted, alphas[first], 0.0), before, after, accepted | free0)


@jit(static_argnames=("config", "scene_axis"))
def _refine_batch(arm, scene, path, nw, params, margin, *, config: RefineConfig, scene_axis):
    def one(s, p, c):
        info = refine_path(arm, s, p, c, params, margin, config=config)
        _, duration = time_scale(arm, info.path, info.n_waypoints)
        return info, ee_path_length(arm, info.path, info.n_waypoints), duration

    return jax.vmap(one, in_axes=(scene_axis, 0, 0))(scene, path, nw)


def refine_paths(
    arm: Arm, scene: Scene, path: Array, n_waypoints: Array, params: RefineParams = RefineParams(),
    margin: float = 0.01, *, config: RefineConfig = RefineConfig(),
) -> RefineInfo:
    """:func:`refine_path` for a batch, jitted and vmapped (JAX checks only; :func:`refine` adds MuJoCo).

    Args:
      path: [B, W, n] rad. n_waypoints: [B] int. scene: one scene, or batched with leading axis B.

    Returns:
      :class:`RefineInfo` with a leading axis B.
    """
    path = jnp.asarray(path, jnp.float32)
    info, _, _ = _refine_batch(arm, scene, path, jnp.asarray(n_waypoints, jnp.int32), params, jnp.float32(margin),
                               config=config, scene_axis=0 if np.ndim(scene.ground_z) == 1 else None)
    return info


def refine(
    arm: Arm,
    scene: Scene | Sequence[Scene],
    result: PlanResult,
    *,
    params: RefineParams = RefineParams(),
    config: RefineConfig = RefineConfig(),
    margin: float = 0.01,
) -> PlanResult:
    """Refines the solved paths of a :class:`PlanResult`; every success stays a success.

    Only problems with ``result.success`` are touched. Each is refined in JAX (:func:`refine_path`,
    vmapped over the batch), and an accepted path is then re-checked in MuJoCo
    (``config.validate``, native by default, start and goal within 1e-3 rad of
    ``result.stats["q_start"]`` / ``["q_goal"]``); where that fails the original path is kept.

    Args:
      arm: the arm. scene: the scene the result was planned in (one, or batched with axis B).
      result: output of :func:`jaxplan.plan_batch` (``stats`` must hold ``q_start`` and ``q_goal``).
      params: objective weights and step size (traced). config: static knobs.
      margin: the clearance the planner kept, m (the JAX re-check uses it too).

    Returns:
      A :class:`PlanResult` with the refined paths; ``success`` and ``status`` unchanged;
      ``stats`` updated (``joint_path_length``, ``ee_path_length``, ``execution_time``) plus
      ``refined`` [B] bool, ``refine_alpha`` [B], ``objective_before`` / ``objective_after`` [B]
      (NaN for unsolved problems), ``refine_rejected_by_mujoco`` [B] bool.

    Raises:
      InputError: ``result`` is not a batched PlanResult, or its stats lack ``q_start``/``q_goal``.

    Example:
      >>> res = jp.plan_batch(arm, scene, q_starts, q_goals, key=key)
      >>> res2 = jp.refine(arm, scene, res)         # shorter/smoother, MuJoCo-checked
    """
    if not isinstance(result, PlanResult):
        raise InputError(f"result must be a jaxplan.PlanResult (from plan_batch), got {type(result).__name__}")
    path = np.asarray(result.path, np.float32)
    if path.ndim != 3 or path.shape[-1] != arm.n_joints:
        raise InputError(f"result.path must be [B, W, {arm.n_joints}] (use plan_batch, or add a batch axis), got {path.shape}")
    stats = dict(result.stats or {})
    if "q_start" not in stats or "q_goal" not in stats:
        raise InputError("result.stats must hold 'q_start' and 'q_goal' (plan_batch sets them)")
    B = path.shape[0]
    nw = np.asarray(result.n_waypoints, np.int32).reshape(B)
    success = np.asarray(result.success, bool).reshape(B)
    batched = isinstance(scene, Scene) and np.ndim(scene.ground_z) == 1
    if not isinstance(scene, Scene):
        raise InputError("scene must be a jaxplan.Scene (one, or batched with a leading axis B)")
    out_path, out_n = path.copy(), nw.copy()
    refined = np.zeros(B, bool)
    rejected = np.zeros(B, bool)
    alpha = np.zeros(B)
    j_before, j_after = np.full(B, np.nan), np.full(B, np.nan)
    jl = np.asarray(stats.get("joint_path_length", np.full(B, np.nan)), float).copy()
    el = np.asarray(stats.get("ee_path_length", np.full(B, np.nan)), float).copy()
    et = np.asarray(stats.get("execution_time", np.full(B, np.nan)), float).copy()
    idx = np.where(success)[0]
    if len(idx):
        pidx = np.concatenate([idx, np.repeat(idx[-1:], bucket(len(idx)) - len(idx))])
        sc = jax.tree.map(lambda x: x[pidx], scene) if batched else scene
        info, ee, dur = _refine_batch(arm, sc, jnp.asarray(path[pidx]), jnp.asarray(nw[pidx]), params, jnp.float32(margin),
                                      config=config, scene_axis=0 if batched else None)
        info, ee, dur = jax.tree.map(lambda x: np.asarray(x)[: len(idx)], (info, ee, dur))
        ok = info.accepted.copy()
        if config.validate != "none" and ok.any():
            from .validate import validate

            sel = idx[ok]
            sub_scene = jax.tree.map(lambda x: x[sel], scene) if batched else scene
            good = np.asarray(validate(arm, sub_scene, info.path[ok], info.n_waypoints[ok], q_start=np.asarray(stats["q_start"])[sel],
                                       q_goal=np.asarray(stats["q_goal"])[sel], backend=config.validate,
                                       resolution=config.validate_resolution))
            rejected[sel[~good]] = True
            ok[np.where(ok)[0][~good]] = False
        take = idx[ok]
        out_path[take], out_n[take] = info.path[ok], info.n_waypoints[ok]
        refined[take] = True
        alpha[take] = info.alpha[ok]
        jl[take], el[take], et[take] = info.after.length[ok], ee[ok], dur[ok]
        j_before[idx] = info.before.total
        j_after[idx] = np.where(ok, info.after.total, info.before.total)
    stats.update(joint_path_length=jl, ee_path_length=el, execution_time=et, refined=refined, refine_alpha=alpha,
                 objective_before=j_before, objective_after=j_after, refine_rejected_by_mujoco=rejected)
    return PlanResult(path=out_path, n_waypoints=out_n, success=result.success, status=result.status, stats=stats)
