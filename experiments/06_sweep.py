"""Sweep throughput: (setting × problem) rows per second of ``jp.sweep``, and how often it compiles.

A grid of APF gains (default 3 × 3 × 3 over ``k_r``, ``d0``, ``step``) × ``--n`` orchard picking
problems (apple orchard, ratio ``--ratio``, the orchard UR5, random starts and IK goals), planned
with ``--method``:

* ``sweep`` for each ``--chunks`` size: the first run (compiles every bucket it meets), then a warm
  run of a *different* grid of the same shape (new gain values): rows per second, and the number
  of new compiled programs of the planner stages in each run (the warm run should add none but for
  stuck-subset sizes the first run did not meet);
* ``loop``: the baseline a user would write without ``sweep``, one ``plan_batch`` call per setting
  (same problems, same keys), warm: rows per second.

Rows report wall times, rows/s, success rate and the compile counts; the JSON also holds the best
setting of the sweep. Writes ``<out>/06_sweep.json``.

  python experiments/06_sweep.py --n 64 --chunks 256 1728      # CPU
  python experiments/06_sweep.py --n 256 --chunks 1024 6912    # GPU
  python experiments/06_sweep.py --small                       # smoke test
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
from jaxplan import batch

NAME = "06_sweep"
STAGES = ("_apf_advance_batch", "_temp_batch", "_segment_batch", "_rrt_init_batch", "_rrt_grow_batch", "_finish_batch")


def compiled() -> int:
    """Compiled programs of the planner's jitted stages so far (one per shape/static combination)."""
    return sum(getattr(batch, s)._cache_size() for s in STAGES)


def problems(args):
    if args.small:  # two free-space-ish problems among two spheres: no IK, one tiny compile
        scene = jp.scenes.from_primitives(spheres=([[0.45, -0.3, 0.3], [0.2, 0.5, 0.4]], [0.1, 0.08]), ground_z=-0.5)
        qs = np.array([[0.0, -1.2, 1.4, -1.8, -1.57, 0.0], [0.3, -1.5, 1.2, -1.0, -1.57, 0.2]])
        qg = np.array([[-1.2, -1.0, 1.2, -1.6, -1.57, 0.3], [1.4, -1.1, 1.5, -1.2, -1.0, 0.0]])
        return jp.arms.ur5(), scene, qs, qg, "2 problems among 2 spheres (D-H UR5)"
    scene, info = jp.scenes.orchard(seed=args.seed, obstacle_ratio=args.ratio, n_targets=8, return_info=True)
    arm = jp.problems.orchard_arm()
    pr = jp.problems.orchard_problems(arm, scene, args.n, key=jax.random.PRNGKey(args.seed), approach=-info["approach"])
    return arm, scene, pr.q_start, pr.q_goal, f"{args.n} picks, apple orchard seed {args.seed}, ratio {info['obstacle_ratio']:.3f}"


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=64, help="problems")
    p.add_argument("--chunks", type=int, nargs="+", default=[256, 1728], help="rows per planner call")
    p.add_argument("--method", default="research")
    p.add_argument("--max-steps", type=int, default=None, help="APF step budget (default: the planner's)")
    p.add_argument("--ratio", type=float, default=0.25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-loop", action="store_true", help="skip the plan_batch-per-setting baseline")
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    grid = {"k_r": [0.001, 0.002, 0.004], "d0": [0.08, 0.10, 0.12], "step": [0.03, 0.04, 0.05]}
    other = {"k_r": [0.0015, 0.003, 0.006], "d0": [0.07, 0.09, 0.11], "step": [0.035, 0.045, 0.055]}
    cfg = batch.for_method(args.method)
    if args.small:
        grid, other = {"k_r": [0.001, 0.004]}, {"k_r": [0.002, 0.003]}
        args.chunks, args.method = [2], "apf"  # chunk = N: the loop baseline reuses the sweep's compiled bucket
        cfg = batch.PlannerConfig(method="apf", smooth=False, capacity=64, apf=dataclasses.replace(batch.PlannerConfig().apf, max_steps=60))
    if args.max_steps:
        cfg = dataclasses.replace(cfg, apf=dataclasses.replace(cfg.apf, max_steps=args.max_steps))
    dev = _bench.device_info()
    arm, scene, qs, qg, describe = problems(args)
    N = len(qs)
    S = int(np.prod([len(v) for v in grid.values()]))
    key = jax.random.PRNGKey(args.seed + 1)
    print(f"{dev['device']}: {S} settings x {describe} = {S * N} rows, method {args.method}")
    print(f"{'mode':>6} {'chunk':>6} {'run':>6} {'wall s':>8} {'rows/s':>8} {'success':>8} {'compiles':>9}")
    rows, best = [], None
    for chunk in args.chunks:
        for run, g in (("first", grid), ("warm", other)):
            c0, t0 = compiled(), time.perf_counter()
            res = jp.sweep(arm, scene, qs, qg, g, key=key, config=cfg, chunk=chunk, on_invalid="status")
            wall = time.perf_counter() - t0
            row = {"mode": "sweep", "chunk": chunk, "run": run, "rows": len(res.rows), "settings": S, "problems": N, "wall_s": wall,
                   "rows_per_s": len(res.rows) / wall, "success": float(np.mean([r["success"] for r in res.rows])),
                   "new_compiles": compiled() - c0}
            rows.append(row)
            best = best or res.best
            print(f"{'sweep':>6} {chunk:>6} {run:>6} {wall:8.2f} {row['rows_per_s']:8.1f} {row['success']:8.3f} {row['new_compiles']:>9}")
    if not args.no_loop:
        from jaxplan.sweep import settings_of

        for run, g in (("first", grid), ("warm", other)):
            c0, t0, ok = compiled(), time.perf_counter(), []
            for st in settings_of(g):
                r = jp.plan_batch(arm, scene, qs, qg, key=key, config=cfg, params=jp.APFParams(**st), on_invalid="status")
                ok.append(r.success)
            wall = time.perf_counter() - t0
            row = {"mode": "loop", "chunk": N, "run": run, "rows": S * N, "settings": S, "problems": N, "wall_s": wall,
                   "rows_per_s": S * N / wall, "success": float(np.mean(ok)), "new_compiles": compiled() - c0}
            rows.append(row)
            print(f"{'loop':>6} {N:>6} {run:>6} {wall:8.2f} {row['rows_per_s']:8.1f} {row['success']:8.3f} {row['new_compiles']:>9}")
    out = {"experiment": NAME, "device": dev, "command": _bench.command_line(), "problems": describe, "method": args.method,
           "grid": grid, "warm_grid": other, "best_setting": best, "rows": rows}
    path = _bench.write_json(args.out, NAME, out)
    print(f"wrote {path}")
    return out


if __name__ == "__main__":
    main()
