"""Writes RESULTS.md: every experiment of the paper's §IV (scripts 11–16) beside the paper's own numbers.

Reads ``<results>/NN_name.json`` (written by ``experiments/NN_name.py``), copies each figure to
``docs/figures/`` and writes ``RESULTS.md``: per experiment the command that produced it, the
machine, the size actually run, a table with the paper's numbers beside ours, the figure and a
sentence on where and why they differ. Every number comes from the JSON files or from the paper
constants below (each cites its figure or table); none is typed into RESULTS.md by hand. An
experiment whose JSON is missing gets a "not run" section.

  python experiments/write_results.py                            # experiments/results -> RESULTS.md
  python experiments/write_results.py --results DIR --md FILE --figures DIR
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import shutil
import sys
from typing import Any

# ---------------------------------------------------------------------------------------------
# The paper's numbers (seed paper, §IV). Each constant cites the figure or table it comes from.

#: Fig. 12 (§IV.B) gives no numbers, only: IRRT's path "tends to be a straight line", the research
#: method's "is a straight line connecting the start points".
PAPER_FIG12 = {"IRRT": "tends to a straight line", "research": "a straight line"}

#: Fig. 14 (§IV.B text): path length (m) and running time (s) per start group a, b, c. IAPF and
#: reference [21] have no numbers ("significantly exceeded the research methods").
PAPER_FIG14 = {
    "a": {"IRRT": {"length_m": 6.90955, "time_s": 6.985}, "research": {"length_m": 5.63440, "time_s": 5.162}},
    "b": {"IRRT": {"length_m": 6.86140, "time_s": 6.928}, "research": {"length_m": 6.58698, "time_s": 6.018}},
    "c": {"IRRT": {"length_m": 7.21772, "time_s": 7.382}, "research": {"length_m": 6.02576, "time_s": 5.836}},
}

#: Fig. 15 (§IV.B text): joints at step 97, the desired joint angles, and the tool's x, y, z range (m).
PAPER_FIG15 = {"steps": 97, "final_q": [1.29, 0.82, 0.0, -2.76, -0.57, 0.08], "goal_q": [1.3, 0.8, 0.0, -2.8, -0.6, -0.1],
               "ee_range_m": [-1.5, 2.0]}

#: Fig. 16 (§IV.B text): search time (s) and generated nodes per obstacle ratio, A* vs the research method.
PAPER_FIG16 = {
    0.15: {"A* alone": {"time_s": 3.275, "nodes": 288}, "research": {"time_s": 0.739, "nodes": 32}},
    0.25: {"A* alone": {"time_s": 5.943, "nodes": 464}, "research": {"time_s": 1.106, "nodes": 48}},
    0.35: {"A* alone": {"time_s": 4.903, "nodes": 368}, "research": {"time_s": 1.229, "nodes": 47}},
}

#: Table 3: picking accuracy (%) per fruit family; columns IRRT, IAPF, reference [21] (= classic APF), research.
PAPER_TABLE3 = {
    "peach": {"IRRT": 86.0, "IAPF": 74.0, "classic APF [21]": 92.0, "research": 96.0},
    "banana": {"IRRT": 78.0, "IAPF": 84.0, "classic APF [21]": 86.0, "research": 98.0},
    "apricot": {"IRRT": 90.0, "IAPF": 78.0, "classic APF [21]": 66.0, "research": 94.0},
    "apple": {"IRRT": 62.0, "IAPF": 94.0, "classic APF [21]": 82.0, "research": 98.0},
    "lychee": {"IRRT": 90.0, "IAPF": 68.0, "classic APF [21]": 90.0, "research": 94.0},
    "average": {"IRRT": 81.2, "IAPF": 79.6, "classic APF [21]": 83.2, "research": 96.0},
}

#: Fig. 10 (§IV.A text): iteration after which the loss is stable and its minimum (a); iteration at which
#: the fitness curve flattens (b). The research method's (a) values are not given in the text.
PAPER_FIG10 = {
    "IRRT": {"stable_iter": 60, "min_loss": 0.0121, "fitness_iter": 25},
    "classic APF [21]": {"stable_iter": 80, "min_loss": 0.0125},
    "IAPF": {"stable_iter": 90, "min_loss": 0.0128},
    "research": {"fitness_iter": 20},
}

#: Fig. 11 (§IV.A text): MAPE (%) of each planner on data sets A and B when the research method's MAPE reaches ~0.
PAPER_FIG11 = {
    "A": {"iteration": 45, "research": 0.0, "IAPF": 0.052, "IRRT": 0.108, "classic APF [21]": 0.218},
    "B": {"iteration": 35, "research": 0.0, "IAPF": 0.078, "IRRT": 0.112, "classic APF [21]": 0.123},
}

PLANNERS = ("IRRT", "IAPF", "classic APF [21]", "research")
EXPERIMENTS = ("11_barrier_free", "12_start_positions", "13_joint_trends", "14_astar_vs_hybrid", "15_fruit_families", "16_convergence")
TITLES = {
    "11_barrier_free": "Fig. 12 — barrier-free planning",
    "12_start_positions": "Fig. 13–14 — three start positions in an orchard",
    "13_joint_trends": "Fig. 15 — joint-angle trends of one plan",
    "14_astar_vs_hybrid": "Fig. 16 — A* alone vs the hybrid at obstacle ratios 0.15 / 0.25 / 0.35",
    "15_fruit_families": "Table 3 — success per fruit family",
    "16_convergence": "Fig. 10–11 — convergence and path-length MAPE",
}


# ---------------------------------------------------------------------------------------------
# Formatting.


def f(x: Any, nd: int = 2, unit: str = "") -> str:
    """A number with ``nd`` decimals (``–`` for None/NaN)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:.{nd}f}{unit}"


