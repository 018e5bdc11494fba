"""Tests of jaxplan.validate: MJX vs the native-MuJoCo oracle, densify, motion_bound, API and fallbacks.

MJX compiles one kernel per (scene, bucket size); the tests share four scenes (empty, one ball in
the way, a ball touching the base, all primitive kinds) so the file compiles about five kernels.
"""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

import jaxplan as jp
import importlib

V = importlib.import_module("jaxplan.validate")  # jp.validate is the function; this is its module
from jaxplan.errors import ConfigError, InputError, JaxplanError
from jaxplan.geometry import self_distances
from jaxplan.kinematics import sphere_centers
from jaxplan.types import Path, PlanResult, Status

BACKENDS = ("mjx", "native")
# float32 interpolation q0 + t (q1 - q0) of O(1) angles: ~1e-7 rad; 1e-6 leaves room.
Q_TOL = 1e-6
# float32 sphere centres of O(1) m: ~2e-7 m per evaluation, 16 sub-steps summed: 1e-5 leaves room.
DISP_TOL = 1e-5

Q0 = np.array([0.0, -1.2, 1.2, -1.57, -1.57, 0.0])  # free in an empty scene
Q1 = np.array([1.2, -1.2, 1.2, -1.57, -1.57, 0.0])  # pan by 1.2 rad, free too
# Found by seeded search: the forearm touches wrist_3 (JAX self distance ≈ −0.03 m).
Q_SELF = np.array([0.64, -2.71, 1.64, 1.69, 2.35, 2.21])


def _tool(arm, q):
    return np.asarray(jp.tool_pose(arm, jnp.asarray(q, jnp.float32)))[:3, 3]


@pytest.fixture(scope="module")
def scenes(ur5):
    rz = lambda a: np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])  # noqa: E731
    rx = lambda a: np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])  # noqa: E731
    return {
        "empty": jp.scene.from_primitives(),
        # A ball where the tool passes half-way from Q0 to Q1: the endpoints are free, the middle is not.
        "ball": jp.scene.from_primitives(spheres=(_tool(ur5, (Q0 + Q1) / 2)[None], np.array([0.05]))),
        # Penetrates only the base sphere (r 0.08 at the origin) by 3 mm, not link 1's (r 0.075).
        "base": jp.scene.from_primitives(spheres=(np.array([[0.0, 0.0, -0.157]]), np.array([0.08]))),
        "all": jp.scene.from_primitives(
            spheres=(np.array([[0.5, 0.2, 0.4]]), np.array([0.1])),
            capsules=(np.array([[0.4, -0.4, 0.0]]), np.array([[0.4, -0.4, 0.6]]), np.array([0.05])),
            boxes=(np.array([[-0.4, 0.3, 0.3]]), rz(0.4)[None], np.array([[0.1, 0.15, 0.05]])),
            cylinders=(np.array([[-0.3, -0.4, 0.3]]), rx(0.7)[None], np.array([0.08]), np.array([0.2])),
            ellipsoids=(np.array([[0.0, 0.5, 0.6]]), (rz(0.3) @ rx(0.5))[None], np.array([[0.15, 0.1, 0.08]])),
            ground_z=-0.3,
        ),
    }


def _both(arm, scene, path, nw, qs, qg, **kw):
    return {b: jp_validate(arm, scene, path, nw, qs, qg, b, **kw) for b in BACKENDS}


def jp_validate(arm, scene, path, nw, qs, qg, backend, **kw):
    fn = V.validate_mjx if backend == "mjx" else V.validate_native
    return fn(arm, scene, np.asarray(path), nw, qs, qg, **kw)


# ---------------------------------------------------------------------------------------------
# Free, colliding, self-colliding, endpoints and limits.


def test_free_path_is_valid(ur5, scenes):
    path = np.stack([Q0, Q1])[None]
    for b, ok in _both(ur5, scenes["empty"], path, [2], Q0, Q1).items():
        assert ok.tolist() == [True], b


