"""Writes BENCHMARKS.md from the JSON outputs of the benchmark scripts (no number is typed by hand).

Reads every ``NN_name.json`` under each ``--results`` folder (e.g. ``experiments/results`` from
the CPU and ``experiments/results/h100`` fetched from the device's ``$OUT``), and writes one
section per script and result set — the command, the machine/device, the sizes, compile time apart,
ratios measured in one run — and a table of the issue's targets beside the measurements with
met / not met. An optional ``--log`` markdown file (the optimisation log) is included verbatim.

  python experiments/write_benchmarks.py --results experiments/results --out BENCHMARKS.md
  python experiments/write_benchmarks.py --results experiments/results experiments/results/h100
"""

from __future__ import annotations

import argparse
import datetime
import glob
import json
import os
import sys
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

SCRIPTS = {
    "01_collision_throughput": "Collision throughput",
    "02_planning": "Planning throughput and latency",
    "03_peers": "Peers on identical problems",
    "04_mbm": "MotionBenchMaker UR5",
    "05_cold_warm": "Cold and warm start",
    "07_profile": "Where a warm call's time goes",
    "17_rrt_extensions": "IRRT with several extensions per pass",
}


# ---------------------------------------------------------------------------------------------
# Loading and formatting.


def load_results(dirs: list[str]) -> list[dict[str, Any]]:
    """Every ``NN_name.json`` of the folders, each with ``_path`` added, in folder then name order."""
    out = []
    for d in dirs:
        for path in sorted(glob.glob(os.path.join(d, "[0-9][0-9]_*.json"))):
            with open(path) as f:
                try:
                    r = json.load(f)
                except json.JSONDecodeError as e:
                    raise SystemExit(f"write_benchmarks: {path} is not valid JSON: {e}") from None
            if r.get("experiment") in SCRIPTS:
                r["_path"] = path
                out.append(r)
    return out


def num(x: Any, digits: int = 3) -> str:
    """A number for a table: ``-`` for None, ``1.23e+09`` for very large or small values."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x:,}"
    x = float(x)
    a = abs(x)
    if a == 0:
        return "0"
    if a >= 1e5 or a < 1e-3:
        return f"{x:.{digits - 1}e}"
    if a >= 100:
        return f"{x:,.0f}"
    return f"{x:.{digits}g}"


def pct(x: Any) -> str:
    return "-" if x is None else f"{100 * float(x):.1f} %"


def ms(x: Any) -> str:
    """A duration (s) in ms below 1 s, else in s."""
    if x is None:
        return "-"
    return f"{1e3 * float(x):.3g} ms" if float(x) < 1 else f"{float(x):.2f} s"


def table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def machine(r: dict[str, Any]) -> str:
    """One line naming the machine and device a result came from."""
    dev = r.get("device", "?")
    peak = r.get("fp32_peak_flops")
    bits = [f"device `{dev}`", f"{r.get('n_devices', 1)} device(s)", f"host {r.get('host', '?')} with {r.get('cpu_count', '?')} CPU cores",
            f"JAX {r.get('jax', '?')}"]
    if peak:
        bits.append(f"FP32 peak used {num(peak / 1e12)} TFLOP/s ({r.get('fp32_peak_source', '')})")
    bits.append(code(r))
    if r.get("contended"):
        bits.append("**shared machine: other jobs ran at the same time, so times are pessimistic and noisy**")
    return "; ".join(bits)


def code(r: dict[str, Any]) -> str:
    """When and on what code a result was measured (``_bench.code_version``), as far as it was recorded."""
    if not r.get("measured_at"):
        return "date and code not recorded (written before the JSON kept them)"
    commit = r.get("git_commit")
    what = f"on commit {commit}{' + local changes' if r.get('git_dirty') else ''}" if commit else "outside a git checkout"
    return f"measured {r['measured_at']} {what}, package source {r.get('source_sha', '?')}"


def where(r: dict[str, Any], device: str | None = None, row: dict[str, Any] | None = None) -> str:
    """The targets table's ``where``: the device, and the date and commit when recorded (a row's own
    ``code`` record first: experiment 02's ``--append`` keeps rows measured on other code)."""
    out = device or r["device"]
    c = (row or {}).get("code") or r
    if c.get("measured_at"):
        out += f", {c['measured_at'][:10]}" + (f", {c['git_commit'][:7]}" if c.get("git_commit") else "")
        out += f" + local changes (source {c.get('source_sha', '?')})" if c.get("git_commit") and c.get("git_dirty") else ""
    return out


