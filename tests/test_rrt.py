"""The improved RRT-APF re-planner (paper §III.C, Fig. 7–8): paths, determinism, vmap ≡ loop, no retrace.

Every planner call shares one scene shape, one config and one batch size (B = 4), so the module
compiles ``rrt`` once and ``rrt_batch`` twice (shared and batched scene); capacities are small to
keep CPU time low.
"""

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import rrt as R
from jaxplan.types import Status

CONFIG = R.RRTConfig(capacity=512, max_iters=1000, max_path=64, max_step=0.3, connect_range=1.5, min_resolution=0.05)
PARAMS = R.RRTParams(step=0.3, resolution=0.05, margin=0.01)
CAPACITY = {"sphere": 4, "box": 2}  # every test scene pads to this, so they share one compile
CHECK_RES = 0.01  # rad, the independent dense re-check (5x finer than the planner's resolution)
B = 4


@pytest.fixture(scope="module")
def arm():
    return jp.arms.ur5()


@pytest.fixture(scope="module")
def empty():
    return jp.scenes.from_primitives(capacity=CAPACITY)


@pytest.fixture(scope="module")
def clutter():
    # Ground 2 cm below the base sphere (radius 0.08 m at the origin): above the planner's margin.
    return jp.scenes.from_primitives(
        spheres=([[0.45, 0.0, 0.35], [0.0, 0.45, 0.5], [-0.4, -0.3, 0.3]], [0.12, 0.1, 0.1]),
        boxes=([[0.3, 0.35, 0.1]], None, [[0.08, 0.08, 0.3]]),
        ground_z=-0.1,
        capacity=CAPACITY,
    )


def _dense(qa, qb, res=CHECK_RES):
    k = max(1, int(np.ceil(np.max(np.abs(qb - qa)) / res)))
    return qa[None] + np.linspace(0.0, 1.0, k + 1)[:, None] * (qb - qa)[None]


@jax.jit
def _clearance(arm, scene, q):
    return jp.clearance(arm, scene, q)


