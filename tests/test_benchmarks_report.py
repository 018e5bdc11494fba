"""write_benchmarks.py builds every section and the targets table from small outputs of the scripts' schema.

The default test writes small JSON outputs shaped as the scripts write them (CPU and GPU sets) and
checks the report; the slow one runs every script in --small mode first (the real schema, end to end).
"""

import importlib.util
import json
import os
import shutil
import subprocess
import sys

import pytest

EXP = os.path.join(os.path.dirname(__file__), "..", "experiments")


def _load():
    spec = importlib.util.spec_from_file_location("write_benchmarks", os.path.join(EXP, "write_benchmarks.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _dev(gpu: bool) -> dict:
    if gpu:
        return {"platform": "gpu", "device_kind": "NVIDIA H100 80GB HBM3", "device": "gpu:NVIDIA H100 80GB HBM3", "n_devices": 1,
                "host": "x86_64", "cpu_count": 16, "jax": "0.10.2", "fp32_peak_flops": 67e12, "fp32_peak_source": "datasheet", "contended": False}
    return {"platform": "cpu", "device_kind": "cpu", "device": "cpu:cpu", "n_devices": 1, "host": "x86_64", "cpu_count": 2, "jax": "0.10.2",
            "fp32_peak_flops": 3.3e11, "fp32_peak_source": "estimate", "contended": True}


def _outputs(gpu: bool, plans_per_s: float, configs_per_s: float, latency_s: float) -> dict[str, dict]:
    d = _dev(gpu)
    stage = {"apf": 1, "apf_astar": 0, "irrt": 1, "failed": 0}
    return {
        "01_collision_throughput": {"experiment": "01_collision_throughput", "command": "python experiments/01_collision_throughput.py", "arm": "ur5_robotiq85",
                                    "arm_source": "mbm", "n_spheres": 40, "self_pairs": 383, "chunk": 65536, "peak_flops": d["fp32_peak_flops"], **d,
                                    "rows": [{"batch": 4096, "compile_s": 1.5, "median_s": 4096 / configs_per_s, "min_s": 0.001, "repeats": 3,
                                              "configs_per_s": configs_per_s, "xla_flops_per_config": 28000.0, "obstacles": 20,
                                              "flops_per_config": 16139, "achieved_flops": 16139 * configs_per_s,
                                              "roofline_fraction": 16139 * configs_per_s / d["fp32_peak_flops"]}]},
        "02_planning": {"experiment": "02_planning", "command": "python experiments/02_planning.py", "method": "research",
                        "sets": {"tabletop20": {"describe": "8 table-top scenes", "distinct_problems": 256, "setup_s": 3.0}},
                        "batches": [1, 256], "repeats": 2, **d,
                        "rows": [{"set": "tabletop20", "B": B, "first_s": 90.0, "median_s": B / plans_per_s, "min_s": 1.0, "plans_per_s": plans_per_s,
                                  "success": 0.9, "n_solved": 2, "median_joint_path_length_rad": 4.2, "median_ee_path_length_m": 1.3, "stages": stage}
                                 for B in (1, 256)],
                        "latency": [{"set": "tabletop20", "n": 2, "median_s": latency_s, "p95_s": 2 * latency_s, "min_s": latency_s, "success": 1.0,
                                     "median_joint_path_length_rad": 4.0, "times_s": [latency_s, latency_s]}]},
        "03_peers": {"experiment": "03_peers", "command": "python experiments/03_peers.py", "arm": "ur5_robotiq85", "arm_source": "mbm",
                     "resolution_rad": 0.02, "margin_m": 0.01, "timeout_s": 10.0, "sources": ["tabletop20"], "n_problems": 2,
                     "jaxplan_compile_s": 100.0, "jaxplan_batch": {"B": 2, "first_s": 50.0, "wall_s": 3.0, "per_problem_s": 1.5, "success": 1.0}, **d,
                     "rows": [{"planner": "jaxplan", "available": True, "version": "0.1.0", "detail": "plan", "problems": 2, "solved": 2, "success": 1.0,
                               "median_time_s": 2.0, "p95_time_s": 3.0, "median_path_length_rad": 5.0, "mujoco_valid": 2, "lengths": {}, "times": {}},
                              {"planner": "ompl", "available": True, "version": "2.0.1", "detail": "RRTConnect", "problems": 2, "solved": 1, "success": 0.5,
                               "median_time_s": 1.0, "p95_time_s": 1.5, "median_path_length_rad": 4.0, "mujoco_valid": 1, "lengths": {}, "times": {}},
                              {"planner": "vamp", "available": False, "reason": "import vamp failed: No module named 'vamp'"}],
                     "ratios": {"ompl": {"common_solved": 1, "time": 2.0, "path_length": 1.25, "success": 2.0}}, "per_problem": []},
        "04_mbm": {"experiment": "04_mbm", "command": "python experiments/04_mbm.py --small", **d, "path": "x.tar.bz2", "arm": "ur5_robotiq85",
                   "n_problems": 2, "batch": 2, "validate": "native", "load_s": 2.0, "compile_s": 80.0, "limit": 2,
                   "rows": [{"family": "box_ur5", "problems": 2, "valid": 2, "solved": 1, "success": 0.5, "median_time_s": 1.0,
                             "median_joint_path_length_rad": 3.0, "invalid": {}, "failures": {"RRT_FAILED": 1}}],
                   "overall": {"family": "all", "problems": 2, "valid": 2, "solved": 1, "success": 0.5, "median_time_s": 1.0,
                               "median_joint_path_length_rad": 3.0, "invalid": {}, "failures": {"RRT_FAILED": 1}}, "problems": []},
        "05_cold_warm": {"experiment": "05_cold_warm", "command": "python experiments/05_cold_warm.py", "B": 16, "method": "research",
                         "problems": "tabletop20 (1 scene)", **d,
                         "rows": [{"run": run, "import_s": 1.0, "setup_s": 2.0, "first_call_s": f, "second_call_s": 1.0, "success": 1.0,
                                   "cache_files": c, "process_wall_s": f + 5} for run, f, c in (("no cache", 40.0, 0), ("cache, cold", 41.0, 30),
                                                                                                 ("cache, warm", 2.5, 30))],
                         "cold_compile_s": 39.0, "warm_start_first_call_s": 2.5, "warm_start_process_s": 7.5},
        "17_rrt_extensions": {"experiment": "17_rrt_extensions", "command": "python experiments/17_rrt_extensions.py", "arm_source": "mbm",
                              "n_obstacles": 20, "scenes": 1, "per_scene": 2, "repeats": 1, **d,
                              "rows": [{"extensions": K, "problems": 2, "rows_per_pass": 10 * K + 30, "solved": 0.5, "passes_median": 40.0 / K,
                                        "passes_median_solved": 20.0 / K, "passes_p90": 40.0, "passes_mean": 30.0, "batch_median_s": 0.1 * K,
                                        "batch_first_s": 15.0, "tree_pass_ms": 0.15 * K, "tree_passes_timed": 20,
                                        "plan_latency_s": {"median": 0.2, "p95": 0.3, "min": 0.2, "n": 2}, "plan_solved": 1.0} for K in (1, 4)]},
        "07_profile": {"experiment": "07_profile", "command": "python experiments/07_profile.py", "describe": "1 scene", "repeats": 2, **d,
                       "rows": [{"B": B, "first_s": 30.0, "warm_s": [2.0, 2.0], "median_s": 2.0, "plans_per_s": B / 2.0, "success": 0.9,
                                 "stage_s": {"apf": 1.0, "irrt": 1.0}, "traced_s": 5.0, "kernels": 10 if gpu else 0,
                                 "device_s": 1.5 if gpu else None, "busy_s": 1.2 if gpu else None,
                                 "programs": [["jit__rrt_grow_batch", 1.0, 6], ["jit__apf_advance_batch", 0.5, 4]] if gpu else [],
                                 "top_kernels": [], "host_profile": [["batch.py:506(_to_capacity)", 0.25, 0.4, 31]] if B == 256 else []}
                                for B in (64, 256)]},
    }


def _write(folder, outputs):
    folder.mkdir(parents=True)
    for name, d in outputs.items():
        (folder / f"{name}.json").write_text(json.dumps(d))


def test_every_section_and_target(tmp_path):
    wb = _load()
    _write(tmp_path / "cpu", _outputs(False, plans_per_s=2.0, configs_per_s=5e4, latency_s=2.0))
    _write(tmp_path / "gpu", _outputs(True, plans_per_s=5e4, configs_per_s=3e9, latency_s=0.008))
    out = tmp_path / "BENCHMARKS.md"
    assert wb.main(["--results", str(tmp_path / "cpu"), str(tmp_path / "gpu"), "--out", str(out)]) == 0
    text = out.read_text()
    for name, title in wb.SCRIPTS.items():
        assert f"## {name[:2]}. {title}" in text
        assert "Not run yet" not in text
    assert text.count("Command: `python experiments/02_planning.py`") == 2  # one section per machine
    assert "### gpu:NVIDIA H100 80GB HBM3" in text and "### cpu:cpu" in text  # one subsection per machine
    assert "shared machine" in text  # the contended CPU run says so
    assert "import vamp failed" in text  # a skipped peer keeps its reason
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines() if line.startswith("| ") and "verdict" not in line}
    # Verdicts follow the numbers: GPU throughput/latency/collision met; CPU latency and path length not met.
    assert "**met**" in rows["GPU `plan_batch`, full batch, tabletop20: ≥ 40,000 plans/s, success ≥ CPU's"]
    assert "**met**" in rows["GPU single problem: median ≤ 10 ms"]
    assert "**met**" in rows["GPU collision checking, 40-sphere UR5 vs 20 obstacles: ≥ 2·10⁹ configs/s"]
    assert "not met" in rows["CPU single problem: median ≤ 5 ms warm"]
    assert "not met" in rows["CPU batch of 256: ≥ 1,000 plans/s"]
    assert "not met" in rows["Median joint-space path length ≤ OMPL RRTConnect + simplifier"]
    assert "not met" in rows["CPU cold compile of `plan_batch` ≤ 30 s"]
    assert "**met**" in rows["Warm start with the persistent cache ≤ 3 s"]
    assert "50,000 plans/s" in text and "3.00e+09 configs/s" in text  # measured values appear as written by the scripts
    assert "| 256 | 30 | 2 | 128 | 90.0 % | 1.2 | 60.0 % | 10 |" in text and "| `jit__rrt_grow_batch` | 1 | 6 |" in text  # 07: busy share
    assert "| `batch.py:506(_to_capacity)` | 0.25 | 0.4 | 31 |" in text  # 07: the host profile of the largest B


def test_repeated_cold_warm_runs_report_their_medians(tmp_path):
    """05 with --repeats: the verdicts read the medians of the repeated processes (not the last one),
    and every run's value is listed beside them."""
    wb = _load()
    outs = _outputs(False, plans_per_s=2.0, configs_per_s=5e4, latency_s=2.0)
    r = outs["05_cold_warm"]
    row = lambda run, f: {"run": run, "import_s": 1.0, "setup_s": 2.0, "first_call_s": f, "second_call_s": 1.0, "success": 1.0,
                          "cache_files": 30, "process_wall_s": f + 5}
    r["rows"] = [row("no cache", 25.0), row("no cache", 41.0), row("no cache", 30.0), row("cache, cold", 40.0),
                 row("cache, warm", 3.5), row("cache, warm", 5.5), row("cache, warm", 3.8)]  # the last warm run alone: 2.8 s
    # warm_start_over_s is the script's median; 3.5 s (not met) differs from the last run's 2.8 s (met), so the verdict shows which is read
    r.update(repeats=3, cold_compile_s=29.0, cold_compile_runs_s=[24.0, 40.0, 29.0], warm_start_over_s=3.5,
             warm_start_over_runs_s=[2.5, 4.5, 2.8], warm_start_first_call_s=3.8, warm_start_process_s=8.8)
    _write(tmp_path / "cpu", outs)
    out = tmp_path / "BENCHMARKS.md"
    assert wb.main(["--results", str(tmp_path / "cpu"), "--out", str(out)]) == 0
    text = out.read_text()
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines() if line.startswith("| ") and "verdict" not in line}
    assert "**met**" in rows["CPU cold compile of `plan_batch` ≤ 30 s"] and "(median of 3: 24, 40, 29 s)" in rows["CPU cold compile of `plan_batch` ≤ 30 s"]
    assert "not met" in rows["Warm start with the persistent cache ≤ 3 s"] and "load/trace 3.5 s" in rows["Warm start with the persistent cache ≤ 3 s"]
    assert "7 fresh processes" in text