def g(x: Any) -> str:
    """A paper constant with all its printed digits (``–`` for None)."""
    return "–" if x is None else f"{x:g}"


def pct(x: Any, nd: int = 0) -> str:
    """A fraction as a percentage."""
    return "–" if x is None else f"{100 * x:.{nd}f} %"


def table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def machine_line(d: dict) -> str:
    m = d.get("machine", {})
    return (f"{m.get('cpu', '?')}, {m.get('cpu_count', '?')} cores (shared; 1-min load {f(m.get('load_avg_1min'), 1)} at the start), "
            f"JAX {m.get('jax', '?')} on {m.get('device', '?')}; wall time {f(d.get('total_s'), 0)} s")


def _ratio(a, b):
    return None if a is None or b in (None, 0) else a / b


# ---------------------------------------------------------------------------------------------
# One section per experiment: (size line, table, sentence).


def sec_11(d: dict) -> tuple[str, str, str]:
    rows = [[r["method"], PAPER_FIG12.get(r["method"], "–"), pct(r["success_rate"]), f(r["mean_ee_path_length_m"], 3),
             f(r["mean_straight_ee_m"], 3), f(r["mean_ee_ratio"], 3), f(r["median_ee_ratio"], 3), f(r["mean_joint_ratio"], 3)]
            for r in d["rows"]]
    t = table(["planner", "paper (Fig. 12)", "success", "tool path (m)", "straight line (m)", "tool / straight (mean)",
               "tool / straight (median)", "joint path / ‖Δq‖ (mean)"], rows)
    by = {r["method"]: r for r in d["rows"]}
    res, irrt = by.get("research", {}), by.get("IRRT", {})
    rj, ij = res.get("mean_joint_ratio"), irrt.get("mean_joint_ratio")
    re_, ie = res.get("mean_ee_ratio"), irrt.get("mean_ee_ratio")
    shorter = "research" if (re_ or 9e9) < (ie or 9e9) else "IRRT"
    s = (f"The paper shows no numbers, only straight-looking Cartesian paths. Ours: no planner's tool path is straight — "
         f"the research method's is {f(re_, 3)}× the straight tool line and IRRT's {f(ie, 3)}×, so the {shorter} path is "
         f"the shorter one in the workspace. In joint space IRRT's path is {f(ij, 3)}× the straight segment (its goal "
         f"bias and the straight connection to the goal it tries after each new node keep it near the segment, and a "
         f"straight joint segment maps to a curved tool path), the research method's {f(rj, 3)}× (APF follows the steepest descent of the workspace "
         f"potential over single-joint moves and the goal step, which pulls the tool towards the goal rather than "
         f"moving along the joint segment). The paper plans in the Cartesian workspace, we in joint space, which is "
         f"where the two differ.")
    return f"{d['n_problems']} problems in one obstacle-free scene ({d['n_obstacles']} obstacles: ground plane only)", t, s


