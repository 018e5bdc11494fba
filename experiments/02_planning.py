"""Planning throughput and latency of ``plan_batch`` on orchard problems (research method).

For each batch size B: first call (compile included) and the median of ``--repeats`` further calls,
success rate, plans per second, and median end-effector path length. B = 1 gives the single-problem
latency. Writes ``<out>/02_planning.json`` and prints a table.

  python experiments/02_planning.py --batches 1 32         # CPU
  python experiments/02_planning.py --small                # smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import numpy as np

import jaxplan as jp


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 32, 256])
    p.add_argument("--ratio", type=float, default=0.25)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.batches, args.repeats = [2], 1
    scene, info = jp.scenes.orchard(seed=args.seed, obstacle_ratio=args.ratio, n_targets=8, return_info=True)
    arm = jp.problems.orchard_arm()
    probs = jp.problems.orchard_problems(arm, scene, max(args.batches), key=jax.random.PRNGKey(args.seed), approach=-info["approach"])
    rows = []
    print(f"{'B':>6} {'first s':>8} {'median s':>9} {'plans/s':>9} {'success':>8} {'ee len m':>9}")
    for B in args.batches:
        qs, qg = probs.q_start[:B], probs.q_goal[:B]
        key = jax.random.PRNGKey(args.seed + 1)
        t0 = time.perf_counter()
        res = jp.plan_batch(arm, scene, qs, qg, key=key)
        first = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = jp.plan_batch(arm, scene, qs, qg, key=key)
            times.append(time.perf_counter() - t0)
        med = float(np.median(times))
        ok = np.asarray(res.success)
        row = {"B": B, "first_s": first, "median_s": med, "plans_per_s": B / med, "success": float(ok.mean()),
               "median_ee_path_length_m": float(np.nanmedian(res.stats["ee_path_length"])) if ok.any() else None,
               "stages": {"apf": int((res.stats["stage"] == 0).sum()), "apf_astar": int((res.stats["stage"] == 1).sum()),
                          "irrt": int((res.stats["stage"] == 2).sum())}}
        rows.append(row)
        print(f"{B:>6} {first:>8.2f} {med:>9.3f} {B / med:>9.2f} {ok.mean():>8.2f} {row['median_ee_path_length_m'] or float('nan'):>9.3f}")
    dev = jax.devices()[0]
    out = {"experiment": "02_planning", "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}", "cpu_count": os.cpu_count(),
           "obstacle_ratio": info["obstacle_ratio"], "jax": jax.__version__, "rows": rows}
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "02_planning.json"), "w") as f:
        json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
