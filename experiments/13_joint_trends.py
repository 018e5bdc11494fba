"""Fig. 15 of the paper: the six joint angles and the end-effector x, y, z over the steps of one plan.

Two plans by the research method, each recorded step by step (``smooth=False``: the returned path is
the sequence of APF steps, A* moves and connections the pipeline took, before any smoothing):

* ``paper_arm`` — the paper's arm (Table 1 D-H, ``jp.arms.paper_arm()``) in an empty workspace, from
  the zero posture to the paper's desired joint angles {1.3, 0.8, 0, −2.8, −0.6, −0.1} rad (§IV.B);
* ``orchard`` — the orchard UR5 (``jp.problems.orchard_arm()``) in an apple orchard at obstacle ratio
  0.25, first problem of ``jp.problems.orchard_problems``.

Per plan: the number of steps, the final joint angles against the goal, and the range of the tool
x, y, z; both paths are validated with MuJoCo (native).

  python experiments/13_joint_trends.py                # both plans
  python experiments/13_joint_trends.py --small        # smoke test (paper arm only)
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
from write_results import PAPER_FIG15

import jaxplan as jp

NAME = "13_joint_trends"

PAPER = PAPER_FIG15  # the paper's numbers live in write_results.py, with their citations


def _plan(name: str, arm, scene, q0: np.ndarray, q1: np.ndarray, seed: int) -> tuple[dict, np.ndarray]:
    r = C.run_planner(arm, scene, q0[None], q1[None], "research", seed=seed, smooth=False, capacity=512)
    n = int(r["n_waypoints"][0])
    q = r["path"][0, :n]
    x = np.asarray(jp.tool_pose(arm, jnp.asarray(q, jnp.float32))[..., :3, 3])
    row = {"plan": name, "success": bool(r["success"][0]), "steps": n - 1, "start_q": q0.tolist(), "goal_q": q1.tolist(),
           "final_q": q[-1].tolist(), "max_final_error_rad": float(np.max(np.abs(q[-1] - q1))),
           "stage": int(r["stage"][0]), "apf_steps": int(r["apf_steps"][0]), "escapes": int(r["escapes"][0]),
           "ee_min_m": x.min(0).tolist(), "ee_max_m": x.max(0).tolist(), "ee_path_length_m": float(r["ee_path_length"][0]),
           "q": q.tolist(), "ee": x.tolist()}
    return row, q


def main(argv=None) -> dict:
    p = C.parser(__doc__)
    args = p.parse_args(argv)
    t_start = time.perf_counter()
    out = {"experiment": NAME, "command": C.command(NAME, argv), "machine": C.machine(), "paper": PAPER, "validate": "native",
           "rows": []}
    arm = jp.arms.paper_arm()
    row, _ = _plan("paper_arm", arm, jp.scenes.from_primitives(), np.zeros(6), np.asarray(PAPER["goal_q"]), args.seed)
    out["rows"].append(row)
    if not args.small:
        arm = jp.problems.orchard_arm()
        scene, info = jp.scenes.orchard(seed=args.seed, obstacle_ratio=0.25, fruit="apple", n_targets=3, return_info=True)
        pr = jp.problems.orchard_problems(arm, scene, 1, key=jax.random.PRNGKey(args.seed), approach=-info["approach"])
        row, _ = _plan("orchard", arm, scene, pr.q_start[0], pr.q_goal[0], args.seed)
        out["rows"].append(row)
    for r in out["rows"]:
        print(f"{r['plan']:>9}: success {r['success']}  steps {r['steps']}  final {np.round(r['final_q'], 2).tolist()}", flush=True)
    os.makedirs(args.out, exist_ok=True)
    out["figures"] = []
    for r in out["rows"]:
        fig = os.path.join(args.out, f"{NAME}_{r['plan']}.png")
        _figure(r, fig)
        out["figures"].append(fig)
    out["total_s"] = time.perf_counter() - t_start
    C.write_json(args.out, NAME, out)
    return out


def _figure(r: dict, path: str) -> None:
    """Fig. 15 (a) joint angles and (b) tool x, y, z against the step index; goal angles dotted."""
    from jaxplan.plots import _plt

    plt = _plt()
    q, x = np.asarray(r["q"]), np.asarray(r["ee"])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    for j in range(q.shape[1]):
        line, = a1.plot(q[:, j], label=f"joint {j + 1}")
        a1.axhline(r["goal_q"][j], color=line.get_color(), ls=":", lw=0.8)
    a1.set_xlabel("step")
    a1.set_ylabel("joint angle (rad)")
    a1.set_title(f"{r['plan']}: {r['steps']} steps", fontsize=9)
    a1.legend(fontsize=7, ncol=2)
    for j, nm in enumerate("xyz"):
        a2.plot(x[:, j], label=nm)
    a2.set_xlabel("step")
    a2.set_ylabel("tool position (m)")
    a2.legend(fontsize=7)
    C.save_figure(fig, path)


if __name__ == "__main__":
    C.run_main(main)
