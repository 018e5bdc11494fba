"""Test configuration: strict rank promotion (STYLE §17), seeded keys, shared fixtures."""

import os

import jax
import numpy as np
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")
# No persistent compilation cache in tests (jaxplan.cli.enable_compile_cache honours this): a
# process-wide cache switched on by one in-process CLI or experiment call would outlive its test.
os.environ["JAXPLAN_NO_CACHE"] = "1"

MBM_DIR = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "mbm")
MBM_DIR = os.environ.get("JAXPLAN_MBM_DIR", MBM_DIR)


@pytest.fixture(scope="session")
def ur5():
    import jaxplan as jp

    return jp.arms.ur5()


@pytest.fixture(scope="session")
def paper_arm():
    import jaxplan as jp

    return jp.arms.paper_arm()


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def mbm_path(name: str) -> str:
    """Path of a file of the MotionBenchMaker data set, or skip the test with the reason."""
    p = os.path.join(MBM_DIR, name)
    if not os.path.exists(p):
        pytest.skip(f"MotionBenchMaker data {name} not found under {MBM_DIR} (set JAXPLAN_MBM_DIR)")
    return p


@pytest.fixture(autouse=True, scope="module")
def _fresh_compile_caches():
    """Each test module ends by clearing JAX's compilation caches: the suite compiles thousands of
    programs, and on the CPU every executable keeps its own memory mappings; one process holding all
    of them crashed inside XLA's compiler (a segfault at the same test, late in the run, whatever the
    test), while every module passed on its own."""
    yield
    jax.clear_caches()
