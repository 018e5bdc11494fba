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
from .kinematics import Arm, fk
from .scene import Scene

__all__ = ["IKResult", "solve_ik", "ik", "select_nearest", "default_approach"]

Array = jax.Array

_AXIS_MASK = {"position": (0.0, 0.0, 0.0), "approach": (0.0, 0.0, 1.0), "pose": (1.0, 1.0, 1.0)}
# ‖R[:, c] − R_t[:, c]‖² summed over the masked axes equals _ANG_DIV · sin²(θ/2), θ = the angle error.
_ANG_DIV = {"position": 1.0, "approach": 4.0, "pose": 8.0}
_FREEZE = 0.1  # a seed stops once both errors are below this fraction of their tolerances
_LAM_DOWN, _LAM_UP, _LAM_MIN, _LAM_MAX = 0.3, 5.0, 1e-7, 1e3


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
    r: Array
    J: Array
    cost: Array
    pos_err: Array
    ang_err: Array
    lam: Array
    done: Array
    iters: Array


def _tail(v: Array, ndim: int) -> Array:
    """A per-joint [n] vector shaped to broadcast against [..., n] of rank ``ndim`` (rank-safe)."""
    return v.reshape((1,) * (ndim - 1) + v.shape[-1:])


def _into_limits(arm: Arm, q: Array) -> Array:
    """Brings q [..., n] into the limits: wraps full-turn joints by 2π, clips the rest."""
    lo, hi = _tail(arm.lower.astype(q.dtype), q.ndim), _tail(arm.upper.astype(q.dtype), q.ndim)
    full_turn = (hi - lo) >= 2 * math.pi - 1e-4
    wrapped = lo + jnp.mod(q - lo, 2 * math.pi)
    q = jnp.where(full_turn & ((q < lo) | (q > hi)), wrapped, q)
    return jnp.clip(q, lo, hi)


def _residual(arm: Arm, q: Array, p_t: Array, R_t: Array, axis_w: Array, mode: str):
    """Residual, Jacobian and errors at q [B, K, n] for targets p_t [B, 1, 3], R_t [B, 1, 3, 3].

    Returns ``r [B, K, 12]``, ``J [B, K, 12, n]``, ``pos_err [B, K]`` m, ``ang_err [B, K]`` rad.
    ``axis_w`` [3] is the rotation weight (m) times the mode's axis mask.
    """
    frames = fk(arm, q)  # [B, K, n + 2, 4, 4]
    T = frames[..., -1, :, :]
    p = T[..., :3, 3]
    cols = jnp.swapaxes(T[..., :3, :3], -1, -2)  # row c = tool axis c, world frame
    dcols = cols - jnp.swapaxes(R_t, -1, -2)  # [B, K, 3, 3]
    omega = jnp.einsum("...kij,kj->...ki", frames[..., 1:-1, :3, :3], arm.axis.astype(q.dtype))  # [B, K, n, 3]
    origin = frames[..., 1:-1, :3, 3]
    Jp = jnp.cross(omega, p[..., None, :] - origin)  # [B, K, n, 3]
    Jr = jnp.cross(omega[..., :, None, :], cols[..., None, :, :])  # [B, K, n, 3, 3]
    w = axis_w.reshape(1, 1, 3, 1)
    r = jnp.concatenate([p - p_t, (dcols * w).reshape(q.shape[:-1] + (9,))], -1)
    J = jnp.concatenate([Jp, (Jr * w[:, :, None]).reshape(q.shape + (9,))], -1)
    J = jnp.swapaxes(J, -1, -2)
    pos_err = jnp.linalg.norm(p - p_t, axis=-1)
    mask = jnp.asarray(_AXIS_MASK[mode], q.dtype).reshape(1, 1, 3)
    s = jnp.sum(jnp.sum(dcols * dcols, -1) * mask, -1) / _ANG_DIV[mode]
    ang_err = 2.0 * jnp.arcsin(jnp.sqrt(jnp.clip(s, 0.0, 1.0)))
    assert r.shape == q.shape[:-1] + (12,) and J.shape == q.shape[:-1] + (12, q.shape[-1])
    return r, J, pos_err, ang_err


