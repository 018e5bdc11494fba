"""Distance kernels against MuJoCo's mj_geomDistance; conservativeness of the JAX model vs MJCF."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import geometry as G

# MuJoCo's convex distance (GJK/EPA, libccd tolerances ~1e-6) vs our closed forms in float32.
DIST_TOL = 2e-4

_ROT = np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]])  # a proper rotation


def _probe_model(obstacle_scene):
    """MJCF with the scene's single obstacle and a mocap probe sphere of radius 0.05."""
    xml = jp.scenes.to_mjcf(obstacle_scene, None)
    probe = '<body name="probe" mocap="true"><geom name="probe" type="sphere" size="0.05" contype="1" conaffinity="2"/></body>'
    xml = xml.replace("  </worldbody>", "    " + probe + "\n  </worldbody>")
    m = mujoco.MjModel.from_xml_string(xml)
    return m, mujoco.MjData(m)


CASES = {
    "sphere": dict(spheres=([[0.1, 0.2, 0.3]], [0.15])),
    "capsule": dict(capsules=([[0.0, 0.0, 0.2]], [[0.3, 0.1, 0.4]], [0.06])),
    "box": dict(boxes=([[0.1, 0.0, 0.2]], [_ROT], [[0.2, 0.1, 0.05]])),
    "cylinder": dict(cylinders=([[0.0, 0.1, 0.2]], [_ROT], [0.08], [0.2])),
    "ellipsoid": dict(ellipsoids=([[0.0, 0.0, 0.2]], [_ROT], [[0.2, 0.08, 0.12]])),
}


@pytest.mark.parametrize("kind", list(CASES))
def test_kernels_match_mj_geomDistance(kind, rng):
    scene = jp.scenes.from_primitives(**CASES[kind])
    m, d = _probe_model(scene)
    g_obs = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{kind}_0")
    g_probe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe")
    center = np.array([0.08, 0.05, 0.25])  # all cases sit around here; sample a shell that straddles the surface
    pts = center + rng.uniform(-0.32, 0.32, size=(400, 3))
    col = sum(scene.capacity(k) for k in jp.scene.KINDS[: jp.scene.KINDS.index(kind)])  # the slots of the kinds before it
    ours = np.asarray(G.obstacle_distances(scene, jnp.asarray(pts[:, None], jnp.float32), jnp.array([0.05])))[:, 0, col]
    theirs = []
    for p in pts:
        d.mocap_pos[0] = p
        mujoco.mj_kinematics(m, d)
        theirs.append(mujoco.mj_geomDistance(m, d, g_probe, g_obs, 10.0, None))
    theirs = np.array(theirs)
    # Conservative everywhere: never more clearance than MuJoCo sees.
    assert np.all(ours <= theirs + DIST_TOL), np.max(ours - theirs)
    outside = theirs > 0.0
    assert outside.sum() > 50 and (~outside).sum() > 5, "the sample must hit both sides of the surface"
    if kind != "ellipsoid":  # exact kernels: equal outside (penetration depth conventions differ inside)
        np.testing.assert_allclose(ours[outside], theirs[outside], atol=DIST_TOL)
        assert np.all(ours[~outside] <= DIST_TOL)
    else:  # a lower bound that is still a useful one: for the probe's centre, at least a_min/a_max of the distance
        assert np.all((ours > 0) <= outside)
        r = 0.05
        assert np.all(ours[outside] + r >= (theirs[outside] + r) * (0.08 / 0.2) - DIST_TOL)


def test_ground_distance():
    scene = jp.scenes.from_primitives(ground_z=-0.25)
    c = jnp.array([[[0.3, 0.1, 0.0]], [[0.0, 0.0, -0.3]]])
    np.testing.assert_allclose(G.obstacle_distances(scene, c, jnp.array([0.05]))[:, 0, -1], [0.2, -0.1], atol=1e-6)


