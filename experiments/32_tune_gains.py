"""Gradient-based gain tuning (``jp.tuning.tune``) on the soft-APF surrogate, checked with the real planner.

Tunes ``k_r``, ``d0`` and ``k_q`` (log-space Adam, optax) on ``--train`` orchard problems of one tree,
then compares the default and the tuned gains on ``--test`` held-out problems of *another* tree
(seed + 1): the surrogate loss on both sets, and ``jp.plan_batch`` (the paper's method) with each —
success, native-MuJoCo-validated success, which stage solved it (APF alone / after an A* escape /
IRRT), escapes, path lengths and planning time. The planner's success is reported as measured, even
where the tuned gains do not help. Writes ``<out>/32_tune_gains.json``.

  python experiments/32_tune_gains.py               # CPU, ~15 minutes
  python experiments/32_tune_gains.py --small       # smoke test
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
from jaxplan import tuning as T


def _surrogate(arm, scene, probs, params, cfg: T.TuneConfig) -> float:
    logs = {k: jnp.log(jnp.asarray(getattr(params, k), jnp.float32)) for k in cfg.fields}
    return float(T.log_gain_value_and_grad(arm, scene, probs.q_start, probs.q_goal, params, logs, config=cfg.surrogate)[0])


def _plan_row(arm, scene, probs, params, key, label: str) -> dict:
    t0 = time.perf_counter()
    res = jp.plan_batch(arm, scene, probs.q_start, probs.q_goal, key=key, params=params)
    wall = time.perf_counter() - t0
    s = np.asarray(res.success)
    valid = np.zeros(len(s), bool)
    if s.any():
        valid[s] = jp.validate(arm, scene, res.path[s], res.n_waypoints[s], q_start=probs.q_start[s], q_goal=probs.q_goal[s],
                               backend="native")
    st = res.stats["stage"]
    med = (lambda k: float(np.nanmedian(res.stats[k])) if s.any() else None)
    return {
        "gains": label, "problems": len(s), "success": int(s.sum()), "mujoco_valid": int(valid.sum()),
        "apf_alone": int((st == 0).sum()), "apf_astar": int((st == 1).sum()), "irrt": int((st == 2).sum()),
        "mean_escapes": float(np.mean(res.stats["escapes"])), "mean_apf_steps": float(np.mean(res.stats["apf_steps"])),
        "median_joint_len": med("joint_path_length"), "median_ee_len": med("ee_path_length"),
        "median_planning_s": float(np.median(res.stats["planning_time"])), "batch_wall_s": wall,
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--train", type=int, default=16)
    p.add_argument("--test", type=int, default=32)
    p.add_argument("--iters", type=int, default=25)
    p.add_argument("--steps", type=int, default=32, help="surrogate rollout steps")
    p.add_argument("--ratio", type=float, default=0.25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        args.train, args.test, args.iters, args.steps = 2, 2, 2, 4
    arm = jp.problems.orchard_arm()
    s_train, i_train = jp.scenes.orchard(seed=args.seed, obstacle_ratio=args.ratio, n_targets=8, return_info=True)
    s_test, i_test = jp.scenes.orchard(seed=args.seed + 1, obstacle_ratio=args.ratio, n_targets=8, return_info=True)
    train = jp.problems.orchard_problems(arm, s_train, args.train, key=jax.random.PRNGKey(args.seed), approach=-i_train["approach"])
    test = jp.problems.orchard_problems(arm, s_test, args.test, key=jax.random.PRNGKey(args.seed + 100), approach=-i_test["approach"])
    cfg = T.TuneConfig(n_iters=args.iters, surrogate=T.SurrogateConfig(n_steps=args.steps))
    default = jp.APFParams()
    t0 = time.perf_counter()
    out_t = T.tune(arm, s_train, train.q_start, train.q_goal, default, config=cfg)
    tune_s = time.perf_counter() - t0
    tuned = out_t.params
    gains = {k: {"default": float(getattr(default, k)), "tuned": float(getattr(tuned, k))} for k in cfg.fields}
    sur = {
        "train_default": float(out_t.loss[0]), "train_tuned": float(out_t.loss[out_t.best]),
        "test_default": _surrogate(arm, s_test, test, default, cfg), "test_tuned": _surrogate(arm, s_test, test, tuned, cfg),
    }
    key = jax.random.PRNGKey(args.seed + 7)
    rows = [_plan_row(arm, s_test, test, default, key, "default"), _plan_row(arm, s_test, test, tuned, key, "tuned")]
    for r in rows:
        r["surrogate_test"] = sur[f"test_{r['gains']}"]
    print(json.dumps({"gains": gains, "surrogate": sur, "tune_s": tune_s}, indent=1))
    print(f"{'gains':>8} {'success':>8} {'valid':>6} {'apf':>4} {'apf+A*':>7} {'irrt':>5} {'escapes':>8} {'ee len':>7}")
    for r in rows:
        print(f"{r['gains']:>8} {r['success']:>8} {r['mujoco_valid']:>6} {r['apf_alone']:>4} {r['apf_astar']:>7} {r['irrt']:>5} "
              f"{r['mean_escapes']:>8.2f} {r['median_ee_len'] or float('nan'):>7.3f}")
    dev = jax.devices()[0]
    out = {"experiment": "32_tune_gains", "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}", "cpu_count": os.cpu_count(),
           "jax": jax.__version__, "obstacle_ratio": args.ratio, "train_problems": args.train, "test_problems": args.test,
           "tune_iters": args.iters, "surrogate_steps": args.steps, "tune_s": tune_s, "gains": gains, "surrogate": sur,
           "loss_history": out_t.loss.tolist(), "best_iter": out_t.best, "rows": rows}
    write_json(args.out, "32_tune_gains", out)
    return out


if __name__ == "__main__":
    main()
