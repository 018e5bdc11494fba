"""Trajectory refinement after the planner (``jp.refine``) on orchard problems: before vs after.

Plans ``--n`` orchard problems with ``jp.plan_batch`` (the paper's method), refines every solved path
(optax over the interior waypoints: length + smoothness + clearance hinge, re-checked in JAX and
native MuJoCo), and reports per problem and in summary: joint-space and end-effector path length,
minimum clearance along the dense path (JAX model, 0.01 rad samples), the smoothness term, and the
success count validated by native MuJoCo before and after. Writes ``<out>/31_refine.json``.

  python experiments/31_refine.py --n 32          # CPU, a few minutes
  python experiments/31_refine.py --small         # smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxplan as jp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import write_json  # noqa: E402
from jaxplan.refine import objective
from jaxplan.validate import densify


def _min_clearance(arm, scene, path, nw) -> np.ndarray:
    """[B] least clearance (m) over the dense samples (≤ 0.01 rad apart) of each path."""
    q, mask = densify(path, nw, 0.01)
    d = np.asarray(jax.jit(jax.vmap(lambda x: jp.clearance(arm, scene, x)))(jnp.asarray(q, jnp.float32)))
    return np.where(np.asarray(mask), d, np.inf).min(-1)


def _smoothness(arm, scene, path, nw) -> np.ndarray:
    f = jax.jit(jax.vmap(lambda p, c: objective(arm, scene, p, c).smoothness))
    return np.asarray(f(jnp.asarray(path, jnp.float32), jnp.asarray(nw, jnp.int32)))


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=32, help="problems")
    p.add_argument("--ratio", type=float, default=0.25)
    p.add_argument("--iters", type=int, default=150, help="Adam iterations of the refinement")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.n, args.iters = 2, 20
    scene, info = jp.scenes.orchard(seed=args.seed, obstacle_ratio=args.ratio, n_targets=8, return_info=True)
    arm = jp.problems.orchard_arm()
    probs = jp.problems.orchard_problems(arm, scene, args.n, key=jax.random.PRNGKey(args.seed), approach=-info["approach"])
    t0 = time.perf_counter()
    res = jp.plan_batch(arm, scene, probs.q_start, probs.q_goal, key=jax.random.PRNGKey(args.seed + 1))
    plan_s = time.perf_counter() - t0
    s = np.asarray(res.success)
    valid_before = np.zeros(args.n, bool)
    if s.any():
        valid_before[s] = jp.validate(arm, scene, res.path[s], res.n_waypoints[s], q_start=probs.q_start[s], q_goal=probs.q_goal[s],
                                      backend="native")
    t0 = time.perf_counter()
    ref = jp.refine(arm, scene, res, config=jp.RefineConfig(n_iters=args.iters))
    refine_s = time.perf_counter() - t0
    valid_after = np.zeros(args.n, bool)
    if s.any():
        valid_after[s] = jp.validate(arm, scene, ref.path[s], ref.n_waypoints[s], q_start=probs.q_start[s], q_goal=probs.q_goal[s],
                                     backend="native")
    clr_b = _min_clearance(arm, scene, res.path, res.n_waypoints)
    clr_a = _min_clearance(arm, scene, ref.path, ref.n_waypoints)
    sm_b, sm_a = _smoothness(arm, scene, res.path, res.n_waypoints), _smoothness(arm, scene, ref.path, ref.n_waypoints)
    rows = []
    for i in range(args.n):
        def f(x, i=i):
            return float(x[i]) if s[i] else None

        rows.append({
            "problem": i, "success": bool(s[i]), "valid_before": bool(valid_before[i]), "valid_after": bool(valid_after[i]),
            "refined": bool(ref.stats["refined"][i]), "alpha": float(ref.stats["refine_alpha"][i]),
            "rejected_by_mujoco": bool(ref.stats["refine_rejected_by_mujoco"][i]),
            "joint_len_before": f(res.stats["joint_path_length"]), "joint_len_after": f(ref.stats["joint_path_length"]),
            "ee_len_before": f(res.stats["ee_path_length"]), "ee_len_after": f(ref.stats["ee_path_length"]),
            "min_clearance_before": f(clr_b), "min_clearance_after": f(clr_a),
            "smoothness_before": f(sm_b), "smoothness_after": f(sm_a),
            "objective_before": f(ref.stats["objective_before"]), "objective_after": f(ref.stats["objective_after"]),
        })
    ok = s

    def med(key):
        v = np.array([r[key] for r in rows if r["success"]], float)
        return float(np.median(v)) if len(v) else None

    summary = {
        "problems": args.n, "planner_success": int(s.sum()), "mujoco_valid_before": int(valid_before.sum()),
        "mujoco_valid_after": int(valid_after.sum()), "refined": int(ref.stats["refined"].sum()),
        "rejected_by_mujoco": int(ref.stats["refine_rejected_by_mujoco"].sum()),
        **{f"median_{k}": med(k) for k in ("joint_len_before", "joint_len_after", "ee_len_before", "ee_len_after",
                                            "min_clearance_before", "min_clearance_after", "smoothness_before", "smoothness_after")},
        "mean_joint_len_reduction": float(np.mean(1 - ref.stats["joint_path_length"][ok] / res.stats["joint_path_length"][ok])) if ok.any() else None,
        "mean_ee_len_reduction": float(np.mean(1 - ref.stats["ee_path_length"][ok] / res.stats["ee_path_length"][ok])) if ok.any() else None,
        "plan_s": plan_s, "refine_s": refine_s, "refine_iters": args.iters,
    }
    print(json.dumps(summary, indent=1))
    dev = jax.devices()[0]
    out = {"experiment": "31_refine", "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}", "cpu_count": os.cpu_count(),
           "obstacle_ratio": info["obstacle_ratio"], "jax": jax.__version__, "summary": summary, "rows": rows}
    write_json(args.out, "31_refine", out)
    return out


if __name__ == "__main__":
    main()
