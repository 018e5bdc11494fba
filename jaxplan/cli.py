"""The ``jaxplan`` command: ``demo`` (the main job), ``plan`` (one scene file), ``sweep`` (gains), ``mc`` (Monte-Carlo), ``mbm`` (MotionBenchMaker).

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

from .errors import InputError, JaxplanError, UnreachableError


class ProgressBar:
    """A one-line text progress bar on stderr: ``stage [#####.....] done/total  elapsed  ETA``.

    The ETA extrapolates the rate since the stage's first report (work done before it, e.g. rows a
    resumed sweep found on disk, does not count).
    """

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.t0 = time.perf_counter()
        self.open = None  # stage whose line is still open
        self.first: dict[str, tuple[int, float]] = {}  # stage -> (done, time) at its first report

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.open is not None and self.open != stage:
            self.stream.write("\n")  # a stage ended before reaching its total: keep its line
        self.open = stage if done < total else None
        frac = 1.0 if total == 0 else done / total
        bar = "#" * int(round(frac * self.width))
        now = time.perf_counter()
        d0, t0 = self.first.setdefault(stage, (done, now))
        eta = f"  ETA {(now - t0) / (done - d0) * (total - done):6.1f} s" if d0 < done < total else ""
        self.stream.write(f"\r  {stage:<9} [{bar:<{self.width}}] {done:>5}/{total:<5} {now - self.t0:6.1f} s{eta}")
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
        ("solved by APF alone / APF+A* / IRRT / RRT-Connect", " / ".join(str((s["stage"] == k).sum()) for k in range(4))),
        ("planning time per problem (batch wall / B)", f"{1e3 * float(s['batch_time'][0]) / B:.1f} ms"),
        ("median time from the call to a problem's path", f"{med(s['planning_time']):.2f} s"),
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
    t0 = time.perf_counter()
    scene, info = orchard.orchard(seed=args.seed, obstacle_ratio=args.ratio, fruit=args.fruit, n_targets=args.targets, return_info=True)
    print(f"jaxplan demo: {args.n} picks in a generated {args.fruit} orchard (obstacle ratio {args.ratio}), UR5, {jax.default_backend().upper()}")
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
        from .kinematics import reach_sphere

        o1, reach = reach_sphere(arm)  # cheap bound before IK
        if np.linalg.norm(xyz - o1) > reach:
            raise UnreachableError(f"fruit at {xyz.tolist()} m is {np.linalg.norm(xyz - o1):.2f} m from the shoulder, out of reach (the arm reaches {reach:.2f} m)")

        qg, ok = ik(arm, sc, xyz[None], key=jax.random.PRNGKey(args.seed))
        if not bool(np.asarray(ok)[0]):
            raise UnreachableError(f"no collision-free IK solution for fruit at {xyz.tolist()} m (out of reach or blocked)")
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


def enable_compile_cache(cache_dir: str | None = None) -> str | None:
    """Turns on JAX's persistent compilation cache; returns its folder (``None`` if it cannot be made).

    Folder: ``cache_dir``, else ``$JAXPLAN_CACHE_DIR``, else ``~/.cache/jaxplan/xla``. Every program
    that took at least 0.05 s to compile is stored, so a second run of a command loads the planner's
    stages instead of compiling them; jaxplan's program cache
    (:func:`jaxplan.compiling.enable_program_cache`) keeps their traced form in its ``programs``
    subfolder, so that run does not trace them either. ``$JAXPLAN_NO_CACHE`` set to a non-empty
    value turns both off everywhere (the test suite does: a process-wide cache must not outlive one test).
    """
    import jax

    if os.environ.get("JAXPLAN_NO_CACHE"):
        return None
    path = os.path.expanduser(cache_dir or os.environ.get("JAXPLAN_CACHE_DIR") or os.path.join("~", ".cache", "jaxplan", "xla"))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        print(f"jaxplan: warning: compilation cache disabled, cannot create {path}: {e}", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.05)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    from .compiling import enable_program_cache

    enable_program_cache(os.path.join(path, "programs"))
    return path


def _orchard_problem_set(args: argparse.Namespace):
    """The demo's problem set from ``--seed/--ratio/--fruit/--targets/--n``: (arm, scene, info, problems, k_plan)."""
    import jax

    from . import orchard, problems

    if args.n < 1:
        raise InputError(f"--n must be >= 1, got {args.n}")
    scene, info = orchard.orchard(seed=args.seed, obstacle_ratio=args.ratio, fruit=args.fruit, n_targets=args.targets, return_info=True)
    arm = problems.orchard_arm()
    k_prob, k_plan = jax.random.split(jax.random.PRNGKey(args.seed))
    probs = problems.orchard_problems(arm, scene, args.n, key=k_prob, approach=-info["approach"])
    return arm, scene, info, probs, k_plan


