"""Collision-checking throughput of ``jaxplan.is_free`` and ``jaxplan.clearance``: configurations per second vs batch size.

Two checks (``--checks``): ``is_free`` (the yes/no test every planner stage runs, with a 0.01 m
obstacle margin) and ``clearance`` (the signed minimum distance, what the field and a user's
``jax.grad`` need); on request a third, ``is_free_whole_table``: ``is_free`` testing the whole S × S
self-collision table instead of the arm's ``self_blocks`` (the A/B of that layout), and
``is_fused``: :func:`jaxplan.fused.is_free`, the same test as one Pallas kernel (``--fused-block``
configurations a program, ``--fused-warps`` warps; on a machine without a GPU it runs in Pallas'
interpreter, so its CPU rows time the interpreter, not the kernel).

Arm: the MotionBenchMaker UR5 sphere model (``arms.from_urdf(ur5_spherized.urdf, srdf=ur5.srdf)``,
40 spheres, SRDF self-collision pairs) when the file is found (``$JAXPLAN_MBM_DIR``,
``../shared/mbm``, ``wheels/mbm``), else ``arms.ur5()``; ``--urdf/--srdf`` or ``--arm ur5`` override.
Scenes: 8, 20 and 64 random spheres (radius 0.05–0.12 m) in the arm's workspace, no ground.
Configurations: uniform within the joint limits. Batches 1 … 1M; past ``--chunk`` configurations
``lax.map`` runs the fused kernel chunk by chunk (bounded memory).

Each row: compile time (``jit(...).lower(q).compile()``, apart), the median of ``--repeats`` warm
calls (on a GPU after half a second of back-to-back calls, ``_bench.warm_up``, so the card has left
its idle clock), configurations per second, the same for a stream of calls (``--repeats`` calls
enqueued back to back and waited for together, ``_bench.streamed``: a Monte-Carlo run's batches,
where JAX's asynchronous dispatch hides each call's host launch and wake-up, ~0.25 ms on the H100),
the FLOPs per configuration (an analytic count of the useful arithmetic — FK, sphere centres,
sphere–obstacle and self-pair distances — and XLA's own count from the compiled HLO), and the achieved fraction of the device's FP32 peak (the H100's 67
TFLOP/s non-tensor FP32 unless the device kind says otherwise; on CPU an estimate from cores,
clock and SIMD width). Writes ``<out>/01_collision_throughput.json`` and ``.csv``.

  python experiments/01_collision_throughput.py                 # CPU, batches up to 1M
  python experiments/01_collision_throughput.py --small         # smoke test
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

import jaxplan as jp

NAME = "01_collision_throughput"
BATCHES = (1, 16, 256, 4096, 65536, 1 << 20)


def random_scene(arm: jp.Arm, n_obstacles: int, seed: int) -> jp.Scene:
    """``n_obstacles`` spheres of radius 0.05–0.12 m within 0.8 m of the arm's base (no ground)."""
    rng = np.random.default_rng(seed)
    base = np.asarray(arm.T_world_base)[:3, 3]
    c = base + rng.uniform([-0.8, -0.8, -0.2], [0.8, 0.8, 0.9], (n_obstacles, 3))
    return jp.scenes.from_primitives(spheres=(c, rng.uniform(0.05, 0.12, n_obstacles)))


def analytic_flops(arm: jp.Arm, n_obstacles: int) -> int:
    """FLOPs of one check (either; the same distances decide both) against ``n_obstacles`` spheres (useful arithmetic only).

    FK: per joint a Rodrigues rotation (~25, sin/cos as one each) and two 4×4 products (2 × 112),
    plus the tool product (112); sphere centres: 18 per sphere (3×3 rotation + translation);
    sphere–sphere signed distance: 12 per pair (3 sub, 3 mul, 2 add, sqrt, 2 radius subtractions,
    min); self pairs: 11 each.
    """
    n, S, P = arm.n_joints, arm.n_spheres, int(arm.self_pair.shape[0])
    return (25 + 224) * n + 112 + 18 * S + 12 * S * n_obstacles + 11 * P