def test_path_through_obstacle_is_invalid(ur5, scenes):
    ball = scenes["ball"]
    assert V.first_contact(ur5, ball, Q0) is None and V.first_contact(ur5, ball, Q1) is None
    assert V.first_contact(ur5, ball, (Q0 + Q1) / 2) == ("wrist_3", "sphere_0")
    path = np.stack([Q0, Q1])[None]  # only the dense samples between the waypoints collide
    for b, ok in _both(ur5, ball, path, [2], Q0, Q1).items():
        assert ok.tolist() == [False], b


def test_base_sphere_is_checked(ur5, scenes):
    """MuJoCo never collides world-welded geoms with world geoms; the added explicit pairs do."""
    assert V.first_contact(ur5, scenes["base"], Q0) == ("base", "sphere_0")
    for b, ok in _both(ur5, scenes["base"], np.stack([Q0, Q1])[None], [2], Q0, Q1).items():
        assert ok.tolist() == [False], b


def test_self_collision_is_invalid(ur5, scenes):
    c = sphere_centers(ur5, jnp.asarray(Q_SELF, jnp.float32))
    assert float(jnp.min(self_distances(ur5, c))) < -0.02
    names = V.first_contact(ur5, scenes["empty"], Q_SELF)
    assert names is not None and set(names) <= set(ur5.link_names)
    for b, ok in _both(ur5, scenes["empty"], Q_SELF[None, None], [1], Q_SELF, Q_SELF).items():
        assert ok.tolist() == [False], b


def test_endpoints_limits_and_counts(ur5, scenes):
    mid = (Q0 + Q1) / 2
    far = mid.copy()
    far[0] = np.pi + 0.1  # out of the ±π limit
    nan = np.stack([Q0, mid, Q1])
    nan[1, 2] = np.nan
    paths = np.stack(
        [
            np.stack([Q0, mid, Q1]),  # valid
            np.stack([Q0 + 0.01, mid, Q1]),  # misses the start by 0.01 rad > goal_tol
            np.stack([Q0, mid, Q1 - 0.01]),  # misses the goal
            np.stack([Q0, mid, Q1]),  # n_waypoints = 2: ends at mid
            np.stack([Q0, far, Q1]),  # out of limits
            nan,  # non-finite waypoint
            np.stack([Q0, Q1, np.full(6, np.nan)]),  # non-finite padding past the count is ignored
        ]
    )
    nw = [3, 3, 3, 2, 3, 3, 2]  # a count of 0 is an error (test_validate_rejects_bad_input)
    want = [True, False, False, False, False, False, True]
    for b, ok in _both(ur5, scenes["empty"], paths, nw, Q0, Q1).items():
        assert ok.tolist() == want, b
    # goal_tol is the ∞-norm tolerance: 0.01 rad passes with goal_tol = 0.02.
    assert V.validate_native(ur5, scenes["empty"], paths[1:2], [3], Q0, Q1, goal_tol=0.02).tolist() == [True]


# ---------------------------------------------------------------------------------------------
# MJX ≡ native on random paths among every primitive kind.


def _free_configs(arm, scene, rng, n):
    out = []
    while len(out) < n:
        q = rng.uniform(np.asarray(arm.lower), np.asarray(arm.upper), (256, 6))
        free = np.asarray(jax.jit(jp.is_free)(arm, scene, jnp.asarray(q, jnp.float32), 0.01))
        out += list(q[free])
    return np.asarray(out[:n])


def test_mjx_agrees_with_native_on_random_paths(ur5, scenes, rng):
    scene = scenes["all"]
    B, res = 60, 0.01
    start = _free_configs(ur5, scene, rng, B)
    steps = rng.uniform(-0.3, 0.3, (B, 2, 6))  # ~60 samples a path: all 60 fit one 4096 bucket
    lo, hi = np.asarray(ur5.lower, float), np.asarray(ur5.upper, float)
    path = np.clip(np.concatenate([start[:, None], start[:, None] + np.cumsum(steps, 1)], 1), lo, hi)
    ok = _both(ur5, scene, path, None, path[:, 0], path[:, -1], resolution=res)
    # Before the SDF band (module docstring), MJX's sphere–cylinder distance missed 3 mm penetrations.
    assert np.array_equal(ok["mjx"], ok["native"]), np.nonzero(ok["mjx"] != ok["native"])
    assert 5 <= ok["native"].sum() <= B - 5, "the set should mix valid and invalid paths"


