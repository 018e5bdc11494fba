"""Table 3 of the paper: success rate of IRRT, IAPF, classic APF and the research method per fruit family.

For each of the five families (peach, banana, apricot, apple, lychee) orchard scenes
(``jp.scenes.orchard(fruit=...)``, obstacle ratio ``--ratio``) with ``--per-scene`` picking problems
each, ``--problems`` per family (random start near the ready pose, IK goal at a pick target): every planner plans every problem
(``jp.plan_batch`` with ``jp.batch.for_method``), and a success counts only if MuJoCo (native
``mj_collision``, dense) finds the path collision-free. The paper's "picking accuracy" is read as
the planning success rate. Families are planned in rounds of ``--round`` scenes and the JSON is
rewritten after each, so a run cut short keeps every family at about the same size (``n_problems``).
A scene with no reachable target is skipped (listed in ``skipped_scenes``); a family that runs out
of scenes before ``--problems`` gets more (up to 8× the first count), so every family reaches its size.

  python experiments/15_fruit_families.py                 # 5 families x 200 problems x 4 planners
  python experiments/15_fruit_families.py --small         # smoke test
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C
from write_results import PAPER_TABLE3

import jaxplan as jp

NAME = "15_fruit_families"
FAMILIES = ("peach", "banana", "apricot", "apple", "lychee")  # Table 3's row order

PAPER = PAPER_TABLE3  # the paper's numbers live in write_results.py, with their citations


def _row(f: str, acc: dict, infos: list, skipped: list) -> dict:
    """Table row of one family from the per-problem results accumulated so far."""
    row = {"family": f, "n_problems": len(acc["research"]["success"]) if acc else 0, "n_scenes": len(infos),
           "skipped_scenes": skipped, "obstacle_ratio": C.nanmean([i["obstacle_ratio"] for i in infos]), "planners": {}}
    for name, r in acc.items():
        ok, st = np.asarray(r["success"]), np.asarray(r["status"])
        row["planners"][name] = {
            "method": C.PLANNERS[name], "success_rate": float(ok.mean()), "n_success": int(ok.sum()),
            "status_counts": {jp.Status(int(v)).name: int((st == v).sum()) for v in np.unique(st)},
            "mean_ee_path_length_m": C.nanmean(r["ee_path_length"]), "mean_execution_time_s": C.nanmean(r["execution_time"]),
            "batch_s": float(sum(r["batch_s"])), "per_problem_s": float(sum(r["batch_s"])) / max(1, len(ok)),
        }
    return row


def _average(rows: list) -> dict:
    """Table 3's last row: each planner's success rate averaged over the families."""
    return {name: float(np.mean([r["planners"][name]["success_rate"] for r in rows])) for name in C.PLANNERS}


def _merge(out_dir: str, paths: list) -> dict:
    """One table from runs of disjoint families (same settings): rows in Table 3's order, average and figure anew."""
    import json

    runs = [json.load(open(p)) for p in paths]
    keys = ("ratio", "per_scene", "standoff", "problems_requested", "planners")
    for p, r in zip(paths[1:], runs[1:]):
        if any(r.get(k) != runs[0].get(k) for k in keys):
            raise SystemExit(f"{p}: settings differ from {paths[0]} ({', '.join(k for k in keys if r.get(k) != runs[0].get(k))})")
    rows = [row for r in runs for row in r["rows"]]
    fams = [row["family"] for row in rows]
    if len(set(fams)) < len(fams):
        raise SystemExit(f"the runs share families {sorted({f for f in fams if fams.count(f) > 1})}; merge only disjoint ones")
    out = dict(runs[0], command=" ; ".join(r["command"] for r in runs), rows=sorted(rows, key=lambda row: FAMILIES.index(row["family"])),
               total_s=max(r.get("total_s", 0.0) for r in runs), merged_from=list(paths))
    out["average"] = _average(out["rows"])
    fig = os.path.join(out_dir, f"{NAME}.png")
    _figure(out, fig)
    out["figures"] = [fig]
    C.write_json(out_dir, NAME, out)
    return out


