"""Arm presets: the UR5 (public D-H values) and the paper's Table 1 arm; URDF loading.

``ur5()`` and ``paper_arm()`` carry generated sphere geometry (see :func:`jaxplan.kinematics.from_dh`)
and a gripper of ``tool_offset`` metres whose tip is the picking point.
"""

from __future__ import annotations

import numpy as np

from ._checks import check_scalar
from .kinematics import Arm, from_dh

__all__ = ["ur5", "paper_arm", "from_urdf", "UR5_DH", "paper_dh"]

# Universal Robots' published standard D-H parameters of the UR5: rows (a, alpha, d, theta_offset).
UR5_DH = np.array(
    [
        [0.0, np.pi / 2, 0.089159, 0.0],
        [-0.425, 0.0, 0.0, 0.0],
        [-0.39225, 0.0, 0.0, 0.0],
        [0.0, np.pi / 2, 0.10915, 0.0],
        [0.0, -np.pi / 2, 0.09465, 0.0],
        [0.0, 0.0, 0.0823, 0.0],
    ]
)

# Link radii of the UR5's sphere model, m (upper arm and forearm tubes, wrists), from the datasheet.
_UR5_LINK_RADIUS = (0.075, 0.065, 0.055, 0.048, 0.045, 0.045)


def ur5(*, tool_offset: float = 0.12, T_world_base: np.ndarray | None = None) -> Arm:
    """The UR5 from its standard D-H table, joint limits ±2π → clipped to ±π (as MoveIt's UR5).

    Velocity limits are the datasheet's 180 °/s; acceleration limits are a conservative 2π rad/s².

    Args:
      tool_offset: gripper length beyond the flange, m (finite, >= 0); the tool frame is the picking point.
      T_world_base: [4, 4] base pose (identity: base at the world origin, z up).

    Raises:
      InputError: ``tool_offset`` not a finite scalar >= 0.
    """
    tool_offset = check_scalar(tool_offset, "tool_offset (m)", strict=False)  # < 0: the picking point inside the flange
    return from_dh(
        UR5_DH,
        "standard",
        lower=-np.pi,
        upper=np.pi,
        link_radius=_UR5_LINK_RADIUS,
        base_radius=0.08,
        tool_offset=tool_offset,
        tool_radius=0.035,
        T_world_base=T_world_base,
        velocity_limit=np.pi,
        acceleration_limit=2 * np.pi,
        name="ur5",
        joint_names=("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"),
        link_names=("base", "shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3"),
    )


# The paper's Table 1 states the structure of its arm (modified D-H) but not the lengths; these are
# the lengths jaxplan states for it, chosen to match a 0.8 m-reach picking arm of that layout.
PAPER_LENGTHS = {"l1a": 0.20, "l1b": 0.10, "l2": 0.40, "l3": 0.35, "l4": 0.10, "l5": 0.08}


def paper_dh(lengths: dict[str, float] | None = None) -> np.ndarray:
    """The paper's Table 1 (modified D-H: ``a_{i-1}, α_{i-1}, d_i, θ_i``) with link lengths, m."""
    L = dict(PAPER_LENGTHS, **(lengths or {}))
    return np.array(
        [
            [0.0, 0.0, L["l1a"], 0.0],
            [0.0, -np.pi / 2, L["l1b"], 0.0],
            [L["l2"], 0.0, 0.0, 0.0],
            [0.0, -np.pi / 2, L["l3"], 0.0],
            [0.0, np.pi / 2, L["l4"], 0.0],
            [0.0, -np.pi / 2, L["l5"], 0.0],
        ]
    )


def paper_arm(lengths: dict[str, float] | None = None, *, tool_offset: float = 0.10) -> Arm:
    """The six-joint arm of the paper's Table 1 (modified D-H), eq. 1–2, with :data:`PAPER_LENGTHS`.

    Args:
      lengths: overrides of ``l1a, l1b, l2, l3, l4, l5``, m.
      tool_offset: gripper length beyond the flange, m (finite, >= 0).

    Raises:
      InputError: ``tool_offset`` not a finite scalar >= 0.
    """
    tool_offset = check_scalar(tool_offset, "tool_offset (m)", strict=False)  # < 0: the picking point inside the flange
    return from_dh(
        paper_dh(lengths),
        "modified",
        lower=-np.pi,
        upper=np.pi,
        link_radius=(0.07, 0.06, 0.05, 0.045, 0.04, 0.04),
        base_radius=0.08,
        tool_offset=tool_offset,
        tool_radius=0.035,
        name="paper_arm",
    )


def from_urdf(urdf, srdf=None, **kw) -> Arm:
    """Builds an :class:`Arm` from a serial-chain URDF with sphere collision geometry; see :func:`jaxplan.urdf.from_urdf`."""
    from .urdf import from_urdf as _from_urdf

    return _from_urdf(urdf, srdf, **kw)