def test_mjx_throughput(ur5, scenes, rng):
    """Prints MJX and native configurations/s on this machine (not asserted)."""
    xml, m = V._model(ur5, scenes["all"])
    checker = V._mjx_checker(xml, ur5.n_joints)
    q = rng.uniform(np.asarray(ur5.lower), np.asarray(ur5.upper), (4096, 6)).astype(np.float32)
    fn = checker.fn(4096)  # compiled here (or already, by the agreement test)
    t = time.perf_counter()
    code = np.asarray(fn(q, np.float32(V.SDF_BAND)).block_until_ready())
    dt = time.perf_counter() - t
    t = time.perf_counter()
    V._collide_native(m, q[:1024].astype(np.float64))
    dn = (time.perf_counter() - t) * 4
    print(
        f"\nMJX ({jax.default_backend()}): {4096 / dt:,.0f} configurations/s on 4096 samples; native MuJoCo: "
        f"{4096 / dn:,.0f}/s; {np.mean(code == 2):.1%} of samples sent to native (SDF band)"
    )


# ---------------------------------------------------------------------------------------------
# densify, motion_bound.


def test_densify_spacing_and_waypoints(rng):
    B, W, res = 5, 6, 0.05
    path = rng.uniform(-1, 1, (B, W, 6)).astype(np.float32)
    nw = np.array([1, 2, 6, 4, 3])
    q, mask = V.densify(path, nw, res)
    q, mask = np.asarray(q), np.asarray(mask)
    for b in range(B):
        s = q[b][mask[b]]
        assert np.all(np.max(np.abs(np.diff(s, axis=0)), -1) <= res + Q_TOL), b
        for w in range(nw[b]):
            assert np.min(np.max(np.abs(s - path[b, w]), -1)) <= Q_TOL, (b, w)
        np.testing.assert_allclose(s[0], path[b, 0], atol=Q_TOL)
        np.testing.assert_allclose(q[b][~mask[b]], np.broadcast_to(path[b, nw[b] - 1], q[b][~mask[b]].shape), atol=0)
        n_need = sum(max(1, int(np.ceil(np.max(np.abs(path[b, j + 1] - path[b, j])) / res))) for j in range(nw[b] - 1)) + 1
        assert mask[b].sum() == n_need, b
    # Under jit with a static capacity: the same samples.
    qj, mj = jax.jit(lambda p, c: V.densify(p, c, res, max_samples=q.shape[1]))(path, nw)
    np.testing.assert_allclose(np.asarray(qj), q, atol=Q_TOL)
    assert np.array_equal(np.asarray(mj), mask)
    with pytest.raises(InputError, match="max_samples"):
        V.densify(path, nw, res, max_samples=4)


@pytest.mark.parametrize("arm_name", ["ur5", "paper_arm"])
@pytest.mark.parametrize("delta", [0.01, 0.2])
def test_motion_bound_is_an_upper_bound(arm_name, delta, request, rng):
    arm = request.getfixturevalue(arm_name)
    bound = np.asarray(V.motion_bound(arm, delta))
    n = 512
    qa = rng.uniform(np.asarray(arm.lower), np.asarray(arm.upper), (n, 6))
    u = rng.uniform(-1, 1, (n, 6))
    u /= np.max(np.abs(u), -1, keepdims=True)  # ∞-norm exactly 1: the pair is `delta` apart
    t = np.linspace(0, 1, 17)
    q = qa[:, None] + t[None, :, None] * delta * u[:, None]  # [n, 17, 6] along the segment
    c = np.asarray(jax.jit(sphere_centers)(arm, jnp.asarray(q, jnp.float32)), np.float64)  # [n, 17, S, 3]
    arc = np.sum(np.linalg.norm(np.diff(c, axis=1), axis=-1), axis=1)  # [n, S] polyline length
    assert np.all(arc <= bound[None] + DISP_TOL), np.max(arc - bound[None])
    moving = bound > 0
    assert np.max(arc[:, moving] / bound[moving]) > 0.3, "bound is uselessly loose"
    assert V.validation_resolution(arm, delta) == pytest.approx(bound.max())