def head(r: dict[str, Any]) -> str:
    return "\n".join([f"Command: `{r.get('command', '?')}`  ", f"Machine: {machine(r)}  ", f"Output: `{os.path.relpath(r['_path'])}`", "", ""])


def is_gpu(r: dict[str, Any]) -> bool:
    return r.get("platform") == "gpu" or str(r.get("device", "")).startswith(("gpu", "cuda"))


# ---------------------------------------------------------------------------------------------
# Sections.


def section_01(r: dict[str, Any]) -> str:
    rows = [[x.get("check", "clearance"), x["obstacles"], num(x["batch"]), num(x["compile_s"]), ms(x["median_s"]), num(x["configs_per_s"]), num(x.get("streamed_configs_per_s")), num(x.get("flops_per_config")),
             num(x.get("xla_flops_per_config")), num(x["achieved_flops"] / 1e9 if x.get("achieved_flops") else None),
             pct(x.get("roofline_fraction")), num(x.get("disagree_with_is_free"))] for x in r["rows"]]
    return head(r) + "\n".join([
        f"Arm: `{r['arm']}` ({r.get('arm_source', '')}), {r.get('n_spheres')} spheres, {r.get('self_pairs')} self-collision pairs; "
        f"obstacles: random spheres; configurations uniform within the joint limits; fused chunk {num(r.get('chunk'))} configurations. "
        "Compile time is measured apart (`lower().compile()`); run time is the median of warm calls, each waited for; "
        "streamed: calls enqueued back to back and waited for together (a stream of batches, where JAX's asynchronous dispatch "
        "hides each call's host launch and wake-up; absent from runs before session 34). FLOP/config: the analytic count "
        "of useful arithmetic (FK, sphere centres, sphere–obstacle and self distances) and XLA's count of the compiled HLO. "
        "Checks: `is_free` (yes/no with a 0.01 m margin, what the planner runs), `clearance` (the signed minimum distance) and "
        "`is_fused` (`jaxplan.fused.is_free`: the `is_free` test as one Pallas kernel; its last column counts the configurations "
        "of the batch where it answered otherwise than `is_free`; on a CPU it runs in Pallas' interpreter).",
        "",
        table(["check", "obstacles", "batch", "compile s", "run (median)", "configs/s", "streamed configs/s", "FLOP/config", "XLA FLOP/config", "GFLOP/s", "of FP32 peak",
               "differ from is_free"], rows),
    ])


