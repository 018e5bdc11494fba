"""Peers on identical problems, in one run: jaxplan vs OMPL RRTConnect (+ its simplifier) vs VAMP RRTConnect.

Problems: ``--tabletop`` table-top problems (``scenes.tabletop_set``, 20 spheres + table) and
``--mbm-per-family`` MotionBenchMaker UR5 problems per scene family (when the tarball is found).
Everyone plans with the same robot model (the MotionBenchMaker UR5 sphere model, 40 spheres, SRDF
self pairs), joint limits, obstacles, margin (``--margin`` m of obstacle clearance) and motion-check
resolution (``--resolution`` rad, ∞-norm step between checked states):

* **jaxplan**: ``plan`` (research method) one problem at a time, warm (compile apart); also the
  batch of all problems in one ``plan_batch`` call (wall / B).
* **OMPL** (``ompl`` wheel, RRTConnect with default range, then ``SimpleSetup.simplifySolution``):
  its state validity checker is jaxplan's :func:`jaxplan.is_free` (jitted), and its motion
  validator checks the straight segment at ``--resolution`` (∞-norm) with the same function in one
  batched call — OMPL's default motion validator would step in the L2 norm instead.
* **VAMP** (``vamp``, SIMD RRTConnect + simplify, its own UR5 sphere model): used where it
  imports, else skipped with the reason recorded.

Per planner: success, median planning time (the simplifier's time included for OMPL), median
joint-space path length Σ‖Δq‖₂ of the solved problems, and every solved path re-checked densely in
native MuJoCo on the exported MJCF. Ratios jaxplan / peer (time, length) use the problems both
solved. Writes ``<out>/03_peers.json``.

  python experiments/03_peers.py                 # CPU: 12 table-top + 2 MBM per family
  python experiments/03_peers.py --small         # smoke test
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

import jaxplan as jp
from jaxplan.geometry import is_free
from jaxplan.smoothing import path_length
from jaxplan.validate import validate_native

NAME = "03_peers"


# ---------------------------------------------------------------------------------------------
# Problems.


def load_problems(arm, args) -> list[dict]:
    """Table-top and MBM problems: dicts with ``source``, ``scene``, ``q_start``, ``q_goal``."""
    out = []
    if args.tabletop:
        _, pr, scenes = jp.scenes.tabletop_set(args.tabletop, 20, n_per_scene=1, seed=args.seed, arm=arm,
                                               margin=args.margin, resolution=args.resolution)
        for i in range(len(pr.q_start)):
            out.append({"source": "tabletop20", "id": f"tabletop20/{args.seed + i}", "scene": scenes[pr.scene_index[i]],
                        "q_start": pr.q_start[i], "q_goal": pr.q_goal[i]})
    tar = os.path.join(_bench.mbm_dir() or "", "ur5_problems.tar.bz2")
    if args.mbm_per_family and os.path.exists(tar):
        taken: dict[str, int] = {}
        for fam, idx, scene, q0, q1 in jp.scenes.iter_mbm(tar):
            if taken.get(fam, 0) < args.mbm_per_family:
                taken[fam] = taken.get(fam, 0) + 1
                out.append({"source": f"mbm/{fam}", "id": f"{fam}/{idx:04d}", "scene": scene, "q_start": q0, "q_goal": q1})
    return out


# ---------------------------------------------------------------------------------------------
# jaxplan's checker, as OMPL's state validity checker and motion validator.


@jax.jit
def _state_free(arm, scene, q, margin):
    return is_free(arm, scene, q, margin)


def _motion_fn(M: int):
    @jax.jit
    def f(arm, scene, qa, qb, k, margin):
        s = jnp.minimum(jnp.arange(M, dtype=qa.dtype) / k, 1.0)[:, None]
        return jnp.all(is_free(arm, scene, (1.0 - s) * qa[None, :] + s * qb[None, :], margin))

    return f


_MOTION = {}


def motion_free(arm, scene, qa: np.ndarray, qb: np.ndarray, resolution: float, margin) -> bool:
    """Straight segment qa → qb free at samples ≤ ``resolution`` apart (∞-norm), ends included."""
    k = max(1, int(np.ceil(np.max(np.abs(qb - qa)) / resolution - 1e-9)))
    M = max(8, 1 << k.bit_length())  # bucketed sample count ≥ k + 1: few compiles
    if M not in _MOTION:
        _MOTION[M] = _motion_fn(M)
    return bool(_MOTION[M](arm, scene, jnp.asarray(qa, jnp.float32), jnp.asarray(qb, jnp.float32), jnp.float32(k), margin))


def run_ompl(arm, problems, args) -> dict:
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except Exception as e:  # noqa: BLE001 - any import failure means "not available here"
        return {"available": False, "reason": f"import ompl failed: {type(e).__name__}: {e}"}
    ou.setLogLevel(ou.LOG_ERROR)
    ou.RNG.setSeed(args.seed + 1)
    n = arm.n_joints
    lo, hi = np.asarray(arm.lower, float), np.asarray(arm.upper, float)
    margin = jnp.float32(args.margin)
    results = []
    for prob in problems:
        scene = prob["scene"]
        space = ob.RealVectorStateSpace(n)
        b = ob.RealVectorBounds(n)
        for j in range(n):
            b.setLow(j, lo[j])
            b.setHigh(j, hi[j])
        space.setBounds(b)
        ss = og.SimpleSetup(space)
        si = ss.getSpaceInformation()
        vec = (lambda s: np.array([s[j] for j in range(n)]))
        ss.setStateValidityChecker(lambda s: bool(_state_free(arm, scene, jnp.asarray(vec(s), jnp.float32), margin)))

        class Motion(ob.MotionValidator):
            def checkMotion(self, s1, s2, *rest):
                return motion_free(arm, scene, vec(s1), vec(s2), args.resolution, margin)

        mv = Motion(si)
        si.setMotionValidator(mv)
        st, gl = space.allocState(), space.allocState()
        for j in range(n):
            st[j], gl[j] = float(prob["q_start"][j]), float(prob["q_goal"][j])
        ss.setStartAndGoalStates(st, gl)
        ss.setPlanner(og.RRTConnect(si))
        ss.setup()
        t0 = time.perf_counter()
        solved = ss.solve(args.timeout)
        t_plan = time.perf_counter() - t0
        exact = bool(solved) and ss.haveExactSolutionPath()
        row = {"id": prob["id"], "success": exact, "plan_s": t_plan, "simplify_s": 0.0, "path": None}
        if exact:
            t0 = time.perf_counter()
            ss.simplifySolution(args.simplify_timeout)
            row["simplify_s"] = time.perf_counter() - t0
            p = ss.getSolutionPath()
            row["path"] = np.array([vec(p.getState(k)) for k in range(p.getStateCount())])
        row["time_s"] = row["plan_s"] + row["simplify_s"]
        results.append(row)
        del mv, ss
    return {"available": True, "version": _version("ompl"), "planner": "RRTConnect + SimpleSetup.simplifySolution",
            "timeout_s": args.timeout, "problems": results}


def run_vamp(arm, problems, args) -> dict:
    try:
        import vamp  # noqa: F401 - availability check; _vamp_problems uses it
    except Exception as e:  # noqa: BLE001
        return {"available": False, "reason": f"import vamp failed: {type(e).__name__}: {e} "
                "(PyPI ships vamp-planner only as a source package whose build downloads its dependencies)"}
    try:
        return _vamp_problems(problems)
    except Exception as e:  # noqa: BLE001 - an API this script does not know: skip with the reason
        return {"available": False, "reason": f"vamp imported but failed: {type(e).__name__}: {e}"}


def _vamp_problems(problems) -> dict:
    import vamp

    results = []
    planner, plan_settings, simp_settings = vamp.configure_robot_and_planner_with_kwargs("ur5", "rrtc")
    for prob in problems:
        env = vamp.Environment()
        P = jp.scene.as_primitives(prob["scene"])
        for c, r in zip(P["sphere"]["center"], P["sphere"]["radius"]):
            env.add_sphere(vamp.Sphere(list(c), float(r)))
        for c, R, h in zip(P["box"]["center"], P["box"]["rot"], P["box"]["half"]):
            env.add_cuboid(vamp.Cuboid(list(c), list(_euler_xyz(R)), list(h)))
        for c, R, r, h in zip(P["cylinder"]["center"], P["cylinder"]["rot"], P["cylinder"]["radius"], P["cylinder"]["half_length"]):
            env.add_cylinder(vamp.Cylinder(list(c), list(_euler_xyz(R)), float(r), float(2 * h)))
        rng = vamp.ur5.halton()
        t0 = time.perf_counter()
        res = planner(list(prob["q_start"]), list(prob["q_goal"]), env, plan_settings, rng)
        ok = bool(res.solved)
        path = None
        if ok:
            simple = vamp.ur5.simplify(res.path, env, simp_settings, rng)
            path = np.asarray(simple.path.numpy() if hasattr(simple.path, "numpy") else simple.path, float)
        results.append({"id": prob["id"], "success": ok, "time_s": time.perf_counter() - t0, "path": path})
    return {"available": True, "version": _version("vamp-planner"), "planner": "vamp ur5 rrtc + simplify",
            "note": "VAMP checks its own UR5 sphere model (the same MotionBenchMaker spheres) at its own resolution",
            "problems": results}


def _euler_xyz(R: np.ndarray) -> np.ndarray:
    """XYZ (roll, pitch, yaw) Euler angles of a rotation matrix, rad."""
    return np.array([np.arctan2(R[2, 1], R[2, 2]), np.arcsin(-np.clip(R[2, 0], -1, 1)), np.arctan2(R[1, 0], R[0, 0])])


def _version(dist: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(dist)
    except Exception:  # noqa: BLE001
        return None


# ---------------------------------------------------------------------------------------------
# jaxplan.


def run_jaxplan(arm, problems, args) -> dict:
    scenes = [p["scene"] for p in problems]  # padded to common capacities by main(): one compile for all
    cap = jax.tree.map(lambda *xs: jnp.stack(xs), *scenes)
    cfg = jp.PlannerConfig(resolution=args.resolution)
    key = jax.random.PRNGKey(args.seed)
    t0 = time.perf_counter()
    jp.plan(arm, scenes[0], problems[0]["q_start"], problems[0]["q_goal"], key=key, config=cfg, margin=args.margin, on_invalid="status")
    compile_s = time.perf_counter() - t0
    rows = []
    for i, p in enumerate(problems):
        t0 = time.perf_counter()
        r = jp.plan(arm, scenes[i], p["q_start"], p["q_goal"], key=jax.random.fold_in(key, i), config=cfg, margin=args.margin,
                    on_invalid="status")
        dt = time.perf_counter() - t0
        ok = bool(r.success)
        rows.append({"id": p["id"], "success": ok, "status": jp.Status(int(r.status)).name, "stage": int(r.stats["stage"]), "time_s": dt,
                     "path": np.asarray(r.path)[: int(r.n_waypoints)] if ok else None})
    out = {"available": True, "version": jp.__version__, "planner": "plan (research: APF + A* escape + IRRT + B-spline)",
           "compile_s": compile_s, "batch": {}, "problems": rows}
    if not args.batch:
        return out
    qs = np.stack([p["q_start"] for p in problems])
    qg = np.stack([p["q_goal"] for p in problems])
    t0 = time.perf_counter()
    jp.plan_batch(arm, cap, qs, qg, key=key, config=cfg, margin=args.margin, on_invalid="status")
    batch_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    rb = jp.plan_batch(arm, cap, qs, qg, key=key, config=cfg, margin=args.margin, on_invalid="status")
    batch_s = time.perf_counter() - t0
    out["batch"] = {"B": len(problems), "first_s": batch_first, "wall_s": batch_s, "per_problem_s": batch_s / len(problems),
                    "success": float(np.mean(rb.success))}
    return out


# ---------------------------------------------------------------------------------------------


def summarize(arm, problems, runs: dict, args) -> tuple[list[dict], dict]:
    """One row per planner (solved paths re-checked in MuJoCo) and the jaxplan / peer ratios."""
    by_id = {p["id"]: p for p in problems}
    rows, solved_ids = [], {}
    for name, run in runs.items():
        if not run.get("available"):
            rows.append({"planner": name, "available": False, "reason": run.get("reason")})
            continue
        ok_ids, times, lengths, mj = [], [], {}, []
        for r in run["problems"]:
            times.append(r["time_s"])
            if r["success"] and r["path"] is not None and len(r["path"]):
                path = np.asarray(r["path"], np.float32)
                lengths[r["id"]] = float(path_length(jnp.asarray(path), jnp.int32(len(path))))
                p = by_id[r["id"]]
                free = bool(validate_native(arm, p["scene"], path[None], np.array([len(path)]), p["q_start"][None], p["q_goal"][None],
                                            resolution=args.resolution)[0])
                mj.append(free)
                r["mujoco_valid"] = free
                ok_ids.append(r["id"])
        solved_ids[name] = set(ok_ids)
        rows.append({"planner": name, "available": True, "version": run.get("version"), "detail": run.get("planner"),
                     "problems": len(run["problems"]), "solved": len(ok_ids), "success": len(ok_ids) / max(1, len(run["problems"])),
                     "median_time_s": _bench.stats(times)["median"], "p95_time_s": _bench.stats(times)["p95"],
                     "median_path_length_rad": _bench.stats(list(lengths.values()))["median"],
                     "mujoco_valid": int(np.sum(mj)), "lengths": lengths,
                     "times": {r["id"]: r["time_s"] for r in run["problems"]}})
    ratios = {}
    jx = next((r for r in rows if r["planner"] == "jaxplan" and r["available"]), None)
    for r in rows:
        if r["planner"] == "jaxplan" or not r["available"] or jx is None:
            continue
        both = sorted(solved_ids["jaxplan"] & solved_ids[r["planner"]])
        if both:
            ratios[r["planner"]] = {
                "common_solved": len(both),
                "time": float(np.median([jx["times"][i] for i in both]) / np.median([r["times"][i] for i in both])),
                "path_length": float(np.median([jx["lengths"][i] for i in both]) / np.median([r["lengths"][i] for i in both])),
                "success": jx["success"] / r["success"] if r["success"] else None,
            }
    return rows, ratios


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tabletop", type=int, default=12, help="table-top problems (one scene each)")
    p.add_argument("--mbm-per-family", type=int, default=2)
    p.add_argument("--peers", nargs="+", default=["ompl", "vamp"], choices=["ompl", "vamp"])
    p.add_argument("--timeout", type=float, default=10.0, help="OMPL planning time limit per problem, s")
    p.add_argument("--simplify-timeout", type=float, default=1.0)
    p.add_argument("--resolution", type=float, default=0.02, help="motion-check resolution, rad (∞-norm)")
    p.add_argument("--margin", type=float, default=0.01, help="obstacle clearance, m")
    p.add_argument("--arm", choices=["auto", "mbm", "ur5"], default="auto")
    p.add_argument("--no-batch", dest="batch", action="store_false", help="skip jaxplan's one-call plan_batch of all problems")
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        _bench.smoke_cache()
        args.tabletop, args.mbm_per_family, args.timeout, args.simplify_timeout, args.arm = 1, 0, 2.0, 0.2, "ur5"
    arm, label = _bench.bench_arm(which=args.arm)
    dev = _bench.device_info()
    problems = load_problems(arm, args)
    if not problems:
        raise SystemExit("no problems (give --tabletop N or the MotionBenchMaker tarball)")
    padded = jp.scenes.stack([q["scene"] for q in problems])  # common capacities: one compile per checker for all
    for i, q in enumerate(problems):
        q["scene"] = jax.tree.map(lambda x, i=i: x[i], padded)
    m = jnp.float32(args.margin)
    for q in problems:  # OMPL's checker demands the margin at the start and goal too; jaxplan only demands no contact there
        q["endpoints_keep_margin"] = all(bool(_state_free(arm, q["scene"], jnp.asarray(x, jnp.float32), m)) for x in (q["q_start"], q["q_goal"]))
    print(f"{len(problems)} problems; arm {arm.name} ({label}); {dev['device']}")
    runs = {"jaxplan": run_jaxplan(arm, problems, args)}
    if "ompl" in args.peers:
        runs["ompl"] = run_ompl(arm, problems, args)
    if "vamp" in args.peers:
        runs["vamp"] = run_vamp(arm, problems, args)
    rows, ratios = summarize(arm, problems, runs, args)
    print(f"{'planner':>8} {'solved':>9} {'median s':>9} {'p95 s':>8} {'len rad':>8} {'MuJoCo ok':>9}")
    for r in rows:
        if not r["available"]:
            print(f"{r['planner']:>8}  skipped: {r['reason']}")
            continue
        ml = r["median_path_length_rad"]
        print(f"{r['planner']:>8} {r['solved']:>4}/{r['problems']:<4} {r['median_time_s']:>9.3f} {r['p95_time_s']:>8.3f} "
              f"{ml if ml is not None else float('nan'):>8.3f} {r['mujoco_valid']:>9}")
    for k, v in ratios.items():
        print(f"jaxplan / {k}: time x{v['time']:.2f}, path length x{v['path_length']:.2f} on {v['common_solved']} problems both solved")
    per_problem = [{"id": q["id"], "source": q["source"], "endpoints_keep_margin": q["endpoints_keep_margin"],
                    **{f"{n}_{f}": next((x.get(f) for x in runs[n].get("problems", []) if x["id"] == q["id"]), None)
                       for n in runs for f in ("success", "time_s", "mujoco_valid", "stage")}} for q in problems]
    out = {"experiment": NAME, "command": _bench.command_line(), "arm": arm.name, "arm_source": label,
           "resolution_rad": args.resolution, "margin_m": args.margin, "timeout_s": args.timeout,
           "sources": sorted({q["source"] for q in problems}), "n_problems": len(problems),
           "n_endpoints_within_margin": int(sum(not q["endpoints_keep_margin"] for q in problems)),
           "jaxplan_compile_s": runs["jaxplan"]["compile_s"], "jaxplan_batch": runs["jaxplan"]["batch"],
           **dev, "rows": rows, "ratios": ratios, "per_problem": per_problem}
    _bench.write_json(args.out, NAME, out)
    return out


if __name__ == "__main__":
    main()