def _random_scene(rng):
    n = 4
    return jp.scenes.from_primitives(
        spheres=(rng.uniform([-0.7, -0.7, -0.2], [0.7, 0.7, 0.8], (n, 3)), rng.uniform(0.05, 0.15, n)),
        boxes=(rng.uniform(-0.7, 0.7, (2, 3)), [_ROT, np.eye(3)], rng.uniform(0.03, 0.12, (2, 3))),
        capsules=(rng.uniform(-0.7, 0.7, (2, 3)), rng.uniform(-0.7, 0.7, (2, 3)), rng.uniform(0.02, 0.06, 2)),
        cylinders=(rng.uniform(-0.7, 0.7, (2, 3)), [np.eye(3), _ROT], rng.uniform(0.03, 0.1, 2), rng.uniform(0.05, 0.2, 2)),
        ellipsoids=(rng.uniform(-0.7, 0.7, (2, 3)), [_ROT, np.eye(3)], rng.uniform(0.04, 0.15, (2, 3))),
        ground_z=-0.45,
    )


def _mujoco_contact_counts(arm, scene, q):
    """Native MuJoCo contact count (mj_forward on the exported MJCF) for each configuration of q [N, 6]."""
    m = mujoco.MjModel.from_xml_string(jp.scenes.to_mjcf(scene, arm))
    d = mujoco.MjData(m)
    out = []
    for qi in q:
        d.qpos[:6] = qi
        mujoco.mj_forward(m, d)
        out.append(d.ncon)
    return np.array(out)


@pytest.mark.parametrize("arm_name", ["ur5", "paper_arm"])
def test_free_in_jax_implies_free_in_mujoco(arm_name, rng):
    arm = getattr(jp.arms, arm_name)()
    scene = _random_scene(rng)
    q = rng.uniform(np.asarray(arm.lower), np.asarray(arm.upper), size=(400, 6))
    dj = np.asarray(jp.clearance(arm, scene, jnp.asarray(q, jnp.float32)))
    ncon = _mujoco_contact_counts(arm, scene, q)
    assert np.all(ncon[dj > 0] == 0), "a configuration free in JAX is in contact in MuJoCo"
    # The check is not vacuous: both free and colliding configurations occur, and deep JAX
    # penetrations of exact primitives are contacts in MuJoCo too.
    assert (dj > 0).sum() > 20 and (ncon > 0).sum() > 20
    assert np.all(ncon[dj < -0.02] > 0) or arm_name == "paper_arm"


def test_self_collision_matches_mujoco(ur5, rng):
    scene = jp.scenes.from_primitives()
    q = rng.uniform(-np.pi, np.pi, size=(400, 6))
    ds = np.asarray(jnp.min(G.self_distances(ur5, jp.kinematics.sphere_centers(ur5, jnp.asarray(q, jnp.float32))), -1))
    ncon = _mujoco_contact_counts(ur5, scene, q)
    assert np.all(ncon[ds > 1e-5] == 0) and np.all(ncon[ds < -1e-5] > 0)
    assert (ds < 0).sum() > 10, "random UR5 poses must include some self-collisions"


def test_self_pair_layouts_agree_in_value_and_gradient(ur5, rng):
    """self_distances picks its gather layout per backend (CPU: per coordinate, else rows): both give
    the same distances and gradients, so a GPU run plans what the CPU tests check."""
    c = jp.kinematics.sphere_centers(ur5, jnp.asarray(rng.uniform(-3, 3, (64, 6)), jnp.float32))
    i, j = ur5.self_pair[:, 0], ur5.self_pair[:, 1]
    rows = jax.jit(G._pair_norms_rows)(c, i, j)
    coords = jax.jit(G._pair_norms_coords)(c, i, j)
    np.testing.assert_allclose(rows, coords, rtol=1e-6, atol=1e-7)
    r = ur5.sphere_radius[i] + ur5.sphere_radius[j]
    np.testing.assert_allclose(G.self_distances(ur5, c), coords - r[None], rtol=1e-6, atol=1e-7)
    g_rows, g_coords = (jax.grad(lambda c, f=f: jnp.sum(jnp.sin(f(c, i, j))))(c)
                        for f in (G._pair_norms_rows, G._pair_norms_coords))
    np.testing.assert_allclose(g_rows, g_coords, rtol=1e-5, atol=1e-6)
    assert float(jnp.max(jnp.abs(g_rows))) > 0.1


