"""Tests of the batched joint-space A* escape (paper eq. 13, Fig. 6)."""

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import astar, geometry
from jaxplan.astar import AStarConfig, astar_batch
from jaxplan.errors import ConfigError, InputError
from jaxplan.types import Status

HOME = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])  # UR5 arm stretched out along -x, free
# One bucket of 1024 rows covers every round of these small tests: one compile per scene layout.
CFG = AStarConfig(min_bucket=1024, max_nodes=400, backend="host")
BACKENDS = pytest.mark.parametrize("backend", ["host", "device"])


def _wall(theta=0.3, top=0.3, width=0.08):
    """A thin vertical box swept by the tool when joint 1 (pan) turns from 0 to 0.6 rad at HOME."""
    c, s = math.cos(theta), math.sin(theta)
    x, y = c * -0.487 - s * -0.109, s * -0.487 + c * -0.109  # HOME tool xy, turned by theta
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return jp.scene.from_primitives(boxes=([[x, y, top / 2]], [R], [[width, 0.02, top / 2]]))


def _pan(d0, d1=0.0):
    q = HOME.copy()
    q[0] += d0
    q[1] += d1
    return q


def _valid_path(res, b):
    k = int(res.n_waypoints[b])
    return np.asarray(res.path[b, :k], np.float64)


_free_and_clearance = jax.jit(lambda arm, scene, q: (geometry.is_free(arm, scene, q), geometry.clearance(arm, scene, q)))


def _check(arm, scene, q):
    """(is_free [N] bool, clearance [N] m) of configurations q [N, 6], padded to >= 1024 rows (one compile)."""
    q = np.asarray(q, np.float64).reshape(-1, 6)
    cap = max(1024, 1 << (len(q) - 1).bit_length())
    pad = np.concatenate([q, np.repeat(q[-1:], cap - len(q), 0)])
    free, clear = _free_and_clearance(arm, scene, jnp.asarray(pad, jnp.float32))
    return np.asarray(free)[: len(q)], np.asarray(clear)[: len(q)]


def _dense(path, spacing):
    """Every segment of path [K, 6] sampled at <= spacing rad (Euclidean), end points included."""
    pts = []
    for a, b in zip(path[:-1], path[1:]):
        m = max(1, math.ceil(np.linalg.norm(b - a) / spacing))
        pts.append(a + np.linspace(0.0, 1.0, m + 1)[:, None] * (b - a))
    return np.concatenate(pts)


@BACKENDS
@pytest.mark.parametrize("expansions", [1, 4])
def test_empty_scene_path_bounds(ur5, expansions, backend):
    qa, qb = HOME, _pan(0.55, 0.2)
    res = astar_batch(ur5, jp.scene.from_primitives(), qa[None], qb[None], config=AStarConfig(
        min_bucket=1024, expansions_per_round=expansions, backend=backend))
    assert bool(res.success[0]) and int(res.status[0]) == Status.SUCCESS
    p = _valid_path(res, 0)
    np.testing.assert_array_equal(p[0], qa.astype(np.float32))
    np.testing.assert_array_equal(p[-1], qb.astype(np.float32))
    np.testing.assert_array_equal(np.asarray(res.path[0, len(p):]), np.broadcast_to(p[-1], (256 - len(p), 6)))
    length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    d = qb - qa
    # Lower bound: a path is never shorter than the straight segment. Upper bound (strict A*, consistent
    # h): the first goal popped has f <= f(p*) with p* = the lattice node nearest the target
    # (∞-norm <= step/2): L <= step·‖round(Δ/step)‖₁ + ‖p* − target‖₂ <= ‖Δ‖₁ + (n + √n)·step/2, and
    # ‖Δ‖₁ <= √n ‖Δ‖₂. (A fixed "1.5×" does not hold for axis moves: a diagonal Δ costs √n × straight.)
    n, step = 6, 0.1
    assert length >= np.linalg.norm(d) - 1e-6
    assert length <= np.abs(d).sum() + (n + math.sqrt(n)) * step / 2 + 1e-5
    assert length <= math.sqrt(n) * np.linalg.norm(d) + (n + math.sqrt(n)) * step / 2


