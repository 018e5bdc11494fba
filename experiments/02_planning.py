"""Planning throughput and latency of ``plan_batch`` (research method) on orchard and table-top problems.

Problem sets (``--sets``):

* ``orchard0.15``, ``orchard0.25``, ``orchard0.35``: one generated apple orchard per obstacle ratio
  (the paper's Fig. 16 ratios), the orchard UR5 (``problems.orchard_arm()``), random start poses
  and IK goals at the fruit (``problems.orchard_problems``);
* ``tabletop20``: the 20-obstacle table-top set (``scenes.tabletop_set``: ``--tabletop-scenes``
  scenes × problems each, one scene per problem, batched), with the benchmark arm (the
  MotionBenchMaker UR5 sphere model when found, as in 01 and the peers).

For each set and batch size B (``--batches``; problems are tiled when B exceeds the distinct ones):
the first call (compile included), the median of ``--repeats`` warm calls, plans per second,
success rate and median joint-space / end-effector path length of the solved problems, and where
the last warm call spent its time (``stage_s``: APF, escape rounds, IRRT, smoothing). Before the
batches, the single-problem latency: ``plan`` on ``--latency-n`` distinct problems one at a time,
warm, median and 95th percentile, with their success and path length. Writes
``<out>/02_planning.json``; ``--append`` keeps the rows of an earlier run on the same device that
this one does not re-measure (a long GPU sweep split over several device calls).

  python experiments/02_planning.py --batches 1 16 64 256        # CPU
  python experiments/02_planning.py --batches 1 256 4096 16384   # GPU
  python experiments/02_planning.py --batches 4096 --latency-n 0 --append   # one more row
  python experiments/02_planning.py --small                      # smoke test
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

NAME = "02_planning"
SETS = _bench.PROBLEM_SETS


def _take(scene, idx, batched: bool):
    return jax.tree.map(lambda x: x[idx], scene) if batched else scene


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256])
    p.add_argument("--sets", nargs="+", default=list(SETS), choices=SETS)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--latency-n", type=int, default=10, help="distinct problems for the single-problem latency (0: skip)")
    p.add_argument("--tabletop-scenes", type=int, default=8)
    p.add_argument("--tabletop-distinct", type=int, default=256, help="distinct table-top problems (tiled past it)")
    p.add_argument("--arm", choices=["auto", "mbm", "ur5"], default="auto", help="table-top arm")
    p.add_argument("--astar-backend", choices=["auto", "host", "device"], default="auto",
                   help="where the A* escape runs (AStarConfig.backend; auto: device on a GPU, host on the CPU)")
    p.add_argument("--collision", choices=list(jp.batch.COLLISIONS), default="auto", help="PlannerConfig.collision")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    p.add_argument("--append", action="store_true",
                   help="keep the rows and latencies of <out>/02_planning.json (same device) that this run does not measure")
    args = p.parse_args(argv)
    if args.small:
        _bench.smoke_cache()
        # One set, one bucket (B = 1: plan() reuses its compiled stages), the D-H UR5: one compile.
        args.batches, args.repeats, args.latency_n, args.sets, args.arm = [1], 1, 1, ["tabletop20"], "ur5"
        args.tabletop_scenes, args.tabletop_distinct = 1, 1
    dev = _bench.device_info()
    rows, latency, sets = [], [], {}
    kept = _kept(args.out, dev) if args.append else {"rows": [], "latency": [], "sets": {}}
    print(f"{dev['device']}")
    print(f"{'set':>12} {'B':>6} {'first s':>8} {'median s':>9} {'plans/s':>9} {'success':>8} {'q len':>7} {'ee len':>7}")
    orchards = _bench.orchard_scenes(args.sets, args.seed)

    def save() -> dict:
        out = combined(kept, rows, latency, sets)
        out.update({"experiment": NAME, "method": "research", "repeats": args.repeats, **dev})
        _bench.write_json(args.out, NAME, out)
        return out

    for name in args.sets:
        n = max(max(args.batches), args.latency_n)
        t0 = time.perf_counter()
        ps = _bench.problem_set(name, n, args.seed, orchards, args.tabletop_scenes, args.tabletop_distinct, args.arm)
        sets[name] = {"describe": ps["describe"], "distinct_problems": ps["distinct"], "setup_s": time.perf_counter() - t0}
        arm = ps["arm"]
        if args.latency_n:
            latency.append(single_latency(ps, name, args))
            save()
        for B in sorted(args.batches):
            qs, qg = ps["q_start"][:B], ps["q_goal"][:B]
            sc = _take(ps["scene"], np.arange(B), ps["batched"])
            key = jax.random.PRNGKey(args.seed + 1)

            clock = _bench.StageClock()

            def call():
                clock.start()
                return jp.plan_batch(arm, sc, qs, qg, key=key, on_invalid="status", progress=clock, config=config(args))

            t0 = time.perf_counter()
            call()
            first = time.perf_counter() - t0
            res, times = _bench.timed(call, args.repeats)
            med = float(np.median(times))
            row = {"set": name, "B": B, "astar_backend": config(args).astar.resolved_backend(), "collision": args.collision, "first_s": first, "median_s": med, "min_s": float(min(times)),
                   "repeats": args.repeats, "plans_per_s": B / med, "stage_s": clock.seconds,  # stage_s: the last warm call
                   "code": _bench.code_version(),  # per row: --append keeps rows of other code
                   **_bench.summary(res)}
            rows.append(row)
            ql, el = row["median_joint_path_length_rad"], row["median_ee_path_length_m"]
            print(f"{name:>12} {B:>6} {first:>8.2f} {med:>9.3f} {B / med:>9.2f} {row['success']:>8.2f} "
                  f"{ql if ql is not None else float('nan'):>7.3f} {el if el is not None else float('nan'):>7.3f}  "
                  + " ".join(f"{k} {v:.2f}s" for k, v in clock.seconds.items()))
            save()  # after every batch size: a run cut short keeps what it measured
        out = save()
    return out


def config(args) -> jp.PlannerConfig:
    """The research method's default configuration, with the A* escape on ``--astar-backend`` and the
    collision test of ``--collision``."""
    cfg = jp.PlannerConfig(collision=args.collision)
    return dataclasses.replace(cfg, astar=dataclasses.replace(cfg.astar, backend=args.astar_backend))


def single_latency(ps: dict, name: str, args) -> dict:
    """Single-problem latency: ``plan()`` on ``args.latency_n`` distinct problems one at a time, warm.

    Every problem is planned once untimed first: problems take different branches of the pipeline
    (an escape, the goal segment, a retry), and a branch's first call compiles its programs, so a
    single warm-up problem left compilations of 1–1.6 s inside the timed calls of later ones. The
    untimed pass's times are kept (``first_times_s``). Each problem's scene is sliced out of the
    set's scene batch before timing (eager slicing of its 25 leaves took ~4 ms a problem on the 2-core
    CPU, inside the timed calls until 2026-12-24). Run before the big batches, so a run cut short
    keeps it."""
    times, first, ok, qlen = [], [], [], []
    scenes = [_take(ps["scene"], i, ps["batched"]) for i in range(args.latency_n)]  # sliced before timing: a caller holds its scene
    one = lambda i: jp.plan(ps["arm"], scenes[i], ps["q_start"][i], ps["q_goal"][i],
                            key=jax.random.PRNGKey(args.seed + 2 + i), on_invalid="status", config=config(args))
    for i in range(args.latency_n):
        t0 = time.perf_counter()
        one(i)
        first.append(time.perf_counter() - t0)
    for i in range(args.latency_n):
        t0 = time.perf_counter()
        r = one(i)
        times.append(time.perf_counter() - t0)
        ok.append(bool(r.success))
        qlen.append(float(r.stats["joint_path_length"]) if bool(r.success) else np.nan)
    st = _bench.stats(times)
    print(f"{name:>12} single problem: median {1e3 * st['median']:.1f} ms, p95 {1e3 * st['p95']:.1f} ms, success {np.mean(ok):.2f}")
    return {"set": name, "n": args.latency_n, "collision": args.collision, "median_s": st["median"], "p95_s": st["p95"], "min_s": st["min"],
            "success": float(np.mean(ok)), "median_joint_path_length_rad": _bench.stats(qlen)["median"], "times_s": times,
            "first_times_s": first, "code": _bench.code_version()}


def combined(kept: dict, rows: list, latency: list, sets: dict) -> dict:
    """This run's rows, latencies and sets over those of an earlier run (``--append``): a (set, B) row
    or a set's latency measured now replaces the earlier one; rows sorted by set and B."""
    new = {(r["set"], r["B"]) for r in rows}
    all_rows = sorted([r for r in kept["rows"] if (r["set"], r["B"]) not in new] + rows, key=lambda r: (r["set"], r["B"]))
    measured = {x["set"] for x in latency}
    return {"command": " ; ".join(filter(None, [kept.get("command"), _bench.command_line()])),
            "sets": {**kept["sets"], **sets}, "batches": sorted({r["B"] for r in all_rows}), "rows": all_rows,
            "latency": [r for r in kept["latency"] if r["set"] not in measured] + latency}


def _kept(out_dir: str, dev: dict) -> dict:
    """The earlier run of ``--append``: ``<out>/02_planning.json`` if it was measured on this device kind,
    each row and latency that has no ``code`` record of its own stamped with that run's."""
    import json

    path = os.path.join(out_dir, NAME + ".json")
    if not os.path.exists(path):
        return {"rows": [], "latency": [], "sets": {}}
    with open(path) as f:
        old = json.load(f)
    if old.get("device") != dev["device"]:
        raise SystemExit(f"--append: {path} was measured on {old.get('device')!r}, this run is on {dev['device']!r}")
    code = {k: old[k] for k in ("measured_at", "git_commit", "git_dirty", "source_sha") if k in old}
    for r in old.get("rows", []) + old.get("latency", []):
        r.setdefault("code", code)
    return old


if __name__ == "__main__":
    main()