def section_02(r: dict[str, Any]) -> str:
    sets = "\n".join(f"- `{k}`: {v['describe']} ({v['distinct_problems']} distinct problems, tiled past that)" for k, v in r["sets"].items())
    rows = [[x["set"], num(x["B"]), x.get("astar_backend", "host"), num(x["first_s"]), num(x["median_s"]), num(x["plans_per_s"]), pct(x["success"]),
             num(x["median_joint_path_length_rad"]), num(x["median_ee_path_length_m"]),
             f"{x['stages']['apf']}/{x['stages']['apf_astar']}/{x['stages']['irrt']}/{x['stages'].get('rrt_connect', '-')}/{x['stages']['failed']}",
             ", ".join(f"{k} {v:.2f}" for k, v in x["stage_s"].items()) if x.get("stage_s") else "-"] for x in r["rows"]]
    lat = [[x["set"], x["n"], ms(x["median_s"]), ms(x["p95_s"]), pct(x["success"]), num(x["median_joint_path_length_rad"])]
           for x in r.get("latency", [])]
    return head(r) + "\n".join([
        f"Method: `{r.get('method', 'research')}` (APF + A* escape + IRRT + smoothing). Problem sets:", sets, "",
        "Throughput: `first s` includes compilation; `median s` is the median of warm calls of the whole batch; "
        "`time by stage` splits the last warm call (apf: the first APF pass; escape: the local-minimum rounds, "
        "temporary target + A* + APF again; irrt: the dense re-check and the IRRT re-planner; smooth: shortcut, "
        "B-spline and statistics; connect: the RRT-Connect fallback for the trees IRRT left (`-` in the stage counts: "
        "rows from before it); retry: re-planning of tree paths the final re-check rejected). `A*`: where the "
        "escape's search ran (`AStarConfig.backend`; rows without it predate the device backend and ran on the host).", "",
        table(["set", "B", "A*", "first s", "median s", "plans/s", "success", "joint length rad", "EE length m", "APF/A*/IRRT/RRT-C/failed",
               "time by stage, s"], rows), "",
        "Single-problem latency (`plan`, one problem at a time, warm):", "",
        table(["set", "problems", "median", "p95", "success", "joint length rad"], lat),
    ])


def section_03(r: dict[str, Any]) -> str:
    rows = []
    for x in r["rows"]:
        if not x.get("available"):
            rows.append([x["planner"], "skipped", "-", "-", "-", "-", x.get("reason", "")])
            continue
        rows.append([x["planner"], f"{x['solved']}/{x['problems']} ({pct(x['success'])})", num(x["median_time_s"]), num(x["p95_time_s"]),
                     num(x["median_path_length_rad"]), f"{x['mujoco_valid']}/{x['solved']}", f"{x.get('detail', '')} {x.get('version') or ''}".strip()])
    ratio = [[k, v["common_solved"], num(v["time"]), num(v["path_length"]), num(v.get("success"))] for k, v in r.get("ratios", {}).items()]
    b = r.get("jaxplan_batch", {})
    return head(r) + "\n".join([
        f"{r['n_problems']} problems from {', '.join(r['sources'])}; arm `{r['arm']}` ({r.get('arm_source', '')}); every planner uses "
        f"jaxplan's collision model with {num(r['margin_m'])} m obstacle margin and motion checks every {num(r['resolution_rad'])} rad "
        f"(∞-norm); OMPL time limit {num(r['timeout_s'])} s per problem. jaxplan's first call (compilation) took "
        f"{num(r['jaxplan_compile_s'])} s and is not in its times. "
        + (f"{r['n_endpoints_within_margin']} of the problems have a start or goal closer than the margin to an obstacle: jaxplan "
           "accepts those endpoints (it asks only for no contact there), OMPL's validity checker rejects them, so OMPL cannot solve them. "
           if r.get("n_endpoints_within_margin") is not None else "")
        + "Path length: Σ‖Δq‖₂ of the final path (after smoothing / simplification). "
        "Every solved path is re-checked densely in native MuJoCo.", "",
        table(["planner", "solved", "median s", "p95 s", "median length rad", "MuJoCo-valid", "detail"], rows), "",
        (f"jaxplan, all {num(b.get('B'))} problems in one `plan_batch` call: {num(b.get('wall_s'))} s wall "
         f"({num(b.get('per_problem_s'))} s per problem; first call {num(b.get('first_s'))} s), success {pct(b.get('success'))}."
         if b else "(jaxplan's one-call batch of all problems was not run: `--no-batch`.)"), "",
        "Ratios jaxplan / peer, measured in this run on the problems both solved (median of each):", "",
        table(["peer", "both solved", "time ratio", "path length ratio", "success ratio"], ratio) if ratio else "(no problem solved by both)",
    ])