@BACKENDS
def test_wall_is_escaped_and_path_is_free(ur5, backend):
    scene, qa, qb = _wall(), HOME, _pan(0.6)
    free, _ = _check(ur5, scene, _dense(np.stack([qa, qb]), 0.002))
    assert free[0] and free[-1] and not free.all()  # the straight segment hits the wall
    # Edge checks as dense as the independent re-check (0.1 rad / 10), small margin for float32 rounding.
    cfg = AStarConfig(min_bucket=1024, edge_samples=9, resolution=0.01, max_nodes=400, backend=backend)
    res = astar_batch(ur5, scene, qa[None], qb[None], config=cfg, margin=0.001)
    assert int(res.status[0]) == Status.SUCCESS, Status(int(res.status[0]))
    p = _valid_path(res, 0)
    np.testing.assert_array_equal(p[0], qa.astype(np.float32))
    np.testing.assert_array_equal(p[-1], qb.astype(np.float32))
    steps = np.abs(np.diff(p[:-1], axis=0))  # lattice moves: one joint by one step (axis neighbours)
    np.testing.assert_allclose(np.sort(steps, axis=1)[:, -1], 0.1, atol=1e-5)
    assert np.all(np.sort(steps, axis=1)[:, :-1] < 1e-5)
    _, clear = _check(ur5, scene, _dense(p, 0.01))
    assert clear.min() > 0.0


def test_batch_equals_loop_and_one_call_per_round(ur5):
    scene = _wall()
    qa = np.stack([HOME, HOME, _pan(0.1)])
    qb = np.stack([_pan(0.6), _pan(0.3, -0.2), _pan(-0.3)])
    res = astar_batch(ur5, scene, qa, qb, config=CFG)
    singles = [astar_batch(ur5, scene, qa[i : i + 1], qb[i : i + 1], config=CFG) for i in range(3)]
    for i, r in enumerate(singles):
        assert int(res.status[i]) == int(r.status[0]) == Status.SUCCESS
        assert int(res.n_waypoints[i]) == int(r.n_waypoints[0])
        assert int(res.nodes_expanded[i]) == int(r.nodes_expanded[0])
        np.testing.assert_array_equal(np.asarray(res.path[i]), np.asarray(r.path[0]))
    # One batched call per round: the batch needs as many calls as its slowest problem, not the sum; a
    # round pops between 1 and E nodes of each unfinished problem.
    assert res.n_device_calls == max(r.n_device_calls for r in singles)
    expanded = np.asarray(res.nodes_expanded)
    assert math.ceil(expanded.max() / CFG.expansions_per_round) <= res.n_device_calls <= expanded.max()
    assert res.n_device_calls < sum(r.n_device_calls for r in singles)
    assert np.all(np.asarray(res.wall_time) >= 0)


def test_node_codes_past_int64_search_the_same(ur5, monkeypatch):
    """The host search packs each node's problem and lattice key into one int64 code; a batch whose
    codes would not fit (a fine lattice over wide joint ranges) codes them as Python integers: the same
    statuses, nodes, paths and device calls."""
    scene = _wall()
    qa = np.stack([HOME, HOME, _pan(0.1), _pan(0.6)])
    qb = np.stack([_pan(0.6), _pan(0.3, -0.2), _pan(-0.3), HOME])
    whole = astar_batch(ur5, scene, qa, qb, config=CFG)
    dtypes, nodes = [], astar._Nodes
    monkeypatch.setattr(astar, "_Nodes", lambda *a: dtypes.append((t := nodes(*a)).dtype) or t)
    monkeypatch.setattr(astar, "_CODE_LIMIT", 1000)  # far below 4 problems' codes
    wide = astar_batch(ur5, scene, qa, qb, config=CFG)
    assert dtypes == [object]
    for field in ("status", "nodes_expanded", "n_waypoints", "path"):
        np.testing.assert_array_equal(np.asarray(getattr(wide, field)), np.asarray(getattr(whole, field)), err_msg=field)
    np.testing.assert_array_equal(np.asarray(whole.status), Status.SUCCESS)
    assert wide.n_device_calls == whole.n_device_calls


@BACKENDS
def test_failure_statuses(ur5, backend):
    scene = jp.scene.from_primitives(spheres=([[-0.45, 0.2, 0.3]], [0.1]))
    q_hit = _pan(-0.45)  # tool swings into the sphere
    assert _check(ur5, scene, np.stack([HOME, q_hit]))[0].tolist() == [True, False]
    qa = np.stack([HOME, q_hit, HOME, HOME])
    qb = np.stack([q_hit, HOME, _pan(2.5), _pan(0.2) + [0, 0, 0, 0, 0, 4.0]])
    res = astar_batch(ur5, scene, qa, qb, config=AStarConfig(min_bucket=1024, max_nodes=6, backend=backend))
    want = [Status.GOAL_IN_COLLISION, Status.START_IN_COLLISION, Status.MAX_STEPS, Status.OUT_OF_LIMITS]
    assert [Status(int(s)) for s in res.status] == want
    assert not np.asarray(res.success).any()
    assert int(res.nodes_expanded[2]) == 6
    np.testing.assert_array_equal(np.asarray(res.n_waypoints), 1)