def _config_of(args: argparse.Namespace):
    import dataclasses

    from .batch import for_method

    cfg = for_method(args.method)
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise InputError(f"--max-steps must be >= 1, got {args.max_steps}")
        cfg = dataclasses.replace(cfg, apf=dataclasses.replace(cfg.apf, max_steps=args.max_steps))
    return cfg


def _grid_of(items: list[str]) -> dict[str, list[float]]:
    grid: dict[str, list[float]] = {}
    for item in items or []:
        name, sep, vals = item.partition("=")
        if not sep or not name.strip():
            raise InputError(f"--grid must look like NAME=V1,V2,..., got {item!r}")
        if name.strip() in grid:
            raise InputError(f"--grid {name.strip()} given twice")
        grid[name.strip()] = list(_floats(vals, None, f"--grid {name.strip()}"))
    if not grid:
        raise InputError("give at least one --grid NAME=V1,V2,... (e.g. --grid k_r=0.001,0.002,0.004)")
    return grid


def _sweep(args: argparse.Namespace) -> int:
    import jax

    from .scene import atomic_write_text
    from .sweep import heatmaps, settings_of, sweep

    grid = _grid_of(args.grid)
    n_set = len(settings_of(grid)) if args.mode == "grid" else args.samples  # checks the grid before any planning
    cfg = _config_of(args)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    arm, scene, info, probs, k_plan = _orchard_problem_set(args)
    log = os.path.join(args.out, "sweep.jsonl")
    print(f"jaxplan sweep: {n_set} settings of {', '.join(grid)} x {args.n} picks (orchard seed {args.seed}, ratio {args.ratio}), "
          f"{jax.default_backend().upper()} x {len(jax.devices())}; rows -> {log}")
    res = sweep(arm, scene, probs.q_start, probs.q_goal, grid, key=k_plan, mode=args.mode, n_samples=args.samples,
                          config=cfg, chunk=args.chunk, out=log, progress=ProgressBar(), on_invalid="status")
    axes = args.heatmap.split(",") if args.heatmap else [None, None]
    if len(axes) != 2:
        raise InputError(f"--heatmap must be X,Y (two swept fields), got {args.heatmap!r}")
    figs = heatmaps(res, args.out, *axes)
    summary = os.path.join(args.out, "summary.json")
    atomic_write_text(summary, json.dumps(_jsonable({"meta": {"command": "jaxplan sweep", "grid": grid, "mode": args.mode, "n": args.n,
                                                                "seed": args.seed, "obstacle_ratio": info["obstacle_ratio"]},
                                                       "summary": res.summary}), indent=1))
    names = list(res.names)
    print("  best settings (success rate, then median path length, then median execution time):")
    print("    " + "  ".join(f"{k:>9}" for k in names) + "   success  path (rad)  exec (s)")
    for r in res.summary[:5]:
        def f(x, fmt):
            return "     -" if x is None else format(x, fmt)
        print("    " + "  ".join(f"{r[k]:>9.4g}" for k in names) + f"   {100 * r['success_rate']:5.1f} %  {f(r['median_joint_path_length'], '10.3f')}"
              f"  {f(r['median_execution_time'], '8.2f')}")
    print(f"  wrote {log}, {summary}, " + ", ".join(figs) + f"  ({time.perf_counter() - t0:.1f} s)")
    return 0


