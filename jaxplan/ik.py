"""Batched numerical inverse kinematics and collision-aware goal selection (paper eq. 3–5).

The paper solves IK in closed form: geometrically (eq. 3–4, the law of cosines on a planar
three-link chain) and algebraically (eq. 5, peeling ``A_i⁻¹`` off the target pose matrix). jaxplan
solves it numerically, for any serial chain: Levenberg–Marquardt (damped least squares) from many
random seeds per target, every seed of every target advanced together in one ``lax.while_loop``.

Task, per seed (``p``, ``R`` = tool position and rotation at ``q``)::

    r(q) = [p − p_target,  w · m_c (R[:, c] − R_target[:, c]) for c = x, y, z]          (12 rows)
    Δq   = −(JᵀJ + λ I)⁻¹ Jᵀ r,   J = ∂r/∂q (geometric, exact: ∂p/∂q_i = ω_i × (p − o_i), ∂R[:, c]/∂q_i = ω_i × R[:, c])

with ``m`` = (0, 0, 0) for a position target, (0, 0, 1) for a target with an ``approach`` direction
(5-DOF: the tool z axis must point along ``approach``; roll about it is free) and (1, 1, 1) for a full
[4, 4] pose. A step is accepted when it lowers ``‖r‖²`` (then λ shrinks) and rejected otherwise (λ
grows); each step is capped at ``max_step`` rad and brought back into the joint limits (joints whose
range spans a full turn are wrapped by 2π first, other joints are clipped). A seed freezes once its
errors are below a tenth of the tolerances, so converged answers sit well inside them; the loop ends
when every seed is frozen or after ``max_iters`` steps.

Keys: a single key for a batch of targets is split per target as ``fold_in(key, flat_index)``, so
target ``i`` of a batch gets exactly the answer of the single problem solved with
``key=jax.random.fold_in(key, i)``; a batch of keys (shape = the targets' batch shape) is used as is.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import as_float_array
from .errors import InputError
from .geometry import clearance, within_limits
from .kinematics import Arm
from .scene import Scene

__all__ = ["IKResult", "solve_ik", "ik", "select_nearest", "default_approach"]

Array = jax.Array

_AXIS_MASK = {"position": (0.0, 0.0, 0.0), "approach": (0.0, 0.0, 1.0), "pose": (1.0, 1.0, 1.0)}
# ‖R[:, c] − R_t[:, c]‖² summed over the masked axes equals _ANG_DIV · sin²(θ/2), θ = the angle error.
_ANG_DIV = {"position": 1.0, "approach": 4.0, "pose": 8.0}
_FREEZE = 0.1  # a seed stops once both errors are below this fraction of their tolerances
_LAM_DOWN, _LAM_UP, _LAM_MIN, _LAM_MAX = 0.3, 5.0, 1e-6, 1e3


class IKResult(NamedTuple):
    """Per-seed answers of :func:`solve_ik` (``K`` = ``n_seeds`` + given seeds).

    Attributes:
      q: [..., K, n] joint angles, rad, within limits.
      pos_err: [..., K] tool position error, m.
      ang_err: [..., K] angle between tool z and ``approach`` (or full rotation angle for a pose), rad;
        0 for a position-only target.
      converged: [..., K] bool, ``pos_err < pos_tol & ang_err < ang_tol``.
      iters: [..., K] int32, LM steps taken before the seed froze (``max_iters`` if it never did).
    """

    q: Array
    pos_err: Array
    ang_err: Array
    converged: Array
    iters: Array


class _Carry(NamedTuple):
    it: Array
    q: Array
    H: Array
    g: Array
    cost: Array
    pos_err: Array
    ang_err: Array
    lam: Array
    done: Array
    iters: Array


def _into_limits(arm: Arm, q: Array) -> Array:
    """Brings q [n, N] into the limits: wraps full-turn joints by 2π, clips the rest."""
    lo, hi = arm.lower.astype(q.dtype)[:, None], arm.upper.astype(q.dtype)[:, None]
    full_turn = (hi - lo) >= 2 * math.pi - 1e-4
    wrapped = lo + jnp.mod(q - lo, 2 * math.pi)
    return jnp.clip(jnp.where(full_turn & ((q < lo) | (q > hi)), wrapped, q), lo, hi)


def _terms(arm: Arm, q: Array, p_t: Array, t_cols: Array, rot_weight: Array, mode: str):
    """Normal equations of the LM step at q [n, N] (structure of arrays: the batch is the last axis).

    Args:
      q: [n, N] rad. p_t: [3, N] m. t_cols: [3, 3, N], row c = target tool axis c (world).

    Returns:
      ``JᵀJ [n, n, N]``, ``Jᵀr [n, N]``, ``‖r‖² [N]``, ``pos_err [N]`` m, ``ang_err [N]`` rad.
    """
    n, N = q.shape
    dt = q.dtype
    ax = arm.axis.astype(dt)
    zero = jnp.zeros_like(ax[:, 0])
    K = jnp.stack([jnp.stack([zero, -ax[:, 2], ax[:, 1]], -1), jnp.stack([ax[:, 2], zero, -ax[:, 0]], -1),
                   jnp.stack([-ax[:, 1], ax[:, 0], zero], -1)], -2)  # [n, 3, 3] cross-product matrices
    Rp, tp = arm.T_parent_joint[:, :3, :3].astype(dt), arm.T_parent_joint[:, :3, 3].astype(dt)
    M1 = Rp @ K
    M2 = M1 @ K  # Rp·Rot(axis, q) = Rp + sin q · Rp K + (1 − cos q) · Rp K²  (Rodrigues)
    s, c1 = jnp.sin(q), 1.0 - jnp.cos(q)

    def joint(carry, x):  # one joint of the chain; a scan (not an unrolled loop) keeps compiles short
        R, p = carry
        Rp_k, tp_k, M1_k, M2_k, s_k, c_k, a_k = x
        p = p + jnp.sum(R * tp_k[None, :, None], 1)
        L = Rp_k[:, :, None] + s_k[None, None] * M1_k[:, :, None] + c_k[None, None] * M2_k[:, :, None]
        R = jnp.sum(R[:, :, None, :] * L[None], 1)  # [3, 3, N]
        return (R, p), (jnp.sum(R * a_k[None, :, None], 1), p)  # joint k's world axis and origin

    R0 = arm.T_world_base[:3, :3, None].astype(dt) + jnp.zeros((3, 3, N), dt)
    p0 = arm.T_world_base[:3, 3:].astype(dt) + jnp.zeros((3, N), dt)
    (R, p), (omega, origin) = jax.lax.scan(joint, (R0, p0), (Rp, tp, M1, M2, s, c1, ax))
    omega, origin = jnp.moveaxis(omega, 0, 1), jnp.moveaxis(origin, 0, 1)  # [3, n, N]
    Tt = arm.T_link_tool.astype(dt)
    p_tool = p + jnp.sum(R * Tt[:3, 3][None, :, None], 1)
    R_tool = jnp.sum(R[:, :, None, :] * Tt[:3, :3][None, :, :, None], 1)
    rows, jac = [p_tool - p_t], [jnp.cross(omega, p_tool[:, None] - origin, axis=0)]
    ang_sq = jnp.zeros((N,), dt)
    for c, used in enumerate(_AXIS_MASK[mode]):
        if used:
            diff = R_tool[:, c] - t_cols[c]
            ang_sq = ang_sq + jnp.sum(diff * diff, 0)
            rows.append(rot_weight * diff)
            jac.append(rot_weight * jnp.cross(omega, jnp.broadcast_to(R_tool[:, c][:, None], omega.shape), axis=0))
    r, J = jnp.concatenate(rows, 0), jnp.concatenate(jac, 0)  # [m, N], [m, n, N]
    assert J.shape == (3 + 3 * int(sum(_AXIS_MASK[mode])), n, N)
    JtJ = jnp.sum(J[:, :, None] * J[:, None], 0)
    Jtr = jnp.sum(J * r[:, None], 0)
    ang_err = 2.0 * jnp.arcsin(jnp.sqrt(jnp.clip(ang_sq / _ANG_DIV[mode], 0.0, 1.0)))
    return JtJ, Jtr, jnp.sum(r * r, 0), jnp.sqrt(jnp.sum(rows[0] * rows[0], 0)), ang_err


def _sample_seeds(key, q_seed, lower, upper, *, n_seeds, per_target):
    """q_seed [B, m, n] + ``n_seeds`` uniform seeds per target -> [B, m + n_seeds, n] rad.

    ``key`` is [B] (one per target) when ``per_target``, else one key split as ``fold_in(key, b)``.
    """
    B, _, n = q_seed.shape
    keys = key if per_target else jax.vmap(jax.random.fold_in, (None, 0))(key, jnp.arange(B, dtype=jnp.uint32))
    q = jax.vmap(lambda k: jax.random.uniform(k, (n_seeds, n), q_seed.dtype, lower, upper))(keys)
    return jnp.concatenate([q_seed, q], axis=1)


# Its own jit, so the (slow to compile) threefry sampler is shared by every arm, task and tolerance.
_sample_core = jax.jit(_sample_seeds, static_argnames=("n_seeds", "per_target"))


def _solve(arm, q0, p_t, R_t, pos_tol, ang_tol, damping, rot_weight, max_step, *, mode, max_iters):
    """LM core on flat targets: q0 [B, K, n] seeds, p_t [B, 3], R_t [B, 3, 3] -> IKResult [B, K]."""
    n, dtype = arm.n_joints, p_t.dtype
    B, K = q0.shape[:2]
    N = B * K
    q0 = _into_limits(arm, q0.reshape(N, n).T)
    p_t = jnp.repeat(p_t.T, K, axis=1)  # [3, N]
    t_cols = jnp.repeat(jnp.transpose(R_t, (2, 1, 0)), K, axis=2)  # [3 (axis), 3 (xyz), N]
    terms = functools.partial(_terms, arm, p_t=p_t, t_cols=t_cols, rot_weight=rot_weight, mode=mode)

    def frozen(pe, ae):
        return (pe < _FREEZE * pos_tol) & (ae < _FREEZE * ang_tol)

    H, g, cost, pe, ae = terms(q0)
    c = _Carry(jnp.int32(0), q0, H, g, cost, pe, ae, jnp.full((N,), damping, dtype), frozen(pe, ae),
               jnp.zeros((N,), jnp.int32))

    def body(c: _Carry) -> _Carry:
        A = jnp.moveaxis(c.H, -1, 0) + c.lam[:, None, None] * jnp.eye(n, dtype=dtype)[None]  # [N, n, n]
        dq = -jax.scipy.linalg.cho_solve((jnp.linalg.cholesky(A), True), c.g.T[..., None])[..., 0].T
        # A failed factorisation gives NaN; the step is then rejected (NaN < cost is False) and λ grows.
        norm = jnp.sqrt(jnp.sum(dq * dq, 0))
        q_new = _into_limits(arm, c.q + dq * jnp.minimum(1.0, max_step / jnp.maximum(norm, 1e-12))[None])
        H, g, cost, pe, ae = terms(q_new)
        acc = (cost < c.cost) & ~c.done

        def pick(new, old):
            return jnp.where(acc.reshape((1,) * (new.ndim - 1) + (N,)), new, old)

        lam = jnp.clip(jnp.where(acc, c.lam * _LAM_DOWN, c.lam * _LAM_UP), _LAM_MIN, _LAM_MAX)
        pe, ae = pick(pe, c.pos_err), pick(ae, c.ang_err)
        return _Carry(c.it + 1, pick(q_new, c.q), pick(H, c.H), pick(g, c.g), pick(cost, c.cost), pe, ae,
                      jnp.where(c.done, c.lam, lam), c.done | frozen(pe, ae), c.iters + (~c.done).astype(jnp.int32))

    c = jax.lax.while_loop(lambda c: (c.it < max_iters) & ~jnp.all(c.done), body, c)
    conv = (c.pos_err < pos_tol) & (c.ang_err < ang_tol)
    return IKResult(c.q.T.reshape(B, K, n), *(x.reshape(B, K) for x in (c.pos_err, c.ang_err, conv, c.iters)))


_solve_core = jax.jit(_solve, static_argnames=("mode", "max_iters"))


# ---------------------------------------------------------------------------------------------
# Host-side validation.


def _seeds(arm: Arm, key: Any, batch_shape: tuple[int, ...], q_seed: np.ndarray, n_seeds: int) -> Array:
    """Validates ``key`` and returns the [B, K, n] seeds (see the module docstring for the key split)."""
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
    if key.shape != () and key.shape != batch_shape:
        raise InputError(f"key must be one key or one per target (batch shape {batch_shape}), got shape {key.shape}")
    per_target = key.shape == batch_shape
    key = key.reshape(-1) if per_target else key
    dtype = arm.T_parent_joint.dtype
    return _sample_core(key, jnp.asarray(q_seed, dtype), arm.lower.astype(dtype), arm.upper.astype(dtype),
                        n_seeds=n_seeds, per_target=per_target)


def _batched(x: np.ndarray, name: str, batch_shape: tuple[int, ...], tail: tuple[int, ...]) -> np.ndarray:
    """Broadcasts x [..., *tail] to batch_shape + tail, or raises naming the value."""
    try:
        return np.broadcast_to(x, batch_shape + tail)
    except ValueError:
        raise InputError(f"{name} of shape {x.shape} does not broadcast to {batch_shape + tail}") from None


def _positive(x: Any, name: str) -> float:
    v = float(as_float_array(x, name))
    if not v > 0:
        raise InputError(f"{name} must be > 0, got {v}")
    return v


def _count(x: Any, name: str, minimum: int) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < minimum:
        raise InputError(f"{name} must be an int >= {minimum}, got {x!r}")
    return int(x)


def _check_arm(arm: Any) -> Arm:
    if not isinstance(arm, Arm):
        raise InputError(f"arm must be a jaxplan Arm, got {type(arm).__name__}")
    return arm


def _unit(approach: Any, batch_shape: tuple[int, ...]) -> np.ndarray:
    a = _batched(as_float_array(approach, "approach", (3,)), "approach", batch_shape, (3,))
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(norm < 1e-9):
        raise InputError(f"approach must be non-zero, got {a[np.unravel_index(np.argmin(norm[..., 0]), batch_shape)]}")
    return a / norm


def _tolerances(arm: Arm, **kw: Any) -> list[Array]:
    """Positive traced scalars in the arm's dtype, named in the error when not."""
    return [jnp.asarray(_positive(v, k), arm.T_parent_joint.dtype) for k, v in kw.items()]


