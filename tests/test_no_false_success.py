"""No false success: every path ``plan_batch`` calls successful is within limits, joins start to goal and is
collision-free under native MuJoCo at a resolution where no sphere centre moves more than the margin.

The check resolution comes from the arm's geometry: between two configurations at most δ apart
(∞-norm) a sphere centre moves at most ``motion_bound(arm, δ) = δ Σ_j R_sj``
(:func:`jaxplan.smoothing.motion_bound`), so checking at ``δ = margin / max_s Σ_j R_sj`` keeps every
centre within ``margin`` of a checked position. The bound itself is tested against sampled FK
motions of several arms. The audit (experiments/21_false_success.py :func:`audit`) is shown to catch
planted false successes, then run on the planner's results over hypothesis-drawn random scenes, arm
placements and problems (slow: planning compiles for about a minute on a 2-core CPU).
"""

from __future__ import annotations

import importlib.util
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxplan as jp
from jaxplan.kinematics import rot_z, sphere_centers
from jaxplan.smoothing import motion_bound
from jaxplan.types import PlanResult, Status
from jaxplan.validate import densify, validation_resolution

_spec = importlib.util.spec_from_file_location("e21", os.path.join(os.path.dirname(__file__), "..", "experiments", "21_false_success.py"))
E21 = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(E21)

MARGIN = 0.01  # m, the planner's default clearance margin


def _random_dh_arm(rng: np.random.Generator) -> jp.Arm:
    table = np.stack([rng.uniform(-0.4, 0.4, 6), rng.choice([0, np.pi / 2, -np.pi / 2], 6), rng.uniform(0, 0.3, 6), rng.uniform(-1, 1, 6)], 1)
    return jp.from_dh(table, convention=str(rng.choice(["standard", "modified"])), tool_offset=float(rng.uniform(0, 0.15)))


def _arms():
    rng = np.random.default_rng(7)
    arms = {"ur5": jp.arms.ur5(), "paper_arm": jp.arms.paper_arm()}
    arms["dh"] = _random_dh_arm(rng)
    return arms


@pytest.mark.parametrize("name", list(_arms()))
def test_motion_bound_bounds_sampled_fk_motion(name):
    """Along random joint-space steps of ∞-norm δ, no sphere centre moves farther than motion_bound(arm, δ)."""
    arm = _arms()[name]
    rng = np.random.default_rng(0)
    delta, N, T = 0.05, 256, 9
    lo, hi = np.asarray(arm.lower), np.asarray(arm.upper)
    q0 = rng.uniform(lo, hi, (N, arm.n_joints))
    u = rng.uniform(-1, 1, (N, arm.n_joints))
    u /= np.max(np.abs(u), -1, keepdims=True)  # ∞-norm 1: a step of exactly δ
    u[: N // 4] = np.sign(u[: N // 4])  # corners of the δ-cube: every joint at once, the worst case
    t = np.linspace(0, 1, T)
    q = q0[:, None] + delta * t[None, :, None] * u[:, None]  # [N, T, n]
    c = np.asarray(jax.jit(lambda x: sphere_centers(arm, x))(jnp.asarray(q, jnp.float32)), np.float64)  # [N, T, S, 3]
    moved = np.max(np.linalg.norm(c - c[:, :1], axis=-1), axis=(0, 1))  # [S] farthest any centre got from its start
    bound = np.asarray(motion_bound(arm, delta), np.float64)
    tol = 2e-6  # float32 FK of metre-scale positions
    assert np.all(moved <= bound + tol), (moved - bound).max()
    moving = bound > 0
    assert np.all(moved[~moving] <= tol)  # base spheres do not move
    # not vacuous: the bound is within a small factor of what the samples reach for the farthest sphere
    assert moved[moving].max() >= 0.3 * bound[moving].max()


def test_check_resolution_keeps_every_centre_within_the_margin():
    """Consecutive validator samples at the margin-derived δ move no sphere centre more than the margin."""
    arm = jp.arms.ur5()
    delta = E21.check_resolution(arm, MARGIN)
    assert np.isclose(validation_resolution(arm, delta), MARGIN)
    assert 1e-4 < delta < 0.02  # UR5, 1 cm: ~0.0027 rad, far finer than the planner's own 0.02 rad
    rng = np.random.default_rng(1)
    path = rng.uniform(-2, 2, (3, 5, 6)).astype(np.float32)
    q, mask = densify(path, np.array([5, 4, 2]), delta)
    q, mask = np.asarray(q, np.float64), np.asarray(mask)
    c = np.asarray(sphere_centers(arm, jnp.asarray(q, jnp.float32)), np.float64)  # [B, M, S, 3]
    step = np.linalg.norm(np.diff(c, axis=1), axis=-1)  # [B, M-1, S]
    pair = mask[:, 1:] & mask[:, :-1]
    assert step[pair].max() <= MARGIN + 1e-5


def _fake_result(path: np.ndarray, q_start, q_goal) -> PlanResult:
    B, W, _ = path.shape
    return PlanResult(path=path.astype(np.float32), n_waypoints=np.full(B, W, np.int32), success=np.ones(B, bool),
                      status=np.full(B, int(Status.SUCCESS), np.int32),
                      stats={"joint_path_length": np.ones(B), "q_start": q_start, "q_goal": q_goal})


def test_audit_catches_planted_false_successes():
    """The oracle can fail: a path through an obstacle, off the endpoints, out of limits or NaN is flagged."""
    arm = jp.arms.ur5()
    qa = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    qb = np.array([1.2, -1.2, 1.4, -1.8, -1.57, 0.0])
    mid = np.asarray(jp.tool_pose(arm, 0.5 * (qa + qb)))[:3, 3]
    scene = jp.scenes.from_primitives(spheres=(mid[None], [0.03]))  # on the tool's way, clear of both ends
    assert np.all(np.asarray(E21.clearance(arm, scene, jnp.asarray(np.stack([qa, qb]), jnp.float32))) > MARGIN)
    straight = np.linspace(qa, qb, 4)
    far = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 3.0])  # goal-side path clear of the sphere for the out-of-limit case
    out = np.linspace(qa, far, 4)
    out[2, 5] = 6.5  # a waypoint past the wrist limit (2π)
    nan = np.linspace(qa, far, 4)
    nan[1, 0] = np.nan
    paths = np.stack([straight, straight, out, nan, np.linspace(qa, far, 4)])
    qs = np.stack([qa, qa + 0.01, qa, qa, qa])
    qg = np.stack([qb, qb, far, far, far])
    why = E21.audit(arm, scene, _fake_result(paths, qs, qg), qs, qg, MARGIN)
    assert why[0].startswith("MuJoCo contact") and "sphere_0" in why[0]
    assert why[1].startswith("starts")
    assert why[2] == "outside the joint limits"
    assert why[3] == "NaN/inf in path"
    assert why[4] == ""  # a clean path passes


