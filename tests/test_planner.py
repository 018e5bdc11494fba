"""The planning pipeline: trap escape, vmap ≡ loop, determinism, no retrace on new gains, MuJoCo-checked success."""

import dataclasses
import os

import jax
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import batch
from jaxplan.types import Status

SCENES = os.path.join(os.path.dirname(__file__), "..", "scenes")


@pytest.fixture(scope="module")
def trap():
    path = os.path.join(SCENES, "u_trap.json")
    meta = jp.scenes.load_meta(path)
    return jp.scenes.load(path), np.array(meta["q_start"]), np.array(meta["q_goal"])


def test_classic_apf_is_trapped_and_research_method_escapes(trap, ur5):
    scene, qs, qg = trap
    key = jax.random.PRNGKey(0)
    classic = jp.plan(ur5, scene, qs, qg, key=key, config=batch.for_method("apf"))
    assert int(classic.status) in (Status.LOCAL_MINIMUM, Status.MAX_STEPS)
    assert not bool(classic.success)
    ticks = []
    res = jp.plan(ur5, scene, qs, qg, key=key, progress=lambda *a: ticks.append(a))
    assert bool(res.success), Status(int(res.status)).name
    assert int(res.stats["stage"]) in (1, 2)  # solved by an escape (A*) or the IRRT re-planner, not plain APF
    # progress: every stage reports its start (done 0) and then its end (done == total), escape rounds included
    stages = [t[0] for t in ticks]
    assert "escape" in stages and stages[0] == "apf", stages
    for i in range(0, len(ticks), 2):
        (s0, d0, n0), (s1, d1, n1) = ticks[i], ticks[i + 1]
        assert s0 == s1 and d0 == 0 and d1 == n1 == n0, ticks
    ok = jp.validate(ur5, scene, jax.tree.map(lambda x: np.asarray(x)[None], res.path), np.array([res.n_waypoints]),
                     q_start=qs[None], q_goal=qg[None], backend="native")
    assert ok.all()


def _small_problems():
    scene = jp.scenes.from_primitives(spheres=([[0.45, -0.3, 0.3], [0.2, 0.5, 0.4]], [0.1, 0.08]), ground_z=-0.5)
    qs = np.array([[0.0, -1.2, 1.4, -1.8, -1.57, 0.0], [0.3, -1.5, 1.2, -1.0, -1.57, 0.2], [-0.5, -1.0, 1.0, -1.5, -1.2, 0.0]])
    qg = np.array([[-1.2, -1.0, 1.2, -1.6, -1.57, 0.3], [1.4, -1.1, 1.5, -1.2, -1.0, 0.0], [1.0, -1.4, 1.6, -1.4, -1.5, 0.5]])
    return scene, qs, qg


def test_plan_batch_equals_loop_of_plan_and_is_deterministic(ur5):
    scene, qs, qg = _small_problems()
    key = jax.random.PRNGKey(3)
    res = jp.plan_batch(ur5, scene, qs, qg, key=key)
    again = jp.plan_batch(ur5, scene, qs, qg, key=key)
    np.testing.assert_array_equal(res.path, again.path)
    np.testing.assert_array_equal(res.status, again.status)
    for i in range(len(qs)):
        one = jp.plan(ur5, scene, qs[i], qg[i], key=jax.random.fold_in(key, i))
        assert int(one.status) == int(res.status[i])
        assert int(one.n_waypoints) == int(res.n_waypoints[i])
        np.testing.assert_allclose(one.path, res.path[i], atol=1e-5)
    assert res.success.all()
    assert np.all(np.isfinite(res.stats["ee_path_length"])) and np.all(res.stats["execution_time"] > 0)