def main(argv=None) -> dict:
    p = C.parser(__doc__)
    p.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    p.add_argument("--problems", type=int, default=200, help="problems per family")
    p.add_argument("--per-scene", type=int, default=8, help="problems per scene")
    p.add_argument("--round", type=int, default=2, help="scenes per family per round (the JSON is rewritten after each)")
    p.add_argument("--ratio", type=float, default=0.25, help="obstacle ratio of every scene")
    p.add_argument("--standoff", type=float, default=0.03,
                   help="m: goal tool point short of the fruit centre along the approach (a pre-grasp pose; at 0 the "
                        "gripper's spheres overlap the neighbours of a tight lychee cluster or banana hand)")
    p.add_argument("--merge", nargs="+", metavar="JSON", default=None,
                   help="only merge runs of disjoint families (e.g. run in two processes) into <out>/15_fruit_families.json")
    p.add_argument("--replot", action="store_true", help="only redraw the figure from <out>/15_fruit_families.json (e.g. of a run cut short)")
    args = p.parse_args(argv)
    if args.replot:
        return C.replot(args.out, NAME, _figure)
    if args.merge:
        return _merge(args.out, args.merge)
    if args.small:
        args.families, args.problems, args.per_scene, args.round = ["apple"], 2, 2, 1
    arm = jp.problems.orchard_arm()
    t_start = time.perf_counter()
    n_scenes = -(-args.problems // args.per_scene)
    # Each family pads its scenes to one capacity (its own: lychee foliage is ~1000 spheres, apple's
    # ~130 ellipsoids), so every planner compiles once per family and batch size.
    fam_k = {f: FAMILIES.index(f) for f in args.families}  # a family's scenes do not depend on which others run

    def make(f: str, first: int, count: int) -> list:  # scene seeds of family f: seed + 1000·k + [0, 1000)
        return C.make_scenes([(args.seed + 1000 * fam_k[f] + s, args.ratio, f) for s in range(first, min(first + count, 1000))],
                             n_targets=5)

    made = {f: make(f, 0, C.spare(n_scenes)) for f in args.families}
    cap = {f: C.common_capacity([s for s, _ in made[f]]) for f in args.families}
    nxt = {f: 0 for f in args.families}  # next unused scene of each family

    def has_more(f: str) -> bool:
        """Whether family f still needs scenes and has one; makes more for a family whose targets are
        often out of reach (banana bunches hang high)."""
        if nxt[f] >= len(made[f]) and len(infos[f]) < n_scenes and len(made[f]) < min(1000, 8 * C.spare(n_scenes)):
            made[f] += make(f, len(made[f]), C.spare(n_scenes - len(infos[f])))
            cap[f] = C.common_capacity([s for s, _ in made[f]])  # over all made so far: larger only if a new scene needs it
        return len(infos[f]) < n_scenes and nxt[f] < len(made[f])
    acc = {f: {} for f in args.families}
    infos = {f: [] for f in args.families}
    skipped = {f: [] for f in args.families}
    out = {"experiment": NAME, "command": C.command(NAME, argv), "machine": C.machine(), "paper": PAPER,
           "planners": C.PLANNERS, "ratio": args.ratio, "problems_requested": args.problems, "per_scene": args.per_scene,
           "standoff": args.standoff,
           "validate": "native", "capacity": cap, "rows": []}
    rnd = 0
    # Rounds over all families, so a run cut short still has every family at (nearly) the same size.
    while any(has_more(f) for f in args.families):
        for f in args.families:
            if not has_more(f):
                continue
            want = min(args.round, n_scenes - len(infos[f]))
            chunk_made = []
            while len(chunk_made) < want and nxt[f] < len(made[f]):
                chunk_made.append(made[f][nxt[f]])
                nxt[f] += 1
            try:
                scenes, inf, qs, qg, scene_of = C.orchard_set(chunk_made, n_per_scene=args.per_scene, key_base=args.seed,
                                                              capacity=cap[f], standoff=args.standoff)
            except jp.UnreachableError:
                skipped[f] += [i["seed"] for _, i in chunk_made]
                continue
            skipped[f] += inf[0]["skipped"]
            infos[f] += inf
            batched = C.per_problem_scene(scenes, scene_of)
            for name, method in C.PLANNERS.items():
                r = C.run_planner(arm, batched, qs, qg, method, seed=args.seed + 7 + rnd)
                a = acc[f].setdefault(name, {k: [] for k in ("success", "status", "ee_path_length", "execution_time", "batch_s")})
                for k in ("success", "status", "ee_path_length", "execution_time"):
                    a[k] += np.asarray(r[k]).tolist()
                a["batch_s"].append(r["batch_s"])
            out["rows"] = [_row(g, acc[g], infos[g], skipped[g]) for g in args.families if acc[g]]
            out["average"] = _average(out["rows"])
            out["total_s"] = time.perf_counter() - t_start
            C.write_json(args.out, NAME, out)  # after every family and round: a cut-short run keeps what it finished
            row = next(r for r in out["rows"] if r["family"] == f)
            print(f"round {rnd} {f:>8}: " + "  ".join(f"{n} {100 * v['success_rate']:.0f}%" for n, v in row["planners"].items())
                  + f"  (n={row['n_problems']}, {out['total_s']:.0f} s)", flush=True)
        rnd += 1
    fig = os.path.join(args.out, f"{NAME}.png")
    _figure(out, fig)
    out["figures"] = [fig]
    C.write_json(args.out, NAME, out)
    return out


def _figure(out: dict, path: str) -> None:
    """Grouped bars: success rate per family and planner, ours (bars) and the paper's (markers)."""
    from jaxplan.plots import _plt

    plt = _plt()
    fams = [r["family"] for r in out["rows"]]
    x = np.arange(len(fams))
    fig, ax = plt.subplots(figsize=(9, 3.8))
    w = 0.8 / len(C.PLANNERS)
    for k, name in enumerate(C.PLANNERS):
        xs = x + (k - (len(C.PLANNERS) - 1) / 2) * w
        ax.bar(xs, [100 * r["planners"][name]["success_rate"] for r in out["rows"]], w, label=f"{name} (ours)")
        ax.plot(xs, [out["paper"][f][name] for f in fams], "k_", ms=12, mew=2)
    ax.plot([], [], "k_", ms=12, mew=2, label="paper (Table 3)")
    ax.set_xticks(x, [f"{f}\n(n={r['n_problems']})" for f, r in zip(fams, out["rows"])])
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, ncol=3, loc="lower right")
    C.save_figure(fig, path)


if __name__ == "__main__":
    C.run_main(main)
