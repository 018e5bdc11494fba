"""Every experiment script runs in its --small mode and writes its JSON."""

import importlib.util
import json
import os

import pytest

EXP = os.path.join(os.path.dirname(__file__), "..", "experiments")


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXP, name + ".py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["01_collision_throughput", "02_planning"])
def test_experiment_small(name, tmp_path):
    out = _load(name).main(["--small", "--out", str(tmp_path)])
    assert out["rows"]
    with open(tmp_path / f"{name}.json") as f:
        assert json.load(f)["experiment"] == name