def test_endpoints_closer_than_the_margin_plan_with_a_lower_margin(ur5):
    """A MotionBenchMaker-style start (closer to an obstacle than the margin, not touching it) used to
    fail every stage; that problem now plans with half its endpoints' obstacle clearance as margin,
    collision-free in MuJoCo, while the problems whose endpoints keep the margin keep it."""
    _, qs, qg = _small_problems()
    scene = jp.scenes.from_primitives(  # _small_problems' spheres + one a few mm from problem 0's start
        spheres=([[0.45, -0.3, 0.3], [0.2, 0.5, 0.4], [-0.713, -0.122, 0.232]], [0.1, 0.08, 0.04]), ground_z=-0.5)
    obstacle = lambda q: np.min(np.asarray(jp.geometry.sphere_clearance(ur5, scene, q)), axis=-1)  # what a margin guards
    c_end = np.minimum(obstacle(qs), obstacle(qg))
    assert 0 < c_end[0] < 0.01 < c_end[1:].min()
    res = jp.plan_batch(ur5, scene, qs, qg, key=jax.random.PRNGKey(3), margin=0.01)
    np.testing.assert_allclose(res.stats["margin"], [0.5 * c_end[0], 0.01, 0.01], rtol=1e-5)
    assert res.success.all(), [Status(int(s)).name for s in res.status]
    assert jp.validate(ur5, scene, res.path, res.n_waypoints, q_start=qs, q_goal=qg, backend="native").all()
    p = res.path[0, : res.n_waypoints[0]]
    dense = (p[:-1][None] + np.linspace(0, 1, 51)[:, None, None] * (p[1:] - p[:-1])[None]).reshape(-1, 6)
    assert float(np.min(obstacle(dense))) > 0  # dense JAX re-check: no contact anywhere along it
    np.testing.assert_array_equal(batch.endpoint_margin(0.02, np.array([0.05, 0.01, 0.0])), np.float32([0.02, 0.005, 0.0]))


def test_new_gain_does_not_recompile(ur5):
    scene, qs, qg = _small_problems()
    key = jax.random.PRNGKey(0)
    cfg = batch.PlannerConfig(method="apf", smooth=False)
    jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg, params=jp.APFParams(k_r=0.002))
    n = batch._apf_advance_batch._cache_size()
    for kr, d0 in ((0.01, 0.15), (0.05, 0.2)):
        jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg, params=jp.APFParams(k_r=kr, d0=d0))
    assert batch._apf_advance_batch._cache_size() == n


def test_bad_problems_raise_or_are_marked(ur5):
    scene, qs, qg = _small_problems()
    bad = qs.copy()
    bad[0, 1] = 4.0
    with pytest.raises(jp.InputError, match="outside its limits"):
        jp.plan_batch(ur5, scene, bad, qg, key=jax.random.PRNGKey(0))
    inside = np.array([[0.0, -1.2, 1.4, -1.8, -1.57, 0.0]])
    blocked = jp.scenes.from_primitives(spheres=(np.asarray(jp.tool_pose(ur5, inside[0])[:3, 3])[None], [0.05]))
    with pytest.raises(jp.CollisionError, match="start configuration"):
        jp.plan_batch(ur5, blocked, inside, qg[:1], key=jax.random.PRNGKey(0))
    res = jp.plan_batch(ur5, blocked, inside, qg[:1], key=jax.random.PRNGKey(0), on_invalid="status")
    assert int(res.status[0]) == Status.START_IN_COLLISION and not res.success[0]
    with pytest.raises(jp.InputError, match="key is required"):
        jp.plan_batch(ur5, scene, qs, qg, key=None)


def _orchard_check(n: int, seed: int):
    scene, info = jp.scenes.orchard(seed=seed, obstacle_ratio=0.25, fruit="apple", n_targets=8, return_info=True)
    arm = jp.problems.orchard_arm()
    probs = jp.problems.orchard_problems(arm, scene, n, key=jax.random.PRNGKey(seed), approach=-info["approach"])
    res = jp.plan_batch(arm, scene, probs.q_start, probs.q_goal, key=jax.random.PRNGKey(seed + 1))
    ok = res.success
    # Independent oracle: native MuJoCo on the exported MJCF, dense samples 0.01 rad apart.
    checked = jp.validate(arm, scene, res.path[ok], res.n_waypoints[ok], q_start=probs.q_start[ok], q_goal=probs.q_goal[ok], backend="native")
    assert checked.all(), f"{(~checked).sum()} reported successes touch an obstacle in MuJoCo"
    assert np.all(np.isfinite(res.path))
    return ok.mean()


