"""Numerical edge cases with defined, tested behaviour.

* Joint limits are closed intervals: a configuration exactly at a limit is valid (planner, geometry,
  validator); the next float beyond is not.
* An obstacle touching or penetrating the arm at the start (clearance ≤ 0) is a start in collision:
  ``CollisionError`` naming the link and obstacle (``on_invalid="raise"``) or ``START_IN_COLLISION``
  (``"status"``). A start closer than the margin but not touching is accepted as input; the path
  must then still be collision-free, since every later sample keeps the margin.
* A goal inside the repulsive range ``d0``: the improved repulsion (eq. 11, continuous reading)
  vanishes at the goal (``d_goal = 0``), so the goal stays the field's minimum; eq. 11 as printed
  vanishes only in its inner band, and the classic one (eq. 7) not at all.
* Coincident start and goal: a success with a path of at most two waypoints, both the start; lengths
  and execution time exactly 0 (the smoother keeps a path that shortcuts to one straight segment).
* Obstacles at distance 0 (and penetration) in eq. 7/8/11: finite potentials and gradients (the
  distance is clamped below at ``d_min``), no NaN.
"""

from __future__ import annotations

import importlib.util
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import potentials as P
from jaxplan.geometry import is_free, within_limits
from jaxplan.smoothing import path_length, time_scale
from jaxplan.types import Status

_spec = importlib.util.spec_from_file_location("e21", os.path.join(os.path.dirname(__file__), "..", "experiments", "21_false_success.py"))
E21 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(E21)

_time_scale = jax.jit(time_scale)
_value_grad = jax.jit(jax.value_and_grad(lambda arm, scene, x, g, form: jp.potential(arm, scene, x, g, jp.APFParams(), form), argnums=2),
                      static_argnums=4)
Q0 = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
K_R, D0, D_MIN = 0.002, 0.10, 1e-3


# ---------------------------------------------------------------------------------------------
# Joint limits are closed.


def test_configuration_exactly_at_limits_is_inside(ur5):
    lo, hi = np.asarray(ur5.lower), np.asarray(ur5.upper)
    q = np.stack([lo, hi, np.where(np.arange(6) % 2, lo, hi)]).astype(np.float32)
    inside = jax.jit(within_limits)
    assert np.all(np.asarray(inside(ur5, jnp.asarray(q))))
    beyond = q.copy()
    beyond[0, 3] = np.nextafter(lo[3], -np.inf, dtype=np.float32)
    beyond[1, 0] = np.nextafter(hi[0], np.inf, dtype=np.float32)
    assert not np.any(np.asarray(inside(ur5, jnp.asarray(beyond)))[:2])
    free = jp.scenes.from_primitives(ground_z=-5.0)
    q_free = np.stack([Q0, Q0]).astype(np.float32)
    q_free[:, [0, 5]] = [[lo[0], lo[5]], [hi[0], hi[5]]]  # base and wrist turns: no self-contact at any angle
    assert np.all(np.asarray(jax.jit(is_free)(ur5, free, jnp.asarray(q_free))))  # is_free agrees at the limits


def test_validator_accepts_a_path_at_the_limits(ur5):
    """The wrist turning from its lower to its upper limit is valid (limits are closed); one float past is not."""
    scene = jp.scenes.from_primitives(ground_z=-0.5)
    qa, qb = Q0.copy(), Q0.copy()
    qa[5], qb[5] = float(ur5.lower[5]), float(ur5.upper[5])
    path = np.linspace(qa, qb, 5).astype(np.float32)
    assert jp.validate(ur5, scene, path[None], q_start=qa, q_goal=qb, backend="native").all()
    past = path.copy()
    past[-1, 5] = np.nextafter(np.float32(ur5.upper[5]), np.float32(np.inf))
    assert not jp.validate(ur5, scene, past[None], q_start=qa, q_goal=past[-1], backend="native").any()


# ---------------------------------------------------------------------------------------------
# Obstacle touching the arm at the start.


