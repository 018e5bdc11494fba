"""MotionBenchMaker loader (jaxplan.mbm): one problem against its YAML, the whole UR5 set from the
tarball, and the frames check: MBM start states are valid, so they must be collision-free here."""

import collections
import tarfile
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from jaxplan.errors import SceneError
from jaxplan.geometry import clearance, sphere_clearance
from jaxplan.mbm import MBM_FAMILIES, UR5_JOINT_NAMES, iter_mbm, list_mbm, load_mbm
from jaxplan.urdf import from_urdf
from conftest import mbm_path

TARBALL = "ur5_problems.tar.bz2"


def _member(name):
    with tarfile.open(mbm_path(TARBALL)) as t:
        return t.extractfile(name).read().decode()


@pytest.fixture(scope="module")
def problem_text():
    fam = "table_pick_ur5"  # has object-level poses on top of primitive poses
    return _member(f"problems/{fam}/scene0001.yaml"), _member(f"problems/{fam}/request0001.yaml")


@pytest.fixture(scope="module")
def all_problems():
    t0 = time.perf_counter()
    probs = list(iter_mbm(mbm_path(TARBALL)))
    print(f"\nloaded {len(probs)} MBM problems in {time.perf_counter() - t0:.1f} s")
    return probs


@pytest.fixture(scope="module")
def ur5_mbm_arm():
    return from_urdf(mbm_path("ur5_spherized.urdf"), mbm_path("ur5.srdf"))


def _quat_rotate(q, v):
    """Rotates v by the ROS quaternion [x, y, z, w] via the Hamilton product q v q* (oracle)."""
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    u = np.array([x, y, z])
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)


# ---------------------------------------------------------------------------------------------
# One problem.


def test_one_problem_matches_yaml(problem_text, tmp_path):
    scene_text, req_text = problem_text
    sd, rd = yaml.safe_load(scene_text), yaml.safe_load(req_text)
    (tmp_path / "s.yaml").write_text(scene_text)
    (tmp_path / "r.yaml").write_text(req_text)
    from_paths = load_mbm(tmp_path / "s.yaml", tmp_path / "r.yaml")
    scene, q0, q1 = load_mbm(sd, rd)
    np.testing.assert_array_equal(from_paths[1], q0)
    np.testing.assert_array_equal(np.asarray(from_paths[0].box_center), np.asarray(scene.box_center))

    prims = [(o, p, pp) for o in sd["world"]["collision_objects"] for p, pp in zip(o["primitives"], o["primitive_poses"])]
    kinds = collections.Counter(p["type"] for _, p, _ in prims)
    assert scene.count("box") == kinds["box"] and scene.count("cylinder") == kinds["cylinder"]
    assert scene.count("sphere") == kinds.get("sphere", 0) == 0

    js = rd["start_state"]["joint_state"]
    np.testing.assert_allclose(q0, [dict(zip(js["name"], js["position"]))[j] for j in UR5_JOINT_NAMES])
    goal = {c["joint_name"]: c["position"] for c in rd["goal_constraints"][0]["joint_constraints"]}
    np.testing.assert_allclose(q1, [goal[j] for j in UR5_JOINT_NAMES])

    # World pose = object pose ∘ primitive pose; sizes: box full → half, cylinder [height, radius].
    boxes = [(o, p, pp) for o, p, pp in prims if p["type"] == "box"]
    cyls = [(o, p, pp) for o, p, pp in prims if p["type"] == "cylinder"]
    for k, (o, p, pp) in enumerate(boxes):
        c = np.asarray(o["pose"]["position"]) + _quat_rotate(o["pose"]["orientation"], np.asarray(pp["position"], float))
        np.testing.assert_allclose(np.asarray(scene.box_center[k]), c, atol=1e-6)
        np.testing.assert_allclose(np.asarray(scene.box_half[k]), np.asarray(p["dimensions"]) / 2, atol=1e-7)
        ex = _quat_rotate(o["pose"]["orientation"], _quat_rotate(pp["orientation"], np.array([1.0, 0, 0])))
        np.testing.assert_allclose(np.asarray(scene.box_rot[k][:, 0]), ex, atol=1e-6)
    for k, (o, p, pp) in enumerate(cyls):
        h, r = p["dimensions"]
        np.testing.assert_allclose(float(scene.cylinder_half_length[k]), h / 2, rtol=1e-6)
        np.testing.assert_allclose(float(scene.cylinder_radius[k]), r, rtol=1e-6)
        ez = _quat_rotate(o["pose"]["orientation"], _quat_rotate(pp["orientation"], np.array([0, 0, 1.0])))
        np.testing.assert_allclose(np.asarray(scene.cylinder_rot[k][:, 2]), ez, atol=1e-6)