def test_orchard_successes_are_collision_free_in_mujoco():
    rate = _orchard_check(16, seed=0)
    assert rate >= 0.75, rate


@pytest.mark.slow
def test_orchard_success_rate_200_problems():
    rates = [_orchard_check(50, seed=s) for s in range(4)]
    print(f"orchard success rates over 4 x 50 problems: {rates}")
    assert np.mean(rates) >= 0.95, rates


@pytest.mark.parametrize("method", ["iapf", "astar", "rrt", "irrt"])
def test_baselines_run_through_the_same_api(ur5, method):
    scene, qs, qg = _small_problems()
    res = jp.plan_batch(ur5, scene, qs, qg, key=jax.random.PRNGKey(0), config=batch.for_method(method))
    assert res.path.shape == (3, batch.PlannerConfig().capacity, 6)
    assert res.success.any(), [Status(int(s)).name for s in res.status]
    ok = res.success
    checked = jp.validate(ur5, scene, res.path[ok], res.n_waypoints[ok], q_start=qs[ok], q_goal=qg[ok], backend="native")
    assert checked.all()
    if method in ("rrt", "irrt"):
        assert np.all(res.stats["stage"][ok] == 2)


def test_irrt_rounds_equal_one_long_run(trap, ur5, monkeypatch):
    """The IRRT stage grows trees in rounds and regroups the unfinished ones: the same plans as one run."""
    scene, q0, q1 = trap
    shift = np.linspace(-0.1, 0.1, 6)[:, None] * np.array([1.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    qs, qg = q0 + shift, np.repeat(np.asarray(q1)[None], 6, 0)  # 6 problems, one bucket of 6
    cfg = batch.for_method("irrt")
    key = jax.random.PRNGKey(3)
    monkeypatch.setattr(batch, "RRT_ROUNDS", ())
    one = jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg)
    monkeypatch.setattr(batch, "RRT_ROUNDS", (1, 2, 3, 5, 8, 13, 21, 34))
    staged = jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg)
    assert len(set(one.stats["rrt_iterations"].tolist())) > 2, one.stats["rrt_iterations"]  # finish in different rounds
    for f in ("path", "n_waypoints", "status", "success"):
        np.testing.assert_array_equal(getattr(one, f), getattr(staged, f), err_msg=f)
    np.testing.assert_array_equal(one.stats["rrt_iterations"], staged.stats["rrt_iterations"])


