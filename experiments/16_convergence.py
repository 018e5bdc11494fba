"""Fig. 10–11 of the paper, with measurable quantities: convergence of each planner and path-length MAPE.

Scene sets: **A** = apple orchards at obstacle ratio 0.15, **B** = at 0.35 (``--scenes`` scenes per set,
``--per-scene`` problems each). Planners: IRRT, IAPF, classic APF, research.

Every planner runs with ``smooth=False`` (and room for 512 waypoints), so its path is the sequence of
configurations it stepped through (APF steps, A* moves, IRRT tree edges), and path lengths are those
of these raw paths.

* **Fig. 10 (convergence)** — on the first ``--traced`` problems of set A, along each planner's
  path: the total potential U (eq. 12, improved repulsive eq. 11, the same field for every planner)
  and the tool's distance to the goal's tool point, against the iteration (waypoint) index. Table: median iterations until the tool is within 1 cm of the goal, and the final
  potential.
* **Fig. 11 (MAPE)** — every planner plans every problem with its default budget and with a long
  budget (4× APF steps, 4× IRRT iterations and tree, 4× A* escape nodes, 6 escapes). The reference
  length of a problem is the shortest end-effector path any planner found at either budget; a
  planner's error on a problem is ``|L − L_ref| / L_ref``. MAPE after k iterations (k = APF steps +
  A* nodes + IRRT iterations the planner used) counts the problems that planner had solved within k;
  for the deterministic-prefix planners (APF, IAPF, IRRT: a smaller budget runs the same first k
  iterations) this equals a rerun with budget k; for the research pipeline it is an approximation (a
  smaller APF budget would hand over to A*/IRRT earlier). The solved fraction is reported beside it.
  All successes are validated with MuJoCo (native).

  python experiments/16_convergence.py                 # 2 sets x 8 problems x 4 planners x 2 budgets
  python experiments/16_convergence.py --small         # smoke test
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C
from write_results import PAPER_FIG10, PAPER_FIG11

import jaxplan as jp
from jaxplan.apf import APFConfig
from jaxplan.astar import AStarConfig

NAME = "16_convergence"
SETS = {"A": 0.15, "B": 0.35}
CONVERGED_M = 0.01  # tool within 1 cm of the goal's tool point
RAW = 512  # waypoint capacity: a default-budget APF path (≤ 302 steps) is kept whole

PAPER = {"convergence": PAPER_FIG10, "mape": PAPER_FIG11}  # the paper's numbers live in write_results.py, with their citations


def long_budget(method: str) -> dict:
    """The long-budget configuration of one planner (4× its default budgets, 6 escapes)."""
    base = jp.batch.for_method(method)
    kw = {"apf": dataclasses.replace(APFConfig(), max_steps=4 * base.apf.max_steps),
          "rrt": dataclasses.replace(base.rrt, max_iters=4 * base.rrt.max_iters, capacity=4 * base.rrt.capacity),
          "astar": AStarConfig(**{**base.astar.__dict__, "max_nodes": 4 * base.astar.max_nodes})}
    if method != "apf":
        kw["max_escapes"] = 6
    return kw


def _traces(arm, scene, r: dict, qg: np.ndarray, params) -> list[dict]:
    """Potential and tool distance to the goal along each raw path (one dict per problem)."""
    U = jax.jit(lambda s, q, g: jp.potential(arm, s, q, g, params))
    tool = lambda q: jp.tool_pose(arm, q)[..., :3, 3]
    out = []
    for i in range(len(qg)):
        n = int(r["n_waypoints"][i])
        q = jnp.asarray(r["path"][i, :n], jnp.float32)
        g = jnp.broadcast_to(jnp.asarray(qg[i], jnp.float32), q.shape)
        s = jax.tree.map(lambda x, i=i: x[i], scene)
        d = np.linalg.norm(np.asarray(tool(q) - tool(g[:1])), axis=-1)
        hit = np.flatnonzero(d <= CONVERGED_M)
        out.append({"success": bool(r["success"][i]), "potential": np.asarray(U(s, q, g)).tolist(), "dist_m": d.tolist(),
                    "converged_iter": int(hit[0]) if len(hit) else None})
    return out


def mape_curve(iters: np.ndarray, length: np.ndarray, ok: np.ndarray, ref: np.ndarray, grid: np.ndarray) -> dict:
    """MAPE (%) over the problems solved within k iterations, and the solved fraction, for each k of ``grid``."""
    err = 100 * np.abs(length - ref) / ref
    m, frac = [], []
    for k in grid:
        sel = ok & (iters <= k) & np.isfinite(ref)
        m.append(float(err[sel].mean()) if sel.any() else None)
        frac.append(float(sel.mean()))
    sel = ok & np.isfinite(ref)
    return {"grid": grid.tolist(), "mape": m, "solved": frac, "final_mape": float(err[sel].mean()) if sel.any() else None,
            "final_solved": float(ok.mean()), "err": np.where(sel, err, np.nan).tolist()}


def main(argv=None) -> dict:
    p = C.parser(__doc__)
    p.add_argument("--scenes", type=int, default=4, help="scenes per set")
    p.add_argument("--per-scene", type=int, default=2)
    p.add_argument("--traced", type=int, default=8, help="set-A problems traced for Fig. 10")
    args = p.parse_args(argv)
    if args.small:
        args.scenes, args.per_scene, args.traced = 1, 1, 1
    t_start = time.perf_counter()
    arm = jp.problems.orchard_arm()
    params = jp.APFParams()
    made = {k: C.make_scenes([(args.seed + 500 + s, r, "apple") for s in range(C.spare(args.scenes))]) for k, r in SETS.items()}
    cap = C.common_capacity([s for k in SETS for s, _ in made[k]])
    sets = {k: C.orchard_set(made[k], n_per_scene=args.per_scene, key_base=args.seed, capacity=cap, n_scenes=args.scenes) for k in SETS}
    scenes = {k: C.per_problem_scene(v[0], v[4]) for k, v in sets.items()}
    out = {"experiment": NAME, "command": C.command(NAME, argv), "machine": C.machine(), "paper": PAPER, "sets": SETS,
           "n_problems": {k: len(v[2]) for k, v in sets.items()}, "validate": "native",
           "long_budget": {m: {k: (v.__dict__ if hasattr(v, "__dict__") else v) for k, v in long_budget(m).items()} for m in C.PLANNERS.values()},
           "rows": [], "traces": {}}

    # Every run keeps its raw path (smooth=False): Fig. 10 traces it, Fig. 11 measures its length; one
    # configuration per planner and budget, shared by both sets (same batch size), so few compilations.
    runs = {}
    for k in SETS:
        _, _, qs, qg, _ = sets[k]
        for name, m in C.PLANNERS.items():
            runs[k, name, "default"] = C.run_planner(arm, scenes[k], qs, qg, m, seed=args.seed + 13, smooth=False, capacity=RAW)
            runs[k, name, "long"] = C.run_planner(arm, scenes[k], qs, qg, m, seed=args.seed + 13, smooth=False, capacity=RAW,
                                               **long_budget(m))
            if k == "A":
                kA = min(args.traced, len(qs))
                sA = jax.tree.map(lambda x, kA=kA: x[:kA], scenes["A"])
                r = {key: v[:kA] for key, v in runs[k, name, "default"].items() if key != "batch_s"}
                out["traces"][name] = _traces(arm, sA, r, qg[:kA], params)
            print(f"set {k} {name:>18}: default {100 * runs[k, name, 'default']['success'].mean():.0f} %  "
                  f"long {100 * runs[k, name, 'long']['success'].mean():.0f} %", flush=True)
    for k in SETS:
        lengths = np.stack([np.where(r["success"], r["ee_path_length"], np.inf) for (kk, _, _), r in runs.items() if kk == k])
        ref = lengths.min(0)
        ref = np.where(np.isfinite(ref), ref, np.nan)
        used = {name: runs[k, name, "default"]["apf_steps"] + runs[k, name, "default"]["astar_nodes"] + runs[k, name, "default"]["rrt_iterations"]
                for name in C.PLANNERS}
        top = max(1, int(max(u.max() for u in used.values())))
        grid = np.unique(np.round(np.geomspace(1, top, 40)).astype(int))
        for name in C.PLANNERS:
            r = runs[k, name, "default"]
            curve = mape_curve(used[name], r["ee_path_length"], r["success"], ref, grid)
            tr = out["traces"].get(name, []) if k == "A" else []
            conv = [t["converged_iter"] for t in tr if t["converged_iter"] is not None]
            out["rows"].append({
                "set": k, "planner": name, "n": len(r["success"]), "success_rate": float(r["success"].mean()),
                "long_success_rate": float(runs[k, name, "long"]["success"].mean()),
                "final_mape_pct": curve["final_mape"], "median_iterations": C.nanmedian(np.where(r["success"], used[name], np.nan)),
                "median_converged_iter": C.nanmedian(conv) if conv else None,
                "median_final_potential": C.nanmedian([t["potential"][-1] for t in tr]) if tr else None,
                "curve": curve,
            })
        out["reference_m"] = {**out.get("reference_m", {}), k: ref.tolist()}
    os.makedirs(args.out, exist_ok=True)
    out["figures"] = [_fig10(out, os.path.join(args.out, f"{NAME}_fig10.png")), _fig11(out, os.path.join(args.out, f"{NAME}_fig11.png"))]
    out["total_s"] = time.perf_counter() - t_start
    C.write_json(args.out, NAME, out)
    return out


def _fig10(out: dict, path: str) -> str:
    """Potential (log) and tool distance to goal against the iteration, one line per planner and problem."""
    from jaxplan.plots import _plt

    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    for (name, tr), col in zip(out["traces"].items(), ("tab:orange", "tab:green", "tab:red", "tab:blue")):
        for j, t in enumerate(tr):
            a1.plot(np.maximum(t["potential"], 1e-6), color=col, lw=1, label=name if j == 0 else None)
            a2.plot(t["dist_m"], color=col, lw=1, label=name if j == 0 else None)
    a1.set_yscale("log")
    a1.set_xlabel("iteration (waypoint of the raw path)")
    a1.set_ylabel("potential U (eq. 12)")
    a2.axhline(CONVERGED_M, color="k", ls=":", lw=0.8)
    a2.set_xlabel("iteration (waypoint of the raw path)")
    a2.set_ylabel("tool distance to goal (m)")
    a1.legend(fontsize=7)
    C.save_figure(fig, path)
    return path


def _fig11(out: dict, path: str) -> str:
    """MAPE (%) of the path length against iterations used, per set; solved fraction dashed (right axis)."""
    from jaxplan.plots import _plt

    plt = _plt()
    fig, axes = plt.subplots(1, len(out["sets"]), figsize=(10, 3.6))
    for ax, k in zip(np.atleast_1d(axes), out["sets"]):
        ax2 = ax.twinx()
        for r, col in zip([r for r in out["rows"] if r["set"] == k], ("tab:orange", "tab:green", "tab:red", "tab:blue")):
            c = r["curve"]
            ax.plot(c["grid"], [np.nan if v is None else v for v in c["mape"]], color=col, label=r["planner"])
            ax2.plot(c["grid"], c["solved"], color=col, ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("iterations used (APF steps + A* nodes + IRRT iterations)")
        ax.set_ylabel("MAPE of tool path length (%)")
        ax2.set_ylabel("solved fraction (dashed)")
        ax.set_title(f"set {k} (obstacle ratio {out['sets'][k]})", fontsize=9)
        ax.legend(fontsize=7)
    C.save_figure(fig, path)
    return path


if __name__ == "__main__":
    C.run_main(main)