def test_joint_names_order(problem_text):
    scene_text, req_text = problem_text
    rev = tuple(reversed(UR5_JOINT_NAMES))
    _, q0, q1 = load_mbm(scene_text, req_text)
    _, r0, r1 = load_mbm(scene_text, req_text, joint_names=rev)
    np.testing.assert_array_equal(r0, q0[::-1])
    np.testing.assert_array_equal(r1, q1[::-1])


REQ = {
    "start_state": {"joint_state": {"name": list(UR5_JOINT_NAMES), "position": [0.0] * 6}},
    "goal_constraints": [{"joint_constraints": [{"joint_name": j, "position": 0.1} for j in UR5_JOINT_NAMES]}],
}


def _scene(*prims):
    return {"world": {"collision_objects": [{"id": "obj", "primitives": [p for p, _ in prims], "primitive_poses": [q for _, q in prims]}]}}


POSE = {"position": [1, 2, 3], "orientation": [0, 0, 0, 1]}


def test_bad_inputs(tmp_path):
    with pytest.raises(SceneError, match="unknown primitive type 'cone'"):
        load_mbm(_scene(({"type": "cone", "dimensions": [1, 1]}, POSE)), REQ)
    with pytest.raises(SceneError, match="cylinder dimensions"):
        load_mbm(_scene(({"type": "cylinder", "dimensions": [1]}, POSE)), REQ)
    with pytest.raises(SceneError, match="not valid YAML"):
        load_mbm("world: [unclosed\n  - x: {", REQ)
    with pytest.raises(SceneError, match="does not exist"):
        load_mbm(str(tmp_path / "missing.yaml"), REQ)
    req = {**REQ, "start_state": {"joint_state": {"name": list(UR5_JOINT_NAMES[:5]), "position": [0.0] * 5}}}
    with pytest.raises(SceneError, match="wrist_3_joint"):
        load_mbm(_scene(({"type": "sphere", "dimensions": [0.1]}, POSE)), req)
    with pytest.raises(SceneError, match="goal_constraints"):
        load_mbm(_scene(({"type": "sphere", "dimensions": [0.1]}, POSE)), {"start_state": REQ["start_state"]})
    with pytest.raises(SceneError, match="> 0"):
        load_mbm(_scene(({"type": "box", "dimensions": [0.1, -1, 0.1]}, POSE)), REQ)
    with pytest.raises(SceneError, match="frame_id 'camera'"):
        s = _scene(({"type": "sphere", "dimensions": [0.1]}, POSE))
        s["world"]["collision_objects"][0]["header"] = {"frame_id": "camera"}
        load_mbm(s, REQ)
    with pytest.raises(SceneError, match="does not exist"):
        list(iter_mbm(tmp_path / "nope.tar.bz2"))


def test_sphere_primitive_and_yaml_text():
    text = yaml.safe_dump(_scene(({"type": "sphere", "dimensions": [0.25]}, POSE)))
    scene, q0, q1 = load_mbm(text, REQ)
    assert scene.count("sphere") == 1
    np.testing.assert_allclose(np.asarray(scene.sphere_center[0]), [1, 2, 3])
    np.testing.assert_allclose(float(scene.sphere_radius[0]), 0.25)
    np.testing.assert_allclose(q1, 0.1)


# ---------------------------------------------------------------------------------------------
# The whole set.


def test_reads_all_700_problems(all_problems):
    per_family = collections.Counter(f for f, *_ in all_problems)
    assert sorted(per_family) == sorted(MBM_FAMILIES)
    assert all(n == 100 for n in per_family.values()), per_family
    assert sorted({i for f, i, *_ in all_problems}) == list(range(1, 101))
    for _, _, scene, q0, q1 in all_problems:
        assert q0.shape == q1.shape == (6,)
        assert scene.n_obstacles > 0


