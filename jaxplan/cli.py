"""The ``jaxplan`` command: ``demo`` (the main job), ``plan`` (one scene file), ``mbm`` (MotionBenchMaker).

Every command has ``--help``, exits 0 on success and 1 with a one-line message (no traceback) on bad
input (any :class:`~jaxplan.errors.JaxplanError`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np

from .errors import InputError, JaxplanError


class ProgressBar:
    """A one-line text progress bar on stderr: ``stage [#####.....] done/total  elapsed``."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.t0 = time.perf_counter()
        self.open = None  # stage whose line is still open

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.open is not None and self.open != stage:
            self.stream.write("\n")  # a stage ended before reaching its total: keep its line
        self.open = stage if done < total else None
        frac = 1.0 if total == 0 else done / total
        bar = "#" * int(round(frac * self.width))
        self.stream.write(f"\r  {stage:<9} [{bar:<{self.width}}] {done:>5}/{total:<5} {time.perf_counter() - self.t0:6.1f} s")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def write_results(path: str, res, meta: dict[str, Any]) -> None:
    """Writes a :class:`PlanResult` and run metadata as JSON, atomically."""
    from .scene import atomic_write_text
    from .types import Status

    n = np.asarray(res.n_waypoints)
    problems = []
    for i in range(len(n)):
        problems.append(
            {
                "success": bool(res.success[i]),
                "status": Status(int(res.status[i])).name,
                "path": np.asarray(res.path[i][: n[i]]).round(6),
                **{k: v[i] for k, v in res.stats.items()},
            }
        )
    atomic_write_text(path, json.dumps(_jsonable({"meta": meta, "problems": problems}), indent=1))


def summary_table(res, validated: np.ndarray | None = None) -> str:
    """The demo's summary: success, times, lengths, A* nodes, escapes and stages."""
    from .types import Status

    s = res.stats
    ok = np.asarray(res.success)
    B = len(ok)

    def med(x):
        x = np.asarray(x, float)[ok]
        return float(np.median(x)) if len(x) else float("nan")

    rows = [
        ("problems", f"{B}"),
        ("success", f"{ok.sum()} / {B} ({100 * ok.mean():.1f} %)"),
        ("solved by APF alone / APF+A* / IRRT", f"{(s['stage'] == 0).sum()} / {(s['stage'] == 1).sum()} / {(s['stage'] == 2).sum()}"),
        ("median planning time per problem (batch wall / B)", f"{1e3 * float(s['batch_time'][0]) / B:.1f} ms"),
        ("median joint-space path length", f"{med(s['joint_path_length']):.3f} rad"),
        ("median end-effector path length", f"{med(s['ee_path_length']):.3f} m"),
        ("median execution time", f"{med(s['execution_time']):.2f} s"),
        ("A* nodes (mean over problems that escaped)", f"{np.mean(s['astar_nodes'][s['escapes'] > 0]) if (s['escapes'] > 0).any() else 0:.1f}"),
        ("escapes (total)", f"{int(np.sum(s['escapes']))}"),
        ("smoothed paths", f"{int(np.sum(s['smoothed']))}"),
    ]
    if validated is not None:
        rows.append(("MuJoCo check of successes (native, dense)", f"{int(validated.sum())} / {int(ok.sum())} collision-free"))
    fails = {Status(int(v)).name: int(c) for v, c in zip(*np.unique(np.asarray(res.status)[~ok], return_counts=True))}
    if fails:
        rows.append(("failures", ", ".join(f"{k} {v}" for k, v in fails.items())))
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"  {a:<{w}}  {b}" for a, b in rows)


