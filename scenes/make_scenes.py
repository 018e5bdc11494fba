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
  A solution must first back out and go up and over the wall. (Checked: the straight segment's
  obstacle clearance falls to -0.06 m; normalised gradient descent of ``jaxplan.potential`` with
  default ``APFParams`` from the start settles with the tool 0.43 m from the target.) ``meta`` holds ``q_start``,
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

# U trap: bottom wall 3 cm thick at x = 0.52 m, side walls at y = ±0.22 m reaching back to x = 0.22 m,
# all spanning z ∈ [-0.07, 0.35] m.
TRAP_BOXES = {
    "center": [[0.52, 0.0, 0.14], [0.37, 0.22, 0.14], [0.37, -0.22, 0.14]],
    "half": [[0.015, 0.235, 0.21], [0.15, 0.015, 0.21], [0.15, 0.015, 0.21]],
}
TRAP_TARGET = (0.66, 0.0, 0.22)  # m, 0.13 m behind the bottom wall, 0.13 m below its top; 0.67 m from the shoulder
TRAP_START_TOOL = (0.38, 0.0, 0.15)  # m, tool point inside the cup, tool axis +x (pointing at the bottom wall)
# Found by `python scenes/make_scenes.py --search` (search_q, seeds 0 and 1); rad. Checked by the tests:
# tool point within 1 mm of its target, obstacle clearance 0.09 m (start) / 0.03 m (goal), no self-collision.
TRAP_Q_START = (2.4802, -1.9998, 2.6295, -0.6297, 0.9094, 2.1727)
TRAP_Q_GOAL = (2.8679, -1.0091, 1.0524, -1.233, -1.2216, -2.1528)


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


def trap_clearances(arm, scene, q):
    """(obstacle clearance, self clearance) of q [..., 6], m, by jaxplan.geometry."""
    import jax.numpy as jnp

    from jaxplan.geometry import self_distances, sphere_clearance
    from jaxplan.kinematics import sphere_centers

    return jnp.min(sphere_clearance(arm, scene, q), -1), jnp.min(self_distances(arm, sphere_centers(arm, q)), -1)


def search_q(arm, scene, tool_xyz, *, approach=None, seed=0, n_random=20000, n_refine=64, iters=600, margin=0.03):
    """Seeded numerical search for a collision-free q with the tool point at ``tool_xyz``.

    Random configurations within the joint limits are ranked by cost; the best ``n_refine`` are
    refined by Adam on ``‖p_tool − x‖² + w_a (1 − z_tool·approach) + w_c relu(margin − d_obs)² +
    w_c relu(−d_self)²`` (``d_obs``: obstacle clearance; ``d_self``: self clearance).
    The obstacle clearance is required > 0.01 m and the self clearance > 0 (the UR5 sphere model
    has a link-4/link-6 sphere pair that is never more than ~1.7 mm apart, so the combined
    ``jaxplan.clearance`` cannot exceed that).

    Returns:
      ``(q [6] rad, tool position error m, obstacle clearance m, self clearance m)``.
    """
    import jax
    import jax.numpy as jnp
    import optax

    x = jnp.asarray(tool_xyz, jnp.float32)
    a = None if approach is None else jnp.asarray(approach, jnp.float32)

    def cost(q):
        T = jp.tool_pose(arm, q)
        d_obs, d_self = trap_clearances(arm, scene, q)
        e = jnp.sum(jnp.square(T[:3, 3] - x))
        if a is not None:
            e = e + 0.05 * (1.0 - jnp.dot(T[:3, 2], a))
        return e + 100.0 * (jnp.square(jax.nn.relu(margin - d_obs)) + jnp.square(jax.nn.relu(1e-3 - d_self)))

    key = jax.random.PRNGKey(seed)
    q0 = jax.random.uniform(key, (n_random, 6), minval=arm.lower, maxval=arm.upper)
    q = q0[jnp.argsort(jax.jit(jax.vmap(cost))(q0))[:n_refine]]
    opt = optax.adam(0.01)

    @jax.jit
    def step(q, st):
        g = jax.vmap(jax.grad(cost))(q)
        up, st = opt.update(g, st)
        return jnp.clip(q + up, arm.lower, arm.upper), st

    st = opt.init(q)
    for _ in range(iters):
        q, st = step(q, st)
    err = jnp.linalg.norm(jp.tool_pose(arm, q)[:, :3, 3] - x, axis=-1)
    d_obs, d_self = trap_clearances(arm, scene, q)
    i = int(jnp.argmin(jnp.where((d_obs > 0.01) & (d_self > 0), err, 1e3 + err)))
    return np.asarray(q[i], float), float(err[i]), float(d_obs[i]), float(d_self[i])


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
        for name, r in (("TRAP_Q_START", qs), ("TRAP_Q_GOAL", qg)):
            print(f"{name} = {np.round(r[0], 4).tolist()}  # err {r[1]:.4f} m, d_obs {r[2]:.4f} m, d_self {r[3]:.4f} m")
        return
    for name, (scene, meta) in build().items():
        save(scene, os.path.join(args.out, name), meta=meta)
        print("wrote", os.path.join(args.out, name))


if __name__ == "__main__":
    main()
