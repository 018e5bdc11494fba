"""The APF step's broad phase (`APFConfig.broad_phase`), eq. 10's temporary target and its local IK
(`apf.temporary_target_point`, `apf.reach_point`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import apf


@jax.jit
def _dls_reference(arm, q, target, iters=40, damping=0.05):
    """Damped least squares on the autodiff Jacobian of the tool point (independent of reach_point's
    chain rule through the joint axes), with reach_point's step cap and clipping."""
    tool = lambda x: jp.fk(arm, x)[-1, :3, 3]

    def step(_, q):
        J = jax.jacobian(tool)(q)
        e = target - tool(q)
        dq = J.T @ jnp.linalg.solve(J @ J.T + damping**2 * jnp.eye(3, dtype=q.dtype), e)
        dq = dq / jnp.maximum(1.0, jnp.max(jnp.abs(dq)) / 0.2)
        return jnp.clip(q + dq, arm.lower, arm.upper)

    return jax.lax.fori_loop(0, iters, step, q)


@pytest.mark.parametrize("which", ["ur5", "paper_arm"])
def test_reach_point_is_damped_least_squares_and_reaches_nearby_targets(which, rng):
    arm = getattr(jp.arms, which)()
    with jax.enable_x64(True):
        arm64 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, arm)
        mid, half = (arm64.lower + arm64.upper) / 2, (arm64.upper - arm64.lower) / 2
        for _ in range(4):
            q = jnp.asarray(mid + rng.uniform(-0.6, 0.6, arm.n_joints) * np.minimum(half, 2.0))
            target = jp.fk(arm64, q + jnp.asarray(rng.uniform(-0.25, 0.25, arm.n_joints)))[-1, :3, 3]
            got = jax.jit(apf.reach_point)(arm64, q, target)
            np.testing.assert_allclose(got, _dls_reference(arm64, q, target), atol=1e-9)
            assert float(jnp.linalg.norm(jp.fk(arm64, got)[-1, :3, 3] - target)) < 1e-3  # a reachable target is reached
            assert bool(jnp.all((got >= arm64.lower) & (got <= arm64.upper)))


def test_temporary_target_lies_on_eq_10s_ray_and_is_free(ur5):
    """One sphere near the last links: C_temp is on the ray C_{i-1} → D, D on the sphere's envelope
    (radius + d0) along the normal of the plane C_{i-1} C_i C_goal, at m · |C_i − C_{i-1}|."""
    q = jnp.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    q_goal = jnp.array([1.0, -1.0, 1.2, -1.6, -1.57, 0.3])
    T = np.asarray(jp.fk(ur5, q))
    C_prev, C, C_goal = T[-2, :3, 3], T[-1, :3, 3], np.asarray(jp.fk(ur5, q_goal))[-1, :3, 3]
    O, r = C + np.array([0.0, 0.0, 0.25]), 0.08
    scene = jp.scenes.from_primitives(spheres=([O], [r]), ground_z=-0.5)
    params = jp.APFParams()
    normal = np.cross(C - C_prev, C_goal - C_prev)
    normal /= np.linalg.norm(normal)
    here = 1.0 if np.dot(C - O, normal) >= 0 else -1.0
    for side, scale in [(1.0, 1.0), (-1.0, 1.0), (1.0, 0.5)]:
        D = O + side * here * (r + float(params.d0)) * normal
        ray = (D - C_prev) / np.linalg.norm(D - C_prev)
        want = C_prev + scale * float(params.m) * np.linalg.norm(C - C_prev) * ray
        got = np.asarray(jax.jit(apf.temporary_target_point)(ur5, scene, q, q_goal, params, side, scale))
        np.testing.assert_allclose(got, want, atol=1e-5)
    q_temp, C_temp, ok = jax.jit(apf.temporary_target)(ur5, scene, q, q_goal, params)
    assert bool(ok)
    assert bool(jp.geometry.is_free(ur5, scene, q_temp[None])[0])
    assert float(jnp.linalg.norm(jp.fk(ur5, q_temp)[-1, :3, 3] - C_temp)) < 0.02  # the IK lands on the target it chose


def test_broad_phase_all_takes_the_steps_of_near(ur5):
    """Checking every obstacle slot (``broad_phase="all"``, the CPU's choice) takes the same APF steps as
    keeping each sphere's nearest (``"near"``): on table-top problems with spheres, boxes and capsules,
    the same statuses, step counts and paths, and the same per-step potential."""
    scene, probs = jp.scenes.tabletop(3, 12, arm=ur5, n_problems=4, kinds=("sphere", "box", "capsule"))
    params = jp.APFParams()
    runs = {}
    for phase in ("near", "all"):
        cfg = apf.APFConfig(max_steps=60, near_k=4, broad_phase=phase)  # 4 of 13 slots: the selection prunes
        assert apf.keeps_near(scene, cfg) == (phase == "near")
        run = jax.jit(jax.vmap(lambda a, b, cfg=cfg: apf.apf(ur5, scene, a, b, params, 0.01, config=cfg)))
        runs[phase] = run(jnp.asarray(probs.q_start), jnp.asarray(probs.q_goal))
    near, every = runs["near"], runs["all"]
    assert int(np.sum(near.steps)) > 40, near.steps  # the runs took steps among the obstacles
    np.testing.assert_array_equal(near.status, every.status)
    np.testing.assert_array_equal(near.steps, every.steps)
    np.testing.assert_array_equal(near.n_waypoints, every.n_waypoints)
    np.testing.assert_allclose(near.path, every.path, atol=1e-6)
    np.testing.assert_allclose(near.potential, every.potential, rtol=1e-5)


def test_broad_phase_auto_keeps_near_only_on_an_accelerator_with_many_slots(ur5, monkeypatch):
    scene, _ = jp.scenes.tabletop(3, 20, arm=ur5)  # 20 spheres and the table: 21 slots
    auto16, auto8 = apf.APFConfig(), apf.APFConfig(near_k=8)
    assert not apf.keeps_near(scene, auto16) and not apf.keeps_near(scene, auto8)  # the CPU checks every slot
    assert apf.keeps_near(scene, apf.APFConfig(broad_phase="near"))
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert not apf.keeps_near(scene, auto16)  # 21 <= 1.5 * 16
    assert apf.keeps_near(scene, auto8)  # 21 > 1.5 * 8
    assert not apf.keeps_near(scene, apf.APFConfig(near_k=8, broad_phase="all"))
    with pytest.raises(jp.ConfigError, match="broad_phase must be one of .*got 'grid'"):
        apf.APFConfig(broad_phase="grid")