def test_cold_warm_at_several_batch_sizes_reads_every_size(tmp_path):
    """05 with ``--B 16 64``: the target rows list each size's median, and the cold-compile target is met
    only if every size compiles within 30 s (a larger batch compiles its stages for more buckets)."""
    wb = _load()
    outs = _outputs(False, plans_per_s=2.0, configs_per_s=5e4, latency_s=2.0)
    r = outs["05_cold_warm"]
    row = lambda B, run, f: {"B": B, "run": run, "import_s": 1.0, "setup_s": 2.0, "first_call_s": f, "second_call_s": 1.0, "success": 1.0,
                             "cache_files": 30, "process_wall_s": f + 5}
    size = lambda B, cold, over: {"B": B, "cold_compile_s": cold, "cold_compile_runs_s": [cold], "warm_start_over_s": over,
                                  "warm_start_over_runs_s": [over], "warm_start_first_call_s": over + 1.0, "warm_start_process_s": over + 6.0}
    r["rows"] = [row(16, "no cache", 23.0), row(16, "cache, cold", 24.0), row(16, "cache, warm", 3.0),
                 row(64, "no cache", 81.0), row(64, "cache, cold", 83.0), row(64, "cache, warm", 3.5)]
    r["sizes"] = [size(16, 22.0, 2.0), size(64, 80.0, 2.5)]
    r.update(r["sizes"][0])
    _write(tmp_path / "cpu", outs)
    out = tmp_path / "BENCHMARKS.md"
    assert wb.main(["--results", str(tmp_path / "cpu"), "--out", str(out)]) == 0
    text = out.read_text()
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines() if line.startswith("| ") and "verdict" not in line}
    cold = rows["CPU cold compile of `plan_batch` ≤ 30 s"]
    assert "22 s at B = 16" in cold and "80 s at B = 64" in cold and "not met" in cold
    warm = rows["Warm start with the persistent cache ≤ 3 s"]
    assert "B = 16: first call 3 s" in warm and "B = 64: first call 3.5 s" in warm and "**met**" in warm
    assert "- B = 64: cold compile" in text and "| 64 | no cache |" in text
    r["sizes"][1]["cold_compile_s"] = 29.0  # every size within the target: met
    _write(tmp_path / "cpu2", outs)
    assert wb.main(["--results", str(tmp_path / "cpu2"), "--out", str(out)]) == 0
    assert "**met**" in {line.split(" | ")[0].strip("| "): line for line in out.read_text().splitlines()
                         if line.startswith("| ")}["CPU cold compile of `plan_batch` ≤ 30 s"]