def test_irrt_path_rejected_by_the_dense_recheck_is_replanned(trap, ur5):
    """IRRT edges checked at 0.3 rad (coarser than the final 0.02 rad re-check) give paths the re-check
    rejects; rrt_retries grows fresh trees for exactly those problems, and the others keep their plans."""
    from jaxplan.rrt import RRTConfig, RRTParams

    scene, q0, q1 = trap
    shift = np.linspace(-0.1, 0.1, 8)[:, None] * np.array([1.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    qs, qg = q0 + shift, np.repeat(np.asarray(q1)[None], 8, 0)
    rrt = RRTConfig(capacity=1024, max_iters=1500, max_path=128, min_resolution=0.3, max_step=0.3)
    coarse = RRTParams(resolution=0.3, step=0.3)
    run = lambda retries: jp.plan_batch(ur5, scene, qs, qg, key=jax.random.PRNGKey(3), rrt_params=coarse,
                                        config=batch.for_method("irrt", rrt=rrt, rrt_retries=retries))
    once, retried = run(0), run(3)
    rejected = np.asarray(once.status) == Status.PATH_IN_COLLISION
    assert rejected.any() and once.success[~rejected].all()
    assert retried.success.all(), [Status(int(s)).name for s in retried.status]
    np.testing.assert_array_equal(retried.path[~rejected], once.path[~rejected])
    np.testing.assert_array_equal(retried.stats["rrt_iterations"][~rejected], once.stats["rrt_iterations"][~rejected])
    assert np.all(retried.stats["rrt_iterations"][rejected] > once.stats["rrt_iterations"][rejected])  # both trees counted
    assert jp.validate(ur5, scene, retried.path, retried.n_waypoints, q_start=qs, q_goal=qg, backend="native").all()
    with pytest.raises(jp.ConfigError, match="rrt_retries"):
        jp.PlannerConfig(rrt_retries=-1)


def test_apf_rounds_equal_one_long_run(ur5, monkeypatch):
    """The APF stage steps runs in rounds and regroups the unfinished ones: the same plans as one run."""
    scene, qs, qg = _small_problems()
    shift = np.linspace(-0.15, 0.15, 12)[:, None] * np.array([1.0, 0.3, 0.0, 0.0, 0.5, 0.0])
    qs, qg = np.concatenate([qs + s for s in shift]), np.concatenate([qg - s for s in shift[::-1]])  # 36 problems: buckets 48 … 16
    cfg = batch.for_method("iapf", smooth=False)  # APF, then APF again from the escape points
    key = jax.random.PRNGKey(3)
    monkeypatch.setitem(batch.CALL_ROWS, "cpu", None)  # one call per subset (the bucket sizes below)
    monkeypatch.setattr(batch, "APF_ROUNDS", ())
    one = jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg)
    monkeypatch.setattr(batch, "APF_ROUNDS", (1, 2, 3, 5, 8, 13, 21, 34, 55))
    sizes = []
    advance = batch._apf_advance_batch
    monkeypatch.setattr(batch, "_apf_advance_batch", lambda *a, **k: sizes.append(len(a[3])) or advance(*a, **k))
    staged = jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg)
    assert len(set(one.stats["apf_steps"].tolist())) > 2, one.stats["apf_steps"]  # runs finish in different rounds
    assert max(sizes) == batch.bucket(36) == 48 and min(sizes) < 48, sizes  # the unfinished runs were regrouped into smaller buckets
    for f in ("path", "n_waypoints", "status", "success"):
        np.testing.assert_array_equal(getattr(one, f), getattr(staged, f), err_msg=f)
    for k in ("apf_steps", "escapes"):
        np.testing.assert_array_equal(one.stats[k], staged.stats[k], err_msg=k)


