"""jaxplan's programs compile with its XLA options (autotuning off unless XLA_FLAGS names a level)."""

import pathlib
import re

import jax.numpy as jnp
import pytest

import jaxplan as jp
from jaxplan import compiling


def test_autotuning_is_off_unless_xla_flags_names_a_level(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    assert compiling.compiler_options() == {"xla_gpu_autotune_level": 0}
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert compiling.compiler_options() == {"xla_gpu_autotune_level": 0}
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_autotune_level=4")
    assert compiling.compiler_options() == {}


def test_jit_hands_the_options_to_xla(monkeypatch):
    """An option XLA does not know is refused at compile time: proof the options reach the compiler."""
    f = compiling.jit(lambda x: 2 * x)
    assert float(f(jnp.float32(3.0))) == 6.0
    monkeypatch.setattr(compiling, "compiler_options", lambda: {"xla_no_such_option": 1})
    g = compiling.jit(lambda x: 2 * x)
    with pytest.raises(Exception, match="xla_no_such_option"):
        g(jnp.float32(3.0))
    h = compiling.jit(static_argnames=("k",))(lambda x, k: k * x)  # the decorator form
    with pytest.raises(Exception, match="xla_no_such_option"):
        h(jnp.float32(3.0), k=2)


def test_no_module_compiles_around_the_options():
    """Every program of the package goes through compiling.jit: no bare jax.jit outside it (doctests aside)."""
    root = pathlib.Path(jp.__file__).parent
    bare = [f"{p.name}:{i}" for p in sorted(root.glob("*.py")) if p.name != "compiling.py"
            for i, line in enumerate(p.read_text().splitlines(), 1)
            if re.search(r"\bjax\.jit\b", line) and not line.strip().startswith(">>>")]
    assert not bare, bare