def test_report_names_when_and_on_what_code(tmp_path):
    """A result that recorded its date and commit shows them (machine line and targets table); one
    written before the JSON kept them says so instead of showing nothing; a row with its own code
    record (02's ``--append`` keeps rows of earlier runs) shows its own."""
    wb = _load()
    _write(tmp_path / "cpu", _outputs(False, plans_per_s=2.0, configs_per_s=5e4, latency_s=2.0))
    gpu = _outputs(True, plans_per_s=5e4, configs_per_s=3e9, latency_s=0.008)
    for d in gpu.values():
        d.update(measured_at="2026-12-17T23:05Z", git_commit=None, git_dirty=None, source_sha="8358effc6ebc")
    gpu["02_planning"].update(git_commit="ee06f79abcde", git_dirty=True)
    gpu["02_planning"]["latency"][0]["code"] = {"measured_at": "2026-12-16T08:00Z", "git_commit": "5a5a5a5a5a5a", "git_dirty": False}
    _write(tmp_path / "gpu", gpu)
    out = tmp_path / "BENCHMARKS.md"
    assert wb.main(["--results", str(tmp_path / "cpu"), str(tmp_path / "gpu"), "--out", str(out)]) == 0
    text = out.read_text()
    assert "measured 2026-12-17T23:05Z on commit ee06f79abcde + local changes, package source 8358effc6ebc" in text
    assert "measured 2026-12-17T23:05Z on outside a git checkout" not in text
    assert "measured 2026-12-17T23:05Z outside a git checkout, package source 8358effc6ebc" in text  # the device copy has no .git
    assert "date and code not recorded" in text  # the CPU outputs carry neither
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines() if line.startswith("| ") and "verdict" not in line}
    assert "gpu:NVIDIA H100 80GB HBM3, 2026-12-17, ee06f79 + local changes (source 8358effc6ebc) |" in rows[
        "GPU `plan_batch`, full batch, tabletop20: ≥ 40,000 plans/s, success ≥ CPU's"]
    assert "gpu:NVIDIA H100 80GB HBM3, 2026-12-16, 5a5a5a5 |" in rows["GPU single problem: median ≤ 10 ms"]
    assert "gpu:NVIDIA H100 80GB HBM3, 2026-12-17 |" in rows["GPU collision checking, 40-sphere UR5 vs 20 obstacles: ≥ 2·10⁹ configs/s"]
    assert "| cpu:cpu (2 cores) |" in rows["CPU single problem: median ≤ 5 ms warm"]