@BACKENDS
def test_no_escape_when_the_lattice_is_exhausted(ur5, backend):
    # Limits leave only joint 1 free over 5 lattice nodes; no node comes within 0.01 rad of the target.
    lo, hi = HOME - 0.05, HOME + 0.05
    lo[0], hi[0] = -0.25, 0.25
    arm = ur5.replace(lower=jnp.asarray(lo, jnp.float32), upper=jnp.asarray(hi, jnp.float32))
    cfg = AStarConfig(min_bucket=1024, goal_radius=0.01, backend=backend)
    res = astar_batch(arm, jp.scene.from_primitives(), HOME[None], _pan(0.05)[None], config=cfg)
    assert int(res.status[0]) == Status.NO_ESCAPE
    assert int(res.nodes_expanded[0]) == 5


@BACKENDS
def test_batched_scenes_match_single_scenes(ur5, backend):
    wall, empty = _wall(), jp.scene.from_primitives()
    scenes = jp.scene.stack([wall, empty])
    qa, qb = np.stack([HOME, HOME]), np.stack([_pan(0.6), _pan(0.6)])
    cfg = dataclasses.replace(CFG, backend=backend)
    res = astar_batch(ur5, scenes, qa, qb, config=cfg)
    for i, sc in enumerate((wall, empty)):
        r = astar_batch(ur5, sc, qa[i : i + 1], qb[i : i + 1], config=cfg)
        assert int(res.status[i]) == int(r.status[0]) == Status.SUCCESS
        assert int(res.nodes_expanded[i]) == int(r.nodes_expanded[0])
        np.testing.assert_array_equal(np.asarray(res.path[i]), np.asarray(r.path[0]))
    assert int(res.n_waypoints[0]) > int(res.n_waypoints[1])  # the wall forces a detour


@BACKENDS
def test_scene_index_picks_each_problems_scene_from_a_larger_batch(ur5, backend):
    """Problems searched in scenes[scene_index[b]] of a batch of three equal the same problems with
    their scenes gathered, and a subset of other sizes keeps the host search's one compiled call."""
    wall, empty, high = _wall(), jp.scene.from_primitives(), _wall(theta=0.15, top=0.25)
    scenes = jp.scene.stack([wall, empty, high])
    idx = np.array([2, 0, 2, 1])
    qa, qb = np.stack([HOME] * 4), np.stack([_pan(0.6)] * 4)
    cfg = dataclasses.replace(CFG, backend=backend)
    res = astar_batch(ur5, scenes, qa, qb, config=cfg, scene_index=idx)
    ref = astar_batch(ur5, jp.scene.stack([(wall, empty, high)[i] for i in idx]), qa, qb, config=cfg)
    for field in ("status", "nodes_expanded", "n_waypoints", "path"):
        np.testing.assert_array_equal(np.asarray(getattr(res, field)), np.asarray(getattr(ref, field)), err_msg=field)
    assert int(res.n_waypoints[1]) > int(res.n_waypoints[3])  # the wall (scene 0) forces a detour, the empty scene none
    if backend == "host":
        before = astar._TRACES[0]
        sub = astar_batch(ur5, scenes, qa[:3], qb[:3], config=cfg, scene_index=idx[1:])  # 3 problems, same scenes
        assert astar._TRACES[0] == before
        np.testing.assert_array_equal(np.asarray(sub.path), np.asarray(res.path[1:]))


def test_new_scene_or_margin_does_not_recompile(ur5):
    qa, qb = HOME[None], _pan(0.3)[None]
    astar_batch(ur5, _wall(), qa, qb, config=CFG)
    before = astar._TRACES[0]
    t = time.perf_counter()
    res = astar_batch(ur5, _wall(theta=0.15, top=0.25), qa, qb, config=CFG, margin=0.0005)
    assert astar._TRACES[0] == before
    assert bool(res.success[0]) and time.perf_counter() - t < 30


