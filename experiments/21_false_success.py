"""False successes of ``plan_batch``: every reported success re-checked by native MuJoCo, limits and endpoints.

A planner that calls a colliding path "success" breaks an arm. This run plans many problems with
:func:`jaxplan.plan_batch` and audits every success independently of the planner's own checks
(:func:`audit`):

* the path is finite, starts at ``q_start`` and ends at ``q_goal`` (∞-norm ≤ ``ENDPOINT_TOL``);
* every waypoint is inside the joint limits (``LIMIT_TOL`` for float32 rounding of ±π);
* native MuJoCo (``jp.validate(..., backend="native")``, ``mj_collision`` on the exported MJCF)
  finds no contact at a joint resolution δ chosen from the arm's geometry so that no collision
  sphere's centre moves more than the planner's ``margin`` between two checks:
  ``δ = margin / max_s Σ_j R_sj`` (:func:`jaxplan.smoothing.motion_bound`,
  :func:`jaxplan.validate.validation_resolution`); for the UR5 and 1 cm that is 0.0027 rad;
* the result's statistics of a success are finite, and nothing in the result is NaN except the
  documented "undefined" statistics (path lengths, execution time) of unsolved problems.

Problem sources, one per chunk in turn: generated orchards at the paper's obstacle ratios
(0.15/0.25/0.35) × the five fruit families (orchard UR5, random starts, IK goals at the fruit,
:func:`jaxplan.problems.orchard_problems`), and random scenes (3–8 spheres, 0–3 boxes and 0–2
capsules in the arm's reach; UR5; random collision-free starts and goals in the joint limits).

Rows (one per problem) go to ``<out>/21_false_success.rows.jsonl`` through
:class:`jaxplan.records.RowLog`, one atomic append per chunk, so a killed run resumes where it
stopped with no lost or duplicated problem; the summary is ``<out>/21_false_success.json``.

  python experiments/21_false_success.py --n 10240 --chunk 64      # the long run (hours on 2 CPU cores)
  python experiments/21_false_success.py --n 10240 --group 8 --workers 12 --config default   # on a GPU host
  python experiments/21_false_success.py --small                   # smoke test (8 problems)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import numpy as np

import jaxplan as jp
from jaxplan.apf import APFConfig
from jaxplan.astar import AStarConfig
from jaxplan.records import RowLog
from jaxplan.rrt import RRTConfig
from jaxplan.scene import KINDS, atomic_write_text
from jaxplan.types import Status
from jaxplan.validate import validation_resolution

NAME = "21_false_success"
RATIOS = (0.15, 0.25, 0.35)
FRUIT = ("apple", "peach", "apricot", "banana", "lychee")
SOURCES = [f"orchard{r}_{f}" for r in RATIOS for f in FRUIT] + ["random"] * 5  # 15 orchards : 5 random
ENDPOINT_TOL = 1e-4  # rad; paths are float32 (|q| ≤ 2π: rounding ≤ 5e-7), the planner copies the endpoints
LIMIT_TOL = 1e-6  # rad; float32 rounding of limits like ±π
UNDEFINED_IF_FAILED = ("joint_path_length", "ee_path_length", "execution_time")  # NaN by convention when unsolved
clearance = jax.jit(jp.clearance)  # eager, every primitive op would compile on its own
RANDOM_CAPACITY = {"sphere": 8, "box": 4, "capsule": 2, "cylinder": 1, "ellipsoid": 1}

CONFIGS = {
    "default": jp.PlannerConfig(),
    # Smaller budgets: faster on a CPU, more failures, and every success is audited the same way.
    "budget": jp.PlannerConfig(apf=APFConfig(max_steps=150), astar=AStarConfig(max_nodes=300, max_path=96),
                               rrt=RRTConfig(capacity=512, max_iters=800, max_path=96), capacity=96, max_escapes=2),
    "tiny": jp.PlannerConfig(apf=APFConfig(max_steps=60), astar=AStarConfig(max_nodes=100, max_path=48),
                             rrt=RRTConfig(capacity=128, max_iters=200, max_path=48), capacity=48, max_escapes=1),
}


def check_resolution(arm: jp.Arm, margin: float) -> float:
    """δ, rad: the joint resolution at which no sphere centre moves more than ``margin`` m between checks."""
    return margin / validation_resolution(arm, 1.0)


def audit(arm: jp.Arm, scene: jp.Scene, res: jp.PlanResult, q_start: np.ndarray, q_goal: np.ndarray, margin: float,
          pool=None) -> list[str]:
    """Independent check of a batch result; returns, per problem, ``""`` or why it is a false success.

    Args:
      arm, scene: what was planned in (one scene, or a batched scene of B).
      res: the :class:`~jaxplan.types.PlanResult` of ``plan_batch`` ([B] leading axis).
      q_start, q_goal: [B, n] rad, as given to the planner (not taken from the result).
      margin: the planner's clearance margin, m (sets the MuJoCo check resolution).
      pool: optional process pool (:func:`_validation_pool`) the MuJoCo checks are spread over.

    Returns:
      [B] strings; for unsolved problems only NaN in the path or status is reported.
    """
    path = np.asarray(res.path, np.float64)
    nw = np.asarray(res.n_waypoints)
    ok = np.asarray(res.success)
    status = np.asarray(res.status)
    B, W, _ = path.shape
    why = [""] * B
    lo, hi = np.asarray(arm.lower, float), np.asarray(arm.upper, float)
    for i in range(B):
        if not np.all(np.isfinite(path[i])) or not np.isfinite(status[i]):
            why[i] = "NaN/inf in path"
        elif ok[i] and status[i] != Status.SUCCESS:
            why[i] = f"success with status {Status(int(status[i])).name}"
    for k, v in res.stats.items():
        v = np.asarray(v)
        if v.dtype.kind != "f":
            continue
        bad = ~np.isfinite(v).reshape(B, -1).all(-1)
        if k in UNDEFINED_IF_FAILED:
            bad &= ok
        for i in np.where(bad)[0]:
            why[i] = why[i] or f"non-finite stats[{k!r}]"
    idx = np.where(ok)[0]
    for i in idx:
        if why[i]:
            continue
        p = path[i, : nw[i]]
        if not 1 <= nw[i] <= W:
            why[i] = f"n_waypoints {nw[i]} outside [1, {W}]"
        elif np.max(np.abs(p[0] - q_start[i])) > ENDPOINT_TOL:
            why[i] = f"starts {np.max(np.abs(p[0] - q_start[i])):.2e} rad from q_start"
        elif np.max(np.abs(p[-1] - q_goal[i])) > ENDPOINT_TOL:
            why[i] = f"ends {np.max(np.abs(p[-1] - q_goal[i])):.2e} rad from q_goal"
        elif np.any(p < lo - LIMIT_TOL) or np.any(p > hi + LIMIT_TOL):
            why[i] = "outside the joint limits"
    todo = np.array([i for i in idx if not why[i]], int)
    if len(todo):
        free = _native_free(arm, scene, todo, path, nw, q_start, q_goal, check_resolution(arm, margin), pool)
        for j, i in enumerate(todo):
            if not free[j]:
                one = scene if np.ndim(scene.ground_z) == 0 else jax.tree.map(lambda x, i=i: x[i], scene)
                why[i] = f"MuJoCo contact ({_where(arm, one, path[i, : nw[i]])})"
    return why


def _plan(arm, scene, qs, qg, key, cfg, margin, part: int | None = None) -> jp.PlanResult:
    """``plan_batch``, in parts of :func:`jaxplan.memory.max_batch` problems (at most ``part``) when the batch would not fit."""
    fit = jp.memory.max_batch(arm, scene, cfg)
    if part:
        fit = min(fit, part)
    if fit >= len(qs):
        return jp.plan_batch(arm, scene, qs, qg, key=key, config=cfg, margin=margin, on_invalid="status")
    if fit == 0:
        jp.memory.check_batch(arm, scene, 1, cfg)  # raises the message that says why
    batched = np.ndim(scene.ground_z) == 1
    parts = []
    for k, s in enumerate(range(0, len(qs), fit)):
        sl = slice(s, s + fit)
        sc = jax.tree.map(lambda x: x[sl], scene) if batched else scene
        parts.append(jp.plan_batch(arm, sc, qs[sl], qg[sl], key=jax.random.fold_in(key, k), config=cfg, margin=margin,
                                   on_invalid="status"))
    return jax.tree.map(lambda *x: np.concatenate([np.asarray(v) for v in x]), *parts)


def _native(arm, scene, path, nw, q_start, q_goal, resolution) -> np.ndarray:
    return jp.validate(arm, scene, path, nw, q_start=q_start, q_goal=q_goal, backend="native", resolution=resolution,
                       goal_tol=ENDPOINT_TOL)


def _native_free(arm, scene, idx, path, nw, q_start, q_goal, resolution, pool) -> np.ndarray:
    """Native MuJoCo validity of the problems ``idx`` (in parts over ``pool``'s processes when given)."""
    batched = np.ndim(scene.ground_z) == 1
    parts = np.array_split(idx, (os.cpu_count() or 1) if pool is not None else 1)  # the pool queues what it cannot run at once
    parts = [q for q in parts if len(q)]

    def args(q):
        sc = jax.tree.map(lambda x: np.asarray(x)[q], scene) if batched else jax.tree.map(np.asarray, scene)
        return (jax.tree.map(np.asarray, arm), sc, path[q], nw[q], q_start[q], q_goal[q], resolution)

    if pool is None:
        return np.concatenate([_native(*args(q)) for q in parts])
    return np.concatenate([f.result() for f in [pool.submit(_native, *args(q)) for q in parts]])


def _validation_pool(workers: int):
    """A pool of ``workers`` fresh processes that only run MuJoCo (JAX on the CPU there), or None for 1.

    The pool spawns its processes lazily, on later submits, so ``JAX_PLATFORMS=cpu`` stays set in this
    process's environment while the pool lives (this process's backend is already chosen): a worker
    that inherited a GPU would preallocate most of the card and starve the planner.
    """
    if workers <= 1:
        return None
    import concurrent.futures
    import multiprocessing

    jax.devices()  # fix this process's backend before the variable is set
    os.environ["JAX_PLATFORMS"] = "cpu"
    return concurrent.futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def _round_up(x: int, m: int) -> int:
    return -(-int(x) // m) * m


def _groups(chunks: list[int], sources: list[str], size: int) -> list[list[int]]:
    """Consecutive chunks of one arm (orchard or random sources), at most ``size`` per group."""
    out: list[list[int]] = []
    for c in chunks:
        kind = sources[c % len(sources)] == "random"
        if out and len(out[-1]) < size and (sources[out[-1][0] % len(sources)] == "random") == kind:
            out[-1].append(c)
        else:
            out.append([c])
    return out


def _where(arm, scene, p: np.ndarray) -> str:
    """Where a path collides (for the report): link and obstacle at its least-clearance dense sample."""
    from jaxplan.validate import densify, first_contact

    q, mask = densify(p[None].astype(np.float32), np.array([len(p)]), 0.002)
    q = np.asarray(q)[0][np.asarray(mask)[0]]
    d = np.asarray(clearance(arm, scene, jax.numpy.asarray(q)))
    c = first_contact(arm, scene, q[int(np.argmin(d))])
    return f"{c[0]} touches {c[1]}" if c else f"least JAX clearance {d.min():.4f} m"


def random_scene(rng: np.random.Generator) -> jp.Scene:
    """3–8 spheres, 0–3 boxes, 0–2 capsules around the UR5 (0.25–0.85 m from its base), ground at z = −0.3 m."""
    def around(k):
        r = rng.uniform(0.25, 0.85, k)
        a = rng.uniform(-np.pi, np.pi, k)
        return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-0.05, 0.7, k)], -1)

    ns, nb, nc = rng.integers(3, 9), rng.integers(0, 4), rng.integers(0, 3)
    kw = {"spheres": (around(ns), rng.uniform(0.03, 0.12, ns))}
    if nb:
        yaw = rng.uniform(-np.pi, np.pi, nb)
        R = np.stack([np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1.0]]) for t in yaw])
        kw["boxes"] = (around(nb), R, rng.uniform(0.02, 0.1, (nb, 3)))
    if nc:
        a = around(nc)
        kw["capsules"] = (a, a + rng.normal(0, 0.15, (nc, 3)), rng.uniform(0.02, 0.05, nc))
    return jp.scenes.from_primitives(**kw, ground_z=-0.3, capacity=RANDOM_CAPACITY)