def test_gpu_targets_judge_the_newest_gpu_run(tmp_path):
    """Two GPU folders (an undated older run that met every GPU target, a dated newer one that met
    none): the GPU verdicts and values come from the newer run, not from the best of both."""
    wb = _load()
    _write(tmp_path / "cpu", _outputs(False, plans_per_s=2.0, configs_per_s=5e4, latency_s=2.0))
    _write(tmp_path / "old", _outputs(True, plans_per_s=5e4, configs_per_s=3e9, latency_s=0.008))
    new = _outputs(True, plans_per_s=800.0, configs_per_s=2e8, latency_s=0.25)
    for d in new.values():
        d.update(measured_at="2026-12-19T22:34Z", git_commit="174cf73c5188", git_dirty=False, source_sha="d7f260019f66")
    _write(tmp_path / "new", new)
    out = tmp_path / "BENCHMARKS.md"
    assert wb.main(["--results", str(tmp_path / "cpu"), str(tmp_path / "new"), str(tmp_path / "old"), "--out", str(out)]) == 0
    rows = {line.split(" | ")[0].strip("| "): line for line in out.read_text().splitlines() if line.startswith("| ") and "verdict" not in line}
    throughput = rows["GPU `plan_batch`, full batch, tabletop20: ≥ 40,000 plans/s, success ≥ CPU's"]
    latency = rows["GPU single problem: median ≤ 10 ms"]
    collision = rows["GPU collision checking, 40-sphere UR5 vs 20 obstacles: ≥ 2·10⁹ configs/s"]
    assert "800 plans/s" in throughput and "not met" in throughput and "2026-12-19, 174cf73" in throughput
    assert "250 ms" in latency and "not met" in latency
    assert "2.00e+08 configs/s" in collision and "not met" in collision


