"""What a first ``plan_batch`` call compiles, by program, and how the subset sizes' ladder trades it against warm time.

A batch's later stages run on shrinking subsets (the stuck problems, the unfinished APF runs and
trees of each round, the escapes), each padded to a size of a ladder
(:func:`jaxplan.batch.subset_bucket`; the device A*'s own regrouping,
:data:`jaxplan.astar.DEVICE_LADDER`). Every size a stage reaches compiles that stage's program
anew, so a coarser ladder compiles fewer programs, while each subset pads to more rows.

Each ``--variants`` entry runs in its own fresh process (no persistent compilation cache), on the
same ``--B`` table-top problems (20 spheres + table, 8 scenes, the benchmark arm):
``GROWTH:FLOOR:AGROWTH[:WORKERS]`` sets ``batch.SUBSET_GROWTH`` of the platform (``b`` for two
sizes an octave, :func:`jaxplan.batch.bucket`), the device A*'s ladder (``floor · agrowth^k``) and,
optionally, the threads that compile a stage's smaller sizes ahead
(``jaxplan.compiling.AHEAD_WORKERS``; 0: none). The landed ladder on an accelerator is ``2:256:2``
(before session 35: ``b:1:2``). Settings after commas are the process's environment, e.g.
``2:256:2,PYTHONPATH=old`` (another jaxplan tree) or ``2:256:2,XLA_FLAGS=--xla_gpu_kernel_cache_file=/tmp/k.pb``
(XLA's kernel cache file; session 37 on an H100: it served jaxplan's per-size collision kernels with
wrong results, 39.6 % of the problems solved against 92.3 %, so jaxplan never sets it). The
process times the first call, then ``--warm`` warm calls, and tallies the XLA compilations of the
first call by program (JAX's ``backend_compile_duration`` events: count and seconds). The JSON is
written after every process, so a run cut short keeps what it measured. With ``--parallel`` the
processes start together (their first calls compile side by side on the host's cores: 16 on the
device machine, where the landed ladder's first call read 274 s so against 340 s alone on another
H200), wait until every first call is done, and take turns for the warm calls, so no warm call
shares the GPU.

  python experiments/23_compile_buckets.py --B 4096 --variants b:1:2 2:256:2      # GPU: two sizes an octave against the landed doubling
  python experiments/23_compile_buckets.py --B 4096 --variants 2:256:2 2:256:2:8  # GPU: without and with 8 threads compiling ahead
  python experiments/23_compile_buckets.py --B 4096 --parallel --variants b:1:2 4:256:4 2:256:2   # side by side
  python experiments/23_compile_buckets.py --B 4096 --parallel --variants 2:256:2 "2:256:2,PYTHONPATH=$PWD/old_tree"   # two trees
  python experiments/23_compile_buckets.py --small                                 # smoke test (CPU)
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

NAME = "23_compile_buckets"


def parse_variant(text: str) -> dict:
    """``GROWTH:FLOOR:AGROWTH[:WORKERS][,NAME=VALUE...]`` → the subset growth (None for ``b``), the
    device A*'s ladder, the threads that compile ahead (``jaxplan.compiling.AHEAD_WORKERS``; the
    platform's default when left out) and the process's extra environment variables (``env``)."""
    text, *assign = text.split(",")
    env = {}
    for a in assign:
        name, eq, value = a.partition("=")
        if not (eq and name.isidentifier()):
            raise SystemExit(f"--variants: environment settings are NAME=VALUE, got {a!r}")
        env[name] = value
    try:
        g, f, a, *w = text.split(":")
        if len(w) > 1:
            raise ValueError
        out = {"subset_growth": None if g == "b" else int(g), "astar_floor": int(f), "astar_growth": int(a),
               "ahead_workers": int(w[0]) if w else None, "env": env}
    except ValueError:
        raise SystemExit(f"--variants entries are GROWTH:FLOOR:AGROWTH[:WORKERS] (e.g. b:1:2 or 2:256:2:0), got {text!r}") from None
    if ((out["subset_growth"] is not None and out["subset_growth"] < 2) or out["astar_floor"] < 1 or out["astar_growth"] < 2
            or (out["ahead_workers"] is not None and out["ahead_workers"] < 0)):
        raise SystemExit(f"--variants {text!r}: growths must be >= 2, the floor >= 1 and the workers >= 0")
    return out


def child(args) -> dict:
    """One process: set the ladder, tally the first call's compilations, time the warm calls."""
    import jax

    import jaxplan as jp
    from jaxplan import astar, batch, compiling

    v = parse_variant(args.variants[0])
    for platform in batch.SUBSET_GROWTH:
        batch.SUBSET_GROWTH[platform] = v["subset_growth"]
    astar.DEVICE_LADDER.update(floor=v["astar_floor"], growth=v["astar_growth"])
    if v["ahead_workers"] is not None:
        compiling.AHEAD_WORKERS["accelerator"] = v["ahead_workers"]
    v["ahead_workers"] = compiling.ahead_workers()  # what ran
    tally: dict = collections.defaultdict(lambda: [0, 0.0])
    recording = [True]

    def listen(event: str, seconds: float, **kw) -> None:
        if recording[0] and event == "/jax/core/compile/backend_compile_duration":
            name = str(kw.get("fun_name", "?"))
            tally[name][0] += 1
            tally[name][1] += seconds

    jax.monitoring.register_event_duration_secs_listener(listen)
    ps = _bench.tabletop_problems(args.B, 20, args.seed, which=args.arm)
    key = jax.random.PRNGKey(args.seed)
    clock = _bench.StageClock()

    def call():
        clock.start()
        return jp.plan_batch(ps["arm"], ps["scene"], ps["q_start"], ps["q_goal"], key=key, on_invalid="status", progress=clock)

    t = time.perf_counter()
    first = call()
    t_first = time.perf_counter() - t
    recording[0] = False
    print(f"[{args.variants[0]}] first call {t_first:.1f} s, {sum(c for c, _ in tally.values())} compiles "
          f"{sum(s for _, s in tally.values()):.1f} s", flush=True)  # seen even if the process is cut short
    if args.sync:  # processes run side by side: wait for every first call, then take the GPU in turns
        open(os.path.join(args.sync, f"first_{os.getpid()}"), "w").close()
        t_wait = time.perf_counter()
        while sum(f.startswith("first_") for f in os.listdir(args.sync)) < args.sync_n and time.perf_counter() - t_wait < 3600:
            time.sleep(0.5)
    warm, res, stages = [], first, {}
    for _ in range(args.warm):
        with _turn(args.sync):
            t = time.perf_counter()
            res = call()
            warm.append(time.perf_counter() - t)
        stages = dict(clock.seconds)
    same = bool(np.array_equal(np.asarray(first.status), np.asarray(res.status)))
    top = sorted(tally.items(), key=lambda kv: -kv[1][1])
    return {"variant": args.variants[0], **v, "jaxplan": os.path.dirname(jp.__file__), "jaxplan_source": compiling.source_hash()[:12],
            "compiler_options": compiling.compiler_options(),
            "B": args.B, "first_call_s": t_first, "warm_s": warm,
            "warm_median_s": float(np.median(warm)) if warm else None,
            "plans_per_s": args.B / float(np.median(warm)) if warm else None,
            "compiles": int(sum(c for c, _ in tally.values())), "compile_s": float(sum(s for _, s in tally.values())),
            "by_program": {k: {"count": c, "seconds": s} for k, (c, s) in top},
            "stage_s": stages, "first_equals_warm_status": same, "describe": ps["describe"], **_bench.summary(res)}


