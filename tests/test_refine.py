"""Trajectory refinement (jaxplan.refine): keeps every success (MuJoCo-checked), never lengthens, keeps ends and limits."""

import sys

import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan.smoothing import path_length

W = 48
QS = np.array([[-0.9, -1.2, 1.4, -1.0, -1.5, 0.0], [-0.3, -1.6, 1.2, -1.2, -1.5, 0.3], [0.2, -1.0, 1.0, -1.0, -1.5, 0.0],
               [-0.9, -1.2, 1.4, -1.0, -1.5, 0.0]])
QG = np.array([[0.9, -1.2, 1.4, -1.0, -1.5, 0.0], [0.3, -1.6, 1.2, -1.2, -1.5, 0.3], [0.4, -1.0, 1.0, -1.0, -1.5, 0.0],
               [0.9, -1.2, 1.4, -1.0, -1.5, 0.0]])


def _scene(arm):
    """A ball where the tool passes when only the base joint turns from QS[0] to QG[0]: that straight path collides."""
    mid = np.asarray(jp.tool_pose(arm, jnp.asarray((QS[0] + QG[0]) / 2, jnp.float32)))[:3, 3]
    return jp.scenes.from_primitives(spheres=([mid], [0.08]), ground_z=-0.3)


def _pad(p):
    return np.concatenate([p, np.repeat(p[-1:], W - len(p), 0)]).astype(np.float32)


def _problems(arm):
    """Four problems as a PlanResult: a wavy detour (refinable), an already straight path, a failure, a 5-waypoint detour."""
    t = np.linspace(0, 1, 40)[:, None]
    bump = np.array([0.0, -0.7, -0.35, 0.0, 0.0, 0.0])
    detour = QS[0] + t * (QG[0] - QS[0]) + np.sin(np.pi * t) * bump + 0.03 * np.sin(7 * np.pi * t) * np.array([1, 1, 1, 0, 0, 0])
    straight = QS[1] + np.linspace(0, 1, 12)[:, None] * (QG[1] - QS[1])
    junk = np.full((W, 6), np.nan)
    coarse = detour[[0, 10, 20, 30, 39]]
    path = np.stack([_pad(detour), _pad(straight), junk.astype(np.float32), _pad(coarse)])
    nw = np.array([40, 12, 1, 5], np.int32)
    success = np.array([True, True, False, True])
    stats = {"q_start": QS, "q_goal": QG, "joint_path_length": np.array([float(path_length(jnp.asarray(p), c)) if s else np.nan
                                                                         for p, c, s in zip(path, nw, success)])}
    status = np.where(success, jp.Status.SUCCESS, jp.Status.RRT_FAILED).astype(np.int32)
    return jp.PlanResult(path=path, n_waypoints=nw, success=success, status=status, stats=stats)


@pytest.fixture(scope="module")
def case(ur5):
    scene = _scene(ur5)
    res = _problems(ur5)
    assert np.all(jp.validate(ur5, scene, res.path[res.success], res.n_waypoints[res.success], q_start=QS[res.success],
                              q_goal=QG[res.success], backend="native")), "the input successes must be valid"
    straight0 = QS[0] + np.linspace(0, 1, 20)[:, None] * (QG[0] - QS[0])
    assert float(np.min(np.asarray(jp.clearance(ur5, scene, jnp.asarray(straight0, jnp.float32))))) < 0, "the shortcut must collide"
    out = jp.refine(ur5, scene, res, config=jp.RefineConfig(n_iters=120))
    return scene, res, out


def test_refine_keeps_every_success_valid_in_mujoco(ur5, case):
    scene, res, out = case
    np.testing.assert_array_equal(out.success, res.success)
    np.testing.assert_array_equal(out.status, res.status)
    s = res.success
    # Independent oracle: native MuJoCo on the returned paths, at the validator's 0.01 rad resolution.
    assert np.all(jp.validate(ur5, scene, out.path[s], out.n_waypoints[s], q_start=QS[s], q_goal=QG[s], backend="native"))


def test_refine_never_lengthens_keeps_ends_and_limits(ur5, case):
    _, res, out = case
    for i in np.where(res.success)[0]:
        p, c = out.path[i], int(out.n_waypoints[i])
        assert np.all(np.isfinite(p))
        assert float(path_length(jnp.asarray(p), c)) <= float(path_length(jnp.asarray(res.path[i]), int(res.n_waypoints[i]))) + 1e-6
        np.testing.assert_array_equal(p[0], res.path[i, 0])
        np.testing.assert_array_equal(p[c - 1], res.path[i, int(res.n_waypoints[i]) - 1])
        np.testing.assert_array_equal(p[c:], np.broadcast_to(p[c - 1], p[c:].shape))  # padding repeats the goal
        assert np.all((p >= np.asarray(ur5.lower)) & (p <= np.asarray(ur5.upper)))
        assert out.stats["joint_path_length"][i] == pytest.approx(float(path_length(jnp.asarray(p), c)), rel=1e-5)


def test_refine_shortens_the_detours_and_leaves_the_rest(ur5, case):
    _, res, out = case
    ref = out.stats["refined"]
    assert ref[0] and ref[3], "both detours must be refined"
    for i in (0, 3):
        assert out.stats["joint_path_length"][i] < 0.9 * res.stats["joint_path_length"][i]
        assert out.stats["objective_after"][i] < out.stats["objective_before"][i]
    assert not ref[2] and np.isnan(out.stats["objective_before"][2])
    np.testing.assert_array_equal(out.path[2], res.path[2])  # failures are not touched (NaN and all)
    if not ref[1]:  # an already straight path may stay as it is
        np.testing.assert_array_equal(out.path[1], res.path[1])
    assert not np.any(out.stats["refine_rejected_by_mujoco"])


def test_mujoco_rejection_keeps_the_original(ur5, case, monkeypatch):
    scene, res, _ = case
    V = sys.modules["jaxplan.validate"]  # the module (jp.validate is its function)
    monkeypatch.setattr(V, "validate", lambda arm, scene, path, *a, **k: np.zeros(len(path), bool))
    out = jp.refine(ur5, scene, res, config=jp.RefineConfig(n_iters=120))  # same shapes: no new compile
    np.testing.assert_array_equal(out.path, res.path)
    np.testing.assert_array_equal(out.n_waypoints, res.n_waypoints)
    assert not np.any(out.stats["refined"]) and out.stats["refine_rejected_by_mujoco"][0]


def test_bad_input_raises(ur5):
    scene = _scene(ur5)
    with pytest.raises(jp.InputError, match="PlanResult"):
        jp.refine(ur5, scene, np.zeros((1, 4, 6)))
    res = _problems(ur5)
    with pytest.raises(jp.InputError, match="q_start"):
        jp.refine(ur5, scene, res._replace(stats={}))
    with pytest.raises(jp.ConfigError, match="alphas"):
        jp.RefineConfig(alphas=(1.5,))
    with pytest.raises(jp.ConfigError, match="validate"):
        jp.RefineConfig(validate="maybe")
