"""Path post-processing (paper §III.C, eq. 14–15): dense checks, shortcutting, B-spline smoothing, timing.

A path is a padded array ``path [W, n]`` rad plus a count ``n_waypoints`` (int scalar array); rows at
or past the count repeat the last waypoint, so padded segments have zero length. Every function
takes and returns that form with fixed shapes and is written for one path: ``jax.vmap`` it for a
batch. Shape-setting knobs (``max_samples``, ``n_iters``, ``n_out``, ``n_control``, ``degree``) are
static; resolutions, margins and thresholds may be traced.

Resolution of the dense check. Along a joint-space segment, a sphere centre ``c`` on link k moves
with ``ċ = Σ_{j≤k} q̇_j a_j × (c − o_j)``, so its path between two samples whose joints differ by
at most δ (∞-norm) has length ≤ ``δ · Σ_{j≤k} R_j``, where ``R_j`` bounds the distance of ``c`` from
joint j's axis over all configurations (:func:`motion_bound`). Every point of that path lies within
half of it of one of the two samples, and sphere–obstacle distance is 1-Lipschitz in the centre,
so: checking samples at ``clearance > margin`` with ``margin ≥ max(motion_bound)/2`` certifies the
whole segment against obstacles, and ``margin ≥ max(motion_bound)`` also against self-collision
(both spheres of a pair move).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .errors import ConfigError
from .geometry import is_free
from .kinematics import Arm, tool_pose
from .scene import Scene

Array = jax.Array

__all__ = [
    "SmoothResult", "motion_bound", "segment_free", "path_free", "paths_free", "shortcut", "clamped_knots",
    "bspline_basis", "bspline", "reduce_inflections", "resample", "fit_bspline_lsq", "smooth",
    "time_scale", "sample_trajectory", "path_length", "ee_path_length",
]  # fmt: skip


def _canonical(path: Array, n_waypoints: Array) -> tuple[Array, Array]:
    """Clips the count to [1, W] and makes rows past it repeat the last waypoint."""
    W = path.shape[0]
    c = jnp.clip(jnp.asarray(n_waypoints, jnp.int32), 1, W)
    return path[jnp.minimum(jnp.arange(W), c - 1)], c


def _norm(x: Array) -> Array:
    """Euclidean norm over the last axis with a zero (not NaN) gradient at 0."""
    sq = jnp.sum(x * x, -1)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


# ---------------------------------------------------------------------------------------------
# Dense collision checks.


def lever_arms(arm: Arm) -> Array:
    """[S, n] ``R_j``: an upper bound on sphere s's distance from joint j's axis, in any configuration (m).

    Exact for the sphere's own joint; for an earlier joint, the distance of the next joint origin from
    the axis plus the chain of fixed link offsets to the sphere (triangle inequality). 0 for joints
    that do not move the sphere. Turning joint j by δ moves the centre at most ``δ R_j``.
    """
    n = arm.n_joints
    t = arm.T_parent_joint[:, :3, 3]  # [n, 3] origin of joint i in link i-1's frame
    a = arm.axis  # [n, 3], the same in joint and link frame (rotation about it keeps it)
    tn = _norm(t)
    C = jnp.concatenate([jnp.zeros(1, tn.dtype), jnp.cumsum(tn)])  # C[m] = Σ_{i<m} ‖t_i‖
    c = arm.sphere_center  # [S, 3] in the sphere's link frame
    k = arm.sphere_link[:, None]  # [S, 1]; link k is moved by joints 0..k-1
    j = np.arange(n)[None, :]  # [1, n], joint j (0-based) turns link j+1

    def perp(p, ax):
        return _norm(p - jnp.sum(p * ax, -1, keepdims=True) * ax)

    own = perp(c[:, None, :], a[None, :, :])  # [S, n], the sphere on link j+1
    nxt = perp(t[np.minimum(np.arange(n) + 1, n - 1)], a)[None, :]  # [1, n], origin of link j+2 from joint j's axis
    chain = jnp.where(j + 2 < k, C[k] - C[np.minimum(j + 2, n)], 0.0)  # [S, n], ‖o_{j+2} → o_k‖ bound
    r = jnp.where(k == j + 1, own, nxt + chain + _norm(c)[:, None])
    return jnp.where(j + 1 <= k, r, 0.0)


def motion_bound(arm: Arm, resolution: Array | float) -> Array:
    """Upper bound on how far each collision sphere's centre moves between two dense samples.

    For sphere s on link k and each joint j ≤ k that moves it, ``R_j`` bounds its distance from
    joint j's axis: exactly ``‖c − (c·a_k)a_k‖`` for the link's own joint, and for an earlier joint
    the distance of the next joint origin from the axis (fixed in link j's frame) plus the chain of
    fixed link offsets to the sphere (triangle inequality; distance to a line is 1-Lipschitz).
    With samples at most δ = ``resolution`` apart in ∞-norm the centre's path between them is at
    most ``δ Σ_j R_j`` long (module docstring), which is what this returns.

    Args:
      arm: the arm.
      resolution: δ, rad (max joint difference between consecutive samples).

    Returns:
      [S] bound per sphere, m (0 for base spheres). ``jnp.max`` of it is the arm's bound.
    """
    return jnp.asarray(resolution, arm.sphere_radius.dtype) * jnp.sum(lever_arms(arm), axis=-1)


def segment_free(
    arm: Arm, scene: Scene, qa: Array, qb: Array, resolution: Array | float, margin: Array | float = 0.0,
    *, max_samples: int = 64,
) -> Array:
    """Dense check of the straight joint-space segment ``qa → qb``.

    The segment is sampled at ``max_samples`` evenly spaced points (ends included), each tested with
    :func:`jaxplan.geometry.is_free` (joint limits and ``clearance > margin``). Consecutive samples
    must be at most ``resolution`` apart in ∞-norm; a segment longer than
    ``resolution · (max_samples − 1)`` cannot be checked at that resolution and is reported not
    free (conservative). See :func:`motion_bound` for the link motion this resolution implies.

    Args:
      qa, qb: [n] end configurations, rad.
      resolution: max joint step between samples, rad.
      margin: required clearance at every sample, m.
      max_samples: static number of samples (≥ 2).

    Returns:
      [] bool.
    """
    assert max_samples >= 2, "max_samples must be >= 2"
    s = jnp.linspace(0.0, 1.0, max_samples, dtype=qa.dtype)[:, None]
    q = (1.0 - s) * qa[None, :] + s * qb[None, :]  # [M, n], exact ends
    step = jnp.max(jnp.abs(qb - qa)) / (max_samples - 1)
    return (step <= resolution) & jnp.all(is_free(arm, scene, q, margin))


_SEG_EPS = 1e-6  # relative slack so float32 rounding never leaves a step above `resolution`


def _steps(span: Array, resolution: Array) -> Array:
    """int32 steps of at most ``resolution`` (with :data:`_SEG_EPS` slack) that cover ∞-norm ``span``; at least 1."""
    return jnp.maximum(1.0, jnp.ceil(span / resolution * (1.0 + _SEG_EPS))).astype(jnp.int32)


def segment_counts(path: Array, n_waypoints: Array, resolution: Array) -> Array:
    """[B, W-1] int32 samples per segment (its start included, its end not); 0 past the count."""
    k = _steps(jnp.max(jnp.abs(path[:, 1:] - path[:, :-1]), axis=-1), resolution)
    return jnp.where(jnp.arange(path.shape[1] - 1)[None, :] < n_waypoints[:, None] - 1, k, 0)


def densify_samples(path: Array, n_waypoints: Array, k: Array, M: int) -> tuple[Array, Array]:
    """``k[b, j]`` samples on segment j, then the last waypoint, padded with it to ``M``."""
    B, W, n = path.shape
    last = path[jnp.arange(B), n_waypoints - 1]  # [B, n]
    m = jnp.arange(M)
    if W == 1:
        return jnp.broadcast_to(last[:, None], (B, M, n)), jnp.broadcast_to(m[None] < 1, (B, M))
    cum = jnp.cumsum(k, axis=-1)  # [B, W-1]
    j = jnp.minimum(jax.vmap(lambda c: jnp.searchsorted(c, m, side="right"))(cum), W - 2)  # segment of m
    kj = jnp.take_along_axis(k, j, -1)
    t = (m[None] - (jnp.take_along_axis(cum, j, -1) - kj)) / jnp.maximum(kj, 1)
    p0 = jnp.take_along_axis(path, j[..., None], 1)
    p1 = jnp.take_along_axis(path, j[..., None] + 1, 1)
    q = p0 + t[..., None].astype(path.dtype) * (p1 - p0)
    q = jnp.where((m[None] >= cum[:, -1:])[..., None], last[:, None], q)  # final sample and padding
    return q, m[None] < cum[:, -1:] + 1


#: Default static sample capacity of a whole-path check (:func:`path_free`; at least this for the smoothed curve's).
PATH_SAMPLES = 1024

#: Samples a whole-path check tests at once (:func:`paths_free`): the samples go through
#: :func:`jaxplan.geometry.is_free` in a loop over chunks of this many, so a vmapped batch holds the
#: (sample, sphere, obstacle) table of one chunk per problem instead of all 1,024–2,048 samples
#: (:mod:`jaxplan.memory`'s finish stage).
CHECK_CHUNK = 256

#: Default samples per output row of the smoothed curve's check (:func:`smooth`'s ``curve_samples``).
CURVE_SAMPLES = 8


def curve_check_samples(n_out: int, curve_samples: int = CURVE_SAMPLES) -> int:
    """Static sample capacity of the smoothed curve's dense check in :func:`smooth`."""
    return max(curve_samples * n_out, PATH_SAMPLES)


def path_free(
    arm: Arm, scene: Scene, path: Array, n_waypoints: Array, resolution: Array | float,
    margin: Array | float = 0.0, *, max_samples: int = PATH_SAMPLES,
) -> Array:
    """[] bool: the whole path ``[W, n]`` rad, sampled at most ``resolution`` apart, is free.

    Samples are spread along the path by segment length (:func:`densify_samples`), so a path of many
    short steps costs no more than one long segment of the same length. A path that needs more than
    ``max_samples`` (static) samples at this resolution is reported not free (conservative).
    """
    return paths_free(arm, scene, [(path, n_waypoints, max_samples)], resolution, margin)[0]


def paths_free(
    arm: Arm, scene: Scene, paths: Sequence[tuple[Array, Array, int]], resolution: Array | float,
    margin: Array | float = 0.0,
) -> Array:
    """[P] bool: :func:`path_free` of P paths ``(path [W_p, n], n_waypoints [], max_samples)`` of any
    capacities, their samples checked in one :func:`jaxplan.geometry.is_free` call (one collision
    program where P separate checks would compile P)."""
    samples, masks, fits = [], [], []
    for path, n_waypoints, max_samples in paths:
        path, c = _canonical(path, n_waypoints)
        res = jnp.asarray(resolution, path.dtype)
        k = segment_counts(path[None], c[None], res)
        q, mask = densify_samples(path[None], c[None], k, max_samples)
        samples.append(q[0]), masks.append(mask[0]), fits.append(jnp.sum(k) + 1 <= max_samples)
    ok = _chunked_is_free(arm, scene, jnp.concatenate(samples), margin) | ~jnp.concatenate(masks)
    ends = np.cumsum([0] + [len(q) for q in samples])
    return jnp.stack([f & jnp.all(ok[a:b]) for f, a, b in zip(fits, ends[:-1], ends[1:])])


def _chunked_is_free(arm: Arm, scene: Scene, q: Array, margin: Array | float) -> Array:
    """[M] :func:`jaxplan.geometry.is_free` of ``q [M, n]``, :data:`CHECK_CHUNK` samples at a time
    (``lax.map``; the last chunk is padded with the last sample, whose answers are dropped)."""
    M, n = q.shape
    C = min(CHECK_CHUNK, M)
    pad = -M % C
    if pad:
        q = jnp.concatenate([q, jnp.broadcast_to(q[-1:], (pad, n))])
    return jax.lax.map(lambda x: is_free(arm, scene, x, margin), q.reshape(-1, C, n)).reshape(-1)[:M]


# ---------------------------------------------------------------------------------------------
# Shortcutting.


def _attempt(p: Array, c: Array, key: Array, a: Array) -> dict[str, Array]:
    """Attempt ``a`` of :func:`shortcut` drawn from the path ``p`` (count ``c``): its segment ``qa → qb``,
    whether it applies to this path (``valid``) and what replacing the path's middle with it needs."""
    k1, k2, k3 = jax.random.split(jax.random.fold_in(key, a), 3)
    # Waypoints (even attempts): a = p[i], b = p[j], kept as they are.
    i = jax.random.randint(k1, (), 0, jnp.maximum(c - 2, 1))
    j = jax.random.randint(k2, (), i + 2, jnp.maximum(c, i + 3))
    i, j = jnp.where(a == 0, 0, i), jnp.where(a == 0, c - 1, j)
    # Points inside edges e1 < e2 (odd attempts): a on p[e1] → p[e1+1], b on p[e2] → p[e2+1].
    e1 = jax.random.randint(k1, (), 0, jnp.maximum(c - 2, 1))
    e2 = jax.random.randint(k2, (), e1 + 1, jnp.maximum(c - 1, e1 + 2))
    s, t = jax.random.uniform(k3, (2,), p.dtype)
    pa, pb = p[e1] + s * (p[e1 + 1] - p[e1]), p[e2] + t * (p[e2 + 1] - p[e2])
    inner = a % 2 == 1
    W = p.shape[0]
    c_new = jnp.where(inner, c + 2 - (e2 - e1), c - (j - i - 1))
    valid = jnp.where(inner, (c >= 3) & (e2 <= c - 2) & (c_new <= W), (c >= 3) & (j <= c - 1))
    return {"qa": jnp.where(inner, pa, p[i]), "qb": jnp.where(inner, pb, p[j]), "valid": valid, "c_new": c_new,
            "inner": inner, "i": i, "j": j, "e1": e1, "e2": e2}


def _cut(p: Array, c: Array, at: dict[str, Array]) -> Array:
    """The path with attempt ``at``'s segment in place of its middle (inner: p[..e1], a, b, p[e2+1..];
    waypoints: p[..i], p[j..]); rows past the new count repeat the goal."""
    idx = jnp.arange(p.shape[0])
    inner, e1, e2, i, j = at["inner"], at["e1"], at["e2"], at["i"], at["j"]
    src_in = jnp.where(idx <= e1, idx, idx + e2 - e1 - 2)  # rows e1+1, e1+2 are overwritten by a, b
    src_wp = jnp.where(idx <= i, idx, idx + j - i - 1)
    q = p[jnp.minimum(jnp.where(inner, src_in, src_wp), c - 1)]
    q = jnp.where(inner & (idx == e1 + 1)[:, None], at["qa"], q)
    return jnp.where(inner & (idx == e1 + 2)[:, None], at["qb"], q)


def shortcut(
    arm: Arm, scene: Scene, path: Array, n_waypoints: Array, key: Array, n_iters: int = 48,
    resolution: Array | float = 0.05, margin: Array | float = 0.0, *, max_samples: int = 128,
    per_round: int = 4,
) -> tuple[Array, Array]:
    """Random shortcutting, in two kinds of attempt that never lengthen the path (triangle inequality):

    * even attempts, between waypoints: pick i < j − 1; if ``i → j`` is free, drop those between
      (attempt 0 tries start → goal);
    * odd attempts, between points inside two edges (OMPL's ``shortcutPath`` idea): a on edge
      e1 and b on edge e2 > e1, at uniform fractions; if ``a → b`` is free, the waypoints between are
      replaced by a, b. It cuts the corners that waypoint shortcuts cannot — long tree edges (an
      RRT-Connect path's half-radian steps) leave few waypoints to pick — and may add one waypoint.

    The attempts run in ``n_iters`` rounds of ``per_round``, all drawn from the round's path, their
    segments checked in one collision call of ``max_samples`` rows: each segment takes the samples
    its length needs (``⌈‖qb − qa‖∞ / resolution⌉ + 1``, ends included), in attempt order while
    they fit, and the first free one is applied (the later ones were drawn from a path that no
    longer exists). A segment longer than ``resolution · (max_samples − 1)`` is rejected unchecked.
    With ``per_round = 1`` a round is one attempt, as in a plain loop of attempts; more attempts a
    round use the rows a short segment leaves: on the planner's table-top paths an attempt's
    segment needed 74 of the 128 rows on average (median 71; a quarter spanned more than 2.54 rad).
    The defaults, 48 rounds of 4, against the 64 single attempts of 128 rows before (2-core CPU,
    raw planner paths, vmapped in calls of 16, 3 alternated runs): 115 table-top paths 0.5 %
    shorter (median 6.306 → 6.238 rad) in 1.18 → 1.06 s, 64 orchard paths (obstacle ratio 0.35)
    the same length (3.562 → 3.563 rad) in 6.43 → 4.58 s. Start and goal are kept exactly. Fixed
    buffers, ``lax.fori_loop``.

    Args:
      path: [W, n] rad; n_waypoints: [] int. key: PRNG key.
      n_iters: static number of rounds (collision calls). resolution, margin: as :func:`segment_free`.
      max_samples: static rows of a round's collision call, so a shortcut spans at most
        ``resolution · (max_samples − 1)`` rad (∞-norm; 2.54 rad at the planner's 0.02). At 64
        (1.26 rad) the 32 peer table-top problems' paths were 1.06x OMPL's (median, 27 both
        solved); at 128, 0.97x, for 6 % more planning time.
      per_round: static attempts a round draws (1: one attempt a call, each with its own samples).

    Returns:
      ``(path [W, n], n_waypoints [])``: compacted and re-padded.
    """
    assert max_samples >= 2 and per_round >= 1, "max_samples must be >= 2 and per_round >= 1"
    path, c = _canonical(path, n_waypoints)
    R, M = max_samples, per_round
    res = jnp.asarray(resolution, path.dtype)
    rows = jnp.arange(R)

    def body(r, carry):
        p, c = carry
        ats = [_attempt(p, c, key, r * M + m) for m in range(M)]
        # Each attempt's samples, in attempt order while they fit the round's rows.
        start, ends, fit = jnp.int32(0), [], []
        for m, at in enumerate(ats):
            need = _steps(jnp.max(jnp.abs(at["qb"] - at["qa"])), res) + 1
            ok = at["valid"] & (start + need <= R)
            fit.append(ok)
            ends.append(start + jnp.where(ok, need, 0))
            start = ends[-1]
        ends, fit = jnp.stack(ends), jnp.stack(fit)
        st = jax.tree.map(lambda *x: jnp.stack(x), *ats)  # [M, ...] per field
        owner = jnp.minimum(jnp.searchsorted(ends, rows, side="right"), M - 1)  # [R] the attempt of each row
        first = jnp.concatenate([jnp.zeros(1, jnp.int32), ends[:-1]])[owner]
        s = ((rows - first) / jnp.maximum(ends[owner] - first - 1, 1)).astype(path.dtype)[:, None]
        qa, qb = st["qa"][owner], st["qb"][owner]
        free = is_free(arm, scene, (1.0 - s) * qa + s * qb, margin) | (rows >= ends[-1])  # exact ends
        clear = fit & ~jnp.any((owner[None] == jnp.arange(M)[:, None]) & ~free[None], axis=1)  # [M]
        m = jnp.argmax(clear)
        at = jax.tree.map(lambda x: x[m], st)
        ok = clear[m]
        return jnp.where(ok, _cut(p, c, at), p), jnp.where(ok, at["c_new"], c)

    return jax.lax.fori_loop(0, n_iters, body, (path, c))


# ---------------------------------------------------------------------------------------------
# B-splines, eq. 14.


def clamped_knots(n_control: int, degree: int = 4) -> np.ndarray:
    """Clamped uniform knot vector on [0, 1]: ``p+1`` zeros, uniform interior knots, ``p+1`` ones.

    Returns:
      [n_control + degree + 1] numpy (static) knots.
    """
    if not 1 <= degree < n_control:
        raise ConfigError(f"need 1 <= degree < n_control, got degree={degree}, n_control={n_control}")
    inner = np.linspace(0.0, 1.0, n_control - degree + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def bspline_basis(u: Array, n_control: int, degree: int = 4) -> Array:
    """Cox–de Boor basis ``N_{i,p}(u)`` of eq. 14 on the clamped uniform knots.

    Args:
      u: [M] parameters in [0, 1]. n_control: K (static). degree: p (static, < K).

    Returns:
      [M, K]; rows are non-negative and sum to 1; ``u = 1`` falls in the last non-empty span.
    """
    t = clamped_knots(n_control, degree)
    u = jnp.clip(jnp.asarray(u), 0.0, 1.0)
    span = jnp.clip(jnp.searchsorted(jnp.asarray(t, u.dtype), u, side="right") - 1, degree, n_control - 1)
    N = jax.nn.one_hot(span, len(t) - 1, dtype=u.dtype)  # [M, K+p] degree-0 basis
    for d in range(1, degree + 1):
        m = len(t) - 1 - d  # number of degree-d functions
        den_l, den_r = t[d : d + m] - t[:m], t[d + 1 : d + 1 + m] - t[1 : 1 + m]
        inv_l = jnp.asarray(np.where(den_l > 0, 1.0 / np.where(den_l > 0, den_l, 1.0), 0.0), u.dtype)
        inv_r = jnp.asarray(np.where(den_r > 0, 1.0 / np.where(den_r > 0, den_r, 1.0), 0.0), u.dtype)
        left = (u[:, None] - jnp.asarray(t[:m], u.dtype)[None, :]) * inv_l[None, :]
        right = (jnp.asarray(t[d + 1 : d + 1 + m], u.dtype)[None, :] - u[:, None]) * inv_r[None, :]
        N = left * N[:, :m] + right * N[:, 1 : m + 1]
    assert N.shape == (u.shape[0], n_control)
    return N


def bspline(control: Array, degree: int = 4, n_samples: int = 64) -> Array:
    """Eq. 14, ``B(u) = Σ_i N_{i,p}(u) P_i``, at ``n_samples`` uniform ``u`` in [0, 1].

    Clamped uniform knots, so ``B(0) = P_0`` and ``B(1) = P_{K−1}``. With fewer than ``p + 1``
    control points the degree falls back to ``K − 1`` (static: K is a shape). A polygon with a
    dynamic count in a fixed buffer can instead be padded by repeating its last point: the clamped
    curve still interpolates both ends and stays in the polygon's convex hull (two distinct points
    give the straight segment between them, as degree 1 would), at a non-uniform speed.

    Args:
      control: [K, n] control points P_i. degree: p (static). n_samples: static.

    Returns:
      [n_samples, n].
    """
    K = control.shape[0]
    p = min(degree, K - 1)
    if K == 1:
        return jnp.broadcast_to(control, (n_samples, control.shape[1]))
    u = jnp.linspace(0.0, 1.0, n_samples, dtype=control.dtype)
    out = bspline_basis(u, K, p) @ control
    return out.at[0].set(control[0]).at[-1].set(control[-1])  # exact ends whatever the matmul precision


# ---------------------------------------------------------------------------------------------
# Eq. 15: inflection-point noise reduction and least-squares fit.


def reduce_inflections(
    path: Array, n_waypoints: Array, angle_threshold: Array | float = np.pi / 4, strength: Array | float = 0.25
) -> tuple[Array, Array]:
    """Inflection-point noise reduction before the least-squares fit (our reading of eq. 15).

    Eq. 15 as printed, ``A_0 t(1−t)³ + A_1 t(1−t)² + A_2 t² + A_3 t³ + b``, is garbled (its weights
    do not sum to 1, so it is not affine-invariant). We read it as the cubic Bernstein blend
    ``B(t) = (1−t)³A_0 + 3t(1−t)²A_1 + 3t²(1−t)A_2 + t³A_3`` of four adjacent points with ``b = 0``,
    applied at each sharp waypoint ``P_i`` (turning angle between ``P_i − P_{i−1}`` and
    ``P_{i+1} − P_i`` above ``angle_threshold``) with ``A = (P_{i−1}, P_i, P_i, P_{i+1})`` at
    ``t = ½``: ``P_i ← P_i + ¼ (½(P_{i−1} + P_{i+1}) − P_i)``. ``strength`` generalises the ¼.
    All corners are updated at once from the input; start, goal and the count are unchanged.

    Args:
      path: [W, n] rad; n_waypoints: [] int.
      angle_threshold: rad. strength: fraction of the way towards the neighbours' midpoint.

    Returns:
      ``(path [W, n], n_waypoints [])``.
    """
    path, c = _canonical(path, n_waypoints)
    prev, mid, nxt = path[:-2], path[1:-1], path[2:]
    d1, d2 = mid - prev, nxt - mid
    n1, n2 = _norm(d1), _norm(d2)
    cos = jnp.sum(d1 * d2, -1) / jnp.maximum(n1 * n2, 1e-12)
    sharp = (n1 > 0) & (n2 > 0) & (cos < jnp.cos(angle_threshold)) & (jnp.arange(1, path.shape[0] - 1) < c - 1)
    moved = mid + strength * (0.5 * (prev + nxt) - mid)
    return path.at[1:-1].set(jnp.where(sharp[:, None], moved, mid)), c


def resample(path: Array, n_waypoints: Array, n_out: int) -> Array:
    """``n_out`` points evenly spaced in joint-space arc length along the polyline (ends exact).

    Args:
      path: [W, n] rad; n_waypoints: [] int. n_out: static, ≥ 2.

    Returns:
      [n_out, n].
    """
    path, c = _canonical(path, n_waypoints)
    s = jnp.concatenate([jnp.zeros(1, path.dtype), jnp.cumsum(_norm(path[1:] - path[:-1]))])  # [W]
    sigma = jnp.linspace(0.0, 1.0, n_out, dtype=path.dtype) * s[-1]
    i = jnp.clip(jnp.searchsorted(s, sigma, side="right") - 1, 0, jnp.maximum(c - 2, 0))
    j = jnp.minimum(i + 1, c - 1)
    f = jnp.clip((sigma - s[i]) / jnp.maximum(s[j] - s[i], 1e-12), 0.0, 1.0)[:, None]
    out = (1.0 - f) * path[i] + f * path[j]
    return out.at[0].set(path[0]).at[-1].set(path[c - 1])


def fit_bspline_lsq(
    points: Array, n_control: int, degree: int = 4, *, u: Array | None = None, ridge: float = 1e-6
) -> Array:
    """Least-squares control points of a clamped B-spline (eq. 14) through ``points``, ends pinned.

    Solves ``min ‖A X − Y‖² + λ‖X‖²`` for the interior control points (normal equations,
    ``jnp.linalg.solve``), with ``P_0 = points[0]`` and ``P_{K−1} = points[−1]`` fixed so the curve
    starts and ends exactly there. ``λ = ridge · mean(diag(AᵀA))`` only guards rank deficiency.

    Args:
      points: [M, n] samples. n_control: K (static, ≥ 2). degree: p (static; falls back to K − 1).
      u: [M] parameters of the samples, 0 first and 1 last (default: uniform).

    Returns:
      [K, n] control points.
    """
    M, K = points.shape[0], n_control
    p = min(degree, K - 1)
    if K < 2:
        raise ConfigError(f"n_control must be >= 2, got {K}")
    p0, p1 = points[0], points[-1]
    if K == 2:
        return jnp.stack([p0, p1])
    u = jnp.linspace(0.0, 1.0, M, dtype=points.dtype) if u is None else u
    A = bspline_basis(u, K, p)  # [M, K]
    Ai = A[:, 1:-1]
    rhs = points - A[:, :1] * p0[None, :] - A[:, -1:] * p1[None, :]
    G = Ai.T @ Ai
    lam = ridge * jnp.trace(G) / (K - 2)
    X = jnp.linalg.solve(G + lam * jnp.eye(K - 2, dtype=G.dtype), Ai.T @ rhs)
    return jnp.concatenate([p0[None], X, p1[None]])


class SmoothResult(NamedTuple):
    """Output of :func:`smooth`.

    Attributes:
      path: [n_out, n] rad, padded (rows past the count repeat the goal).
      n_waypoints: [] int32 count (``n_out`` when smoothed, the shortcut count otherwise).
      used_smoothed: [] bool, False when the B-spline failed the re-check and the shortcut path
        was returned.
      input_free: [] bool, :func:`path_free` of the input path when ``smooth(..., check_input=M)``
        asked for it (None otherwise).
    """

    path: Array
    n_waypoints: Array
    used_smoothed: Array
    input_free: Array | None = None


def smooth(
    arm: Arm, scene: Scene, path: Array, n_waypoints: Array, key: Array, *,
    n_out: int = 64, resolution: Array | float = 0.05, margin: Array | float = 0.0,
    n_iters: int = 48, n_control: int = 12, degree: int = 4, n_fit: int = 128,
    angle_threshold: Array | float = np.pi / 4, strength: Array | float = 0.25,
    max_samples: int = 128, curve_samples: int = CURVE_SAMPLES, check_input: int = 0, per_round: int = 4,
) -> SmoothResult:
    """Shortcut → inflection reduction → degree-4 B-spline LSQ fit → dense resample, re-checked (§III.C).

    The reduced shortcut polyline is resampled to ``n_fit`` points evenly spaced in arc length
    (so the fit has fixed shape whatever the count), fitted by :func:`fit_bspline_lsq` with
    ``n_control`` control points, and the curve sampled at ``n_out`` uniform parameters. That
    polyline is re-checked with :func:`path_free` (joint limits and ``clearance > margin``, each
    segment at ``curve_samples`` samples, at most ``resolution`` apart). Where it fails, the
    shortcut path itself, padded to ``n_out`` rows, is returned instead (``used_smoothed = False``;
    its shortcut segments were checked, the rest are the input's). A path that shortcuts to one
    straight segment (start = goal included) is returned as that segment: a curve would only
    resample the line (with rounding jitter). Start and goal are exact.

    Args:
      path: [W, n] rad; n_waypoints: [] int; key: PRNG key for shortcutting.
      n_out: static output capacity (≥ W). resolution: rad. margin: m.
      n_iters, max_samples, per_round: static, for :func:`shortcut`. n_control, degree, n_fit: static fit sizes.
      angle_threshold, strength: :func:`reduce_inflections` (eq. 15). curve_samples: static.
      check_input: static; when > 0, the input path is also re-checked with :func:`path_free` at
        ``max_samples=check_input``, in the same collision call as the curve (one collision
        program instead of two when a caller needs both), into ``SmoothResult.input_free``.

    Returns:
      :class:`SmoothResult` ``(path [n_out, n], n_waypoints [], used_smoothed [], input_free [] or None)``.

    Raises:
      ConfigError: ``n_out`` smaller than the input capacity W.

    Example:
      >>> res = smooth(arm, scene, path, n, key, n_out=64, resolution=0.02, margin=0.01)
    """
    W = path.shape[0]
    if n_out < W:
        raise ConfigError(f"n_out must be >= the path capacity W = {W} (the fallback is padded), got {n_out}")
    ps, cs = shortcut(arm, scene, path, n_waypoints, key, n_iters, resolution, margin, max_samples=max_samples, per_round=per_round)
    pr, cr = reduce_inflections(ps, cs, angle_threshold, strength)
    ctrl = fit_bspline_lsq(resample(pr, cr, n_fit), n_control, degree)
    curve = bspline(ctrl, degree, n_out)
    curve = curve.at[0].set(ps[0]).at[-1].set(ps[cs - 1])
    checks = [(curve, jnp.int32(n_out), curve_check_samples(n_out, curve_samples))]
    checks += [(path, n_waypoints, check_input)] if check_input > 0 else []
    free = paths_free(arm, scene, checks, resolution, margin)
    ok = (cs > 2) & free[0]
    fallback = ps[jnp.minimum(jnp.arange(n_out), cs - 1)]
    out = jnp.where(ok, curve, fallback)
    return SmoothResult(out, jnp.where(ok, jnp.int32(n_out), cs).astype(jnp.int32), ok, free[1] if check_input > 0 else None)


# ---------------------------------------------------------------------------------------------
# Time scaling and lengths.


def _segment_profile(arm: Arm, d: Array) -> tuple[Array, Array, Array]:
    """Per segment ``d [W-1, n]``: duration T, peak fraction-speed V and fraction-acceleration A.

    The segment is followed as ``q = q_a + σ(t) d`` with σ from 0 to 1 at rest at both ends, so
    joint j needs ``σ̇ ≤ v_j/|d_j|`` and ``|σ̈| ≤ a_j/|d_j|``; the binding joint sets V and A.
    """
    inv_v = jnp.max(jnp.abs(d) / arm.velocity_limit[None, :], -1)  # 1 / V
    inv_a = jnp.max(jnp.abs(d) / arm.acceleration_limit[None, :], -1)  # 1 / A
    tri = inv_v**2 <= inv_a  # peak speed √A of the triangle stays within V
    T = jnp.where(tri, 2.0 * jnp.sqrt(inv_a), inv_v + inv_a / jnp.maximum(inv_v, 1e-30))
    return T, 1.0 / jnp.maximum(inv_v, 1e-30), 1.0 / jnp.maximum(inv_a, 1e-30)


def _stop_times(arm: Arm, path: Array, c: Array) -> Array:
    """[W-1] durations of the stop-at-every-waypoint segments (0 past the count)."""
    T, _, _ = _segment_profile(arm, path[1:] - path[:-1])
    return jnp.where(jnp.arange(path.shape[0] - 1) < c - 1, T, 0.0)


def _curve_speeds(arm: Arm, path: Array, c: Array) -> Array:
    """[W] squared path speeds ``x_i = ṡ_i²`` of the time-optimal parametrisation of a sampled curve.

    The curve is parametrised by the sample index ``s`` (``q(i) = path[i]``), with ``q'(s)`` and
    ``q''(s)`` from central differences. Joint limits read ``|q'_j| ṡ ≤ v_j`` (with ``q'`` taken as
    the largest of the central and both chord differences, so every chord is within limits too)
    and ``|q'_j s̈ + q''_j ṡ²| ≤ a_j``. The second bounds ``s̈`` to an interval per joint; all of them
    intersect only below the maximum-velocity curve ``x ≤ (c_j + c_k) / (e_k − e_j)`` (``c = a/|q'|``,
    ``e = q''/q'``). A forward pass accelerates as hard as allowed from rest at the start, a backward
    pass decelerates to rest at the goal, each with a constant ``s̈`` over one sample
    (``x_{i+1} = x_i + 2 s̈``) that satisfies the limits at both ends of the interval; the profile
    is the smaller of the two (the numerical-integration method of time-optimal path
    parametrisation, to first order in the sample spacing).
    """
    W, _ = path.shape
    i = jnp.arange(W)
    valid = i < c
    inner = (i > 0) & (i < c - 1)
    nxt, prv = path[jnp.minimum(i + 1, c - 1)], path[jnp.maximum(i - 1, 0)]
    dq = (nxt - prv) / jnp.where(inner, 2.0, 1.0)[:, None]
    ddq = jnp.where(inner[:, None], nxt - 2.0 * path + prv, 0.0)
    vmax, amax = arm.velocity_limit[None, :], arm.acceleration_limit[None, :]
    big = jnp.asarray(1e30, path.dtype)
    vel = jnp.maximum(jnp.abs(dq), jnp.maximum(jnp.abs(path - prv), jnp.abs(nxt - path)))
    xv = jnp.min(jnp.where(vel > 0, (vmax / jnp.maximum(vel, 1e-30)) ** 2, big), -1)
    moving = jnp.abs(dq) > 1e-6
    cj = jnp.where(moving, amax / jnp.where(moving, jnp.abs(dq), 1.0), 0.0)  # s̈ ∈ [−c − e x, c − e x]
    ej = jnp.where(moving, ddq / jnp.where(moving, dq, 1.0), 0.0)
    x_still = jnp.min(jnp.where(~moving & (jnp.abs(ddq) > 0), amax / jnp.maximum(jnp.abs(ddq), 1e-30), big), -1)
    de = ej[:, None, :] - ej[:, :, None]  # [W, j, k] = e_k − e_j
    pair = moving[:, :, None] & moving[:, None, :] & (de > 0)
    x_pair = jnp.min(jnp.where(pair, (cj[:, :, None] + cj[:, None, :]) / jnp.where(pair, de, 1.0), big), (-2, -1))
    xmax = jnp.minimum(jnp.minimum(xv, x_still), x_pair)
    xmax = jnp.where(valid & (i > 0) & (i < c - 1), xmax, 0.0)

    def hi(k, x):  # largest s̈ at sample k and squared speed x
        return jnp.min(jnp.where(moving[k], cj[k] - ej[k] * x, big))

    def lo(k, x):
        return jnp.max(jnp.where(moving[k], -cj[k] - ej[k] * x, -big))

    def implicit(k, x, sign):  # largest x' with x' <= x + 2 (c_j -/+ e_j x') for every moving joint j at sample k
        g = 1.0 + sign * 2.0 * ej[k]
        return jnp.min(jnp.where(moving[k] & (g > 0), (x + 2.0 * cj[k]) / jnp.where(g > 0, g, 1.0), big))

    def fwd(x, k):  # x = x_k -> x_{k+1}: s̈ within limits at both ends of the interval
        xn = jnp.clip(jnp.minimum(x + 2.0 * hi(k, x), implicit(k + 1, x, 1.0)), 0.0, xmax[k + 1])
        return xn, xn

    _, xf = jax.lax.scan(fwd, jnp.zeros((), path.dtype), i[:-1])
    xf = jnp.concatenate([jnp.zeros(1, path.dtype), xf])

    def bwd(x, k):  # x = x_{k+1} -> x_k
        xp = jnp.minimum(x - 2.0 * lo(k + 1, x), implicit(k, x, -1.0))
        xp = jnp.where(k < c - 1, jnp.clip(xp, 0.0, xf[k]), 0.0)
        return xp, xp

    _, xb = jax.lax.scan(bwd, jnp.zeros((), path.dtype), i[:-1], reverse=True)
    return jnp.concatenate([xb, jnp.zeros(1, path.dtype)])


def _curve_times(arm: Arm, path: Array, c: Array) -> tuple[Array, Array]:
    """``(dt [W-1] s, x [W])`` of :func:`_curve_speeds`'s profile (``dt = 2 / (ṡ_i + ṡ_{i+1})``)."""
    x = _curve_speeds(arm, path, c)
    v = jnp.sqrt(x)
    den = v[:-1] + v[1:]
    dt = jnp.where(den > 0, 2.0 / jnp.where(den > 0, den, 1.0), jnp.inf)
    return jnp.where(jnp.arange(path.shape[0] - 1) < c - 1, dt, 0.0), x


def time_scale(arm: Arm, path: Array, n_waypoints: Array, curve: Array | bool = False) -> tuple[Array, Array]:
    """Execution timing of a path under joint velocity and acceleration limits.

    Two models, chosen per path by ``curve``:

    * ``curve=False`` — exact tracking of the polyline: each segment is a straight joint-space move
      from rest to rest with the minimal-time trapezoidal (or triangular) profile of the joint with
      the largest displacement relative to its limits, the others scaled in sync. A corner is a
      velocity discontinuity, so stopping there is what exact tracking requires; simple and safe,
      but very conservative on a densely sampled curve (one stop per sample).
    * ``curve=True`` — the path is a dense sampling of a smooth curve (the B-spline of eq. 14):
      the time-optimal, non-stop parametrisation of that curve (:func:`_curve_speeds`), at rest only
      at the start and the goal. Between samples the motion follows the chord with constant path
      acceleration. Where the profile degenerates (a stop inside the curve) the polyline timing is
      used.

    Evaluate the trajectory with :func:`sample_trajectory`.

    Args:
      arm: limits ``velocity_limit`` [n] rad/s, ``acceleration_limit`` [n] rad/s².
      path: [W, n] rad; n_waypoints: [] int. curve: [] bool (traced is fine).

    Returns:
      ``(t [W] s, duration [] s)``: arrival time at each waypoint (padding reads the duration).
    """
    path, c = _canonical(path, n_waypoints)
    T, _, _ = _timing(arm, path, c, curve)
    t = jnp.concatenate([jnp.zeros(1, T.dtype), jnp.cumsum(T)])
    return t, t[-1]


def _timing(arm: Arm, path: Array, c: Array, curve: Array | bool) -> tuple[Array, Array, Array]:
    """``(T [W-1] s, x [W], use [])``: segment durations of the chosen model, the non-stop profile's
    squared path speeds and whether that profile is used (``curve`` and not degenerate)."""
    dt, x = _curve_times(arm, path, c)
    use = jnp.asarray(curve) & jnp.all(jnp.isfinite(dt)) & (c > 2)
    return jnp.where(use, dt, _stop_times(arm, path, c)), x, use


def sample_trajectory(arm: Arm, path: Array, n_waypoints: Array, t_query: Array, curve: Array | bool = False) -> Array:
    """Configurations of the :func:`time_scale` trajectory at times ``t_query`` [Q] s -> [Q, n] rad."""
    path, c = _canonical(path, n_waypoints)
    T, x, use = _timing(arm, path, c, curve)
    t = jnp.concatenate([jnp.zeros(1, T.dtype), jnp.cumsum(T)])
    d = path[1:] - path[:-1]
    _, V, A = _segment_profile(arm, d)
    i = jnp.clip(jnp.searchsorted(t, t_query, side="right") - 1, 0, path.shape[0] - 2)
    tau = jnp.clip(t_query - t[i], 0.0, T[i])
    Ti, Vi, Ai = T[i], V[i], A[i]
    vpk = jnp.minimum(Vi, jnp.sqrt(Ai))  # peak σ̇ of the rest-to-rest profile
    ta = vpk / Ai  # acceleration time
    stop = jnp.where(
        tau < ta,
        0.5 * Ai * tau**2,
        jnp.where(tau <= Ti - ta, 0.5 * Ai * ta**2 + vpk * (tau - ta), 1.0 - 0.5 * Ai * (Ti - tau) ** 2),
    )
    cont = jnp.sqrt(x[i]) * tau + 0.25 * (x[i + 1] - x[i]) * tau**2  # σ = ṡ τ + ½ s̈ τ², s̈ = (x_{i+1} − x_i)/2
    sigma = jnp.clip(jnp.where(use, cont, stop), 0.0, 1.0)[:, None]
    return path[i] + sigma * d[i]


def path_length(path: Array, n_waypoints: Array) -> Array:
    """[] joint-space length Σ‖q_{i+1} − q_i‖₂ over the valid segments, rad."""
    path, c = _canonical(path, n_waypoints)
    seg = _norm(path[1:] - path[:-1])
    return jnp.sum(jnp.where(jnp.arange(seg.shape[0]) < c - 1, seg, 0.0))


def ee_path_length(arm: Arm, path: Array, n_waypoints: Array, *, n_sub: int = 8) -> Array:
    """[] length of the tool point's path, m, with each joint-space segment split into ``n_sub`` steps.

    The tool moves on a curve along a straight joint-space segment, so the chord sum at the
    waypoints alone (``n_sub = 1``) underestimates; ``n_sub`` (static) refines it.
    """
    path, c = _canonical(path, n_waypoints)
    s = jnp.linspace(0.0, 1.0, n_sub + 1, dtype=path.dtype)[None, :, None]
    q = (1.0 - s) * path[:-1, None, :] + s * path[1:, None, :]  # [W-1, n_sub+1, n]
    x = tool_pose(arm, q)[..., :3, 3]
    seg = jnp.sum(_norm(x[:, 1:] - x[:, :-1]), -1)  # [W-1]
    return jnp.sum(jnp.where(jnp.arange(seg.shape[0]) < c - 1, seg, 0.0))