def _solve(arm, keys, p_t, R_t, q_seed, pos_tol, ang_tol, damping, rot_weight, max_step, *, mode, n_seeds, max_iters):
    """LM core on flat targets: keys [B], p_t [B, 3], R_t [B, 3, 3], q_seed [B, m, n] -> IKResult [B, K]."""
    n = arm.n_joints
    dtype = p_t.dtype
    lo, hi = arm.lower.astype(dtype), arm.upper.astype(dtype)
    q0 = jax.vmap(lambda k: jax.random.uniform(k, (n_seeds, n), dtype, lo, hi))(keys)
    q0 = _into_limits(arm, jnp.concatenate([q_seed.astype(dtype), q0], axis=1))  # [B, K, n]
    p_t, R_t = p_t[:, None], R_t[:, None]
    axis_w = rot_weight * jnp.asarray(_AXIS_MASK[mode], dtype)
    res = functools.partial(_residual, arm, p_t=p_t, R_t=R_t, axis_w=axis_w, mode=mode)

    def frozen(pe, ae):
        return (pe < _FREEZE * pos_tol) & (ae < _FREEZE * ang_tol)

    r, J, pe, ae = res(q0)
    shape = q0.shape[:-1]
    c = _Carry(jnp.int32(0), q0, r, J, jnp.sum(r * r, -1), pe, ae, jnp.full(shape, damping, dtype),
               frozen(pe, ae), jnp.zeros(shape, jnp.int32))

    def cond(c: _Carry):
        return (c.it < max_iters) & ~jnp.all(c.done)

    def body(c: _Carry):
        JT = jnp.swapaxes(c.J, -1, -2)
        A = JT @ c.J + c.lam[..., None, None] * jnp.eye(n, dtype=dtype)
        dq = -jnp.linalg.solve(A, JT @ c.r[..., None])[..., 0]
        norm = jnp.linalg.norm(dq, axis=-1, keepdims=True)
        dq = dq * jnp.minimum(1.0, max_step / jnp.maximum(norm, 1e-12))
        q_new = _into_limits(arm, c.q + dq)
        r2, J2, pe2, ae2 = res(q_new)
        cost2 = jnp.sum(r2 * r2, -1)
        acc = (cost2 < c.cost) & ~c.done

        def pick(new, old):
            return jnp.where(acc.reshape(acc.shape + (1,) * (new.ndim - acc.ndim)), new, old)

        lam = jnp.clip(jnp.where(acc, c.lam * _LAM_DOWN, c.lam * _LAM_UP), _LAM_MIN, _LAM_MAX)
        pe, ae = pick(pe2, c.pos_err), pick(ae2, c.ang_err)
        done = c.done | frozen(pe, ae)
        iters = jnp.where(c.done, c.iters, c.iters + 1)
        return _Carry(c.it + 1, pick(q_new, c.q), pick(r2, c.r), pick(J2, c.J), pick(cost2, c.cost), pe, ae,
                      jnp.where(c.done, c.lam, lam), done, iters)

    c = jax.lax.while_loop(cond, body, c)
    conv = (c.pos_err < pos_tol) & (c.ang_err < ang_tol)
    return IKResult(c.q, c.pos_err, c.ang_err, conv, c.iters)


_solve_core = jax.jit(_solve, static_argnames=("mode", "n_seeds", "max_iters"))


# ---------------------------------------------------------------------------------------------
# Host-side validation.


def _target_keys(key: Any, batch_shape: tuple[int, ...]) -> Array:
    """[B] typed keys, one per flat target (see the module docstring)."""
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
    B = math.prod(batch_shape)
    if key.shape == batch_shape:
        return key.reshape(B)
    if key.shape == ():
        return jax.vmap(jax.random.fold_in, (None, 0))(key, jnp.arange(B, dtype=jnp.uint32))
    raise InputError(f"key must be one key or one per target (batch shape {batch_shape}), got shape {key.shape}")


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
    dtype = arm.T_parent_joint.dtype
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
        R_t = np.broadcast_to(np.eye(3), batch_shape + (3, 3)).copy()
        if approach is not None:
            a = _batched(as_float_array(approach, "approach", (3,)), "approach", batch_shape, (3,))
            norm = np.linalg.norm(a, axis=-1, keepdims=True)
            if np.any(norm < 1e-9):
                raise InputError(f"approach must be non-zero, got {a[np.argmin(norm[..., 0])]}")
            R_t[..., :, 2] = a / norm  # only the z column is used in this mode
    else:
        raise InputError(f"target must have shape [..., 3] (positions) or [..., 4, 4] (poses), got {t.shape}")
    keys = _target_keys(key, batch_shape)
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
    scalars = [_positive(v, k) for k, v in (("pos_tol", pos_tol), ("ang_tol", ang_tol), ("damping", damping),
                                            ("max_step", max_step))]
    rw = float(as_float_array(rot_weight, "rot_weight"))
    if rw < 0:
        raise InputError(f"rot_weight must be >= 0, got {rw}")
    f = functools.partial(jnp.asarray, dtype=dtype)
    res = _solve_core(arm, keys, f(p_t.reshape(B, 3)), f(R_t.reshape(B, 3, 3)), f(qs), *map(f, scalars[:3]),
                      f(rw), f(scalars[3]), mode=mode, n_seeds=n_seeds, max_iters=max_iters)
    K = res.q.shape[1]
    return IKResult(*(x.reshape(batch_shape + x.shape[1:]) for x in res))._replace(
        q=res.q.reshape(batch_shape + (K, n)))