def test_code_version_reads_the_checkout(tmp_path):
    """The commit is git's own HEAD in a checkout, None outside one; the source hash is the package's,
    wherever the run starts."""
    spec = importlib.util.spec_from_file_location("_bench", os.path.join(EXP, "_bench.py"))
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    root = os.path.dirname(EXP)
    git = shutil.which("git")
    head = subprocess.run([git, "-C", root, "rev-parse", "--short=12", "HEAD"], check=False, capture_output=True, text=True) if git else None
    here, outside = bench.code_version(root), bench.code_version(str(tmp_path))
    if head is not None and head.returncode == 0:  # CI and development run in a checkout
        assert here["git_commit"] == head.stdout.strip() and isinstance(here["git_dirty"], bool)
    assert outside["git_commit"] is None and outside["git_dirty"] is None
    assert here["source_sha"] == outside["source_sha"] and len(here["source_sha"]) == 12
    assert here["measured_at"].endswith("Z") and here["measured_at"][:4].isdigit()


def test_missing_outputs_say_not_run(tmp_path):
    wb = _load()
    outs = _outputs(False, 2.0, 5e4, 2.0)
    _write(tmp_path / "cpu", {"01_collision_throughput": outs["01_collision_throughput"]})
    text = wb.build(wb.load_results([str(tmp_path / "cpu")]), None, [str(tmp_path / "cpu")])
    assert "Not run yet: `python experiments/03_peers.py`" in text
    assert text.count("not measured") >= 6
    assert wb.main(["--results", str(tmp_path / "nothing"), "--out", str(tmp_path / "B.md")]) == 1


