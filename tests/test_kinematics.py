"""Forward kinematics against MuJoCo's mj_kinematics and analytic D-H cases."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxplan as jp
from jaxplan.kinematics import sphere_centers

# float32 FK over a 6-link chain of ~1 m: rounding stays below 1e-6 m; 1e-5 leaves margin.
FK_TOL = 1e-5


def _mujoco_frames(arm, q):
    scene = jp.scenes.from_primitives()
    m = mujoco.MjModel.from_xml_string(jp.scenes.to_mjcf(scene, arm))
    d = mujoco.MjData(m)
    out = []
    for qi in q:
        d.qpos[: arm.n_joints] = qi
        mujoco.mj_kinematics(m, d)
        bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in arm.link_names]
        geoms = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"arm_s{s}") for s in range(arm.n_spheres)]
        tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")
        out.append((d.xpos[bodies].copy(), d.geom_xpos[geoms].copy(), d.site_xpos[tool].copy(), d.site_xmat[tool].reshape(3, 3).copy()))
    return out


@pytest.mark.parametrize("arm_name", ["ur5", "paper_arm", "ur5_spherized_urdf"])
def test_fk_matches_mujoco(arm_name, rng):
    if arm_name == "ur5_spherized_urdf":
        from conftest import mbm_path

        arm = jp.arms.from_urdf(mbm_path("ur5_spherized.urdf"), mbm_path("ur5.srdf"))
    else:
        arm = getattr(jp.arms, arm_name)()
    q = rng.uniform(np.asarray(arm.lower), np.asarray(arm.upper), size=(40, arm.n_joints))
    T = np.asarray(jp.fk(arm, jnp.asarray(q, jnp.float32)))
    C = np.asarray(sphere_centers(arm, jnp.asarray(q, jnp.float32)))
    P = np.asarray(jp.joint_positions(arm, jnp.asarray(q, jnp.float32)))
    for i, (xpos, gpos, tpos, tmat) in enumerate(_mujoco_frames(arm, q)):
        np.testing.assert_allclose(T[i, :-1, :3, 3], xpos, atol=FK_TOL)
        np.testing.assert_allclose(P[i], xpos[1:], atol=FK_TOL)
        np.testing.assert_allclose(C[i], gpos, atol=FK_TOL)
        np.testing.assert_allclose(T[i, -1, :3, 3], tpos, atol=FK_TOL)
        np.testing.assert_allclose(T[i, -1, :3, :3], tmat, atol=FK_TOL)


def test_dh_standard_and_modified_agree_on_planar_2r():
    l1, l2 = 0.4, 0.3
    std = jp.from_dh(np.array([[l1, 0, 0, 0], [l2, 0, 0, 0]]), "standard")
    mod = jp.from_dh(np.array([[0, 0, 0, 0], [l1, 0, 0, 0], [l2, 0, 0, 0]]), "modified")
    for q1, q2 in [(0.3, -0.7), (1.2, 0.4), (-2.0, 2.5)]:
        want = [l1 * np.cos(q1) + l2 * np.cos(q1 + q2), l1 * np.sin(q1) + l2 * np.sin(q1 + q2), 0.0]
        np.testing.assert_allclose(jp.tool_pose(std, jnp.array([q1, q2]))[:3, 3], want, atol=FK_TOL)
        # In the modified form the tool sits at frame 3, which joint 3 only rotates about.
        np.testing.assert_allclose(jp.tool_pose(mod, jnp.array([q1, q2, 0.9]))[:3, 3], want, atol=FK_TOL)


def test_ur5_zero_pose_matches_datasheet():
    arm = jp.arms.ur5(tool_offset=0.0)
    d1, a2, a3, d4, d5, d6 = 0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823
    np.testing.assert_allclose(jp.tool_pose(arm, jnp.zeros(6))[:3, 3], [a2 + a3, -(d4 + d6), d1 - d5], atol=FK_TOL)


def test_batch_shapes_equal_loop(ur5, rng):
    q = jnp.asarray(rng.uniform(-3, 3, size=(2, 3, 6)), jnp.float32)
    T = jp.fk(ur5, q)
    assert T.shape == (2, 3, 8, 4, 4)
    assert jp.joint_positions(ur5, q).shape == (2, 3, 6, 3)
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(T[i, j], jp.fk(ur5, q[i, j]), atol=1e-6)


def test_fk_gradient_matches_finite_differences(ur5, rng):
    with jax.enable_x64(True):
        q0 = jnp.asarray(rng.uniform(-2, 2, 6), jnp.float64)
        f = lambda q: jp.tool_pose(ur5, q)[:3, 3]  # noqa: E731
        J = jax.jacobian(f)(q0)
        eps = 1e-6
        J_fd = np.stack([(f(q0.at[k].add(eps)) - f(q0.at[k].add(-eps))) / (2 * eps) for k in range(6)], -1)
        np.testing.assert_allclose(J, J_fd, atol=1e-7)


def test_bad_dh_input_raises():
    with pytest.raises(jp.ConfigError, match="convention"):
        jp.from_dh(jp.arms.UR5_DH, "craig")
    with pytest.raises(jp.InputError, match="D-H table"):
        jp.from_dh(np.zeros((6, 3)), "standard")
    bad = jp.arms.UR5_DH.copy()
    bad[2, 0] = np.nan
    with pytest.raises(jp.InputError, match="finite"):
        jp.from_dh(bad)
    with pytest.raises(jp.RobotModelError, match="lower limit"):
        jp.from_dh(jp.arms.UR5_DH, lower=1.0, upper=-1.0)


@pytest.mark.parametrize("make", [jp.arms.ur5, jp.arms.paper_arm])
@pytest.mark.parametrize("offset, needle", [
    (float("nan"), r"tool_offset \(m\) must be finite, got nan"),  # was an arm with an all-NaN tool transform
    (float("inf"), r"tool_offset \(m\) must be finite, got inf"),
    (-1.0, r"tool_offset \(m\) must be >= 0, got -1.0"),  # a gripper length: negative put the tool inside the flange
    ("long", r"tool_offset \(m\) must be numeric"),
    ([0.1, 0.2], r"tool_offset \(m\) must be a single number, got shape \(2,\)"),
])
def test_bad_tool_offset_raises(make, offset, needle):
    with pytest.raises(jp.InputError, match=needle):
        make(tool_offset=offset)


def test_valid_tool_offsets_still_build():
    """An int offset is the same arm as the float one (the check converts, valid input unchanged)."""
    a, b = jp.arms.ur5(tool_offset=0), jp.arms.ur5(tool_offset=0.0)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_point_gradients_match_finite_differences(ur5, rng):
    """``w · p`` for points fixed to links (the UR5's sphere centres, base to tool) has the gradient
    :func:`point_gradients` gives from the joint axes, batched over leading axes."""
    with jax.enable_x64(True):
        q = jnp.asarray(rng.uniform(-2, 2, (2, 6)), jnp.float64)
        w = jnp.asarray(rng.normal(size=(2, ur5.n_spheres, 3)), jnp.float64)
        f = lambda x: jnp.sum(w * jp.kinematics.sphere_centers(ur5, x), -1)  # [2, S]
        g = jp.kinematics.point_gradients(ur5, jp.fk(ur5, q), jp.kinematics.sphere_centers(ur5, q), ur5.sphere_link, w)
        eps = 1e-6
        fd = np.stack([(f(q.at[..., k].add(eps)) - f(q.at[..., k].add(-eps))) / (2 * eps) for k in range(6)], -1)
        np.testing.assert_allclose(g, fd, atol=1e-7)
        assert np.all(g[:, np.asarray(ur5.sphere_link) == 0] == 0) and np.abs(fd).max() > 0.1
