"""Multi-device batches: sharded over 4 (forced host) CPU devices = the 1-device run, really split 4 ways."""

import json
import os
import subprocess
import sys

import pytest

import jaxplan as jp
from jaxplan import sharding

# Runs in a fresh process: XLA reads the forced device count when its CPU backend starts.
_SCRIPT = r"""
import dataclasses, json, sys
import jax, numpy as np
import jaxplan as jp
from jaxplan import batch

assert len(jax.devices()) == 4, jax.devices()
ur5 = jp.arms.ur5()
scene = jp.scenes.from_primitives(spheres=([[0.45, -0.3, 0.3], [0.2, 0.5, 0.4]], [0.1, 0.08]), ground_z=-0.5)
qs = np.array([[0.0, -1.2, 1.4, -1.8, -1.57, 0.0], [0.3, -1.5, 1.2, -1.0, -1.57, 0.2], [-0.5, -1.0, 1.0, -1.5, -1.2, 0.0]])
qg = np.array([[-1.2, -1.0, 1.2, -1.6, -1.57, 0.3], [1.4, -1.1, 1.5, -1.2, -1.0, 0.0], [1.0, -1.4, 1.6, -1.4, -1.5, 0.5]])
method = sys.argv[1]
if method == "research":  # the trap scene needs the temporary target, A* escape and IRRT stages
    meta = jp.scenes.load_meta(sys.argv[2])
    scene, qs, qg = jp.scenes.load(sys.argv[2]), np.array([meta["q_start"]] * 3), np.array([meta["q_goal"]] * 3)
    qs[1:, 0] += [0.05, -0.05]
    cfg = batch.PlannerConfig()
else:
    cfg = batch.PlannerConfig(method="apf", smooth=False, capacity=64, apf=dataclasses.replace(batch.PlannerConfig().apf, max_steps=60))
params = jp.APFParams(step=np.array([0.03, 0.04, 0.05]))  # per-problem gains travel with their rows
seen = {}
for name in ("_apf_advance_batch", "_finish_batch", "_rrt_grow_batch", "_temp_batch"):
    def spy(*a, _orig=getattr(batch, name), _name=name, **k):
        out = _orig(*a, **k)
        leaf = jax.tree.leaves(out)[0]
        seen.setdefault(_name, []).append([k.get("mesh") is not None, len(leaf.sharding.device_set),
                                           [list(s.data.shape[:1]) for s in leaf.addressable_shards]])
        return out
    setattr(batch, name, spy)
key = jax.random.PRNGKey(0)
one = jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg, params=params, devices=1)
four = jp.plan_batch(ur5, scene, qs, qg, key=key, config=cfg, params=params)  # default: every device
same = {f: bool(np.array_equal(getattr(one, f), getattr(four, f))) for f in ("path", "n_waypoints", "status", "success")}
same.update({k: bool(np.array_equal(one.stats[k], four.stats[k], equal_nan=True)) for k in one.stats if k not in ("planning_time", "batch_time")})
def rel(a, b):  # largest difference relative to the value's size (paths in rad, times in s)
    return float(np.nanmax(np.abs(a - b) / np.maximum(1.0, np.abs(a)), initial=0.0))
diff = {"path": rel(one.path, four.path)}
diff.update({k: rel(one.stats[k], four.stats[k]) for k in one.stats
             if one.stats[k].dtype.kind == "f" and k not in ("planning_time", "batch_time")})
out = {"same": same, "diff": diff, "seen": json.loads(json.dumps(seen)), "status": one.status.tolist(), "stage": one.stats["stage"].tolist()}
if len(sys.argv) > 3:  # a sweep over a batched scene (one scene per problem), rows split over 2 devices
    scenes = jp.scenes.stack([scene, scene, jp.scenes.from_primitives(spheres=([[0.3, 0.3, 0.5]], [0.1]), ground_z=-0.5)])
    grid = {"k_r": [0.001, 0.004], "d0": [0.08, 0.12]}
    a = jp.sweep(ur5, scenes, qs, qg, grid, key=key, config=cfg, chunk=6, devices=1)
    b = jp.sweep(ur5, scenes, qs, qg, grid, key=key, config=cfg, chunk=6, devices=jax.devices()[:2])
    strip = lambda rows: [{k: v for k, v in r.items() if k not in ("planning_time", "batch_time")} for r in rows]
    out["sweep_same"] = strip(a.rows) == strip(b.rows)
    out["sweep_rows"] = len(a.rows)
print("RESULT " + json.dumps(out))
"""


def _run(method: str, with_sweep: bool = False) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4 --xla_cpu_experimental_ynn_fusion_type="
    trap = os.path.join(os.path.dirname(__file__), "..", "scenes", "u_trap.json")
    r = subprocess.run([sys.executable, "-c", _SCRIPT, method, trap, *(["sweep"] if with_sweep else [])], capture_output=True, text=True, timeout=1200, env=env, check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    line = next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def _check_split(seen: dict, name: str, rows_per_device: int | None = None):
    calls = seen[name]
    half = len(calls) // 2  # the same calls for devices=1, then for all devices
    assert len(calls) == 2 * half and half >= 1, calls
    for sharded, n_dev, shards in calls[:half]:
        assert not sharded and n_dev == 1 and len(shards) == 1
    for sharded, n_dev, shards in calls[half:]:
        assert sharded and n_dev == 4 and len(shards) == 4  # the output lives on all 4 devices
        assert len({s[0] for s in shards}) == 1  # in equal slices of the (padded) batch
        if rows_per_device is not None:
            assert shards[0] == [rows_per_device], shards


def test_sharded_plan_batch_equals_one_device():
    out = _run("apf")
    assert all(out["same"].values()), out["same"]
    for name in ("_apf_advance_batch", "_finish_batch"):
        _check_split(out["seen"], name, rows_per_device=1)  # 3 problems padded to 4 rows: one per device


@pytest.mark.slow
def test_sharded_sweep_over_batched_scenes_equals_one_device():
    out = _run("apf", with_sweep=True)
    assert all(out["same"].values()), out["same"]
    assert out["sweep_same"] and out["sweep_rows"] == 12


@pytest.mark.slow
def test_sharded_research_pipeline_equals_one_device():
    """Trap problems: temporary targets, A* escapes and IRRT run sharded too; results unchanged."""
    out = _run("research")
    # Every discrete outcome is identical; float32 paths agree to 1e-5 rad (the vmap == loop tolerance
    # of test_planner) and the other float stats to 1e-5 of their size (an execution time of several
    # seconds to ~1e-5 s): smoothing and IRRT on a 1-row slice per device and on the 4-row batch may
    # round differently in XLA's batched kernels.
    discrete = ("n_waypoints", "status", "success", "apf_steps", "escapes", "astar_nodes", "rrt_iterations", "stage", "smoothed")
    assert all(out["same"][k] for k in discrete), out["same"]
    assert all(v <= 1e-5 for v in out["diff"].values()), out["diff"]
    assert set(out["stage"]) - {0}, out["stage"]  # something needed an escape or IRRT
    for name in ("_apf_advance_batch", "_finish_batch"):
        _check_split(out["seen"], name)


def test_batch_mesh_choices():
    assert sharding.batch_mesh(1) is None  # one device: no mesh, plain vmap
    assert sharding.padded_size(5, None) == 5
    with pytest.raises(jp.InputError, match="devices must be between 1 and"):
        sharding.batch_mesh(10_000)
    with pytest.raises(jp.InputError, match="non-empty sequence"):
        sharding.batch_mesh([])
    with pytest.raises(jp.InputError, match="between 1 and"):
        sharding.batch_mesh(0)
