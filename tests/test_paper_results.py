"""RESULTS.md is written by ``experiments/write_results.py`` from the experiments' JSON, never by hand.

* the paper constants of write_results.py are the paper's own numbers: each one occurs in the
  paper's text (the oracle; skipped when the paper is not beside the repository);
* with no JSON every section says "Not run" (and nothing else is invented);
* (slow) the ``--small`` outputs of experiments 11–16 give every section with its command, machine,
  size, table, figure and the sentence on the differences.
"""

import glob
import importlib.util
import os
import re

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")
EXP = os.path.join(ROOT, "experiments")
PAPER = sorted(glob.glob(os.path.join(ROOT, "..", "shared", "seed", "000_*.txt")))


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(EXP, name + ".py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


wr = _load("write_results")


def _numbers(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _numbers(v)
    elif isinstance(x, (list, tuple)):
        for v in x:
            yield from _numbers(v)
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield x


@pytest.mark.skipif(not PAPER, reason="the seed paper is not beside the repository")
def test_paper_constants_occur_in_the_paper():
    with open(PAPER[0]) as f:
        text = f.read()
    consts = [wr.PAPER_FIG14, wr.PAPER_FIG15, wr.PAPER_FIG16, wr.PAPER_TABLE3, wr.PAPER_FIG10, wr.PAPER_FIG11]
    values = [v for c in consts for v in _numbers(c) if v != 0] + [k for k in wr.PAPER_FIG16]
    assert len(values) >= 70

    def found(v):  # the number as a whole token; trailing zeros allowed ("5.63440"); a minus sign may follow a digit ("-2.8-0.6")
        before = "" if str(v).startswith("-") else r"(?<![\d.])"
        return re.search(before + re.escape(str(v)) + r"0*(?!\d)", text)

    missing = [v for v in values if not found(v)]
    assert not missing, f"not in the paper's text: {missing}"


def test_no_json_means_not_run(tmp_path):
    text = wr.build(str(tmp_path / "none"), str(tmp_path / "fig"), str(tmp_path))
    for name in wr.EXPERIMENTS:
        assert f"## {wr.TITLES[name]}" in text
    assert text.count("Not run:") == len(wr.EXPERIMENTS)
    assert "|" not in text  # no table without data


@pytest.mark.slow
def test_small_outputs_give_every_section(tmp_path):
    res = tmp_path / "results"
    for name in wr.EXPERIMENTS:
        out = _load(name).main(["--small", "--out", str(res)])
        assert out["rows"]
    md = tmp_path / "RESULTS.md"
    text = wr.main(["--results", str(res), "--md", str(md), "--figures", str(tmp_path / "docs" / "figures")])["text"]
    assert md.read_text() == text
    assert "Not run" not in text
    for name in wr.EXPERIMENTS:
        sec = text.split(f"## {wr.TITLES[name]}")[1].split("\n## ")[0]
        assert "- Command: `python experiments/" + name in sec
        assert "- Machine: " in sec and "- Size: " in sec
        assert re.search(r"^\| .* \|$\n^\|---", sec, re.M), f"{name}: no table"
        assert "**Where and why ours differ.**" in sec
        figs = re.findall(r"!\[[^]]*\]\(([^)]+)\)", sec)
        assert figs, f"{name}: no figure"
        for fig in figs:
            assert os.path.getsize(tmp_path / fig) > 1000
    assert not re.search(r"\bNone\b|\bnan\b", text)  # "banana" is fine
