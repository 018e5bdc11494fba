"""IRRT with several extensions per pass (``RRTConfig.extensions`` = K): passes, success, time per pass.

A pass of the paper's IRRT draws one sample and checks one edge. With K > 1 it draws K, extends
each from its own nearest node and checks the K edges in one collision call, so a tree needs fewer
passes; what a pass costs depends on the machine: on a GPU a pass is bound by its kernel launches,
not its rows, on a 2-core CPU by its rows. For each K, on the table-top problems of experiment 02
(20 spheres, ``--scenes`` scenes × ``--per-scene`` problems, the MotionBenchMaker UR5 where its files
are found), all with the planner's IRRT program (``PlannerConfig().rrt_program``; its pass budget, or ``--max-iters``):

* ``rrt_batch`` of every problem at once: solved fraction, passes (median, over the solved, p90), the
  warm wall time of the call (compilation apart: the first call is reported separately);
* one tree alone (``rrt``, 200 passes of a problem that needs more): warm time per pass;
* ``plan`` (the whole pipeline, one problem at a time, the IRRT and fallback stages at K) on the first
  ``--latency-n`` problems, each planned once untimed, then timed: median and p95 latency, solved.

  python experiments/17_rrt_extensions.py                  # K = 1, 4, 16
  python experiments/17_rrt_extensions.py --ks 1 16 64     # on a GPU
  python experiments/17_rrt_extensions.py --small          # smoke test
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

import jaxplan as jp
from jaxplan import rrt as R

NAME = "17_rrt_extensions"


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ks", type=int, nargs="+", default=[1, 4, 16], help="extensions per pass to compare")
    p.add_argument("--scenes", type=int, default=16)
    p.add_argument("--per-scene", type=int, default=8)
    p.add_argument("--latency-n", type=int, default=10, help="problems planned one at a time with plan() (0: skip)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--max-iters", type=int, default=None, help="passes per tree at every K (default: the planner's, PlannerConfig().rrt.max_iters)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    tree_passes = 200
    if args.small:
        _bench.smoke_cache()
        args.ks, args.scenes, args.per_scene, args.latency_n, args.repeats, args.max_iters = [1, 2], 1, 2, 1, 1, 40
        tree_passes = 20
    base = jp.PlannerConfig()
    if args.max_iters is not None:
        base = dataclasses.replace(base, rrt=dataclasses.replace(base.rrt, max_iters=args.max_iters),
                                   fallback=dataclasses.replace(base.fallback, max_iters=args.max_iters))
    dev = _bench.device_info()
    arm, arm_source = _bench.bench_arm(which="ur5" if args.small else "auto")
    scenes, probs, _ = jp.scenes.tabletop_set(args.scenes, 20, n_per_scene=args.per_scene, seed=args.seed, arm=arm)
    P = len(probs.q_start)
    key = jax.random.PRNGKey(args.seed + 1)
    print(dev["device"], f"{P} table-top problems")
    print(f"{'K':>3} {'solved':>7} {'passes':>7} {'solved:':>8} {'p90':>5} {'batch s':>8} {'first s':>8} {'ms/pass 1 tree':>15} "
          f"{'plan med ms':>12} {'p95 ms':>8} {'solved':>7}")
    rows = []
    for K in args.ks:
        cfg = dataclasses.replace(base.rrt_program, extensions=K)
        t0 = time.perf_counter()
        res = jax.block_until_ready(R.rrt_batch(arm, scenes, probs.q_start, probs.q_goal, key, config=cfg))
        first = time.perf_counter() - t0
        res, times = _bench.timed(lambda: jax.block_until_ready(R.rrt_batch(arm, scenes, probs.q_start, probs.q_goal, key, config=cfg)), args.repeats)
        it, ok = np.asarray(res.iterations), np.asarray(res.success)
        # one tree alone: the first problem that needs more than tree_passes passes (else the longest)
        one = dataclasses.replace(cfg, max_iters=tree_passes)
        i = int(np.argmax(it))
        scene_i = jax.tree.map(lambda x: x[i], scenes)

        def tree():
            return jax.block_until_ready(R.rrt(arm, scene_i, probs.q_start[i], probs.q_goal[i], jax.random.PRNGKey(2), config=one))

        tree()
        r1, t1 = _bench.timed(tree, args.repeats)
        per_pass = float(np.median(t1)) / max(int(r1.iterations), 1)
        latency, lat_ok = [], []
        if args.latency_n:
            pc = dataclasses.replace(base, rrt=dataclasses.replace(base.rrt, extensions=K), fallback=dataclasses.replace(base.fallback, extensions=K))
            for timed_pass in (False, True):  # the first pass compiles every branch a problem takes
                for j in range(min(args.latency_n, P)):
                    s_j = jax.tree.map(lambda x: x[j], scenes)
                    t2 = time.perf_counter()
                    out = jp.plan(arm, s_j, probs.q_start[j], probs.q_goal[j], key=jax.random.PRNGKey(j), config=pc)
                    jax.block_until_ready(out.path)
                    if timed_pass:
                        latency.append(time.perf_counter() - t2)
                        lat_ok.append(bool(out.success))
        lat = _bench.stats(latency)
        row = {"extensions": K, "max_iters": cfg.max_iters, "problems": P, "rows_per_pass": cfg.rows_per_pass, "solved": float(ok.mean()),
               "passes_median": float(np.median(it)), "passes_median_solved": float(np.median(it[ok])) if ok.any() else None,
               "passes_p90": float(np.percentile(it, 90)), "passes_mean": float(it.mean()), "batch_median_s": float(np.median(times)),
               "batch_first_s": first, "tree_pass_ms": per_pass * 1e3, "tree_passes_timed": int(r1.iterations),
               "plan_latency_s": lat, "plan_solved": float(np.mean(lat_ok)) if lat_ok else None}
        rows.append(row)
        med = row["passes_median_solved"]
        print(f"{K:>3} {row['solved']:>7.3f} {row['passes_median']:>7.0f} {med if med is not None else float('nan'):>8.0f} {row['passes_p90']:>5.0f} "
              f"{row['batch_median_s']:>8.2f} {first:>8.1f} {row['tree_pass_ms']:>15.3f} "
              f"{(lat['median'] or float('nan')) * 1e3:>12.1f} {(lat['p95'] or float('nan')) * 1e3:>8.1f} {row['plan_solved'] if lat_ok else float('nan'):>7.2f}",
              flush=True)
        out = {"experiment": NAME, "command": _bench.command_line(), "arm_source": arm_source,
               "n_obstacles": 20, "scenes": args.scenes, "per_scene": args.per_scene, "repeats": args.repeats, "rows": rows, **dev}
        _bench.write_json(args.out, NAME, out)  # after every K: a run cut short keeps what it measured
    return out


if __name__ == "__main__":
    main()