def sec_12(d: dict) -> tuple[str, str, str]:
    rows = []
    for r in d["rows"]:
        pp = PAPER_FIG14.get(r["start"], {}).get(r["planner"], {})
        st = r.get("stages", {})
        rows.append([r["start"], r["planner"], g(pp.get("length_m")), f(r["mean_ee_path_length_m"], 3), g(pp.get("time_s")),
                     f(r["mean_execution_time_s"], 2), f"{pct(r['success_rate'])} of {r['n']}",
                     " / ".join(str(st.get(k, 0)) for k in ("0", "1", "2"))])
    t = table(["start", "planner", "paper length (m)", "ours tool path (m, mean over successes)", "paper time (s)",
               "ours execution time (s)", "success", "solved by APF / APF+A* / IRRT"], rows)
    get = lambda g, p, k: next((r[k] for r in d["rows"] if r["start"] == g and r["planner"] == p), None)
    ours = [_ratio(get(k, "research", "mean_ee_path_length_m"), get(k, "IRRT", "mean_ee_path_length_m")) for k in "abc"]
    paper = [PAPER_FIG14[k]["research"]["length_m"] / PAPER_FIG14[k]["IRRT"]["length_m"] for k in "abc"]
    res = [r for r in d["rows"] if r["planner"] == "research" and "stages" in r]
    n_irrt, n_all = sum(r["stages"]["2"] for r in res), sum(r["n"] for r in res)
    irrt_note = (f" The research method handed {n_irrt} of its {n_all} problems to its IRRT fallback (APF with its A* escapes "
                 f"did not reach the goal); there its path is IRRT's (same key), "
                 f"which is why the two lengths are close.") if res else ""
    lens = [v[k]["length_m"] for v in PAPER_FIG14.values() for k in v]
    ours_len = [r["mean_ee_path_length_m"] for r in d["rows"] if r["mean_ee_path_length_m"] is not None]
    s = (f"The paper's lengths ({f(min(lens), 1)}–{f(max(lens), 1)} m) and times are those of a field robot whose motion "
         f"to the fruit includes the platform; ours are tool paths of the arm alone within its reach "
         f"({f(min(ours_len, default=None), 2)}–{f(max(ours_len, default=None), 2)} m), so the absolute numbers are not "
         f"comparable. The comparable quantity is the research/IRRT length ratio: paper {', '.join(f(x, 2) for x in paper)} "
         f"for a, b, c, ours {', '.join(f(x, 2) for x in ours)}." + irrt_note)
    return f"1 apple scene (obstacle ratio {f(d.get('obstacle_ratio'), 3)}), 3 starts × {d['n_goals']} goals × 4 planners", t, s


def sec_13(d: dict) -> tuple[str, str, str]:
    rr = {r["plan"]: r for r in d["rows"]}
    cols = [("paper_arm", "ours: paper arm, no obstacles"), ("orchard", "ours: orchard UR5, apple scene")]
    cols = [c for c in cols if c[0] in rr]
    q = lambda v: "{" + ", ".join(f(x, 2) for x in v) + "}"
    rng = lambda r: f"[{f(min(r['ee_min_m']), 2)}, {f(max(r['ee_max_m']), 2)}]"
    rows = [
        ["steps to the goal", str(PAPER_FIG15["steps"])] + [str(rr[c]["steps"]) for c, _ in cols],
        ["goal joint angles (rad)", q(PAPER_FIG15["goal_q"])] + [q(rr[c]["goal_q"]) for c, _ in cols],
        ["final joint angles (rad)", q(PAPER_FIG15["final_q"])] + [q(rr[c]["final_q"]) for c, _ in cols],
        ["largest final joint error (rad)", f(max(abs(a - b) for a, b in zip(PAPER_FIG15["final_q"], PAPER_FIG15["goal_q"])), 2)]
        + [f(rr[c]["max_final_error_rad"], 3) for c, _ in cols],
        ["tool x, y, z range (m)", f"[{f(PAPER_FIG15['ee_range_m'][0], 1)}, {f(PAPER_FIG15['ee_range_m'][1], 1)}]"] + [rng(rr[c]) for c, _ in cols],
        ["success (MuJoCo-validated)", "–"] + [str(rr[c]["success"]) for c, _ in cols],
    ]
    t = table(["quantity", "paper (Fig. 15)"] + [n for _, n in cols], rows)
    pa = rr.get("paper_arm", {})
    err = [abs(a - b) for a, b in zip(PAPER_FIG15["final_q"], PAPER_FIG15["goal_q"])]
    j = max(range(len(err)), key=lambda i: err[i])
    lo, hi = PAPER_FIG15["ee_range_m"]
    span = [max(r["ee_max_m"]) - min(r["ee_min_m"]) for r in rr.values()]
    qa = pa.get("q", [])
    jump = max((abs(b - a) for p0, p1 in itertools.pairwise(qa) for a, b in zip(p0, p1)), default=None)
    s = (f"With the paper's arm and its goal angles our plan takes {pa.get('steps', '–')} steps (the paper: "
         f"{PAPER_FIG15['steps']}; the count depends on the step size δ, which the paper does not give) and ends on "
         f"the goal (error {f(pa.get('max_final_error_rad'), 3)} rad) because the pipeline connects the last stretch, "
         f"densely checked, once the tool is inside the goal range d1 (so the last step is long: up to {f(jump, 2)} rad on "
         f"one joint), where the paper stops inside an \"effective range\" (its joint {j + 1} ends {f(err[j], 2)} rad off); "
         f"our tool coordinates span at most {f(max(span, default=None), 2)} m, inside the paper's [{f(lo, 1)}, {f(hi, 1)}] m band.")
    return "one plan per row (research method, raw steps before smoothing)", t, s


