"""A/B of forms of the one-kernel collision test (:mod:`jaxplan.fused`), all in one process.

Each variant is a copy of ``jaxplan/fused.py`` (``label=path``, e.g. the file of an earlier commit:
``git show <rev>:jaxplan/fused.py > old_fused.py``), optionally with ``is_free`` keywords
(``label=path:block=64,num_warps=2``). Every variant checks the same configurations (uniform within
the joint limits) against 01's random-sphere scenes (``--obstacles``) or the demo's orchard
(``--orchard 0.25``, seed 0: spheres, capsules and ellipsoids); the warm calls of the variants alternate, so a
drift of the machine reaches them all alike, after half a second of them back to back on a GPU
(``_bench.warm_up``: the card leaves its idle clock). Per variant and batch: compile time (apart), the median
warm call, configurations per second, the ratio to the first variant, the same for streams of calls
(``--repeats`` calls enqueued back to back and waited for together, ``_bench.streamed``, three streams
a variant, alternating), and how many configurations it answers otherwise than :func:`jaxplan.is_free`.

``--second-program``: the compile time of a second jitted program around the same kernel (the first
variant), to see whether a kernel compiled once is reused by the next program that calls it.

  python experiments/19_kernel_ab.py --variants new=jaxplan/fused.py old=old_fused.py
  python experiments/19_kernel_ab.py --small        # smoke test: the installed kernel alone
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

import jaxplan as jp

NAME = "19_kernel_ab"
_random_scene = importlib.import_module("01_collision_throughput").random_scene


def load_variant(spec: str):
    """``label=path[:k=v,...]`` → (label, module, keywords of its ``is_free``)."""
    label, rest = spec.split("=", 1)
    path, _, kw = rest.partition(":")
    name = f"jaxplan._ab_{label}"  # inside the package, so the copy's relative imports resolve
    s = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(s)
    sys.modules[name] = mod
    s.loader.exec_module(mod)
    kwargs = {k: int(v) for k, v in (x.split("=") for x in kw.split(",") if x)}
    return label, mod, kwargs


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--variants", nargs="+", default=None, help="label=path[:k=v,...]; default: the installed jaxplan/fused.py")
    p.add_argument("--batches", type=int, nargs="+", default=[1 << 16, 1 << 20])
    p.add_argument("--obstacles", type=int, nargs="+", default=None, help="random-sphere scenes (default: 20, unless --orchard)")
    p.add_argument("--orchard", type=float, nargs="+", default=[], help="obstacle ratios of orchard scenes (the demo's: 0.25)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--second-program", action="store_true")
    p.add_argument("--small", action="store_true", help="tiny sizes for the smoke test")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.batches, args.obstacles, args.repeats = [64], [8], 2
    if not args.variants:
        args.variants = [f"current={jp.fused.__file__}"]
    arm, arm_label = _bench.bench_arm()
    dev = _bench.device_info()
    variants = [load_variant(v) for v in args.variants]
    rows, extra = [], {}
    print(f"{arm.name}: {arm.n_spheres} spheres, {int(arm.self_pair.shape[0])} self pairs; {dev['device']}")
    print(f"{'variant':>12} {'obstacles':>9} {'batch':>8} {'compile s':>10} {'run ms':>9} {'configs/s':>11} {'ratio':>6} {'stream ms':>9} {'ratio':>6} {'differ':>6}")
    if args.obstacles is None:
        args.obstacles = [] if args.orchard else [20]
    scenes = [(f"orchard{r}", jp.scenes.orchard(0, r)) for r in args.orchard] + [(n, _random_scene(arm, n, seed=n)) for n in args.obstacles]
    for n_obs, scene in scenes:
        for b in args.batches:
            q = jax.random.uniform(jax.random.PRNGKey(b), (b, arm.n_joints), minval=arm.lower, maxval=arm.upper)
            ref = np.asarray(jax.jit(lambda s, q, b=b: jax.lax.map(lambda x: jp.is_free(arm, s, x, 0.01), q, batch_size=min(b, 1 << 16)), static_argnames="b")(scene, q))
            compiled, here = [], []
            for label, mod, kw in variants:
                f = jax.jit(lambda s, q, mod=mod, kw=kw: mod.is_free(arm, s, q, 0.01, **kw))
                t0 = time.perf_counter()
                c = f.lower(scene, q).compile()
                here.append({"variant": label, "file": mod.__file__, "kwargs": kw, "obstacles": n_obs, "batch": b,
                             "compile_s": time.perf_counter() - t0, "disagree_with_is_free": int(np.sum(np.asarray(c(scene, q)) != ref))})
                compiled.append(c)
            times = [[] for _ in variants]
            _bench.warm_up(lambda cs=compiled, s=scene, x=q: [jax.block_until_ready(c(s, x)) for c in cs])
            for _ in range(args.repeats):  # alternate the variants
                for i, c in enumerate(compiled):
                    t0 = time.perf_counter()
                    jax.block_until_ready(c(scene, q))
                    times[i].append(time.perf_counter() - t0)
            stream = [[] for _ in variants]
            for _ in range(3):  # streams of --repeats calls, the variants alternating
                for i, c in enumerate(compiled):
                    stream[i] += _bench.streamed(lambda c=c, s=scene, x=q: c(s, x), args.repeats)
            for r, t, st in zip(here, times, stream):
                r.update(times_s=t, median_s=float(np.median(t)), configs_per_s=b / float(np.median(t)),
                         streamed_times_s=st, streamed_s=float(np.median(st)), streamed_configs_per_s=b / float(np.median(st)))
                r["ratio_to_first"] = here[0]["median_s"] / r["median_s"]
                r["streamed_ratio_to_first"] = here[0]["streamed_s"] / r["streamed_s"]
                print(f"{r['variant']:>12} {n_obs:>9} {b:>8} {r['compile_s']:>10.2f} {1e3 * r['median_s']:>9.3f} {r['configs_per_s']:>11.3g} "
                      f"{r['ratio_to_first']:>6.2f} {1e3 * r['streamed_s']:>9.3f} {r['streamed_ratio_to_first']:>6.2f} {r['disagree_with_is_free']:>6}")
            rows += here
            _bench.write_json(args.out, NAME, {"experiment": NAME, "command": _bench.command_line(), "arm": arm.name,
                                               "arm_source": arm_label, **dev, "rows": rows, **extra})
    if args.second_program:
        label, mod, kw = variants[0]
        scene = scenes[0][1]
        q = jnp.zeros((args.batches[0], arm.n_joints), jnp.float32)
        g = jax.jit(lambda s, q: mod.is_free(arm, s, q, 0.01, **kw) & (jnp.sum(q, -1) > -100.0))
        t0 = time.perf_counter()
        g.lower(scene, q).compile()
        extra["second_program_compile_s"] = time.perf_counter() - t0
        print(f"a second program around {label}'s kernel (batch {args.batches[0]}): compile {extra['second_program_compile_s']:.2f} s")
    out = {"experiment": NAME, "command": _bench.command_line(), "arm": arm.name, "arm_source": arm_label, **dev, "rows": rows, **extra}
    _bench.write_json(args.out, NAME, out)
    return out


if __name__ == "__main__":
    main()
