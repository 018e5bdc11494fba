"""Monte-Carlo evaluation: Wilson interval, rows equal one plan_batch call, resumable, histograms."""

import dataclasses
import math

import jax
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import batch
from jaxplan.montecarlo import problem_set, report_of, wilson_interval
from jaxplan.sweep import TIMING_FIELDS

CFG = batch.PlannerConfig(method="apf", smooth=False, capacity=64, apf=dataclasses.replace(batch.PlannerConfig().apf, max_steps=60))
KW = {"key": jax.random.PRNGKey(3), "n_trees": 2, "n_targets": 4, "obstacle_ratio": 0.15, "config": CFG}
N = 4
CHUNK = 2  # two planner calls per run; every call of these tests shares one bucket


def test_wilson_interval_matches_published_values():
    # Reference values: Newcombe (1998), Table I, Wilson score method without continuity correction.
    for (k, n), (lo, hi) in {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605), (0, 20): (0.0, 0.1611),
                             (1, 29): (0.0061, 0.1718)}.items():
        a, b = wilson_interval(k, n)
        assert abs(a - lo) < 5e-4 and abs(b - hi) < 5e-4, (k, n, a, b)
    # Symmetry and limits: the interval of n - k successes mirrors that of k.
    a, b = wilson_interval(3, 10)
    c, d = wilson_interval(7, 10)
    assert math.isclose(a, 1 - d) and math.isclose(b, 1 - c)
    assert wilson_interval(0, 0) == (0.0, 1.0)


@pytest.fixture(scope="module")
def mc():
    arm = jp.problems.orchard_arm()
    return arm, jp.monte_carlo(arm, N, **KW, chunk=CHUNK)


def test_rows_equal_one_plan_batch_call_on_the_same_problems(mc):
    arm, rep = mc
    ps = problem_set(arm, N, key=KW["key"], n_trees=2, n_targets=4, obstacle_ratio=0.15)
    assert ps.scene.ground_z.shape == (2,) and ps.tree.tolist() == [0, 1, 0, 1]
    assert len(set(ps.tree_seeds.tolist())) == 2
    assert [r["id"] for r in rep.rows] == list(range(N))
    # Problems 0, 1 with plan_batch's keys fold_in(k_plan, 0), fold_in(k_plan, 1) (the resume test covers 2, 3).
    first = np.arange(CHUNK)
    res = jp.plan_batch(arm, ps.scenes(first), ps.q_start[first], ps.q_goal[first], key=ps.k_plan, config=CFG, on_invalid="status")
    rows = rep.rows[:CHUNK]
    assert [r["status"] for r in rows] == [jp.Status(int(s)).name for s in res.status]
    assert [r["apf_steps"] for r in rows] == res.stats["apf_steps"].tolist()
    assert [r["n_waypoints"] for r in rows] == res.n_waypoints.tolist()
    np.testing.assert_array_equal([r["q_start"] for r in rep.rows], ps.q_start)
    np.testing.assert_array_equal([r["tree"] for r in rep.rows], ps.tree)
    assert rep.successes == sum(r["success"] for r in rep.rows) and rep.n == N
    lo, hi = rep.ci95
    assert (lo, hi) == wilson_interval(rep.successes, N) and lo <= rep.success_rate <= hi
    assert sum(rep.status_counts.values()) == N and sum(rep.stage_counts.values()) == N


def test_report_statistics_and_histograms(tmp_path):
    rows = [{"id": i, "success": i % 4 != 0, "status": "SUCCESS" if i % 4 else "LOCAL_MINIMUM", "stage": 0 if i % 4 else -1,
             "joint_path_length": float(i) if i % 4 else None, "ee_path_length": 0.1 * i if i % 4 else None,
             "execution_time": 2.0 if i % 4 else None, "planning_time": 0.5, "astar_nodes": i} for i in range(100)]
    rep = report_of(rows, {"seeds": [1], "obstacle_ratios": [0.25]})
    ok = np.array([i for i in range(100) if i % 4])
    assert rep.successes == 75 and rep.success_rate == 0.75
    d = rep.distributions["joint_path_length"]
    assert d["n"] == 75 and d["median"] == np.median(ok) and d["p5"] == np.percentile(ok, 5) and d["p95"] == np.percentile(ok, 95)
    assert rep.distributions["astar_nodes"]["n"] == 100  # A* nodes: over every problem
    assert rep.stage_counts == {"apf": 75, "apf+astar": 0, "irrt": 0, "rrt-connect": 0, "failed": 25}
    f = rep.histograms(str(tmp_path / "h.png"))
    with open(f, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert "rows" not in rep.to_dict() and rep.to_dict()["ci95"] == list(rep.ci95)


@pytest.mark.slow  # the resume logic is jaxplan.sweep.run_rows, tested fast in test_sweep.py
def test_monte_carlo_resumes_from_its_row_log(mc, tmp_path):
    arm, rep = mc
    out = tmp_path / "mc.jsonl"

    def stop(stage, done, total):
        if done >= 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        jp.monte_carlo(arm, N, **KW, chunk=CHUNK, out=out, progress=stop)
    assert len(out.read_text().splitlines()) == 1 + CHUNK
    again = jp.monte_carlo(arm, N, **KW, chunk=CHUNK, out=out)
    strip = lambda rows: [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]
    assert strip(again.rows) == strip(rep.rows)
    with pytest.raises(jp.ConfigError, match="obstacle_ratio"):
        jp.monte_carlo(arm, N, **{**KW, "obstacle_ratio": 0.2}, chunk=CHUNK, out=out)


def test_bad_monte_carlo_input_raises():
    arm = jp.problems.orchard_arm()
    with pytest.raises(jp.InputError, match=r"n must be an int >= 1"):
        jp.monte_carlo(arm, 0, key=jax.random.PRNGKey(0))
    with pytest.raises(jp.InputError, match="must not exceed n"):
        jp.monte_carlo(arm, 2, key=jax.random.PRNGKey(0), n_trees=3)
    with pytest.raises(jp.InputError, match="key is required"):
        jp.monte_carlo(arm, 2, key=None, n_trees=1)