def _mc(args: argparse.Namespace) -> int:
    import jax

    from . import problems
    from .montecarlo import monte_carlo
    from .scene import atomic_write_text

    cfg = _config_of(args)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    log = os.path.join(args.out, "mc.jsonl")
    print(f"jaxplan mc: {args.n} picks over {args.trees} random {args.fruit} trees (ratio {args.ratio}), "
          f"{jax.default_backend().upper()} x {len(jax.devices())}; rows -> {log}")
    rep = monte_carlo(problems.orchard_arm(), args.n, key=jax.random.PRNGKey(args.seed), obstacle_ratio=args.ratio, fruit=args.fruit,
                      n_trees=args.trees, n_targets=args.targets, config=cfg, chunk=args.chunk, out=log, progress=ProgressBar())
    report = os.path.join(args.out, "report.json")
    atomic_write_text(report, json.dumps(_jsonable({"meta": {"command": "jaxplan mc", "n": args.n, "seed": args.seed, "trees": args.trees,
                                                               "fruit": args.fruit, "obstacle_ratio": args.ratio}, **rep.to_dict()}), indent=1))
    fig = rep.histograms(os.path.join(args.out, "mc_histograms.png"))
    lo, hi = rep.ci95
    print(f"  success {rep.successes} / {rep.n} = {100 * rep.success_rate:.1f} % (95 % Wilson CI {100 * lo:.1f} - {100 * hi:.1f} %)")
    for k, d in rep.distributions.items():
        if d["n"]:
            print(f"  {k:<18} median {d['median']:9.3f}   p5 {d['p5']:9.3f}   p95 {d['p95']:9.3f}   (n {d['n']})")
    print("  stages: " + ", ".join(f"{k} {v}" for k, v in rep.stage_counts.items()))
    print(f"  wrote {log}, {report}, {fig}  ({time.perf_counter() - t0:.1f} s)")
    return 0