def _touching(arm, q, gap: float):
    """A sphere obstacle ``gap`` m from the tool's collision sphere (negative: overlapping it)."""
    c = np.asarray(jp.kinematics.sphere_centers(arm, jnp.asarray(q, jnp.float32)))
    s = int(np.argmax(np.asarray(arm.sphere_link)))  # a sphere of the last link
    r = float(arm.sphere_radius[s])
    out = c[s] + np.array([0.0, 0.0, 1.0]) * (r + 0.03 + gap)  # straight above it
    return jp.scenes.from_primitives(spheres=(out[None], [0.03]), ground_z=-0.5)


def test_start_touching_an_obstacle_raises_naming_link_and_obstacle(ur5):
    scene = _touching(ur5, Q0, -1e-4)
    assert float(jp.clearance(ur5, scene, jnp.asarray(Q0, jnp.float32))) <= 0.0
    with pytest.raises(jp.CollisionError, match=r"problem 0: start configuration .* is in collision \(\w+ touches sphere_0\)"):
        jp.plan_batch(ur5, scene, Q0[None], (Q0 + 0.3)[None], key=jax.random.PRNGKey(0))
    with pytest.raises(jp.CollisionError, match=r"goal configuration"):
        jp.plan_batch(ur5, scene, (Q0 + 0.3)[None], Q0[None], key=jax.random.PRNGKey(0))


# ---------------------------------------------------------------------------------------------
# Eq. 7/8/11 at distance 0, penetration, band edges, goal inside d0.


@pytest.mark.parametrize("form", P.REPULSIVE_FORMS)
def test_repulsion_at_zero_and_negative_distance_is_finite(form):
    d = jnp.array([-0.05, -1e-9, 0.0, 1e-9, D_MIN, 0.5 * D0, D0, 2 * D0], jnp.float32)
    dg = jnp.full_like(d, 0.3)
    U = P.repulsive_potential(d, dg, K_R, D0, D_MIN, form)
    assert np.all(np.isfinite(np.asarray(U)))
    g = jax.vmap(jax.grad(lambda x, y: P.repulsive_potential(x, y, K_R, D0, D_MIN, form), argnums=(0, 1)))(d, dg)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
    # below d_min the distance is clamped: penetration and contact give the value at d_min
    assert np.allclose(np.asarray(U[:4]), float(U[4]))
    assert float(U[-1]) == 0.0  # beyond d0 nothing
    assert float(U[4]) > float(U[5]) > 0.0  # and it grows towards the obstacle
    if form == "classic":
        assert np.isclose(float(U[2]), 0.5 * K_R * (1 / D_MIN - 1 / D0) ** 2, rtol=1e-5)


def test_goal_inside_d0_improved_repulsion_vanishes_at_goal():
    d = jnp.array([0.0, 0.3 * D0, 0.7 * D0, D0], jnp.float32)  # obstacle within d0 of the joint at its goal
    at_goal = jnp.zeros_like(d)
    assert np.all(np.asarray(P.repulsive_potential(d, at_goal, K_R, D0, D_MIN, "improved")) == 0.0)
    printed = np.asarray(P.repulsive_potential(d, at_goal, K_R, D0, D_MIN, "improved_printed"))
    assert np.all(printed[:2] == 0.0)  # as printed, only the inner band [0, d0/2] vanishes at the goal;
    assert np.allclose(printed[2:], 0.5 * K_R / D0**2)  # the outer band keeps ½ k_r / d0² (why "improved" reads it continuously)
    assert np.all(np.asarray(P.repulsive_potential(d[:3], at_goal[:3], K_R, D0, D_MIN, "classic")) > 0.0)


def test_potential_with_an_obstacle_on_a_joint_and_at_the_goal_is_finite(ur5):
    """Eq. 12 and its gradient when an obstacle sits exactly on a link (d ≤ 0) and q == q_goal (d_goal = 0)."""
    joint = np.asarray(jp.joint_positions(ur5, jnp.asarray(Q0, jnp.float32)))[3]
    scene = jp.scenes.from_primitives(spheres=(joint[None], [0.05]), ground_z=-0.5)
    q = jnp.asarray(Q0, jnp.float32)
    for form in P.REPULSIVE_FORMS:
        U, g = _value_grad(ur5, scene, q, q, form)
        assert np.isfinite(float(U)) and np.all(np.isfinite(np.asarray(g))), form
        U2, g2 = _value_grad(ur5, scene, q, q + 0.1, form)
        assert np.isfinite(float(U2)) and np.all(np.isfinite(np.asarray(g2))), form


