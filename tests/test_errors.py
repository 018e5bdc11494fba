"""Bad input gives a clear error: every case of tests/data/bad_inputs/manifest.json through the Python API and the CLI.

Each case names the :class:`jaxplan.errors.JaxplanError` subclass it must raise and a regex the
message must contain (the bad value and what is allowed). Scene files also go through
``jaxplan plan --scene FILE``, CLI cases through :func:`jaxplan.cli.main`: exit code ≠ 0, one
message line on stderr, no traceback. One goes through ``python -m jaxplan.cli`` in a subprocess.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import cli, errors, memory
from jaxplan.records import RowLog

HERE = os.path.join(os.path.dirname(__file__), "data", "bad_inputs")
with open(os.path.join(HERE, "manifest.json")) as _f:
    CASES = json.load(_f)["cases"]
READY = ",".join(map(str, jp.problems.READY))


def _ids(kind):
    return [c for c in CASES if c["kind"] == kind or (kind == "cli_scene" and c.get("cli"))]


def _check(exc: BaseException, case: dict) -> None:
    want = getattr(errors, case["error"])
    assert isinstance(exc, want), f"{case['id']}: expected {case['error']}, got {type(exc).__name__}: {exc}"
    assert re.search(case["match"], str(exc)), f"{case['id']}: message {str(exc)!r} lacks /{case['match']}/"


def _raises(case: dict, fn) -> None:
    with pytest.raises(errors.JaxplanError) as e:
        fn()
    _check(e.value, case)


# ---------------------------------------------------------------------------------------------
# API specs: a tiny interpreter of the manifest's "api" cases.


def _scene(spec, arm):
    if "orchard" in spec:
        return jp.scenes.orchard(**spec["orchard"])
    kw = {k: tuple(v) if k != "ground_z" else v for k, v in spec.items()}  # JSON lists -> the (centers, radii, ...) tuples
    if "spheres" in kw and isinstance(kw["spheres"][0], dict):  # a sphere on the tool of a configuration
        q = np.asarray(kw["spheres"][0]["tool_of"])
        kw["spheres"] = (np.asarray(jp.tool_pose(arm, q))[:3, 3][None], kw["spheres"][1])
    return jp.scenes.from_primitives(**kw)


def _array(v):
    if isinstance(v, dict) and "tile" in v:
        return np.tile(np.asarray(v["tile"], float), (v["n"], 1))
    if isinstance(v, dict) and "complex" in v:
        return np.asarray(v["complex"], float) + 1j
    return v


def _run_api(case: dict, tmp_path) -> None:
    a = dict(case["args"])
    arm = a.pop("arm_raw") if "arm_raw" in a else jp.arms.ur5()
    if "scene_raw" in a:
        a["scene"] = a.pop("scene_raw")
    elif "scene" in a:
        a["scene"] = _scene(a["scene"], arm)
    if "key_raw" in a:
        a["key"] = a.pop("key_raw")
    elif "key" in a:
        a["key"] = None if a["key"] is None else jax.random.PRNGKey(a["key"])
    a = {k: _array(v) for k, v in a.items()}
    call = case["call"]
    if call in ("plan_batch", "plan"):
        cfg = a.pop("config", None)
        if cfg is not None:
            a["config"] = jp.PlannerConfig(**cfg)
        qs, qg = (a.pop("q_starts"), a.pop("q_goals")) if call == "plan_batch" else (a.pop("q_start"), a.pop("q_goal"))
        getattr(jp, call)(arm, a.pop("scene"), qs, qg, **a)
    elif call == "PlannerConfig":
        jp.PlannerConfig(**a)
    elif call == "APFConfig":
        jp.apf.APFConfig(**a)
    elif call == "RRTConfig":
        jp.rrt.RRTConfig(**a)
    elif call == "from_primitives":
        jp.scenes.from_primitives(**a)
    elif call == "orchard":
        jp.scenes.orchard(**a)
    elif call == "orchard_problems":
        jp.problems.orchard_problems(arm, a["scene"], a["n"], key=a["key"])
    elif call == "stack":
        jp.scenes.stack(a["scenes"])
    elif call == "fk":
        jp.fk(arm, np.asarray(a["q"]))
    elif call == "clearance":
        jp.clearance(arm, a["scene"], np.asarray(a["q"]))
    elif call == "potential":
        jp.potential(arm, a["scene"], np.asarray(a["q"]), np.asarray(a["q_goal"]), a["params_raw"] if "params_raw" in a else jp.APFParams())
    elif call == "APFParams":
        jp.APFParams(**a)
    elif call == "is_free":
        jp.is_free(arm, a["scene"], np.asarray(a["q"]), margin=a["margin"])
    elif call == "ik":
        jp.ik(arm, a["scene"], np.asarray(a["fruit_xyz"]), key=a["key"])
    elif call == "validate":
        jp.validate(arm, a["scene"], np.asarray(a["path"]), q_start=a["q_start"], q_goal=a["q_goal"], backend=a["backend"])
    elif call == "from_dh":
        jp.from_dh(a["table"], convention=a["convention"])
    elif call == "RowLog":
        p = tmp_path / "rows.jsonl"
        if "header_meta" in a:
            RowLog(p, a["header_meta"])
        else:
            p.write_text(a["text"])
        RowLog(p, a["meta"])
    else:
        raise AssertionError(f"unknown call {call!r} in the manifest")


def test_corpus_size_and_classes():
    assert len(CASES) >= 30
    assert len({c["id"] for c in CASES}) == len(CASES)
    for c in CASES:
        assert c["error"] == "usage" or issubclass(getattr(errors, c["error"]), errors.JaxplanError), c["id"]
        for f in [c.get("file")] + list(c.get("files", {}).values()):
            assert f is None or os.path.isfile(os.path.join(HERE, f)), f
    kinds = {c["kind"] for c in CASES}
    assert kinds == {"scene", "urdf", "mbm", "api", "cli"}


@pytest.mark.parametrize("case", _ids("scene"), ids=lambda c: c["id"])
def test_bad_scene_file(case):
    _raises(case, lambda: jp.scenes.load(os.path.join(HERE, case["file"])))


@pytest.mark.parametrize("case", _ids("urdf"), ids=lambda c: c["id"])
def test_bad_urdf(case):
    _raises(case, lambda: jp.arms.from_urdf(os.path.join(HERE, case["file"])))


def test_ok_helpers_are_valid():
    """The valid files the bad cases are derived from do load (so each case fails for its own reason)."""
    jp.scenes.load(os.path.join(HERE, "ok_scene.json"))
    assert jp.arms.from_urdf(os.path.join(HERE, "ok_arm.urdf")).n_joints == 2
    scene, qs, qg = jp.scenes.load_mbm(os.path.join(HERE, "ok_mbm_scene.yaml"), os.path.join(HERE, "ok_mbm_request.yaml"))
    assert scene.count("box") == 1 and qs.shape == qg.shape == (6,)


@pytest.mark.parametrize("case", _ids("mbm"), ids=lambda c: c["id"])
def test_bad_mbm(case):
    f = {k: os.path.join(HERE, v) for k, v in case["files"].items()}
    _raises(case, lambda: jp.scenes.load_mbm(f["scene"], f["request"]))


@pytest.mark.parametrize("case", _ids("api"), ids=lambda c: c["id"])
def test_bad_api_call(case, tmp_path):
    _raises(case, lambda: _run_api(case, tmp_path))


# ---------------------------------------------------------------------------------------------
# CLI: exit code != 0, one line on stderr, no traceback.


def _argv(case: dict, tmp_path) -> list[str]:
    """The case's argv, with --no-cache so the test process keeps JAX's default (no persistent compilation cache)."""
    if case["kind"] == "scene":
        return ["plan", "--scene", os.path.join(HERE, case["file"]), "--start", READY, "--goal", READY, "--out", str(tmp_path / "p.json"), "--no-cache"]
    argv = [a.replace("{dir}", HERE).replace("{tmp}", str(tmp_path)) for a in case["argv"]]
    return argv if "invalid choice" in case["match"] else argv + ["--no-cache"]  # an unknown command takes no flags


def _check_cli(case: dict, rc: int, err: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, err
    if case["error"] == "usage":  # argparse: usage line(s) and one error line, exit 2
        assert rc == 2 and lines[-1].startswith("jaxplan") and re.search(case["match"], lines[-1]), err
        return
    assert rc == 1, (rc, err)
    assert len(lines) == 1, f"{case['id']}: expected one message line, got {lines}"
    assert lines[0].startswith("jaxplan ") and ": error: " in lines[0], lines[0]
    assert re.search(case["match"], lines[0]), f"{case['id']}: {lines[0]!r} lacks /{case['match']}/"


@pytest.mark.parametrize("case", _ids("cli") + _ids("cli_scene"), ids=lambda c: "cli-" + c["id"])
def test_bad_cli_call(case, tmp_path, capsys):
    try:
        rc = cli.main(_argv(case, tmp_path))
    except SystemExit as e:  # argparse
        rc = e.code
    _check_cli(case, int(rc), capsys.readouterr().err)


@pytest.mark.parametrize("cid", ["mjcf_malformed"])
def test_bad_cli_call_subprocess(cid, tmp_path):
    """The real entry point ``python -m jaxplan.cli``: the same exit code and single line."""
    case = next(c for c in CASES if c["id"] == cid)
    p = subprocess.run([sys.executable, "-m", "jaxplan.cli", *_argv(case, tmp_path)], capture_output=True, text=True, timeout=300, check=False)
    _check_cli(case, p.returncode, p.stderr)


def test_unwritable_output_is_one_line(tmp_path, capsys):
    """An OSError (here: --out inside a file) is reported in one line, not a traceback."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = cli.main(["demo", "--n", "1", "--out", str(blocker / "sub"), "--no-cache"])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_memory_check_says_what_fits():
    """The estimate grows with B and the error names how many problems fit, which then passes."""
    arm = jp.problems.orchard_arm()
    scene = jp.scenes.orchard(seed=0)
    cfg = jp.PlannerConfig()
    small, big = (memory.estimate(arm, scene, b, cfg) for b in (64, 512))
    assert big.stages["finish"] == 8 * small.stages["finish"]
    with pytest.raises(jp.BatchTooLargeError) as e:
        memory.check_batch(arm, scene, 512, cfg, available=4 * 2**30)
    fits = int(re.search(r"at most (\d+) problems fit", str(e.value)).group(1))
    assert fits >= 1
    memory.check_batch(arm, scene, fits, cfg, available=4 * 2**30)
    with pytest.raises(jp.BatchTooLargeError):
        memory.check_batch(arm, scene, 2 * fits, cfg, available=4 * 2**30)
    assert memory.max_batch(arm, scene, cfg, available=4 * 2**30) == fits  # the same number, for splitting a run
    assert memory.max_batch(arm, scene, cfg, available=2**20) == 0


