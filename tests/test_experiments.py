"""Every experiment script (``experiments/NN_name.py``) runs in its --small mode and writes its JSON.

Scripts are discovered, so a new experiment is smoke-tested by being there (the planner-running
ones under ``-m slow``, see ``QUICK``). Each one has
``main(argv) -> dict`` with a non-empty ``"rows"`` list and writes ``<out>/NN_name.json`` with
``"experiment": "NN_name"``.
"""

import glob
import gzip
import importlib.util
import json
import os
import re

import pytest

EXP = os.path.join(os.path.dirname(__file__), "..", "experiments")
NAMES = sorted(os.path.basename(p)[:-3] for p in glob.glob(os.path.join(EXP, "[0-9][0-9]_*.py")))


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXP, name + ".py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_experiments_found():
    assert {"01_collision_throughput", "02_planning"} <= set(NAMES)
    assert all(re.fullmatch(r"\d\d_[a-z0-9_]+", n) for n in NAMES)


# Scripts whose --small run takes seconds. The others plan with the full pipeline, and compiling it
# for each script's shapes takes minutes on a 2-core CPU, so their smoke runs are marked slow
# (`pytest -m slow` runs them all).
QUICK = {"01_collision_throughput", "19_kernel_ab", "20_kernel_sass", "22_call_anatomy"}


@pytest.mark.parametrize("name", [n if n in QUICK else pytest.param(n, marks=pytest.mark.slow) for n in NAMES])
def test_experiment_small(name, tmp_path):
    out = _load(name).main(["--small", "--out", str(tmp_path)])
    assert out["rows"]
    with open(tmp_path / f"{name}.json") as f:
        assert json.load(f)["experiment"] == name


def test_fruit_families_merge_runs_of_disjoint_families(tmp_path):
    """Table 3 planned in two processes (families split) merges into one table: Table 3's row order, the
    average over all families; overlapping families or different settings are refused."""
    mod = _load("15_fruit_families")

    def run(path, fams, rate, standoff=0.03):
        rows = [{"family": f, "n_problems": 8, "n_scenes": 1, "skipped_scenes": [], "obstacle_ratio": 0.25,
                 "planners": {n: {"success_rate": rate, "n_success": int(8 * rate)} for n in mod.C.PLANNERS}} for f in fams]
        out = {"experiment": mod.NAME, "command": f"run {path}", "ratio": 0.25, "per_scene": 8, "standoff": standoff,
               "problems_requested": 8, "planners": mod.C.PLANNERS, "paper": mod.PAPER, "rows": rows, "total_s": 1.0}
        (tmp_path / path).write_text(json.dumps(out))
        return str(tmp_path / path)

    a, b = run("a.json", ["apple", "peach"], 1.0), run("b.json", ["lychee"], 0.25)
    out = mod.main(["--merge", a, b, "--out", str(tmp_path)])
    assert [r["family"] for r in out["rows"]] == ["peach", "apple", "lychee"]
    assert out["average"]["research"] == pytest.approx(0.75)
    assert json.loads((tmp_path / (mod.NAME + ".json")).read_text())["average"] == out["average"]
    with pytest.raises(SystemExit, match="share families"):
        mod.main(["--merge", a, a, "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="standoff"):
        mod.main(["--merge", a, run("c.json", ["banana"], 1.0, standoff=0.0), "--out", str(tmp_path)])


def test_planning_append_keeps_the_rows_it_does_not_remeasure(tmp_path):
    """A GPU sweep split over device calls: ``--append`` keeps the earlier run's other batch sizes and
    its latency, replaces a re-measured row, stamps what it keeps with the earlier run's code (where
    a row has none of its own), and refuses a file measured on another device."""
    mod = _load("02_planning")
    kept = {"command": "python a", "sets": {"tabletop20": {"describe": "x"}},
            "rows": [{"set": "tabletop20", "B": 256, "median_s": 7.0}, {"set": "tabletop20", "B": 1024, "median_s": 30.0}],
            "latency": [{"set": "tabletop20", "median_s": 0.3}]}
    out = mod.combined(kept, [{"set": "tabletop20", "B": 4096, "median_s": 60.0}, {"set": "tabletop20", "B": 1024, "median_s": 20.0}],
                       [], {"tabletop20": {"describe": "x"}})
    assert [(r["B"], r["median_s"]) for r in out["rows"]] == [(256, 7.0), (1024, 20.0), (4096, 60.0)]
    assert out["batches"] == [256, 1024, 4096] and out["latency"] == kept["latency"]
    assert out["command"].startswith("python a ; ")
    assert mod.combined(kept, [], [{"set": "tabletop20", "median_s": 0.2}], {})["latency"] == [{"set": "tabletop20", "median_s": 0.2}]
    earlier = {"measured_at": "2026-12-20T10:00Z", "git_commit": "abc1234", "git_dirty": False, "source_sha": "f00"}
    own = {"measured_at": "2026-12-19T09:00Z", "git_commit": "0123abc"}
    rows = [kept["rows"][0], {**kept["rows"][1], "code": own}]
    (tmp_path / "02_planning.json").write_text(json.dumps({**kept, "rows": rows, "device": "gpu:NVIDIA H200", **earlier}))
    got = mod._kept(str(tmp_path), {"device": "gpu:NVIDIA H200"})
    assert got["rows"] == [{**kept["rows"][0], "code": earlier}, {**kept["rows"][1], "code": own}]
    assert got["latency"] == [{**kept["latency"][0], "code": earlier}]
    with pytest.raises(SystemExit, match="measured on"):
        mod._kept(str(tmp_path), {"device": "cpu:cpu"})


def test_profile_trace_summary_counts_device_kernels_and_their_union(tmp_path):
    """Experiment 07 reads a ``jax.profiler`` trace: only the device's kernels count, time is summed by
    program, and the busy time is the union of overlapping kernel intervals (host events ignored)."""
    mod = _load("07_profile")
    ev = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
          {"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/host:CPU"}},
          {"ph": "X", "pid": 1, "ts": 0.0, "dur": 10.0, "name": "k1", "args": {"hlo_module": "jit_a"}},
          {"ph": "X", "pid": 1, "ts": 5.0, "dur": 10.0, "name": "k2", "args": {"hlo_module": "jit_a"}},
          {"ph": "X", "pid": 1, "ts": 30.0, "dur": 5.0, "name": "k1", "args": {"hlo_module": "jit_b"}},
          {"ph": "X", "pid": 2, "ts": 0.0, "dur": 100.0, "name": "PjitFunction(a)", "args": {}}]
    d = tmp_path / "plugins" / "profile" / "run"
    d.mkdir(parents=True)
    with gzip.open(d / "host.trace.json.gz", "wt") as f:
        json.dump({"traceEvents": ev}, f)
    s = mod.trace_summary(str(tmp_path))
    assert s["kernels"] == 3
    assert s["device_s"] == pytest.approx(25e-6) and s["busy_s"] == pytest.approx(20e-6)
    assert [p[0] for p in s["programs"]] == ["jit_a", "jit_b"] and s["programs"][0][1:] == [pytest.approx(20e-6), 2]
    assert s["top_kernels"][0] == ["k1", pytest.approx(15e-6)]
    assert mod.trace_summary(str(tmp_path / "none"))["busy_s"] is None


