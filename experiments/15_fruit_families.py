"""Table 3 of the paper: success rate of IRRT, IAPF, classic APF and the research method per fruit family.

For each of the five families (peach, banana, apricot, apple, lychee) ``--scenes`` orchard scenes
(``jp.scenes.orchard(fruit=...)``, obstacle ratio ``--ratio``) with ``--per-scene`` picking problems
each (random start near the ready pose, IK goal at a pick target): every planner plans every problem
(``jp.plan_batch`` with ``jp.batch.for_method``), and a success counts only if MuJoCo (native
``mj_collision``, dense) finds the path collision-free. The paper's "picking accuracy" is read as
the planning success rate. The JSON is rewritten after each family, so a run cut short keeps the
families it finished.

  python experiments/15_fruit_families.py                 # 5 families x 200 problems x 4 planners
  python experiments/15_fruit_families.py --small         # smoke test
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C  # noqa: E402

import jaxplan as jp  # noqa: E402

NAME = "15_fruit_families"
FAMILIES = ("peach", "banana", "apricot", "apple", "lychee")  # Table 3's row order

#: Table 3 of the paper (picking accuracy, %), rows = families, columns = planners.
PAPER = {
    "peach": {"IRRT": 86.0, "IAPF": 74.0, "classic APF [21]": 92.0, "research": 96.0},
    "banana": {"IRRT": 78.0, "IAPF": 84.0, "classic APF [21]": 86.0, "research": 98.0},
    "apricot": {"IRRT": 90.0, "IAPF": 78.0, "classic APF [21]": 66.0, "research": 94.0},
    "apple": {"IRRT": 62.0, "IAPF": 94.0, "classic APF [21]": 82.0, "research": 98.0},
    "lychee": {"IRRT": 90.0, "IAPF": 68.0, "classic APF [21]": 90.0, "research": 94.0},
    "average": {"IRRT": 81.2, "IAPF": 79.6, "classic APF [21]": 83.2, "research": 96.0},
}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    p.add_argument("--scenes", type=int, default=20, help="scenes per family")
    p.add_argument("--per-scene", type=int, default=10, help="problems per scene")
    p.add_argument("--ratio", type=float, default=0.25, help="obstacle ratio of every scene")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.families, args.scenes, args.per_scene = ["apple", "banana"], 1, 2
    arm = jp.problems.orchard_arm()
    t_start = time.perf_counter()
    # All families share one padded capacity, so every planner compiles once per batch bucket.
    specs = {f: [(args.seed + 1000 * k + s, args.ratio, f) for s in range(C.spare(args.scenes))] for k, f in enumerate(args.families)}
    made = {f: C.make_scenes(specs[f], n_targets=5) for f in args.families}
    cap = C.common_capacity([s for f in args.families for s, _ in made[f]])
    out = {"experiment": NAME, "command": C.command(NAME, argv), "machine": C.machine(), "paper": PAPER,
           "planners": C.PLANNERS, "ratio": args.ratio, "scenes_per_family": args.scenes, "per_scene": args.per_scene,
           "validate": "native", "rows": []}
    for f in args.families:
        scenes, infos, qs, qg, scene_of = C.orchard_set(made[f], n_per_scene=args.per_scene, key_base=args.seed, capacity=cap,
                                                        n_scenes=args.scenes)
        batched = C.per_problem_scene(scenes, scene_of)
        row = {"family": f, "n_problems": len(qs), "n_scenes": len(scenes), "skipped_scenes": infos[0]["skipped"],
               "obstacle_ratio": C.nanmean([i["obstacle_ratio"] for i in infos]), "planners": {}}
        for name, method in C.PLANNERS.items():
            r = C.run_planner(arm, batched, qs, qg, method, seed=args.seed + 7)
            ok = r["success"]
            row["planners"][name] = {
                "method": method, "success_rate": float(ok.mean()), "n_success": int(ok.sum()),
                "status_counts": {jp.Status(int(s)).name: int((r["status"] == s).sum()) for s in np.unique(r["status"])},
                "mean_ee_path_length_m": C.nanmean(r["ee_path_length"]), "mean_execution_time_s": C.nanmean(r["execution_time"]),
                "batch_s": r["batch_s"], "per_problem_s": r["batch_s"] / len(qs),
            }
            print(f"{f:>8} {name:>18}: {100 * ok.mean():5.1f} % of {len(qs)}  ({r['batch_s']:.1f} s)", flush=True)
        out["rows"].append(row)
        out["total_s"] = time.perf_counter() - t_start
        C.write_json(args.out, NAME, out)  # after every family: a cut-short run keeps what it finished
    av = {name: float(np.mean([r["planners"][name]["success_rate"] for r in out["rows"]])) for name in C.PLANNERS}
    out["average"] = av
    out["total_s"] = time.perf_counter() - t_start
    C.write_json(args.out, NAME, out)
    return out


if __name__ == "__main__":
    C.enable_compile_cache()
    main(sys.argv[1:])