def _clearance_padded(arm, scene, q, chunk=2048):
    """Clearance of q [N, 6] in chunks of one jitted shape (padding repeats the last row), [N] m."""
    q = np.asarray(q, np.float32)
    m = -(-len(q) // chunk) * chunk
    qp = np.concatenate([q, np.repeat(q[-1:], m - len(q), 0)]).reshape(-1, chunk, q.shape[-1])
    return np.concatenate([np.asarray(_clearance(arm, scene, jnp.asarray(c))) for c in qp])[: len(q)]


@pytest.fixture(scope="module")
def problems(arm, clutter):
    """16 start/goal pairs, both clear by > 2·margin, whose straight segment collides in ``clutter``."""
    clear = jax.jit(lambda q: jp.clearance(arm, clutter, q))
    rng = np.random.default_rng(0)
    qs = rng.uniform(-np.pi, np.pi, (3072, 6))
    qs[:, 1] = rng.uniform(-np.pi, 0.0, 3072)  # shoulder up: the arm above the ground
    qg = np.clip(qs + rng.uniform(-1.2, 1.2, qs.shape), -np.pi, np.pi)
    t = np.linspace(0.0, 1.0, 16)[None, :, None]  # a contact at one of 16 points: the segment collides
    d = np.asarray(clear(jnp.asarray(qs[:, None] + t * (qg - qs)[:, None], jnp.float32)))
    ok = (d[:, 0] > 0.02) & (d[:, -1] > 0.02) & (d.min(1) < 0.0)
    assert ok.sum() >= 16, f"only {ok.sum()} candidate problems"
    return qs[ok][:16], qg[ok][:16]


def _check_path(arm, scene, res, q_start, q_goal, params=PARAMS, bidirectional=False):
    """Success, exact ends, short edges, waypoints clear of ``margin``, segments free at CHECK_RES.
    (Two trees: an edge may also be a connection move, up to ``connect_range`` in ∞-norm.)"""
    assert bool(res.success) and int(res.status) == Status.SUCCESS
    n = int(res.n_waypoints)
    path = np.asarray(res.path, np.float64)
    assert 2 <= n <= CONFIG.max_path
    np.testing.assert_array_equal(path[0], np.asarray(q_start, np.float32))
    np.testing.assert_array_equal(path[n - 1], np.asarray(q_goal, np.float32))
    np.testing.assert_array_equal(path[n:], np.broadcast_to(path[n - 1], path[n:].shape))  # padding repeats the goal
    steps = np.linalg.norm(np.diff(path[: n - 1], axis=0), axis=-1)
    if bidirectional:
        assert np.all(np.max(np.abs(np.diff(path[:n], axis=0)), -1) <= CONFIG.connect_range + 1e-5)
    else:
        assert np.all(steps <= float(params.step) + 1e-5)  # tree edges; the last one is the goal connection
    assert np.max(np.abs(path[n - 1] - path[n - 2])) <= CONFIG.connect_range + 1e-5
    d_way = _clearance_padded(arm, scene, path[:n])
    assert np.all(d_way > float(params.margin))  # every checked configuration keeps the margin
    dense = np.concatenate([_dense(path[i], path[i + 1]) for i in range(n - 1)])
    d = _clearance_padded(arm, scene, dense)
    # The planner checks samples <= 0.05 rad apart at clearance > margin (1 cm); the margin buffers the
    # motion between them, so the independent re-check at 0.01 rad must find no contact at all.
    assert np.all(d > 0.0), f"min clearance {d.min():.4f} m on the dense re-check"
    assert np.all(np.abs(dense) <= np.pi + 1e-6)  # the UR5's limits
    return d.min()


def _batch_equals_loop_on_free_paths(arm, scene, qs, qg, key, config):
    """rrt_batch of the problems; asserts each row equals its rrt call (split keys) and is a checked path."""
    batch = R.rrt_batch(arm, scene, qs, qg, key, PARAMS, config=config)
    for b, k in enumerate(jax.random.split(key, len(qs))):
        one = R.rrt(arm, scene, qs[b], qg[b], k, PARAMS, config=config)
        for name in R.RRTResult._fields:
            np.testing.assert_allclose(getattr(batch, name)[b], getattr(one, name), rtol=0, atol=1e-6, err_msg=name)
        _check_path(arm, scene, one, qs[b], qg[b], bidirectional=config.bidirectional)
    return batch


def test_empty_scene_far_goal(arm, empty):
    q_start = np.array([0.0, -1.5, 1.2, -1.2, -1.5, 0.0])
    q_goal = np.array([2.2, -1.0, -1.0, 0.8, 1.5, 2.0])  # 2.2 rad away in ∞-norm: beyond connect_range
    res = R.rrt(arm, empty, q_start, q_goal, jax.random.key(0), PARAMS, config=CONFIG)
    _check_path(arm, empty, res, q_start, q_goal)
    assert int(res.n_waypoints) >= 3 and int(res.tree_size) >= 2


def test_cluttered_straight_segment_collides(arm, clutter, problems):
    qs, qg = problems
    for i in range(3):
        res = R.rrt(arm, clutter, qs[i], qg[i], jax.random.key(i), PARAMS, config=CONFIG)
        _check_path(arm, clutter, res, qs[i], qg[i])
        assert int(res.n_waypoints) >= 3  # the straight segment collides, so a detour is needed


def test_vmap_equals_loop(arm, empty, clutter, problems):
    """rrt_batch over B = 4 (batched scene, per-problem gains) equals 4 rrt calls with the split keys."""
    qs, qg = problems[0][:B], problems[1][:B]
    scenes = [clutter, empty, clutter, clutter]
    goal_bias = np.array([0.2, 0.0, 0.5, 1.0])
    key = jax.random.key(7)
    batch = R.rrt_batch(arm, jax.tree.map(lambda *x: jnp.stack(x), *scenes), qs, qg, key,
                        PARAMS.replace(goal_bias=goal_bias), config=CONFIG)  # fmt: skip
    assert batch.path.shape == (B, CONFIG.max_path, 6) and batch.status.shape == (B,)
    for b, k in enumerate(jax.random.split(key, B)):
        one = R.rrt(arm, scenes[b], qs[b], qg[b], k, PARAMS.replace(goal_bias=goal_bias[b]), config=CONFIG)
        for name in R.RRTResult._fields:
            np.testing.assert_allclose(getattr(batch, name)[b], getattr(one, name), rtol=0, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("bidirectional", [False, True])
def test_staged_growth_equals_one_call(arm, clutter, problems, bidirectional):
    """rrt_grow in stages (until = 1, 3, then the budget) builds exactly the tree of one rrt call."""
    cfg = dataclasses.replace(CONFIG, bidirectional=bidirectional)
    qs, qg = (jnp.asarray(x[5], jnp.float32) for x in problems)
    key = jax.random.key(3)

    @jax.jit
    def staged(qs, qg, key):
        st = R.rrt_init(arm, clutter, qs, qg, key, PARAMS, cfg)
        for until in (1, 3, None):
            st = R.rrt_grow(arm, clutter, qs, qg, PARAMS, cfg, st, until)
            if until is not None:
                assert st.carry.it.shape == ()
        return R.rrt_result(st, qg, cfg), st

    got, st = staged(qs, qg, key)
    want = R.rrt(arm, clutter, qs, qg, key, PARAMS, config=cfg)
    assert int(want.iterations) > 3  # the stages really split the growth
    assert not bool(R.rrt_running(st, cfg))
    for name in R.RRTResult._fields:  # the same tree; floats may differ by rounding between the two programs
        np.testing.assert_allclose(np.asarray(getattr(got, name)), np.asarray(getattr(want, name)), rtol=0, atol=1e-6, err_msg=name)


def test_same_key_same_tree_different_key_differs(arm, clutter, problems):
    qs, qg = problems[0][3], problems[1][3]
    a = R.rrt(arm, clutter, qs, qg, jax.random.key(1), PARAMS, config=CONFIG)
    b = R.rrt(arm, clutter, qs, qg, jax.random.key(1), PARAMS, config=CONFIG)
    for name in R.RRTResult._fields:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    others = [R.rrt(arm, clutter, qs, qg, jax.random.key(s), PARAMS, config=CONFIG) for s in (2, 3)]
    assert any(
        int(o.iterations) != int(a.iterations) or not np.array_equal(np.asarray(o.path), np.asarray(a.path)) for o in others
    )


def test_gain_change_does_not_retrace(arm, clutter, problems):
    qs, qg = problems[0][0], problems[1][0]
    R.rrt(arm, clutter, qs, qg, jax.random.key(0), PARAMS, config=CONFIG)
    before = R._rrt_jit._cache_size()
    for p in (R.plain_rrt_params(step=0.2), PARAMS.replace(w_rep=2.0, effect_radius=0.05, margin=0.02, d0=0.3)):
        R.rrt(arm, clutter, qs, qg, jax.random.key(0), p, config=CONFIG)
    assert R._rrt_jit._cache_size() == before
    R.rrt_batch(arm, clutter, problems[0][:B], problems[1][:B], jax.random.key(0), PARAMS, config=CONFIG)
    before = R._rrt_batch_jit._cache_size()
    per_problem = R.plain_rrt_params(step=jnp.full(B, 0.25))  # [B] leaves: same shapes as broadcast scalars
    R.rrt_batch(arm, clutter, problems[0][:B], problems[1][:B], jax.random.key(0), per_problem, config=CONFIG)
    assert R._rrt_batch_jit._cache_size() == before


def test_irrt_vs_plain_rrt(arm, clutter, problems, capsys):
    qs, qg = problems
    out = {}
    for name, params in (("IRRT", PARAMS), ("RRT", R.plain_rrt_params(step=0.3, resolution=0.05, margin=0.01))):
        t0 = time.perf_counter()
        res = [R.rrt_batch(arm, clutter, qs[i : i + B], qg[i : i + B], jax.random.key(i), params, config=CONFIG)
               for i in range(0, len(qs), B)]  # fmt: skip
        succ = np.concatenate([np.asarray(r.success) for r in res])
        its = np.concatenate([np.asarray(r.iterations) for r in res])
        out[name] = (succ, its, time.perf_counter() - t0)
    with capsys.disabled():
        for name, (succ, its, dt) in out.items():
            print(f"\n{name}: {succ.sum()}/{len(succ)} solved, mean iterations {its.mean():.0f} "
                  f"(solved only {its[succ].mean():.0f}), {dt:.1f} s")  # fmt: skip
    for name, (succ, _, _) in out.items():
        assert succ.sum() > len(succ) // 2, f"{name} solved only {succ.sum()}/{len(succ)}"


def test_start_or_goal_in_collision_is_a_status(arm, clutter):
    inside = np.array([0.0, -1.5, 1.2, -1.2, -1.5, 0.0])
    free_q = np.array([2.2, -1.0, -1.0, 0.8, 1.5, 2.0])
    elbow = np.asarray(jax.jit(jp.joint_positions)(arm, jnp.asarray(inside, jnp.float32)))[3:4]
    blocker = jp.scenes.from_primitives(spheres=(elbow, [0.05]), capacity=CAPACITY)  # a ball at a joint
    assert _clearance_padded(arm, blocker, inside[None])[0] < 0
    for qa, qb, want in ((inside, free_q, Status.START_IN_COLLISION), (free_q, inside, Status.GOAL_IN_COLLISION)):
        res = R.rrt(arm, blocker, qa, qb, jax.random.key(0), PARAMS, config=CONFIG)
        assert int(res.status) == want and not bool(res.success)
        assert int(res.iterations) == 0 and int(res.n_waypoints) == 0
    out = free_q.copy()
    out[0] = 3.5  # beyond +π
    res = R.rrt(arm, clutter, out, free_q, jax.random.key(0), PARAMS, config=CONFIG)
    assert int(res.status) == Status.OUT_OF_LIMITS


def test_field_directions_match_potentials(arm, clutter, problems):
    """Bias 3's directions are the normalised gradients of eq. 6 / eq. 11; bias 2 moves a sample away."""
    rng = np.random.default_rng(1)
    cand = rng.uniform(-np.pi, np.pi, (256, 6))
    d = np.min(np.asarray(jax.jit(jp.link_clearance)(arm, clutter, jnp.asarray(cand, jnp.float32)))[:, 2:], -1)
    q = jnp.asarray(cand[int(np.argmax((d > 0.02) & (d < 0.08)))], jnp.float32)  # near an obstacle, not touching
    qg = jnp.asarray(problems[1][0], jnp.float32)
    p = R._check_params(PARAMS.replace(d0=0.3, effect_strength=0.05), None)
    apf = jp.APFParams(k_a=1.0, k_r=1.0, d0=0.3, k_q=0.0)

    @jax.jit
    def probe(q, p):  # one compile for everything this test looks at
        att, rep = R._field_directions(arm, clutter, q, qg, p, R.RRTConfig(attraction="workspace"))
        g = jax.jacrev(lambda x: jnp.stack(jp.potentials.potential_terms(arm, clutter, x, qg, apf)[:2]))(q)
        moved = R._effect_push(arm, clutter, q, p)
        outside = R._effect_push(arm, clutter, q, p.replace(effect_radius=jnp.float32(0.01)))
        lc = jp.link_clearance(arm, clutter, jnp.stack([q, moved]))
        return att, rep, g, moved, outside, lc

    att, rep, g, moved, outside, lc = probe(q, p)
    for got, grad in ((att, g[0]), (rep, g[1])):
        assert float(jnp.linalg.norm(grad)) > 0
        np.testing.assert_allclose(got, -grad / jnp.linalg.norm(grad), atol=1e-4)  # float32 gradients
    i = int(jnp.argmin(lc[0, 2:])) + 2  # the nearest link (links 0-1 cannot move away)
    assert 0 < float(jnp.max(jnp.abs(moved - q))) <= 0.05 + 1e-6  # effect_radius 0.08 m: q lies in the area
    assert float(lc[1, i]) > float(lc[0, i])  # pushed away from its nearest obstacle
    np.testing.assert_array_equal(outside, q)  # effect_radius 0.01 m: outside the area, untouched


@pytest.mark.parametrize(
    "change",
    [
        {"q_start": np.zeros(5)},
        {"q_goal": np.array([0.0, np.nan, 0, 0, 0, 0])},
        {"key": 0},
        {"params": R.RRTParams(step=0.0)},
        {"params": R.RRTParams(goal_bias=1.5)},
        {"params": R.RRTParams(margin=-0.01)},
        {"params": R.RRTParams(w_att=np.ones(3))},
    ],
)
def test_host_validation(arm, empty, change):
    kw = dict(q_start=np.zeros(6), q_goal=np.ones(6), key=jax.random.key(0), params=PARAMS)
    kw.update(change)
    with pytest.raises(jp.InputError):
        R.rrt(arm, empty, kw["q_start"], kw["q_goal"], kw["key"], kw["params"], config=CONFIG)


def test_batch_validation_and_config_errors(arm, empty):
    with pytest.raises(jp.InputError):
        R.rrt_batch(arm, empty, np.zeros((3, 6)), np.zeros((2, 6)), jax.random.key(0), config=CONFIG)
    with pytest.raises(jp.InputError):
        R.rrt(arm, jax.tree.map(lambda x: jnp.stack([x, x]), empty), np.zeros(6), np.ones(6), jax.random.key(0))
    with pytest.raises(jp.ConfigError):
        R.RRTConfig(capacity=1)
    with pytest.raises(jp.ConfigError):
        R.RRTConfig(attraction="cartesian")
    assert R.RRTConfig(max_step=0.3, min_resolution=0.05).edge_samples == 6


def test_resolution_finer_than_the_buffers_is_rejected(arm, empty):
    fine = PARAMS.replace(resolution=0.03)  # CONFIG sizes its buffers for 0.05 rad
    with pytest.raises(jp.InputError, match=r"params.resolution = 0.03.*min_resolution = 0.05"):
        R.rrt(arm, empty, np.zeros(6), np.ones(6), jax.random.key(0), fine, config=CONFIG)
    with pytest.raises(jp.InputError, match="min_resolution"):
        R.rrt_batch(arm, empty, np.zeros((B, 6)), np.ones((B, 6)), jax.random.key(0), fine, config=CONFIG)
    with pytest.raises(jp.InputError, match="min_resolution"):
        jp.plan_batch(arm, empty, np.zeros((1, 6)), np.ones((1, 6)), key=jax.random.PRNGKey(0),
                      rrt_params=R.RRTParams(resolution=0.03))  # PlannerConfig's default RRTConfig: 0.05


def test_buffers_sized_finer_grow_the_same_tree(arm, clutter, problems):
    """Extra buffer entries only repeat the segment's end: a config sized for 0.025 rad (twice the
    samples) grows exactly the tree of one sized for the 0.05 rad actually used."""
    qs, qg = problems
    fine = dataclasses.replace(CONFIG, min_resolution=0.025)
    assert fine.edge_samples == 2 * CONFIG.edge_samples and fine.connect_samples == 2 * CONFIG.connect_samples
    a = R.rrt(arm, clutter, qs[0], qg[0], jax.random.key(5), PARAMS, config=CONFIG)
    b = R.rrt(arm, clutter, qs[0], qg[0], jax.random.key(5), PARAMS, config=fine)
    assert int(a.iterations) > 1  # the tree grew (the straight segment was not free)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_one_tree_in_a_bidirectional_program_is_the_one_tree_config(arm, clutter, problems):
    """two_trees=False under a bidirectional config (traced, per problem) grows exactly the tree of
    the one-tree config with the same key: IRRT and RRT-Connect can share one compiled program.
    Mixing both in one vmapped call keeps each row's own tree."""
    bi = dataclasses.replace(CONFIG, bidirectional=True)
    qs, qg = (jnp.asarray(x[:B], jnp.float32) for x in problems)
    keys = jax.random.split(jax.random.key(7), B)
    two = jnp.array([False, True, False, True])

    @jax.jit
    def grow(qs, qg, keys, two):
        def one(a, b, k, t):
            st = R.rrt_grow(arm, clutter, a, b, PARAMS, bi, R.rrt_init(arm, clutter, a, b, k, PARAMS, bi, t))
            return R.rrt_result(st, b, bi)
        return jax.vmap(one)(qs, qg, keys, two)

    got = grow(qs, qg, keys, two)
    for b in range(B):
        want = R.rrt(arm, clutter, qs[b], qg[b], keys[b], PARAMS, config=bi if bool(two[b]) else CONFIG)
        for name in R.RRTResult._fields:
            np.testing.assert_allclose(np.asarray(getattr(got, name)[b]), np.asarray(getattr(want, name)), rtol=0, atol=1e-6,
                                       err_msg=f"{name}, row {b}")
    st = R.rrt_init(arm, clutter, qs[0], qg[0], keys[0], PARAMS, CONFIG, True)
    assert not bool(st.two_trees)  # a one-tree config grows one tree whatever it is told


def test_plain_params_zero_every_bias():
    p = R.plain_rrt_params()
    assert p.goal_bias == p.w_att == p.w_rep == p.effect_strength == 0.0


def test_bidirectional_trees_meet_on_a_collision_free_path(arm, clutter, problems):
    """Two trees (RRT-Connect): rrt_batch equals a loop of rrt calls; every path runs from q_start to
    q_goal clear of the margin at waypoints and free at the 0.01 rad re-check; the goal tree grew (a
    single tree keeps it at its root)."""
    bi = dataclasses.replace(CONFIG, bidirectional=True)
    qs, qg = problems[0][:8], problems[1][:8]
    key = jax.random.key(5)
    both = _batch_equals_loop_on_free_paths(arm, clutter, qs, qg, key, bi)
    one_tree = R.rrt_batch(arm, clutter, qs, qg, key, PARAMS, config=CONFIG)
    st = jax.vmap(lambda a, b, k: R.rrt_grow(arm, clutter, a, b, PARAMS, bi, R.rrt_init(arm, clutter, a, b, k, PARAMS, bi)))(
        jnp.asarray(qs, jnp.float32), jnp.asarray(qg, jnp.float32), jax.random.split(key, 8))
    goal_side = ((np.asarray(st.carry.side) == 1) & (np.arange(bi.capacity)[None, :] < np.asarray(st.carry.count)[:, None])).sum(1)
    assert np.all(goal_side >= 1) and np.any(goal_side > 1), goal_side  # node 1 is the goal root
    assert np.asarray(both.success).all() and np.asarray(one_tree.success).all()
    with pytest.raises(jp.ConfigError, match="bidirectional"):
        R.RRTConfig(bidirectional=1)


@pytest.mark.parametrize("bidirectional", [False, True])
def test_several_extensions_per_pass(arm, clutter, problems, bidirectional):
    """K = 4 extensions a pass (one collision call): rrt_batch equals a loop of rrt calls, every path is
    free at the 0.01 rad re-check, a pass adds at most K nodes (+1 CONNECT move with two trees), and the
    8 trees' median pass count is below that of one extension a pass."""
    one_ext = dataclasses.replace(CONFIG, bidirectional=bidirectional)
    cfg = dataclasses.replace(one_ext, extensions=4)
    assert cfg.rows_per_pass == 4 * CONFIG.edge_samples + CONFIG.connect_samples
    qs, qg = problems[0][:8], problems[1][:8]
    key = jax.random.key(3)
    many = _batch_equals_loop_on_free_paths(arm, clutter, qs, qg, key, cfg)
    single = R.rrt_batch(arm, clutter, qs, qg, key, PARAMS, config=one_ext)
    it, size = np.asarray(many.iterations), np.asarray(many.tree_size)
    added = size - 1 - bidirectional  # tree_size counts the roots (the goal's only with two trees)
    assert np.all(added <= (cfg.extensions + bidirectional) * np.maximum(it - 1, 0)) and np.any(added > it), (size, it)
    assert np.median(it) < np.median(np.asarray(single.iterations)), (it, np.asarray(single.iterations))
    with pytest.raises(jp.ConfigError, match="extensions"):
        R.RRTConfig(extensions=0)
