"""Host-side input validation shared by every entry point (STYLE §11)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InputError


def as_float_array(x: Any, name: str, shape_tail: tuple[int, ...] = (), *, allow_empty: bool = True) -> np.ndarray:
    """Converts ``x`` to a float64 numpy array and checks its trailing shape and finiteness.

    Args:
      x: array-like input.
      name: argument name, used in the error message.
      shape_tail: required trailing dimensions (``()`` for any shape).
      allow_empty: whether a leading dimension of 0 is allowed.

    Raises:
      InputError: not numeric, wrong trailing shape, or NaN/inf present.
    """
    try:
        raw = np.asarray(x)
        complex_ = np.iscomplexobj(raw)  # np.asarray(..., float64) would silently drop the imaginary part
        a = np.asarray(raw, dtype=np.float64) if not complex_ else raw
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be numeric, got {type(x).__name__}: {e}") from None
    if complex_:
        raise InputError(f"{name} must be real, got a complex array")
    if shape_tail:
        n = len(shape_tail)
        if a.ndim < n or tuple(a.shape[a.ndim - n :]) != tuple(shape_tail):
            raise InputError(f"{name} must have shape [..., {', '.join(map(str, shape_tail))}], got {a.shape}")
    if not allow_empty and a.size == 0:
        raise InputError(f"{name} must not be empty, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise InputError(f"{name} must be finite, got {a[tuple(bad)]} at index {tuple(int(i) for i in bad)}")
    return a


def check_positive(a: np.ndarray, name: str, *, strict: bool = True, max_value: float | None = None) -> None:
    """Raises :class:`InputError` when an element of ``a`` is not positive (or above ``max_value``)."""
    bad = (a <= 0) if strict else (a < 0)
    if np.any(bad):
        v = a[bad].ravel()[0]
        raise InputError(f"{name} must be {'> 0' if strict else '>= 0'}, got {v}")
    if max_value is not None and np.any(a > max_value):
        v = a[a > max_value].ravel()[0]
        raise InputError(f"{name} must be <= {max_value} (absurd size), got {v}")


def check_joint_angles(q: Any, n: int) -> None:
    """``q`` is [..., n] (one angle per joint); a static shape, so this may run under jit."""
    if np.ndim(q) == 0 or np.shape(q)[-1] != n:
        raise InputError(f"q must be [..., {n}] rad (one angle per joint), got shape {np.shape(q)}")


def check_clearance_margin(margin: Any) -> None:
    """A Python or numpy ``margin`` is a clearance >= 0 m (a traced one is not checked)."""
    if isinstance(margin, (int, float, np.number)) and not margin >= 0:
        raise InputError(f"margin must be a clearance >= 0 m, got {margin!r}")


def check_arm(arm: Any) -> Any:
    """Returns ``arm`` if it is a jaxplan :class:`~jaxplan.kinematics.Arm`, else raises :class:`InputError`."""
    from .kinematics import Arm

    if not isinstance(arm, Arm):
        raise InputError(f"arm must be a jaxplan Arm (e.g. jp.arms.ur5()), got {type(arm).__name__}")
    return arm


def check_count(x: Any, name: str, minimum: int, error: type[InputError] = InputError) -> int:
    """Returns ``int(x)`` for an int (not a bool) >= ``minimum``, else raises ``error``."""
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < minimum:
        raise error(f"{name} must be an int >= {minimum}, got {x!r}")
    return int(x)


def check_scalar(x: Any, name: str, *, strict: bool) -> float:
    """Returns ``x`` as a float: one finite real number, > 0 (``strict``) or >= 0; else :class:`InputError`."""
    a = as_float_array(x, name)
    if a.shape != ():
        raise InputError(f"{name} must be a single number, got shape {a.shape}")
    check_positive(a, name, strict=strict)
    return float(a)


def check_plan_call(arm: Any, scene: Any, q_starts: Any, *, key: Any, config: Any, margin: Any) -> None:
    """Host checks of a :func:`jaxplan.plan_batch` / :func:`jaxplan.plan` call before anything is traced.

    Checks the argument types (``Arm``, ``Scene``, ``PlannerConfig``), the PRNG key, ``margin``
    (finite, in [0, 1] m), ``config.resolution`` (finite, in (0, 1] rad) and ``config.max_escapes``
    (int ≥ 0), and, for a ``[B, n]`` batch, that the largest stage fits in device memory
    (:func:`jaxplan.memory.check_batch`).

    Raises:
      InputError: a wrong type, key or value (naming it and what is allowed).
      ConfigError: a bad ``config`` value.
      BatchTooLargeError: the batch does not fit in memory (the message says how many problems fit).
    """
    from .batch import PlannerConfig
    from .errors import ConfigError
    from .memory import check_batch
    from .scene import Scene

    check_arm(arm)
    if not isinstance(scene, Scene):
        raise InputError(f"scene must be a jaxplan Scene (e.g. jp.scenes.load(path)), got {type(scene).__name__}")
    if not isinstance(config, PlannerConfig):
        raise ConfigError(f"config must be a PlannerConfig, got {type(config).__name__}")
    _check_key(key)
    m = as_float_array(margin, "margin")
    if m.shape != () or not 0.0 <= float(m) <= 1.0:
        raise InputError(f"margin must be a scalar clearance in [0, 1] m, got {margin!r}")
    r = config.resolution
    if not isinstance(r, (int, float)) or not np.isfinite(r) or not 0.0 < r <= 1.0:
        raise ConfigError(f"config.resolution must be a joint step in (0, 1] rad, got {r!r}")
    if not isinstance(config.max_escapes, (int, np.integer)) or config.max_escapes < 0:
        raise ConfigError(f"config.max_escapes must be an int >= 0, got {config.max_escapes!r}")
    shape = np.shape(q_starts) if not isinstance(q_starts, (str, bytes)) else ()
    if len(shape) == 2 and shape[0] >= 1:
        check_batch(arm, scene, int(shape[0]), config)


def _check_key(key: Any) -> Any:
    """A PRNG key: ``jax.random.key(seed)`` (typed, shape ()) or ``jax.random.PRNGKey(seed)`` (uint32 [2]);
    returns it as a JAX array."""
    import jax

    allowed = "a jax.random.PRNGKey(seed) (uint32 [2]) or jax.random.key(seed)"
    if key is None:
        raise InputError(f"key is required ({allowed}): planning uses randomness (IRRT, shortcutting)")
    dtype = getattr(key, "dtype", None)
    if dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
        if np.shape(key) != ():
            raise InputError(f"key must be a single key, got a typed key array of shape {np.shape(key)}")
        return jax.numpy.asarray(key)
    try:
        a = np.asarray(key)
    except (TypeError, ValueError, OverflowError):  # an object numpy cannot hold
        raise InputError(f"key must be {allowed}, got {type(key).__name__}") from None
    if a.dtype != np.uint32 or a.shape != (2,):
        raise InputError(f"key must be {allowed}, got {type(key).__name__} of dtype {a.dtype} and shape {a.shape}")
    return jax.numpy.asarray(key)