def solve_ik(
    arm: Arm,
    target: Any,
    *,
    key: Any = None,
    approach: Any = None,
    q_seed: Any = None,
    n_seeds: int = 32,
    max_iters: int = 100,
    pos_tol: float = 1e-3,
    ang_tol: float = 0.02,
    damping: float = 1e-2,
    rot_weight: float = 0.1,
    max_step: float = 0.5,
) -> IKResult:
    """Numerical IK (damped least squares / LM, the numerical stand-in for eq. 3–5), many seeds per target.

    Args:
      arm: the arm (n joints).
      target: [..., 3] tool positions, m, or [..., 4, 4] tool poses ``T_world_tool`` (full 6-DOF task).
      key: PRNG key, or one key per target (shape = batch shape ``...``); see the module docstring.
      approach: optional [..., 3] direction the gripper moves in to the fruit (normalised here); the tool
        z axis is driven onto it (5-DOF: roll is free). Only with a position target.
      q_seed: optional [..., m, n] extra seeds, rad (e.g. the current configuration), tried first.
      n_seeds: random seeds per target, uniform within the limits (static).
      max_iters: maximum LM steps (static).
      pos_tol: m; ang_tol: rad — convergence tolerances (traced).
      damping: initial LM damping λ, m² (traced). rot_weight: m per unit of axis error (traced).
      max_step: largest joint step per iteration, rad (traced).

    Returns:
      :class:`IKResult` with ``K = m + n_seeds`` seeds per target (given seeds first).

    Raises:
      InputError: wrong shapes, NaN/inf, bad tolerances or counts, missing key.

    Example:
      >>> res = solve_ik(arm, xyz, key=jax.random.key(0), n_seeds=16)   # xyz [100, 3]
      >>> res.q.shape, res.converged.mean()                              # (100, 16, 6)
    """
    arm = _check_arm(arm)
    n = arm.n_joints
    t = as_float_array(target, "target")
    if t.ndim >= 2 and t.shape[-2:] == (4, 4):
        if approach is not None:
            raise InputError("give either a [..., 4, 4] pose target or a position target with approach, not both")
        mode, batch_shape, p_t, R_t = "pose", t.shape[:-2], t[..., :3, 3], t[..., :3, :3]
        err = np.abs(np.einsum("...ij,...kj->...ik", R_t, R_t) - np.eye(3)).max(initial=0.0)
        if err > 1e-3 or np.any(np.linalg.det(R_t) < 0):
            raise InputError(f"target poses must hold proper rotations (R Rᵀ = I); worst error {err:.2g}")
    elif t.ndim >= 1 and t.shape[-1] == 3:
        batch_shape, p_t = t.shape[:-1], t
        mode = "position" if approach is None else "approach"
        R_t = np.zeros(batch_shape + (3, 3))
        if approach is not None:
            R_t[..., :, 2] = _unit(approach, batch_shape)  # only the z column is used in this mode
    else:
        raise InputError(f"target must have shape [..., 3] (positions) or [..., 4, 4] (poses), got {t.shape}")
    B = math.prod(batch_shape)
    if q_seed is None:
        qs = np.zeros((B, 0, n))
    else:
        qs = as_float_array(q_seed, "q_seed")
        if qs.ndim < 2 or qs.shape[-1] != n:
            raise InputError(f"q_seed must have shape [..., m, {n}], got {qs.shape}")
        qs = _batched(qs, "q_seed", batch_shape, qs.shape[-2:]).reshape(B, -1, n)
    n_seeds = _count(n_seeds, "n_seeds", 0 if qs.shape[1] else 1)
    max_iters = _count(max_iters, "max_iters", 1)
    tols = _tolerances(arm, pos_tol=pos_tol, ang_tol=ang_tol, damping=damping, rot_weight=rot_weight, max_step=max_step)
    q0 = _seeds(arm, key, batch_shape, qs, n_seeds)
    f = functools.partial(jnp.asarray, dtype=arm.T_parent_joint.dtype)
    res = _solve_core(arm, q0, f(p_t.reshape(B, 3)), f(R_t.reshape(B, 3, 3)), *tols, mode=mode, max_iters=max_iters)
    return IKResult(*(x.reshape(batch_shape + x.shape[1:]) for x in res))


