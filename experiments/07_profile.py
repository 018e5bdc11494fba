"""Where a warm ``plan_batch`` call's time goes: wall time by stage, device time by program, idle device.

For each batch size ``B`` of table-top problems (20 spheres, as experiment 02's ``tabletop20``): one
first call (compilation), ``--repeats`` warm calls (median; the stage times of the last one, booked as
experiment 02 books them), then one more call under ``jax.profiler`` whose trace is summed:

* the device's kernels (an accelerator's trace has them on its own streams): their count, summed time,
  and **busy time** (the union of their intervals): a warm call's wall time beyond it is the device
  waiting for the host (host loops between programs, read-outs, regrouping);
* device time by XLA program (``hlo_module``) and the largest kernels.

With ``--host-profile N``, one more warm call runs under :mod:`cProfile` and the N functions with the
most own time are kept (a function that reads a device array back also holds the wait for it).

The profiled call is slower than a warm one (the profiler records every kernel), so the busy time is
compared with the warm calls, not with the traced one. The program cache is left off (this script does
not enable it): programs loaded from it all carry the module name ``jit_call``. On a CPU there are no
device streams, so only the wall times are reported.

  python experiments/07_profile.py --B 4096 16384     # on a GPU
  python experiments/07_profile.py --small            # smoke test
"""

from __future__ import annotations

import argparse
import collections
import cProfile
import glob
import gzip
import json
import os
import pstats
import sys
import tempfile
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

import jaxplan as jp

NAME = "07_profile"


def trace_summary(trace_dir: str, top: int = 15) -> dict:
    """Device kernels of the newest trace under ``trace_dir``: count, summed and busy seconds, by program."""
    files = sorted(glob.glob(os.path.join(trace_dir, "**", "*.trace.json.gz"), recursive=True))
    if not files:
        return {"kernels": 0, "device_s": None, "busy_s": None, "programs": [], "top_kernels": []}
    with gzip.open(files[-1]) as f:
        tr = json.load(f)
    events = tr["traceEvents"] if isinstance(tr, dict) else tr
    names = {e["pid"]: e["args"].get("name", "") for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    device = {p for p, n in names.items() if n.startswith("/device:") and "CPU" not in n}
    kern = [e for e in events if e.get("ph") == "X" and e.get("pid") in device]
    by_prog, count, by_kernel = collections.defaultdict(float), collections.Counter(), collections.defaultdict(float)
    for e in kern:
        prog = e.get("args", {}).get("hlo_module", "?")
        by_prog[prog] += e.get("dur", 0) / 1e6
        count[prog] += 1
        by_kernel[e.get("name", "?")] += e.get("dur", 0) / 1e6
    busy, end = 0.0, -float("inf")  # length of the union of the kernels' intervals, µs
    for s, t in sorted((e["ts"], e["ts"] + e.get("dur", 0)) for e in kern):
        busy += max(0.0, t - max(s, end))
        end = max(end, t)
    order = sorted(by_prog, key=lambda k: -by_prog[k])[:top]
    return {"kernels": len(kern), "device_s": sum(by_prog.values()) if kern else None, "busy_s": busy / 1e6 if kern else None,
            "programs": [[k, by_prog[k], count[k]] for k in order],
            "top_kernels": [[k, v] for k, v in sorted(by_kernel.items(), key=lambda kv: -kv[1])[:top]]}


def host_profile(fn, top: int) -> list[list]:
    """``fn()`` under :mod:`cProfile`: its ``top`` functions by own time, as [name, own s, cumulative s, calls]."""
    prof = cProfile.Profile()
    prof.runcall(fn)
    st = pstats.Stats(prof).stats  # {(file, line, name): (primitive calls, calls, own, cumulative, callers)}
    order = sorted(st.items(), key=lambda kv: -kv[1][2])[:top]
    return [[f"{os.path.basename(f)}:{line}({name})", tt, ct, nc] for (f, line, name), (_, nc, tt, ct, _) in order]


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--B", type=int, nargs="+", default=[64])
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--tabletop-scenes", type=int, default=8)
    p.add_argument("--tabletop-distinct", type=int, default=256, help="distinct table-top problems (tiled past it)")
    p.add_argument("--arm", choices=["auto", "mbm", "ur5"], default="auto", help="table-top arm")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--host-profile", type=int, default=0, metavar="N",
                   help="one more warm call under cProfile: keep its N functions with the most own time")
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    cfg = jp.PlannerConfig()
    if args.small:
        _bench.smoke_cache()  # programs then load from the cache as `jit_call`: fine for a smoke run on the CPU
        args.B, args.repeats, args.arm, args.tabletop_scenes, args.tabletop_distinct = [1], 1, "ur5", 1, 1
    dev = _bench.device_info()
    ps = _bench.tabletop_problems(max(args.B), 20, args.seed, args.tabletop_scenes, args.tabletop_distinct, args.arm)
    print(dev["device"], ps["describe"])
    print(f"{'B':>6} {'first s':>8} {'warm s':>8} {'plans/s':>8} {'success':>8} {'busy s':>7} {'kernels':>8}  stages")
    rows = []
    out = {"experiment": NAME, "command": _bench.command_line(), "describe": ps["describe"], "repeats": args.repeats, "rows": rows, **dev}
    for B in sorted(args.B):
        sc = jax.tree.map(lambda x, B=B: x[:B], ps["scene"])
        clock = _bench.StageClock()

        def call(B=B, sc=sc, clock=clock):
            clock.start()
            return jp.plan_batch(ps["arm"], sc, ps["q_start"][:B], ps["q_goal"][:B], key=jax.random.PRNGKey(args.seed + 1),
                                 on_invalid="status", progress=clock, config=cfg)

        t0 = time.perf_counter()
        call()
        first = time.perf_counter() - t0
        res, times = _bench.timed(call, args.repeats)
        stages = dict(clock.seconds)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            with jax.profiler.trace(d):
                call()
            traced = time.perf_counter() - t0
            tr = trace_summary(d)
        host = host_profile(call, args.host_profile) if args.host_profile else []
        med = float(np.median(times))
        row = {"B": B, "first_s": first, "warm_s": times, "median_s": med, "plans_per_s": B / med, "success": float(np.mean(res.success)),
               "stage_s": stages, "traced_s": traced, **tr, "host_profile": host}
        rows.append(row)
        busy = f"{tr['busy_s']:7.2f}" if tr["busy_s"] is not None else f"{'-':>7}"
        print(f"{B:>6} {first:8.2f} {med:8.3f} {B / med:8.1f} {row['success']:8.3f} {busy} {tr['kernels']:8d}  "
              + " ".join(f"{k} {v:.2f}s" for k, v in stages.items()), flush=True)
        for name, tt, ct, nc in host:
            print(f"    {tt:7.3f} s own {ct:7.3f} s cum {nc:8d}x  {name}")
        _bench.write_json(args.out, NAME, out)  # after every size: a run cut short keeps what it measured
    return out


if __name__ == "__main__":
    main()