def test_profile_host_profile_ranks_functions_by_own_time():
    """07's ``--host-profile`` keeps the functions with the most own time of one call, with their calls."""
    mod = _load("07_profile")

    def slow():
        return sum(i * i for i in range(200_000))

    def quick():
        return 1

    def call():
        quick()
        return slow() + quick()

    top = mod.host_profile(call, 3)
    assert len(top) == 3 and all(len(r) == 4 for r in top)
    assert [r[1] for r in top] == sorted((r[1] for r in top), reverse=True)
    names = [r[0] for r in top]
    assert any("(<genexpr>)" in n for n in names) and not any("(quick)" in n for n in names)
    rows = {r[0].split("(")[-1]: r for r in mod.host_profile(call, 50)}
    assert rows["quick)"][3] == 2 and rows["slow)"][2] >= rows["slow)"][1]


def test_collision_boundary_gap_is_small_only_at_a_contact():
    """01's ``boundary_gap`` (how near a configuration is to a decision of ``is_free``, reported for the
    configurations two checks answer differently): under a micrometre for a configuration bisected
    onto a contact between a free and a colliding one, millimetres for random ones."""
    import jax
    import numpy as np

    import jaxplan as jp

    m = _load("01_collision_throughput")
    arm = jp.arms.ur5()
    scene = m.random_scene(arm, 20, seed=20)
    qs = jax.random.uniform(jax.random.PRNGKey(1), (256, arm.n_joints), minval=arm.lower, maxval=arm.upper)
    free = np.asarray(jp.is_free(arm, scene, qs, 0.01))
    assert free.any() and not free.all()
    a, b = qs[np.flatnonzero(free)[0]], qs[np.flatnonzero(~free)[0]]
    step = jax.jit(lambda a, b: jp.is_free(arm, scene, (a + b) / 2, 0.01))
    for _ in range(40):
        a, b = ((a + b) / 2, b) if bool(step(a, b)) else (a, (a + b) / 2)
    assert m.boundary_gap(arm, scene, np.stack([a, b]), 0.01) < 1e-6
    assert m.boundary_gap(arm, scene, qs[:8], 0.01) > 1e-5