def sec_14(d: dict) -> tuple[str, str, str]:
    rows = []
    for r in d["rows"]:
        pp = PAPER_FIG16.get(r["ratio"], PAPER_FIG16.get(round(r["ratio"], 2), {}))
        for name, m in r["methods"].items():
            p = pp.get(name, {})
            rows.append([f"{r['ratio']:.2f} ({f(r['measured_ratio'], 3)})", name, f(p.get("time_s"), 3),
                         f"{f(m['latency_mean_s'], 3)} (n={m['latency_n']})", str(p.get("nodes", "–")), f(m["mean_nodes"], 1),
                         f(m["mean_nodes_escaping"], 1) + f" ({m['n_escaping']})", f"{pct(m['success_rate'])} of {m['n']}"])
    t = table(["obstacle ratio (measured)", "planner", "paper time (s)", "ours time, B=1 (s)", "paper nodes", "ours nodes (mean, all)",
               "ours nodes (mean over problems with an escape)", "ours success"], rows)
    a_nodes = d["astar_config"]["max_nodes"]
    a_succ = [r["methods"]["A* alone"]["success_rate"] for r in d["rows"]]
    esc = [r["methods"]["research"]["n_escaping"] / max(1, r["methods"]["research"]["n"]) for r in d["rows"]]
    esc_nodes = [r["methods"]["research"]["mean_nodes_escaping"] for r in d["rows"]]
    by_irrt = [r["methods"]["research"]["stages"]["2"] for r in d["rows"]]
    pn = [v["research"]["nodes"] for v in PAPER_FIG16.values()]
    ratio_t = [_ratio(r["methods"]["research"]["latency_mean_s"], r["methods"]["A* alone"]["latency_mean_s"]) for r in d["rows"]]
    s = (f"Ours keeps the paper's direction — the hybrid needs a fraction of A*'s time (research/A* time ratio "
         f"{', '.join(f(x, 2) for x in ratio_t)} against the paper's "
         f"{', '.join(f(PAPER_FIG16[k]['research']['time_s'] / PAPER_FIG16[k]['A* alone']['time_s'], 2) for k in PAPER_FIG16)}) — "
         f"but A* alone searches a 6-D joint-space lattice ({d['astar_config']['step']} rad) rather than the paper's grid, and "
         f"within its {a_nodes}-node budget it solves {', '.join(pct(x) for x in a_succ)} of the problems, so its node count is "
         f"the budget, not the paper's few hundred. Only {', '.join(pct(x) for x in esc)} of the hybrid's problems needed an "
         f"A* escape (APF alone reaches the goal in the rest), so its mean node count differs from the paper's "
         f"{min(pn)}–{max(pn)}; over the problems that did escape it is {', '.join(f(x, 0) for x in esc_nodes)}, and "
         f"{', '.join(str(x) for x in by_irrt)} problems were finished by the IRRT fallback (the escape's A* in 6-D "
         f"joint space also runs out of its budget); the paper reports no such fallback.")
    n = [r["n_scenes"] for r in d["rows"]]
    size = (", ".join(f"{c} scenes at ratio {r['ratio']:.2f}" for c, r in zip(n, d["rows"])) + " (one problem each); "
            f"latency on the first {d['timed_per_ratio']} per ratio, planned alone (B = 1, compile excluded)")
    req = d.get("scenes_requested")
    if req and (len(n) < len(PAPER_FIG16) or min(n) < req):
        size += f" — requested {req} scenes at each of {len(PAPER_FIG16)} ratios; the run was cut short by the time budget"
    return size, t, s