def test_contact_tests_agree_with_the_minimum_distances(ur5, rng):
    """is_free's yes/no tests (obstacle_contact, self_contact) answer what the minimum distances say,
    for every primitive kind, per-configuration margins and scenes batched under vmap."""
    scenes = [_random_scene(rng) for _ in range(3)]
    q = jnp.asarray(rng.uniform(-3, 3, (3, 300, 6)), jnp.float32)
    margin = jnp.asarray(rng.uniform(0.0, 0.05, (3, 300)), jnp.float32)
    r = ur5.sphere_radius

    def both(s, qq, m):
        c = jp.kinematics.sphere_centers(ur5, qq)
        d_obs = jnp.min(G.nearest_obstacle_distances(s, c, r), -1)
        d_self = jnp.min(G.self_distances(ur5, c), -1)
        reference = G.within_limits(ur5, qq) & (d_obs > m) & (d_self > 0.0)
        return G.obstacle_contact(s, c, r, m), d_obs <= m, G.self_contact(ur5, c), d_self <= 0.0, G.is_free(ur5, s, qq, m), reference

    looped = [jax.jit(both)(s, q[i], margin[i]) for i, s in enumerate(scenes)]
    batched = jax.jit(jax.vmap(both))(jp.scenes.stack(scenes), q, margin)
    for i, (obs, obs_ref, slf, slf_ref, free, free_ref) in enumerate(looped):
        np.testing.assert_array_equal(obs, obs_ref)
        np.testing.assert_array_equal(slf, slf_ref)
        np.testing.assert_array_equal(free, free_ref)
        for a, b in zip(batched, (obs, obs_ref, slf, slf_ref, free, free_ref)):
            np.testing.assert_array_equal(a[i], b)
    obs, _, slf, _, free, _ = (np.concatenate([x[k] for x in looped]) for k in range(6))
    assert 50 < obs.sum() < 850 and 20 < slf.sum() < 880 and 20 < free.sum(), "both answers must occur"
    # An arm without self-collision pairs never self-collides.
    no_pairs = ur5.replace(self_pair=jnp.zeros((0, 2), jnp.int32))
    assert not np.any(G.self_contact(no_pairs, jp.kinematics.sphere_centers(no_pairs, q[0])))


def test_root_free_contact_tests_answer_as_the_distances_per_kind(rng):
    """obstacle_contact's comparisons (squared distances against squared thresholds, inverse semi-axes)
    answer ``distance <= t`` as the signed distances do, for every kind, for points outside and inside
    each primitive and for thresholds of either sign (a negative one asks for a penetration that deep),
    away from float32 rounding of the boundary."""
    scene = _random_scene(rng)
    pts = jnp.asarray(rng.uniform([-0.9, -0.9, -0.6], [0.9, 0.9, 1.0], (20000, 3)), jnp.float32)
    # pull some points into each primitive's interior, so the inside branches are exercised
    anchors = np.concatenate([np.asarray(scene.sphere_center), np.asarray(scene.box_center), np.asarray(scene.capsule_a),
                              np.asarray(scene.cylinder_center), np.asarray(scene.ellipsoid_center)])
    near = anchors[rng.integers(0, len(anchors), 6000)] + rng.normal(0.0, 0.04, (6000, 3))
    centers = jnp.concatenate([pts, jnp.asarray(near, jnp.float32)])[None]  # [1, P, 3]: P "spheres" of one configuration
    for t0 in (0.03, 0.0, -0.01, -0.04):
        t = jnp.full((1, centers.shape[1], 1), t0, jnp.float32)
        hits = G._contact_columns(scene, centers, t)
        dists = G._distance_columns(scene, centers)
        assert len(hits) == len(dists) == 6
        for (hit, m_h), (d, m_d) in zip(hits, dists):
            np.testing.assert_array_equal(m_h, m_d)
            clear = np.abs(np.asarray(d) - t0) > 1e-5
            np.testing.assert_array_equal(np.asarray(hit)[clear], (np.asarray(d) <= t0)[clear])
            if t0 == -0.01:  # (every primitive is thicker than 2 cm)
                assert np.asarray(hit).any(), "an inside point at that depth must occur for every kind"