def test_folder_and_tarball_agree(tmp_path):
    with tarfile.open(mbm_path(TARBALL)) as t:
        names = [f"problems/cage_ur5/{k}{i:04d}.yaml" for i in (3, 7) for k in ("scene", "request")]
        for n in names:
            (tmp_path / n).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / n).write_bytes(t.extractfile(n).read())
    assert list_mbm(tmp_path) == [("cage_ur5", 3), ("cage_ur5", 7)]
    folder = list(iter_mbm(tmp_path))
    tar = list(iter_mbm(mbm_path(TARBALL), families=["cage_ur5"]))
    tar = [p for p in tar if p[1] in (3, 7)]
    for a, b in zip(folder, tar):
        assert a[:2] == b[:2]
        np.testing.assert_array_equal(a[3], b[3])
        np.testing.assert_array_equal(np.asarray(a[2].box_center), np.asarray(b[2].box_center))


def _stack_padded(scenes):
    """Stacks scenes on a batch axis, padding every kind to the largest count (numpy, host).

    Padded slots repeat the last real row (finite, valid) with mask False, so one compile serves all.
    """
    leaves = [[np.asarray(x) for x in jax.tree.leaves(sc)] for sc in scenes]
    treedef = jax.tree.structure(scenes[0])
    out = []
    for col in zip(*leaves):
        if col[0].ndim == 0:
            out.append(jnp.asarray(np.stack(col)))
            continue
        n = max(len(x) for x in col)
        ref = max(col, key=len)  # a kind some scenes lack (no slots) is padded with another scene's rows

        def grow(x):
            fill = np.zeros_like(ref[:1]) if x.dtype == np.bool_ else (x[-1:] if len(x) else ref[:1])  # masks False; values repeat
            return np.concatenate([x, np.repeat(fill, n - len(x), 0)])

        padded = [grow(x) for x in col]
        out.append(jnp.asarray(np.stack(padded)))
    return jax.tree.unflatten(treedef, out)


def _distances(arm, problems):
    """[B] start clearance, goal clearance and goal obstacle clearance (self excluded), m."""
    scenes = _stack_padded([p[2] for p in problems])
    q0 = jnp.asarray(np.stack([p[3] for p in problems]), jnp.float32)
    q1 = jnp.asarray(np.stack([p[4] for p in problems]), jnp.float32)

    def one(scene, a, b):
        return clearance(arm, scene, a), clearance(arm, scene, b), jnp.min(sphere_clearance(arm, scene, b))

    return tuple(np.asarray(d) for d in jax.jit(jax.vmap(one))(scenes, q0, q1))


def test_mbm_starts_are_collision_free(all_problems, ur5_mbm_arm):
    """MBM problems are built valid: a low fraction here would mean a frame or dimension bug.

    The margin −1 cm allows for the sphere model differing from the meshes MBM validated with.
    Measured: 100 % of starts and goals clear in every family. Goals are grasps beside the target
    object, so their clearance to the obstacles is small (per-family medians 0.6–1.9 cm; box_ur5
    12 cm: a pre-grasp pointing down at the can from the box's open top): that shows the obstacles
    sit where the arm is, which a start-only check cannot (an arm yawed by π clears every start too,
    far from everything; sizes taken as full instead of half extents drop starts to 46 %).
    """
    fams = np.array([p[0] for p in all_problems])
    d_start, d_goal, d_goal_obs = _distances(ur5_mbm_arm, all_problems)
    lines = []
    for fam in MBM_FAMILIES:
        m = fams == fam
        lines.append(
            f"{fam:22s} start free {np.mean(d_start[m] > -0.01):5.0%}  goal free {np.mean(d_goal[m] > -0.01):5.0%}"
            f"  goal-obstacle clearance median {np.median(d_goal_obs[m]) * 100:5.1f} cm"
        )
    print("\n" + "\n".join(lines))
    assert np.mean(d_start > -0.01) >= 0.95
    assert np.mean(d_goal > -0.01) >= 0.95
    for fam in MBM_FAMILIES:
        assert np.median(d_goal_obs[fams == fam]) < 0.15, fam
    assert np.median(d_goal_obs) < 0.03
