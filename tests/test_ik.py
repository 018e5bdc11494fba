"""Numerical IK (paper eq. 3–5) against forward kinematics, and collision-aware goal selection.

Oracle: every answer is re-checked with :func:`jaxplan.kinematics.tool_pose` (the library FK, a separate
code path from the solver's own structure-of-arrays chain evaluation). Targets are reachable by
construction: FK of random within-limit configurations.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan.ik import IKResult, _solve_core, default_approach, ik, select_nearest, solve_ik

POS_TOL = 1e-3  # m, the solver's default convergence tolerance (the task's 1 mm)
ANG_TOL = 0.02  # rad, its default approach tolerance
# Solver and oracle are both float32 FK of a ~1 m chain: they agree to ~1e-6 m / rad; 1e-5 leaves margin.
FK_AGREE = 1e-5
N_TARGETS = 240  # >= 200 random reachable targets per arm
N_SEEDS = 8  # small: 8 seeds already reach ~100 % (see the rates printed with -s)

# Oracles run jitted: eager FK / clearance would compile each of their many small ops separately.
_tool_pose = jax.jit(jp.tool_pose)
_clearance = jax.jit(jp.clearance)
_within_limits = jax.jit(jp.geometry.within_limits)


def _targets(arm, n, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(np.asarray(arm.lower), np.asarray(arm.upper), size=(n, arm.n_joints))
    return np.asarray(_tool_pose(arm, jnp.asarray(q, jnp.float32)), float)  # [n, 4, 4]


def _fk_errors(arm, q, p_target, approach=None):
    """Oracle residuals of q [..., K, n]: position error [..., K] m, tool-z angle error [..., K] rad."""
    T = np.asarray(_tool_pose(arm, q), float)
    pe = np.linalg.norm(T[..., :3, 3] - p_target[..., None, :], axis=-1)
    if approach is None:
        return pe, np.zeros_like(pe)
    z, a = T[..., :3, 2], np.broadcast_to(approach[..., None, :], T.shape[:-2] + (3,))
    return pe, np.arctan2(np.linalg.norm(np.cross(z, a), axis=-1), np.sum(z * a, -1))  # stable near 0


def _assert_flags_agree(res, pe, ae):
    """``converged`` equals the oracle's verdict, except within FK rounding of a tolerance."""
    assert np.all(np.abs(np.asarray(res.pos_err) - pe) < FK_AGREE)
    assert np.all(np.abs(np.asarray(res.ang_err) - ae) < FK_AGREE)
    want = (pe < POS_TOL) & (ae < ANG_TOL)
    near = (np.abs(pe - POS_TOL) < FK_AGREE) | (np.abs(ae - ANG_TOL) < FK_AGREE)
    assert np.all((np.asarray(res.converged) == want) | near)


@pytest.mark.parametrize("arm_name", ["ur5", "paper_arm"])
def test_position_ik_reaches_random_targets(arm_name):
    arm = getattr(jp.arms, arm_name)()
    p = _targets(arm, N_TARGETS, seed=1)[:, :3, 3]
    p[-1] = [3.0, 0.0, 0.5]  # unreachable: 3 m away, beyond either arm's ~1 m reach
    res = solve_ik(arm, p, key=jax.random.key(0), n_seeds=N_SEEDS)
    assert isinstance(res, IKResult)
    assert res.q.shape == (N_TARGETS, N_SEEDS, 6) and res.converged.shape == (N_TARGETS, N_SEEDS)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in res[:3])
    pe, ae = _fk_errors(arm, res.q, p)
    _assert_flags_agree(res, pe, ae)
    assert np.all(np.asarray(_within_limits(arm, res.q)))
    assert not np.any(np.asarray(res.converged[-1]))
    rate = np.mean(np.any(pe[:-1] < POS_TOL, axis=-1))
    print(f"{arm_name}: position IK < 1 mm on {rate:.1%} of {N_TARGETS - 1} targets ({N_SEEDS} seeds)")
    assert rate >= 0.95
    # Tolerances and damping are traced: changing them reuses the compiled solver.
    n_compiled = _solve_core._cache_size()
    res2 = solve_ik(arm, p, key=jax.random.key(0), n_seeds=N_SEEDS, pos_tol=5e-3, ang_tol=0.1, damping=0.1)
    assert _solve_core._cache_size() == n_compiled
    assert np.all(np.asarray(res2.pos_err)[np.asarray(res2.converged)] < 5e-3)