def test_self_contact_rectangles_hold_every_pair(ur5, rng):
    """``arm.self_blocks`` (derived from any pair list: spheres in any order, pairs either way round)
    hold every pair, and self_contact over them answers what the pair distances say; an arm rebuilt
    from traced pairs has no rectangles and tests the whole table, with the same answers."""
    perm = rng.permutation(ur5.n_spheres)  # spheres no longer listed link by link
    new_index = np.argsort(perm)
    pairs = new_index[np.asarray(ur5.self_pair)]
    flip = rng.random(len(pairs)) < 0.5
    pairs[flip] = pairs[flip, ::-1]
    arm = ur5.replace(
        sphere_center=ur5.sphere_center[perm], sphere_radius=ur5.sphere_radius[perm], sphere_link=ur5.sphere_link[perm],
        self_pair=jnp.asarray(pairs, jnp.int32),
    )
    for a in (ur5, arm):
        table = np.zeros((a.n_spheres, a.n_spheres), bool)
        for r0, r1, c0, c1 in a.self_blocks:
            table[r0:r1, c0:c1] = True
        p = np.asarray(a.self_pair)
        assert table[p.min(1), p.max(1)].all()
    assert sum((r1 - r0) * (c1 - c0) for r0, r1, c0, c1 in ur5.self_blocks) < ur5.n_spheres**2 / 2
    c = jp.kinematics.sphere_centers(arm, jnp.asarray(rng.uniform(-3, 3, (400, 6)), jnp.float32))
    expected = np.asarray(jnp.min(G.self_distances(arm, c), -1) <= 0.0)
    assert 20 < expected.sum() < 380, "both answers must occur"
    np.testing.assert_array_equal(G.self_contact(arm, c), expected)
    traced = jax.jit(lambda p, c: (G.self_contact(arm.replace(self_pair=p), c), arm.replace(self_pair=p).self_blocks is None))
    whole, no_blocks = traced(arm.self_pair, c)
    assert no_blocks
    np.testing.assert_array_equal(whole, expected)
    S = arm.n_spheres
    np.testing.assert_array_equal(G.self_contact(arm.replace(self_blocks=((0, S, 0, S),)), c), expected)
    with pytest.raises(jp.RobotModelError, match="leave out the self pair"):
        arm.replace(self_blocks=arm.self_blocks[:-1])
    for bad in ([(0, S, 0)], [(0, S, -1, S)], ["rows"]):
        with pytest.raises(jp.RobotModelError, match="must be rectangles"):
            arm.replace(self_blocks=bad)
    assert arm.replace(self_blocks=[[0, S, 0, S]]).self_blocks == ((0, S, 0, S),)  # lists become hashable tuples


def test_link_clearance_and_vmap_over_scenes(ur5, rng):
    scenes = [_random_scene(rng) for _ in range(3)]
    batch = jp.scenes.stack(scenes)
    q = jnp.asarray(rng.uniform(-3, 3, (3, 32, 6)), jnp.float32)
    dv = jax.jit(jax.vmap(lambda s, qq: G.link_clearance(ur5, s, qq)))(batch, q)
    single = jax.jit(lambda s, qq: (G.link_clearance(ur5, s, qq), G.sphere_clearance(ur5, s, qq)))
    for i, s in enumerate(scenes):
        dl, ds = single(s, q[i])
        np.testing.assert_allclose(dv[i], dl, atol=1e-6)
        np.testing.assert_allclose(jnp.min(dl, -1), jnp.min(ds, -1), atol=1e-6)


def test_clearance_gradient_is_finite_and_matches_fd(ur5, rng):
    scene = _random_scene(rng)
    with jax.enable_x64(True):
        q0 = jnp.asarray(rng.uniform(-2, 2, 6), jnp.float64)
        f = jax.jit(lambda q: jp.clearance(ur5, scene, q))
        g = jax.grad(f)(q0)
        eps = 1e-6
        fd = np.array([(f(q0.at[k].add(eps)) - f(q0.at[k].add(-eps))) / (2 * eps) for k in range(6)])
        np.testing.assert_allclose(g, fd, atol=1e-5)
    assert np.all(np.isfinite(jax.grad(lambda p: G.point_sphere(p, jnp.zeros(3), 0.1))(jnp.zeros(3))))