def section_04(r: dict[str, Any]) -> str:
    if r.get("skipped"):
        return head(r) + f"Skipped: {r['skipped']}"
    fam = r["rows"] + ([r["overall"]] if r.get("overall") else [])
    rows = [[x["family"], x["problems"], x["valid"], x["solved"], pct(x["success"]), num(x["median_time_s"]), num(x["median_joint_path_length_rad"]),
             ", ".join(f"{k} {v}" for k, v in (x.get("failures") or {}).items()) or "-"] for x in fam]
    return head(r) + "\n".join([
        f"{r['n_problems']} problems (limit {r.get('limit')})"
        + (f", **{r['n_planned']} planned before the run was cut short**" if r.get("n_planned", r["n_problems"]) < r["n_problems"] else "")
        + f", arm `{r['arm']}`, batches of {r['batch']} (one scene per problem); "
        f"time per problem = warm batch wall / batch size; first call (compilation included, the first batch then re-timed warm) {num(r.get('compile_s'))} s; "
        f"successes validated: {r.get('validate')}. Valid = start and goal within limits and collision-free in jaxplan's model; "
        "success is among the valid ones.", "",
        table(["family", "problems", "valid", "solved", "success", "median s", "median length rad", "failures"], rows),
    ])


def _warm_over(r: dict[str, Any]) -> float:
    """05's warm-start overhead: the median over its cache-warm processes (older results: the last process)."""
    if "warm_start_over_s" in r:
        return r["warm_start_over_s"]
    w = r["rows"][-1]
    return w["first_call_s"] - w["second_call_s"]


def _of_runs(r: dict[str, Any], key: str) -> str:
    """' (median of 3: a, b, c s)' where 05 repeated the processes, else ''."""
    v = r.get(key) or []
    return f" (median of {len(v)}: {', '.join(num(x) for x in v)} s)" if len(v) > 1 else ""


def _sizes_05(r: dict[str, Any]) -> list[dict[str, Any]]:
    """05's figures per batch size (older results: one size, at the top level)."""
    return r.get("sizes") or [r]


def section_05(r: dict[str, Any]) -> str:
    sized = "B" in r["rows"][0]
    rows = [([x["B"]] if sized else []) + [x["run"], num(x["first_call_s"]), num(x["second_call_s"]), num(x["import_s"]), num(x["setup_s"]),
                                           num(x["process_wall_s"]), x["cache_files"]] for x in r["rows"]]
    per = [f"B = {z['B']}: cold compile (first − second call of a process without a cache) {num(z['cold_compile_s'])} s"
           f"{_of_runs(z, 'cold_compile_runs_s')}; warm start (first call of a process that finds the persistent cache) "
           f"{num(z['warm_start_first_call_s'])} s, of which {num(_warm_over(z))} s beyond a warm call (loading, tracing)"
           f"{_of_runs(z, 'warm_start_over_runs_s')}, whole process {num(z['warm_start_process_s'])} s." for z in _sizes_05(r)]
    return head(r) + "\n".join([
        f"`plan_batch` (method `{r['method']}`) on table-top problems ({r['problems']}), {len(r['rows'])} fresh processes.", "",
        *[f"- {x}" for x in per], "",
        table((["B"] if sized else []) + ["process", "first call s", "second call s", "import s", "set-up s", "process s", "cache files"], rows),
    ])


def section_07(r: dict[str, Any]) -> str:
    rows = [[num(x["B"]), num(x["first_s"]), num(x["median_s"]), num(x["plans_per_s"]), pct(x["success"]), num(x["busy_s"]),
             pct(x["busy_s"] / x["median_s"]) if x["busy_s"] is not None else "-", num(x["kernels"]),
             ", ".join(f"{k} {v:.2f}" for k, v in x["stage_s"].items())] for x in r["rows"]]
    big = max(r["rows"], key=lambda x: x["B"])
    progs = [[f"`{k}`", num(v), num(n)] for k, v, n in big["programs"]]
    return head(r) + "\n".join([
        (f"`plan_batch` of table-top problems ({r['describe']}); `warm s` the median of {r['repeats']} warm calls, the stages of the "
         "last one; one more call under `jax.profiler`: `busy s` is the union of the device's kernel intervals, and `busy` its "
         "share of a warm call (the rest of the call the device waits for the host). No device streams on a CPU: `-`."), "",
        table(["B", "first s", "warm s", "plans/s", "success", "busy s", "busy", "kernels", "time by stage, s"], rows), "",
        *([f"Device time by program at B = {big['B']} (largest first):", "", table(["program", "device s", "kernels"], progs)] if progs else []),
        *(["", f"Host functions with the most own time in one more warm call at B = {big['B']} (`--host-profile`, cProfile; a "
           "function that waits for the device, such as a program call running a loop or a read-back, holds that wait):", "",
           table(["function", "own s", "cumulative s", "calls"], [[f"`{f}`", num(tt), num(ct), num(nc)] for f, tt, ct, nc in host[:15]])]
          if (host := big.get("host_profile")) else []),
    ])


