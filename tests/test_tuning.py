"""Gain tuning on the soft-APF surrogate (jaxplan.tuning): gradients vs finite differences, descent, errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan as jp
from jaxplan import tuning as T

QS = np.array([[-0.9, -1.2, 1.4, -1.0, -1.5, 0.0], [-0.6, -1.0, 1.2, -1.2, -1.5, 0.3]])
QG = np.array([[0.9, -1.2, 1.4, -1.0, -1.5, 0.0], [0.8, -1.3, 1.5, -1.0, -1.4, 0.0]])


def _scene(arm):
    """A ball on the tool's straight-line route from QS[0] to QG[0]: the repulsion decides the detour."""
    mid = np.asarray(jp.tool_pose(arm, jnp.asarray((QS[0] + QG[0]) / 2, jnp.float32)))[:3, 3]
    return jp.scenes.from_primitives(spheres=([mid + [0.0, 0.0, 0.05]], [0.08]), ground_z=-0.3)


SMALL = T.SurrogateConfig(n_steps=8, step_scale=3.0, temperature=0.3)
FIELDS = ("k_r", "d0", "k_q", "step")
# The two tests below run in float64 with the same shapes and config, so they share one compiled
# value-and-gradient function: the one tune() descends.


def test_surrogate_gradient_wrt_gains_matches_finite_differences(ur5):
    scene = _scene(ur5)
    with jax.enable_x64(True):
        base = jp.APFParams(k_r=0.01, d0=0.2)
        x0 = {k: jnp.log(jnp.asarray(getattr(base, k), jnp.float64)) for k in FIELDS}

        def vg(x):
            return T.log_gain_value_and_grad(ur5, scene, QS, QG, base, x, 0.01, config=SMALL)

        value, g = vg(x0)
        assert np.isfinite(float(value))
        eps = 1e-6
        for k in FIELDS:
            fd = (float(vg({**x0, k: x0[k] + eps})[0]) - float(vg({**x0, k: x0[k] - eps})[0])) / (2 * eps)
            # Central differences in float64, eps = 1e-6: truncation ~eps^2 f''' and rounding ~1e-16 / eps.
            assert float(g[k]) == pytest.approx(fd, rel=1e-5, abs=1e-9), k
            assert abs(float(g[k])) > 1e-8, f"{k} must matter in this scene"


def test_tune_decreases_the_surrogate_loss(ur5):
    scene = _scene(ur5)
    with jax.enable_x64(True):
        base = jp.APFParams(k_r=0.01, d0=0.2)
        cfg = T.TuneConfig(fields=FIELDS, n_iters=10, learning_rate=0.1, surrogate=SMALL)
        out = T.tune(ur5, scene, QS, QG, base, config=cfg)
        assert out.loss.shape == (11,) and np.all(np.isfinite(out.loss))
        assert out.loss[-1] < out.loss[0] and out.loss[out.best] == out.loss.min()
        assert all(v.shape == (11,) and np.all(v > 0) for v in out.values.values())
        # The returned gains are those of the best iterate and reproduce its loss; untuned fields are kept.
        logs = {k: jnp.log(jnp.asarray(getattr(out.params, k), jnp.float64)) for k in FIELDS}
        again = float(T.log_gain_value_and_grad(ur5, scene, QS, QG, base, logs, 0.01, config=SMALL)[0])
        assert again == pytest.approx(out.loss[out.best], rel=1e-8)
        assert float(out.params.k_a) == 1.0 and float(out.params.goal_tol) == pytest.approx(0.02)


@pytest.mark.slow
def test_soft_rollout_moves_towards_goal_and_avoids_the_ball(ur5):
    scene = _scene(ur5)
    cfg = T.SurrogateConfig(n_steps=24)
    traj = np.asarray(jax.jit(lambda a, b: T.soft_rollout(ur5, scene, a, b, jp.APFParams(), config=cfg))(QS[0], QG[0]))
    assert traj.shape == (25, 6) and np.all(np.isfinite(traj))
    np.testing.assert_array_equal(traj[0], QS[0].astype(traj.dtype))
    assert np.linalg.norm(traj[-1] - QG[0]) < np.linalg.norm(QS[0] - QG[0]) - 0.5  # rad of progress
    assert np.min(np.asarray(jp.clearance(ur5, scene, jnp.asarray(traj)))) > 0.0


def test_bad_input_raises(ur5):
    scene = _scene(ur5)
    with pytest.raises(jp.ConfigError, match="fields"):
        T.TuneConfig(fields=("goal_tol",))
    with pytest.raises(jp.ConfigError, match="temperature"):
        T.SurrogateConfig(temperature=0.0)
    with pytest.raises(jp.InputError, match="k_r"):
        T.tune(ur5, scene, QS, QG, jp.APFParams(k_r=-1.0))
    with pytest.raises(jp.InputError, match="q_starts"):
        T.tune(ur5, scene, QS[:, :5], QG)