def test_memory_estimate_bounds_the_compiled_finish_stage():
    """The finish stage (dense re-checks, smoothing) as plan_batch compiles it: XLA's own count of its
    temporary memory stays under the estimate, and grows with the batch no faster than it."""

    from jaxplan import batch

    arm = jp.arms.ur5()
    scene = jp.scene.from_primitives(spheres=(np.array([[0.4, 0.0, 0.3], [0.0, 0.5, 0.4], [0.3, 0.3, 0.6]]), np.array([0.05, 0.08, 0.1])))
    cfg = jp.PlannerConfig()
    W = cfg.capacity
    temp = {}
    for P in (8, 32):
        path = jnp.zeros((P, W, arm.n_joints), jnp.float32)
        lowered = batch._finish_batch.lower(arm, scene, path, jnp.full((P,), 2, jnp.int32), jax.random.split(jax.random.PRNGKey(0), P),
                                            jnp.float32(cfg.resolution), jnp.zeros((P,), jnp.float32), scene_axis=None, n_out=W, do_smooth=True)
        temp[P] = lowered.compile().memory_analysis().temp_size_in_bytes
        est = memory.estimate(arm, scene, P, cfg).stages["finish"]
        assert 0 < temp[P] <= est, (P, temp[P], est)
    assert temp[32] - temp[8] <= (memory.estimate(arm, scene, 32, cfg).stages["finish"] - memory.estimate(arm, scene, 8, cfg).stages["finish"])


