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
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be numeric, got {type(x).__name__}: {e}") from None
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