def test_device_backend_equals_a_loop_of_single_problems_and_the_host_search(ur5, monkeypatch):
    """The device search (vmapped while_loops in calls of ``DEVICE_ROUNDS`` popped nodes, the unfinished
    searches regrouped into smaller batches between calls: here 8 rows, then 4, then 1) against two
    oracles: the same problems one at a time, and the host search (heaps and dicts): the same
    statuses, nodes popped and paths; and against the default ladder (no regrouping below 256 rows)."""
    default = astar_batch(ur5, _wall(), np.stack([HOME, HOME, _pan(0.1), HOME, _pan(0.6)]),
                          np.stack([_pan(0.6), _pan(0.3, -0.2), _pan(-0.3), _pan(0.55, 0.2), HOME]),
                          config=dataclasses.replace(CFG, backend="device"))
    monkeypatch.setitem(astar.DEVICE_LADDER, "floor", 1)  # regroup down to single rows
    seen, take_rows = [], astar.take_rows
    monkeypatch.setattr(astar, "take_rows", lambda tree, keep: seen.append(len(keep)) or take_rows(tree, keep))
    scene = _wall()
    qa = np.stack([HOME, HOME, _pan(0.1), HOME, _pan(0.6)])
    qb = np.stack([_pan(0.6), _pan(0.3, -0.2), _pan(-0.3), _pan(0.55, 0.2), HOME])
    dev = dataclasses.replace(CFG, backend="device")
    res = astar_batch(ur5, scene, qa, qb, config=dev)
    host = astar_batch(ur5, scene, qa, qb, config=CFG)
    slowest = int(np.max(res.nodes_expanded))
    assert res.n_device_calls == 1 + sum(u < slowest for u in astar.DEVICE_ROUNDS) == 5  # 13 to 153 nodes
    assert 1 in seen and all(k < 8 for k in seen), seen  # regrouped below the first call's 8 rows, down to one
    monkeypatch.setitem(jp.compiling.AHEAD_WORKERS, "cpu", 1)  # the smaller sizes compiled ahead, as on an accelerator
    fresh = dataclasses.replace(dev, max_nodes=dev.max_nodes + 1)  # programs not compiled yet
    ahead = astar_batch(ur5, scene, qa, qb, config=fresh)
    monkeypatch.setitem(jp.compiling.AHEAD_WORKERS, "cpu", 0)
    plain = astar_batch(ur5, scene, qa, qb, config=fresh)
    for field in ("status", "nodes_expanded", "n_waypoints", "path"):
        np.testing.assert_array_equal(np.asarray(getattr(res, field)), np.asarray(getattr(default, field)), err_msg=field)
        np.testing.assert_array_equal(np.asarray(getattr(ahead, field)), np.asarray(getattr(plain, field)), err_msg=field)
    np.testing.assert_array_equal(np.asarray(res.status), Status.SUCCESS)
    np.testing.assert_array_equal(np.asarray(res.status), np.asarray(host.status))
    np.testing.assert_array_equal(np.asarray(res.n_waypoints), np.asarray(host.n_waypoints))
    np.testing.assert_allclose(np.asarray(res.path), np.asarray(host.path), atol=1e-6)
    # Popped-node counts: equal f ties may break differently in float32 (device) and float64 (host).
    np.testing.assert_allclose(np.asarray(res.nodes_expanded), np.asarray(host.nodes_expanded), rtol=0.2)
    for i in (0, 3):
        r = astar_batch(ur5, scene, qa[i : i + 1], qb[i : i + 1], config=dev)
        assert int(r.status[0]) == int(res.status[i]) and int(r.nodes_expanded[0]) == int(res.nodes_expanded[i])
        np.testing.assert_array_equal(np.asarray(r.path[0]), np.asarray(res.path[i]))
        _, clear = _check(ur5, scene, _dense(_valid_path(r, 0), 0.01))
        assert clear.min() > 0.0


def test_device_backend_does_not_recompile_for_a_new_scene_or_margin(ur5):
    cfg = dataclasses.replace(CFG, backend="device")
    qa, qb = HOME[None], _pan(0.3)[None]
    astar_batch(ur5, _wall(), qa, qb, config=cfg)
    before = astar._DEVICE_TRACES[0]
    res = astar_batch(ur5, _wall(theta=0.15, top=0.25), qa, qb, config=dataclasses.replace(cfg, max_path=64), margin=0.0005)
    assert astar._DEVICE_TRACES[0] == before and bool(res.success[0])


def test_auto_backend_follows_the_default_device():
    assert AStarConfig().backend == "auto"
    assert AStarConfig().resolved_backend() == ("host" if jax.default_backend() == "cpu" else "device")
    assert AStarConfig(backend="device").resolved_backend() == "device"
    assert AStarConfig(neighbours="full").resolved_backend() == "host"  # 728 neighbours a pop: the host's lookups
    with pytest.raises(ConfigError, match="backend"):
        AStarConfig(backend="gpu")