def test_smaller_subset_sizes_compile_ahead_and_serve_the_later_rounds(ur5, monkeypatch):
    """Where programs compile ahead (opt-in, :data:`jaxplan.compiling.AHEAD_WORKERS`; here on the CPU with one
    worker), a stage's first call compiles its smaller subset sizes in the background: the later
    rounds' calls find them compiled (the main thread compiles the APF advance once, at its first
    size), and the plans equal those planned without compiling ahead."""
    import threading

    from jaxplan import compiling

    scene, qs, qg = _small_problems()
    shift = np.linspace(-0.15, 0.15, 12)[:, None] * np.array([1.0, 0.3, 0.0, 0.0, 0.5, 0.0])
    qs, qg = np.concatenate([qs + s for s in shift]), np.concatenate([qg - s for s in shift[::-1]])  # 36 problems
    cfg = batch.for_method("iapf", smooth=False)
    cfg = dataclasses.replace(cfg, apf=dataclasses.replace(cfg.apf, max_steps=cfg.apf.max_steps + 3))  # programs no other test compiled
    key = jax.random.PRNGKey(3)
    monkeypatch.setitem(batch.CALL_ROWS, "cpu", None)  # one call per subset, as on an accelerator
    monkeypatch.setitem(batch.SUBSET_GROWTH, "cpu", 2)  # subsets of 16, 32, then the batch's 48
    monkeypatch.setattr(batch, "APF_ROUNDS", (1, 2, 3, 5, 8, 13, 21, 34, 55))
    assert batch._smaller_sizes(48, 36) == [16, 32]
    compiles, on = [], [True]
    listen = lambda event, seconds, **kw: compiles.append((kw.get("fun_name"), threading.current_thread().name)) \
        if on[0] and event == "/jax/core/compile/backend_compile_duration" else None
    jax.monitoring.register_event_duration_secs_listener(listen)  # (jax has no unregister: it goes quiet after)
    try:
        monkeypatch.setitem(compiling.AHEAD_WORKERS, "cpu", 1)
        ahead = jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg)
    finally:
        on[0] = False
    assert not compiling._AHEAD  # nothing left pending after the call
    advance = [thread for name, thread in compiles if name == "jit(_apf_advance_batch)"]
    assert advance.count(threading.main_thread().name) == 1, compiles
    assert any(t.startswith("jaxplan-compile") for t in advance), compiles  # the 16- and 32-row programs
    monkeypatch.setitem(compiling.AHEAD_WORKERS, "cpu", 0)
    plain = jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg)
    for f in ("path", "n_waypoints", "status", "success"):
        np.testing.assert_array_equal(getattr(ahead, f), getattr(plain, f), err_msg=f)
    np.testing.assert_array_equal(ahead.stats["apf_steps"], plain.stats["apf_steps"])


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="CALL_ROWS caps the CPU's stage calls")
def test_cpu_stage_calls_of_at_most_call_rows_plan_as_one_call(ur5, monkeypatch):
    """On the CPU a subset of more than ``CALL_ROWS`` problems runs as calls of that many rows, its
    rounds regrouped across the calls: no stage call has more rows, and the plans (paths, statuses,
    stages, steps and passes) are those of one call per subset. 12 table-top problems in 2 scenes
    (a scene per problem, sliced with the rows), every stage from APF to the fallback trees."""
    scene, pr, _ = jp.scenes.tabletop_set(2, 20, n_per_scene=6, seed=0, arm=ur5)
    names = ("_apf_init_batch", "_apf_advance_batch", "_temp_batch", "_segment_batch", "_path_free_batch", "_rrt_init_batch",
             "_rrt_grow_batch", "_finish_batch")
    sizes = {n: [] for n in names}
    for n in names:
        f = getattr(batch, n)
        monkeypatch.setattr(batch, n, lambda *a, _f=f, _n=n, **k: sizes[_n].append(len(jax.tree.leaves(a[2])[0])) or _f(*a, **k))
    run = lambda: jp.plan_batch(ur5, scene, pr.q_start, pr.q_goal, key=jax.random.PRNGKey(5), on_invalid="status")
    monkeypatch.setitem(batch.CALL_ROWS, "cpu", None)
    whole = run()
    whole_sizes = {n: list(v) for n, v in sizes.items()}
    for v in sizes.values():
        v.clear()
    monkeypatch.setitem(batch.CALL_ROWS, "cpu", 4)
    capped = run()
    assert max(max(v) for v in whole_sizes.values() if v) == 12 and max(max(v) for v in sizes.values() if v) == 4, (whole_sizes, sizes)
    assert sizes["_rrt_grow_batch"] and sizes["_apf_advance_batch"], sizes  # the trees and the field both ran
    assert whole_sizes["_finish_batch"][0] == 12 and sizes["_finish_batch"][:3] == [4, 4, 4]  # 12 rows as 3 calls of 4
    for f in ("n_waypoints", "status", "success"):
        np.testing.assert_array_equal(getattr(whole, f), getattr(capped, f), err_msg=f)
    np.testing.assert_allclose(whole.path, capped.path, atol=1e-5)  # float32 rounding: XLA vectorises 4 and 12 rows differently
    for k in ("stage", "apf_steps", "escapes", "rrt_iterations"):
        np.testing.assert_array_equal(whole.stats[k], capped.stats[k], err_msg=k)
    assert (whole.stats["stage"] >= 2).sum() >= 3, whole.stats["stage"]  # tree stages solved some


