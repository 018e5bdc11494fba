"""Tests of the orchard generator (jaxplan.orchard) and the hand-made scenes of scenes/.

Monte-Carlo counts are kept at 100 000 samples: standard error √(r(1−r)/n) ≤ 0.0016 for r ≤ 0.35,
so the ±0.02 ratio tolerance (the brief's) is > 10 σ.
"""

import functools
import importlib.util
import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import geometry
from jaxplan import orchard as orc
from jaxplan.scene import from_primitives, load

SCENES_DIR = os.path.join(os.path.dirname(__file__), "..", "scenes")
N_MC = 100_000
RATIO_TOL = 0.02  # brief: achieved ratio within ±0.02 of the request


@functools.lru_cache(maxsize=None)
def _gen(seed, ratio, fruit):
    return orc.orchard(seed, ratio, fruit, return_info=True)


def _targets(scene):
    return np.asarray(scene.target)[np.asarray(scene.target_mask)]


@jax.jit
def _obstacle_dist_jit(scene, pts, radii):
    return jnp.min(geometry.obstacle_distances(scene, pts, radii)[:, :-1], -1)


def _obstacle_dist(scene, pts, radius=0.0):
    """[M] distance of spheres at pts [M, 3] (radius scalar or [M]) to every obstacle but the ground."""
    pts = jnp.asarray(pts, jnp.float32)
    return np.asarray(_obstacle_dist_jit(scene, pts, jnp.broadcast_to(jnp.asarray(radius, jnp.float32), pts.shape[:1])))


@pytest.mark.parametrize("fruit", ["apple", "lychee"])
@pytest.mark.parametrize("ratio", [0.15, 0.25, 0.35])
def test_ratio_hits_request(fruit, ratio):
    scene, info = _gen(0, ratio, fruit)
    # Independent sample set (seed 1) from the generator's own (seed 0).
    measured = orc.measure_obstacle_ratio(scene, n_samples=N_MC, seed=1)
    assert abs(measured - ratio) <= RATIO_TOL, (fruit, ratio, measured)
    assert abs(info["obstacle_ratio"] - ratio) <= 0.003
    assert info["canopy"] == orc.CANOPY and info["requested_ratio"] == ratio


def test_measure_reproduces_generator_estimate():
    scene, info = _gen(0, 0.25, "apple")
    # Same sample set as the generator: only float32-vs-float64 boundary cases may differ.
    assert orc.measure_obstacle_ratio(scene, n_samples=N_MC, seed=0) == pytest.approx(info["obstacle_ratio"], abs=1e-3)


def test_measure_against_analytic_volumes():
    region = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))  # 8 m³
    R = np.asarray(jp.kinematics.rpy_matrix((0.3, -0.5, 1.1)))
    scene = from_primitives(
        spheres=([[0.5, 0.5, 0.5]], [0.3]),
        ellipsoids=([[-0.5, -0.5, 0.0]], R[None], [[0.4, 0.2, 0.1]]),
        boxes=([[0.5, -0.5, -0.5]], R[None], [[0.1, 0.2, 0.3]]),
        capsules=([[-0.6, 0.5, -0.5]], [[-0.2, 0.5, -0.5]], [0.1]),
        cylinders=([[0.5, -0.5, 0.5]], None, [0.1], [0.2]),
        ground_z=-0.9,  # excluded from the ratio
    )
    volume = (4 / 3 * math.pi * (0.3**3 + 0.4 * 0.2 * 0.1) + 8 * 0.1 * 0.2 * 0.3
              + math.pi * 0.1**2 * 0.4 + 4 / 3 * math.pi * 0.1**3 + math.pi * 0.1**2 * 0.4)
    expected = volume / 8.0
    sigma = math.sqrt(expected * (1 - expected) / N_MC)
    assert orc.measure_obstacle_ratio(scene, region, n_samples=N_MC, seed=3) == pytest.approx(expected, abs=4 * sigma)


def test_families_generate_and_differ():
    radii = {name: fam.fruit_radius for name, fam in orc.FRUIT_FAMILIES.items()}
    assert set(radii) == {"apple", "peach", "apricot", "banana", "lychee"}
    assert len(set(radii.values())) == 5
    signatures = set()
    for name, fam in orc.FRUIT_FAMILIES.items():
        scene, info = _gen(0, 0.25, name)
        assert info["family"] == name and info["counts"]["target"] == 5
        assert np.allclose(np.asarray(scene.target_radius)[np.asarray(scene.target_mask)], fam.fruit_radius)
        kind = "capsule" if fam.arrangement == "bunch" else "sphere"
        obstacle_radii = np.asarray(getattr(scene, f"{kind}_radius"))[np.asarray(getattr(scene, f"{kind}_mask"))]
        assert np.any(np.isclose(obstacle_radii, fam.fruit_radius)), name  # obstacle fruit of that size
        assert info["counts"]["fruit"] > 0 and info["counts"]["foliage"] > 0
        signatures.add(tuple(sorted(info["primitives"].items())))
    assert len(signatures) == 5  # families differ in make-up, not only in fruit size