@pytest.mark.parametrize("arm_name", ["ur5", "paper_arm"])
def test_approach_ik_aligns_tool_z(arm_name):
    arm = getattr(jp.arms, arm_name)()
    T = _targets(arm, N_TARGETS, seed=2)
    p, a = T[:, :3, 3], T[:, :3, 2]  # the generating configuration's own tool z: reachable
    res = solve_ik(arm, p, approach=a, key=jax.random.key(1), n_seeds=N_SEEDS)
    pe, ae = _fk_errors(arm, res.q, p, a)
    _assert_flags_agree(res, pe, ae)
    rate = np.mean(np.any((pe < POS_TOL) & (ae < ANG_TOL), axis=-1))
    print(f"{arm_name}: 5-DOF IK (1 mm, 0.02 rad) on {rate:.1%} of {N_TARGETS} targets ({N_SEEDS} seeds)")
    assert rate >= 0.90


@pytest.mark.slow  # a third compiled task (~5-10 s on a shared 2-core CPU); run with -m slow
def test_pose_ik_reaches_full_orientation(ur5):
    T = _targets(ur5, 64, seed=3)
    res = solve_ik(ur5, T, key=jax.random.key(2), n_seeds=N_SEEDS)
    T_got = np.asarray(_tool_pose(ur5, res.q), float)
    pe = np.linalg.norm(T_got[..., :3, 3] - T[:, None, :3, 3], axis=-1)
    # Rotation angle θ between R and R_target: ‖R − R_target‖_F = 2√2 sin(θ/2) (stable near 0).
    fro = np.linalg.norm(T_got[..., :3, :3] - T[:, None, :3, :3], axis=(-2, -1))
    ang = 2.0 * np.arcsin(np.clip(fro / (2.0 * np.sqrt(2.0)), 0.0, 1.0))
    ok = (pe < POS_TOL) & (ang < ANG_TOL)
    assert np.all(np.abs(np.asarray(res.pos_err) - pe) < FK_AGREE)
    assert np.mean(np.any(ok, -1)) >= 0.9
    assert np.all(np.asarray(res.converged) <= (pe < POS_TOL + FK_AGREE) & (ang < ANG_TOL + 1e-3))


@pytest.mark.slow  # 8192 seeds: a new compile and ~2 s of solving on a shared 2-core CPU
def test_large_batch_matches_oracle(paper_arm):
    # Above ~6000 seeds jaxlib 0.10.2's XLA:CPU miscompiles broadcast-product reductions (see jaxplan.ik);
    # the solver avoids them, and this pins that its answers stay right at that size.
    T = _targets(paper_arm, 1024, seed=6)
    res = solve_ik(paper_arm, T[:, :3, 3], approach=T[:, :3, 2], key=jax.random.key(5), n_seeds=8)
    pe, ae = _fk_errors(paper_arm, res.q, T[:, :3, 3], T[:, :3, 2])
    _assert_flags_agree(res, pe, ae)
    assert np.mean(np.any((pe < POS_TOL) & (ae < ANG_TOL), axis=-1)) >= 0.9