def test_plan_batch_with_the_device_astar_equals_the_host_astar(ur5):
    """The GPU default (the A* escape on the device) through the whole pipeline, on the CPU: the same
    plans as the host search, on table-top problems (batched scenes) whose escapes succeed and fail."""
    import dataclasses

    scene, pr, _ = jp.scenes.tabletop_set(1, 20, n_per_scene=8, seed=0, arm=ur5)
    key = jax.random.PRNGKey(3)
    res = {}
    for backend in ("host", "device"):
        cfg = jp.PlannerConfig(astar=dataclasses.replace(jp.PlannerConfig().astar, backend=backend))
        res[backend] = jp.plan_batch(ur5, scene, pr.q_start, pr.q_goal, key=key, config=cfg, on_invalid="status")
    host, dev = res["host"], res["device"]
    assert (host.stats["stage"] == 1).any() and (host.stats["astar_nodes"] >= 200).any()  # escapes that succeed and that fail
    for f in ("status", "success", "n_waypoints"):
        np.testing.assert_array_equal(getattr(dev, f), getattr(host, f), err_msg=f)
    np.testing.assert_allclose(dev.path, host.path, atol=1e-5)
    for k in ("astar_nodes", "escapes", "stage"):
        np.testing.assert_array_equal(dev.stats[k], host.stats[k], err_msg=k)


def test_buckets_bound_padding_and_the_number_of_compiled_sizes(monkeypatch):
    """A batch pads to at most 1.5x its size, a batch of B and all its subsets use ~2 log2(B) sizes,
    and a subset pads to the platform's floor (16 rows on the CPU, 256 on an accelerator) but never
    past the batch's own bucket; on an accelerator past the floor by doubling (``SUBSET_GROWTH``)."""
    n = np.arange(1, 16385)
    b = np.array([batch.bucket(int(i)) for i in n])
    assert np.all(b >= n) and np.all(b <= 1.5 * n) and np.all(np.diff(b) >= 0)
    assert batch.bucket(192) == 192 and batch.bucket(200) == 256 and batch.bucket(1) == 1
    assert len(set(b[:4096].tolist())) == 2 * 12 and len(set(b.tolist())) == 2 * 14
    assert [batch.subset_bucket(k, 4096) for k in (1, 20, 300)] == [16, 24, 384]
    assert batch.subset_bucket(1, 1) == 1 and batch.subset_bucket(3, 6) == 6
    # Past a call cap: the next multiple of it (the subset runs in calls of that many rows).
    assert [batch.subset_bucket(k, 4096, cap=16) for k in (1, 16, 17, 20, 300)] == [16, 16, 32, 32, 304]
    assert batch.subset_bucket(3, 6, cap=4) == 4 and batch.subset_bucket(5, 5, cap=4) == 8
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    monkeypatch.setitem(batch.SUBSET_GROWTH, "accelerator", None)  # two sizes an octave past the floor
    assert [batch.subset_bucket(k, 4096) for k in (1, 20, 300)] == [256, 256, 384]
    assert batch.subset_bucket(3, 100) == 128
    # The accelerator's default ladder: 256 · 2^k, at most the batch's bucket: 7 sizes up to 16,384.
    monkeypatch.undo()
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    s = np.array([batch.subset_bucket(int(k), 16384) for k in n])
    assert np.all(s >= n) and np.all(s <= np.maximum(2 * n, 256)) and np.all(np.diff(s) >= 0)
    assert sorted(set(s.tolist())) == [256 * 2**k for k in range(7)]
    assert [batch.subset_bucket(k, 12288) for k in (1, 300, 5000, 9000)] == [256, 512, 8192, 12288]
    assert batch.subset_bucket(3, 100) == 128 and batch.subset_bucket(1, 1) == 1
    monkeypatch.setitem(batch.SUBSET_GROWTH, "accelerator", 4)
    assert [batch.subset_bucket(k, 16384) for k in (1, 257, 1025, 5000)] == [256, 1024, 4096, 16384]


