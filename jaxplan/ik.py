"""Batched numerical inverse kinematics and collision-aware goal selection (paper eq. 3–5).

The paper solves IK in closed form: geometrically (eq. 3–4, the law of cosines on a planar
three-link chain) and algebraically (eq. 5, peeling ``A_i⁻¹`` off the target pose). jaxplan solves it
numerically for any serial chain: Levenberg–Marquardt (damped least squares) from many random seeds
per target, every seed of every target advanced together in one ``lax.while_loop``::

    r(q) = [p(q) − p_target,  w · (R(q)[:, c] − R_target[:, c]) for the constrained tool axes c]
    Δq   = −(JᵀJ + λI)⁻¹ Jᵀ r,   ∂p/∂q_i = ω_i × (p − o_i),   ∂R[:, c]/∂q_i = ω_i × R[:, c]

The constrained axes are none (position target), z (``approach`` given: 5-DOF, roll about the
approach is free) or all three (a [4, 4] pose). A trial step is accepted when it lowers ``‖r‖²``
(λ shrinks) and rejected otherwise (λ grows); steps are capped at ``max_step`` rad and brought back
into the limits (joints spanning a full turn wrap by 2π, the others clip). A seed freezes once its
errors are below a tenth of the tolerances, so converged answers sit well inside them; the loop ends
when every seed is frozen or after ``max_iters`` steps.

Keys: one key for a batch gives target ``i`` (flat index) the key ``jax.random.fold_in(key, i)``, so
it gets exactly the answer of the single problem solved with that key; a batch of keys (the targets'
batch shape) is used as is. Seeds are padded to fixed multiples (:data:`_PAD`) so that every seed runs
through the same compiled code whatever the batch size: a batch is bitwise equal to its loop.

Implementation: the chain is evaluated batch-last ([3, 3, N] rotations, [n, N] angles), with every
reduction written as explicit adds. On XLA:CPU that is ~10× faster than ``kinematics.fk``'s batched
4×4 products, and it avoids a jaxlib 0.10.2 XLA:CPU (YNNPACK reduce fusion) miscompile that returns
wrong sums for ``jnp.sum(a[:, :, None] * b[:, None], 0)`` beyond ~10⁵ elements. Tests check the
results against ``kinematics.tool_pose``.
"""

from __future__ import annotations

import functools
import math
import operator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import as_float_array, check_arm, check_count
from .compiling import jit
from .errors import InputError
from .geometry import clearance, within_limits
from .kinematics import Arm, joint_rodrigues
from .scene import Scene

__all__ = ["IKResult", "solve_ik", "ik", "select_nearest", "default_approach"]

Array = jax.Array

_AXES = {"position": (), "approach": (2,), "pose": (0, 1, 2)}  # tool axes the task constrains
_FREEZE = 0.1  # a seed stops once both errors are below this fraction of their tolerances
_LAM_DOWN, _LAM_UP, _LAM_MIN, _LAM_MAX = 0.3, 5.0, 1e-6, 1e3
_PAD = 64  # seeds are padded to a multiple of this (same vectorised code for every seed)
_PAD_TARGETS = 8  # targets too, so nearby batch sizes share one compile (1 and 4 both run as 8)


class IKResult(NamedTuple):
    """Per-seed answers of :func:`solve_ik` (``K`` = given seeds + ``n_seeds``).

    Attributes:
      q: [..., K, n] joint angles, rad, within limits.
      pos_err: [..., K] tool position error, m.
      ang_err: [..., K] angle between tool z and ``approach`` (rotation angle for a pose target), rad;
        0 for a position target.
      converged: [..., K] bool, ``pos_err < pos_tol & ang_err < ang_tol``.
      iters: [..., K] int32, LM steps taken before the seed froze (``max_iters`` if it never did).
    """

    q: Array
    pos_err: Array
    ang_err: Array
    converged: Array
    iters: Array


class _Chain(NamedTuple):
    """The :class:`Arm` fields the solver reads: arms with the same joint count share its compile."""

    T_world_base: Array
    T_parent_joint: Array
    axis: Array
    lower: Array
    upper: Array
    T_link_tool: Array


