"""Fig. 13–14 of the paper: three start positions a, b, c in an orchard; tool path length and execution time of 4 planners.

One apple orchard scene (obstacle ratio ``--ratio``) with ``--targets`` pick targets. Start
positions: a, b, c = the ready posture with the base joint turned by −0.6, 0 and +0.6 rad (three
places the arm waits at). From each start every planner (IRRT, IAPF, classic APF, research) plans
to the IK goal of every reachable target; successes are validated with MuJoCo (native). Per start
and planner: mean end-effector path length (m), mean execution time of the time-scaled path (s,
joint velocity/acceleration limits, ``jp.smoothing.time_scale``), and which stage solved each problem.

  python experiments/12_start_positions.py             # 3 starts x 5 targets x 4 planners
  python experiments/12_start_positions.py --small     # smoke test
"""

from __future__ import annotations

import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common as C
from write_results import PAPER_FIG14

import jaxplan as jp

NAME = "12_start_positions"
STARTS = {"a": -0.6, "b": 0.0, "c": 0.6}  # base-joint offset from the ready posture, rad

PAPER = PAPER_FIG14  # the paper's numbers live in write_results.py, with their citations


def main(argv=None) -> dict:
    p = C.parser(__doc__)
    p.add_argument("--ratio", type=float, default=0.25)
    p.add_argument("--targets", type=int, default=5)
    args = p.parse_args(argv)
    if args.small:
        args.targets = 1
    t_start = time.perf_counter()
    arm = jp.problems.orchard_arm()
    scene, info = jp.scenes.orchard(seed=args.seed, obstacle_ratio=args.ratio, fruit="apple", n_targets=args.targets, return_info=True)
    pr = jp.problems.orchard_problems(arm, scene, 4 * args.targets, key=jax.random.PRNGKey(args.seed), approach=-info["approach"])
    _, first = np.unique(pr.target, return_index=True)  # one goal per reachable target
    goals = pr.q_goal[np.sort(first)]
    starts = np.stack([jp.problems.READY + np.eye(6)[0] * off for off in STARTS.values()])
    free = np.asarray(jp.clearance(arm, scene, jnp.asarray(starts, jnp.float32))) > 0.01
    if not free.all():
        raise jp.CollisionError(f"start positions {[k for k, f in zip(STARTS, free) if not f]} collide in scene seed {args.seed}")
    G = len(goals)
    qs = np.repeat(starts, G, axis=0)
    qg = np.tile(goals, (len(starts), 1))
    group = np.repeat(list(STARTS), G)
    out = {"experiment": NAME, "command": C.command(NAME, argv), "machine": C.machine(), "paper": PAPER,
           "planners": C.PLANNERS, "n_goals": G, "obstacle_ratio": info["obstacle_ratio"], "validate": "native",
           "starts": {k: s.tolist() for k, s in zip(STARTS, starts)}, "rows": []}
    paths = {}
    for name, m in C.PLANNERS.items():
        r = C.run_planner(arm, scene, qs, qg, m, seed=args.seed + 3)
        for g in STARTS:
            sel = group == g
            ok = r["success"][sel]
            out["rows"].append({
                "start": g, "planner": name, "n": int(sel.sum()), "success_rate": float(ok.mean()),
                "mean_ee_path_length_m": C.nanmean(r["ee_path_length"][sel]),
                "mean_execution_time_s": C.nanmean(r["execution_time"][sel]),
                "stages": {str(s): int((r["stage"][sel] == s).sum()) for s in (-1, 0, 1, 2)},
                "ee_path_length_m": r["ee_path_length"][sel].tolist(),
            })
        paths[name] = [r["path"][i, : r["n_waypoints"][i]] if r["success"][i] else None for i in range(len(qs))]
        print(f"{name:>18}: " + "  ".join(f"{x['start']}: {x['mean_ee_path_length_m'] or float('nan'):.3f} m "
                                          f"{x['mean_execution_time_s'] or float('nan'):.2f} s" for x in out["rows"][-3:]), flush=True)
    fig = os.path.join(args.out, f"{NAME}.png")
    os.makedirs(args.out, exist_ok=True)
    _figure(arm, scene, paths, out, fig)
    out["figures"] = [fig]
    out["total_s"] = time.perf_counter() - t_start
    C.write_json(args.out, NAME, out)
    return out


def _figure(arm, scene, paths, out, path) -> None:
    """Left: tool paths from start a to goal 0 (IRRT vs research, Fig. 13); middle/right: Fig. 14's bars."""
    from jaxplan.plots import _plt, _surface_points

    plt = _plt()
    tool = lambda q: np.asarray(jp.tool_pose(arm, jnp.asarray(q, jnp.float32))[..., :3, 3])
    fig = plt.figure(figsize=(13, 4))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    pts = _surface_points(scene, per=12)
    for k, c in (("wood", "saddlebrown"), ("foliage", "forestgreen"), ("fruit", "tab:red")):
        if len(pts[k]):
            ax.scatter(*pts[k].T, s=0.5, c=c, alpha=0.3, depthshade=False)
    for name, col in (("IRRT", "C0"), ("research", "C3")):  # the bar colours of the same planners
        for i, g in enumerate(np.repeat(list(STARTS), out["n_goals"])):
            if paths[name][i] is not None:
                ax.plot(*tool(paths[name][i]).T, color=col, lw=1.2, label=name if i == 0 else None)
    ax.set_title("tool paths from a, b, c", fontsize=9)
    ax.legend(fontsize=7)
    planners = list(out["planners"])
    x = np.arange(len(STARTS))
    w = 0.8 / len(planners)
    for j, (key, yl, pk) in enumerate((("mean_ee_path_length_m", "tool path length (m)", "length_m"),
                                       ("mean_execution_time_s", "execution time (s)", "time_s"))):
        a = fig.add_subplot(1, 3, 2 + j)
        for k, name in enumerate(planners):
            vals = [next(r for r in out["rows"] if r["start"] == g and r["planner"] == name)[key] or 0.0 for g in STARTS]
            a.bar(x + (k - (len(planners) - 1) / 2) * w, vals, w, label=name)
        for name, mk in (("IRRT", "v"), ("research", "^")):
            a.plot(x, [out["paper"][g][name][pk] for g in STARTS], "k" + mk, ls="", label=f"paper {name}")
        a.set_xticks(x, list(STARTS))
        a.set_xlabel("start position")
        a.set_ylabel(yl)
        a.set_yscale("log")
        if j == 0:
            a.legend(fontsize=6)
    C.save_figure(fig, path)


if __name__ == "__main__":
    C.run_main(main)
