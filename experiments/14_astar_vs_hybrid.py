"""Fig. 16 of the paper: search time and expanded nodes of joint-space A* alone vs the research hybrid.

At obstacle ratios 0.15 / 0.25 / 0.35, ``--scenes`` orchard scenes each with one picking problem
(random start near the ready pose, IK goal at a pick target). Two planners on identical problems:

* ``astar`` — A* alone over the whole problem (``jp.batch.for_method("astar")``: 0.2 rad lattice,
  4000-node budget), its ``astar_nodes`` = nodes popped from the Open table;
* ``research`` — APF + A* escape + IRRT fallback; its ``astar_nodes`` = nodes of its A* escapes only.

Two time measurements, both reported:

* **latency** (the figure's "search time") — each of the first ``--timed`` problems per ratio planned
  alone (B = 1, no validation), compilation excluded: A* alone after a warm-up problem (its only
  compiled shapes are the row buckets), the research method on each problem twice, timing the second
  run (its later stages compile on first use). ``stats["planning_time"]``: wall time from the call's
  start until the planner had its path (or gave up);
* **batch wall / B** — all problems of a ratio in one ``plan_batch`` call (one scene per problem),
  compilation included, so only a rough throughput figure.

Nodes and success rates come from the batched runs, whose successes are validated with MuJoCo
(native); A* is deterministic per problem, so batching does not change its nodes.

  python experiments/14_astar_vs_hybrid.py               # 3 ratios x 50 scenes
  python experiments/14_astar_vs_hybrid.py --small       # smoke test
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C
from write_results import PAPER_FIG16

import jaxplan as jp

NAME = "14_astar_vs_hybrid"
RATIOS = (0.15, 0.25, 0.35)
METHODS = {"A* alone": "astar", "research": "research"}

PAPER = PAPER_FIG16  # the paper's numbers live in write_results.py, with their citations


def _summary(r: dict, lat: dict | None) -> dict:
    ok = r["success"]
    nodes = r["astar_nodes"].astype(float)
    esc = r["escapes"] > 0
    return {
        "n": len(ok), "success_rate": float(ok.mean()),
        "mean_nodes": float(nodes.mean()), "median_nodes": float(np.median(nodes)),
        "mean_nodes_success": C.nanmean(nodes[ok]), "mean_nodes_escaping": C.nanmean(nodes[esc]),
        "n_escaping": int(esc.sum()), "stages": {str(s): int((r["stage"] == s).sum()) for s in (-1, 0, 1, 2)},
        "batch_wall_per_problem_s": r["batch_s"] / len(ok),
        "latency_mean_s": None if lat is None else C.nanmean(lat["planning_time"]),
        "latency_median_s": None if lat is None else C.nanmedian(lat["planning_time"]),
        "latency_n": 0 if lat is None else len(lat["planning_time"]),
        "latency_success_rate": None if lat is None else float(np.mean(lat["success"])),
        "nodes": nodes.astype(int).tolist(), "latency_s": None if lat is None else lat["planning_time"].tolist(),
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ratios", type=float, nargs="+", default=list(RATIOS))
    p.add_argument("--scenes", type=int, default=50, help="scenes (= problems) per ratio")
    p.add_argument("--timed", type=int, default=5, help="problems per ratio also planned alone (B = 1) for latency")
    p.add_argument("--astar-nodes", type=int, default=None,
                   help="node budget of A* alone (default: jp.batch.for_method('astar')'s, 4000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.ratios, args.scenes, args.timed, args.astar_nodes = [0.15, 0.35], 2, 1, 100
    arm = jp.problems.orchard_arm()
    a_cfg = jp.batch.for_method("astar").astar
    if args.astar_nodes is not None:
        a_cfg = dataclasses.replace(a_cfg, max_nodes=args.astar_nodes)
    extra = {"astar": {"astar": a_cfg}, "research": {}}
    t_start = time.perf_counter()
    made = {r: C.make_scenes([(args.seed + s, r, "apple") for s in range(C.spare(args.scenes))]) for r in args.ratios}
    cap = C.common_capacity([s for r in args.ratios for s, _ in made[r]])
    sets = {r: C.orchard_set(made[r], n_per_scene=1, key_base=args.seed, capacity=cap, n_scenes=args.scenes) for r in args.ratios}
    out = {"experiment": NAME, "command": C.command(NAME, argv), "machine": C.machine(), "paper": PAPER,
           "scenes_per_ratio": args.scenes, "timed_per_ratio": args.timed, "validate": "native",
           "astar_config": dict(a_cfg.__dict__),
           "research_astar_config": dict(jp.batch.for_method("research").astar.__dict__), "rows": []}

    # Latency, B = 1: A* alone warms up on a problem outside the timed ones (compilation).
    warm = sets[args.ratios[0]]
    C.run_planner(arm, warm[0][-1], warm[2][-1:], warm[3][-1:], "astar", seed=args.seed, validate="none", **extra["astar"])
    for r in args.ratios:
        scenes, infos, qs, qg, scene_of = sets[r]
        row = {"ratio": r, "measured_ratio": C.nanmean([i["obstacle_ratio"] for i in infos]), "n_scenes": len(scenes),
               "skipped_scenes": infos[0]["skipped"], "methods": {}}
        batched = C.per_problem_scene(scenes, scene_of)
        for name, m in METHODS.items():
            lat = {"planning_time": [], "success": []}
            for i in range(min(args.timed, len(qs))):
                for _ in range(2 if m == "research" else 1):  # research: the second run is compile-free
                    one = C.run_planner(arm, scenes[scene_of[i]], qs[i : i + 1], qg[i : i + 1], m, seed=args.seed + i, validate="none",
                                        **extra[m])
                lat["planning_time"].append(float(one["planning_time"][0]))
                lat["success"].append(bool(one["success"][0]))
            lat = {k: np.asarray(v) for k, v in lat.items()}
            res = C.run_planner(arm, batched, qs, qg, m, seed=args.seed, **extra[m])
            row["methods"][name] = _summary(res, lat)
            s = row["methods"][name]
            print(f"ratio {r:.2f} {name:>9}: success {100 * s['success_rate']:5.1f} %  nodes {s['mean_nodes']:7.1f}  "
                  f"latency {s['latency_mean_s'] or float('nan'):.3f} s  batch wall/B {s['batch_wall_per_problem_s']:.3f} s", flush=True)
        out["rows"].append(row)
        out["total_s"] = time.perf_counter() - t_start
        C.write_json(args.out, NAME, out)
    fig = os.path.join(args.out, f"{NAME}.png")
    _figure(out, fig)
    out["figures"] = [fig]
    out["total_s"] = time.perf_counter() - t_start
    C.write_json(args.out, NAME, out)
    return out


def _figure(out: dict, path: str) -> None:
    from jaxplan.plots import _plt

    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ratios = [r["ratio"] for r in out["rows"]]
    x = np.arange(len(ratios))
    for k, (name, col) in enumerate((("A* alone", "tab:red"), ("research", "tab:blue"))):
        lat = [r["methods"][name]["latency_mean_s"] or 0.0 for r in out["rows"]]
        nodes = [r["methods"][name]["mean_nodes"] for r in out["rows"]]
        a1.bar(x + (k - 0.5) * 0.35, lat, 0.35, color=col, label=f"{name} (ours)")
        a2.bar(x + (k - 0.5) * 0.35, nodes, 0.35, color=col, label=f"{name} (ours)")
        a1.plot(x + (k - 0.5) * 0.35, [out["paper"][r][name]["time_s"] for r in ratios], "k^", ms=6)
        a2.plot(x + (k - 0.5) * 0.35, [out["paper"][r][name]["nodes"] for r in ratios], "k^", ms=6)
    for a, yl in ((a1, "search time per problem (s, B = 1)"), (a2, "expanded A* nodes (mean)")):
        a.set_xticks(x, [f"{r:.2f}" for r in ratios])
        a.set_xlabel("obstacle ratio")
        a.set_ylabel(yl)
    a1.plot([], [], "k^", label="paper (Fig. 16)")
    a1.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


if __name__ == "__main__":
    C.enable_compile_cache()
    main(sys.argv[1:])
