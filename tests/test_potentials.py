"""The potentials of eq. 6–12: values, gradients against finite differences, edge cases, batching."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import potentials as P


def test_attractive_and_classic_values():
    np.testing.assert_allclose(P.attractive_potential(jnp.array(0.3), 2.0), 0.5 * 2.0 * 0.09, rtol=1e-6)
    d0 = 0.2
    d = jnp.array([0.05, 0.1, 0.2, 0.3])
    want = [0.5 * 1.5 * (1 / 0.05 - 1 / d0) ** 2, 0.5 * 1.5 * (1 / 0.1 - 1 / d0) ** 2, 0.0, 0.0]
    np.testing.assert_allclose(P.classic_repulsive_potential(d, 1.5, d0), want, rtol=1e-5)


def test_improved_repulsive_bands_as_printed():
    d0, kr, dg = 0.2, 0.7, 0.4
    d = jnp.array([0.05, 0.1, 0.15, 0.2, 0.25])
    inner = lambda x: 0.5 * kr * (dg / x - dg / d0) ** 2  # noqa: E731  (0 <= d <= d0/2)
    outer = lambda x: 0.5 * kr * (dg / x - 1 / d0) ** 2  # noqa: E731  (d0/2 < d <= d0)
    want = [inner(0.05), inner(0.1), outer(0.15), outer(0.2), 0.0]
    np.testing.assert_allclose(P.improved_repulsive_potential(d, jnp.full(5, dg), kr, d0), want, rtol=1e-5)


@pytest.mark.parametrize("fn", ["classic", "improved"])
def test_no_nan_at_edges_and_zero_distance(fn):
    d0 = 0.2
    d = jnp.array([-0.05, 0.0, 1e-9, 0.1, 0.2, 0.2 + 1e-7])
    if fn == "classic":
        f = lambda x: jnp.sum(P.classic_repulsive_potential(x, 1.0, d0))  # noqa: E731
    else:
        f = lambda x: jnp.sum(P.improved_repulsive_potential(x, jnp.full(6, 0.3), 1.0, d0))  # noqa: E731
    v, g = jax.value_and_grad(f)(d)
    assert np.isfinite(v) and np.all(np.isfinite(g))
    # Below d_min (contact, penetration) the potential is flat and large: zero gradient.
    np.testing.assert_array_equal(g[:3], 0.0)


def _scene():
    return jp.scenes.from_primitives(
        spheres=([[0.35, -0.25, 0.35], [-0.3, 0.3, 0.5]], [0.08, 0.1]),
        boxes=([[0.0, 0.45, 0.1]], None, [[0.1, 0.05, 0.1]]),
        ground_z=-0.5,
    )


@pytest.mark.parametrize("repulsive", ["classic", "improved"])
def test_potential_gradient_matches_finite_differences(ur5, repulsive):
    scene = _scene()
    rng = np.random.default_rng(3)
    with jax.enable_x64(True):
        params = jp.APFParams(k_r=0.01, d0=0.3)
        qg = jnp.array([0.5, -1.0, 1.2, -1.0, -1.5, 0.3], jnp.float64)
        q0 = jnp.asarray(rng.uniform(-2, 2, (30, 6)), jnp.float64)
        f = lambda q: jp.potential(ur5, scene, q, qg, params, repulsive)  # noqa: E731
        eps = 1e-6
        E = eps * jnp.eye(6)
        g = jax.jit(jax.vmap(jax.grad(f)))(q0)
        fd = jax.jit(jax.vmap(lambda q: (f(q[None] + E) - f(q[None] - E)) / (2 * eps)))(q0)
        # Keep points farther than a finite-difference step from a band edge or contact (the field jumps there).
        dl = np.asarray(jp.link_clearance(ur5, scene, q0))[:, 1:]
        ok = ~np.any((dl < 0.01) | (np.abs(dl - 0.3) < 0.01) | (np.abs(dl - 0.15) < 0.01), axis=1)
        assert ok.sum() >= 5
        np.testing.assert_allclose(g[ok], fd[ok], rtol=1e-4, atol=1e-6)


def test_gradient_wrt_params_matches_fd(ur5):
    scene = _scene()
    q = jnp.array([0.2, -0.8, 1.0, -0.5, -1.2, 0.1])
    qg = jnp.array([0.5, -1.0, 1.2, -1.0, -1.5, 0.3])
    with jax.enable_x64(True):
        q, qg = jnp.asarray(q, jnp.float64), jnp.asarray(qg, jnp.float64)
        base = jp.APFParams(k_r=0.01, d0=0.4)
        f = jax.jit(lambda kr, d0: jp.potential(ur5, scene, q, qg, base.replace(k_r=kr, d0=d0)))
        g = jax.grad(f, argnums=(0, 1))(jnp.float64(0.01), jnp.float64(0.4))
        eps = 1e-7
        x = jnp.float64
        fd_kr = (f(x(0.01 + eps), x(0.4)) - f(x(0.01 - eps), x(0.4))) / (2 * eps)
        fd_d0 = (f(x(0.01), x(0.4 + eps)) - f(x(0.01), x(0.4 - eps))) / (2 * eps)
        np.testing.assert_allclose([g[0], g[1]], [fd_kr, fd_d0], rtol=1e-4)
        assert abs(float(g[0])) > 0, "the configuration must be inside some repulsive range"


def test_goal_is_minimum_of_attraction(ur5):
    scene = jp.scenes.from_primitives()
    qg = jnp.array([0.5, -1.0, 1.2, -1.0, -1.5, 0.3])
    assert float(jp.potential(ur5, scene, qg, qg, jp.APFParams())) == pytest.approx(0.0, abs=1e-6)
    assert float(jp.potential(ur5, scene, qg + 0.1, qg, jp.APFParams())) > 0


def test_batched_over_configurations_and_params_equals_loop(ur5, rng):
    scene = _scene()
    qg = jnp.array([0.5, -1.0, 1.2, -1.0, -1.5, 0.3])
    q = jnp.asarray(rng.uniform(-2, 2, (8, 6)), jnp.float32)
    krs = jnp.array([0.001, 0.01, 0.1])
    U = jax.jit(jax.vmap(lambda kr: jp.potential(ur5, scene, q, qg, jp.APFParams(k_r=kr))))(krs)
    assert U.shape == (3, 8)
    single = jax.jit(lambda qi, kr: jp.potential(ur5, scene, qi, qg, jp.APFParams(k_r=kr)))
    for i, kr in enumerate([0.001, 0.01, 0.1]):
        for j in range(8):
            np.testing.assert_allclose(U[i, j], single(q[j], kr), rtol=1e-5)


def test_new_gain_does_not_retrace(ur5):
    scene = _scene()
    qg = jnp.zeros(6)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def f(params):
        return jp.potential(ur5, scene, jnp.ones(6) * 0.3, qg, params)

    chex.clear_trace_counter()
    for kr in (0.001, 0.01, 0.5):
        f(jp.APFParams(k_r=kr, d0=kr + 0.1))


def test_unknown_repulsive_form_raises(ur5):
    with pytest.raises(jp.ConfigError, match="repulsive"):
        jp.potential(ur5, _scene(), jnp.zeros(6), jnp.zeros(6), jp.APFParams(), "ge_cui")