def _demo(args: argparse.Namespace) -> int:
    import jax

    from . import batch, orchard, plots, problems
    from .validate import validate_native

    if args.n < 1:
        raise InputError(f"--n must be >= 1, got {args.n}")
    os.makedirs(args.out, exist_ok=True)
    print(f"jaxplan demo: {args.n} picks in a generated {args.fruit} orchard (obstacle ratio {args.ratio}), UR5, {jax.default_backend().upper()}")
    t0 = time.perf_counter()
    scene, info = orchard.orchard(seed=args.seed, obstacle_ratio=args.ratio, fruit=args.fruit, n_targets=args.targets, return_info=True)
    arm = problems.orchard_arm()
    counts = ", ".join(f"{k} {v}" for k, v in info["primitives"].items() if v)
    print(f"  scene: {counts}; {info['counts'].get('target', 0)} targets; measured obstacle ratio {info['obstacle_ratio']:.3f}")
    key = jax.random.PRNGKey(args.seed)
    k_prob, k_plan = jax.random.split(key)
    probs = problems.orchard_problems(arm, scene, args.n, key=k_prob, approach=-info["approach"])
    print(f"  problems: {args.n} start poses x {len(np.unique(probs.target))} reachable targets ({time.perf_counter() - t0:.1f} s)")
    bar = ProgressBar()
    res = batch.plan_batch(arm, scene, probs.q_start, probs.q_goal, key=k_plan, progress=bar)
    ok = np.asarray(res.success)
    bar("mujoco", 0, int(ok.sum()))
    checked = np.zeros(len(ok), bool)
    idx = np.where(ok)[0]
    if len(idx):
        checked[idx] = validate_native(arm, scene, res.path[idx], res.n_waypoints[idx], probs.q_start[idx], probs.q_goal[idx])
    bar("mujoco", int(ok.sum()), int(ok.sum()))
    print(summary_table(res, checked[ok]))
    results = os.path.join(args.out, "results.json")
    meta = {"command": "jaxplan demo", "seed": args.seed, "obstacle_ratio": info["obstacle_ratio"], "fruit": args.fruit,
            "n": args.n, "backend": jax.default_backend(), "mujoco_collision_free": checked, "total_time_s": time.perf_counter() - t0}
    write_results(results, res, meta)
    figs = plots.demo_figures(arm, scene, res, args.out)
    print(f"  wrote {results}, " + ", ".join(figs) + f"  ({time.perf_counter() - t0:.1f} s in all)")
    false_success = int((ok & ~checked).sum())
    if false_success:
        print(f"  WARNING: {false_success} successful paths touch an obstacle in MuJoCo", file=sys.stderr)
        return 2
    return 0


def _plan(args: argparse.Namespace) -> int:
    import jax

    from . import batch, problems, scene as scene_mod

    sc = scene_mod.load(args.scene)
    arm = problems.orchard_arm()
    if args.fruit is not None:
        xyz = _floats(args.fruit, 3, "--fruit")
        from .ik import ik

        qg, ok = ik(arm, sc, xyz[None], key=jax.random.PRNGKey(args.seed))
        if not bool(np.asarray(ok)[0]):
            raise JaxplanError(f"no collision-free IK solution for fruit at {xyz.tolist()} (unreachable or blocked)")
        q_goal = np.asarray(qg)[0]
        q_start = _floats(args.start, arm.n_joints, "--start") if args.start else problems.READY
    else:
        if not (args.start and args.goal):
            raise InputError("give --start and --goal (6 comma-separated angles, rad), or --fruit X,Y,Z")
        q_start, q_goal = _floats(args.start, arm.n_joints, "--start"), _floats(args.goal, arm.n_joints, "--goal")
    res = batch.plan_batch(arm, sc, q_start[None], q_goal[None], key=jax.random.PRNGKey(args.seed), progress=ProgressBar())
    write_results(args.out, res, {"command": "jaxplan plan", "scene": args.scene})
    print(summary_table(res))
    print(f"  wrote {args.out}")
    return 0 if bool(res.success[0]) else 3


def _floats(text: str, n: int, name: str) -> np.ndarray:
    try:
        v = np.array([float(t) for t in text.split(",")])
    except ValueError:
        raise InputError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be {n} finite comma-separated numbers, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxplan", description="Batched obstacle-avoiding motion planning for fruit-picking arms (APF + A* + IRRT).")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="plan hundreds of picks in the built-in orchard; write a summary, results.json and figures")
    d.add_argument("--n", type=int, default=64, help="number of picking problems (default 64)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--ratio", type=float, default=0.25, help="orchard obstacle ratio (default 0.25)")
    d.add_argument("--fruit", default="apple", help="fruit family: apple, peach, apricot, banana, lychee")
    d.add_argument("--targets", type=int, default=8, help="pick targets in the tree (default 8)")
    d.add_argument("--out", default="jaxplan_out", help="output folder (default ./jaxplan_out)")
    d.set_defaults(func=_demo)
    q = sub.add_parser("plan", help="plan one problem in a scene file (JSON or MJCF)")
    q.add_argument("--scene", required=True)
    q.add_argument("--start", help="start configuration, 6 comma-separated angles (rad)")
    q.add_argument("--goal", help="goal configuration, 6 comma-separated angles (rad)")
    q.add_argument("--fruit", help="fruit position X,Y,Z (m); the goal comes from IK")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--out", default="plan.json")
    q.set_defaults(func=_plan)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except JaxplanError as e:
        print(f"jaxplan {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"jaxplan {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