def sec_15(d: dict) -> tuple[str, str, str]:
    fams = [k for k in PAPER_TABLE3 if k != "average"]
    done = {r["family"]: r for r in d["rows"]}
    rows = []
    for fam in fams:
        r = done.get(fam)
        cells = [fam, str(r["n_problems"]) if r else "not run"]
        for name in PLANNERS:
            cells += [f(PAPER_TABLE3[fam][name], 1), f(100 * r["planners"][name]["success_rate"], 1) if r else "–"]
        rows.append(cells)
    av = d.get("average", {})
    rows.append([f"average ({len(done)} of {len(fams)} families run)", str(sum(r["n_problems"] for r in d["rows"]))]
                + [c for name in PLANNERS for c in (f(PAPER_TABLE3["average"][name], 1), f(100 * av[name], 1) if name in av else "–")])
    t = table(["family", "n"] + [c for name in PLANNERS for c in (f"{name} paper %", f"{name} ours %")], rows)
    n_req = d.get("problems_requested")
    n_run = [r["n_problems"] for r in d["rows"]]
    best = {name: av.get(name) for name in PLANNERS}
    hi = max((v for v in best.values() if v is not None), default=None)
    top = [n for n in PLANNERS if hi is not None and best[n] == hi]
    worst = sorted(d["rows"], key=lambda r: r["planners"]["classic APF [21]"]["success_rate"])[:2]
    rs, ir = best.get("research"), best.get("IRRT")
    cmp_ = "–" if rs is None or ir is None else ("matches" if abs(rs - ir) < 1e-9 else "exceeds" if rs > ir else "falls below")
    low = ", ".join(f"{r['family']} {pct(r['planners']['classic APF [21]']['success_rate'])}" for r in worst)
    s = (f"Success = a MuJoCo-validated collision-free path (the paper's \"picking accuracy\" includes grasping, which we do "
         f"not model). Ours on average over the families run: research {pct(best['research'], 1)}, IRRT "
         f"{pct(best['IRRT'], 1)}, IAPF {pct(best['IAPF'], 1)}, classic APF {pct(best['classic APF [21]'], 1)} (highest: "
         f"{' and '.join(top)}; the paper's: research). The research method's IRRT fallback catches what APF and the A* "
         f"escape miss, so its rate {cmp_} IRRT's; classic APF has no escape and fails wherever the field traps the arm "
         f"(lowest: {low}). "
         f"Our families differ from the paper's orchards in geometry only (the generator's fruit size, clusters and "
         f"foliage), so the per-family spread is ours, not the paper's.")
    size = (", ".join(f"{r['n_problems']} {r['family']}" for r in d["rows"]) + f" problems (requested {n_req} per family), "
            f"obstacle ratio {d['ratio']}"
            + (f", goals {100 * d['standoff']:.0f} cm short of the fruit centre along the approach (pre-grasp)" if d.get("standoff") else ""))
    if n_req and (len(n_run) < len(fams) or min(n_run, default=0) < n_req):
        size += " — the run was cut short by the time budget; the table holds the rounds that finished"
    return size, t, s


