"""XLA options of jaxplan's compiled programs: :func:`jit` is :func:`jax.jit` with them.

Autotuning is off (``xla_gpu_autotune_level = 0``). XLA:GPU autotunes a program's large fusions by
compiling and timing candidate kernels on the device; for the planner's collision checks that is
most of a first call. Measured on an H200 (jax 0.11.2), the dense path re-check of 256 table-top
problems (``batch._path_free_batch``, 1,024 samples each): **87.0 s to compile with autotuning,
1.2 s without**, and 2.59 against 2.72 ms per warm call. The option is a GPU one: CPU programs
compile exactly as before.

A user who wants autotuning back names the level in ``XLA_FLAGS`` before importing jaxplan
(``XLA_FLAGS=--xla_gpu_autotune_level=4``): an explicit level there is left to XLA.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import Any

import jax

AUTOTUNE_OPTION = "xla_gpu_autotune_level"


def compiler_options() -> dict[str, Any]:
    """The XLA options jaxplan compiles with: autotuning off, unless ``XLA_FLAGS`` names a level."""
    return {} if AUTOTUNE_OPTION in os.environ.get("XLA_FLAGS", "") else {AUTOTUNE_OPTION: 0}


def jit(fun: Callable | None = None, **kwargs: Any) -> Any:
    """:func:`jax.jit` with :func:`compiler_options`; usable as ``@jit`` or ``@jit(static_argnames=...)``."""
    if fun is None:
        return functools.partial(jit, **kwargs)
    return jax.jit(fun, compiler_options=compiler_options(), **kwargs)