# ---------------------------------------------------------------------------------------------
# Goal selection.


def default_approach(arm: Arm, fruit_xyz: Array) -> Array:
    """Horizontal approach from the base's vertical axis toward the fruit.

    The unit vector of the fruit's world-xy offset from the base origin (z = 0); world +x where the
    fruit is within 1 mm of straight above or below the base.

    Args:
      fruit_xyz: [..., 3] m. Returns: [..., 3] unit vectors.
    """
    fruit_xyz = jnp.asarray(fruit_xyz)
    d = fruit_xyz - arm.T_world_base[:3, 3].astype(fruit_xyz.dtype).reshape((1,) * (fruit_xyz.ndim - 1) + (3,))
    d = d * jnp.asarray([1.0, 1.0, 0.0], d.dtype).reshape((1,) * (d.ndim - 1) + (3,))
    norm = jnp.linalg.norm(d, axis=-1, keepdims=True)
    x = jnp.asarray([1.0, 0.0, 0.0], d.dtype).reshape((1,) * (d.ndim - 1) + (3,))
    return jnp.where(norm > 1e-3, d / jnp.maximum(norm, 1e-3), x)


def select_nearest(arm: Arm, scene: Scene, q_candidates: Array, ok_mask: Array, q_near: Array, margin) -> tuple[Array, Array]:
    """The candidate nearest ``q_near`` among those that are ok, within limits and collision-free.

    Args:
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


def _ik(arm, scene, keys, p_t, R_t, q_seed, q_near, pos_tol, ang_tol, damping, rot_weight, max_step, margin, *,
        n_seeds, max_iters):
    res = _solve(arm, keys, p_t, R_t, q_seed, pos_tol, ang_tol, damping, rot_weight, max_step, mode="approach",
                 n_seeds=n_seeds, max_iters=max_iters)
    q, ok = select_nearest(arm, scene, res.q, res.converged, q_near, margin)
    best = jnp.argmin(res.pos_err / pos_tol + res.ang_err / ang_tol, axis=-1)
    q_best = jnp.take_along_axis(res.q, best[:, None, None], axis=1)[:, 0]
    return jnp.where(ok[:, None], q, q_best), ok


_ik_core = jax.jit(_ik, static_argnames=("n_seeds", "max_iters"))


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
    (5-DOF); among the converged seeds, those within limits with ``clearance > margin`` qualify and
    the one nearest ``q_near`` is returned. The scene's pick targets are not obstacles, so the fruit
    itself never blocks its own goal.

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
        a = _batched(as_float_array(approach, "approach", (3,)), "approach", batch_shape, (3,))
        norm = np.linalg.norm(a, axis=-1, keepdims=True)
        if np.any(norm < 1e-9):
            raise InputError(f"approach must be non-zero, got {a[np.argmin(norm[..., 0])]}")
        a = a / norm
    so = _batched(as_float_array(standoff, "standoff"), "standoff", batch_shape, ())
    if q_near is None:
        qn = np.broadcast_to(np.clip(0.0, np.asarray(arm.lower), np.asarray(arm.upper)), batch_shape + (n,))
    else:
        qn = _batched(as_float_array(q_near, "q_near", (n,)), "q_near", batch_shape, (n,))
    keys = _target_keys(key, batch_shape)
    n_seeds = _count(n_seeds, "n_seeds", 1)
    max_iters = _count(max_iters, "max_iters", 1)
    m = float(as_float_array(margin, "margin"))
    R_t = np.zeros(batch_shape + (3, 3))
    R_t[..., :, 2] = a
    p_t = fruit - so[..., None] * a
    f = functools.partial(jnp.asarray, dtype=dtype)
    q, ok = _ik_core(arm, scene, keys, f(p_t.reshape(B, 3)), f(R_t.reshape(B, 3, 3)), f(qn.reshape(B, 1, n)),
                     f(qn.reshape(B, n)), f(_positive(pos_tol, "pos_tol")), f(_positive(ang_tol, "ang_tol")),
                     f(1e-2), f(0.1), f(0.5), f(m), n_seeds=n_seeds, max_iters=max_iters)
    return q.reshape(batch_shape + (n,)), ok.reshape(batch_shape)