def _xla_flops(compiled) -> float | None:
    try:
        ca = compiled.cost_analysis()
        ca = ca[0] if isinstance(ca, (list, tuple)) else ca
        return float(ca.get("flops")) if ca and ca.get("flops") is not None else None
    except Exception:  # noqa: BLE001 - cost analysis is optional per backend
        return None


CHECKS = {
    "is_free": lambda arm, s, q: jp.is_free(arm, s, q, 0.01),
    "clearance": lambda arm, s, q: jp.clearance(arm, s, q),
    "is_free_whole_table": lambda arm, s, q: jp.is_free(_bench.whole_self_table(arm), s, q, 0.01),
    "is_fused": lambda arm, s, q, block=None, warps=None: jp.fused.is_free(arm, s, q, 0.01, block=block, num_warps=warps),
}
FUSED = ("is_fused",)  # checks that tile their own batch (no lax.map chunks)


def boundary_gap(arm: jp.Arm, scene: jp.Scene, q, margin: float) -> float:
    """The largest, over configurations ``q``, of each one's nearest approach to a decision of
    ``is_free``: ``min(|d_obstacle − margin|, |d_self|)`` over all its sphere tests, m (float32 distances).
    Configurations that two checks answer differently should all lie within float32 rounding
    of a contact (``jaxplan.fused``: ~1 µm)."""
    c = jp.kinematics.sphere_centers(arm, q)
    d_obs = np.asarray(jp.geometry.obstacle_distances(scene, c, arm.sphere_radius), np.float64)
    d_self = np.asarray(jp.geometry.self_distances(arm, c), np.float64)
    gap = np.minimum(np.abs(d_obs - margin).min(-1).min(-1), np.abs(d_self).min(-1))
    return float(gap.max())


