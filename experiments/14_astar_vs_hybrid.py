"""Fig. 16 of the paper: search time and expanded nodes of joint-space A* alone vs the research hybrid.

At obstacle ratios 0.15 / 0.25 / 0.35, ``--scenes`` orchard scenes each with one picking problem
(random start near the ready pose, IK goal at a pick target). Two planners on identical problems:

* ``astar`` — A* alone over the whole problem (``jp.batch.for_method("astar")``: 0.2 rad lattice,
  4000-node budget), its ``astar_nodes`` = nodes popped from the Open table;
* ``research`` — APF + A* escape + IRRT fallback; its ``astar_nodes`` = nodes of its A* escapes only.

Two time measurements, both reported:

* **latency** (the figure's "search time") — each of the first ``--timed`` problems per ratio planned
  alone (B = 1, no validation), compilation excluded: A* alone after a short warm-up search (its only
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

#: Smallest padded capacity per kind: apple scenes up to ratio 0.35 fit, so rounds share compiled shapes.
FLOOR = {"sphere": 64, "capsule": 16, "ellipsoid": 256}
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
        "latency_success_rate": None if lat is None or not len(lat["success"]) else float(np.mean(lat["success"])),
        "nodes": nodes.astype(int).tolist(), "latency_s": None if lat is None else lat["planning_time"].tolist(),
    }


def main(argv=None) -> dict:
    p = C.parser(__doc__)
    p.add_argument("--ratios", type=float, nargs="+", default=list(RATIOS))
    p.add_argument("--scenes", type=int, default=50, help="scenes (= problems) per ratio")
    p.add_argument("--timed", type=int, default=3, help="problems per ratio also planned alone (B = 1) for latency")
    p.add_argument("--round", type=int, default=8, help="scenes per ratio per round (the JSON is rewritten after each)")
    p.add_argument("--astar-nodes", type=int, default=None,
                   help="node budget of A* alone (default: jp.batch.for_method('astar')'s, 4000)")
    p.add_argument("--replot", action="store_true", help="only redraw the figure from <out>/14_astar_vs_hybrid.json (e.g. of a run cut short)")
    args = p.parse_args(argv)
    if args.replot:
        return C.replot(args.out, NAME, _figure)
    if args.small:
        args.ratios, args.scenes, args.timed, args.astar_nodes, args.round = [0.15, 0.35], 2, 1, 100, 2
    arm = jp.problems.orchard_arm()
    a_cfg = jp.batch.for_method("astar").astar
    if args.astar_nodes is not None:
        a_cfg = dataclasses.replace(a_cfg, max_nodes=args.astar_nodes)
    extra = {"astar": {"astar": a_cfg}, "research": {}}
    t_start = time.perf_counter()
    out = {"experiment": NAME, "command": C.command(NAME, argv), "machine": C.machine(), "paper": PAPER,
           "scenes_requested": args.scenes, "timed_per_ratio": args.timed, "validate": "native",
           "astar_config": dict(a_cfg.__dict__),
           "research_astar_config": dict(jp.batch.for_method("research").astar.__dict__), "rows": []}
    keys = ("success", "astar_nodes", "escapes", "stage")
    acc = {r: {m: {k: [] for k in (*keys, "batch_s")} for m in METHODS} for r in args.ratios}
    lat = {r: {m: {"planning_time": [], "success": []} for m in METHODS} for r in args.ratios}
    infos = {r: [] for r in args.ratios}
    skipped = {r: [] for r in args.ratios}
    nxt = {r: args.seed for r in args.ratios}  # next scene seed per ratio (the same trees at every ratio)
    rnd = 0
    # Rounds of --round scenes per ratio; the JSON is rewritten after each, so a run cut short keeps
    # every ratio at about the same size (n in the JSON).
    while any(len(infos[r]) < args.scenes for r in args.ratios):
        for r in args.ratios:
            want = min(args.round, args.scenes - len(infos[r]))
            if want <= 0:
                continue
            made = C.make_scenes([(nxt[r] + s, r, "apple") for s in range(want)])
            nxt[r] += want
            cap = {k: max(v, FLOOR.get(k, 1)) for k, v in C.common_capacity([m for m, _ in made]).items()}
            try:
                scenes, inf, qs, qg, scene_of = C.orchard_set(made, n_per_scene=1, key_base=args.seed, capacity=cap)
            except jp.UnreachableError:
                skipped[r] += [i["seed"] for _, i in made]
                continue
            skipped[r] += inf[0]["skipped"]
            infos[r] += inf
            batched = C.per_problem_scene(scenes, scene_of)
            for name, m in METHODS.items():
                res = C.run_planner(arm, batched, qs, qg, m, seed=args.seed + rnd, **extra[m])
                for k in keys:
                    acc[r][name][k] += np.asarray(res[k]).tolist()
                acc[r][name]["batch_s"].append(res["batch_s"])
                # Latency, B = 1, compilation excluded (see the module docstring).
                if m == "astar" and rnd == 0:  # warm-up: a short search compiles the row buckets of one scene
                    C.run_planner(arm, scenes[0], qs[:1], qg[:1], m, seed=args.seed, validate="none",
                                  astar=dataclasses.replace(a_cfg, max_nodes=64))
                for i in range(min(args.timed - len(lat[r][name]["success"]), len(qs))):
                    for _ in range(2 if m == "research" else 1):
                        one = C.run_planner(arm, scenes[scene_of[i]], qs[i : i + 1], qg[i : i + 1], m, seed=args.seed + i,
                                            validate="none", **extra[m])
                    lat[r][name]["planning_time"].append(float(one["planning_time"][0]))
                    lat[r][name]["success"].append(bool(one["success"][0]))
            out["rows"] = []
            for q in args.ratios:
                if not infos[q]:
                    continue
                row = {"ratio": q, "measured_ratio": C.nanmean([i["obstacle_ratio"] for i in infos[q]]), "n_scenes": len(infos[q]),
                       "skipped_scenes": skipped[q], "methods": {}}
                for name in METHODS:
                    a = {k: np.asarray(v) for k, v in acc[q][name].items() if k != "batch_s"}
                    a["batch_s"] = float(sum(acc[q][name]["batch_s"]))
                    row["methods"][name] = _summary(a, {k: np.asarray(v) for k, v in lat[q][name].items()})
                out["rows"].append(row)
            out["scenes_per_ratio"] = min(len(infos[q]) for q in args.ratios)
            out["total_s"] = time.perf_counter() - t_start
            C.write_json(args.out, NAME, out)
            row = next(x for x in out["rows"] if x["ratio"] == r)
            lat_s = {n: v["latency_mean_s"] for n, v in row["methods"].items()}
            print(f"round {rnd} ratio {r:.2f} (n={row['n_scenes']}): " + "  ".join(
                f"{n} success {100 * v['success_rate']:.0f} % nodes {v['mean_nodes']:.0f} latency {C.nanmean([lat_s[n]])} s"
                for n, v in row["methods"].items()) + f"  ({out['total_s']:.0f} s)", flush=True)
        rnd += 1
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
        a1.plot(x + (k - 0.5) * 0.35, [PAPER[r][name]["time_s"] for r in ratios], "k^", ms=6)
        a2.plot(x + (k - 0.5) * 0.35, [PAPER[r][name]["nodes"] for r in ratios], "k^", ms=6)
    for a, yl in ((a1, "search time per problem (s, B = 1)"), (a2, "expanded A* nodes (mean)")):
        a.set_xticks(x, [f"{r:.2f}" for r in ratios])
        a.set_xlabel("obstacle ratio")
        a.set_ylabel(yl)
    a1.plot([], [], "k^", label="paper (Fig. 16)")
    a1.legend(fontsize=8)
    C.save_figure(fig, path)


if __name__ == "__main__":
    C.run_main(main)
