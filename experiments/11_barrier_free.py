"""Fig. 12 of the paper: barrier-free planning, research method vs IRRT, path length against the straight line.

An orchard scene with obstacle ratio 0 (``jp.scenes.orchard(obstacle_ratio=0)``: no trunk, branches,
fruit or foliage — only the ground plane and the pick targets) and ``--problems`` picking problems
(random start near the ready pose, IK goal at a target). Both planners plan every problem; successes
are validated with MuJoCo (native). Per problem: end-effector path length over the straight-line
distance between the start and goal tool points (≥ 1; 1 = a straight tool path), and joint-space path
length over ``‖q_goal − q_start‖`` (1 = the straight joint-space segment).

  python experiments/11_barrier_free.py                # 32 problems
  python experiments/11_barrier_free.py --small        # smoke test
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
from write_results import PAPER_FIG12

import jaxplan as jp

NAME = "11_barrier_free"
METHODS = {"IRRT": "irrt", "research": "research"}

PAPER = PAPER_FIG12  # the paper's numbers live in write_results.py, with their citations


def main(argv=None) -> dict:
    p = C.parser(__doc__)
    p.add_argument("--problems", type=int, default=32)
    args = p.parse_args(argv)
    if args.small:
        args.problems = 2
    t_start = time.perf_counter()
    arm = jp.problems.orchard_arm()
    scene, info = jp.scenes.orchard(seed=args.seed, obstacle_ratio=0.0, n_targets=5, return_info=True)
    n_obstacles = sum(scene.count(k) for k in jp.scene.KINDS)
    pr = jp.problems.orchard_problems(arm, scene, args.problems, key=jax.random.PRNGKey(args.seed), approach=-info["approach"])
    tool = lambda q: np.asarray(jp.tool_pose(arm, jnp.asarray(q, jnp.float32))[..., :3, 3])
    ee_line = np.linalg.norm(tool(pr.q_goal) - tool(pr.q_start), axis=-1)
    q_line = np.linalg.norm(pr.q_goal - pr.q_start, axis=-1)
    out = {"experiment": NAME, "command": C.command(NAME, argv), "machine": C.machine(), "paper": PAPER,
           "n_problems": args.problems, "n_obstacles": n_obstacles, "validate": "native", "rows": [],
           "straight_ee_m": ee_line.tolist(), "straight_joint_rad": q_line.tolist()}
    paths = {}
    for name, m in METHODS.items():
        r = C.run_planner(arm, scene, pr.q_start, pr.q_goal, m, seed=args.seed + 1)
        ok = r["success"]
        ee_ratio = r["ee_path_length"] / ee_line
        q_ratio = r["joint_path_length"] / q_line
        out["rows"].append({
            "method": name, "success_rate": float(ok.mean()), "n": len(ok),
            "mean_ee_path_length_m": C.nanmean(r["ee_path_length"]), "mean_straight_ee_m": float(ee_line.mean()),
            "mean_ee_ratio": C.nanmean(ee_ratio), "median_ee_ratio": C.nanmedian(ee_ratio), "max_ee_ratio": float(np.nanmax(ee_ratio)) if ok.any() else None,
            "mean_joint_ratio": C.nanmean(q_ratio), "median_joint_ratio": C.nanmedian(q_ratio),
            "stages": {str(s): int((r["stage"] == s).sum()) for s in (-1, 0, 1, 2)},
            "mean_planning_time_s": C.nanmean(r["planning_time"]), "ee_ratio": ee_ratio.tolist(),
        })
        paths[name] = [r["path"][i, : r["n_waypoints"][i]] for i in range(len(ok)) if ok[i]]
        print(f"{name:>9}: success {100 * ok.mean():.0f} %  ee length / straight line {out['rows'][-1]['mean_ee_ratio']}", flush=True)
    fig = os.path.join(args.out, f"{NAME}.png")
    os.makedirs(args.out, exist_ok=True)
    _figure(arm, pr, paths, out, fig, tool)
    out["figures"] = [fig]
    out["total_s"] = time.perf_counter() - t_start
    C.write_json(args.out, NAME, out)
    return out


def _figure(arm, pr, paths, out, path, tool) -> None:
    """Left: tool paths of the first problem both planners solved (and the straight line); right: ratios."""
    from jaxplan.plots import _plt

    plt = _plt()
    fig = plt.figure(figsize=(10, 4))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    a, b = tool(pr.q_start[0]), tool(pr.q_goal[0])
    ax.plot(*np.stack([a, b]).T, "k--", lw=1, label="straight line")
    for (name, ps), col in zip(paths.items(), ("tab:red", "tab:blue")):
        if ps:
            ax.plot(*tool(ps[0]).T, color=col, lw=1.5, label=name)
    ax.scatter(*a, c="k", s=15)
    ax.scatter(*b, c="gold", s=40, marker="*")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    ax.set_title("tool path, problem 0 (no obstacles)", fontsize=9)
    a2 = fig.add_subplot(1, 2, 2)
    data = [[v for v in r["ee_ratio"] if v is not None and np.isfinite(v)] for r in out["rows"]]
    a2.boxplot([d if d else [np.nan] for d in data], tick_labels=[r["method"] for r in out["rows"]])
    a2.axhline(1.0, color="k", ls=":", lw=1)
    a2.set_ylabel("tool path length / straight line")
    C.save_figure(fig, path)


if __name__ == "__main__":
    C.run_main(main)
