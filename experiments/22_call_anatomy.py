"""Where a warm call of the one-kernel collision test spends its time: the kernel against the whole call, each call waited for against a stream of calls.

For each batch, in one process, four jitted programs are timed two ways (``_bench.timed`` of calls
each waited for, and ``_bench.streamed``: ``--repeats`` calls enqueued back to back and waited for
together, the median of three streams):

- ``call``: ``jax.jit(jaxplan.fused.is_free)`` as a user calls it, from [N, n] joint angles and a scene;
- ``kernel``: the kernel alone (:func:`jaxplan.fused.launch`) on inputs already laid out (joint
  angles, margin, obstacle tables), so ``call − kernel`` is the work around the kernel;
- ``floor``: a program reading the same joint angles and writing one boolean each (``q[:, 0] > 0``),
  the runtime's own cost of a call of that size;
- then a ``jax.profiler`` trace of ``--trace-calls`` waited-for calls of ``call``, summed per event
  name, per call: the device kernels and the host's launch path (XLA's thunks, the CUDA graph launch).

A waited-for call pays its host launch and wake-up in series with the device's work; a stream hides
them behind the previous call's kernel (H100, 2²⁰ configurations: 0.15–0.3 ms in PJRT's ``Execute``
and XLA's command-buffer launch; with ``XLA_FLAGS=--xla_gpu_enable_command_buffer=`` a waited-for
call ran 1.13–1.34x faster on an H200, a stream not at all, ``experiments/results/h200/call_anatomy_cmdbuf``). On a CPU the kernel runs in Pallas' interpreter (``--small``
is the smoke test: 512 configurations).

  python experiments/22_call_anatomy.py                  # GPU: 2^20 and 2^22 configurations, 20 obstacles
  python experiments/22_call_anatomy.py --small
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import importlib
import json
import os
import sys
import tempfile

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

from jaxplan import fused

NAME = "22_call_anatomy"
_random_scene = importlib.import_module("01_collision_throughput").random_scene


def trace_events(fn, calls: int, top: int) -> list[dict]:
    """The ``top`` trace events by time per call over ``calls`` waited-for calls of ``fn``: thread
    group (host or device), name, µs a call, occurrences a call."""
    d = tempfile.mkdtemp()
    with jax.profiler.trace(d):
        for _ in range(calls):
            jax.block_until_ready(fn())
    files = sorted(glob.glob(os.path.join(d, "**", "*.trace.json.gz"), recursive=True))
    if not files:
        return []
    with gzip.open(files[-1]) as f:
        tr = json.load(f)
    events = tr["traceEvents"] if isinstance(tr, dict) else tr
    names = {e["pid"]: e["args"].get("name", "") for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    total, count = collections.defaultdict(float), collections.Counter()
    for e in events:
        name = e.get("name", "?")
        if e.get("ph") == "X" and not name.startswith("$"):  # "$file:line fn" are Python frames (the trace's own, block_until_ready)
            key = (names.get(e["pid"], "?"), name)
            total[key] += e.get("dur", 0) / calls
            count[key] += 1
    return [{"where": k[0], "name": k[1], "us_per_call": v, "per_call": count[k] / calls}
            for k, v in sorted(total.items(), key=lambda kv: -kv[1])[:top]]


def measure(arm, scene, N: int, repeats: int, trace_calls: int, top: int) -> dict:
    """One batch of ``N`` configurations: the three programs, waited for and streamed, and the trace."""
    c, kinds, slots, tables = fused.kernel_inputs(arm, scene)
    tabs = [jax.device_put(t) for t in tables]
    margin = jnp.full((1, 1), 0.01, jnp.float32)
    block, warps = fused.launch_shape(N)
    Np = -(-N // block) * block
    q = jax.random.uniform(jax.random.PRNGKey(N), (N, arm.n_joints), minval=arm.lower, maxval=arm.upper)
    qs = jnp.pad(q, ((0, Np - N), (0, 0)))
    call = jax.jit(lambda s, q: fused.is_free(arm, s, q, 0.01))
    kernel = jax.jit(lambda qs, m, *t: fused.launch(c, kinds, slots, qs, m, list(t), block, warps))
    floor = jax.jit(lambda q: q[:, 0] > 0)
    programs = {"call": lambda: call(scene, q), "kernel": lambda: kernel(qs, margin, *tabs), "floor": lambda: floor(q)}
    same = np.array_equal(np.asarray(programs["call"]()), np.asarray(programs["kernel"]())[:N] > 0)
    for fn in programs.values():
        jax.block_until_ready(fn())
    _bench.warm_up(lambda: jax.block_until_ready(programs["call"]()))
    row = {"batch": N, "block": block, "num_warps": warps, "kernel_answers_as_call": bool(same)}
    for name, fn in programs.items():
        _, waited = _bench.timed(lambda fn=fn: jax.block_until_ready(fn()), repeats)
        streamed = _bench.streamed(fn, repeats, rounds=3)
        row[name] = {"waited_s": float(np.median(waited)), "streamed_s": float(np.median(streamed)),
                     "configs_per_s": N / float(np.median(waited)), "streamed_configs_per_s": N / float(np.median(streamed))}
    row["around_kernel_waited_s"] = row["call"]["waited_s"] - row["kernel"]["waited_s"]
    row["waited_minus_streamed_s"] = row["call"]["waited_s"] - row["call"]["streamed_s"]
    row["trace"] = trace_events(programs["call"], trace_calls, top)
    return row


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1 << 20, 1 << 22])
    p.add_argument("--obstacles", type=int, default=20)
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--trace-calls", type=int, default=10)
    p.add_argument("--top", type=int, default=20, help="trace events kept a batch")
    p.add_argument("--small", action="store_true", help="smoke test: 512 configurations, 8 obstacles")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.batches, args.obstacles, args.repeats, args.trace_calls, args.top = [512], 8, 3, 2, 8
    arm, arm_label = _bench.bench_arm()
    dev = _bench.device_info()
    scene = _random_scene(arm, args.obstacles, seed=args.obstacles)
    rows = []
    print(f"{arm.name}: {arm.n_spheres} spheres; {args.obstacles} obstacles; {dev['device']}")
    print(f"{'batch':>8} {'program':>8} {'waited ms':>10} {'streamed ms':>12} {'configs/s':>10} {'streamed':>10}")
    for N in args.batches:
        row = {**measure(arm, scene, N, args.repeats, args.trace_calls, args.top), "obstacles": args.obstacles}
        for name in ("call", "kernel", "floor"):
            r = row[name]
            print(f"{N:>8} {name:>8} {1e3 * r['waited_s']:>10.3f} {1e3 * r['streamed_s']:>12.3f} {r['configs_per_s']:>10.3g} "
                  f"{r['streamed_configs_per_s']:>10.3g}")
        for e in row["trace"]:
            print(f"{'':>8} {e['us_per_call']:>9.1f} µs/call  x{e['per_call']:<4.1f} {e['where'][:14]:14s} {e['name'][:70]}")
        rows.append(row)
        _bench.write_json(args.out, NAME, {"experiment": NAME, "command": _bench.command_line(), "arm": arm.name,
                                           "arm_source": arm_label, **dev, "rows": rows})
    return {"experiment": NAME, "command": _bench.command_line(), "arm": arm.name, "arm_source": arm_label, **dev, "rows": rows}


if __name__ == "__main__":
    main()