class _Carry(NamedTuple):
    it: Array
    q: Array  # [n, N] accepted point, and below its normal equations and errors
    H: Array
    g: Array
    cost: Array
    pos_err: Array
    ang_err: Array
    lam: Array
    done: Array
    iters: Array
    q_try: Array  # [n, N] trial point, evaluated next


def _add(terms) -> Array:
    return functools.reduce(operator.add, terms)


def _mm(A: Array, B: Array) -> Array:
    """[3, 3, N] @ [3, 3, N] (either N may be 1) as explicit adds -> [3, 3, N]."""
    return _add([A[:, m][:, None] * B[m][None] for m in range(3)])


def _mv(R: Array, v: Array) -> Array:
    """[3, 3, N] @ a constant [3] -> [3, N]."""
    return _add([R[:, j] * v[j] for j in range(3)])


def _into_limits(arm: _Chain, q: Array) -> Array:
    """Brings q [n, N] into the limits: wraps full-turn joints by 2π, clips the rest."""
    lo, hi = arm.lower.astype(q.dtype)[:, None], arm.upper.astype(q.dtype)[:, None]
    wrap = ((hi - lo) >= 2 * math.pi - 1e-4) & ((q < lo) | (q > hi))
    return jnp.clip(jnp.where(wrap, lo + jnp.mod(q - lo, 2 * math.pi), q), lo, hi)


def _terms(arm: _Chain, q: Array, p_t: Array, t_cols: Array, rot_weight: Array, mode: str):
    """Normal equations at q [n, N] for targets p_t [3, N] m, t_cols [3, 3, N] (row c = target axis c).

    Returns:
      ``JᵀJ [n, n, N]``, ``Jᵀr [n, N]``, ``‖r‖² [N]``, ``pos_err [N]`` m, ``ang_err [N]`` rad.
    """
    n, N = q.shape
    dt = q.dtype
    ax = arm.axis.astype(dt)
    P, PK, PK2 = joint_rodrigues(arm, dt)  # Rp·Rot(axis, q) = Rp + sin q · Rp K + (1 − cos q) · Rp K²
    Rp, tp, M1, M2 = P[:, :3, :3], P[:, :3, 3], PK[:, :3, :3], PK2[:, :3, :3]

    def joint(carry, x):  # one joint; a scan rather than an unrolled loop keeps compiles short
        R, p = carry
        Rp_k, tp_k, M1_k, M2_k, q_k, a_k = x
        p = p + _mv(R, tp_k)
        R = _mm(R, Rp_k[:, :, None] + jnp.sin(q_k)[None, None] * M1_k[:, :, None]
                + (1.0 - jnp.cos(q_k))[None, None] * M2_k[:, :, None])
        return (R, p), (_mv(R, a_k), p)  # joint k's world axis (its own rotation keeps it) and origin

    R0 = arm.T_world_base[:3, :3, None].astype(dt) + jnp.zeros((3, 3, N), dt)
    p0 = arm.T_world_base[:3, 3:].astype(dt) + jnp.zeros((3, N), dt)
    (R, p), (omega, origin) = jax.lax.scan(joint, (R0, p0), (Rp, tp, M1, M2, q, ax))
    omega, origin = jnp.moveaxis(omega, 0, 1), jnp.moveaxis(origin, 0, 1)  # [3, n, N]
    Tt = arm.T_link_tool.astype(dt)
    p_tool, R_tool = p + _mv(R, Tt[:3, 3]), _mm(R, Tt[:3, :3, None])
    e_p = p_tool - p_t
    r, J = list(e_p), list(jnp.cross(omega, p_tool[:, None] - origin, axis=0))  # rows [N], [n, N]
    ang_sq = jnp.zeros((N,), dt)
    for c in _AXES[mode]:
        diff = R_tool[:, c] - t_cols[c]
        ang_sq = ang_sq + _add([d * d for d in diff])
        r += list(rot_weight * diff)
        J += list(rot_weight * jnp.cross(omega, jnp.broadcast_to(R_tool[:, c][:, None], omega.shape), axis=0))
    assert len(r) == len(J) == 3 + 3 * len(_AXES[mode]) and J[0].shape == (n, N)
    # Σ_c ‖R[:, c] − R_t[:, c]‖² = 4 sin²(θ/2) for one axis, 8 sin²(θ/2) for all three (θ = the error angle).
    s = ang_sq / (4.0 if len(_AXES[mode]) == 1 else 8.0)
    ang_err = 2.0 * jnp.arcsin(jnp.sqrt(jnp.clip(s, 0.0, 1.0)))
    JtJ, Jtr = _add([Ji[:, None] * Ji[None] for Ji in J]), _add([Ji * ri[None] for Ji, ri in zip(J, r)])
    return JtJ, Jtr, _add([ri * ri for ri in r]), jnp.sqrt(_add([e * e for e in e_p])), ang_err