def test_zero_length_path_has_zero_length_and_time(ur5):
    """A path that never moves (coincident start and goal): length 0 and execution time 0, not NaN."""
    path = jnp.tile(jnp.asarray(Q0, jnp.float32), (8, 1))
    for n in (1, 2, 8):
        assert float(jax.jit(path_length)(path, jnp.int32(n))) == 0.0
        for curve in (False, True):
            _, T = _time_scale(ur5, path, jnp.int32(n), curve)
            assert 0.0 <= float(T) <= 1e-9, (n, curve)  # the curve model's guard epsilon leaves ~1e-14 s


# ---------------------------------------------------------------------------------------------
# The planner on the edge cases (slow: compiles the pipeline with the tiny budgets of experiment 21).

CFG = E21.CONFIGS["tiny"]


@pytest.mark.slow
def test_planner_edge_cases(ur5):
    """One batch: start at the limits, coincident start/goal, goal inside d0 of an obstacle, start within the
    margin but not touching, start touching (status); each has its defined outcome and passes the audit."""
    margin = 0.01
    at_lim = Q0.copy()
    at_lim[5] = float(ur5.lower[5])  # wrist exactly at its lower limit
    goal = np.array([0.6, -1.2, 1.4, -1.8, -1.57, 0.3])
    tool_goal = np.asarray(jp.tool_pose(ur5, goal))[:3, 3]
    near = _touching(ur5, Q0, 0.004)  # 4 mm from the start: inside the margin, not touching
    obs = np.asarray(near.sphere_center)[:1]
    # and an obstacle within d0 of the arm at the goal but clear of the margin, beside the tool
    clear = jax.jit(jp.clearance)
    for side in ([0, 0.1, 0], [0, -0.1, 0], [0.1, 0, 0], [-0.1, 0, 0], [0, 0, -0.1]):
        scene = jp.scenes.from_primitives(spheres=(np.concatenate([obs, tool_goal[None] + side]), [0.03, 0.03]), ground_z=-0.5)
        if margin < float(clear(ur5, scene, jnp.asarray(goal, jnp.float32))) < D0:
            break
    assert margin < float(clear(ur5, scene, jnp.asarray(goal, jnp.float32))) < D0
    assert 0 < float(clear(ur5, scene, jnp.asarray(Q0, jnp.float32))) < margin
    touch = _touching(ur5, goal, -1e-3)
    scene_touch = jp.scenes.stack([scene, scene, scene, touch])
    qs = np.stack([at_lim, goal, Q0, goal])
    qg = np.stack([goal, goal, goal, Q0])
    res = jp.plan_batch(ur5, scene_touch, qs, qg, key=jax.random.PRNGKey(0), config=CFG, margin=margin, on_invalid="status")
    st = [Status(int(s)) for s in res.status]
    assert st[3] == Status.START_IN_COLLISION and not res.success[3]
    assert st[0] != Status.OUT_OF_LIMITS  # exactly at the limit is inside
    assert st[1] == Status.SUCCESS  # coincident start and goal
    assert 1 <= int(res.n_waypoints[1]) <= 2 and not bool(res.stats["smoothed"][1])  # no curve through one point
    np.testing.assert_array_equal(np.asarray(res.path[1]), np.broadcast_to(goal.astype(np.float32), res.path[1].shape))
    for k in ("joint_path_length", "ee_path_length", "execution_time"):
        assert float(res.stats[k][1]) == 0.0, k
    assert st[2] not in (Status.START_IN_COLLISION, Status.OUT_OF_LIMITS)  # inside the margin is not an input error
    assert not any(E21.audit(ur5, scene_touch, res, qs, qg, margin)), st
    for k in ("path", "n_waypoints", "status"):
        assert np.all(np.isfinite(np.asarray(getattr(res, k), float)))
