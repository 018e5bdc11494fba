"""Errors raised by jaxplan on the host, before anything is traced.

Every message names the offending value and what is allowed. Failures *inside* compiled code are
never exceptions: they are :class:`jaxplan.types.Status` codes (STYLE §12).
"""

from __future__ import annotations


class JaxplanError(Exception):
    """Base class of every error jaxplan raises on purpose."""


class InputError(JaxplanError, ValueError):
    """An argument has the wrong shape, dtype, value or range."""


class ConfigError(InputError):
    """A configuration knob (convention name, planner option, gain) is not one that is allowed."""


class SceneError(InputError):
    """A scene file or primitive is malformed (bad JSON/MJCF/YAML, negative radius, ...)."""


class RobotModelError(InputError):
    """A robot description (D-H table, URDF, SRDF) is malformed or uses an unsupported feature."""


class CollisionError(InputError):
    """A start or goal configuration is in collision."""


class UnreachableError(InputError):
    """Inverse kinematics found no valid configuration for a target."""


class BatchTooLargeError(InputError):
    """A batch would not fit in the device's memory (the message says how many problems fit)."""