def _sample_seeds(key, q_seed, lower, upper, *, n_seeds, per_target):
    """q_seed [B, m, n] + ``n_seeds`` uniform seeds per target -> [B, m + n_seeds, n] rad.

    ``key`` is [B] keys when ``per_target``, else one key, split as ``fold_in(key, b)``.
    """
    B, _, n = q_seed.shape
    keys = key if per_target else jax.vmap(jax.random.fold_in, (None, 0))(key, jnp.arange(B, dtype=jnp.uint32))
    q = jax.vmap(lambda k: jax.random.uniform(k, (n_seeds, n), q_seed.dtype, lower, upper))(keys)
    return jnp.concatenate([q_seed, q], axis=1)


# Its own jit, so the (slow to compile) threefry sampler is shared by every arm, task and tolerance.
_sample_core = jit(_sample_seeds, static_argnames=("n_seeds", "per_target"))


def _solve(arm, q0, p_t, R_t, pos_tol, ang_tol, damping, rot_weight, max_step, *, mode, max_iters):
    """LM core: q0 [B, K, n] seeds, p_t [B, 3], R_t [B, 3, 3] -> IKResult [B, K]."""
    (B, K, n), dtype = q0.shape, p_t.dtype
    N = -(-B * K // _PAD) * _PAD
    pad = ((0, 0), (0, N - B * K))
    q0 = _into_limits(arm, jnp.pad(q0.reshape(B * K, n).T, pad))
    p_t = jnp.pad(jnp.repeat(p_t.T, K, axis=1), pad)  # [3, N]
    t_cols = jnp.pad(jnp.repeat(jnp.transpose(R_t, (2, 1, 0)), K, axis=2), ((0, 0),) + pad)  # [3, 3, N]
    terms = functools.partial(_terms, arm, p_t=p_t, t_cols=t_cols, rot_weight=rot_weight, mode=mode)

    def body(c: _Carry) -> _Carry:
        H, g, cost, pe, ae = terms(c.q_try)  # iteration 0 evaluates the seeds (against cost = inf)
        acc = (cost < c.cost) & ~c.done
        q, H, g, cost, pe, ae = (jnp.where(acc.reshape((1,) * (new.ndim - 1) + (N,)), new, old)
                                 for new, old in zip((c.q_try, H, g, cost, pe, ae), c[1:7]))
        live = (c.it > 0) & ~c.done
        lam = jnp.where(live, jnp.clip(jnp.where(acc, c.lam * _LAM_DOWN, c.lam * _LAM_UP), _LAM_MIN, _LAM_MAX), c.lam)
        done = c.done | ((pe < _FREEZE * pos_tol) & (ae < _FREEZE * ang_tol))
        A = jnp.moveaxis(H, -1, 0) + lam[:, None, None] * jnp.eye(n, dtype=dtype)[None]  # [N, n, n]
        # A failed factorisation gives NaN: that trial is rejected (NaN < cost is False) and λ grows.
        dq = -jax.scipy.linalg.cho_solve((jnp.linalg.cholesky(A), True), g.T[..., None])[..., 0].T
        scale = jnp.minimum(1.0, max_step / jnp.maximum(jnp.sqrt(_add([d * d for d in dq])), 1e-12))
        q_try = _into_limits(arm, q + dq * scale[None])
        return _Carry(c.it + 1, q, H, g, cost, pe, ae, lam, done, c.iters + live.astype(jnp.int32), q_try)

    zeros = jnp.zeros((N,), dtype)
    padding = jnp.arange(N) >= B * K  # padding seeds start frozen: they never hold the loop open
    c = _Carry(jnp.int32(0), q0, jnp.zeros((n, n, N), dtype), jnp.zeros((n, N), dtype), zeros + jnp.inf, zeros,
               zeros, zeros + damping, padding, jnp.zeros((N,), jnp.int32), q0)
    c = jax.lax.while_loop(lambda c: (c.it <= max_iters) & ~jnp.all(c.done), body, c)
    conv = (c.pos_err < pos_tol) & (c.ang_err < ang_tol)
    flat = (x[: B * K].reshape(B, K) for x in (c.pos_err, c.ang_err, conv, c.iters))
    return IKResult(c.q.T[: B * K].reshape(B, K, n), *flat)


_solve_core = jit(_solve, static_argnames=("mode", "max_iters"))


# ---------------------------------------------------------------------------------------------
# Host side: validation, padding, keys.


def _batched(x: np.ndarray, name: str, batch_shape: tuple[int, ...], tail: tuple[int, ...]) -> np.ndarray:
    try:
        return np.broadcast_to(x, batch_shape + tail)
    except ValueError:
        raise InputError(f"{name} of shape {x.shape} does not broadcast to {batch_shape + tail}") from None


def _unit(approach: Any, batch_shape: tuple[int, ...]) -> np.ndarray:
    a = _batched(as_float_array(approach, "approach", (3,)), "approach", batch_shape, (3,))
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(norm < 1e-9):
        raise InputError(f"approach must be non-zero, got {a.reshape(-1, 3)[np.argmin(norm.reshape(-1))]}")
    return a / norm


def _tolerances(dtype, **kw: Any) -> list[Array]:
    """Positive scalars as traced arrays, each named in the error when it is not."""
    out = []
    for name, x in kw.items():
        v = as_float_array(x, name)
        if v.shape != () or not v > 0:
            raise InputError(f"{name} must be a scalar > 0, got {x!r}")
        out.append(jnp.asarray(v, dtype))
    return out


def _pad_rows(x: np.ndarray) -> np.ndarray:
    """Pads the flat target axis to a multiple of _PAD_TARGETS with copies of target 0 (valid, no NaN)."""
    extra = -len(x) % _PAD_TARGETS
    return np.concatenate([x, np.repeat(x[:1], extra, axis=0)]) if extra else x


def _seeds(arm: Arm, key: Any, batch_shape: tuple[int, ...], q_seed: np.ndarray, n_seeds: int) -> Array:
    """Validates ``key``; returns the seeds [Bp, K, n] of the padded targets (q_seed [Bp, m, n] first)."""
    if key is None:
        raise InputError("key is required: pass key=jax.random.key(seed) (IK seeds are random)")
    try:
        key = jnp.asarray(key)
    except TypeError as e:
        raise InputError(f"key must be a jax.random.key or PRNGKey, got {type(key).__name__}: {e}") from None
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.dtype != jnp.uint32 or key.ndim == 0 or key.shape[-1] != 2:
            raise InputError(f"key must be a jax.random.key or PRNGKey, got dtype {key.dtype} shape {key.shape}")
        key = jax.random.wrap_key_data(key)
    if key.shape not in ((), batch_shape):
        raise InputError(f"key must be one key or one per target (batch shape {batch_shape}), got shape {key.shape}")
    per_target = key.shape == batch_shape
    if per_target:
        key = key.reshape(-1)
        key = jnp.concatenate([key, jnp.broadcast_to(key[:1], (len(q_seed) - len(key),))])
    dtype = arm.T_parent_joint.dtype
    return _sample_core(key, jnp.asarray(q_seed, dtype), arm.lower.astype(dtype), arm.upper.astype(dtype),
                        n_seeds=n_seeds, per_target=per_target)


def _run(arm: Arm, key, batch_shape, q_seed, p_t, R_t, n_seeds, tols, mode, max_iters) -> IKResult:
    """Pads the B targets, samples seeds and runs the solver -> IKResult [Bp, K] (padded)."""
    f = functools.partial(jnp.asarray, dtype=arm.T_parent_joint.dtype)
    q0 = _seeds(arm, key, batch_shape, _pad_rows(q_seed), n_seeds)
    chain = _Chain(*(getattr(arm, name) for name in _Chain._fields))
    return _solve_core(chain, q0, f(_pad_rows(p_t)), f(_pad_rows(R_t)), *tols, mode=mode, max_iters=max_iters)


def solve_ik(arm: Arm, target: Any, *, key: Any = None, approach: Any = None, q_seed: Any = None, n_seeds: int = 32,
             max_iters: int = 100, pos_tol: float = 1e-3, ang_tol: float = 0.02, damping: float = 1e-2,
             rot_weight: float = 0.1, max_step: float = 0.5) -> IKResult:
    """Numerical IK (damped least squares / LM, standing in for eq. 3–5), many seeds per target.

    Args:
      arm: the arm (n joints).
      target: [..., 3] tool positions, m, or [..., 4, 4] tool poses ``T_world_tool`` (6-DOF task).
      key: PRNG key, or one per target (shape = the batch shape ``...``); see the module docstring.
      approach: optional [..., 3] direction the gripper moves in to the fruit (normalised here): the tool
        z axis is driven onto it, roll about it is free (5-DOF). Position targets only.
      q_seed: optional [..., m, n] extra seeds, rad (e.g. the current configuration), placed first.
      n_seeds: random seeds per target, uniform within the limits (static).
      max_iters: maximum LM steps (static).
      pos_tol: m; ang_tol: rad — convergence tolerances (traced).
      damping: initial λ, m² (traced). rot_weight: m per unit of axis error (traced).
      max_step: largest joint step per iteration, rad (traced).

    Returns:
      :class:`IKResult` with ``K = m + n_seeds`` seeds per target.

    Raises:
      InputError: wrong shapes, NaN/inf, bad tolerances or counts, missing or malformed key.

    Example:
      >>> res = solve_ik(arm, xyz, key=jax.random.key(0), n_seeds=16)   # xyz [100, 3]
      >>> res.q.shape, res.converged.any(-1).mean()                      # (100, 16, 6)
    """
    arm = check_arm(arm)
    n = arm.n_joints
    t = as_float_array(target, "target", allow_empty=False)
    if t.ndim >= 2 and t.shape[-2:] == (4, 4):
        if approach is not None:
            raise InputError("give either a [..., 4, 4] pose target or a position target with approach, not both")
        mode, batch_shape, p_t, R_t = "pose", t.shape[:-2], t[..., :3, 3], t[..., :3, :3]
        err = np.abs(np.einsum("...ij,...kj->...ik", R_t, R_t) - np.eye(3)).max()
        if err > 1e-3 or np.any(np.linalg.det(R_t) < 0):
            raise InputError(f"target poses must hold proper rotations (R Rᵀ = I, det = +1); worst error {err:.2g}")
    elif t.ndim >= 1 and t.shape[-1] == 3:
        mode, batch_shape, p_t = ("position" if approach is None else "approach"), t.shape[:-1], t
        R_t = np.zeros(batch_shape + (3, 3))
        if approach is not None:
            R_t[..., :, 2] = _unit(approach, batch_shape)  # only the z column is used in this mode
    else:
        raise InputError(f"target must have shape [..., 3] (positions) or [..., 4, 4] (poses), got {t.shape}")
    B = math.prod(batch_shape)
    qs = np.zeros((B, 0, n))
    if q_seed is not None:
        qs = as_float_array(q_seed, "q_seed")
        if qs.ndim < 2 or qs.shape[-1] != n:
            raise InputError(f"q_seed must have shape [..., m, {n}], got {qs.shape}")
        qs = _batched(qs, "q_seed", batch_shape, qs.shape[-2:]).reshape(B, -1, n)
    n_seeds = check_count(n_seeds, "n_seeds", 0 if qs.shape[1] else 1)
    tols = _tolerances(arm.T_parent_joint.dtype, pos_tol=pos_tol, ang_tol=ang_tol, damping=damping,
                       rot_weight=rot_weight, max_step=max_step)
    res = _run(arm, key, batch_shape, qs, p_t.reshape(B, 3), R_t.reshape(B, 3, 3), n_seeds, tols, mode,
               check_count(max_iters, "max_iters", 1))
    return IKResult(*(x[:B].reshape(batch_shape + x.shape[1:]) for x in res))


# ---------------------------------------------------------------------------------------------
# Goal selection.


def default_approach(arm: Arm, fruit_xyz: Array) -> Array:
    """Horizontal approach from the base's vertical axis toward the fruit: [..., 3] m -> [..., 3] unit.

    The unit vector of the fruit's world-xy offset from the base origin (z = 0); world +x where the
    fruit is within 1 mm of straight above or below the base.
    """
    fruit_xyz = jnp.asarray(fruit_xyz)
    shape = (1,) * (fruit_xyz.ndim - 1) + (3,)
    d = (fruit_xyz - arm.T_world_base[:3, 3].astype(fruit_xyz.dtype).reshape(shape))
    d = d * jnp.asarray([1.0, 1.0, 0.0], d.dtype).reshape(shape)
    norm = jnp.linalg.norm(d, axis=-1, keepdims=True)
    return jnp.where(norm > 1e-3, d / jnp.maximum(norm, 1e-3), jnp.asarray([1.0, 0.0, 0.0], d.dtype).reshape(shape))


def select_nearest(arm: Arm, scene: Scene, q_candidates: Array, ok_mask: Array, q_near: Array,
                   margin: Array | float) -> tuple[Array, Array]:
    """The candidate nearest ``q_near`` among those that are ok, within limits and collision-free.

    Args:
      arm: the arm. scene: an unbatched scene.
      q_candidates: [..., K, n] rad. ok_mask: [..., K] bool (e.g. ``IKResult.converged``).
      q_near: [..., n] rad; nearness is the Euclidean joint-space distance.
      margin: m; a candidate qualifies when ``clearance(arm, scene, q) > margin``.

    Returns:
      ``(q [..., n], ok [...])``; where none qualifies, ``ok`` is False and ``q`` is the nearest
      candidate regardless.
    """
    valid = ok_mask & within_limits(arm, q_candidates) & (clearance(arm, scene, q_candidates) > margin)
    dist = jnp.linalg.norm(q_candidates - q_near[..., None, :], axis=-1)
    i = jnp.where(jnp.any(valid, -1), jnp.argmin(jnp.where(valid, dist, jnp.inf), -1), jnp.argmin(dist, -1))
    return jnp.take_along_axis(q_candidates, i[..., None, None], axis=-2)[..., 0, :], jnp.any(valid, axis=-1)


def _ik(arm, scene, res: IKResult, q_near, pos_tol, ang_tol, margin):
    """Selection after the solver: IKResult [B, K], q_near [B, n] -> (q [B, n], ok [B])."""
    # Up to 64 targets at a time (B is a multiple of _PAD_TARGETS): all [B, K] candidates at once would
    # hold a [B, K, spheres, obstacles] array.
    size = next(c for c in (64, 32, 16, _PAD_TARGETS) if len(q_near) % c == 0)
    chunks = [x.reshape((-1, size) + x.shape[1:]) for x in (res.q, res.converged, q_near)]
    q, ok = jax.lax.map(lambda x: select_nearest(arm, scene, *x, margin), chunks)
    q, ok = q.reshape(res.q.shape[:1] + q.shape[2:]), ok.reshape(-1)
    best = jnp.argmin(res.pos_err / pos_tol + res.ang_err / ang_tol, axis=-1)
    q_best = jnp.take_along_axis(res.q, best[:, None, None], axis=1)[:, 0]
    return jnp.where(ok[:, None], q, q_best), ok


# The solver before it is the same compiled _solve_core as solve_ik's, so the two share compiles.
_ik_core = jit(_ik)


def ik(arm: Arm, scene: Scene, fruit_xyz: Any, *, key: Any = None, approach: Any = None, standoff: Any = 0.0,
       q_near: Any = None, n_seeds: int = 32, margin: float = 0.01, max_iters: int = 100, pos_tol: float = 1e-3,
       ang_tol: float = 0.02) -> tuple[Array, Array]:
    """Goal configurations for picking fruit: IK (eq. 3–5, numerically) + collision-aware selection.

    The tool point is sent to ``fruit_xyz − standoff · approach`` with its z axis along ``approach``
    (5-DOF, :func:`solve_ik`); among the converged seeds, those within limits with
    ``clearance > margin`` qualify and the one nearest ``q_near`` is returned (:func:`select_nearest`).
    The scene's pick targets are not obstacles, so the fruit never blocks its own goal.

    Args:
      arm: the arm. scene: an unbatched scene (vmap over scenes yourself).
      fruit_xyz: [..., 3] fruit centres, m.
      key: PRNG key or one per target; with one key, target i (flat index) is solved exactly as the
        single problem with ``key=jax.random.fold_in(key, i)``.
      approach: [..., 3] direction the gripper moves in; default :func:`default_approach` (horizontal,
        from the base's vertical axis toward the fruit).
      standoff: [...] m, distance the tool point stops short of the fruit along ``approach``.
      q_near: [..., n] rad, preferred configuration (default zeros clipped to the limits); also a seed.
      n_seeds: random seeds per target (static). margin: m. max_iters: static. pos_tol: m. ang_tol: rad.

    Returns:
      ``(q_goal [..., n] rad, ok [...] bool)``; where ``ok`` is False, ``q_goal`` is the seed of least
      residual (never NaN).

    Raises:
      InputError: wrong shapes, NaN/inf, missing key, batched scene.

    Example:
      >>> q_goal, ok = jp.ik(arm, scene, fruit_xyz, key=jax.random.key(0))   # fruit_xyz [B, 3]
    """
    arm = check_arm(arm)
    if not isinstance(scene, Scene) or np.ndim(scene.sphere_mask) != 1:
        raise InputError(f"scene must be one unbatched jaxplan Scene, got {type(scene).__name__}")
    n, dtype = arm.n_joints, arm.T_parent_joint.dtype
    fruit = as_float_array(fruit_xyz, "fruit_xyz", (3,), allow_empty=False)
    batch_shape = fruit.shape[:-1]
    B = math.prod(batch_shape)
    a = np.asarray(default_approach(arm, jnp.asarray(fruit, dtype)), float) if approach is None else _unit(approach, batch_shape)
    standoff = _batched(as_float_array(standoff, "standoff"), "standoff", batch_shape, ())
    if q_near is None:
        q_near = np.clip(0.0, np.asarray(arm.lower), np.asarray(arm.upper))
    qn = _batched(as_float_array(q_near, "q_near", (n,)), "q_near", batch_shape, (n,)).reshape(B, n)
    margin = jnp.asarray(as_float_array(margin, "margin"), dtype)
    if margin.shape != ():
        raise InputError(f"margin must be a scalar, got shape {margin.shape}")
    tols = _tolerances(dtype, pos_tol=pos_tol, ang_tol=ang_tol, damping=1e-2, rot_weight=0.1, max_step=0.5)
    R_t = np.zeros((B, 3, 3))
    R_t[:, :, 2] = a.reshape(B, 3)
    p_t = (fruit - standoff[..., None] * a).reshape(B, 3)
    res = _run(arm, key, batch_shape, qn[:, None], p_t, R_t, check_count(n_seeds, "n_seeds", 1), tols, "approach",
               check_count(max_iters, "max_iters", 1))
    q, ok = _ik_core(arm, scene, res, jnp.asarray(_pad_rows(qn), dtype), tols[0], tols[1], margin)
    return q[:B].reshape(batch_shape + (n,)), ok[:B].reshape(batch_shape)
