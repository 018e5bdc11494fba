"""URDF/SRDF import (jaxplan.urdf) against an independent numpy FK of the URDF, the UR5 D-H preset,
the SRDF's rules, and bad inputs."""

import functools
import re
import xml.etree.ElementTree as ET

import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan.errors import RobotModelError
from jaxplan.geometry import self_distances
from jaxplan.kinematics import rot_z, sphere_centers, tool_pose
from jaxplan.urdf import from_urdf, group_state, parse_srdf
from conftest import mbm_path

# float32 FK: ~10 chained 4x4 products of entries ≤ ~1 m carry a rounding error of a few ulp
# (eps32 ≈ 6e-8) per product, i.e. ~1e-6 m; 1e-5 m leaves a 10x margin and still catches any
# frame or offset error (those are millimetres or more).
TOL_M = 1e-5


@pytest.fixture(scope="module")
def ur5_files():
    return mbm_path("ur5_spherized.urdf"), mbm_path("ur5.srdf")


@pytest.fixture(scope="module")
def ur5_urdf(ur5_files):
    return from_urdf(*ur5_files)


# ---------------------------------------------------------------------------------------------
# The oracle: a plain recursive FK over every URDF joint, written independently of jaxplan.urdf.


def _R_axis(axis, a):
    x, y, z = np.asarray(axis, float) / np.linalg.norm(axis)
    c, s, C = np.cos(a), np.sin(a), 1 - np.cos(a)
    return np.array(
        [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
         [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
         [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]
    )


def _origin(el):
    T = np.eye(4)
    if el is None:
        return T
    xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
    r, p, y = [float(v) for v in el.get("rpy", "0 0 0").split()]
    T[:3, :3] = _R_axis([0, 0, 1], y) @ _R_axis([0, 1, 0], p) @ _R_axis([1, 0, 0], r)  # URDF fixed-axis XYZ
    T[:3, 3] = xyz
    return T


@functools.lru_cache(maxsize=8)
def _parse(path):
    return ET.parse(path).getroot()


def oracle_fk(path, qmap):
    """{link: T_world_link [4, 4]} and [(link, centre [3] world, radius)] for joint values by name."""
    root = _parse(str(path))
    joints = root.findall("joint")
    children = {j.find("child").get("link") for j in joints}
    (base,) = [lk.get("name") for lk in root.findall("link") if lk.get("name") not in children]
    T = {base: np.eye(4)}
    todo = [base]
    while todo:
        parent = todo.pop()
        for j in joints:
            if j.find("parent").get("link") != parent:
                continue
            M = T[parent] @ _origin(j.find("origin"))
            if j.get("type") in ("revolute", "continuous"):
                ax = j.find("axis")
                R = np.eye(4)
                R[:3, :3] = _R_axis([float(v) for v in (ax.get("xyz") if ax is not None else "1 0 0").split()], qmap[j.get("name")])
                M = M @ R
            child = j.find("child").get("link")
            T[child] = M
            todo.append(child)
    spheres = []
    for lk in root.findall("link"):
        for col in lk.findall("collision"):
            sph = col.find("geometry/sphere")
            c = T[lk.get("name")] @ np.append(_origin(col.find("origin"))[:3, 3], 1.0)
            spheres.append((lk.get("name"), c[:3], float(sph.get("radius"))))
    return T, spheres


# ---------------------------------------------------------------------------------------------
# Kinematics.


def test_ur5_structure(ur5_urdf):
    arm = ur5_urdf
    assert arm.name == "ur5_robotiq85"
    assert arm.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
    assert arm.link_names == ("base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
    # offset_joint: base raised 0.9144 m and yawed 1.57 rad.
    np.testing.assert_allclose(np.asarray(arm.T_world_base[:3, 3]), [0, 0, 0.9144], atol=1e-6)
    np.testing.assert_allclose(np.asarray(arm.T_world_base[:3, :3]), rot_z(1.57)[:3, :3], atol=1e-6)
    # 40 spheres; the F/T sensor and gripper (1 + 16) merged into wrist_3_link with its own 1.
    np.testing.assert_array_equal(np.bincount(np.asarray(arm.sphere_link)), [1, 1, 5, 9, 3, 3, 18])
    np.testing.assert_allclose(np.asarray(arm.lower), -3.14159265, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(arm.velocity_limit), 0.5)


def test_fk_matches_independent_urdf_oracle(ur5_files, ur5_urdf, rng):
    arm = ur5_urdf
    q = rng.uniform(-np.pi, np.pi, (16, 6))
    c = np.asarray(sphere_centers(arm, jnp.asarray(q, jnp.float32)))
    T_tool = np.asarray(tool_pose(arm, jnp.asarray(q, jnp.float32)))
    for b in range(len(q)):
        T, spheres = oracle_fk(ur5_files[0], dict(zip(arm.joint_names, q[b])))
        assert len(spheres) == arm.n_spheres
        np.testing.assert_allclose(c[b], np.stack([s[1] for s in spheres]), atol=TOL_M)
        np.testing.assert_allclose(np.asarray(arm.sphere_radius), [s[2] for s in spheres], rtol=1e-6)
        np.testing.assert_allclose(T_tool[b], T["ee_link"], atol=TOL_M)  # SRDF manipulator tip
    # Joint frames too: link i of the arm is the URDF child link of joint i.
    frames = np.asarray(jp.fk(arm, jnp.asarray(q[:1], jnp.float32)))[0]
    T, _ = oracle_fk(ur5_files[0], dict(zip(arm.joint_names, q[0])))
    for i, name in enumerate(arm.link_names):
        np.testing.assert_allclose(frames[i], T[name], atol=TOL_M)


def test_tip_link_choice(ur5_files, rng):
    q = rng.uniform(-np.pi, np.pi, (4, 6))
    a_tool0 = from_urdf(ur5_files[0], ur5_files[1], tip_link="tool0")
    for b in range(len(q)):
        T, _ = oracle_fk(ur5_files[0], dict(zip(a_tool0.joint_names, q[b])))
        np.testing.assert_allclose(np.asarray(tool_pose(a_tool0, jnp.asarray(q[b], jnp.float32))), T["tool0"], atol=TOL_M)
    # Without an SRDF the end of the actuated chain has many fixed leaves (gripper): tool = link 6.
    a_plain = from_urdf(ur5_files[0])
    np.testing.assert_array_equal(np.asarray(a_plain.T_link_tool), np.eye(4))


def test_flange_matches_ur5_dh_preset(ur5_urdf, rng):
    """The URDF and the published standard D-H table give the same flange for the same q.

    The one convention difference: ur_description's ``base_link`` is the D-H base frame turned by π
    about z. Joint *origins* differ (the URDF puts them on the physical offsets the D-H table folds
    away), so only the flange is compared: its position exactly, its orientation up to one constant
    rotation (ROS ``ee_link`` has x along the approach axis, the D-H flange z).
    """
    arm = ur5_urdf
    dh = jp.arms.ur5(tool_offset=0.0, T_world_base=np.asarray(arm.T_world_base, float) @ rot_z(np.pi))
    q = jnp.asarray(rng.uniform(-np.pi, np.pi, (32, 6)), jnp.float32)
    Tu, Td = np.asarray(tool_pose(arm, q)), np.asarray(tool_pose(dh, q))
    np.testing.assert_allclose(Tu[:, :3, 3], Td[:, :3, 3], atol=TOL_M)
    M = np.einsum("bji,bjk->bik", Tu[:, :3, :3], Td[:, :3, :3])  # R_ee_link^T R_flange
    np.testing.assert_allclose(M, np.broadcast_to([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], M.shape), atol=1e-5)


def test_arms_wrapper_and_string_input(ur5_files, ur5_urdf):
    text = open(ur5_files[0]).read()
    a = jp.arms.from_urdf(text, open(ur5_files[1]).read())
    np.testing.assert_array_equal(np.asarray(a.self_pair), np.asarray(ur5_urdf.self_pair))
    np.testing.assert_array_equal(np.asarray(a.sphere_center), np.asarray(ur5_urdf.sphere_center))


# ---------------------------------------------------------------------------------------------
# SRDF.


def _sphere_links(path):
    return [lk.get("name") for lk in ET.parse(path).getroot().findall("link") for _ in lk.findall("collision")]


def test_srdf_pairs_follow_the_rule(ur5_files, ur5_urdf):
    arm = ur5_urdf
    names = _sphere_links(ur5_files[0])
    disabled = {
        frozenset((e.get("link1"), e.get("link2"))) for e in ET.parse(ur5_files[1]).getroot().findall("disable_collisions")
    }
    link = np.asarray(arm.sphere_link)
    expect = {
        (a, b)
        for a in range(len(names))
        for b in range(a + 1, len(names))
        if abs(int(link[a]) - int(link[b])) > 1 and frozenset((names[a], names[b])) not in disabled
    }
    got = {tuple(int(v) for v in p) for p in np.asarray(arm.self_pair)}
    assert got == expect
    by_links = {frozenset((names[a], names[b])) for a, b in got}
    # A pair the SRDF disables ("Never"), between non-adjacent merged links 4 and 6, is not checked...
    assert frozenset(("wrist_1_link", "wrist_3_link")) in disabled
    assert frozenset(("wrist_1_link", "wrist_3_link")) not in by_links
    assert frozenset(("wrist_1_link", "robotiq_85_base_link")) not in by_links
    # ... while another original link merged into the same link 6 (the F/T sensor) still is.
    assert frozenset(("wrist_1_link", "fts_robotside")) in by_links
    assert frozenset(("base_link", "upper_arm_link")) in by_links


def test_home_state_is_self_collision_free(ur5_files, ur5_urdf):
    q_home = group_state(ur5_urdf, ur5_files[1], "home")
    np.testing.assert_allclose(q_home, [0, -1.57, 0, -1.57, 0, 0])
    d = self_distances(ur5_urdf, sphere_centers(ur5_urdf, jnp.asarray(q_home, jnp.float32)))
    assert float(jnp.min(d)) > 0.0


def test_parse_srdf(ur5_files):
    info = parse_srdf(ur5_files[1])
    assert info.chains["manipulator"] == ("base_link", "ee_link")
    assert ("shoulder_link", "upper_arm_link") in info.disabled
    assert info.group_states["home"][0] == "manipulator"


# ---------------------------------------------------------------------------------------------
# Small synthetic robots.


def _urdf(body, name="toy"):
    return f'<robot name="{name}">{body}</robot>'


def _link(name, spheres=((0, 0, 0, 0.05),), geom=None):
    cols = "".join(
        f'<collision><origin xyz="{x} {y} {z}" rpy="0.3 0.2 0.1"/><geometry><sphere radius="{r}"/></geometry></collision>'
        for x, y, z, r in spheres
    )
    if geom:
        cols += f"<collision><geometry>{geom}</geometry></collision>"
    return f'<link name="{name}">{cols}</link>'


def _joint(name, parent, child, jtype="revolute", xyz="0 0 0.1", rpy="0 0 0", axis="0 0 1", limit=True):
    lim = '<limit lower="-2" upper="2" velocity="1.5" effort="1"/>' if limit else ""
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{lim}</joint>'
    )


TOY = _urdf(
    _link("world_link", ()) + _link("base") + _link("l1") + _link("l2") + _link("flange", ((0, 0, 0.02, 0.03),)) + _link("tip", ())
    + _joint("mount", "world_link", "base", "fixed", xyz="1 2 0.5", rpy="0 0 0.7")
    + _joint("j1", "base", "l1", axis="0 0 1")
    + _joint("j2", "l1", "l2", "continuous", xyz="0 0.1 0.2", rpy="0.4 0 0", axis="0 1 0", limit=False)
    + _joint("flange_j", "l2", "flange", "fixed", xyz="0 0 0.3", rpy="0 1.2 0")
    + _joint("tip_j", "flange", "tip", "fixed", xyz="0 0 0.05")
)


def test_toy_chain_against_oracle(tmp_path, rng):
    p = tmp_path / "toy.urdf"
    p.write_text(TOY)
    arm = from_urdf(p)
    assert arm.joint_names == ("j1", "j2") and arm.link_names == ("base", "l1", "l2")
    np.testing.assert_array_equal(np.asarray(arm.sphere_link), [0, 1, 2, 2])
    # Continuous joints get ±π (every angle once, no wrap-around needed); revolute keep their limits.
    np.testing.assert_allclose(np.asarray(arm.lower), [-2, -np.pi], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(arm.velocity_limit), [1.5, np.pi], rtol=1e-6)
    for q in rng.uniform(-2, 2, (5, 2)):
        T, spheres = oracle_fk(p, {"j1": q[0], "j2": q[1]})
        np.testing.assert_allclose(np.asarray(sphere_centers(arm, jnp.asarray(q, jnp.float32))), np.stack([s[1] for s in spheres]), atol=TOL_M)
        np.testing.assert_allclose(np.asarray(tool_pose(arm, jnp.asarray(q, jnp.float32))), T["tip"], atol=TOL_M)  # unique leaf


def _err(match, *args, **kw):
    with pytest.raises(RobotModelError, match=match):
        from_urdf(*args, **kw)


def test_bad_inputs(tmp_path):
    _err("does not exist", str(tmp_path / "nope.urdf"))
    _err("not well-formed", "<robot><link name='a'></robot>")
    _err("root element", "<robat/>")
    _err("mesh collision geometry", _urdf(_link("a", (), '<mesh filename="m.stl"/>') + _link("b") + _joint("j", "a", "b")))
    _err("'a'.*box", _urdf(_link("a", (), '<box size="1 1 1"/>') + _link("b") + _joint("j", "a", "b")))
    _err("missing child link 'ghost'", _urdf(_link("a") + _joint("j", "a", "ghost")))
    _err("no revolute", _urdf(_link("a") + _link("b") + _joint("j", "a", "b", "fixed")))
    _err("child of two joints", _urdf(_link("a") + _link("b") + _link("c") + _joint("j1", "a", "b") + _joint("j2", "c", "b") + _joint("j3", "b", "c")))
    _err("unknown type 'ball'", _urdf(_link("a") + _link("b") + _joint("j", "a", "b", "ball")))
    _err("'j'.*prismatic", _urdf(_link("a") + _link("b") + _link("c") + _joint("j", "a", "b", "prismatic") + _joint("k", "b", "c")))
    _err("needs <limit", _urdf(_link("a") + _link("b") + _joint("j", "a", "b", limit=False)))
    _err("origin xyz", _urdf(_link("a") + _link("b") + _joint("j", "a", "b", xyz="0 zero 1")))
    _err("tip_link 'nope'", TOY, tip_link="nope")
    # Two equal branches: no unique tip.
    fork = _urdf(_link("a") + _link("b") + _link("c") + _joint("j1", "a", "b") + _joint("j2", "a", "c"))
    _err("ambiguous", fork)
    _err("'j2'.*off the serial chain", fork, tip_link="b")
    assert from_urdf(fork, tip_link="b", freeze_joints=True).n_joints == 1
    skipped = from_urdf(_urdf(_link("a", (), '<mesh filename="m.stl"/>') + _link("b") + _joint("j", "a", "b")), skip_nonsphere=True)
    assert skipped.n_spheres == 1


def test_off_chain_revolute_in_ur5(ur5_files, ur5_urdf):
    text = open(ur5_files[0]).read()
    text = re.sub(
        r'<joint name="robotiq_85_left_knuckle_joint" type="fixed">',
        '<joint name="robotiq_85_left_knuckle_joint" type="revolute"><limit lower="0" upper="0.8" velocity="1"/>',
        text,
    )
    with pytest.raises(RobotModelError, match="robotiq_85_left_knuckle_joint"):
        from_urdf(text, ur5_files[1])
    frozen = from_urdf(text, ur5_files[1], freeze_joints=True)
    np.testing.assert_allclose(np.asarray(frozen.sphere_center), np.asarray(ur5_urdf.sphere_center), atol=1e-7)


def test_srdf_errors(ur5_files):
    bad = '<robot name="x"><disable_collisions link1="base_link" link2="no_such_link"/></robot>'
    with pytest.raises(RobotModelError, match="no_such_link"):
        from_urdf(ur5_files[0], bad)
    with pytest.raises(RobotModelError, match="not well-formed"):
        from_urdf(ur5_files[0], "<robot>")