def test_memory_estimate_counts_the_device_astar_per_problem():
    """The host A* stage is B-independent (a chunk of rows); the device A* stage holds every problem's
    round and Open/Closed table at once, so it grows with B and max_batch counts it."""
    import dataclasses

    arm = jp.arms.ur5()
    scene = jp.scene.from_primitives(spheres=([[0.4, 0.0, 0.3]], [0.05]))
    host = jp.PlannerConfig(astar=dataclasses.replace(jp.PlannerConfig().astar, backend="host"))
    dev = jp.PlannerConfig(astar=dataclasses.replace(jp.PlannerConfig().astar, backend="device"))
    h64, h512 = (memory.estimate(arm, scene, b, host).stages["astar"] for b in (64, 512))
    d64, d512 = (memory.estimate(arm, scene, b, dev).stages["astar"] for b in (64, 512))
    assert h64 == h512 and d512 == 8 * d64
    rows, slots, lookup = jp.astar.device_rows(dev.astar, 6)
    es = dev.astar.edge_samples  # the planner's escape checks 1 interior point an edge
    assert es == 1 and rows == 4 * 12 * (1 + es) + 4 * 12 and slots == 1 + 200 * 12  # E·O·(1 + edge samples) + E·(goal samples − 1)
    assert lookup == 4 * 12 * slots
    big = dataclasses.replace(dev, astar=dataclasses.replace(dev.astar, max_nodes=3000))  # the A* stage dominates
    assert memory.estimate(arm, scene, 64, big).stage == "astar"
    fits = memory.max_batch(arm, scene, big, available=2**30)
    assert fits >= 1
    memory.check_batch(arm, scene, fits, big, available=2**30)
    with pytest.raises(jp.BatchTooLargeError, match="astar"):
        memory.check_batch(arm, scene, 2 * fits, big, available=2**30)
    # The device search's call as the planner compiles it, on this one-sphere scene (where the
    # collision rows are cheap and the tables and key lookup dominate): its temporaries, the tables
    # it returns and those it takes (alive beside them) fit in the estimate.
    P, knobs = 8, dataclasses.replace(dev.astar, max_path=2, min_bucket=1, chunk=1, backend="device")
    q, m = jnp.zeros((P, 6), jnp.float32), jnp.zeros(P, jnp.float32)
    t = jp.astar._device_init(arm, scene, q, q, m, jnp.ones(P, bool), cfg=knobs, scene_batched=False)
    ma = jp.astar._device_advance.lower(arm, scene, q, q, m, t, jnp.int32(16), cfg=knobs, scene_batched=False).compile().memory_analysis()
    assert 0 < ma.temp_size_in_bytes + ma.output_size_in_bytes + ma.argument_size_in_bytes <= memory.estimate(arm, scene, P, dev).stages["astar"]