def sec_16(d: dict) -> tuple[str, str, str]:
    conv = [r for r in d["rows"] if r["set"] == "A"]
    rows = [[r["planner"], str(PAPER_FIG10.get(r["planner"], {}).get("stable_iter", "–")), f(PAPER_FIG10.get(r["planner"], {}).get("min_loss"), 4),
             f(r["median_converged_iter"], 0), f(r["median_final_potential"], 4), f(r["median_iterations"], 0)] for r in conv]
    t1 = table(["planner", "paper: stable after iteration", "paper: min loss", "ours: median iterations to 1 cm",
                "ours: median final potential U", "ours: median iterations used (set A)"], rows)
    rows = []
    for r in d["rows"]:
        p = PAPER_FIG11[r["set"]]
        rows.append([r["set"], r["planner"], f"{g(p[r['planner']])} (at iteration {p['iteration']})", f(r["final_mape_pct"], 2),
                     pct(r["success_rate"]), pct(r["long_success_rate"])])
    t2 = table(["set", "planner", "paper MAPE %", "ours MAPE % (default budget)", "ours success (default)", "ours success (long budget)"], rows)
    by = {(r["set"], r["planner"]): r for r in d["rows"]}
    top = max(v[n] for v in PAPER_FIG11.values() for n in PLANNERS)
    ours = [r["final_mape_pct"] for r in d["rows"] if r["final_mape_pct"] is not None]
    verdict = "stay above" if ours and min(ours) > top else "are mostly above" if ours and sorted(ours)[len(ours) // 2] > top else "are comparable to"
    s = ("The paper does not define its loss, fitness or MAPE for a planner; we measure the potential and tool distance "
         "along each planner's iterations and the MAPE of the (raw, unsmoothed) tool path length against the shortest "
         "path any planner found at the default or the long budget. "
         "Our MAPEs at the default budget (set A: " + ", ".join(f"{n} {f(by.get(('A', n), {}).get('final_mape_pct'), 2)} %" for n in PLANNERS)
         + "; set B: " + ", ".join(f"{n} {f(by.get(('B', n), {}).get('final_mape_pct'), 2)} %" for n in PLANNERS)
         + f") {verdict} the paper's values, which reach " + g(top) + " % at most: a planner's MAPE is 0 only where its path is the best any planner found, and the planners take "
         "different routes (APF descends the field, IRRT follows its random tree), so no one of them is best on every problem.")
    size = f"sets A / B: {d['n_problems']['A']} / {d['n_problems']['B']} problems (obstacle ratio {d['sets']['A']} / {d['sets']['B']})"
    return size, t1 + "\n\n" + t2, s


SECTIONS = {"11_barrier_free": sec_11, "12_start_positions": sec_12, "13_joint_trends": sec_13, "14_astar_vs_hybrid": sec_14,
            "15_fruit_families": sec_15, "16_convergence": sec_16}


def build(results: str, figures: str, md_dir: str) -> str:
    """The text of RESULTS.md from the JSON files in ``results``; copies the figures into ``figures``."""
    os.makedirs(figures, exist_ok=True)
    parts = ["# Results: the paper's §IV experiments reproduced with jaxplan", "",
             ("Written by `python experiments/write_results.py` from the JSON that `experiments/11_…16_*.py` write; "
              "the paper's numbers are constants in that script, each citing its figure or table. Successes are "
              "validated with MuJoCo (native `mj_collision`, dense) unless a section says otherwise. The paper's "
              "\"reference [21]\" column is played by classic APF (eq. 7–8, no escape)."), ""]
    for name in EXPERIMENTS:
        parts += [f"## {TITLES[name]}", ""]
        path = os.path.join(results, f"{name}.json")
        if not os.path.exists(path):
            parts += [f"Not run: `{path}` is missing (run `python experiments/{name}.py`).", ""]
            continue
        with open(path) as fh:
            d = json.load(fh)
        size, tab, sentence = SECTIONS[name](d)
        parts += [f"- Command: `{d.get('command', f'python experiments/{name}.py')}`", f"- Machine: {machine_line(d)}",
                  f"- Size: {size}", "", tab, ""]
        for fig in d.get("figures", []):
            src = os.path.join(results, os.path.basename(fig))
            if os.path.exists(src):
                dst = os.path.join(figures, os.path.basename(fig))
                shutil.copyfile(src, dst)
                parts += [f"![{os.path.basename(fig)}]({os.path.relpath(dst, md_dir)})", ""]
        parts += [f"**Where and why ours differ.** {sentence}", ""]
    return "\n".join(parts)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--results", default="experiments/results")
    p.add_argument("--md", default="RESULTS.md")
    p.add_argument("--figures", default="docs/figures")
    args = p.parse_args(argv)
    from jaxplan.scene import atomic_write_text

    text = build(args.results, args.figures, os.path.dirname(os.path.abspath(args.md)))
    atomic_write_text(args.md, text)
    print(f"wrote {args.md}")
    return {"md": args.md, "text": text}


if __name__ == "__main__":
    main(sys.argv[1:])