def random_free(arm: jp.Arm, scene: jp.Scene, n: int, rng: np.random.Generator, min_clearance: float = 0.03) -> np.ndarray:
    """``n`` configurations uniform in the joint limits with ``min_clearance`` m to every obstacle."""
    lo, hi = np.asarray(arm.lower), np.asarray(arm.upper)
    out = []
    for _ in range(50):
        q = rng.uniform(lo, hi, (max(64, 8 * n), arm.n_joints))
        d = np.asarray(clearance(arm, scene, jax.numpy.asarray(q, jax.numpy.float32)))
        out.extend(q[d > min_clearance])
        if len(out) >= n:
            return np.asarray(out[:n])
    raise jp.InputError(f"only {len(out)} free configurations found for {n} problems")


def chunk_problems(c: int, chunk: int, seed: int, sources: list[str]):
    """The problems of chunk ``c``: ``(source, arm, scene, q_start [chunk, 6], q_goal [chunk, 6])``."""
    src = sources[c % len(sources)]
    key = jax.random.fold_in(jax.random.PRNGKey(seed), c)
    if src == "random":
        arm = jp.arms.ur5()
        for attempt in range(8):  # a scene that leaves no free configuration (base inside a box): draw the next one
            rng = np.random.default_rng([seed, c] if attempt == 0 else [seed, c, attempt])
            scene = random_scene(rng)
            try:
                return src, arm, scene, random_free(arm, scene, chunk, rng), random_free(arm, scene, chunk, rng)
            except jp.InputError:
                continue
        raise jp.UnreachableError(f"chunk {c}: 8 random scenes in a row have too few free configurations")
    ratio, fruit = src[len("orchard"):].split("_")
    arm = jp.problems.orchard_arm()
    for attempt in range(8):  # a tree whose targets are all blocked has no problems: take the next tree (deterministic)
        scene, info = jp.scenes.orchard(seed=seed * 100003 + c + 7919 * attempt, obstacle_ratio=float(ratio), fruit=fruit,
                                        n_targets=6, return_info=True)
        cap = {k: _round_up(scene.capacity(k), 32) for k in KINDS}  # few distinct shapes: chunks share compiled programs
        scene = jp.scenes.pad(scene, {**cap, "target": _round_up(int(scene.target.shape[-2]), 8)})
        try:
            pr = jp.problems.orchard_problems(arm, scene, chunk, key=key, approach=-info["approach"])
        except jp.UnreachableError:
            continue
        return src, arm, scene, pr.q_start, pr.q_goal
    raise jp.UnreachableError(f"chunk {c}: 8 {src} trees in a row have no reachable target")


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10240, help="problems in all (rounded up to whole chunks)")
    ap.add_argument("--chunk", type=int, default=64, help="problems per plan_batch call (one RowLog append each)")
    ap.add_argument("--config", choices=sorted(CONFIGS), default="budget")
    ap.add_argument("--sources", default="all", help="'all', 'random' or 'orchard' (the orchard ratios x fruit only)")
    ap.add_argument("--margin", type=float, default=0.01, help="planner clearance margin, m")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results"))
    ap.add_argument("--small", action="store_true", help="smoke test: 2 chunks of 4 random problems, tiny budgets")
    ap.add_argument("--group", type=int, default=1,
                    help="chunks of one arm planned in one plan_batch call (a scene per problem; e.g. 16 on a GPU)")
    ap.add_argument("--workers", type=int, default=1, help="processes for the native MuJoCo audit (e.g. the CPU count)")
    ap.add_argument("--part", type=int, default=None,
                    help="at most this many problems per plan_batch call (a 2-core CPU plans 64 at a time faster than 256)")
    ap.add_argument("--chunks", default=None, metavar="A:B",
                    help="plan only chunks A..B-1 (0-based; a part of the run, e.g. for another process or machine)")
    ap.add_argument("--merge", nargs="*", default=[], metavar="LOG",
                    help="row logs of other parts of the same run (same meta) to merge into this one first")
    ap.add_argument("--cache", default=None, help="persistent XLA compilation cache folder (speeds up a resumed run)")
    args = ap.parse_args(argv)
    if args.small:
        args.n, args.chunk, args.config, args.sources = 8, 4, "tiny", "random"
    if args.cache:
        from jaxplan.cli import enable_compile_cache

        enable_compile_cache(os.path.abspath(args.cache))
    sources = {"all": SOURCES, "random": ["random"], "orchard": [s for s in SOURCES if s != "random"]}[args.sources]
    n_chunks = -(-args.n // args.chunk)
    cfg = CONFIGS[args.config]
    os.makedirs(args.out, exist_ok=True)
    meta = {"experiment": NAME, "n": n_chunks * args.chunk, "chunk": args.chunk, "config": args.config, "sources": sources,
            "margin": args.margin, "seed": args.seed}
    if args.group > 1:  # grouping changes the problems' PRNG keys (one key per group), so it is part of the run
        meta["group"] = args.group
    log = RowLog(os.path.join(args.out, f"{NAME}.rows.jsonl"), meta)
    t0 = time.perf_counter()
    resumed = len(log)
    pool = _validation_pool(args.workers)
    for other in args.merge:
        print(f"[{NAME}] merged {log.merge(other)} rows of {other}", flush=True)
    try:
        lo, hi = (int(v) for v in args.chunks.split(":")) if args.chunks else (0, n_chunks)
    except ValueError:
        ap.error(f"--chunks must be A:B with integers 0 <= A < B, got {args.chunks!r}")
    if not 0 <= lo < hi:
        ap.error(f"--chunks must be A:B with integers 0 <= A < B, got {args.chunks!r}")
    todo = [c for c in range(lo, min(hi, n_chunks)) if not all(f"{c}:{i}" in log.done for i in range(args.chunk))]
    for group in _groups(todo, sources, args.group):
        made, kept = [], []
        t_make = time.perf_counter()
        for c in group:
            try:
                made.append(chunk_problems(c, args.chunk, args.seed, sources))
                kept.append(c)
            except jp.UnreachableError as e:  # e.g. dense lychee trees: every target blocked; logged, not retried
                log.append([{"id": f"{c}:{i}", "chunk": c, "source": sources[c % len(sources)], "status": "NO_PROBLEM",
                             "success": False, "false_success": False, "why": "", "skipped": str(e), "n_waypoints": 0,
                             "plan_time_s": 0.0} for i in range(args.chunk)])
                print(f"[{NAME}] chunk {c + 1}/{n_chunks} skipped: {e}", flush=True)
        group = kept
        if not group:
            continue
        arm = made[0][1]
        if len(group) == 1:
            scene = made[0][2]
        else:  # one batched scene, a scene per problem, capacities rounded up so groups share programs
            cap = {k: _round_up(max(m[2].capacity(k) for m in made), 32) for k in KINDS}
            cap["target"] = _round_up(max(int(m[2].target.shape[-2]) for m in made), 8)
            padded = [jp.scenes.pad(m[2], cap) for m in made]  # once per chunk: stack copies a repeated scene once
            scene = jp.scenes.stack([p for p in padded for _ in range(args.chunk)])
        qs, qg = np.concatenate([m[3] for m in made]), np.concatenate([m[4] for m in made])
        t = time.perf_counter()
        print(f"[{NAME}] chunks {group[0] + 1}-{group[-1] + 1}/{n_chunks}: {len(qs)} problems made in {t - t_make:.0f} s, planning",
              flush=True)
        res = _plan(arm, scene, qs, qg, jax.random.fold_in(jax.random.PRNGKey(args.seed + 1), group[0]), cfg, args.margin, args.part)
        t_plan = time.perf_counter() - t
        t = time.perf_counter()
        why = audit(arm, scene, res, qs, qg, args.margin, pool=pool)
        t_audit = time.perf_counter() - t
        rows = [{"id": f"{c}:{i}", "chunk": c, "source": made[g][0], "status": Status(int(res.status[j])).name,
                 "success": bool(res.success[j]), "false_success": bool(res.success[j]) and bool(why[j]), "why": why[j],
                 "n_waypoints": int(res.n_waypoints[j]), "plan_time_s": t_plan / len(qs), "backend": jax.default_backend()}
                for g, c in enumerate(group) for i in range(args.chunk) for j in [g * args.chunk + i]]
        log.append(rows)
        done = len(log)
        fs = sum(r["false_success"] for r in log.rows())
        print(f"[{NAME}] chunks {group[0] + 1}-{group[-1] + 1}/{n_chunks} {made[0][0] if len(group) == 1 else ('random' if made[0][0] == 'random' else 'orchards')}: "
              f"{int(np.sum(res.success))}/{len(qs)} solved, {sum(r['false_success'] for r in rows)} false; total {done} problems, "
              f"{fs} false successes (plan {t_plan:.0f} s, audit {t_audit:.0f} s, {time.perf_counter() - t0:.0f} s in all)", flush=True)
    if pool is not None:
        pool.shutdown()
    all_rows = [r for r in log.rows() if r["status"] != "NO_PROBLEM"]
    skipped_chunks = sorted({r["chunk"] for r in log.rows() if r["status"] == "NO_PROBLEM"})
    by_src: dict[str, dict] = {}
    for r in all_rows:
        s = by_src.setdefault(r["source"], {"source": r["source"], "problems": 0, "successes": 0, "false_successes": 0})
        s["problems"] += 1
        s["successes"] += r["success"]
        s["false_successes"] += r["false_success"]
    arm0 = jp.arms.ur5()
    out = {
        "experiment": NAME,
        "meta": meta,
        "problems": len(all_rows),
        "successes": sum(r["success"] for r in all_rows),
        "false_successes": sum(r["false_success"] for r in all_rows),
        "false_success_examples": [r for r in all_rows if r["false_success"]][:20],
        "unsolved_with_bad_result": sum(bool(r["why"]) and not r["success"] for r in all_rows),  # NaN in a failed result
        "check_resolution_rad": {"ur5": check_resolution(arm0, args.margin), "orchard_ur5": check_resolution(jp.problems.orchard_arm(), args.margin)},
        "planner_resolution_rad": cfg.resolution,
        "resumed_from_rows": resumed,
        "skipped_chunks": skipped_chunks,  # no tree of the source had a reachable target (counted nowhere else)
        "wall_time_s_this_run": time.perf_counter() - t0,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "backend": jax.default_backend()},
        # A resumed run may have planned its chunks on several machines; rows name the backend (since it was recorded).
        "problems_by_backend": {b: sum(r.get("backend", "not recorded") == b for r in all_rows)
                                for b in sorted({r.get("backend", "not recorded") for r in all_rows})},
        "rows": sorted(by_src.values(), key=lambda s: s["source"]),
    }
    atomic_write_text(os.path.join(args.out, f"{NAME}.json"), json.dumps(out, indent=1))
    print(f"[{NAME}] {out['problems']} problems, {out['successes']} successes, {out['false_successes']} false successes")
    return out


if __name__ == "__main__":
    main()
