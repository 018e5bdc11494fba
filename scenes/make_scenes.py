"""Writes the hand-made scenes of ``scenes/`` (deterministic; run from anywhere).

Usage::

    python scenes/make_scenes.py            # writes empty.json, single_tree.json, u_trap.json here
    python scenes/make_scenes.py --search   # re-runs the seeded joint-space searches for the U trap

Scenes (world = UR5 base frame, z up, metres; the ground is at ``jaxplan.orchard.GROUND_Z`` = -0.6 m,
the arm riding on a platform):

* ``empty.json`` — ground only, one pick target in reach (:data:`EMPTY_TARGET`).
* ``single_tree.json`` — ``orchard(seed=0, obstacle_ratio=0.25, fruit="apple")``; its ``meta``
  holds the achieved ratio, the canopy box and the approach directions.
* ``u_trap.json`` — a U-shaped trap: three boxes (a bottom wall across the arm's line of approach
  and two side walls) form a cup open towards the arm and open at the top. The start pose
  :data:`TRAP_Q_START` puts the gripper inside the cup pointing +x; the target :data:`TRAP_TARGET`
  lies behind the cup's bottom. The attractive field pulls the tool straight into the bottom
  wall and the side walls stop it sliding sideways, so plain APF descent (eq. 6–8, 12) settles in
  the cup — a local minimum (eq. 9) — and the straight joint-space segment start → goal collides.
  A solution must first back out and go up and over the wall. ``meta`` holds ``q_start``,
  ``target`` and ``q_goal``: a collision-free (clearance > 0.01 m) configuration with the tool
  point at the target, found by :func:`search_q` (seeded random restarts + gradient descent).
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import jaxplan as jp  # noqa: E402
from jaxplan import orchard as orc  # noqa: E402
from jaxplan.scene import from_primitives, save  # noqa: E402

EMPTY_TARGET = (0.55, 0.10, 0.30)  # m, 0.53 m from the shoulder

# U trap: bottom wall at x ≈ 0.56 m, side walls at y = ±0.22 m reaching back to x = 0.26 m, z ∈ [-0.07, 0.43] m.
TRAP_BOXES = {
    "center": [[0.56, 0.0, 0.18], [0.41, 0.22, 0.18], [0.41, -0.22, 0.18]],
    "half": [[0.015, 0.235, 0.25], [0.15, 0.015, 0.25], [0.15, 0.015, 0.25]],
}
TRAP_TARGET = (0.70, 0.0, 0.18)  # m, behind the bottom wall; 0.71 m from the shoulder
TRAP_START_TOOL = (0.40, 0.0, 0.18)  # m, tool point inside the cup, approach axis +x
# Found by `python scenes/make_scenes.py --search` (search_q, seeds 0 and 1); rad.
TRAP_Q_START = None
TRAP_Q_GOAL = None


def empty_scene():
    """Ground only and one target in reach."""
    return from_primitives(ground_z=orc.GROUND_Z, targets=np.asarray([EMPTY_TARGET])), {
        "description": "ground only, one target in reach", "target": list(EMPTY_TARGET)}


def single_tree_scene():
    """The default apple tree at obstacle ratio 0.25 (paper Fig. 16)."""
    scene, info = orc.orchard(seed=0, obstacle_ratio=0.25, fruit="apple", return_info=True)
    meta = {
        "description": "orchard(seed=0, obstacle_ratio=0.25, fruit='apple')",
        "obstacle_ratio": info["obstacle_ratio"],
        "canopy": [list(x) for x in orc.CANOPY],
        "approach": np.asarray(info["approach"]).round(6).tolist(),
    }
    return scene, meta


def u_trap_scene(q_start=None, q_goal=None):
    """The U trap (three boxes), its target, and the start/goal configurations."""
    q_start = TRAP_Q_START if q_start is None else q_start
    q_goal = TRAP_Q_GOAL if q_goal is None else q_goal
    b = TRAP_BOXES
    scene = from_primitives(
        boxes=(np.asarray(b["center"]), None, np.asarray(b["half"])),
        ground_z=orc.GROUND_Z,
        targets=np.asarray([TRAP_TARGET]),
    )
    meta = {
        "description": "U-shaped trap open towards the arm; target behind the bottom wall (APF local minimum)",
        "target": list(TRAP_TARGET),
        "q_start": None if q_start is None else [float(x) for x in q_start],
        "q_goal": None if q_goal is None else [float(x) for x in q_goal],
    }
    return scene, meta


def build():
    """{file name: (scene, meta)} of every hand-made scene."""
    return {"empty.json": empty_scene(), "single_tree.json": single_tree_scene(), "u_trap.json": u_trap_scene()}


def search_q(arm, scene, tool_xyz, *, approach=None, seed=0, n_random=20000, n_refine=64, iters=400, margin=0.02):
    """Seeded numerical search for a collision-free q with the tool point at ``tool_xyz``.

    Random configurations within the joint limits are ranked by tool-point error and clearance; the
    best ``n_refine`` are refined by gradient descent on
    ``‖p_tool − x‖² + w_a (1 − z_tool·approach) + w_c relu(margin − clearance)²``.

    Returns:
      ``(q [6] rad, position error m, clearance m)`` of the best refined configuration.
    """
    import jax
    import jax.numpy as jnp

    x = jnp.asarray(tool_xyz, jnp.float32)
    a = None if approach is None else jnp.asarray(approach, jnp.float32)

    def cost(q):
        T = jp.tool_pose(arm, q)
        c = jp.clearance(arm, scene, q)
        e = jnp.sum(jnp.square(T[:3, 3] - x))
        if a is not None:
            e = e + 0.05 * (1.0 - jnp.dot(T[:3, 2], a))
        return e + 10.0 * jnp.square(jax.nn.relu(margin - c))

    key = jax.random.PRNGKey(seed)
    q0 = jax.random.uniform(key, (n_random, 6), minval=arm.lower, maxval=arm.upper)
    c0 = jax.vmap(cost)(q0)
    q = q0[jnp.argsort(c0)[:n_refine]]
    grad = jax.jit(jax.vmap(jax.grad(cost)))
    for i in range(iters):
        q = jnp.clip(q - 0.5 * grad(q) / (1.0 + 0.01 * i), arm.lower, arm.upper)
    T = jp.tool_pose(arm, q)
    err = jnp.linalg.norm(T[:, :3, 3] - x, axis=-1)
    clr = jp.clearance(arm, scene, q)
    score = jnp.where(clr > 0.01, err, 1e3 + err)
    i = int(jnp.argmin(score))
    return np.asarray(q[i], float), float(err[i]), float(clr[i])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=HERE, help="output folder (default: this script's folder)")
    p.add_argument("--search", action="store_true", help="re-run the U-trap start/goal searches and print them")
    args = p.parse_args(argv)
    if args.search:
        arm = jp.arms.ur5()
        trap, _ = u_trap_scene()
        qs = search_q(arm, trap, TRAP_START_TOOL, approach=(1.0, 0.0, 0.0), seed=0)
        qg = search_q(arm, trap, TRAP_TARGET, seed=1)
        print("TRAP_Q_START =", np.round(qs[0], 4).tolist(), "err %.4f clr %.4f" % qs[1:])
        print("TRAP_Q_GOAL =", np.round(qg[0], 4).tolist(), "err %.4f clr %.4f" % qg[1:])
        return
    for name, (scene, meta) in build().items():
        save(scene, os.path.join(args.out, name), meta=meta)
        print("wrote", os.path.join(args.out, name))


if __name__ == "__main__":
    main()