def test_link_clearance_gradient_matches_finite_differences(ur5, rng):
    """The analytic ∇_q of each link's clearance (nearest sphere's normal through the joint axes) is
    the finite-difference slope of :func:`link_clearance` against every primitive kind and the ground,
    broadcasts over leading axes, and a link without spheres reads FAR with a zero row."""
    scene = _random_scene(rng)
    with jax.enable_x64(True):
        q = jnp.asarray(rng.uniform(-2, 2, (3, 2, 6)), jnp.float64)
        d, J = jax.jit(lambda x: G.link_clearance_gradient(ur5, scene, x))(q)
        assert d.shape == (3, 2, 7) and J.shape == (3, 2, 7, 6)
        f = jax.jit(lambda x: G.link_clearance(ur5, scene, x))
        np.testing.assert_allclose(d, f(q), atol=1e-12)
        eps = 1e-6
        fd = np.stack([(f(q.at[..., k].add(eps)) - f(q.at[..., k].add(-eps))) / (2 * eps) for k in range(6)], -1)
        np.testing.assert_allclose(J, fd, atol=1e-6)
        assert np.abs(fd).max() > 0.1 and np.all(J[..., 0, :] == 0)  # the base never moves
        bare = ur5.replace(sphere_link=jnp.where(ur5.sphere_link == 3, 4, ur5.sphere_link))  # link 3's spheres moved to link 4
        d3, J3 = G.link_clearance_gradient(bare, scene, q[0, 0])
        assert float(d3[3]) == G.FAR and np.all(J3[3] == 0)


def test_a_kind_without_slots_reads_as_masked_slots(ur5, rng):
    """A scene keeps no slot for a kind it lacks (so the checks compile no kernel for it); the empty
    scene keeps one masked sphere slot. Every distance and answer equals that of the same scene with
    masked slots of every kind."""
    lean = jp.scenes.from_primitives(spheres=([[0.45, -0.2, 0.3], [0.3, 0.3, 0.5]], [0.12, 0.1]),
                                     boxes=([[0.5, 0.0, -0.05]], None, [[0.4, 0.6, 0.04]]), ground_z=-0.5)
    assert {k: lean.capacity(k) for k in jp.scene.KINDS} == dict(sphere=2, capsule=0, box=1, cylinder=0, ellipsoid=0)
    empty = jp.scenes.from_primitives()
    assert empty.capacity("sphere") == 1 and empty.count("sphere") == 0
    q = jnp.asarray(rng.uniform(-3, 3, (256, 6)), jnp.float32)
    for s in (lean, empty):
        full = jp.scenes.pad(s, {k: 2 for k in jp.scene.KINDS})
        n = G.n_obstacle_slots(s)
        cols = np.asarray(G.obstacle_distances(full, jp.kinematics.sphere_centers(ur5, q), ur5.sphere_radius))
        # the lean scene's columns are each kind's first slots in the padded one, then the ground
        real = np.concatenate([np.arange(2) < s.capacity(k) for k in jp.scene.KINDS] + [np.ones(1, bool)])
        assert int(real.sum()) == n
        np.testing.assert_array_equal(np.asarray(G.obstacle_distances(s, jp.kinematics.sphere_centers(ur5, q), ur5.sphere_radius)), cols[..., real])
        for f in (jp.clearance, lambda a, sc, x: G.is_free(a, sc, x, 0.02), G.link_clearance_gradient):
            jax.tree.map(np.testing.assert_array_equal, f(ur5, s, q), f(ur5, full, q))
        # the broad phase's table with every slot kept: the kernels of the scene's own kinds only give the same distances
        c = jp.kinematics.sphere_centers(ur5, q)
        r = ur5.sphere_radius
        near = G.near_obstacles(s, c[0], jnp.ones(c.shape[-2]), 100.0, n)
        want = np.asarray(G.nearest_obstacle_distances(s, c, r))
        np.testing.assert_array_equal(np.asarray(G.near_distances(near, c, r, G.present_kinds(s))), want)
        np.testing.assert_array_equal(np.asarray(G.near_distances(near, c, r)), want)
    assert G.present_kinds(lean) == (0, 2) and G.present_kinds(empty) == (0,)