def test_deterministic_in_seed():
    a = orc.orchard(7, 0.15, "apricot")
    b = orc.orchard(7, 0.15, "apricot")
    c = orc.orchard(8, 0.15, "apricot")
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        assert np.array_equal(np.asarray(x), np.asarray(y))
    assert not np.array_equal(np.asarray(a.target), np.asarray(c.target))
    assert any(x.shape != y.shape or not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(c)))


def test_shoulder_constant_matches_arm(ur5):
    assert np.allclose(np.asarray(jp.joint_positions(ur5, jnp.zeros(6)))[1], orc.SHOULDER, atol=1e-6)


def _corridor_points(P, U, n, rng):
    """n random points filling each approach cylinder (target P [T, 3], direction U [T, 3]) -> [T * n, 3]."""
    t = rng.uniform(0, orc.CORRIDOR_LENGTH, (len(P), n))
    rho = 0.999 * orc.CORRIDOR_RADIUS * np.sqrt(rng.uniform(size=(len(P), n)))
    phi = rng.uniform(0, 2 * np.pi, (len(P), n))
    e1 = np.cross(U, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(U, e1)
    pts = (P[:, None] + t[..., None] * U[:, None] + (rho * np.cos(phi))[..., None] * e1[:, None]
           + (rho * np.sin(phi))[..., None] * e2[:, None])
    return pts.reshape(-1, 3)


@pytest.mark.parametrize("fruit,ratio", [("apple", 0.35), ("lychee", 0.35), ("banana", 0.25), ("peach", 0.25)])
def test_targets_reachable_clear_approach_and_keep_out(fruit, ratio):
    scene, info = _gen(0, ratio, fruit)
    P, U = _targets(scene), np.asarray(info["approach"])
    d = np.linalg.norm(P - orc.SHOULDER, axis=-1)
    assert np.all((d >= 0.35) & (d <= 0.85)), d
    assert np.allclose(U, (orc.SHOULDER - P) / d[:, None], atol=1e-6)
    # One JAX distance call: corridor points (radius 0), a gripper-sized 3 cm sphere at each approach
    # point 0.15 m out, and the 0.35 m keep-out sphere about the base.
    corridor = _corridor_points(P, U, 200, np.random.default_rng(0))
    r_fruit = orc.FRUIT_FAMILIES[fruit].fruit_radius
    pts = np.concatenate([corridor, P + 0.15 * U, P, np.zeros((1, 3))])
    radii = np.concatenate([np.zeros(len(corridor)), np.full(len(P), 0.03), np.full(len(P), r_fruit), [orc.KEEP_OUT_RADIUS]])
    dist = _obstacle_dist(scene, pts, radii)
    n = len(corridor)
    assert dist[:n].min() > 0, "an obstacle cuts an approach corridor"
    assert dist[n : n + len(P)].min() > 0, "approach point not clear"
    assert dist[n + len(P) : -1].min() > 0, "an obstacle overlaps a target fruit"
    assert dist[-1] > 0, "an obstacle enters the keep-out sphere"
    assert info["keep_out_radius"] == orc.KEEP_OUT_RADIUS == pytest.approx(0.35)
    assert float(scene.ground_z) == pytest.approx(orc.GROUND_Z) and bool(scene.has_ground)


def test_zero_ratio_is_empty_canopy():
    scene, info = orc.orchard(0, 0.0, "apple", return_info=True)
    assert scene.n_obstacles == 0 and info["obstacle_ratio"] == 0.0 and info["counts"]["target"] == 5


@pytest.mark.parametrize(
    "kw,needle",
    [
        (dict(obstacle_ratio=0.61), "0.61"),
        (dict(obstacle_ratio=-0.1), "-0.1"),
        (dict(obstacle_ratio=float("nan")), "nan"),
        (dict(obstacle_ratio=float("inf")), "inf"),
        (dict(obstacle_ratio="lots"), "lots"),
        (dict(fruit="pear"), "pear"),
        (dict(n_targets=13), "13"),
        (dict(seed=-1), "-1"),
    ],
)
def test_bad_inputs_raise(kw, needle):
    with pytest.raises(jp.ConfigError) as e:
        orc.orchard(**kw)
    assert needle in str(e.value)
    if "fruit" in kw:
        assert "apple" in str(e.value) and "lychee" in str(e.value)
    if "obstacle_ratio" in kw:
        assert "0.6" in str(e.value)


def test_measure_bad_region_raises():
    scene = from_primitives(spheres=([[0, 0, 0]], [0.1]))
    with pytest.raises(jp.InputError, match="region"):
        orc.measure_obstacle_ratio(scene, ((0, 0, 0), (0, 1, 1)))
    with pytest.raises(jp.InputError, match="n_samples"):
        orc.measure_obstacle_ratio(scene, n_samples=0)


# ---------------------------------------------------------------------------------------------
# Hand-made scenes.


@functools.lru_cache(maxsize=None)
def _make_scenes():
    spec = importlib.util.spec_from_file_location("make_scenes", os.path.join(SCENES_DIR, "make_scenes.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["empty.json", "single_tree.json", "u_trap.json"])
def test_scene_files_match_script(name):
    ms = _make_scenes()
    path = os.path.join(SCENES_DIR, name)
    loaded = load(path)
    built, meta = ms.build()[name]
    for x, y in zip(jax.tree.leaves(loaded), jax.tree.leaves(built)):
        assert x.shape == y.shape and np.array_equal(np.asarray(x), np.asarray(y)), name
    with open(path) as f:
        assert json.load(f)["meta"] == json.loads(json.dumps(meta))
    assert loaded.target_mask.sum() >= 1
    d = np.linalg.norm(_targets(loaded) - orc.SHOULDER, axis=-1)
    assert np.all((d >= 0.35) & (d <= 0.85))


def test_u_trap_start_goal(ur5):
    ms = _make_scenes()
    scene, meta = ms.u_trap_scene()
    q_start, q_goal = jnp.asarray(meta["q_start"]), jnp.asarray(meta["q_goal"])
    s = jnp.linspace(0.0, 1.0, 101)[:, None]
    qs = jnp.concatenate([q_start[None], q_goal[None], q_start[None] + s * (q_goal - q_start)[None]])

    @jax.jit
    def evaluate(q):
        d_obs, d_self = ms.trap_clearances(ur5, scene, q)
        return jp.tool_pose(ur5, q)[:, :3, 3], d_obs, d_self, jp.clearance(ur5, scene, q), geometry.within_limits(ur5, q)

    tool, d_obs, d_self, clr, ok = (np.asarray(x) for x in evaluate(qs))
    for i, x in enumerate((ms.TRAP_START_TOOL, meta["target"])):
        assert np.linalg.norm(tool[i] - x) < 1e-3
        assert d_obs[i] > 0.01 and d_self[i] > 0 and clr[i] > 0 and ok[i]
    assert d_obs[2:].min() < 0  # the straight joint-space segment is caught by the cup
    # The target lies behind the cup's bottom wall (larger x, within its y and z span).
    c, h = np.asarray(ms.TRAP_BOXES["center"][0]), np.asarray(ms.TRAP_BOXES["half"][0])
    t = np.asarray(meta["target"])
    assert t[0] > c[0] + h[0] and np.all(np.abs(t[1:] - c[1:]) < h[1:])


# ---------------------------------------------------------------------------------------------
# Problem sets (jaxplan.problems): bad arguments raise before any IK.


def _two_target_scene():
    return from_primitives(spheres=([[0.6, 0.0, 0.6]], [0.05]), targets=([[0.5, 0.0, 0.3], [0.45, 0.2, 0.35]], [0.04, 0.04]),
                           ground_z=-0.5)


@pytest.mark.parametrize(
    "n, key, approach, needle",
    [
        ("4", 0, None, r"n must be an int >= 1, got '4'"),  # was a TypeError from n < 1
        (0, 0, None, r"n must be an int >= 1, got 0"),
        (2.5, 0, None, r"n must be an int >= 1, got 2.5"),
        (True, 0, None, r"n must be an int >= 1, got True"),
        (4, None, None, r"key is required \(a jax.random.PRNGKey"),  # was a ValueError from jnp.array
        (4, "k", None, r"key must be a jax.random.PRNGKey.*got str"),
        (4, 0, np.zeros((3, 3)), r"approach must have shape \(3,\) .* or \(2, 3\) .*got shape \(3, 3\)"),  # named (8, 3) and (20, 3)
        (4, 0, np.zeros((1, 2, 3)), r"or \(2, 3\) .*got shape \(1, 2, 3\)"),
        (4, 0, [[1.0, 0.0, np.nan]] * 2, r"approach must be finite, got nan"),
        (4, 0, "down", r"approach must be numeric"),
    ],
)
def test_orchard_problems_bad_inputs_raise(n, key, approach, needle):
    arm = jp.problems.orchard_arm()
    k = jax.random.PRNGKey(key) if isinstance(key, int) else key
    with pytest.raises(jp.InputError, match=needle):
        jp.problems.orchard_problems(arm, _two_target_scene(), n, key=k, approach=approach)


def test_orchard_problems_one_approach_for_every_target():
    arm, scene, key = jp.problems.orchard_arm(), _two_target_scene(), jax.random.PRNGKey(0)
    d = np.array([-1.0, 0.0, 0.0])
    one = jp.problems.orchard_problems(arm, scene, 3, key=key, approach=d, n_seeds=8)
    each = jp.problems.orchard_problems(arm, scene, 3, key=key, approach=np.tile(d, (2, 1)), n_seeds=8)
    for a, b in zip(one, each):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n, key, needle", [("4", 0, "n must be an int >= 1, got '4'"), (4, None, "key is required")])
def test_random_starts_bad_inputs_raise(n, key, needle):
    k = None if key is None else jax.random.PRNGKey(key)
    with pytest.raises(jp.InputError, match=needle):
        jp.problems.random_starts(jp.problems.orchard_arm(), _two_target_scene(), n, k)
