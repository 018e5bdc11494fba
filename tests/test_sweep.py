"""Sweeps: rows equal separate plan_batch calls, gains never retrace, kill-and-resume loses nothing."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import batch
from jaxplan.sweep import TIMING_FIELDS, heatmap_grid, heatmaps, settings_of, summarize

# A cheap pipeline (APF alone, no smoothing, short budget) keeps compile and run time small; the
# sweep machinery is the same for every method.
CFG = batch.PlannerConfig(method="apf", smooth=False, capacity=64, apf=dataclasses.replace(batch.PlannerConfig().apf, max_steps=60))
GRID = {"k_r": [0.001, 0.004], "d0": [0.08, 0.12], "step": [0.03, 0.04, 0.05]}  # 12 settings x 3 problems = 36 rows
GRID_3X3X3 = {"k_r": [0.001, 0.002, 0.004], "d0": [0.08, 0.10, 0.12], "step": [0.03, 0.04, 0.05]}
KEY = jax.random.PRNGKey(7)
CHUNK = 4  # rows per planner call: 9 chunks that mix settings, padded to the bucket of a 3-problem plan_batch


def _problems():
    scene = jp.scenes.from_primitives(spheres=([[0.45, -0.3, 0.3], [0.2, 0.5, 0.4]], [0.1, 0.08]), ground_z=-0.5)
    qs = np.array([[0.0, -1.2, 1.4, -1.8, -1.57, 0.0], [0.3, -1.5, 1.2, -1.0, -1.57, 0.2], [-0.5, -1.0, 1.0, -1.5, -1.2, 0.0]])
    qg = np.array([[-1.2, -1.0, 1.2, -1.6, -1.57, 0.3], [1.4, -1.1, 1.5, -1.2, -1.0, 0.0], [1.0, -1.4, 1.6, -1.4, -1.5, 0.5]])
    return scene, qs, qg


def _outcome(rows):
    """Rows without the wall-clock fields (they differ between two runs of the same sweep)."""
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]


@pytest.fixture(scope="module")
def swept(ur5):
    scene, qs, qg = _problems()
    before = batch._apf_advance_batch._cache_size()
    calls = []
    orig = batch._apf_init_batch

    def spy(*a, **k):  # count the planner-core calls of the sweep (one APF init per chunk)
        calls.append(a[2].shape[0])
        return orig(*a, **k)

    batch._apf_init_batch = spy
    try:
        res = jp.sweep(ur5, scene, qs, qg, GRID, key=KEY, config=CFG, chunk=CHUNK)
    finally:
        batch._apf_init_batch = orig
    return res, batch._apf_advance_batch._cache_size() - before, calls


def test_rows_equal_separate_plan_batch_calls(swept, ur5):
    res, _, _ = swept
    scene, qs, qg = _problems()
    assert len(res.settings) == 12 and len(res.rows) == 36
    assert [r["id"] for r in res.rows] == list(range(36))
    for s, setting in enumerate(res.settings):
        one = jp.plan_batch(ur5, scene, qs, qg, key=KEY, config=CFG, params=jp.APFParams(**setting))
        rows = [r for r in res.rows if r["setting"] == s]
        assert [r["problem"] for r in rows] == [0, 1, 2]
        assert [r["status"] for r in rows] == [jp.Status(int(v)).name for v in one.status], setting
        assert [r["n_waypoints"] for r in rows] == one.n_waypoints.tolist()
        assert [r["apf_steps"] for r in rows] == one.stats["apf_steps"].tolist()
        np.testing.assert_array_equal([np.nan if r["joint_path_length"] is None else r["joint_path_length"] for r in rows], one.stats["joint_path_length"])
    # The gains reach the planner: a bigger step takes fewer APF steps on the same problems.
    steps = {v: np.mean([r["apf_steps"] for r in res.rows if r["step"] == v]) for v in GRID["step"]}
    assert steps[0.03] > steps[0.05], steps


def test_gains_are_traced_so_the_core_compiles_once_per_bucket(swept, ur5):
    _, new_entries, calls = swept
    assert calls == [CHUNK] * 9  # 36 rows in 9 chunks, one planner-core call each
    assert new_entries <= 1  # one compile (none if an earlier test compiled this bucket)
    scene, qs, qg = _problems()
    n = batch._apf_advance_batch._cache_size()
    other = {"k_r": [0.0005, 0.01], "d0": [0.05, 0.15], "step": [0.02, 0.035, 0.06]}
    jp.sweep(ur5, scene, qs, qg, other, key=KEY, config=CFG, chunk=CHUNK)
    assert batch._apf_advance_batch._cache_size() == n


def test_interrupted_sweep_resumes_without_loss_or_duplicates(swept, ur5, tmp_path):
    res, _, _ = swept
    scene, qs, qg = _problems()
    out = tmp_path / "sweep.jsonl"
    seen = []

    def stop_after_first_chunk(stage, done, total):
        seen.append(done)
        if done >= CHUNK:
            raise KeyboardInterrupt  # as if killed right after the first chunk reached the disk

    with pytest.raises(KeyboardInterrupt):
        jp.sweep(ur5, scene, qs, qg, GRID, key=KEY, config=CFG, chunk=CHUNK, out=out, progress=stop_after_first_chunk)
    assert len(out.read_text().splitlines()) == 1 + CHUNK
    progress = []
    again = jp.sweep(ur5, scene, qs, qg, GRID, key=KEY, config=CFG, chunk=CHUNK, out=out, progress=lambda *a: progress.append(a))
    assert progress[0] == ("sweep", CHUNK, 36) and progress[-1] == ("sweep", 36, 36)
    assert _outcome(again.rows) == _outcome(res.rows)
    ids = [json.loads(line)["id"] for line in out.read_text().splitlines()[1:]]
    assert sorted(ids) == list(range(36))
    assert again.summary == summarize(again.rows, again.settings)
    with pytest.raises(jp.ConfigError, match="settings"):
        jp.sweep(ur5, scene, qs, qg, {"k_r": [0.001]}, key=KEY, config=CFG, chunk=CHUNK, out=out)


def test_summary_and_heat_maps(swept, tmp_path):
    res, _, _ = swept
    rates = [s["success_rate"] for s in res.summary]
    assert rates == sorted(rates, reverse=True)
    best = res.best
    rows = [r for r in res.rows if r["setting"] == best["setting"]]
    assert best["success_rate"] == np.mean([r["success"] for r in rows])
    xs, ys, Z = heatmap_grid(res, "k_r", "d0", "success_rate")
    np.testing.assert_allclose(xs, GRID["k_r"])
    np.testing.assert_allclose(ys, GRID["d0"])
    cell = [r["success"] for r in res.rows if r["k_r"] == 0.004 and r["d0"] == 0.12]  # pooled over step
    assert len(cell) == 9 and Z[1, 1] == np.mean(cell)
    files = heatmaps(res, str(tmp_path), "k_r", "step")
    assert [os.path.basename(f) for f in files] == ["sweep_success_rate.png", "sweep_path_length.png", "sweep_execution_time.png"]
    for f in files:
        with open(f, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_random_settings_are_seeded_and_in_range():
    grid = {"k_r": [0.001, 0.01], "d0": [0.05, 0.2]}
    a = settings_of(grid, mode="random", n_samples=50, key=jax.random.PRNGKey(1))
    b = settings_of(grid, mode="random", n_samples=50, key=jax.random.PRNGKey(1))
    c = settings_of(grid, mode="random", n_samples=50, key=jax.random.PRNGKey(2))
    assert a == b and a != c and len(a) == 50
    kr = np.array([s["k_r"] for s in a])
    assert kr.min() >= 0.001 and kr.max() <= 0.01 and kr.std() > 0.001
    assert settings_of({"k_a": [1, 2], "m": [1.5]}) == [{"k_a": 1.0, "m": 1.5}, {"k_a": 2.0, "m": 1.5}]


def test_bad_sweep_input_raises(ur5):
    scene, qs, qg = _problems()
    for grid, match in (({"k_x": [1.0]}, "not an APFParams field"), ({"k_r": []}, "at least one finite"), ({}, "non-empty"),
                        ({"k_r": [0.001, float("nan")]}, "at least one finite"), ({"d0": [0.1, -0.1]}, "params.d0 must be > 0")):
        with pytest.raises(jp.InputError, match=match):
            jp.sweep(ur5, scene, qs, qg, grid, key=KEY, config=CFG)
    with pytest.raises(jp.InputError, match="n_samples"):
        jp.sweep(ur5, scene, qs, qg, {"k_r": [0.001, 0.01]}, key=KEY, mode="random")
    with pytest.raises(jp.InputError, match="chunk"):
        jp.sweep(ur5, scene, qs, qg, {"k_r": [0.001]}, key=KEY, chunk=0)
    with pytest.raises(jp.InputError, match="must be a scalar in a sweep"):
        jp.sweep(ur5, scene, qs, qg, {"k_r": [0.001]}, key=KEY, params=jp.APFParams(d0=np.full(3, 0.1)))
    with pytest.raises(jp.InputError, match="key is required"):
        jp.sweep(ur5, scene, qs, qg, {"k_r": [0.001]}, key=None)


@pytest.mark.slow
def test_3x3x3_gains_over_64_problems_trace_the_core_once(ur5):
    """The issue's check at full size: 27 settings x 64 problems in one chunk; the APF core traces once
    per bucket its rounds regroup into (never per setting): a second sweep of other gains traces only
    for a bucket size the first never reached (its stuck problems regroup differently)."""
    scene, qs, qg = _problems()
    rng = np.random.default_rng(0)
    qs64 = np.tile(qs, (22, 1))[:64] + rng.uniform(-0.02, 0.02, (64, 6))
    qg64 = np.tile(qg, (22, 1))[:64] + rng.uniform(-0.02, 0.02, (64, 6))
    traces, sizes = [], []
    orig_core, orig_batch = batch.apf_advance, batch._apf_advance_batch

    def counting(*a, **k):
        traces.append(1)  # runs once per trace of _apf_advance_batch, never per call
        return orig_core(*a, **k)

    def recording(arm, scene, state, qg, *a, **k):
        sizes.append(qg.shape[0])  # the bucket of this call
        return orig_batch(arm, scene, state, qg, *a, **k)

    orig_batch.clear_cache()
    batch.apf_advance, batch._apf_advance_batch = counting, recording
    try:
        res = jp.sweep(ur5, scene, qs64, qg64, GRID_3X3X3, key=KEY, config=CFG)
        first, first_sizes = len(traces), set(sizes)
        jp.sweep(ur5, scene, qs64, qg64, {k: [v * 1.1 for v in vals] for k, vals in GRID_3X3X3.items()}, key=KEY, config=CFG)
    finally:
        batch.apf_advance, batch._apf_advance_batch = orig_core, orig_batch
    assert len(res.rows) == 27 * 64
    assert first == len(first_sizes) and len(traces) == len(set(sizes))  # one trace per bucket size, none per setting
    assert len(traces) - first == len(set(sizes) - first_sizes)
    assert all(batch.bucket(n) == n for n in sizes)  # every call runs at a bucket size


def _cli(out, cache, *extra):
    return [sys.executable, "-m", "jaxplan.cli", "sweep", "--n", "6", "--targets", "4", "--grid", "k_r=0.001,0.004", "--grid", "d0=0.08,0.12",
            "--method", "apf", "--max-steps", "60", "--chunk", "6", "--out", str(out), "--cache-dir", str(cache), *extra]


@pytest.mark.slow
def test_cli_sweep_killed_with_sigkill_resumes(tmp_path):
    """`jaxplan sweep` SIGKILLed after its first chunk is on disk; the rerun completes it exactly."""
    cache = tmp_path / "xla"
    killed, full = tmp_path / "killed", tmp_path / "full"
    log = killed / "sweep.jsonl"
    proc = subprocess.Popen(_cli(killed, cache), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    try:
        while time.time() - t0 < 600:
            if log.exists() and len(log.read_text().splitlines()) > 1:
                break
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    n_first = len(log.read_text().splitlines()) - 1
    assert 0 < n_first < 24, n_first  # killed part-way
    for out in (killed, full):
        r = subprocess.run(_cli(out, cache), capture_output=True, text=True, timeout=900, check=False)
        assert r.returncode == 0, r.stderr[-2000:]
    a = [json.loads(x) for x in log.read_text().splitlines()]
    b = [json.loads(x) for x in (full / "sweep.jsonl").read_text().splitlines()]
    assert a[0] == b[0]  # same header
    assert _outcome(sorted(a[1:], key=lambda r: r["id"])) == _outcome(sorted(b[1:], key=lambda r: r["id"]))
    assert sorted(r["id"] for r in a[1:]) == list(range(24))
    assert (full / "sweep_success_rate.png").is_file() and (full / "summary.json").is_file()


@pytest.mark.parametrize("n_samples, needle", [
    ("a", "n_samples must be an int >= 1, got 'a'"),  # was a ValueError from int()
    (2.7, "n_samples must be an int >= 1, got 2.7"),  # was silently 2
    (True, "n_samples must be an int >= 1, got True"),  # was silently 1
    (0, "n_samples must be an int >= 1, got 0"),
    (None, "mode='random' needs n_samples, an int >= 1"),
])
def test_bad_n_samples_raises_before_planning(ur5, n_samples, needle):
    scene, qs, qg = _problems()
    with pytest.raises(jp.InputError, match=needle):
        jp.sweep(ur5, scene, qs, qg, {"k_r": [1e-3, 2e-3]}, key=KEY, mode="random", n_samples=n_samples, config=CFG)
    with pytest.raises(jp.InputError, match=needle):
        settings_of({"k_r": [1e-3, 2e-3]}, mode="random", n_samples=n_samples, key=KEY)


def test_bad_sweep_key_raises(ur5):
    scene, qs, qg = _problems()
    with pytest.raises(jp.InputError, match="key must be a jax.random.PRNGKey.*got str"):
        jp.sweep(ur5, scene, qs, qg, {"k_r": [1e-3, 2e-3]}, key="k", mode="random", n_samples=2, config=CFG)