@pytest.mark.slow
def test_report_from_real_small_runs(tmp_path):
    """Every script in --small mode, then the report (the real output schema, end to end)."""
    for name in sorted(os.listdir(EXP)):
        if name[:2].isdigit() and name.endswith(".py"):
            subprocess.run([sys.executable, os.path.join(EXP, name), "--small", "--out", str(tmp_path)], check=True)
    wb = _load()
    assert wb.main(["--results", str(tmp_path), "--out", str(tmp_path / "BENCHMARKS.md")]) == 0
    text = (tmp_path / "BENCHMARKS.md").read_text()
    assert "Not run yet" not in text


def test_collision_target_reads_a_stream_of_calls_and_shows_the_waited_for_call(tmp_path):
    """01's streamed rate (calls enqueued back to back) decides the collision verdict where it is the
    higher one, and the row shows the rate of a single waited-for call beside it; a run without a
    streamed figure is judged on the waited-for call alone."""
    wb = _load()
    rows_of = lambda text: {ln.split(" | ")[0].strip("| "): ln for ln in text.splitlines() if ln.startswith("| ") and "verdict" not in ln}
    key = "GPU collision checking, 40-sphere UR5 vs 20 obstacles: ≥ 2·10⁹ configs/s"
    for streamed, verdict in ((2.2e9, "**met**"), (1.9e9, "not met"), (None, "not met")):
        outs = _outputs(True, plans_per_s=5e4, configs_per_s=1.5e9, latency_s=0.008)
        if streamed:
            outs["01_collision_throughput"]["rows"][0].update(streamed_s=4096 / streamed, streamed_configs_per_s=streamed)
        _write(tmp_path / str(streamed), outs)
        out = tmp_path / f"{streamed}.md"
        assert wb.main(["--results", str(tmp_path / str(streamed)), "--out", str(out)]) == 0
        row = rows_of(out.read_text())[key]
        assert verdict in row and "1.50e+09 configs/s a waited-for call" in row
        assert ("streamed" in row) == bool(streamed) and (not streamed or f"{streamed:.2e} configs/s streamed" in row)
