"""Every experiment script (``experiments/NN_name.py``) runs in its --small mode and writes its JSON.

Scripts are discovered, so a new experiment is smoke-tested by being there (the planner-running
ones under ``-m slow``, see ``QUICK``). Each one has
``main(argv) -> dict`` with a non-empty ``"rows"`` list and writes ``<out>/NN_name.json`` with
``"experiment": "NN_name"``.
"""

import glob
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
QUICK = {"01_collision_throughput"}


@pytest.mark.parametrize("name", [n if n in QUICK else pytest.param(n, marks=pytest.mark.slow) for n in NAMES])
def test_experiment_small(name, tmp_path):
    out = _load(name).main(["--small", "--out", str(tmp_path)])
    assert out["rows"]
    with open(tmp_path / f"{name}.json") as f:
        assert json.load(f)["experiment"] == name