def section_17(r: dict[str, Any]) -> str:
    rows = [[x["extensions"], x["rows_per_pass"], pct(x["solved"]), num(x["passes_median"]), num(x["passes_median_solved"]), num(x["passes_p90"]),
             num(x["batch_median_s"]), num(x["batch_first_s"]), num(x["tree_pass_ms"]), num(_ms(x["plan_latency_s"]["median"])),
             num(_ms(x["plan_latency_s"]["p95"])), pct(x["plan_solved"])] for x in r["rows"]]
    return head(r) + "\n".join([
        f"`rrt_batch` with the planner's IRRT program on {r['rows'][0]['problems']} table-top problems ({r['scenes']} scenes × "
        f"{r['per_scene']}, 20 spheres; arm {r['arm_source']}), K samples extended per pass (`RRTConfig.extensions`), "
        f"{r['rows'][0].get('max_iters', 1500):,} passes; "
        "warm batch wall time (median of the repeats) apart from the first call; one tree's warm time per pass; `plan` with the IRRT "
        "and fallback stages at K on the first problems, one at a time, each planned once untimed and then timed.", "",
        table(["K", "rows a pass", "solved", "passes median", "median of solved", "p90", "batch s", "first call s", "ms a pass (1 tree)",
               "plan median ms", "plan p95 ms", "plan solved"], rows),
    ])


def _ms(x: float | None) -> float | None:
    return None if x is None else 1e3 * x


SECTIONS = {"01_collision_throughput": section_01, "02_planning": section_02, "03_peers": section_03, "04_mbm": section_04,
            "05_cold_warm": section_05, "07_profile": section_07, "17_rrt_extensions": section_17}


# ---------------------------------------------------------------------------------------------
# Targets.


def _get(results, name, gpu):
    return [r for r in results if r["experiment"] == name and is_gpu(r) == gpu]


def _newest(pairs):
    """The (row, result) pairs of the most recently measured result: a GPU target is judged on the
    newest code that ran on a GPU, not on the best of every session (results that recorded no date count as oldest)."""
    last = max((r.get("measured_at") or "" for _, r in pairs), default="")
    return [(x, r) for x, r in pairs if (r.get("measured_at") or "") == last]