# ---------------------------------------------------------------------------------------------
# Goal selection.


def default_approach(arm: Arm, fruit_xyz: Array) -> Array:
    """Horizontal approach from the base's vertical axis toward the fruit.

    The unit vector of the fruit's world-xy offset from the base origin (z = 0); world +x where the
    fruit is within 1 mm of straight above or below the base.

    Args:
      fruit_xyz: [..., 3] m.

    Returns:
      [..., 3] unit vectors.
    """
    fruit_xyz = jnp.asarray(fruit_xyz)
    shape = (1,) * (fruit_xyz.ndim - 1) + (3,)
    d = fruit_xyz - arm.T_world_base[:3, 3].astype(fruit_xyz.dtype).reshape(shape)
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
      margin: clearance a candidate must exceed, m (``clearance(arm, scene, q) > margin``).

    Returns:
      ``(q [..., n], ok [...])``; where no candidate qualifies, ``ok`` is False and ``q`` is the
      nearest candidate regardless of validity.
    """
    valid = ok_mask & within_limits(arm, q_candidates) & (clearance(arm, scene, q_candidates) > margin)
    dist = jnp.linalg.norm(q_candidates - q_near[..., None, :], axis=-1)
    i = jnp.argmin(jnp.where(valid, dist, jnp.inf), axis=-1)
    i = jnp.where(jnp.any(valid, -1), i, jnp.argmin(dist, axis=-1))
    q = jnp.take_along_axis(q_candidates, i[..., None, None], axis=-2)[..., 0, :]
    return q, jnp.any(valid, axis=-1)


def _ik(arm, scene, q0, p_t, R_t, q_near, pos_tol, ang_tol, damping, rot_weight, max_step, margin, *, max_iters):
    """q0 [B, K, n], p_t [B, 3], R_t [B, 3, 3] (z column = approach), q_near [B, n] -> q [B, n], ok [B]."""
    res = _solve(arm, q0, p_t, R_t, pos_tol, ang_tol, damping, rot_weight, max_step, mode="approach",
                 max_iters=max_iters)
    # One target at a time (in blocks of 16): clearance of [B, K] configurations at once would hold a
    # [B, K, spheres, obstacles] array.
    q, ok = jax.lax.map(lambda x: select_nearest(arm, scene, x[0], x[1], x[2], margin),
                        (res.q, res.converged, q_near), batch_size=16)
    best = jnp.argmin(res.pos_err / pos_tol + res.ang_err / ang_tol, axis=-1)
    q_best = jnp.take_along_axis(res.q, best[:, None, None], axis=1)[:, 0]
    return jnp.where(ok[:, None], q, q_best), ok


_ik_core = jax.jit(_ik, static_argnames=("max_iters",))


def ik(
    arm: Arm,
    scene: Scene,
    fruit_xyz: Any,
    *,
    key: Any = None,
    approach: Any = None,
    standoff: Any = 0.0,
    q_near: Any = None,
    n_seeds: int = 32,
    margin: float = 0.01,
    max_iters: int = 100,
    pos_tol: float = 1e-3,
    ang_tol: float = 0.02,
) -> tuple[Array, Array]:
    """Goal configurations for picking fruit: IK (eq. 3–5, numerically) + collision-aware selection.

    The tool point is sent to ``fruit_xyz − standoff · approach`` with its z axis along ``approach``
    (5-DOF, :func:`solve_ik`); among the converged seeds, those within limits with
    ``clearance > margin`` qualify and the one nearest ``q_near`` is returned. The scene's pick
    targets are not obstacles, so the fruit never blocks its own goal.

    Args:
      arm: the arm. scene: an unbatched scene (vmap over scenes yourself).
      fruit_xyz: [..., 3] fruit centres, m.
      key: PRNG key or one per target; target i of a batch solved with one key equals the single
        problem solved with ``key=jax.random.fold_in(key, i)`` (flat index).
      approach: [..., 3] direction the gripper moves in; default :func:`default_approach` (horizontal,
        from the base's vertical axis toward the fruit).
      standoff: [...] m, distance the tool point stops short of the fruit along ``approach``.
      q_near: [..., n] rad, preferred configuration (default zeros clipped to the limits); also a seed.
      n_seeds: random seeds per target (static). margin: m. max_iters: static.
      pos_tol: m; ang_tol: rad.

    Returns:
      ``(q_goal [..., n] rad, ok [...] bool)``; where ``ok`` is False, ``q_goal`` is the seed of least
      residual (never NaN).

    Raises:
      InputError: wrong shapes, NaN/inf, missing key, batched scene.

    Example:
      >>> q_goal, ok = jp.ik(arm, scene, fruit_xyz, key=jax.random.key(0))   # fruit_xyz [B, 3]
    """
    arm = _check_arm(arm)
    if not isinstance(scene, Scene) or np.ndim(scene.sphere_mask) != 1:
        raise InputError(f"scene must be one unbatched jaxplan Scene, got {type(scene).__name__}")
    n, dtype = arm.n_joints, arm.T_parent_joint.dtype
    fruit = as_float_array(fruit_xyz, "fruit_xyz", (3,))
    batch_shape = fruit.shape[:-1]
    B = math.prod(batch_shape)
    if approach is None:
        a = np.asarray(default_approach(arm, jnp.asarray(fruit, dtype)), float)
    else:
        a = _unit(approach, batch_shape)
    so = _batched(as_float_array(standoff, "standoff"), "standoff", batch_shape, ())
    if q_near is None:
        qn = np.broadcast_to(np.clip(0.0, np.asarray(arm.lower), np.asarray(arm.upper)), batch_shape + (n,))
    else:
        qn = _batched(as_float_array(q_near, "q_near", (n,)), "q_near", batch_shape, (n,))
    qn = qn.reshape(B, n)
    max_iters = _count(max_iters, "max_iters", 1)
    tols = _tolerances(arm, pos_tol=pos_tol, ang_tol=ang_tol, damping=1e-2, rot_weight=0.1, max_step=0.5)
    m = jnp.asarray(float(as_float_array(margin, "margin")), dtype)
    q0 = _seeds(arm, key, batch_shape, qn[:, None], _count(n_seeds, "n_seeds", 1))
    R_t = np.zeros(batch_shape + (3, 3))
    R_t[..., :, 2] = a
    p_t = fruit - so[..., None] * a
    f = functools.partial(jnp.asarray, dtype=dtype)
    q, ok = _ik_core(arm, scene, q0, f(p_t.reshape(B, 3)), f(R_t.reshape(B, 3, 3)), f(qn), *tols, m,
                     max_iters=max_iters)
    return q.reshape(batch_shape + (n,)), ok.reshape(batch_shape)