def test_input_errors(ur5):
    scene, q = jp.scene.from_primitives(), HOME[None]
    with pytest.raises(InputError, match="q_from"):
        astar_batch(ur5, scene, HOME, HOME)  # [n], not [B, n]
    with pytest.raises(InputError, match="q_target"):
        astar_batch(ur5, scene, q, np.zeros((1, 5)))
    with pytest.raises(InputError, match="same shape"):
        astar_batch(ur5, scene, q, np.stack([HOME, HOME]))
    with pytest.raises(InputError, match="finite"):
        astar_batch(ur5, scene, q, np.full((1, 6), np.nan))
    with pytest.raises(InputError, match="B >= 1"):
        astar_batch(ur5, scene, np.zeros((0, 6)), np.zeros((0, 6)))
    with pytest.raises(InputError, match="leading axis B = 1"):
        astar_batch(ur5, jp.scene.stack([scene, scene]), q, q)
    with pytest.raises(InputError, match="margin"):
        astar_batch(ur5, scene, q, q, margin=np.zeros(3))
    with pytest.raises(InputError, match="scenes"):
        astar_batch(ur5, None, q, q)
    pair = jp.scene.stack([scene, scene])
    with pytest.raises(InputError, match=r"scene_index values must lie in \[0, 2\).*got 2"):
        astar_batch(ur5, pair, q, q, scene_index=[2])
    with pytest.raises(InputError, match=r"scene_index must be \[1\] integers.*shape \(2,\)"):
        astar_batch(ur5, pair, q, q, scene_index=[0, 1])
    with pytest.raises(InputError, match="scene_index must be .* integers.*float"):
        astar_batch(ur5, pair, q, q, scene_index=[0.0])
    with pytest.raises(InputError, match="scene_index needs a batched scene"):
        astar_batch(ur5, scene, q, q, scene_index=[0])
    with pytest.raises(ConfigError, match="neighbours"):
        AStarConfig(neighbours="diag")
    with pytest.raises(ConfigError, match="step"):
        AStarConfig(step=-0.1)
    with pytest.raises(ConfigError, match="min_bucket"):
        AStarConfig(min_bucket=100)
    assert hash(AStarConfig()) == hash(AStarConfig())


def test_lattice_paths_of_a_batch_equal_one_path_at_a_time():
    """``_lattice_paths`` builds every problem's waypoints at once: each equals the path built alone
    (root to goal node as ``q0 + step · key``, the target appended unless the last node is on it,
    collinear moves merged only where the path would exceed ``max_path``)."""
    rng = np.random.default_rng(5)
    cfg = dataclasses.replace(CFG, max_path=9)
    n, L = 6, 14

    def one(k, q0, target):  # the oracle: a path alone, written out plainly
        if len(k) + 1 > cfg.max_path and len(k) > 2:
            k = np.array([k[i] for i in range(len(k))
                          if i in (0, len(k) - 1) or np.any(k[i + 1] - k[i] != k[i] - k[i - 1])])
        p = [q0 + cfg.step * r for r in k]
        if np.any(p[-1] != target):
            p.append(target)
        return np.array(p)

    keys, length, q0, target = [], [], [], []
    for c in (1, 2, 3, 5, 8, 9, 12, 14, 14, 10):
        moves = rng.integers(-1, 2, size=(c - 1, n)) if c > 1 else np.zeros((0, n), np.int64)
        moves[: (c - 1) // 2] = moves[0] if c > 1 else moves[:0]  # a straight run first: merged moves
        k = np.concatenate([np.zeros((1, n), np.int64), np.cumsum(moves, axis=0)])
        q = rng.uniform(-1, 1, n)
        t = q + cfg.step * k[-1] if c % 3 == 0 else rng.uniform(-1, 1, n)  # some end on their target
        keys.append(np.concatenate([k, rng.integers(-9, 9, size=(L - c, n))]))  # padding rows: ignored
        length.append(c), q0.append(q), target.append(t)
    keys, length, q0, target = np.array(keys), np.array(length), np.array(q0), np.array(target)
    got, count = astar._lattice_paths(keys, length, q0, target, cfg)
    assert got.shape == (len(keys), L + 1, n)
    for b in range(len(keys)):
        want = one(keys[b, : length[b]], q0[b], target[b])
        assert count[b] == len(want)
        np.testing.assert_array_equal(got[b, : len(want)], want)
        np.testing.assert_array_equal(got[b, len(want) :], np.broadcast_to(want[-1], (L + 1 - len(want), n)))
    fits = count <= cfg.max_path
    assert fits.any() and not fits.all()  # some fit only after merging, some not at all
    assert np.any(fits & (length + 1 > cfg.max_path))