# ---------------------------------------------------------------------------------------------
# Public API: PlanResult, scene batches, errors, unsupported MJX pairs.


def test_validate_api(ur5, scenes):
    path = np.stack([np.stack([Q0, Q1])] * 2)
    nw = np.array([2, 2])
    res = PlanResult(path, nw, np.ones(2, bool), np.full(2, int(Status.SUCCESS)), {"q_start": Q0, "q_goal": Q1})
    for b in BACKENDS:
        assert V.validate(ur5, scenes["empty"], res, backend=b).tolist() == [True, True]
        # One scene per problem (list, or a batched Scene): grouped, one model per distinct scene.
        mixed = [scenes["empty"], scenes["ball"]]
        assert V.validate(ur5, mixed, res, backend=b).tolist() == [True, False]
        assert V.validate(ur5, jp.scene.stack(mixed), res, backend=b).tolist() == [True, False]
    assert V.validate(ur5, scenes["empty"], Path(path, nw), q_start=Q0, q_goal=Q1).tolist() == [True, True]
    with pytest.raises(InputError, match="q_start"):
        V.validate(ur5, scenes["empty"], res._replace(stats={}))
    with pytest.raises(InputError, match="backend"):
        V.validate(ur5, scenes["empty"], res, backend="bullet")
    with pytest.raises(InputError, match="one scene per problem"):
        V.validate(ur5, [scenes["empty"]] * 3, res)
    with pytest.raises(InputError, match=r"\[B, W, 6\]"):
        V.validate(ur5, scenes["empty"], path[..., :5], q_start=Q0, q_goal=Q1)
    with pytest.raises(InputError, match="n_waypoints"):
        V.validate(ur5, scenes["empty"], path, [3, 3], q_start=Q0, q_goal=Q1)


PATHS = np.stack([np.stack([Q0, Q1])] * 2)  # B = 2 valid paths of W = 2 waypoints in the empty scene
# Each case changes one argument of jp.validate(ur5, empty, PATHS, [2, 2], q_start=Q0, q_goal=Q1,
# backend="native"): the error class and what its message must say (the bad value, what is allowed).
BAD_INPUTS = {
    "arm_none": ({"arm": None}, InputError, "arm must be a jaxplan Arm .*got NoneType"),
    "scene_none": ({"scene": None}, InputError, "scene must be a jaxplan Scene.*got NoneType"),
    "scene_list_of_none": ({"scene": [None, None]}, InputError, r"list of Scenes .*got list of \['NoneType'\]"),
    "counts_vs_batch": ({"nw": np.array([2, 2, 2])}, InputError, r"one count or \[B\] counts with B = 2 paths, got shape \(3,\)"),
    "counts_negative": ({"nw": np.array([-2, -2])}, InputError, r"n_waypoints must be whole numbers in \[1, W = 2\], got -2"),
    "counts_zero": ({"nw": np.array([0, 0])}, InputError, r"in \[1, W = 2\], got 0"),
    "counts_fraction": ({"nw": np.array([1.5, 1.5])}, InputError, r"whole numbers in \[1, W = 2\], got 1.5"),
    "counts_over_capacity": ({"nw": 3}, InputError, r"in \[1, W = 2\], got 3"),
    "counts_text": ({"nw": "two"}, InputError, "n_waypoints must be numeric"),
    "q_start_batch": ({"q_start": np.stack([Q0] * 3)}, InputError, r"q_start must be \[6\] or \[B, 6\] .*B = 2 .*\(3, 6\)"),
    "q_goal_joints": ({"q_goal": Q1[:5]}, InputError, r"q_goal must have shape \[\.\.\., 6\]"),
    "resolution_text": ({"resolution": "a"}, InputError, "resolution must be numeric"),
    "resolution_zero": ({"resolution": 0.0}, InputError, "resolution must be > 0, got 0.0"),
    "resolution_inf": ({"resolution": np.inf}, InputError, "resolution must be finite"),
    "resolution_array": ({"resolution": [0.01, 0.02]}, InputError, r"resolution must be a single number, got shape \(2,\)"),
    "goal_tol_negative": ({"goal_tol": -1e-3}, InputError, "goal_tol must be >= 0"),
    "mjx_option_on_native": ({"sdf_band": 0.01}, ConfigError, r"'sdf_band' .* backend='native' \(backend='mjx' takes it\)"),
    "unknown_option": ({"resolutoin": 0.01}, ConfigError, r"\(no backend takes it\); it takes resolution, goal_tol"),
    # MJX options are checked before any model is built or kernel compiled.
    "sdf_band_negative": ({"backend": "mjx", "sdf_band": -0.01}, InputError, "sdf_band must be >= 0"),
    "memory_budget_text": ({"backend": "mjx", "memory_budget": "1GB"}, InputError, "memory_budget must be numeric"),
}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_validate_rejects_bad_input(ur5, scenes, case):
    change, error, match = BAD_INPUTS[case]
    a = {"arm": ur5, "scene": scenes["empty"], "nw": np.array([2, 2]), "q_start": Q0, "q_goal": Q1, "backend": "native"} | change
    # Unchanged, the call is valid: only `change` can make it raise.
    assert jp.validate(ur5, scenes["empty"], PATHS, [2, 2], q_start=Q0, q_goal=Q1, backend="native").tolist() == [True, True]
    with pytest.raises(error, match=match):
        jp.validate(a.pop("arm"), a.pop("scene"), PATHS, a.pop("nw"), **a)