def measure(arm, scene, batch: int, repeats: int, chunk: int, seed: int = 0, check: str = "clearance", **kw) -> dict:
    def one(s, q):
        return CHECKS[check](arm, s, q, **kw)

    if check in FUSED:
        chunk = batch
    f = jax.jit(one if batch <= chunk else lambda s, q: jax.lax.map(lambda x: one(s, x), q, batch_size=chunk))
    q = jax.random.uniform(jax.random.PRNGKey(seed), (batch, arm.n_joints), minval=arm.lower, maxval=arm.upper)
    t0 = time.perf_counter()
    compiled = f.lower(scene, q).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(scene, q))
    warm = time.perf_counter() - t0
    reps = repeats if warm < 1.0 else max(2, min(repeats, int(8.0 / warm)))  # big CPU batches: fewer repeats
    _bench.warm_up(lambda: jax.block_until_ready(compiled(scene, q)))
    _, times = _bench.timed(lambda: jax.block_until_ready(compiled(scene, q)), reps)
    med = float(np.median(times))
    stream = float(np.median(_bench.streamed(lambda: compiled(scene, q), reps, rounds=3 if reps * warm < 1.0 else 1)))
    xla = _xla_flops(compiled) if batch <= chunk and check not in FUSED else None
    out = {"check": check, "batch": batch, "compile_s": compile_s, "median_s": med, "min_s": float(min(times)), "repeats": reps,
           "configs_per_s": batch / med, "streamed_s": stream, "streamed_configs_per_s": batch / stream, "xla_flops_per_config": xla / batch if xla else None}
    if check in FUSED:  # the same answers as jaxplan.is_free on these configurations?
        ref = jax.jit(lambda s, q: jax.lax.map(lambda x: CHECKS["is_free"](arm, s, x), q, batch_size=min(batch, 1 << 16)))(scene, q)
        differ = np.flatnonzero(np.asarray(compiled(scene, q)) != np.asarray(ref))
        out["disagree_with_is_free"] = int(differ.size)
        out["disagree_band_m"] = boundary_gap(arm, scene, q[differ], 0.01) if differ.size else None
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--small", action="store_true", help="tiny sizes for the smoke test")
    p.add_argument("--max-batch", type=int, default=1 << 20)
    p.add_argument("--obstacles", type=int, nargs="+", default=[8, 20, 64])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--chunk", type=int, default=1 << 16, help="configurations per fused call (lax.map past it)")
    p.add_argument("--arm", choices=["auto", "mbm", "ur5"], default="auto")
    p.add_argument("--checks", nargs="+", choices=list(CHECKS), default=None,
                   help="default: is_free and clearance, and is_fused on a GPU (elsewhere it would time Pallas' interpreter)")
    p.add_argument("--fused-block", type=int, default=None, help="is_fused: configurations a kernel program (default: the kernel's)")
    p.add_argument("--fused-warps", type=int, default=None, help="is_fused: GPU warps a kernel program (default: the kernel's)")
    p.add_argument("--urdf", default=None)
    p.add_argument("--srdf", default=None)
    p.add_argument("--peak-tflops", type=float, default=None, help="FP32 peak to use for the roofline fraction")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.max_batch, args.obstacles, args.repeats = 64, [8], 2
    arm, arm_label = _bench.bench_arm(args.urdf, args.srdf, args.arm)
    dev = _bench.device_info()
    if args.checks is None:
        args.checks = ["is_free", "clearance"] + (["is_fused"] if dev.get("platform") == "gpu" else [])
    peak = args.peak_tflops * 1e12 if args.peak_tflops else dev["fp32_peak_flops"]
    batches = [b for b in BATCHES if b < args.max_batch] + [args.max_batch]  # a --max-batch off the ladder is measured too
    rows = []
    print(f"{arm.name}: {arm.n_spheres} spheres, {int(arm.self_pair.shape[0])} self pairs; {dev['device']}")
    print(f"{'check':>9} {'obstacles':>9} {'batch':>8} {'compile s':>10} {'run ms':>10} {'configs/s':>12} {'streamed':>10} {'FLOP/cfg':>9} {'% peak':>7}")
    for n_obs in args.obstacles:
        scene = random_scene(arm, n_obs, seed=n_obs)
        fl = analytic_flops(arm, n_obs)
        for check, b in ((c, b) for c in args.checks for b in batches):
            kw = {"block": args.fused_block, "warps": args.fused_warps} if check in FUSED else {}
            r = measure(arm, scene, b, args.repeats, args.chunk, check=check, **kw)
            r.update(kw, obstacles=n_obs, flops_per_config=fl, achieved_flops=fl * r["configs_per_s"])
            r["roofline_fraction"] = r["achieved_flops"] / peak if peak else None
            rows.append(r)
            pct = f"{100 * r['roofline_fraction']:.2f}" if peak else "-"
            dis = f" {r['disagree_with_is_free']} differ from is_free" if "disagree_with_is_free" in r else ""
            dis += f" (within {1e6 * r['disagree_band_m']:.2f} µm of a contact)" if r.get("disagree_band_m") is not None else ""
            print(f"{check:>9} {n_obs:>9} {b:>8} {r['compile_s']:>10.2f} {1e3 * r['median_s']:>10.3f} {r['configs_per_s']:>12.3g} {r['streamed_configs_per_s']:>10.3g} {fl:>9} {pct:>7}{dis}")
            _write(args, arm, arm_label, peak, dev, rows)  # after every batch: a run cut short keeps what it measured
    return _write(args, arm, arm_label, peak, dev, rows)


def _write(args, arm, arm_label, peak, dev, rows) -> dict:
    out = {
        "experiment": NAME,
        "command": _bench.command_line(),
        "arm": arm.name,
        "arm_source": arm_label,
        "n_spheres": arm.n_spheres,
        "self_pairs": int(arm.self_pair.shape[0]),
        "chunk": args.chunk,
        "peak_flops": peak,
        **dev,
        "rows": rows,
    }
    _bench.write_json(args.out, NAME, out)
    with open(os.path.join(args.out, NAME + ".csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
        w.writeheader()
        w.writerows(rows)
    return out


if __name__ == "__main__":
    main()
