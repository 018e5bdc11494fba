"""Tests of jaxplan.smoothing: B-spline oracle (scipy), LSQ fit, shortcutting, smoothing safety, timing.

Compiled functions are built once at module level with fixed static arguments and shapes, so the
whole file compiles ``smooth`` twice (single and vmapped) and stays within a small CPU budget.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import BSpline

import jaxplan as jp
from jaxplan import smoothing as sm
from jaxplan.kinematics import sphere_centers

# float32 evaluation of degree-4 basis products of O(1) numbers: ~1e-7 per term, 1e-5 leaves room.
BSPLINE_TOL = 1e-5
# LSQ through the float32 normal equations of a well-conditioned B-spline Gram matrix (≤ ~5e-6 seen).
LSQ_TOL = 1e-4

W = 8  # path capacity used throughout
N_OUT = 32
RES = 0.02  # rad
SMOOTH_KW = dict(n_out=N_OUT, n_iters=16, resolution=RES, max_samples=96, curve_samples=8, n_control=12)


def _pad(waypoints, capacity=W):
    wp = np.asarray(waypoints, np.float32)
    out = np.repeat(wp[-1:], capacity, 0)
    out[: len(wp)] = wp
    return jnp.asarray(out), jnp.int32(len(wp))


# ---------------------------------------------------------------------------------------------
# B-spline, eq. 14.


@pytest.mark.parametrize("K,p", [(5, 4), (9, 4), (12, 3), (4, 1)])
def test_basis_partition_of_unity(K, p):
    u = jnp.concatenate([jnp.array([0.0, 1.0]), jax.random.uniform(jax.random.PRNGKey(K), (200,))])
    N = sm.bspline_basis(u, K, p)
    assert N.shape == (202, K)
    np.testing.assert_allclose(np.sum(N, -1), 1.0, atol=BSPLINE_TOL)
    assert np.all(np.asarray(N) >= -BSPLINE_TOL)


@pytest.mark.parametrize("K,degree", [(9, 4), (6, 4), (3, 4)])  # K=3: falls back to degree 2
def test_bspline_matches_scipy(K, degree, rng):
    ctrl = rng.normal(size=(K, 6))
    out = np.asarray(sm.bspline(jnp.asarray(ctrl, jnp.float32), degree, 101))
    p = min(degree, K - 1)
    ref = BSpline(sm.clamped_knots(K, p), ctrl, p)(np.linspace(0.0, 1.0, 101))
    np.testing.assert_allclose(out, ref, atol=BSPLINE_TOL)
    np.testing.assert_array_equal(out[0], ctrl[0].astype(np.float32))  # ends interpolated exactly
    np.testing.assert_array_equal(out[-1], ctrl[-1].astype(np.float32))


def test_bspline_reproduces_straight_line(rng):
    K, p = 10, 4
    a, b = rng.normal(size=6), rng.normal(size=6)
    t = sm.clamped_knots(K, p)
    greville = np.array([t[i + 1 : i + p + 1].mean() for i in range(K)])
    ctrl = a[None] + greville[:, None] * (b - a)[None]
    out = np.asarray(sm.bspline(jnp.asarray(ctrl, jnp.float32), p, 51))
    u = np.linspace(0.0, 1.0, 51)[:, None]
    np.testing.assert_allclose(out, a[None] + u * (b - a)[None], atol=BSPLINE_TOL)  # linear precision
    # Any collinear polygon gives a curve on the line (zero perpendicular residual).
    s = np.sort(rng.uniform(size=K))
    out = np.asarray(sm.bspline(jnp.asarray(a[None] + s[:, None] * (b - a)[None], jnp.float32), p, 51))
    e = (b - a) / np.linalg.norm(b - a)
    r = (out - a) - ((out - a) @ e)[:, None] * e[None]
    assert np.max(np.abs(r)) < BSPLINE_TOL


def test_lsq_reproduces_degree4_polynomial(rng):
    u = np.linspace(0.0, 1.0, 60)
    coef = rng.normal(size=(5, 6))
    Y = np.stack([u**k for k in range(5)], 1) @ coef  # degree-4 path, in the spline space
    ctrl = sm.fit_bspline_lsq(jnp.asarray(Y, jnp.float32), 8, 4, u=jnp.asarray(u, jnp.float32))
    B = np.asarray(sm.bspline_basis(jnp.asarray(u, jnp.float32), 8, 4) @ ctrl)
    np.testing.assert_allclose(B, Y, atol=LSQ_TOL)
    np.testing.assert_array_equal(np.asarray(ctrl[0]), Y[0].astype(np.float32))  # pinned ends
    np.testing.assert_array_equal(np.asarray(ctrl[-1]), Y[-1].astype(np.float32))


def test_reduce_inflections_and_resample():
    path, n = _pad([[0, 0], [1, 0], [1, 1], [1.0, 2.0], [2.0, 2.0]])
    out, c = sm.reduce_inflections(path, n)
    out = np.asarray(out)
    assert int(c) == 5
    np.testing.assert_array_equal(out[[0, 4]], np.asarray(path)[[0, 4]])
    np.testing.assert_allclose(out[1], [1 - 0.125, 0.125])  # 90° corner: ¼ of the way to the midpoint
    np.testing.assert_allclose(out[5:], np.repeat(out[4:5], 3, 0))  # padding still repeats the goal
    line, nl = _pad([[0, 0], [1, 1], [2, 2]])
    np.testing.assert_array_equal(np.asarray(sm.reduce_inflections(line, nl)[0]), np.asarray(line))
    r = np.asarray(sm.resample(path, n, 9))
    np.testing.assert_allclose(np.linalg.norm(np.diff(r, axis=0), axis=-1), 0.5, atol=1e-6)
    np.testing.assert_array_equal(r[[0, -1]], np.asarray(path)[[0, 4]])


def test_lengths(ur5):
    path, n = _pad([[0.0] * 6, [0.3, 0.4, 0, 0, 0, 0], [0.3, 0.4, 1.0, 0, 0, 0]])
    assert float(sm.path_length(path, n)) == pytest.approx(1.5, abs=1e-6)
    fine = np.concatenate([np.linspace(np.asarray(path[i]), np.asarray(path[i + 1]), 400) for i in range(2)])
    x = np.asarray(jp.tool_pose(ur5, jnp.asarray(fine)))[:, :3, 3]
    ref = np.sum(np.linalg.norm(np.diff(x, axis=0), axis=-1))
    assert float(sm.ee_path_length(ur5, path, n, n_sub=64)) == pytest.approx(ref, rel=1e-3)


# ---------------------------------------------------------------------------------------------
# Dense checks, motion bound.


@pytest.mark.parametrize("arm_name", ["ur5", "paper_arm"])
def test_motion_bound_is_upper_bound(arm_name, request):
    arm = request.getfixturevalue(arm_name)
    delta = 0.2
    key1, key2 = jax.random.split(jax.random.PRNGKey(1))
    qa = jax.random.uniform(key1, (64, 6), minval=-np.pi, maxval=np.pi)
    d = jax.random.uniform(key2, (64, 6), minval=-1.0, maxval=1.0)
    d = delta * d / jnp.max(jnp.abs(d), -1, keepdims=True)  # ∞-norm exactly δ
    s = jnp.linspace(0.0, 1.0, 101)[None, :, None]
    c = _jitted()["centers"](arm, qa[:, None, :] + s * d[:, None, :])  # [64, 101, S, 3]
    arc = np.asarray(jnp.sum(jnp.linalg.norm(jnp.diff(c, axis=1), axis=-1), axis=1))  # [64, S]
    bound = np.asarray(sm.motion_bound(arm, delta))
    assert bound.shape == (arm.n_spheres,)
    assert np.all(arc <= bound[None] * (1 + 1e-5) + 1e-6)  # arc length ≥ end-to-end displacement
    assert np.max(arc / np.maximum(bound, 1e-9)[None]) > 0.3  # and not vacuous


def test_segment_free_resolution_and_obstacle(ur5):
    seg = _jitted()["segment"]
    cap = {"sphere": 2}
    scene = jp.scene.from_primitives(spheres=(np.array([[5.0, 5.0, 5.0]]), np.array([0.1])), capacity=cap)
    qa, qb = jnp.zeros(6), jnp.full(6, 0.5)
    assert bool(seg(ur5, scene, qa, qb, 0.5 / 63 + 1e-7))
    assert not bool(seg(ur5, scene, qa, qb, 0.5 / 64))  # too long to check at this resolution
    p = np.asarray(jp.tool_pose(ur5, jnp.full(6, 0.25)))[:3, 3]
    blocked = jp.scene.from_primitives(spheres=(p[None], np.array([0.05])), capacity=cap)
    assert not bool(seg(ur5, blocked, qa, qb, 0.5 / 63 + 1e-7))


# ---------------------------------------------------------------------------------------------
# Shortcutting and smoothing in a scene with an obstacle.

Q_START = np.array([-0.6, -1.2, 1.4, -1.5, -1.57, 0.0])
Q_GOAL = np.array([0.6, -0.6, 0.8, -1.5, -1.57, 0.0])
Q_CORNER = np.concatenate([Q_GOAL[:1], Q_START[1:]])  # pan first, then the rest
DENSE_ROWS = 4096  # fixed size of the independent clearance check (one compile)


def _obstacle_scene(arm, slack):
    """A sphere at the tool point of the straight path's midpoint, touching the L path (start →
    corner → goal) up to ``slack`` m: the direct segment collides, the L path is free."""
    p = np.asarray(jp.tool_pose(arm, jnp.asarray(0.5 * (Q_START + Q_GOAL), jnp.float32)))[:3, 3]
    L = np.concatenate([np.linspace(Q_START, Q_CORNER, 300), np.linspace(Q_CORNER, Q_GOAL, 300)])
    c = np.asarray(_jitted()["centers"](arm, jnp.asarray(L, jnp.float32)))
    r = np.min(np.linalg.norm(c - p, axis=-1) - np.asarray(arm.sphere_radius)) - slack
    return jp.scene.from_primitives(spheres=(p[None], np.array([r])), capacity={"sphere": 2})


@functools.lru_cache(maxsize=None)
def _jitted():
    def smooth(arm, scene, p, n, k):
        return sm.smooth(arm, scene, p, n, k, **SMOOTH_KW)

    def short(arm, scene, p, n, k):
        return sm.shortcut(arm, scene, p, n, k, 16, RES, 0.0, max_samples=SMOOTH_KW["max_samples"])

    def curve(p, n):  # the pipeline's B-spline without the re-check, densely sampled
        ctrl = sm.fit_bspline_lsq(sm.resample(*sm.reduce_inflections(p, n), 128), SMOOTH_KW["n_control"], 4)
        return sm.bspline(ctrl, 4, DENSE_ROWS)

    return {
        "smooth": jax.jit(smooth),
        "smooth_b": jax.jit(jax.vmap(smooth, (None, 0, 0, 0, 0))),
        "short_b": jax.jit(jax.vmap(short, (None, None, 0, 0, 0))),
        "segment": jax.jit(functools.partial(sm.segment_free, max_samples=64)),
        "clear": jax.jit(jp.clearance),
        "centers": jax.jit(sphere_centers),
        "curve": jax.jit(curve),
    }


def _dense_min_clearance(arm, scene, path, n):
    """Independent check: min clearance along the polyline, every segment sampled at ≤ RES/4 rad
    steps (4× finer than the library's checks); -inf if any sample leaves the joint limits."""
    path = np.asarray(path, np.float64)[: int(n)]
    qs = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        k = int(np.ceil(np.max(np.abs(b - a)) / (RES / 4))) + 1
        qs.append(np.linspace(a, b, max(k, 2))[1:])
    q = np.concatenate(qs)
    assert len(q) <= DENSE_ROWS
    if np.any(q < np.asarray(arm.lower) - 1e-6) or np.any(q > np.asarray(arm.upper) + 1e-6):
        return -np.inf
    q = np.concatenate([q, np.repeat(q[-1:], DENSE_ROWS - len(q), 0)])
    return float(np.min(np.asarray(_jitted()["clear"](arm, scene, jnp.asarray(q, jnp.float32)))))


def _along_L(s):
    return Q_START + s * (Q_CORNER - Q_START) if s < 1 else Q_CORNER + (s - 1) * (Q_GOAL - Q_CORNER)


@pytest.fixture(scope="module")
def problems(ur5):
    """Batch of 5: four random free detours (5 waypoints) around an obstacle with 4 cm of slack, and
    the L path hugging the obstacle (3 mm) — smoothing would cut into it. Smoothed in one vmapped call."""
    roomy, tight = _obstacle_scene(ur5, slack=0.04), _obstacle_scene(ur5, slack=0.003)
    rng = np.random.default_rng(3)
    paths = []
    while len(paths) < 4:
        s = np.sort(rng.uniform(0.1, 1.9, 3))
        p, n = _pad([Q_START] + [_along_L(si) + rng.normal(0, 0.08, 6) for si in s] + [Q_GOAL])
        if _dense_min_clearance(ur5, roomy, p, n) > 0.0:
            paths.append(p)
    paths.append(_pad([Q_START, Q_CORNER, Q_GOAL])[0])
    ns = jnp.asarray([5, 5, 5, 5, 3], jnp.int32)
    scenes = jax.tree.map(lambda *x: jnp.stack(x), *([roomy] * 4 + [tight]))
    keys = jax.random.split(jax.random.PRNGKey(0), 5)
    res = _jitted()["smooth_b"](ur5, scenes, jnp.stack(paths), ns, keys)
    return dict(roomy=roomy, tight=tight, scenes=scenes, paths=jnp.stack(paths), ns=ns, keys=keys, res=res)


def test_shortcut_shortens_and_keeps_ends(ur5, problems):
    paths, ns, roomy = problems["paths"][:4], problems["ns"][:4], problems["roomy"]
    out, c = _jitted()["short_b"](ur5, roomy, paths, ns, problems["keys"][:4])
    for b in range(4):
        cb = int(c[b])
        assert 3 <= cb <= W  # the direct segment collides, so a detour waypoint must stay (corner cuts may add one)
        assert float(sm.path_length(out[b], c[b])) <= float(sm.path_length(paths[b], ns[b])) + 1e-5
        np.testing.assert_array_equal(np.asarray(out[b, 0]), np.asarray(paths[b, 0]))
        np.testing.assert_array_equal(np.asarray(out[b, cb - 1]), np.asarray(paths[b, 4]))
        np.testing.assert_array_equal(np.asarray(out[b, cb:]), np.repeat(np.asarray(out[b, cb - 1 : cb]), W - cb, 0))
        assert _dense_min_clearance(ur5, roomy, out[b], cb) > 0.0


def test_shortcut_spans_the_planners_long_segments(ur5):
    """At the planner's 0.02 rad resolution the default shortcut check reaches 2.5 rad (∞-norm): a
    detour around nothing whose ends are 2 rad apart becomes the straight segment; with 64 samples
    (1.26 rad) it cannot be cut at all."""
    empty = jp.scenes.from_primitives(ground_z=-10.0)
    q0 = np.array([0.0, -1.57, 0.0, -1.57, 0.0, 0.0])
    path = np.stack([q0, q0 + [1.0, 0.3, 0.0, 0.0, 0.0, 0.0], q0 + [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]] + [q0 + [2.0, 0, 0, 0, 0, 0]] * 3)
    args = (ur5, empty, jnp.asarray(path, jnp.float32), jnp.int32(3), jax.random.key(0), 4, 0.02, 0.0)
    p, c = jax.jit(sm.shortcut, static_argnums=5)(*args)
    assert int(c) == 2 and abs(float(sm.path_length(p, c)) - 2.0) < 1e-5
    p64, c64 = jax.jit(functools.partial(sm.shortcut, max_samples=64), static_argnums=5)(*args)
    assert int(c64) > 2 and float(sm.path_length(p64, c64)) > 2.0 + 1e-3  # corner cuts only, each under 1.26 rad


def test_shortcut_rounds_match_a_loop_of_single_attempts(ur5, problems):
    """The packed rounds against a plain host loop of their documented rule: per round, the attempts
    in order, each checked alone at the samples its length needs while they fit the round's rows, the
    first free one applied. The attempts themselves (``_attempt``, ``_cut``) are the library's; the
    oracle checks how the rounds lay out, check and pick them."""
    import math

    R, M, rounds = 96, 4, 12
    free = jax.jit(lambda q: jp.geometry.is_free(ur5, problems["roomy"], q, 0.0))
    packed = jax.jit(lambda p, n, k: sm.shortcut(ur5, problems["roomy"], p, n, k, rounds, RES, 0.0, max_samples=R, per_round=M))
    applied = 0
    for b in range(4):
        p, c = sm._canonical(problems["paths"][b], problems["ns"][b])
        key = problems["keys"][b]
        for r in range(rounds):
            used, pick = 0, None
            for m in range(M):
                at = sm._attempt(p, c, key, jnp.int32(r * M + m))
                qa, qb = np.asarray(at["qa"], np.float64), np.asarray(at["qb"], np.float64)
                need = max(1, math.ceil(np.max(np.abs(qb - qa)) / RES * (1 + 1e-6))) + 1
                if not bool(at["valid"]) or used + need > R:
                    continue
                used += need
                s = np.linspace(0.0, 1.0, need)[:, None]
                q = np.concatenate([(1 - s) * qa + s * qb, np.repeat(qb[None], R - need, 0)])
                if pick is None and bool(np.all(np.asarray(free(jnp.asarray(q, jnp.float32))))):
                    pick = at
            if pick is not None:
                p, c, applied = sm._cut(p, c, pick), pick["c_new"], applied + 1
        got_p, got_c = packed(problems["paths"][b], problems["ns"][b], key)
        assert int(got_c) == int(c)
        np.testing.assert_allclose(np.asarray(got_p), np.asarray(p), atol=1e-6)
    assert applied >= 4  # the rounds did cut


def test_smoothed_paths_are_free(ur5, problems):
    res, paths = problems["res"], problems["paths"]
    assert res.path.shape == (5, N_OUT, 6)
    assert np.any(np.asarray(res.used_smoothed[:4]))  # the smoothed branch must be exercised
    for b in range(4):
        n = int(res.n_waypoints[b])
        np.testing.assert_array_equal(np.asarray(res.path[b, 0]), np.asarray(paths[b, 0]))  # exact ends
        np.testing.assert_array_equal(np.asarray(res.path[b, n - 1]), np.asarray(paths[b, 4]))
        assert n == N_OUT if bool(res.used_smoothed[b]) else n <= W
        assert _dense_min_clearance(ur5, problems["roomy"], res.path[b], n) > 0.0


def test_fallback_when_smoothing_would_collide(ur5, problems):
    """The B-spline of the L path cuts into the obstacle it hugs: smooth returns the (shortcut) path.
    One shortcut attempt (start → goal, which collides) keeps the L path as it is, so its spline is
    the one smoothing tries; with more attempts corner cuts move the path off the obstacle first."""
    tight, path = problems["tight"], problems["paths"][4]
    assert _dense_min_clearance(ur5, tight, path, 3) > 0.0
    # Precondition: the B-spline of this path does collide, so the case really tests the fallback.
    assert float(jnp.min(_jitted()["clear"](ur5, tight, _jitted()["curve"](path, jnp.int32(3))))) < 0.0
    res = jax.jit(lambda p, k: sm.smooth(ur5, tight, p, jnp.int32(3), k, **{**SMOOTH_KW, "n_iters": 1, "per_round": 1}))(path, problems["keys"][4])
    assert not bool(res.used_smoothed)
    assert int(res.n_waypoints) == 3
    np.testing.assert_array_equal(np.asarray(res.path[:3]), np.asarray(path[:3]))
    np.testing.assert_array_equal(np.asarray(res.path[3:]), np.repeat(np.asarray(path[2:3]), N_OUT - 3, 0))
    multi = problems["res"]  # 16 attempts: a smoothed path or the shortcut one, free either way
    n = int(multi.n_waypoints[4])
    assert _dense_min_clearance(ur5, tight, multi.path[4], n) > 0.0


def test_smooth_rechecks_its_input_in_the_same_collision_call(ur5, problems):
    """``check_input``: ``input_free`` is the input path's own check, not the curve's — the L path
    hugging the obstacle is free while its one-attempt spline collides (the fallback case above),
    and a path through the obstacle is not free — and the smoothing is the one without it."""
    bad = _pad([Q_START, 0.5 * (Q_START + Q_GOAL), Q_GOAL])[0]  # its middle waypoint puts the tool in the sphere
    assert _dense_min_clearance(ur5, problems["tight"], bad, 3) < 0.0
    paths, ns = jnp.stack([problems["paths"][4], bad]), jnp.int32([3, 3])
    keys = jnp.stack([problems["keys"][4]] * 2)
    kw = {**SMOOTH_KW, "n_iters": 1, "per_round": 1}
    res = jax.jit(jax.vmap(lambda p, n, k: sm.smooth(ur5, problems["tight"], p, n, k, **kw, check_input=sm.PATH_SAMPLES)))(paths, ns, keys)
    assert np.asarray(res.input_free).tolist() == [True, False]
    assert not bool(res.used_smoothed[0]) and int(res.n_waypoints[0]) == 3  # as without the input check
    np.testing.assert_array_equal(np.asarray(res.path[0, :3]), np.asarray(paths[0, :3]))
    assert sm.smooth(ur5, problems["tight"], paths[0], ns[0], keys[0], **kw).input_free is None


def test_paths_free_in_chunks_answers_as_one_collision_call(ur5, problems, monkeypatch):
    """``paths_free`` tests its samples ``CHECK_CHUNK`` at a time (the last chunk padded): each path's
    answer is that of one ``is_free`` call on all its samples — a free path, one through the
    obstacle's middle, one too long for its sample capacity, and one whose only contact is in its
    last samples (in the padded last chunk)."""
    monkeypatch.setattr(sm, "CHECK_CHUNK", 100)  # 4 paths of 300 + 150 + 30 + 150 samples: 7 chunks, the last padded
    tight = problems["tight"]
    mid = 0.5 * (Q_START + Q_GOAL)  # puts the tool in the sphere
    cases = [(_pad([Q_START, Q_CORNER, Q_GOAL]), 300), (_pad([Q_START, mid, Q_GOAL]), 150),
             (_pad([Q_START, Q_GOAL]), 30), (_pad([Q_START, Q_CORNER, Q_GOAL, mid]), 150)]
    caps = [m for _, m in cases]
    ps, ns = [p for (p, _), _ in cases], [n for (_, n), _ in cases]

    def oracle(ps, ns):  # densify each path, then one is_free call on all its samples
        out = []
        for p, n, m in zip(ps, ns, caps):
            pc, c = sm._canonical(p, n)
            k = sm.segment_counts(pc[None], c[None], jnp.float32(RES))
            q, mask = sm.densify_samples(pc[None], c[None], k, m)
            out.append((jnp.sum(k) + 1 <= m) & jnp.all(jp.is_free(ur5, tight, q[0]) | ~mask[0]))
        return jnp.stack(out)

    got = jax.jit(lambda ps, ns: sm.paths_free(ur5, tight, list(zip(ps, ns, caps)), RES))(ps, ns)
    want = np.asarray(jax.jit(oracle)(ps, ns)).tolist()
    assert want == [True, False, False, False]
    assert np.asarray(got).tolist() == want


def test_smooth_vmap_equals_loop(ur5, problems):
    res = problems["res"]
    for b in range(5):
        scene = jax.tree.map(lambda x: x[b], problems["scenes"])
        one = _jitted()["smooth"](ur5, scene, problems["paths"][b], problems["ns"][b], problems["keys"][b])
        np.testing.assert_allclose(np.asarray(one.path), np.asarray(res.path[b]), atol=1e-6)
        assert int(one.n_waypoints) == int(res.n_waypoints[b])
        assert bool(one.used_smoothed) == bool(res.used_smoothed[b])


# ---------------------------------------------------------------------------------------------
# Time scaling.


def test_time_scale_respects_limits(ur5, rng):
    arm = ur5.replace(
        velocity_limit=jnp.asarray([3.0, 3.0, 3.0, 1.0, 1.0, 1.0], jnp.float32),
        acceleration_limit=jnp.asarray([6.0, 6.0, 2.0, 4.0, 4.0, 4.0], jnp.float32),
    )
    wp = rng.uniform(-1.5, 1.5, size=(5, 6))
    wp[2] = wp[1] + 0.01  # a short segment: triangular profile
    path, n = _pad(wp, 6)
    t, dur = sm.time_scale(arm, path, n)
    t = np.asarray(t)
    assert t[0] == 0.0 and np.all(np.diff(t) >= 0) and float(dur) == pytest.approx(t[4]) and np.all(t[4:] == t[4])
    traj = jax.jit(sm.sample_trajectory)
    h = 1e-2  # s
    tq = -2 * h + h * np.arange(int(np.ceil(float(dur) / h)) + 5)  # one query shape, one compile
    at_t = np.asarray(traj(arm, path, n, jnp.asarray(np.resize(t, len(tq)), jnp.float32)))[:6]
    np.testing.assert_allclose(at_t, np.asarray(path), atol=1e-5)  # passes every waypoint on time
    q = np.asarray(traj(arm, path, n, jnp.asarray(tq, jnp.float32)), np.float64)
    v = np.diff(q, axis=0) / h
    a = np.diff(q, 2, axis=0) / h**2
    vmax, amax = np.asarray(arm.velocity_limit), np.asarray(arm.acceleration_limit)
    # float32 rounding of the query time (ulp at the duration, times the speed) and of q itself,
    # amplified by the finite differences: the named tolerance of this oracle.
    dq = vmax * np.spacing(np.float32(tq[-1])) + np.spacing(np.float32(np.max(np.abs(q))))
    assert np.all(np.abs(v) <= vmax + 2 * dq / h + 1e-6)
    assert np.all(np.abs(a) <= amax + 4 * dq / h**2 + 1e-6)
    # Minimal time: on every segment some joint reaches its velocity or acceleration limit.
    for i in range(4):
        m = (tq[1:-1] > t[i] + h) & (tq[1:-1] < t[i + 1] - h)
        ratio = max(np.max(np.abs(v[1:][m]) / vmax), np.max(np.abs(a[m]) / amax))
        assert ratio > 0.97


def test_time_scale_curve_is_non_stop_within_limits(ur5):
    """curve=True on a densely sampled analytic curve: limits hold at every sample (checked with the
    curve's exact derivatives, an oracle independent of the finite differences the code uses), the
    arm rests only at the ends, and it is far faster than stopping at every sample."""
    arm = ur5
    Wc = 128
    s = np.linspace(0.0, 1.0, Wc)[:, None]
    a0 = np.array([0.3, -1.0, 1.2, 0.5, -0.4, 0.8])
    amp = np.array([1.5, 0.8, -1.0, 1.2, 0.9, -1.6])
    w = 0.5 * np.pi * np.array([1.0, 2.0, 1.5, 0.5, 3.0, 1.0])
    q = a0 + amp * np.sin(w * s)
    k = 1.0 / (Wc - 1)  # ds per sample index
    dq = amp * w * np.cos(w * s) * k
    ddq = -amp * w**2 * np.sin(w * s) * k**2
    path = jnp.asarray(q, jnp.float32)
    n = jnp.int32(Wc)
    t_stop, dur_stop = sm.time_scale(arm, path, n)
    t, dur = sm.time_scale(arm, path, n, curve=True)
    t = np.asarray(t, np.float64)
    x = np.asarray(sm._curve_speeds(arm, path, n), np.float64)  # ṡ² per sample
    np.testing.assert_allclose(np.diff(t), 2.0 / (np.sqrt(x[:-1]) + np.sqrt(x[1:])), rtol=1e-4)
    vmax, amax = np.asarray(arm.velocity_limit), np.asarray(arm.acceleration_limit)
    sdd = np.diff(x) / 2.0  # constant path acceleration on each interval
    assert np.max(np.abs(dq) * np.sqrt(x)[:, None] / vmax) <= 1.0 + 1e-4
    for end in (0, 1):  # both ends of every interval; first order in the spacing: 2 %
        xi, dqi, ddqi = x[end : Wc - 1 + end], dq[end : Wc - 1 + end], ddq[end : Wc - 1 + end]
        assert np.max(np.abs(dqi * sdd[:, None] + ddqi * xi[:, None]) / amax) <= 1.02
    assert x[0] == 0.0 and x[-1] == 0.0 and np.all(x[1:-1] > 0)  # rests only at the ends
    bound = np.max(np.sum(np.abs(np.diff(q, axis=0)), 0) / vmax)  # no motion beats the speed limit
    assert bound <= float(dur) < 0.25 * float(dur_stop)
    assert np.max(np.abs(dq) * np.sqrt(x)[:, None] / vmax) > 0.99  # time-optimal: some joint at its limit
    traj = jax.jit(functools.partial(sm.sample_trajectory, curve=True))
    at_t = np.asarray(traj(arm, path, n, jnp.asarray(t, jnp.float32)))
    np.testing.assert_allclose(at_t, q, atol=1e-4)  # passes every sample on time


def test_time_scale_curve_falls_back_on_short_paths(ur5):
    path, n = _pad(np.array([[0.0] * 6, [0.5, 0.2, 0.0, 0.0, 0.0, 0.0]]), 4)
    t0, d0 = sm.time_scale(ur5, path, n)
    t1, d1 = sm.time_scale(ur5, path, n, curve=True)  # two waypoints: rest to rest either way
    assert float(d0) == pytest.approx(float(d1)) and float(d0) > 0


def test_public_names():
    for name in sm.__all__:
        assert hasattr(sm, name), name


def test_corner_cuts_beat_every_waypoint_only_shortcut(ur5, problems):
    """The odd, between-edges attempts cut corners: on these paths the shortcut ends shorter than the
    best path any subset of the original waypoints gives (the oracle: every subset whose segments are
    free at the same resolution, by brute force)."""
    import itertools

    paths, ns, roomy = problems["paths"][:4], problems["ns"][:4], problems["roomy"]
    out, c = _jitted()["short_b"](ur5, roomy, paths, ns, problems["keys"][:4])
    free = jax.jit(lambda a, b: sm.segment_free(ur5, roomy, a, b, RES, 0.0, max_samples=SMOOTH_KW["max_samples"]))
    gain = []
    for b in range(4):
        p, n = np.asarray(paths[b]), int(ns[b])
        best = np.inf
        for k in range(n - 1):
            for keep in itertools.combinations(range(1, n - 1), k):
                q = p[[0, *keep, n - 1]]
                if all(bool(free(q[i], q[i + 1])) for i in range(len(q) - 1)):
                    best = min(best, float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=-1))))
        got = float(sm.path_length(out[b], c[b]))
        assert got <= best + 1e-5
        gain.append(best - got)
    assert max(gain) > 1e-3, gain
