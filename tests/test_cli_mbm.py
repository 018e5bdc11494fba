"""``jaxplan mbm PATH``: problem selection, the per-family table and JSON, one-line errors."""

import json

import numpy as np
import pytest
from conftest import mbm_path

import jaxplan as jp
from jaxplan import benchmark
from jaxplan.cli import main


def test_round_robin_limit():
    probs = benchmark.select_problems(mbm_path("ur5_problems.tar.bz2"), limit=9)
    fams = [p[0] for p in probs]
    assert len(fams) == 9 and len(set(fams[:7])) == 7  # one of every family before any second one
    assert fams[7] == fams[0] and [p[1] for p in probs[:7]] == [1] * 7
    f, i, scene, q0, _ = next(jp.scenes.iter_mbm(mbm_path("ur5_problems.tar.bz2")))  # the loader's own parse agrees
    assert (f, i) == probs[0][:2]
    np.testing.assert_array_equal(q0, probs[0][3])
    np.testing.assert_array_equal(np.asarray(scene.box_center), np.asarray(probs[0][2].box_center))
    only = benchmark.select_problems(mbm_path("ur5_problems.tar.bz2"), limit=3, families=["cage_ur5"])
    assert [p[0] for p in only] == ["cage_ur5"] * 3


def test_bad_input_one_line(tmp_path, capsys):
    assert main(["mbm", str(tmp_path / "missing.tar.bz2"), "--no-cache"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("jaxplan mbm: error:") and "missing.tar.bz2" in err and "\n" not in err
    with pytest.raises(jp.InputError, match="limit"):
        benchmark.select_problems(str(tmp_path), limit=0)


@pytest.mark.slow
def test_mbm_limit_2(tmp_path, capsys):
    """The quick run of the command: 2 problems (two families), table printed, JSON written and consistent."""
    out = tmp_path / "mbm.json"
    assert main(["mbm", mbm_path("ur5_problems.tar.bz2"), "--limit", "2", "--batch", "2", "--out", str(out), "--no-cache"]) == 0
    text = capsys.readouterr().out
    r = json.loads(out.read_text())
    assert r["n_problems"] == 2 and len(r["families"]) == 2
    assert r["overall"]["problems"] == 2 and r["overall"]["solved"] == sum(p["success"] for p in r["problems"])
    for fam in r["families"]:
        assert fam["family"] in text and fam["valid"] <= fam["problems"] == 1
    assert all(p["time_s"] > 0 for p in r["problems"])


def test_partial_summary_counts_only_planned_problems():
    """A run cut short (``on_batch`` saves after every batch) reports the problems planned so far, no others."""
    probs = [("box", 1), ("box", 2), ("cage", 1), ("cage", 2)]
    status = np.array([0, 9, 5, 0])  # SUCCESS, RRT_FAILED, START_IN_COLLISION, (not planned yet)
    success = status == 0
    length = np.array([2.0, np.nan, np.nan, 3.0])
    per_time = np.array([0.5, 0.5, 0.5, np.nan])
    meta = dict(path="p", arm=jp.arms.ur5(), batch=3, validate="none", load_s=0.0, compile_s=1.0, batch_times=[1.5])
    done = np.array([True, True, True, False])
    r = benchmark._mbm_summary(probs, done, status, success & done, length, per_time, **meta)
    assert (r["n_planned"], r["n_problems"]) == (3, 4) and len(r["problems"]) == 3
    box, cage = r["families"]
    assert (box["problems"], box["valid"], box["solved"], box["success"]) == (2, 2, 1, 0.5)
    assert box["failures"] == {"RRT_FAILED": 1} and box["median_joint_path_length_rad"] == 2.0
    assert (cage["problems"], cage["valid"], cage["solved"], cage["success"]) == (1, 0, 0, None)
    assert cage["invalid"] == {"START_IN_COLLISION": 1}
    full = benchmark._mbm_summary(probs, np.ones(4, bool), status, success, length, per_time, **meta)
    assert full["families"][1]["solved"] == 1 and full["overall"]["solved"] == 2 and full["n_planned"] == 4