def targets(results: list[dict[str, Any]]) -> list[list[str]]:
    """Rows: target, measured, where, verdict (met / not met / not measured)."""
    out = []

    def add(target, value, where, ok):
        out.append([target, value, where, "not measured" if ok is None else ("**met**" if ok else "not met")])

    # GPU planning throughput, tabletop20, success no lower than the CPU run's.
    cpu_tt = [x for r in _get(results, "02_planning", False) for x in r["rows"] if x["set"] == "tabletop20"]
    cpu_success = max(cpu_tt, key=lambda x: x["B"])["success"] if cpu_tt else None
    g = _newest([(x, r) for r in _get(results, "02_planning", True) for x in r["rows"] if x["set"] == "tabletop20"])
    if g:
        x, r = max(g, key=lambda t: t[0]["B"])
        ok = x["plans_per_s"] >= 40_000 and (cpu_success is None or x["success"] >= cpu_success)
        add("GPU `plan_batch`, full batch, tabletop20: ≥ 40,000 plans/s, success ≥ CPU's",
            f"{num(x['plans_per_s'])} plans/s at B = {num(x['B'])}, success {pct(x['success'])} (CPU {pct(cpu_success)})", where(r, row=x), ok)
    else:
        add("GPU `plan_batch`, full batch, tabletop20: ≥ 40,000 plans/s, success ≥ CPU's", "-", "-", None)
    lat_g = _newest([(x, r) for r in _get(results, "02_planning", True) for x in r.get("latency", []) if x["set"] == "tabletop20"])
    if lat_g:
        x, r = lat_g[0]
        add("GPU single problem: median ≤ 10 ms", f"{ms(x['median_s'])} (p95 {ms(x['p95_s'])}), tabletop20", where(r, row=x), x["median_s"] <= 0.010)
    else:
        add("GPU single problem: median ≤ 10 ms", "-", "-", None)
    c = _newest([(x, r) for r in _get(results, "01_collision_throughput", True) for x in r["rows"]
                 if x["obstacles"] == 20 and r.get("n_spheres") == 40])
    if c:
        rate = lambda x: max(x["configs_per_s"], x.get("streamed_configs_per_s") or 0.0)
        x, r = max(c, key=lambda t: rate(t[0]))
        stream = f"{num(x['streamed_configs_per_s'])} configs/s streamed, " if x.get("streamed_configs_per_s") else ""
        add("GPU collision checking, 40-sphere UR5 vs 20 obstacles: ≥ 2·10⁹ configs/s",
            f"{stream}{num(x['configs_per_s'])} configs/s a waited-for call, at batch {num(x['batch'])}, "
            f"`{x.get('check', 'clearance')}` ({pct(x.get('roofline_fraction'))} of FP32 peak)", where(r),
            rate(x) >= 2e9)
    else:
        add("GPU collision checking, 40-sphere UR5 vs 20 obstacles: ≥ 2·10⁹ configs/s", "-", "-", None)
    lat_c = sorted(((x, r) for r in _get(results, "02_planning", False) for x in r.get("latency", [])), key=lambda t: t[0]["n"])
    if lat_c:
        best = {x["set"]: ms(x["median_s"]) for x, _ in lat_c}
        x, r = min(lat_c, key=lambda t: t[0]["median_s"])
        add("CPU single problem: median ≤ 5 ms warm", ", ".join(f"{k} {v}" for k, v in best.items()), where(r, r["device"] + f" ({r['cpu_count']} cores)", row=x),
            x["median_s"] <= 0.005)
    else:
        add("CPU single problem: median ≤ 5 ms warm", "-", "-", None)
    b256 = [(x, r) for r in _get(results, "02_planning", False) for x in r["rows"] if x["B"] == 256]
    if b256:
        add("CPU batch of 256: ≥ 1,000 plans/s", ", ".join(f"{x['set']} {num(x['plans_per_s'])}/s" for x, _ in b256), where(b256[0][1], row=b256[0][0]),
            all(x["plans_per_s"] >= 1000 for x, _ in b256))
    else:
        big = [(x, r) for r in _get(results, "02_planning", False) for x in r["rows"]]
        if big:
            x, r = max(big, key=lambda t: t[0]["B"])
            add("CPU batch of 256: ≥ 1,000 plans/s", f"B = 256 not run; largest B = {x['B']}: {num(x['plans_per_s'])} plans/s ({x['set']})",
                where(r), None)
        else:
            add("CPU batch of 256: ≥ 1,000 plans/s", "-", "-", None)
    peers = [(r["ratios"]["ompl"], r) for r in results if r["experiment"] == "03_peers" and "ompl" in r.get("ratios", {})]
    if peers:
        v, r = peers[0]
        add("Median joint-space path length ≤ OMPL RRTConnect + simplifier", f"jaxplan / OMPL = {num(v['path_length'])} on {v['common_solved']} "
            "problems both solved", where(r), v["path_length"] <= 1.0)
    else:
        add("Median joint-space path length ≤ OMPL RRTConnect + simplifier", "-", "-", None)
    cw = _get(results, "05_cold_warm", False)
    if cw:
        r = cw[0]
        zs, research = _sizes_05(r), r["method"] == "research"
        runs = lambda z, key: _of_runs(z, key) if len(zs) == 1 else ""  # several sizes: their medians only
        add("CPU cold compile of `plan_batch` ≤ 30 s", "; ".join(f"{num(z['cold_compile_s'])} s at B = {z['B']}{runs(z, 'cold_compile_runs_s')}"
                                                                for z in zs) + f" (method {r['method']})", where(r),
            all(z["cold_compile_s"] <= 30 for z in zs) if research else None)
        add("Warm start with the persistent cache ≤ 3 s", "; ".join(
            f"B = {z['B']}: first call {num(z['warm_start_first_call_s'])} s, of which load/trace {num(_warm_over(z))} s "
            f"beyond planning{runs(z, 'warm_start_over_runs_s')}; process {num(z['warm_start_process_s'])} s" for z in zs), where(r),
            all(_warm_over(z) <= 3 for z in zs) if research else None)
    else:
        add("CPU cold compile of `plan_batch` ≤ 30 s", "-", "-", None)
        add("Warm start with the persistent cache ≤ 3 s", "-", "-", None)
    return out


