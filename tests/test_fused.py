"""jaxplan.fused.is_free (the one-kernel collision test) answers as jaxplan.is_free and as MuJoCo.

On the CPU the kernel runs in Pallas' interpreter: the same kernel body, so these tests check its
arithmetic (FK unrolled on arm constants, the no-square-root contact tests, the tables, the block
padding); the GPU's Triton build of it is measured, and compared with ``is_free`` on 2^20
configurations, by ``experiments/01_collision_throughput.py --checks is_fused``.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_geometry import _mujoco_contact_counts, _random_scene

import jaxplan as jp
from jaxplan import fused
from jaxplan import geometry as G


def _moved_base(arm):
    """The arm with its base moved and turned (the kernel works about the base's origin)."""
    c, s = np.cos(0.7), np.sin(0.7)
    T = np.array([[c, -s, 0.0, 0.3], [s, c, 0.0, -0.2], [0.0, 0.0, 1.0, 0.1], [0.0, 0.0, 0.0, 1.0]])
    return arm.replace(T_world_base=jnp.asarray(T @ np.asarray(arm.T_world_base), jnp.float32))


def _distances(arm, scene, q):
    c = jp.kinematics.sphere_centers(arm, q)
    return (np.asarray(jnp.min(G.nearest_obstacle_distances(scene, c, arm.sphere_radius), -1)),
            np.asarray(jnp.min(G.self_distances(arm, c), -1)))


def test_agrees_with_is_free_and_mujoco_on_every_kind(ur5, rng):
    """Random configurations (some outside the limits) against every primitive kind and the ground,
    margins 0 and 0.03 m: the answers of ``is_free`` wherever the distances are not within 1e-5 m of
    the threshold, and none free that MuJoCo finds in contact."""
    arm = _moved_base(ur5)
    scene = _random_scene(rng)
    lo, hi = np.asarray(arm.lower), np.asarray(arm.upper)
    q = rng.uniform(lo - 0.3, hi + 0.3, (700, 6)).astype(np.float32)  # 700: five blocks, the last part-filled
    check = jax.jit(lambda s, q, m: fused.is_free(arm, s, q, m))
    d_obs, d_self = _distances(arm, scene, q)
    for m in (0.0, 0.03):
        got, want = np.asarray(check(scene, q, m)), np.asarray(jp.is_free(arm, scene, q, m))
        clear = (np.abs(d_obs - m) > 1e-5) & (np.abs(d_self) > 1e-5)
        np.testing.assert_array_equal(got[clear], want[clear])
        assert got.shape == (700,) and clear.mean() > 0.99
    within = np.all((q >= lo) & (q <= hi), -1)
    # Every cause occurs: out of the limits, obstacle contact only, self-contact only, and free.
    assert (~within).sum() > 20 and (within & (d_obs <= 0) & (d_self > 0)).sum() > 20
    assert (within & (d_obs > 0) & (d_self <= 0)).sum() > 5 and got.sum() > 20
    free = np.where(np.asarray(check(scene, q, 0.0)))[0][:60]
    assert np.all(_mujoco_contact_counts(arm, scene, q[free]) == 0), "free in the kernel, in contact in MuJoCo"


def test_contact_threshold_is_the_margin(ur5):
    """An obstacle sphere 0.2 mm beyond radius + margin of the tool's sphere is clear; 0.2 mm inside, hit."""
    q = jnp.asarray([0.3, -1.2, 1.4, -0.4, 1.2, 0.2], jnp.float32)
    c = np.asarray(jp.kinematics.sphere_centers(ur5, q))
    k = int(np.argmax(np.linalg.norm(c - c.mean(0), axis=-1)))  # the sphere farthest out
    out = (c[k] - c.mean(0)) / np.linalg.norm(c[k] - c.mean(0))
    R, m = 0.05, 0.01
    for gap, free in ((2e-4, True), (-2e-4, False)):
        centre = c[k] + out * (float(ur5.sphere_radius[k]) + R + m + gap)
        scene = jp.scenes.from_primitives(spheres=([centre], [R]))
        assert bool(jp.is_free(ur5, scene, q, m)) == free
        assert bool(fused.is_free(ur5, scene, q, m)) == free


def test_shapes_and_a_scene_without_obstacles(ur5, rng):
    """Any leading shape (one configuration, [2, 3]); no obstacles and no ground: limits and self-contact only."""
    scene = jp.scenes.from_primitives()
    q = rng.uniform(-3.3, 3.3, (2, 3, 6)).astype(np.float32)
    got = fused.is_free(ur5, scene, q)
    assert got.shape == (2, 3) and got.dtype == jnp.bool_
    np.testing.assert_array_equal(got, jp.is_free(ur5, scene, q))
    assert fused.is_free(ur5, scene, q[0, 0]).shape == ()
    many = rng.uniform(-3.0, 3.0, (200, 6)).astype(np.float32)
    _, d_self = _distances(ur5, scene, many)
    got, want = np.asarray(fused.is_free(ur5, scene, many)), np.asarray(jp.is_free(ur5, scene, many))
    np.testing.assert_array_equal(got[np.abs(d_self) > 1e-5], want[np.abs(d_self) > 1e-5])
    assert 10 < got.sum() < 190  # self-contacts occur


def test_bad_input_is_named(ur5):
    scene = jp.scenes.from_primitives(spheres=([[0.5, 0.0, 0.3]], [0.1]))
    q = jnp.zeros((4, 6))
    with pytest.raises(jp.InputError, match=r"q must be \[\.\.\., 6\]"):
        fused.is_free(ur5, scene, jnp.zeros((4, 5)))
    with pytest.raises(jp.InputError, match="margin must be"):
        fused.is_free(ur5, scene, q, -0.01)
    with pytest.raises(jp.InputError, match="block must be a power of two"):
        fused.is_free(ur5, scene, q, block=100)
    with pytest.raises(jp.InputError, match="one scene; got a batch of 2"):
        fused.is_free(ur5, jp.scenes.stack([scene, scene]), q)
    with pytest.raises(jp.InputError, match="arm must be concrete"):
        jax.jit(lambda a: fused.is_free(a, scene, q))(ur5)
    with pytest.raises(jp.ConfigError, match="collision must be one of"):
        jp.PlannerConfig(collision="triton")


def test_an_arm_carrying_its_kernel_runs_it_also_when_traced(ur5, rng):
    """``fused.with_kernel``: ``jaxplan.is_free`` of that arm runs the kernel (a pallas_call) for calls of
    at least ``MIN_ROWS`` configurations, also with the arm a jit argument; the answers are the XLA
    test's; new arrays drop the kernel."""
    arm = fused.with_kernel(ur5)
    scene = jp.scenes.from_primitives(spheres=([[0.4, 0.1, 0.3], [-0.2, 0.4, 0.5]], [0.1, 0.15]), ground_z=-0.2)
    q = jnp.asarray(rng.uniform(-3.0, 3.0, (300, 6)), jnp.float32)
    check = lambda a, q: jp.is_free(a, scene, q, 0.01)
    assert "pallas_call" in str(jax.make_jaxpr(check)(arm, q)) and "pallas_call" not in str(jax.make_jaxpr(check)(ur5, q))
    assert "pallas_call" not in str(jax.make_jaxpr(check)(arm, q[: fused.MIN_ROWS - 1]))  # a small call runs XLA's test
    d_obs, d_self = _distances(ur5, scene, q)
    clear = (np.abs(d_obs - 0.01) > 1e-5) & (np.abs(d_self) > 1e-5)
    got, want = np.asarray(jax.jit(check)(arm, q)), np.asarray(check(ur5, q))
    np.testing.assert_array_equal(got[clear], want[clear])
    assert 20 < want.sum() < 280
    assert fused.with_kernel(ur5).collision_kernel == arm.collision_kernel
    assert fused.with_kernel(jp.arms.paper_arm()).collision_kernel != arm.collision_kernel
    assert arm.replace(lower=arm.lower - 0.1).collision_kernel is None and arm.replace(name="x").collision_kernel is not None


@pytest.mark.slow
def test_planner_with_the_fused_test_plans_the_same_paths(ur5):
    """``PlannerConfig(collision="fused")``: every stage's is_free through the kernel (here Pallas'
    interpreter); four table-top problems get the same paths, stages and statuses as with XLA's test."""
    import dataclasses

    scene, pr, _ = jp.scenes.tabletop_set(2, 6, n_per_scene=2, seed=0, arm=ur5)
    res = {c: jp.plan_batch(ur5, scene, pr.q_start, pr.q_goal, key=jax.random.PRNGKey(0),
                            config=dataclasses.replace(jp.PlannerConfig(), collision=c)) for c in ("xla", "fused")}
    a, b = res["xla"], res["fused"]
    assert a.success.all()
    for f in ("status", "n_waypoints"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    np.testing.assert_array_equal(a.stats["stage"], b.stats["stage"])
    np.testing.assert_allclose(a.path, b.path, atol=1e-5)


def test_the_planner_picks_the_kernel_on_gpus_only():
    """``collision="auto"`` (the default) runs the kernel where the planner's devices are GPUs."""
    from jaxplan import batch

    on_gpu = jax.devices()[0].platform == "gpu"
    assert batch.fused_collision(jp.PlannerConfig()) == on_gpu
    assert batch.fused_collision(jp.PlannerConfig(collision="fused")) and not batch.fused_collision(jp.PlannerConfig(collision="xla"))
    mesh = jax.sharding.Mesh(np.array(jax.devices("cpu")[:1]), ("batch",))
    assert not batch.fused_collision(jp.PlannerConfig(), mesh)


def test_vmap_over_scenes_equals_a_loop(ur5, rng):
    """One scene, configurations and margin per problem under vmap (the planner's stages): each row is
    the call on that problem alone."""
    # Different obstacle counts in one common capacity: each program loops over its own scene's slots.
    scenes = [jp.scenes.pad(jp.scenes.from_primitives(spheres=(rng.uniform(-0.6, 0.6, (k, 3)), rng.uniform(0.05, 0.1, k)), ground_z=-0.3),
                            {"sphere": 7}) for k in (5, 2, 7)]
    q = jnp.asarray(rng.uniform(-3.0, 3.0, (3, 50, 6)), jnp.float32)
    m = jnp.asarray([0.0, 0.01, 0.02], jnp.float32)
    got = jax.jit(jax.vmap(lambda s, q, m: fused.is_free(ur5, s, q, m)))(jp.scenes.stack(scenes), q, m)
    for i, s in enumerate(scenes):
        np.testing.assert_array_equal(got[i], fused.is_free(ur5, s, q[i], m[i]))
    assert 10 < int(got.sum()) < 140


def test_nested_and_partial_vmaps_equal_a_loop(ur5, rng):
    """A vmap over problems of a vmap over row groups, a vmap over configurations alone (one scene for
    all) and a vmap over margins alone each answer as the calls one at a time; a vmap over no problems
    launches nothing."""
    scenes = [jp.scenes.from_primitives(spheres=(rng.uniform(-0.6, 0.6, (4, 3)), rng.uniform(0.08, 0.14, 4)), ground_z=-0.3)
              for _ in range(2)]
    S = jp.scenes.stack(scenes)
    q = jnp.asarray(rng.uniform(-3.0, 3.0, (2, 3, 37, 6)), jnp.float32)
    one = lambda s, q, m: fused.is_free(ur5, s, q, m)
    nested = jax.jit(jax.vmap(jax.vmap(one, (None, 0, None)), (0, 0, None)))(S, q, 0.01)
    q_only = jax.jit(jax.vmap(one, (None, 0, None)))(scenes[1], q[1], 0.01)
    m = jnp.asarray([0.0, 0.05, 0.1], jnp.float32)
    m_only = jax.jit(jax.vmap(one, (None, None, 0)))(scenes[0], q[0, 0], m)
    alone = jax.jit(one)  # one compile serves every single call below (same shapes)
    for i in range(2):
        for j in range(3):
            np.testing.assert_array_equal(nested[i, j], alone(scenes[i], q[i, j], 0.01))
    for j in range(3):
        np.testing.assert_array_equal(q_only[j], alone(scenes[1], q[1, j], 0.01))
        np.testing.assert_array_equal(m_only[j], alone(scenes[0], q[0, 0], m[j]))
    assert 10 < int(nested.sum()) < 200 and int(m_only[0].sum()) > int(m_only[2].sum())
    empty = jax.tree.map(lambda x: x[:0], S)  # a vmap over no problems launches nothing
    assert jax.vmap(one, (0, 0, None))(empty, q[:0, 0], 0.01).shape == (0, 37)
    outer_empty = jax.vmap(jax.vmap(one, (None, 0, None)), (0, 0, None))(empty, q[:0], 0.01)  # an empty axis outside a full one
    assert outer_empty.shape == (0, 3, 37)
    assert jax.vmap(jax.vmap(one, (None, 0, None)), (None, 1, None))(scenes[0], q[:, :0], 0.01).shape == (0, 2, 37)


def test_gradients_pass_through_a_mask_the_kernel_computes(ur5, rng):
    """A loss masked by the kernel's answer differentiates (grad, jvp, vmap of grad) as the same loss
    masked by XLA's test: the yes/no answer carries no tangent, the masked terms do."""
    arm = fused.with_kernel(ur5)
    scene = jp.scenes.from_primitives(spheres=([[0.4, 0.1, 0.3], [-0.2, 0.4, 0.5]], [0.1, 0.15]), ground_z=-0.2)
    q = jnp.asarray(rng.uniform(-3.0, 3.0, (2, 64, 6)), jnp.float32)
    loss = lambda a, q: jnp.sum(jnp.where(jp.is_free(a, scene, q, 0.01)[..., None], jnp.sin(q), 0.0))
    g_kernel, g_xla = jax.grad(loss, 1)(arm, q[0]), jax.grad(loss, 1)(ur5, q[0])
    np.testing.assert_allclose(g_kernel, g_xla, atol=1e-6)
    assert 0 < int(np.sum(np.any(np.asarray(g_xla) != 0, -1))) < 64  # some rows free, some not
    np.testing.assert_allclose(jax.jvp(lambda q: loss(arm, q), (q[0],), (q[1],))[1],
                               jax.jvp(lambda q: loss(ur5, q), (q[0],), (q[1],))[1], rtol=1e-5)
    np.testing.assert_allclose(jax.vmap(jax.grad(loss, 1), (None, 0))(arm, q), jax.vmap(jax.grad(loss, 1), (None, 0))(ur5, q), atol=1e-6)


def test_the_kernel_reads_a_tensor_only_for_joint_angles_and_flags(ur5):
    """Lowered for a GPU (here, without one): the kernel's Triton IR loads one block-shaped tensor a
    joint and stores the flags, and reads the scene and margin as scalars. Triton's coalescing pass,
    most of the kernel's compile time, grows with the tensor loads: a form that read the scene per row
    (16 tensor memory operations against 8) compiled ~1.9x longer (session 37)."""
    scene = jp.scenes.from_primitives(spheres=([[0.4, 0.1, 0.3], [-0.2, 0.4, 0.5]], [0.1, 0.15]), ground_z=-0.2,
                                      capsules=([[0.0, 0.5, 0.2]], [[0.3, 0.5, 0.2]], [0.05]))
    seen = fused.triton_ir(jax.vmap(lambda s, q: fused.is_free(ur5, s, q, 0.01, interpret=False)),
                           jp.scenes.stack([scene] * 2), jnp.zeros((2, 300, 6)))
    assert len(seen) == 1
    tensor_loads = [ln for ln in seen[0].splitlines() if "tt.load" in ln and ": tensor<" in ln]
    scalar_loads = [ln for ln in seen[0].splitlines() if "tt.load" in ln and ": !tt.ptr" in ln]
    stores = [ln for ln in seen[0].splitlines() if "tt.store" in ln]
    assert len(tensor_loads) <= ur5.n_joints + 1 and len(stores) == 1  # the joints (and the flags' swap)
    assert len(scalar_loads) > 10  # the obstacle tables, the ground and the margin


def test_a_padded_scene_with_holes_answers_as_is_free(ur5, rng):
    """The kernel loops over each kind's capacity (not its tables' power-of-two padding): a scene padded
    to a larger capacity, with an inactive slot before its last obstacle, answers as ``is_free``, and
    the obstacle in the last slot still counts."""
    k = 6
    base = jp.scenes.from_primitives(spheres=(rng.uniform(-0.6, 0.6, (k, 3)), rng.uniform(0.08, 0.14, k)),
                                     boxes=(rng.uniform(-0.6, 0.6, (2, 3)), [np.eye(3)] * 2, rng.uniform(0.05, 0.1, (2, 3))))
    scene = jp.scenes.pad(base, {"sphere": 13, "box": 5})
    scene = scene.replace(sphere_mask=jnp.asarray(scene.sphere_mask).at[2].set(False))
    q = jnp.asarray(rng.uniform(np.asarray(ur5.lower), np.asarray(ur5.upper), (600, 6)), jnp.float32)
    got = np.asarray(fused.is_free(ur5, scene, q, 0.01))
    np.testing.assert_array_equal(got, np.asarray(jp.is_free(ur5, scene, q, 0.01)))
    # The last slot's sphere alone decides some configurations: without it they are free.
    last_off = scene.replace(sphere_mask=jnp.asarray(scene.sphere_mask).at[k - 1].set(False))
    assert (np.asarray(fused.is_free(ur5, last_off, q, 0.01)) & ~got).sum() > 0


def test_self_pairs_in_any_order_and_orientation(ur5, rng):
    """The kernel groups the self pairs by their first sphere and reduces each group as one maximum: the
    same pairs shuffled, half of them written (j, i), answer as ``is_free`` of the arm as given, and a
    single pair that is in contact still counts."""
    pairs = np.asarray(ur5.self_pair)
    mixed = pairs[rng.permutation(len(pairs))]
    mixed[::2] = mixed[::2, ::-1]
    arm = ur5.replace(self_pair=jnp.asarray(mixed))
    scene = jp.scenes.from_primitives()
    q = rng.uniform(np.asarray(ur5.lower), np.asarray(ur5.upper), (400, 6)).astype(np.float32)
    got, want = np.asarray(fused.is_free(arm, scene, q)), np.asarray(jp.is_free(ur5, scene, q))
    d_self = _distances(ur5, scene, q)[1]
    clear = np.abs(d_self) > 1e-5
    np.testing.assert_array_equal(got[clear], want[clear])
    assert 20 < int(got.sum()) < 380  # both answers occur
    # One pair alone: the arm whose only self pair is the one in contact flags exactly those configurations.
    c = np.asarray(jp.kinematics.sphere_centers(ur5, q))
    r = np.asarray(ur5.sphere_radius)
    i, j = pairs[int(np.argmax([np.sum(np.linalg.norm(c[:, a] - c[:, b], axis=-1) < r[a] + r[b]) for a, b in pairs]))]
    one = ur5.replace(self_pair=jnp.asarray([[j, i]]))
    touch = np.linalg.norm(c[:, i] - c[:, j], axis=-1) - r[i] - r[j]
    sure = np.abs(touch) > 1e-5
    np.testing.assert_array_equal(np.asarray(fused.is_free(one, scene, q))[sure], (touch > 0)[sure])