def test_paths_join_and_fit_their_capacity_as_one_path_at_a_time():
    """All paths' segments joined at once equal each path joined alone: repeated rows dropped (also
    across segment joins; found in the segments' own precision), short paths padded with their last
    row, long ones thinned to W rows that keep both ends; float32 out."""
    rng = np.random.default_rng(3)
    W, n = 8, 6

    def one(segs):  # the oracle: a path at a time, written out plainly
        p = np.concatenate(segs)
        p = np.array([r for k, r in enumerate(p) if k == 0 or np.any(np.abs(r - p[k - 1]) > 1e-9)]).astype(np.float32)
        if len(p) > W:
            p = p[[round(k * (len(p) - 1) / (W - 1)) for k in range(W)]]
        return np.concatenate([p, np.repeat(p[-1:], W - len(p), 0)]), len(p)

    paths = []
    for length in (1, 3, 8, 9, 20, 5, 1):
        rows = rng.normal(size=(length, n))  # float64, as the planner's segments may be
        rows[length // 2] = rows[max(0, length // 2 - 1)]  # a repeated row inside
        if length > 2:
            rows[1] = rows[0] + 1e-8  # apart in float64 (past 1e-9), equal in float32: kept, as the segments' precision says
        cut = rng.integers(0, length + 1)
        paths.append([rows[:1], rows[1:cut], rows[cut - 1 : cut] if cut else rows[:0], rows[max(cut, 1) :]])
    got, counts = batch._to_capacity(paths, W)
    assert got.shape == (len(paths), W, n) and got.dtype == np.float32 and counts.dtype == np.int32
    for k, segs in enumerate(paths):
        want, c = one(segs)
        assert counts[k] == c
        np.testing.assert_array_equal(got[k], want)
        assert np.array_equal(got[k, 0], np.float32(segs[0][0])) and np.array_equal(got[k, c - 1], np.float32(np.concatenate(segs)[-1]))


@pytest.mark.parametrize("irrt_passes", [150, 110])
def test_irrt_and_the_fallback_share_one_compiled_tree_program(trap, ur5, irrt_passes, monkeypatch):
    """A fallback RRTConfig that differs from the IRRT's only in ``bidirectional`` and ``max_iters`` runs
    both stages in one compiled program (one ``rrt_grow`` compilation per bucket instead of two), each
    tree stopping at its own stage's budget, and the plans are those of two separate programs."""
    import dataclasses

    from jaxplan.rrt import RRTConfig

    scene, q0, q1 = trap
    shift = np.linspace(-0.1, 0.1, 4)[:, None] * np.array([1.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    qs, qg = q0 + shift, np.repeat(np.asarray(q1)[None], 4, 0)
    tree = RRTConfig(capacity=256, max_iters=150, max_path=64)
    irrt = dataclasses.replace(tree, max_iters=irrt_passes)
    shared = jp.PlannerConfig(rrt=irrt, max_escapes=0, fallback=dataclasses.replace(tree, bidirectional=True))
    apart = jp.PlannerConfig(rrt=irrt, max_escapes=0, fallback=dataclasses.replace(tree, bidirectional=True, max_path=65))
    assert shared.shares_tree_program and not apart.shares_tree_program
    assert shared.rrt_program == shared.fallback and apart.rrt_program == irrt
    assert jp.PlannerConfig().rrt_program == dataclasses.replace(jp.PlannerConfig().fallback, max_iters=375)  # the default shares
    grow, programs = batch._rrt_grow_batch, set()

    def spy(*args, **kw):  # a compiled program per (static config, rows), whatever an earlier test compiled
        programs.add((kw["config"], len(args[2])))
        return grow(*args, **kw)

    monkeypatch.setattr(batch, "_rrt_grow_batch", spy)
    results, compiles = [], []
    for cfg in (shared, apart):
        programs.clear()
        results.append(jp.plan_batch(ur5, scene, qs, qg, key=jax.random.PRNGKey(3), config=cfg))
        compiles.append(len(programs))
    assert compiles == [1, 2]  # 4 problems: every stage in one bucket
    a, b = results
    stages = set(np.asarray(a.stats["stage"]).tolist())
    assert stages >= ({2} if irrt_passes == 150 else {2, 3}), a.stats["stage"]  # IRRT solved some (and, on 110 passes, left some)
    for k in ("stage", "rrt_iterations"):
        np.testing.assert_array_equal(a.stats[k], b.stats[k], err_msg=k)
    np.testing.assert_array_equal(np.asarray(a.status), np.asarray(b.status))
    np.testing.assert_allclose(np.asarray(a.path), np.asarray(b.path), rtol=0, atol=1e-5)


def test_retries_of_both_tree_kinds_grow_side_by_side(trap, ur5, monkeypatch):
    """Rejected IRRT and RRT-Connect paths (edges checked at 0.3 rad) are re-planned in one run of rounds
    where the two kinds share a program, with the trees, statuses and paths of one run per kind. (16 trap
    problems: with 8, whether both kinds need a retry in the same round depends on the key.)"""
    import dataclasses

    from jaxplan.rrt import RRTConfig, RRTParams

    scene, q0, q1 = trap
    shift = np.linspace(-0.1, 0.1, 16)[:, None] * np.array([1.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    qs, qg = q0 + shift, np.repeat(np.asarray(q1)[None], 16, 0)
    tree = RRTConfig(capacity=1024, max_iters=40, max_path=128, min_resolution=0.3, max_step=0.3)
    fb_params = dataclasses.replace(jp.PlannerConfig().fallback_params, resolution=0.3, step=0.3)
    mixed, select = [0], batch._select_rows

    def counted(*args):  # the rows of a run that mixes the two kinds are picked by _select_rows
        mixed[0] += 1
        return select(*args)

    monkeypatch.setattr(batch, "_select_rows", counted)
    results, n_mixed = [], []
    for fallback in (dataclasses.replace(tree, bidirectional=True), dataclasses.replace(tree, bidirectional=True, max_path=129)):
        cfg = jp.PlannerConfig(rrt=tree, max_escapes=0, rrt_retries=2, fallback=fallback, fallback_params=fb_params)
        results.append(jp.plan_batch(ur5, scene, qs, qg, key=jax.random.PRNGKey(0), rrt_params=RRTParams(resolution=0.3, step=0.3), config=cfg))
        n_mixed.append(mixed[0])
    shared, apart = results
    assert n_mixed[0] >= 1 and n_mixed[1] == n_mixed[0]  # the shared program mixed the kinds; two programs never do
    for k in ("stage", "rrt_iterations"):
        np.testing.assert_array_equal(shared.stats[k], apart.stats[k], err_msg=k)
    np.testing.assert_array_equal(np.asarray(shared.status), np.asarray(apart.status))
    np.testing.assert_allclose(np.asarray(shared.path), np.asarray(apart.path), rtol=0, atol=1e-5)


def test_trees_irrt_leaves_go_to_the_rrt_connect_fallback(trap, ur5):
    """With no A* escape and an IRRT budget too small to solve anything, the fallback (two trees, no field biases)
    solves the problems as stage 3, MuJoCo-valid; without it they stay RRT_FAILED; the baselines
    never use it."""
    from jaxplan.rrt import RRTConfig

    scene, q0, q1 = trap
    shift = np.linspace(-0.1, 0.1, 4)[:, None] * np.array([1.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    qs, qg = q0 + shift, np.repeat(np.asarray(q1)[None], 4, 0)
    tiny = RRTConfig(capacity=1024, max_iters=2, max_path=128)
    run = lambda **kw: jp.plan_batch(ur5, scene, qs, qg, key=jax.random.PRNGKey(3), config=jp.PlannerConfig(rrt=tiny, max_escapes=0, **kw))
    alone = run(fallback=None)
    assert not alone.success.any() and np.all(np.asarray(alone.status) == Status.RRT_FAILED)
    res = run()
    assert res.success.all(), [Status(int(s)).name for s in res.status]
    assert np.all(res.stats["stage"] == 3) and np.all(res.stats["rrt_iterations"] > 2)
    assert jp.validate(ur5, scene, res.path, res.n_waypoints, q_start=qs, q_goal=qg, backend="native").all()
    irrt = jp.plan_batch(ur5, scene, qs, qg, key=jax.random.PRNGKey(3), config=batch.for_method("irrt", rrt=tiny))
    assert not irrt.success.any()
    with pytest.raises(jp.ConfigError, match="fallback"):
        jp.PlannerConfig(fallback=3)