def test_given_seed_that_solves_is_kept(orchard_case):
    arm, _, _ = orchard_case
    rng = np.random.default_rng(5)
    q = rng.uniform(-2.0, 2.0, size=(4, 6))
    T = np.asarray(_tool_pose(arm, jnp.asarray(q, jnp.float32)), float)
    # Same shapes as the ik tests below (4 targets, 1 given + 8 random seeds): one compile serves all.
    res = solve_ik(arm, T[:, :3, 3], approach=T[:, :3, 2], key=jax.random.key(4), q_seed=q[:, None], n_seeds=8)
    assert res.q.shape == (4, 9, 6)
    np.testing.assert_allclose(res.q[:, 0], q, atol=1e-5)  # already converged: frozen at step 0
    assert np.all(np.asarray(res.iters[:, 0]) == 0) and np.all(np.asarray(res.converged[:, 0]))
    # A raw uint32 PRNGKey is the same key as its typed form.
    raw = solve_ik(arm, T[:, :3, 3], approach=T[:, :3, 2], key=jax.random.PRNGKey(4), q_seed=q[:, None], n_seeds=8)
    np.testing.assert_array_equal(raw.q, res.q)


@pytest.fixture(scope="module")
def orchard_case():
    """A UR5 with two branches (capsules), a leaf cluster (sphere) and the ground; four fruit, the last unreachable."""
    arm = jp.arms.ur5()
    fruit = np.array([[0.45, 0.25, 0.35], [-0.4, 0.35, 0.3], [0.0, -0.55, 0.45], [3.0, 0.0, 0.5]])
    scene = jp.scene.from_primitives(
        capsules=([[0.75, -0.6, 0.1], [-0.7, 0.7, 0.7]], [[0.75, 0.6, 0.9], [-0.7, -0.7, 0.7]], [0.03, 0.03]),
        spheres=([[0.2, -0.3, 0.9]], [0.12]),
        ground_z=-0.1,  # below the base sphere (radius 0.08 m at the origin)
        targets=fruit,
    )
    return arm, scene, fruit


def test_ik_goals_are_collision_free_and_on_target(orchard_case):
    arm, scene, fruit = orchard_case
    margin, standoff = 0.01, 0.05
    q, ok = ik(arm, scene, fruit, key=jax.random.key(7), n_seeds=8, standoff=standoff, margin=margin)
    q, ok = np.asarray(q), np.asarray(ok)
    assert q.shape == (4, 6) and ok.shape == (4,) and np.all(np.isfinite(q))
    assert np.all(ok[:3]) and not ok[3]  # the last one is 3 m away
    d = np.asarray(_clearance(arm, scene, jnp.asarray(q, jnp.float32)))
    assert np.all(d[ok] > margin)
    assert np.all(np.asarray(_within_limits(arm, jnp.asarray(q))))
    # Independent check of the task: tool at fruit − standoff·approach, tool z along the default approach.
    a = fruit - np.asarray(arm.T_world_base)[:3, 3]
    a[:, 2] = 0.0
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    np.testing.assert_allclose(np.asarray(default_approach(arm, jnp.asarray(fruit, jnp.float32))), a, atol=1e-6)
    pe, ae = _fk_errors(arm, jnp.asarray(q[:, None], jnp.float32), fruit - standoff * a, a)
    assert np.all(pe[ok, 0] < POS_TOL) and np.all(ae[ok, 0] < ANG_TOL)


def test_ik_batch_equals_loop_of_single_problems(orchard_case):
    arm, scene, fruit = orchard_case
    assert jp.ik is ik  # the public name of DESIGN §3
    key = jax.random.key(11)
    # One key for the batch: target i gets fold_in(key, i) (flat index) ...
    qb, okb = ik(arm, scene, fruit, key=key, n_seeds=8)
    # ... which is what passing those keys one per target (any batch shape) does.
    keys = jnp.stack([jax.random.fold_in(key, i) for i in range(len(fruit))]).reshape(2, 2)
    qk, okk = ik(arm, scene, fruit.reshape(2, 2, 3), key=keys, n_seeds=8)
    assert qk.shape == (2, 2, 6) and okk.shape == (2, 2)
    np.testing.assert_allclose(qk.reshape(-1, 6), qb, atol=1e-5)
    np.testing.assert_array_equal(okk.reshape(-1), okb)
    for i in range(len(fruit)):
        q1, ok1 = ik(arm, scene, fruit[i], key=jax.random.fold_in(key, i), n_seeds=8)
        assert q1.shape == (6,) and ok1.shape == ()
        # Bitwise: the solver pads seeds so each one runs through the same vectorised code (ik._PAD).
        np.testing.assert_array_equal(qb[i], q1)
        assert bool(okb[i]) == bool(ok1)