# ---------------------------------------------------------------------------------------------
# The property: over random scenes, arm placements and problems, no reported success is false.

CFG = E21.CONFIGS["tiny"]  # small budgets, one compiled shape for every example (B = 4, fixed scene capacity)
B = 4


@st.composite
def _problems(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    yaw = draw(st.floats(-np.pi, np.pi))
    rng = np.random.default_rng(seed)
    arm = jp.arms.ur5(T_world_base=rot_z(yaw))  # same shapes, another placement: no recompile
    scene = E21.random_scene(rng)
    qs = E21.random_free(arm, scene, B, rng)
    qg = E21.random_free(arm, scene, B, rng)
    n_same = draw(st.integers(0, 1))
    qg[:n_same] = qs[:n_same]  # sometimes a coincident start and goal
    return seed, arm, scene, qs, qg


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(_problems())
def test_no_false_success_random_problems(problem):
    seed, arm, scene, qs, qg = problem
    res = jp.plan_batch(arm, scene, qs, qg, key=jax.random.PRNGKey(seed % 1000), config=CFG, margin=MARGIN)
    why = E21.audit(arm, scene, res, qs, qg, MARGIN)
    assert not any(why), [(Status(int(s)).name, w) for s, w in zip(res.status, why) if w]
    for k in ("path", "n_waypoints", "status", "success"):
        assert np.all(np.isfinite(np.asarray(getattr(res, k), float))), k
    ok = np.asarray(res.success)
    for k, v in res.stats.items():
        v = np.asarray(v, float)
        assert np.all(np.isfinite(v[ok])), k  # a success has every statistic defined
        if k not in E21.UNDEFINED_IF_FAILED:
            assert np.all(np.isfinite(v)), k  # counts, times, stages: always defined
    assert np.all(ok == (np.asarray(res.status) == Status.SUCCESS))


@pytest.mark.slow
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(_problems(), st.integers(0, B - 1))
def test_invalid_problems_are_marked_never_successful(problem, bad):
    """on_invalid='status': a start in collision or out of limits is a status, never a success, and the rest still plan."""
    seed, arm, scene, qs, qg = problem
    qs = qs.copy()
    qs[bad, 2] = 4.0  # elbow past its limit (±π)
    res = jp.plan_batch(arm, scene, qs, qg, key=jax.random.PRNGKey(seed % 1000), config=CFG, margin=MARGIN, on_invalid="status")
    assert int(res.status[bad]) == Status.OUT_OF_LIMITS and not bool(res.success[bad])
    assert not any(E21.audit(arm, scene, res, qs, qg, MARGIN))