def test_validate_single_path_and_shared_inputs(ur5, scenes):
    """An unbatched path [W, n] is a batch of one (validate answers with one bool, the backends with [1]);
    one count / one q_start [n] is shared by every path."""
    empty, mid = scenes["empty"], (Q0 + Q1) / 2
    one = np.stack([Q0, mid, Q1])  # [W = 3, 6]
    for nw in (None, 3, [3], np.int32(3), 3.0):
        ok = jp.validate(ur5, empty, one, nw, q_start=Q0, q_goal=Q1, backend="native")
        assert np.shape(ok) == () and bool(ok), nw
    assert bool(jp.validate(ur5, empty, one, 3, q_start=Q0[None], q_goal=Q1[None], backend="native"))
    assert not bool(jp.validate(ur5, empty, one, 3, q_start=Q0, q_goal=mid, backend="native"))  # a wrong goal: one False
    assert V.validate_native(ur5, empty, one, 3, Q0, Q1).tolist() == [True]
    assert V.validate_native(ur5, empty, np.stack([one, one]), 2, Q0, np.stack([mid, Q1])).tolist() == [True, False]
    # One waypoint is the smallest valid path (start = goal), and it is still collision-checked.
    assert V.validate_native(ur5, empty, Q0[None], 1, Q0, Q0).tolist() == [True]
    assert V.validate_native(ur5, empty, Q_SELF[None], 1, Q_SELF, Q_SELF).tolist() == [False]


def test_unsupported_mjx_model_falls_back_or_raises(ur5, monkeypatch):
    def refuse(m, *a, **k):
        raise NotImplementedError("(mjGEOM_SPHERE, mjGEOM_SDF) collisions not implemented.")

    monkeypatch.setattr(mjx, "put_model", refuse)
    scene = jp.scene.from_primitives(spheres=(np.array([[0.3, 0.3, 1.5]]), np.array([0.051])))  # a fresh model
    path = np.stack([Q0, Q1])[None]
    with pytest.warns(UserWarning, match="MJX cannot collide"):
        ok = V.validate_mjx(ur5, scene, path, [2], Q0, Q1)
    assert ok.tolist() == V.validate_native(ur5, scene, path, [2], Q0, Q1).tolist() == [True]
    with pytest.raises(JaxplanError, match="MJX cannot collide"):
        V.validate_mjx(ur5, scene, path, [2], Q0, Q1, on_unsupported="raise")