class _turn:
    """An exclusive lock on ``<sync>/lock`` (no-op without ``sync``): one process's warm call at a time."""

    def __init__(self, sync: str | None):
        self.path, self.f = (os.path.join(sync, "lock") if sync else None), None

    def __enter__(self):
        if self.path:
            import fcntl

            self.f = open(self.path, "w")
            fcntl.flock(self.f, fcntl.LOCK_EX)

    def __exit__(self, *exc):
        if self.f is not None:
            self.f.close()  # releases the lock


def run_child(argv: list[str]) -> dict:
    with tempfile.NamedTemporaryFile("r", suffix=".json", delete=False) as f:
        target = f.name
    env = dict(os.environ)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env.update(parse_variant(argv[argv.index("--variants") + 1])["env"])
    t0 = time.perf_counter()
    rc = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", "--result", target] + argv, env=env, check=False).returncode
    if rc != 0:  # a failed process still counts at the barrier, so the others' warm calls go on
        if "--sync" in argv:
            open(os.path.join(argv[argv.index("--sync") + 1], f"first_failed_{target[-12:-5]}"), "w").close()
        os.unlink(target)
        return {"variant": argv[argv.index("--variants") + 1], "error": f"the process exited with {rc}",
                "process_wall_s": time.perf_counter() - t0}
    with open(target) as f:
        r = json.load(f)
    os.unlink(target)
    r["process_wall_s"] = time.perf_counter() - t0
    return r


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--B", type=int, default=4096, help="problems per plan_batch call")
    p.add_argument("--variants", nargs="+", default=["b:1:2", "2:256:2"],
                   help="ladders, one process each: GROWTH:FLOOR:AGROWTH (see the module docstring)")
    p.add_argument("--warm", type=int, default=2, help="warm calls after the first")
    p.add_argument("--arm", choices=["auto", "mbm", "ur5"], default="auto")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--top", type=int, default=8, help="programs printed per process")
    p.add_argument("--parallel", action="store_true",
                   help="run the processes side by side (their compiles overlap on the host's cores); the warm calls "
                        "wait for every first call and then run one at a time")
    p.add_argument("--small", action="store_true", help="smoke test: 4 problems, the D-H UR5, one warm call")
    p.add_argument("--out", default="experiments/results")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--result", default=None, help=argparse.SUPPRESS)
    p.add_argument("--sync", default=None, help=argparse.SUPPRESS)
    p.add_argument("--sync-n", type=int, default=1, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    for v in args.variants:
        parse_variant(v)
    if args.child:
        with open(args.result, "w") as f:
            json.dump(child(args), f)
        return {}
    if args.small:
        args.B, args.arm, args.warm = 4, "ur5", 1
    if args.B < 1 or args.warm < 0:
        raise SystemExit(f"--B must be >= 1 and --warm >= 0, got {args.B} and {args.warm}")
    rows: list[dict] = []
    out: dict = {}
    common = ["--B", str(args.B), "--warm", str(args.warm), "--arm", args.arm, "--seed", str(args.seed)]
    if args.parallel:
        sync = tempfile.mkdtemp(prefix="jaxplan_e23_")
        extra = ["--sync", sync, "--sync-n", str(len(args.variants))]
        with concurrent.futures.ThreadPoolExecutor(len(args.variants)) as pool:
            done = pool.map(lambda v: run_child(common + extra + ["--variants", v]), args.variants)
    else:
        done = (run_child(common + ["--variants", v]) for v in args.variants)
    for v, r in zip(args.variants, done):
        r["parallel"] = args.parallel
        rows.append(r)
        out = {"experiment": NAME, "command": _bench.command_line(), "B": args.B, **_bench.device_info(), "rows": rows}
        _bench.write_json(args.out, NAME, out)  # after every process: a run cut short keeps what it measured
        if "error" in r:
            print(f"{v:>10}: {r['error']}")
            continue
        warm = f"{r['warm_median_s']:.2f} s ({r['plans_per_s']:.0f} plans/s)" if r["warm_s"] else "-"
        print(f"{v:>10}: first call {r['first_call_s']:7.1f} s, {r['compiles']} compiles {r['compile_s']:.1f} s; warm {warm}; "
              f"success {r['success']:.3f}, median path {r['median_joint_path_length_rad']}")
        for name, c in list(r["by_program"].items())[: args.top]:
            print(f"{'':12}{name:<40} {c['count']:4d} x  {c['seconds']:7.1f} s")
    return out


if __name__ == "__main__":
    main()