def _mbm(args: argparse.Namespace) -> int:
    from . import benchmark

    if not os.path.exists(args.path):
        raise InputError(f"MotionBenchMaker data {args.path!r} does not exist (ur5_problems.tar.bz2 or its extracted folder)")
    data_dir = args.path if os.path.isdir(args.path) else os.path.dirname(os.path.abspath(args.path))
    arm = benchmark.mbm_arm(data_dir, args.urdf, args.srdf)
    print(f"jaxplan mbm: {args.path}, {arm.name} ({arm.n_spheres} spheres), batches of {args.batch}")
    r = benchmark.mbm_benchmark(args.path, arm, limit=args.limit, families=args.families, batch=args.batch, seed=args.seed,
                                validate=args.validate, progress=ProgressBar())
    print(benchmark.format_mbm_table(r))
    print(f"  time per problem = warm batch wall time / batch size; first call (compilation included) {r['compile_s']:.1f} s")
    from .scene import atomic_write_text

    atomic_write_text(args.out, json.dumps(_jsonable(r), indent=1))
    print(f"  wrote {args.out}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    import glob
    import subprocess

    exp = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments")
    scripts = sorted(glob.glob(os.path.join(exp, "[0-9][0-9]_*.py")))
    if not scripts:
        raise InputError(f"no benchmark scripts under {exp!r}: run jaxplan bench from a source checkout")
    if args.only:
        scripts = [s for s in scripts if os.path.basename(s)[:2] in args.only or os.path.basename(s)[:-3] in args.only]
        if not scripts:
            raise InputError(f"--only {args.only} matches none of the scripts (use their numbers, e.g. 01 02)")
    os.makedirs(args.out, exist_ok=True)
    failed = []
    for s in scripts:
        cmd = [sys.executable, s, "--out", args.out] + (["--small"] if args.small else [])
        print(f"jaxplan bench: {' '.join(cmd[1:])}", flush=True)
        if subprocess.call(cmd) != 0:
            failed.append(os.path.basename(s))
    if args.report:
        subprocess.call([sys.executable, os.path.join(exp, "write_benchmarks.py"), "--results", args.out, "--out", args.report])
    if failed:
        print(f"jaxplan bench: failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _floats(text: str, n: int | None, name: str) -> np.ndarray:
    """Comma-separated finite numbers: exactly ``n``, or any count >= 1 with ``n=None``."""
    count = f"{n} " if n is not None else ""
    try:
        v = np.array([float(t) for t in text.split(",")])
    except ValueError:
        raise InputError(f"{name} must be {count}comma-separated numbers, got {text!r}") from None
    if (n is not None and v.shape != (n,)) or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be {count}finite comma-separated numbers, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxplan", description="Batched obstacle-avoiding motion planning for fruit-picking arms (APF + A* + IRRT).")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="plan hundreds of picks in the built-in orchard; write a summary, results.json and figures")
    d.add_argument("--n", type=int, default=192, help="number of picking problems (default 192)")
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
    m = sub.add_parser("mbm", help="plan the MotionBenchMaker UR5 problems; per-family valid problems, success, time, path length")
    m.add_argument("path", help="ur5_problems.tar.bz2 (or its extracted folder); ur5_spherized.urdf and ur5.srdf beside it")
    m.add_argument("--limit", type=int, help="at most this many problems, round-robin over the families (quick runs)")
    m.add_argument("--families", nargs="+", help="only these scene families")
    m.add_argument("--batch", type=int, default=64, help="problems per planner call (default 64)")
    m.add_argument("--urdf", help="sphere model (default: ur5_spherized.urdf beside PATH)")
    m.add_argument("--srdf", help="allowed self-collisions (default: ur5.srdf beside the URDF)")
    m.add_argument("--validate", choices=("native", "mjx", "none"), default="native", help="re-check successes in MuJoCo (default native)")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--out", default="mbm_results.json")
    m.set_defaults(func=_mbm)
    b = sub.add_parser("bench", help="run the benchmark scripts (experiments/NN_*.py) and write BENCHMARKS.md")
    b.add_argument("--only", nargs="+", help="script numbers or names to run (default: all)")
    b.add_argument("--small", action="store_true", help="the scripts' smoke-test sizes")
    b.add_argument("--out", default="experiments/results", help="folder of the JSON outputs")
    b.add_argument("--report", metavar="FILE", help="then write the report (e.g. BENCHMARKS.md) from the outputs")
    b.set_defaults(func=_bench)
    w = sub.add_parser("sweep", help="sweep APF gains over the demo's picks; resumable rows, summary, heat maps")
    w.add_argument("--grid", action="append", metavar="NAME=V1,V2,...", help="an APFParams field and its values (repeat for more fields)")
    w.add_argument("--mode", choices=("grid", "random"), default="grid", help="grid: every combination; random: --samples uniform draws in each field's [min, max]")
    w.add_argument("--samples", type=int, help="settings to draw with --mode random")
    w.add_argument("--chunk", type=int, help="rows (setting x problem) per planner call (default: as many as fit in memory, at most 1024)")
    w.add_argument("--heatmap", metavar="X,Y", help="the two fields of the heat maps (default: the first two)")
    mc = sub.add_parser("mc", help="Monte-Carlo evaluation: random starts x fruit targets x random trees; success with 95 %% CI, histograms")
    mc.add_argument("--trees", type=int, default=8, help="random trees (default 8)")
    mc.add_argument("--chunk", type=int, help="problems per planner call (default: as many as fit in memory, at most 1024)")
    for sp, n_default, out in ((w, 64, "jaxplan_sweep"), (mc, 256, "jaxplan_mc")):
        sp.add_argument("--n", type=int, default=n_default, help=f"picking problems (default {n_default})")
        sp.add_argument("--seed", type=int, default=0)
        sp.add_argument("--ratio", type=float, default=0.25, help="orchard obstacle ratio (default 0.25)")
        sp.add_argument("--fruit", default="apple", help="fruit family: apple, peach, apricot, banana, lychee")
        sp.add_argument("--targets", type=int, default=8, help="pick targets per tree (default 8)")
        sp.add_argument("--method", default="research", help="planner: research (default: APF + A* + IRRT), apf, iapf, astar, rrt, irrt")
        sp.add_argument("--max-steps", type=int, help="APF step budget (default 300)")
        sp.add_argument("--out", default=out, help=f"output folder (default ./{out}); rerun with the same arguments to resume")
    w.set_defaults(func=_sweep)
    mc.set_defaults(func=_mc)
    for sp in sub.choices.values():  # every command: the persistent compilation cache
        sp.add_argument("--cache-dir", help="JAX compilation cache folder (default $JAXPLAN_CACHE_DIR or ~/.cache/jaxplan/xla)")
        sp.add_argument("--no-cache", action="store_true", help="do not use the persistent compilation cache")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not getattr(args, "no_cache", True):
        enable_compile_cache(args.cache_dir)
    try:
        return int(args.func(args))
    except JaxplanError as e:
        print(f"jaxplan {args.command}: error: {' '.join(str(e).split())}", file=sys.stderr)  # one line
        return 1
    except OSError as e:  # unwritable --out, full disk, ...: one line, no traceback
        print(f"jaxplan {args.command}: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"jaxplan {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