def test_select_nearest_skips_colliding_and_unconverged_candidates(ur5):
    cand = np.array([[0.1, 0, 0, 0, 0, 0], [0.2, 0, 0, 0, 0, 0], [0, -1.0, 1.0, 0, 0, 0], [2.0, -1.0, 1.0, 0, 0, 0]])
    tool = np.asarray(_tool_pose(ur5, jnp.asarray(cand, jnp.float32)))[0, :3, 3]
    scene = jp.scene.from_primitives(spheres=([tool], [0.05]))  # candidate 0 (the nearest) collides
    ok_mask = jnp.asarray([
        [True, False, True, True],  # 1 did not converge and 0 collides: the nearest valid one is 2
        [True, False, False, False],  # only the colliding one converged: none is valid
        [False, False, False, True],  # only 3, the farthest, qualifies (so 2 and 3 are free)
    ])
    q, ok = jax.jit(select_nearest)(ur5, scene, jnp.asarray(np.stack([cand] * 3), jnp.float32), ok_mask,
                                    jnp.zeros((3, 6)), 0.01)
    assert q.shape == (3, 6) and ok.tolist() == [True, False, True]
    np.testing.assert_allclose(q[0], cand[2])
    np.testing.assert_allclose(q[2], cand[3])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(fruit_xyz=np.zeros((4, 2))), "fruit_xyz"),
        (dict(fruit_xyz=np.array([0.4, np.nan, 0.3])), "fruit_xyz"),
        (dict(key=None), "key"),
        (dict(key=jax.random.split(jax.random.key(0), 3)), "key"),
        (dict(key=7), "key"),
        (dict(q_near=np.zeros(5)), "q_near"),
        (dict(approach=np.zeros(3)), "approach"),
        (dict(approach=np.ones((3, 3))), "approach"),
        (dict(standoff=np.inf), "standoff"),
        (dict(n_seeds=0), "n_seeds"),
        (dict(margin=np.nan), "margin"),
    ],
)
def test_ik_bad_inputs_raise(kwargs, match, orchard_case):
    arm, scene, _ = orchard_case
    args = dict(fruit_xyz=np.array([[0.4, 0.2, 0.3], [0.5, 0.0, 0.4]]), key=jax.random.key(0))
    args.update(kwargs)
    with pytest.raises(jp.InputError, match=match):
        ik(arm, scene, args.pop("fruit_xyz"), **args)


@pytest.mark.parametrize(
    "target, kwargs, match",
    [
        (np.zeros((3, 4)), {}, "target"),
        (np.array([0.4, 0.0, np.inf]), {}, "target"),
        (np.eye(4) * 2, {}, "rotation"),
        (np.eye(4), dict(approach=[0, 0, 1]), "approach"),
        (np.zeros(3), dict(key=None), "key"),
        (np.zeros(3), dict(q_seed=np.zeros((2, 4))), "q_seed"),
        (np.zeros(3), dict(pos_tol=0.0), "pos_tol"),
        (np.zeros(3), dict(max_iters=2.5), "max_iters"),
    ],
)
def test_solve_ik_bad_inputs_raise(target, kwargs, match, ur5):
    kwargs = dict(dict(key=jax.random.key(0)), **kwargs)
    with pytest.raises(jp.InputError, match=match):
        solve_ik(ur5, target, **kwargs)
    with pytest.raises(jp.InputError, match="arm"):
        solve_ik("ur5", np.zeros(3), key=jax.random.key(0))
