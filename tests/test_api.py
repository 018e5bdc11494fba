"""The public names of DESIGN §3 exist, and every command of the CLI answers --help."""

import subprocess
import sys

import pytest

import jaxplan as jp

PUBLIC = [
    "arms.ur5", "arms.paper_arm", "arms.from_urdf", "fk", "joint_positions", "tool_pose", "from_dh", "Arm",
    "scenes.orchard", "scenes.load", "scenes.save", "scenes.to_mjcf", "scenes.from_mjcf", "scenes.load_mbm",
    "scenes.from_primitives", "scenes.stack", "scenes.measure_obstacle_ratio", "clearance", "is_free", "link_clearance",
    "APFParams", "potential", "ik", "plan", "plan_batch", "PlannerConfig", "Status", "PlanResult", "Path", "Scene",
    "sweep", "monte_carlo", "refine", "validate", "scenes.tabletop", "tuning.tune",
    "JaxplanError", "InputError", "SceneError", "RobotModelError", "ConfigError", "CollisionError", "UnreachableError",
]


@pytest.mark.parametrize("name", PUBLIC)
def test_public_name_exists(name):
    obj = jp
    for part in name.split("."):
        obj = getattr(obj, part)
    assert obj is not None


def test_errors_share_one_base():
    for e in (jp.InputError, jp.SceneError, jp.RobotModelError, jp.ConfigError, jp.CollisionError, jp.UnreachableError):
        assert issubclass(e, jp.JaxplanError)


@pytest.mark.parametrize("cmd", [[], ["demo"], ["plan"]])
def test_cli_help(cmd):
    r = subprocess.run([sys.executable, "-m", "jaxplan.cli", *cmd, "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "usage" in r.stdout


def test_cli_bad_input_is_one_line_error(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "jaxplan.cli", "plan", "--scene", str(tmp_path / "missing.json"), "--start", "0,0,0,0,0,0", "--goal", "0,0,0,0,0,0"],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 1
    assert "Traceback" not in r.stderr and "does not exist" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_demo_runs_small_and_writes_outputs(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "jaxplan.cli", "demo", "--n", "8", "--out", str(out)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "success" in r.stdout and "MuJoCo check" in r.stdout
    for name in ("results.json", "paths_3d.png"):
        assert (out / name).is_file(), name
    import json

    d = json.loads((out / "results.json").read_text())
    assert len(d["problems"]) == 8 and all("status" in p for p in d["problems"])
