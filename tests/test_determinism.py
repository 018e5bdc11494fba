"""Determinism: the same inputs and key give bit-identical results, in one process and across processes.

What may differ between CPU and GPU (or another XLA version) is documented in the README
("Determinism"); these tests pin the same-machine guarantee. Timing statistics
(``planning_time``, ``batch_time``) are wall-clock measurements and excluded.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import jaxplan as jp

HERE = os.path.dirname(os.path.abspath(__file__))

# Code run both here and in a second process (one definition for both).
_COMMON = textwrap.dedent(
    """
    import hashlib, importlib.util, os, jax, jax.numpy as jnp, numpy as np, jaxplan as jp
    TIMING = ("planning_time", "batch_time")  # wall-clock statistics, excluded
    def digest(*arrays):
        h = hashlib.sha256()
        for a in arrays:
            a = np.ascontiguousarray(np.asarray(a)); h.update(str((a.dtype, a.shape)).encode()); h.update(a.tobytes())
        return h.hexdigest()
    def result_digest(res):
        return digest(res.path, res.n_waypoints, res.success, res.status, *[res.stats[k] for k in sorted(res.stats) if k not in TIMING])
    value_grad = jax.jit(jax.vmap(jax.value_and_grad(lambda arm, scene, a, b: jp.potential(arm, scene, a, b, jp.APFParams()), argnums=2),
                                  in_axes=(None, None, 0, 0)))
    def cheap():
        # the orchard generator, PRNG draws, eq. 12 potentials and their gradients
        scene = jp.scenes.orchard(seed=3, obstacle_ratio=0.02, n_targets=2, n_measure=20_000)  # small: quick to compile
        arm = jp.problems.orchard_arm()
        q = jax.random.uniform(jax.random.PRNGKey(5), (8, 6), minval=arm.lower, maxval=arm.upper)
        U, g = value_grad(arm, scene, q, jnp.roll(q, 1, axis=0))
        return digest(*jax.tree.leaves(scene), q, U, g)
    def problem():
        spec = importlib.util.spec_from_file_location("e21", os.path.join(HERE, "..", "experiments", "21_false_success.py"))
        E21 = importlib.util.module_from_spec(spec); spec.loader.exec_module(E21)
        rng = np.random.default_rng(11)
        arm = jp.arms.ur5()
        scene = E21.random_scene(rng)
        return arm, scene, E21.random_free(arm, scene, 4, rng), E21.random_free(arm, scene, 4, rng), E21.CONFIGS["tiny"]
    def plan():
        arm, scene, qs, qg, cfg = problem()
        return jp.plan_batch(arm, scene, qs, qg, key=jax.random.PRNGKey(2), config=cfg)
    """
)
exec(_COMMON)  # noqa: S102 — defines digest, result_digest, cheap, problem, plan (F821 below)


def _in_child(expr: str) -> str:
    """``expr`` evaluated in a fresh Python process running the same code; its last stdout line."""
    code = f"HERE = {HERE!r}\n" + _COMMON + f"\nprint({expr})\n"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900, check=False)
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout.strip().splitlines()[-1]


def test_cheap_pieces_identical_in_process():
    assert cheap() == cheap()  # noqa: F821


def test_cheap_pieces_identical_across_processes():
    assert _in_child("cheap()") == cheap()  # noqa: F821


def test_digest_sees_one_bit():
    """The comparison can fail: flipping one float32 bit changes the digest."""
    a = np.linspace(0, 1, 16, dtype=np.float32)
    b = a.copy()
    b.view(np.uint32)[7] ^= 1
    assert digest(a) != digest(b)  # noqa: F821


@pytest.mark.slow
def test_plan_batch_identical_in_process_and_across_processes():
    """The whole pipeline (APF, A*, IRRT, smoothing) twice here and once in another process: the same bits."""
    a, b = plan(), plan()  # noqa: F821
    assert result_digest(a) == result_digest(b)  # noqa: F821
    assert np.asarray(a.success).any()  # something was planned, not only failures
    assert _in_child("result_digest(plan())") == result_digest(a)  # noqa: F821


@pytest.mark.slow
def test_key_only_feeds_the_random_stages():
    """The key feeds IRRT and shortcutting only: a method without them gives the same bits under any key."""
    arm, scene, qs, qg, _ = problem()  # noqa: F821
    cfg = jp.batch.for_method("apf", smooth=False)  # classic APF, no smoothing: no randomness at all
    a = jp.plan_batch(arm, scene, qs, qg, key=jax.random.PRNGKey(0), config=cfg)
    b = jp.plan_batch(arm, scene, qs, qg, key=jax.random.PRNGKey(1), config=cfg)
    assert result_digest(a) == result_digest(b)  # noqa: F821
