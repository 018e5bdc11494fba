"""The table-top generator: deterministic, valid starts/goals, non-trivial problems (JAX and MuJoCo agree)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import mbm_path

import jaxplan as jp
from jaxplan import tabletop as tt
from jaxplan.geometry import obstacle_distances
from jaxplan.kinematics import sphere_centers

MARGIN = 0.01
FINE = 0.005  # rad: the test's own straight-line sampling, 4x finer than the generator's 0.02


@pytest.fixture(scope="module")
def arm():
    return jp.arms.ur5()


@pytest.fixture(scope="module")
def mixed(arm):
    return jp.scenes.tabletop(3, 12, arm=arm, n_problems=4, kinds=("sphere", "box", "capsule"))


@jax.jit
def _obstacle_clearance_jit(arm, scene, q):
    return jnp.min(obstacle_distances(scene, sphere_centers(arm, q), arm.sphere_radius), axis=(-2, -1))


def _obstacle_clearance(arm, scene, q):
    """[N] distance of the arm to its nearest obstacle, m (self-distances left out)."""
    return np.asarray(_obstacle_clearance_jit(arm, scene, jnp.asarray(q, jnp.float32)))


_clearance_jit = jax.jit(jp.clearance)
_tool_jit = jax.jit(jp.tool_pose)


def _clearance(arm, scene, q):
    """jp.clearance of [N, n] configurations in chunks of 2048 rows (one compile per scene shape)."""
    q = np.asarray(q, np.float32)
    n = len(q)
    q = np.concatenate([q, np.repeat(q[-1:], -n % 2048, 0)])
    d = [np.asarray(_clearance_jit(arm, scene, jnp.asarray(q[i : i + 2048]))) for i in range(0, len(q), 2048)]
    return np.concatenate(d)[:n]


def _line(qa, qb, step):
    k = int(np.ceil(np.max(np.abs(qb - qa)) / step))
    s = np.linspace(0.0, 1.0, k + 1)[:, None]
    return (1 - s) * qa + s * qb


def test_deterministic_and_seeded(arm):
    a = jp.scenes.tabletop(7, 6, arm=arm, n_problems=2)
    b = jp.scenes.tabletop(7, 6, arm=arm, n_problems=2)
    c = jp.scenes.tabletop(8, 6, arm=arm, n_problems=2)
    np.testing.assert_array_equal(a[1].q_start, b[1].q_start)
    np.testing.assert_array_equal(a[1].q_goal, b[1].q_goal)
    np.testing.assert_array_equal(np.asarray(a[0].sphere_center), np.asarray(b[0].sphere_center))
    assert not np.allclose(np.asarray(a[0].sphere_center), np.asarray(c[0].sphere_center))


def test_scene_contents(arm, mixed):
    scene, probs = mixed
    # 12 obstacles round-robin over three kinds, plus the table (a box).
    assert (scene.count("sphere"), scene.count("box"), scene.count("capsule")) == (4, 5, 4)
    assert probs.q_start.shape == probs.q_goal.shape == (4, 6)
    # The table lies in front of the arm: its centre is along the tool direction at q = 0.
    prims = jp.scene.as_primitives(scene)
    base = np.asarray(arm.T_world_base)[:3, 3]
    table = prims["box"]["center"][0] - base
    assert np.dot(table[:2], tt.front_direction(arm)[:2]) > 0.5


def test_problem_properties(arm, mixed):
    scene, probs = mixed
    lo, hi = np.asarray(arm.lower), np.asarray(arm.upper)
    for q in (probs.q_start, probs.q_goal):
        assert np.all((q >= lo) & (q <= hi))
        assert np.all(_clearance(arm, scene, q) > 0)  # no contact, no self-contact
        assert np.all(_obstacle_clearance(arm, scene, q) > MARGIN)  # the planners' margin holds
        tool = np.asarray(_tool_jit(arm, jnp.asarray(q, jnp.float32)))[:, :3, 3]
        assert np.all(tt.hand_in_region(arm, tool))  # the hand is among the obstacles
    assert np.all(np.linalg.norm(probs.q_goal - probs.q_start, axis=-1) >= 1.0)  # Euclidean joint-space norm
    lines = [_line(qa, qb, FINE) for qa, qb in zip(probs.q_start, probs.q_goal)]
    d = np.split(_clearance(arm, scene, np.concatenate(lines)), np.cumsum([len(x) for x in lines])[:-1])
    assert all(x.min() < 0 for x in d)  # every straight motion collides, checked on a 4x finer grid


def test_mujoco_agrees(arm, mixed):
    """Independent check on the exported MJCF: starts/goals touch nothing, each straight motion does."""
    scene, probs = mixed
    mujoco.MjModel.from_xml_string(jp.scenes.to_mjcf(scene, arm))  # the export loads
    for qa, qb in zip(probs.q_start[:2], probs.q_goal[:2]):
        assert jp.first_contact(arm, scene, qa) is None
        assert jp.first_contact(arm, scene, qb) is None
        line = _line(qa, qb, FINE)
        d = _clearance(arm, scene, line)
        assert jp.first_contact(arm, scene, line[int(np.argmin(d))]) is not None  # deepest JAX penetration is a MuJoCo contact


def test_mbm_arm(arm):
    mbm = jp.arms.from_urdf(mbm_path("ur5_spherized.urdf"), srdf=mbm_path("ur5.srdf"))
    scene, probs = jp.scenes.tabletop(0, 20, arm=mbm, n_problems=2)
    assert scene.count("sphere") == 20
    tool = np.asarray(_tool_jit(mbm, jnp.asarray(probs.q_start, jnp.float32)))[:, :3, 3]
    assert np.all(tt.hand_in_region(mbm, tool))
    assert np.all(tool[:, 2] > 0.8)  # above the table on the raised MotionBenchMaker base
    assert jp.first_contact(mbm, scene, probs.q_goal[0]) is None


def test_set_one_scene_per_problem(arm):
    stacked, probs, scenes = tt.tabletop_set(2, 6, n_per_scene=2, seed=5, arm=arm)
    assert len(scenes) == 2 and probs.q_start.shape == (4, 6)
    np.testing.assert_array_equal(probs.scene_index, [0, 0, 1, 1])
    np.testing.assert_array_equal(np.asarray(stacked.sphere_center[2]), np.asarray(scenes[1].sphere_center))
    _, p1 = jp.scenes.tabletop(6, 6, arm=arm, n_problems=2)
    np.testing.assert_array_equal(probs.q_start[2:], p1.q_start)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"n_obstacles": -1}, "n_obstacles"),
        ({"n_problems": 0}, "n_problems"),
        ({"kinds": ("cone",)}, "kinds"),
        ({"min_separation": 0.0}, "min_separation"),
        ({"resolution": -0.1}, "resolution"),
    ],
)
def test_bad_input(arm, kw, match):
    args = {"n_obstacles": 6, **kw}
    with pytest.raises(jp.InputError, match=match):
        jp.scenes.tabletop(0, arm=arm, **args)


def test_impossible_raises_scene_error(arm):
    with pytest.raises(jp.SceneError, match="found 0 of 1"):
        jp.scenes.tabletop(0, 6, arm=arm, min_separation=100.0, max_rounds=1)


@pytest.mark.parametrize(
    "args, kw, needle, allowed",
    [
        ((-1, 5), {}, "got -1", "seed must be an int >= 0"),  # was numpy's ValueError
        ((1.5, 5), {}, "got 1.5", "seed must be an int >= 0"),  # was numpy's TypeError
        ((True, 5), {}, "got True", "seed must be an int >= 0"),
        (("0", 5), {}, "got '0'", "seed must be an int >= 0"),
        ((0, 5), {"arm": "ur5"}, "got str", "arm must be a jaxplan Arm"),  # was an AttributeError
        ((0, True), {}, "got True", "n_obstacles must be an int >= 0"),
    ],
)
def test_bad_seed_arm_and_counts_raise_before_generating(args, kw, needle, allowed):
    with pytest.raises(jp.InputError) as e:
        jp.scenes.tabletop(*args, **kw)
    assert allowed in str(e.value) and needle in str(e.value)


@pytest.mark.parametrize("kw, needle", [({"seed": -1}, "seed must be an int >= 0, got -1"),
                                        ({"seed": "a"}, "seed must be an int >= 0, got 'a'"),
                                        ({"n_scenes": 0}, "n_scenes must be an int >= 1, got 0")])
def test_set_bad_seed_raises(kw, needle):
    with pytest.raises(jp.InputError, match=needle):
        jp.scenes.tabletop_set(**{"n_scenes": 2, "n_obstacles": 4, **kw})