# ---------------------------------------------------------------------------------------------


def build(results: list[dict[str, Any]], log_text: str | None = None, sources: list[str] | None = None) -> str:
    """The whole BENCHMARKS.md text."""
    lines = [
        "# jaxplan benchmarks",
        "",
        f"Written by `python experiments/write_benchmarks.py` from the JSON outputs in {', '.join(f'`{s}`' for s in sources or [])} "
        f"on {datetime.date.today().isoformat()}; every number below comes from those files. Re-run the scripts (`jaxplan bench`, "
        "or `experiments/device_suite.sh` on the GPU device) and this script to refresh it.",
        "",
        "## Targets of issue 5",
        "",
        "Each verdict is computed from the measurements beside it; a target whose measurement is missing reads *not measured*.",
        "",
        table(["target", "measured", "where", "verdict"], targets(results)),
        "",
        "How to read: compile time is always apart from run time; a *contended* CPU run shared its 2 cores with other jobs, so its "
        "times are upper bounds. Table-top problems (`scenes.tabletop`): a table in front of the arm and random spheres above it; start "
        "and goal collision-free within the joint limits with the hand among the obstacles, at least 1 rad apart (Euclidean joint-space "
        "norm), the straight joint-space motion between them penetrating an obstacle, so none is trivial. Path lengths are joint-space "
        "Σ‖Δq‖₂ (rad) of the final paths.",
        "",
    ]
    for name, title in SCRIPTS.items():
        rs = [r for r in results if r["experiment"] == name]
        lines += [f"## {name[:2]}. {title}", ""]
        if not rs:
            lines += [f"Not run yet: `python experiments/{name}.py`.", ""]
        for r in rs:
            if len(rs) > 1:
                lines += [f"### {r.get('device', '?')} (`{os.path.relpath(os.path.dirname(r['_path']))}`)", ""]
            lines += [SECTIONS[name](r), ""]
    if log_text:
        lines += ["## Optimisation log", "", log_text.strip(), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--results", nargs="+", default=["experiments/results"], help="folders of NN_*.json outputs")
    p.add_argument("--out", default="BENCHMARKS.md")
    p.add_argument("--log", default="experiments/optimisation_log.md", help="optional markdown file: the optimisation log, included as is")
    args = p.parse_args(argv)
    results = load_results(args.results)
    if not results:
        print(f"write_benchmarks: no NN_*.json outputs under {args.results}", file=sys.stderr)
        return 1
    log = None
    if args.log and os.path.exists(args.log):
        with open(args.log) as f:
            log = f.read()
    text = build(results, log, args.results)
    from jaxplan.scene import atomic_write_text

    atomic_write_text(args.out, text)
    print(f"wrote {args.out} from {len(results)} outputs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
