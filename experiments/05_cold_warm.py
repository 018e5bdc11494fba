"""Cold and warm start of ``plan_batch``: first-call compile time, and a second process with the persistent cache.

Three fresh Python processes plan the same ``--B`` table-top problems (20 spheres + table, the
benchmark arm) with ``--method``:

1. **no cache**: the first ``plan_batch`` call compiles every stage (cold compile time), the
   second call is the warm steady-state time (left out by ``--small`` and ``--cache-only``);
2. **cache, cold**: the same with JAX's persistent compilation cache on, in an empty temporary
   folder (:func:`jaxplan.cli.enable_compile_cache`), which it fills;
3. **cache, warm**: a new process with that folder: its first call loads the executables
   instead of compiling them (the warm start).

Processes 1 and 3 run ``--repeats`` times (default 3; a 2-core CPU's compile times vary by a
third within the hour); the reported cold compile (first − second call) and warm-start overhead
are the medians, every run's value beside them.

``--B`` takes several sizes (default ``16 64``): each runs its own processes and cache folder. A larger
batch compiles more: its later stages (the stuck problems, the shrinking rounds of trees) run in
smaller buckets (:func:`jaxplan.batch.subset_bucket`), each size a compile of the stage's program.

Each process reports its import time, problem set-up time, first-call and second-call times and its
whole wall time. Writes ``<out>/05_cold_warm.json``.

  python experiments/05_cold_warm.py              # B = 16 and 64
  python experiments/05_cold_warm.py --B 16       # one size
  python experiments/05_cold_warm.py --small       # smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

NAME = "05_cold_warm"


def child(args) -> dict:
    """One process: import, set up, time two plan_batch calls (runs with ``--child``)."""
    t0 = time.perf_counter()
    import jax

    import jaxplan as jp

    if args.cache:
        from jaxplan.cli import enable_compile_cache

        enable_compile_cache(args.cache)
    t_import = time.perf_counter() - t0
    t1 = time.perf_counter()
    arm, _ = _bench.bench_arm(which=args.arm)
    scene, pr, _ = jp.scenes.tabletop_set(1, 20, n_per_scene=args.B[0], seed=args.seed, arm=arm)
    cfg = jp.batch.for_method(args.method)
    key = jax.random.PRNGKey(args.seed)
    t_setup = time.perf_counter() - t1

    def call():
        return jp.plan_batch(arm, scene, pr.q_start, pr.q_goal, key=key, config=cfg, on_invalid="status")

    t2 = time.perf_counter()
    call()
    first = time.perf_counter() - t2
    t3 = time.perf_counter()
    res = call()
    second = time.perf_counter() - t3
    n_files = sum(len(f) for _, _, f in os.walk(args.cache)) if args.cache else 0
    return {"import_s": t_import, "setup_s": t_setup, "first_call_s": first, "second_call_s": second,
            "success": float(res.success.mean()), "cache_files": n_files}


def run_child(argv: list[str], cache: str | None) -> dict:
    with tempfile.NamedTemporaryFile("r", suffix=".json", delete=False) as f:
        target = f.name
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--result", target] + argv + (["--cache", cache] if cache else [])
    t0 = time.perf_counter()
    env = dict(os.environ)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)  # no cache unless asked
    subprocess.run(cmd, check=True, env=env)
    wall = time.perf_counter() - t0
    with open(target) as f:
        r = json.load(f)
    os.unlink(target)
    r["process_wall_s"] = wall
    return r


def summary(B: int, rows: list[dict]) -> dict:
    """One size's figures: cold compile and warm-start overhead (medians over the repeated processes)."""
    over = lambda r: r["first_call_s"] - r["second_call_s"]  # what a first call costs beyond planning: compiling or loading
    cold = [r for r in rows if r["run"] == "no cache"] or [r for r in rows if r["run"] == "cache, cold"]
    warm = [r for r in rows if r["run"] == "cache, warm"]
    med = lambda rs, f: float(np.median([f(r) for r in rs]))
    return {"B": B, "cold_compile_s": med(cold, over), "cold_compile_runs_s": [over(r) for r in cold],
            "warm_start_over_s": med(warm, over), "warm_start_over_runs_s": [over(r) for r in warm],
            "warm_start_first_call_s": med(warm, lambda r: r["first_call_s"]),
            "warm_start_process_s": med(warm, lambda r: r["process_wall_s"])}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--B", type=int, nargs="+", default=[16, 64],
                   help="problems per plan_batch call, one set of processes each (default 16 64: a larger batch compiles more buckets)")
    p.add_argument("--method", default="research")
    p.add_argument("--arm", choices=["auto", "mbm", "ur5"], default="auto")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache-only", action="store_true", help="skip the no-cache process (the cache-cold one compiles too)")
    p.add_argument("--repeats", type=int, default=3,
                   help="no-cache and cache-warm processes each run this many times; the figures are their medians")
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--cache", default=None, help=argparse.SUPPRESS)
    p.add_argument("--result", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        with open(args.result, "w") as f:
            json.dump(child(args), f)
        return {}
    if args.small:
        args.B, args.method, args.arm = [1], "apf", "ur5"  # the cheapest pipeline: a smoke test of the mechanics
    if args.repeats < 1:
        raise SystemExit(f"--repeats must be >= 1, got {args.repeats}")
    if any(b < 1 for b in args.B):
        raise SystemExit(f"--B must be >= 1, got {args.B}")
    reps = 1 if args.small else args.repeats
    rows, sizes = [], []
    for B in args.B:
        passed = ["--B", str(B), "--method", args.method, "--arm", args.arm, "--seed", str(args.seed)]
        mine = []
        with tempfile.TemporaryDirectory(prefix="jaxplan_cache_") as cache:
            runs = ([] if (args.small or args.cache_only) else [("no cache", None)] * reps) + [("cache, cold", cache)] + [("cache, warm", cache)] * reps
            for label, c in runs:
                r = run_child(passed, c)
                r["run"], r["B"] = label, B
                mine.append(r)
                print(f"B = {B:4d} {label:>12}: first call {r['first_call_s']:7.2f} s, second {r['second_call_s']:6.2f} s, "
                      f"import {r['import_s']:.1f} s, process {r['process_wall_s']:.1f} s, cache files {r['cache_files']}")
        rows += mine
        sizes.append(summary(B, mine))
        print(f"B = {B}: cold compile (median of {len(sizes[-1]['cold_compile_runs_s'])}): {sizes[-1]['cold_compile_s']:.2f} s; "
              f"warm start beyond a warm call (median of {len(sizes[-1]['warm_start_over_runs_s'])}): {sizes[-1]['warm_start_over_s']:.2f} s")
    # The top-level figures are the first size's (older readers); "sizes" holds every size's.
    out = {"experiment": NAME, "command": _bench.command_line(), "method": args.method,
           "problems": "tabletop20 (1 scene)", **_bench.device_info(), "repeats": reps, "rows": rows, **sizes[0], "sizes": sizes}
    _bench.write_json(args.out, NAME, out)
    return out


if __name__ == "__main__":
    main()
