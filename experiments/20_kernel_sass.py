"""Registers, spills and instruction counts of the one-kernel collision test (:mod:`jaxplan.fused`), without a GPU.

The fused kernel's speed on a GPU depends on what the compiler makes of it: how many registers a
thread holds (so how many warps an SM keeps in flight), whether values spill to local memory, how
many instructions one configuration runs. This script lowers each variant's kernel for CUDA on any
machine (``jax.export``: Pallas emits the kernel as Triton IR), compiles that IR with the ``triton``
package for an H100 (sm_90a) and reads the binary's resource usage and SASS with the ``cuobjdump``
it ships (``pip install triton``; without it only the Triton IR's operation count is reported).

Per variant: registers a thread, stack frame (spilled values live there), SASS instructions, the
obstacle loop's body, and an estimate of the instructions one configuration executes: the static
count plus the loop body once more per extra obstacle slot (the sine/cosine slow paths are counted
though a joint angle within ±2π never takes them). The estimate is a compiler-side count, not a
timing: ``experiments/19_kernel_ab.py`` on the GPU decides. The Triton and ptxas versions here need
not be the ones inside the GPU machine's jaxlib, and they differ in effect: in session 33 this build
of the landed form ran ~8,400 instructions a configuration against ~11,700 for the form before it,
yet on an H100 (jax 0.11.2) the two kernels took 427 and 430 µs for 2²⁰ configurations (``ncu``).

  python experiments/20_kernel_sass.py                                  # the installed kernel
  python experiments/20_kernel_sass.py --variants new=jaxplan/fused.py old=old_fused.py
"""

from __future__ import annotations

import argparse
import collections
import importlib
import os
import re
import subprocess
import sys
import tempfile

import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

import jaxplan as jp

NAME = "20_kernel_sass"
_ab = importlib.import_module("19_kernel_ab")
_random_scene = importlib.import_module("01_collision_throughput").random_scene


def triton_ir(mod, arm, scene, batch: int, kw: dict) -> str:
    """The Triton IR (MLIR text) of ``mod.is_free``'s kernel, lowered for CUDA on this machine."""
    q = jnp.zeros((batch, arm.n_joints), jnp.float32)
    seen = jp.fused.triton_ir(lambda s, q: mod.is_free(arm, s, q, 0.01, interpret=False, **kw), scene, q)
    if len(seen) != 1:
        raise SystemExit(f"expected one Triton kernel in {mod.__file__}'s is_free, lowered {len(seen)}")
    return seen[0]


def sass_stats(ttir: str, num_warps: int, trips: int) -> dict:
    """Compiles Triton IR for sm_90a (``triton`` package) and reads its resource usage and SASS."""
    import triton
    from triton.backends.compiler import GPUTarget

    os.environ.setdefault("TRITON_DEFAULT_FP_FUSION", "1")  # Triton's default (fused multiply-adds), stated
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "kernel.ttir")
        with open(src, "w") as f:
            f.write(ttir)
        k = triton.compile(src, target=GPUTarget("cuda", 90, 32), options={"num_warps": num_warps, "num_stages": 1})
        cubin = os.path.join(d, "kernel.cubin")
        with open(cubin, "wb") as f:
            f.write(k.asm["cubin"])
        tool = os.path.join(os.path.dirname(triton.__file__), "backends", "nvidia", "bin", "cuobjdump")
        usage = subprocess.run([tool, "-res-usage", cubin], capture_output=True, text=True, check=True).stdout
        sass = subprocess.run([tool, "-sass", cubin], capture_output=True, text=True, check=True).stdout
    reg, stack = (int(re.search(rf"{k}:(\d+)", usage).group(1)) for k in ("REG", "STACK"))
    ins = []  # (address, opcode)
    for line in sass.splitlines():
        m = re.match(r"\s+/\*([0-9a-f]{4,})\*/\s+(.*?)\s*;", line)
        if m:
            text = m.group(2).split(None, 1)[1] if m.group(2).startswith("@") else m.group(2)
            ins.append((int(m.group(1), 16), text))
    back = [(a, int(t.split("0x")[1], 16)) for a, t in ins if t.startswith("BRA") and "0x" in t and int(t.split("0x")[1], 16) < a]
    lo, hi = max(back, key=lambda b: b[0] - b[1])[::-1] if back else (0, -1)  # the largest loop: the obstacle slots
    body = [t for a, t in ins if lo <= a <= hi]
    ops = lambda xs: collections.Counter(t.split()[0].split(".")[0] for t in xs)
    return {"registers": reg, "stack_bytes": stack, "sass_instructions": len(ins), "loop_body_instructions": len(body),
            "est_instructions_per_config": len(ins) + (trips - 1) * len(body),
            "local_memory_instructions": sum(ops(t for _, t in ins)[o] for o in ("LDL", "STL")),
            "opcodes": dict(ops(t for _, t in ins).most_common(12)), "loop_opcodes": dict(ops(body).most_common(8)),
            "triton": triton.__version__}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--variants", nargs="+", default=None, help="label=path[:k=v,...] as in 19; default: the installed jaxplan/fused.py")
    p.add_argument("--obstacles", type=int, default=20)
    p.add_argument("--batch", type=int, default=1 << 20, help="configurations of the lowered call (sets the block where fewer than 128)")
    p.add_argument("--small", action="store_true", help="smoke test: 8 obstacles")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.obstacles = 8
    if not args.variants:
        args.variants = [f"current={jp.fused.__file__}"]
    try:
        import triton  # noqa: F401
        has_triton = True
    except ImportError:
        has_triton = False
        print("the triton package is not installed (pip install triton): reporting the Triton IR's size only")
    arm, arm_label = _bench.bench_arm()
    scene = _random_scene(arm, args.obstacles, seed=args.obstacles)
    rows = []
    print(f"{arm.name}: {arm.n_spheres} spheres, {int(arm.self_pair.shape[0])} self pairs; {args.obstacles} obstacle slots")
    print(f"{'variant':>12} {'IR ops':>7} {'regs':>5} {'stack B':>8} {'SASS':>6} {'loop':>5} {'est/config':>10} {'LDL+STL':>8}")
    for spec in args.variants:
        label, mod, kw = _ab.load_variant(spec)
        ttir = triton_ir(mod, arm, scene, args.batch, kw)
        row = {"variant": label, "file": mod.__file__, "kwargs": kw, "obstacles": args.obstacles,
               "ttir_ops": sum(1 for ln in ttir.splitlines() if re.match(r"\s+(%\S+ = )?\w+\.\w+", ln))}
        if has_triton:
            _, num_warps = jp.fused.launch_shape(args.batch, kw.get("block"), kw.get("num_warps"))
            row.update(sass_stats(ttir, num_warps, scene.capacity("sphere")))
        rows.append(row)
        g = lambda k, row=row: str(row.get(k, "-"))
        print(f"{label:>12} {row['ttir_ops']:>7} {g('registers'):>5} {g('stack_bytes'):>8} {g('sass_instructions'):>6} "
              f"{g('loop_body_instructions'):>5} {g('est_instructions_per_config'):>10} {g('local_memory_instructions'):>8}")
    out = {"experiment": NAME, "command": _bench.command_line(), "arm": arm.name, "arm_source": arm_label,
           **_bench.device_info(), "target": "cuda sm_90a (compiled here, not run)", "rows": rows}
    _bench.write_json(args.out, NAME, out)
    return out


if __name__ == "__main__":
    main()
