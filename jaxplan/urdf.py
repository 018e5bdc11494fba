"""URDF (+ SRDF) import: a serial chain of revolute joints with sphere collision geometry → :class:`Arm`.

The robot tree is reduced to the serial chain from the base to ``tip_link``:

* **Actuated chain joints** (``revolute``, ``continuous``) on the path from ``base_link`` to ``tip_link``
  become the arm's joints ``1 … n``, in order.
* **Fixed joints** merge their child into the parent: the child's spheres move to the parent's merged
  link with the joint's origin composed in. Everything before joint 1 (the root link, an offset
  chain such as the MotionBenchMaker UR5's ``offset_joint``, links hanging from them) is merged link
  ``0``, the base; the fixed transform from the URDF root to joint 1's parent is ``T_world_base``
  (the URDF root is the world frame). Everything hanging from link ``i`` by fixed joints (flange,
  force-torque sensor, gripper) is merged into link ``i``.
* **Other non-fixed joints off the chain** (a gripper's finger joints, a second arm) raise
  :class:`RobotModelError` naming the joint, or, with ``freeze_joints=True``, are frozen at 0 and
  treated as fixed.

Merged link ``i`` has the frame of the URDF child link of actuated joint ``i`` (the base: the parent
link of joint 1), so ``Arm.T_parent_joint[i]`` is the composed fixed transform from link ``i-1``'s
frame to joint ``i``'s origin and ``Arm.axis[i]`` is the URDF axis. Spheres keep URDF document order
(links in file order, collisions in order within a link).

Self-collision: with an SRDF, a sphere pair ``(a, b)`` is checked iff their merged links ``i, j``
satisfy ``|i − j| > 1`` and the *original* URDF link pair is not in a ``<disable_collisions>``;
without one, :func:`jaxplan.kinematics.make_arm`'s default rule applies.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from typing import Any, NamedTuple

import numpy as np

from .kinematics import Arm, make_arm, rpy_matrix
from .errors import RobotModelError

__all__ = ["from_urdf", "parse_srdf", "group_state", "SrdfInfo"]

_ACTUATED = ("revolute", "continuous")
_JOINT_TYPES = ("revolute", "continuous", "fixed", "prismatic", "floating", "planar")


class _Joint(NamedTuple):
    name: str
    type: str
    parent: str
    child: str
    T: np.ndarray  # [4, 4] origin: child (joint) frame in the parent link's frame
    axis: np.ndarray  # [3]
    lower: float | None
    upper: float | None
    velocity: float | None


class SrdfInfo(NamedTuple):
    """What jaxplan reads from an SRDF.

    Attributes:
      disabled: set of sorted ``(link1, link2)`` URDF link-name pairs whose collisions are disabled.
      chains: group name → ``(base_link, tip_link)`` of the group's ``<chain>``.
      group_states: state name → ``(group name, {joint name: value rad})``.
    """

    disabled: frozenset
    chains: dict
    group_states: dict


# ---------------------------------------------------------------------------------------------
# XML helpers.


def _read_xml(src: Any, what: str) -> ET.Element:
    """Parses ``src`` (a path, an XML string or bytes) and returns the root element."""
    if isinstance(src, bytes):
        src = src.decode("utf-8", errors="replace")
    if isinstance(src, os.PathLike) or (isinstance(src, str) and not src.lstrip().startswith("<")):
        path = os.fspath(src)
        if not os.path.isfile(path):
            raise RobotModelError(f"{what} file {path!r} does not exist")
        with open(path, encoding="utf-8") as f:
            text = f.read()
        where = f"{what} file {path!r}"
    elif isinstance(src, str):
        text, where = src, f"{what} string"
    else:
        raise RobotModelError(f"{what} must be a path or an XML string, got {type(src).__name__}")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise RobotModelError(f"{where} is not well-formed XML: {e}") from None
    if root.tag != "robot":
        raise RobotModelError(f"{where}: root element must be <robot>, got <{root.tag}>")
    return root


def _floats(text: str | None, n: int, default: tuple[float, ...], where: str) -> np.ndarray:
    if text is None:
        return np.asarray(default, float)
    try:
        v = np.asarray([float(t) for t in text.split()], float)
    except ValueError:
        raise RobotModelError(f"{where}: expected {n} numbers, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise RobotModelError(f"{where}: expected {n} finite numbers, got {text!r}")
    return v


def _origin(el: ET.Element | None, where: str) -> np.ndarray:
    """[4, 4] transform of an ``<origin xyz rpy>`` element (identity when absent)."""
    T = np.eye(4)
    if el is None:
        return T
    T[:3, :3] = rpy_matrix(_floats(el.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where} origin rpy"))
    T[:3, 3] = _floats(el.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where} origin xyz")
    return T


def _opt_float(el: ET.Element | None, attr: str, where: str) -> float | None:
    if el is None or el.get(attr) is None:
        return None
    try:
        v = float(el.get(attr))
    except ValueError:
        raise RobotModelError(f"{where}: {attr}={el.get(attr)!r} is not a number") from None
    if not np.isfinite(v):
        raise RobotModelError(f"{where}: {attr}={el.get(attr)!r} is not finite")
    return v


# ---------------------------------------------------------------------------------------------
# URDF tree.


def _parse_urdf(root: ET.Element):
    """Returns (links: name → list of collision elements, joints: name → _Joint), in document order."""
    links: dict[str, list[ET.Element]] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise RobotModelError("URDF <link> without a name attribute")
        if name in links:
            raise RobotModelError(f"URDF link {name!r} is defined twice")
        links[name] = el.findall("collision")
    joints: dict[str, _Joint] = {}
    for el in root.findall("joint"):
        name, jtype = el.get("name"), el.get("type")
        if not name:
            raise RobotModelError("URDF <joint> without a name attribute")
        if name in joints:
            raise RobotModelError(f"URDF joint {name!r} is defined twice")
        if jtype not in _JOINT_TYPES:
            raise RobotModelError(f"URDF joint {name!r} has unknown type {jtype!r}; allowed: {_JOINT_TYPES}")
        pe, ce = el.find("parent"), el.find("child")
        parent = pe.get("link") if pe is not None else None
        child = ce.get("link") if ce is not None else None
        for role, ln in (("parent", parent), ("child", child)):
            if ln is None:
                raise RobotModelError(f"URDF joint {name!r} has no <{role} link=...>")
            if ln not in links:
                raise RobotModelError(f"URDF joint {name!r} references missing {role} link {ln!r}")
        where = f"URDF joint {name!r}"
        axis = _floats(el.find("axis").get("xyz") if el.find("axis") is not None else None, 3, (1.0, 0.0, 0.0), f"{where} axis")
        lim = el.find("limit")
        joints[name] = _Joint(
            name, jtype, parent, child, _origin(el.find("origin"), where), axis,
            _opt_float(lim, "lower", where), _opt_float(lim, "upper", where), _opt_float(lim, "velocity", where),
        )
    return links, joints


def _tree(links: dict, joints: dict):
    """Parent joint of each link, children joints of each link, and the unique root link."""
    parent_joint: dict[str, _Joint] = {}
    children: dict[str, list[_Joint]] = {ln: [] for ln in links}
    for j in joints.values():
        if j.child in parent_joint:
            raise RobotModelError(
                f"URDF link {j.child!r} is the child of two joints ({parent_joint[j.child].name!r}, {j.name!r}): "
                "not a tree (cycle or closed chain)"
            )
        parent_joint[j.child] = j
        children[j.parent].append(j)
    roots = [ln for ln in links if ln not in parent_joint]
    if len(roots) != 1:
        raise RobotModelError(
            f"URDF must have exactly one root link (a link that is no joint's child), got {roots or 'none (a cycle)'}"
        )
    # Links unreachable from the root sit on a cycle.
    seen, stack = set(), [roots[0]]
    while stack:
        ln = stack.pop()
        seen.add(ln)
        stack.extend(j.child for j in children[ln] if j.child not in seen)
    if len(seen) != len(links):
        raise RobotModelError(f"URDF links {sorted(set(links) - seen)} are not reachable from root {roots[0]!r} (a cycle)")
    return parent_joint, children, roots[0]


def _path(parent_joint: dict, root: str, tip: str) -> list[_Joint]:
    """Joints from ``root`` down to ``tip``."""
    path, ln = [], tip
    while ln != root:
        j = parent_joint[ln]
        path.append(j)
        ln = j.parent
    return path[::-1]


def _auto_tip(children: dict, parent_joint: dict, root: str) -> str:
    """The end of the longest chain of actuated joints; then its unique fixed-descendant leaf, if any."""
    depth, stack = {root: 0}, [root]
    while stack:
        ln = stack.pop()
        for j in children[ln]:
            depth[j.child] = depth[ln] + (j.type in _ACTUATED)
            stack.append(j.child)
    deepest = max(depth.values())
    if deepest == 0:
        raise RobotModelError("URDF has no revolute or continuous joints")
    ends = [ln for ln, d in depth.items() if d == deepest and parent_joint[ln].type in _ACTUATED]
    if len(ends) != 1:
        raise RobotModelError(
            f"URDF chain tip is ambiguous: {len(ends)} branches of {deepest} actuated joints end at {ends}; pass tip_link="
        )
    leaves, stack = [], [ends[0]]
    while stack:
        ln = stack.pop()
        kids = [j.child for j in children[ln] if j.type == "fixed"]
        if not kids and ln != ends[0]:
            leaves.append(ln)
        stack.extend(kids)
    return leaves[0] if len(leaves) == 1 else ends[0]


# ---------------------------------------------------------------------------------------------
# SRDF.


def parse_srdf(srdf: Any) -> SrdfInfo:
    """Reads disabled collision pairs, group chains and group states from an SRDF.

    Args:
      srdf: a path or an XML string.

    Returns:
      :class:`SrdfInfo`.

    Raises:
      RobotModelError: missing file, malformed XML, an element missing a required attribute.
    """
    root = _read_xml(srdf, "SRDF")
    disabled = set()
    for el in root.findall("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise RobotModelError(f"SRDF <disable_collisions> needs link1 and link2, got {el.attrib}")
        disabled.add((min(a, b), max(a, b)))
    chains = {}
    for g in root.findall("group"):
        c = g.find("chain")
        if c is not None:
            if not c.get("base_link") or not c.get("tip_link"):
                raise RobotModelError(f"SRDF group {g.get('name')!r}: <chain> needs base_link and tip_link, got {c.attrib}")
            chains[g.get("name")] = (c.get("base_link"), c.get("tip_link"))
    states = {}
    for s in root.findall("group_state"):
        vals = {}
        for j in s.findall("joint"):
            v = _opt_float(j, "value", f"SRDF group_state {s.get('name')!r} joint {j.get('name')!r}")
            if v is None:
                raise RobotModelError(f"SRDF group_state {s.get('name')!r}: joint {j.get('name')!r} has no value")
            vals[j.get("name")] = v
        states[s.get("name")] = (s.get("group"), vals)
    return SrdfInfo(frozenset(disabled), chains, states)


def group_state(arm: Arm, srdf: Any, name: str) -> np.ndarray:
    """Joint vector of an SRDF ``<group_state>`` (e.g. ``"home"``), ordered as ``arm.joint_names``.

    Args:
      arm: an arm built by :func:`from_urdf`. srdf: path, XML string or :class:`SrdfInfo`.
      name: the group state's name.

    Returns:
      [n] rad, float64.

    Raises:
      RobotModelError: unknown state, or the state does not set one of the arm's joints.
    """
    info = srdf if isinstance(srdf, SrdfInfo) else parse_srdf(srdf)
    if name not in info.group_states:
        raise RobotModelError(f"SRDF has no group_state {name!r}; it has {sorted(info.group_states)}")
    vals = info.group_states[name][1]
    missing = [j for j in arm.joint_names if j not in vals]
    if missing:
        raise RobotModelError(f"SRDF group_state {name!r} does not set joint(s) {missing}")
    return np.asarray([vals[j] for j in arm.joint_names], float)


# ---------------------------------------------------------------------------------------------
# The reduction.


def from_urdf(
    urdf: Any,
    srdf: Any = None,
    *,
    tip_link: str | None = None,
    base_link: str | None = None,
    freeze_joints: bool = False,
    skip_nonsphere: bool = False,
    continuous_limit: float = np.pi,
    acceleration_limit: float | np.ndarray | None = None,
) -> Arm:
    """Builds an :class:`Arm` from a serial-chain URDF with sphere collision geometry (and an SRDF).

    Args:
      urdf: path or XML string of the URDF.
      srdf: optional path or XML string of the SRDF: its ``disable_collisions`` set the self-collision
        sphere pairs (see the module docstring) and its ``manipulator`` group chain the default
        ``base_link`` / ``tip_link``.
      tip_link: the link whose frame is the tool. Default: the SRDF ``manipulator`` chain tip; else the
        end of the longest chain of actuated joints (or, if that link has exactly one leaf among its
        fixed descendants, that leaf). When it is a fixed descendant of link n, ``T_link_tool`` is the
        composed transform to it; otherwise identity.
      base_link: where the chain starts (default: the SRDF chain base, else the URDF root). Non-fixed
        joints above it are off the chain. The world frame is always the URDF root.
      freeze_joints: freeze non-fixed joints off the chain at 0 instead of raising.
      skip_nonsphere: skip box/cylinder/mesh/capsule collision geometry instead of raising.
      continuous_limit: limits ``±continuous_limit`` rad of ``continuous`` joints. Default π: every
        angle once, so straight-line joint interpolation never needs wrap-around.
      acceleration_limit: rad/s² (scalar or [n]); URDF has none (default: make_arm's 2π).

    Returns:
      The :class:`Arm` (float32 leaves), named after the ``<robot name>``.

    Raises:
      RobotModelError: missing file, malformed XML, a joint referencing a missing link, not a tree,
        no actuated joints, ambiguous tip, unknown tip/base link, a prismatic/floating/planar joint on
        the chain, a non-fixed joint off the chain (without ``freeze_joints``), non-sphere collision
        geometry (without ``skip_nonsphere``), bad limits.
    """
    root_el = _read_xml(urdf, "URDF")
    links, joints = _parse_urdf(root_el)
    parent_joint, children, root = _tree(links, joints)
    info = parse_srdf(srdf) if srdf is not None else None
    chain = info.chains.get("manipulator") if info is not None else None
    if tip_link is None:
        tip_link = chain[1] if chain else _auto_tip(children, parent_joint, root)
    if base_link is None:
        base_link = chain[0] if chain else root
    for role, ln in (("tip_link", tip_link), ("base_link", base_link)):
        if ln not in links:
            raise RobotModelError(f"{role} {ln!r} is not a link of the URDF")
    path = _path(parent_joint, root, tip_link)
    above = _path(parent_joint, root, base_link)
    if [j.name for j in path[: len(above)]] != [j.name for j in above]:
        raise RobotModelError(f"base_link {base_link!r} is not an ancestor of tip_link {tip_link!r}")
    chain_joints = []
    for j in path[len(above):]:
        if j.type in _ACTUATED:
            chain_joints.append(j)
        elif j.type != "fixed":
            raise RobotModelError(f"joint {j.name!r} of type {j.type!r} on the chain is not supported (revolute, continuous, fixed only)")
    if not chain_joints:
        raise RobotModelError(f"no revolute or continuous joints between {base_link!r} and {tip_link!r}")
    index = {j.name: i + 1 for i, j in enumerate(chain_joints)}

    # Base frame: the parent link of joint 1; T_world_base composes every joint from the root to it.
    base_frame = chain_joints[0].parent
    T_world_base = np.eye(4)
    for j in _path(parent_joint, root, base_frame):
        if j.type != "fixed" and not freeze_joints:
            raise RobotModelError(f"joint {j.name!r} ({j.type}) above the chain base; pass freeze_joints=True to freeze it at 0")
        T_world_base = T_world_base @ j.T

    # Merged link index and pose in the merged frame of every link, top-down from the root.
    merged: dict[str, tuple[int, np.ndarray]] = {root: (0, np.linalg.inv(T_world_base))}
    T_parent_joint = [None] * len(chain_joints)
    stack = [root]
    while stack:
        ln = stack.pop()
        m, T = merged[ln]
        for j in children[ln]:
            if j.name in index:
                i = index[j.name]
                assert m == i - 1, (j.name, m, i)
                T_parent_joint[i - 1] = T @ j.T
                merged[j.child] = (i, np.eye(4))
            else:
                if j.type != "fixed" and not freeze_joints:
                    raise RobotModelError(
                        f"joint {j.name!r} ({j.type}) is off the serial chain {base_link!r} → {tip_link!r}; "
                        "pass freeze_joints=True to freeze it at 0"
                    )
                merged[j.child] = (m, T @ j.T)
            stack.append(j.child)
    m_tip, T_link_tool = merged[tip_link]
    if m_tip != len(chain_joints):
        raise RobotModelError(f"tip_link {tip_link!r} must be at or after the last actuated joint")

    # Spheres, in document order.
    centers, radii, sphere_link, sphere_orig = [], [], [], []
    for ln, cols in links.items():
        m, T = merged[ln]
        for k, col in enumerate(cols):
            where = f"URDF link {ln!r} collision {k}"
            geom = col.find("geometry")
            shape = geom[0] if geom is not None and len(geom) else None
            if shape is None:
                raise RobotModelError(f"{where} has no <geometry> shape")
            if shape.tag != "sphere":
                if skip_nonsphere:
                    continue
                raise RobotModelError(
                    f"{where}: {shape.tag} collision geometry is not supported (spheres only; use a "
                    "spherized URDF or skip_nonsphere=True)"
                )
            r = _opt_float(shape, "radius", where)
            if r is None or r <= 0:
                raise RobotModelError(f"{where}: sphere radius must be > 0, got {shape.get('radius')!r}")
            c = _origin(col.find("origin"), where)[:3, 3]  # a sphere's rpy does not move it
            centers.append(T[:3, :3] @ c + T[:3, 3])
            radii.append(r)
            sphere_link.append(m)
            sphere_orig.append(ln)
    if not radii:
        raise RobotModelError("URDF has no sphere collision geometry on the chain")
    sphere_link = np.asarray(sphere_link, np.int32)

    lower, upper, vel = [], [], []
    for j in chain_joints:
        where = f"joint {j.name!r}"
        if j.type == "continuous":
            lo, hi = -float(continuous_limit), float(continuous_limit)
        else:
            if j.lower is None or j.upper is None:
                raise RobotModelError(f"revolute {where} needs <limit lower=... upper=...>")
            lo, hi = j.lower, j.upper
        if not lo < hi:
            raise RobotModelError(f"{where}: lower limit {lo} must be < upper limit {hi}")
        if j.velocity is not None and j.velocity <= 0:
            raise RobotModelError(f"{where}: velocity limit must be > 0, got {j.velocity}")
        if np.linalg.norm(j.axis) < 1e-9:
            raise RobotModelError(f"{where}: axis must be non-zero, got {j.axis}")
        lower.append(lo)
        upper.append(hi)
        vel.append(j.velocity if j.velocity is not None else np.pi)

    self_pair = None
    if info is not None:
        self_pair = _srdf_pairs(sphere_link, sphere_orig, info.disabled, set(links))
    return make_arm(
        T_parent_joint=np.stack(T_parent_joint),
        axis=np.stack([j.axis for j in chain_joints]),
        lower=np.asarray(lower),
        upper=np.asarray(upper),
        sphere_center=np.asarray(centers),
        sphere_radius=np.asarray(radii),
        sphere_link=sphere_link,
        T_world_base=T_world_base,
        T_link_tool=T_link_tool,
        velocity_limit=np.asarray(vel),
        acceleration_limit=acceleration_limit,
        self_pair=self_pair,
        name=root_el.get("name") or "urdf_arm",
        joint_names=[j.name for j in chain_joints],
        link_names=[base_frame] + [j.child for j in chain_joints],
    )


def _srdf_pairs(sphere_link: np.ndarray, sphere_orig: list[str], disabled: frozenset, link_set: set) -> np.ndarray:
    """[P, 2] sphere pairs: merged links not equal nor adjacent, original link pair not disabled."""
    for a, b in disabled:
        for ln in (a, b):
            if ln not in link_set:
                raise RobotModelError(f"SRDF disable_collisions names link {ln!r}, which is not in the URDF")
    S = len(sphere_link)
    i, j = np.triu_indices(S, k=1)
    keep = np.abs(sphere_link[i] - sphere_link[j]) > 1
    names = np.asarray(sphere_orig, dtype=object)
    dis = np.asarray([(min(a, b), max(a, b)) in disabled for a, b in zip(names[i], names[j])], bool)
    keep &= ~dis
    return np.stack([i[keep], j[keep]], -1).astype(np.int32).reshape(-1, 2)
