"""Collision-checking throughput of ``jaxplan.clearance``: configurations per second vs batch size.

For the UR5 sphere model (``arms.ur5()``, or the MotionBenchMaker spherized URDF with ``--urdf``)
against random-sphere scenes of 8, 20 and 64 obstacles, batch sizes 1 … 1M. Compile time is
measured apart from run time; run time is the median of ``--repeats`` calls after one warm-up.
Writes ``<out>/01_collision_throughput.json`` and ``.csv`` and prints a table.

  python experiments/01_collision_throughput.py                 # CPU, batches up to 1M
  python experiments/01_collision_throughput.py --small         # smoke test
  python experiments/01_collision_throughput.py --urdf ../shared/mbm/ur5_spherized.urdf --srdf ../shared/mbm/ur5.srdf
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import time

import jax
import numpy as np

import jaxplan as jp


def random_scene(n_obstacles: int, seed: int) -> jp.Scene:
    """``n_obstacles`` spheres of radius 0.05–0.12 m in the UR5's workspace, a ground plane below."""
    rng = np.random.default_rng(seed)
    c = rng.uniform([-0.8, -0.8, -0.2], [0.8, 0.8, 0.9], (n_obstacles, 3))
    return jp.scenes.from_primitives(spheres=(c, rng.uniform(0.05, 0.12, n_obstacles)), ground_z=-0.6)


CHUNK = 1 << 16  # configurations per fused call: bounds the [chunk, spheres, obstacles] distance buffer


def measure(arm, scene, batch: int, repeats: int, seed: int = 0) -> dict:
    one = lambda q: jp.clearance(arm, scene, q)  # noqa: E731
    # Past CHUNK configurations, lax.map runs the fused kernel chunk by chunk (memory stays bounded).
    f = jax.jit(one if batch <= CHUNK else lambda q: jax.lax.map(one, q, batch_size=CHUNK))
    q = jax.random.uniform(jax.random.PRNGKey(seed), (batch, arm.n_joints), minval=arm.lower, maxval=arm.upper)
    t0 = time.perf_counter()
    f.lower(q).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(f(q))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(q))
        times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    return {"batch": batch, "compile_s": compile_s, "median_s": med, "configs_per_s": batch / med}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--small", action="store_true", help="tiny sizes for the smoke test")
    p.add_argument("--max-batch", type=int, default=1 << 20)
    p.add_argument("--obstacles", type=int, nargs="+", default=[8, 20, 64])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--urdf", default=None)
    p.add_argument("--srdf", default=None)
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.max_batch, args.obstacles, args.repeats = 64, [8], 2
    arm = jp.arms.from_urdf(args.urdf, args.srdf) if args.urdf else jp.arms.ur5()
    batches = [b for b in (1, 16, 256, 4096, 65536, 1 << 20) if b <= args.max_batch]
    rows = []
    print(f"{'obstacles':>9} {'batch':>8} {'compile s':>10} {'run ms':>10} {'configs/s':>12}")
    for n_obs in args.obstacles:
        scene = random_scene(n_obs, seed=n_obs)
        for b in batches:
            r = measure(arm, scene, b, args.repeats)
            r["obstacles"] = n_obs
            rows.append(r)
            print(f"{n_obs:>9} {b:>8} {r['compile_s']:>10.2f} {1e3 * r['median_s']:>10.3f} {r['configs_per_s']:>12.3g}")
    dev = jax.devices()[0]
    out = {
        "experiment": "01_collision_throughput",
        "arm": arm.name,
        "n_spheres": arm.n_spheres,
        "self_pairs": int(arm.self_pair.shape[0]),
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "host": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "rows": rows,
    }
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "01_collision_throughput.json"), "w") as f:
        json.dump(out, f, indent=1)
    with open(os.path.join(args.out, "01_collision_throughput.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return out


if __name__ == "__main__":
    main()
