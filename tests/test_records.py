"""RowLog: append-only JSON-lines result rows that resume and survive SIGKILL without loss or corruption."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from jaxplan.errors import ConfigError, InputError
from jaxplan.records import RowLog

META = {"experiment": "t", "seed": 3, "sizes": [1, 2], "cfg": {"k_r": 0.5}}


def test_new_file_has_header_and_roundtrips(tmp_path):
    p = tmp_path / "sub" / "rows.jsonl"
    log = RowLog(p, META)
    assert p.exists() and log.done == set() and log.rows() == []
    header = json.loads(p.read_text().splitlines()[0])
    assert header == {"jaxplan_rowlog": 1, "meta": META}
    log.append([{"id": 0, "x": 1.5}, {"id": 1, "x": np.float32(2.0), "v": np.arange(3), "ok": np.bool_(True)}])
    log.append([{"id": 2, "x": float("nan")}])
    again = RowLog(p, META)
    assert again.done == {0, 1, 2}
    assert again.rows() == [{"id": 0, "x": 1.5}, {"id": 1, "x": 2.0, "v": [0, 1, 2], "ok": True}, {"id": 2, "x": None}]
    assert again.rows() == log.rows()
    # every line is strict JSON (no NaN tokens a strict parser would reject)
    for line in p.read_text().splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))


def test_rows_are_copies(tmp_path):
    log = RowLog(tmp_path / "r.jsonl", META)
    log.append([{"id": "a", "v": [1, 2]}])
    log.rows()[0]["v"].append(3)
    assert log.rows() == [{"id": "a", "v": [1, 2]}]


def test_duplicate_key_raises_and_writes_nothing(tmp_path):
    p = tmp_path / "r.jsonl"
    log = RowLog(p, META)
    log.append([{"id": 1}])
    before = p.read_bytes()
    with pytest.raises(InputError, match="id=1"):
        log.append([{"id": 2}, {"id": 1}])
    with pytest.raises(InputError, match="id=5"):
        log.append([{"id": 5}, {"id": 5}])
    assert p.read_bytes() == before and log.done == {1}
    with pytest.raises(InputError, match="key field 'id'"):
        log.append([{"x": 1}])
    with pytest.raises(InputError, match="must be a dict"):
        log.append([[1, 2]])
    with pytest.raises(InputError, match="JSON-serialisable"):
        log.append([{"id": 9, "f": object()}])
    assert p.read_bytes() == before


def test_merge_parts_of_one_run(tmp_path):
    """Two parts of a run planned apart merge into one log: every row once, equal overlaps dropped."""
    a, b = RowLog(tmp_path / "a.jsonl", META), RowLog(tmp_path / "b.jsonl", META)
    a.append([{"id": i, "x": i} for i in range(3)])
    b.append([{"id": i, "x": i} for i in (2, 3, 4)])  # row 2 planned by both, identically
    assert a.merge(b.path) == 2
    again = RowLog(a.path, META)
    assert sorted(again.done) == [0, 1, 2, 3, 4] and len(again) == 5
    assert again.rows()[-2:] == [{"id": 3, "x": 3}, {"id": 4, "x": 4}]
    assert a.merge(b.path) == 0  # merging again adds nothing


def test_merge_refuses_disagreeing_or_foreign_logs(tmp_path):
    a, b = RowLog(tmp_path / "a.jsonl", META), RowLog(tmp_path / "b.jsonl", META)
    a.append([{"id": 0, "x": 0}])
    b.append([{"id": 1, "x": 1}, {"id": 0, "x": 9}])
    before = open(a.path).read()
    with pytest.raises(InputError, match=r"id=0.*differs"):
        a.merge(b.path)
    assert open(a.path).read() == before and len(a) == 1  # nothing half-merged
    RowLog(tmp_path / "c.jsonl", {**META, "seed": 4})
    with pytest.raises(ConfigError, match="seed"):
        a.merge(tmp_path / "c.jsonl")
    with pytest.raises(InputError, match="no such row log"):
        a.merge(tmp_path / "missing.jsonl")


def test_list_keys_and_custom_key(tmp_path):
    log = RowLog(tmp_path / "r.jsonl", META, key="cell")
    log.append([{"cell": [0.1, 2], "v": 1}])
    assert RowLog(tmp_path / "r.jsonl", META, key="cell").done == {(0.1, 2)}
    with pytest.raises(InputError):
        log.append([{"cell": [0.1, 2]}])


def test_meta_mismatch_names_the_difference(tmp_path):
    p = tmp_path / "r.jsonl"
    RowLog(p, META).append([{"id": 0}])
    with pytest.raises(ConfigError, match=r"seed: 3 on disk != 4 given"):
        RowLog(p, {**META, "seed": 4})
    with pytest.raises(ConfigError, match=r"cfg\.k_r"):
        RowLog(p, {**META, "cfg": {"k_r": 1.0}})
    with pytest.raises(ConfigError, match="extra"):
        RowLog(p, {**META, "extra": 1})
    # numpy values in meta compare by value
    RowLog(p, {**META, "seed": np.int64(3)})


@pytest.mark.parametrize(
    "text, where",
    [
        ("", ":1:"),
        ('{"jaxplan_rowlog": 1, "meta": {}}\n{"id": 1\n', ":2:"),
        ('{"jaxplan_rowlog": 2, "meta": {}}\n', ":1:"),
        ('{"meta": {}}\n', ":1:"),
        ('[1, 2]\n', ":1:"),
        ('{"jaxplan_rowlog": 1, "meta": {}}\n{"id": 1}\n{"id": 1}\n', ":3: duplicated"),
        ('{"jaxplan_rowlog": 1, "meta": {}}\n{"id": 1}\n{"x": 1}\n', ":3:"),
        ('{"jaxplan_rowlog": 1, "meta": {}}\n"row"\n', ":2:"),
    ],
)
def test_malformed_file_names_path_and_line(tmp_path, text, where):
    p = tmp_path / "bad.jsonl"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        RowLog(p, {})
    assert str(p) + where in str(e.value)
    assert not isinstance(e.value, ConfigError)


def test_bad_arguments(tmp_path):
    with pytest.raises(InputError, match="meta must be a dict"):
        RowLog(tmp_path / "r.jsonl", ["a"])  # type: ignore[arg-type]
    with pytest.raises(InputError, match="key must be"):
        RowLog(tmp_path / "r.jsonl", {}, key="")
    log = RowLog(tmp_path / "r.jsonl", {})
    with pytest.raises(InputError, match="list of dicts"):
        log.append({"id": 1})  # type: ignore[arg-type]


def test_no_temporary_files_left(tmp_path):
    log = RowLog(tmp_path / "r.jsonl", META)
    for i in range(5):
        log.append([{"id": i}])
    assert sorted(os.listdir(tmp_path)) == ["r.jsonl"]


_WRITER = textwrap.dedent(
    """
    import sys
    from jaxplan.records import RowLog
    log = RowLog(sys.argv[1], {"run": "kill"})
    i = max(log.done, default=-1) + 1
    while i < 100000:
        log.append([{"id": i + j, "payload": "x" * 500} for j in range(7)])
        i += 7
        print(i, flush=True)
    """
)


def test_sigkill_mid_append_never_corrupts(tmp_path):
    """A writer killed at random instants leaves a parseable file; the resumed writer continues without gaps."""
    p = tmp_path / "kill.jsonl"
    rng = np.random.default_rng(0)
    for _ in range(2):
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(p)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        proc.stdout.readline()  # at least one append happened
        time.sleep(float(rng.uniform(0.05, 0.3)))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        log = RowLog(p, {"run": "kill"})  # parses: no torn line
        ids = sorted(r["id"] for r in log.rows())
        assert ids == list(range(len(ids))) and len(ids) % 7 == 0  # whole chunks only, no gaps, no duplicates
    assert len(ids) > 7
    leftovers = [f for f in os.listdir(tmp_path) if f != "kill.jsonl"]
    assert all(f.startswith(".tmp_") for f in leftovers)  # a kill between mkstemp and replace may leave a temp file


@pytest.mark.slow
def test_experiment_killed_midway_resumes_without_loss(tmp_path):
    """experiments/21_false_success.py SIGKILLed after its first chunk, rerun: every problem once, file parseable,
    rows equal to an uninterrupted run's (same seeds; also a cross-process determinism check)."""
    script = os.path.join(os.path.dirname(__file__), "..", "experiments", "21_false_success.py")
    args = ["--n", "16", "--chunk", "4", "--config", "tiny", "--sources", "random", "--cache", str(tmp_path / "xla_cache")]
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    rows_file = killed / "21_false_success.rows.jsonl"
    proc = subprocess.Popen([sys.executable, script, *args, "--out", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 900:
        if rows_file.exists() and len(rows_file.read_text().splitlines()) > 1:
            break
        assert proc.poll() is None, "the run ended before its first chunk was written"
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before it could be killed mid-way"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    meta = json.loads(rows_file.read_text().splitlines()[0])["meta"]
    partial = RowLog(rows_file, meta)  # parses: no torn line
    assert 0 < len(partial) < 16 and len(partial) % 4 == 0  # whole chunks only
    for out in (killed, clean):
        p = subprocess.run([sys.executable, script, *args, "--out", str(out)], capture_output=True, text=True, timeout=900, check=False)
        assert p.returncode == 0, p.stderr[-3000:]
    resumed = RowLog(rows_file, meta).rows()
    ref = RowLog(clean / "21_false_success.rows.jsonl", meta).rows()
    ids = [r["id"] for r in resumed]
    assert sorted(ids) == sorted(f"{c}:{i}" for c in range(4) for i in range(4))  # none lost, none duplicated
    drop = lambda r: {k: v for k, v in r.items() if k != "plan_time_s"}
    assert sorted(map(drop, resumed), key=lambda r: r["id"]) == sorted(map(drop, ref), key=lambda r: r["id"])
    summary = json.loads((killed / "21_false_success.json").read_text())
    assert summary["problems"] == 16 and summary["resumed_from_rows"] == len(partial)
    assert summary["false_successes"] == 0


def _e21():
    import importlib.util

    spec = importlib.util.spec_from_file_location("e21", os.path.join(os.path.dirname(__file__), "..", "experiments", "21_false_success.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_experiment_parts_merge_into_one_run(tmp_path, capsys):
    """A long run split by --chunks over two processes and merged with --merge equals the run in one piece."""
    e21 = _e21()
    a, b, whole = tmp_path / "a", tmp_path / "b", tmp_path / "whole"
    e21.main(["--small", "--chunks", "0:1", "--out", str(a)])
    e21.main(["--small", "--chunks", "1:2", "--out", str(b)])
    merged = e21.main(["--small", "--merge", str(b / "21_false_success.rows.jsonl"), "--out", str(a)])
    ref = e21.main(["--small", "--out", str(whole)])
    assert merged["problems"] == ref["problems"] == 8 and merged["false_successes"] == 0
    meta = merged["meta"]
    drop = lambda r: {k: v for k, v in r.items() if k != "plan_time_s"}
    rows = lambda d: sorted(map(drop, RowLog(d / "21_false_success.rows.jsonl", meta).rows()), key=lambda r: r["id"])
    assert rows(a) == rows(whole)
    with pytest.raises(SystemExit):
        e21.main(["--small", "--chunks", "2:1", "--out", str(tmp_path / "bad")])
    assert "--chunks must be A:B" in capsys.readouterr().err
