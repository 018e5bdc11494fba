"""MJCF export and import of scenes (and of the arm), the bridge to MuJoCo and MJX.

:func:`to_mjcf` writes the arm as a chain of bodies with hinge joints (the arm's joints are the
first ``n`` entries of ``qpos``) whose collision geoms are exactly the arm's spheres, and every
obstacle as a static world geom of the same primitive type and size. Collision filtering is set so
that MuJoCo checks exactly what jaxplan checks:

* arm geoms: ``contype=1 conaffinity=2``; obstacle geoms (and the ground): ``contype=2
  conaffinity=1`` — so arm–obstacle pairs collide, arm–arm and obstacle–obstacle pairs do not;
* self-collision: one explicit ``<contact><pair>`` per sphere pair of ``arm.self_pair``.

The JAX model is then conservative with respect to this MJCF (free in JAX ⇒ free in MuJoCo): it
uses the same spheres, exact distances for every primitive but the ellipsoid, and a lower bound for
that (:func:`jaxplan.geometry.point_ellipsoid`).
"""

from __future__ import annotations

import numpy as np

from .errors import InputError, SceneError
from .kinematics import Arm
from .scene import Scene, as_primitives, from_primitives

ARM_GEOM = "arm_s{}"  # name of the geom of arm sphere i
_OBS_ATTR = 'contype="2" conaffinity="1"'
_ARM_ATTR = 'contype="1" conaffinity="2"'


def _f(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(x))


def _xyaxes(R: np.ndarray) -> str:
    return _f(np.concatenate([R[:, 0], R[:, 1]]))


def _obstacle_geoms(scene: Scene) -> list[str]:
    p = as_primitives(scene)
    out = []
    rgba = {
        "sphere": "0.85 0.2 0.15 1",
        "capsule": "0.45 0.3 0.15 1",
        "box": "0.6 0.6 0.6 1",
        "cylinder": "0.4 0.28 0.15 1",
        "ellipsoid": "0.2 0.6 0.2 0.6",
    }
    for i, (c, r) in enumerate(zip(p["sphere"]["center"], p["sphere"]["radius"])):
        out.append(f'<geom name="sphere_{i}" type="sphere" pos="{_f(c)}" size="{_f(r)}" rgba="{rgba["sphere"]}" {_OBS_ATTR}/>')
    for i, (a, b, r) in enumerate(zip(p["capsule"]["a"], p["capsule"]["b"], p["capsule"]["radius"])):
        if np.linalg.norm(b - a) < 1e-9:  # a degenerate capsule is a sphere
            out.append(f'<geom name="capsule_{i}" type="sphere" pos="{_f(a)}" size="{_f(r)}" rgba="{rgba["capsule"]}" {_OBS_ATTR}/>')
        else:
            out.append(
                f'<geom name="capsule_{i}" type="capsule" fromto="{_f(np.concatenate([a, b]))}" size="{_f(r)}" '
                f'rgba="{rgba["capsule"]}" {_OBS_ATTR}/>'
            )
    for i, (c, R, h) in enumerate(zip(p["box"]["center"], p["box"]["rot"], p["box"]["half"])):
        out.append(
            f'<geom name="box_{i}" type="box" pos="{_f(c)}" xyaxes="{_xyaxes(R)}" size="{_f(h)}" rgba="{rgba["box"]}" {_OBS_ATTR}/>'
        )
    cyl = p["cylinder"]
    for i, (c, R, r, h) in enumerate(zip(cyl["center"], cyl["rot"], cyl["radius"], cyl["half_length"])):
        out.append(
            f'<geom name="cylinder_{i}" type="cylinder" pos="{_f(c)}" xyaxes="{_xyaxes(R)}" size="{_f([r, h])}" '
            f'rgba="{rgba["cylinder"]}" {_OBS_ATTR}/>'
        )
    for i, (c, R, r) in enumerate(zip(p["ellipsoid"]["center"], p["ellipsoid"]["rot"], p["ellipsoid"]["radii"])):
        out.append(
            f'<geom name="ellipsoid_{i}" type="ellipsoid" pos="{_f(c)}" xyaxes="{_xyaxes(R)}" size="{_f(r)}" '
            f'rgba="{rgba["ellipsoid"]}" {_OBS_ATTR}/>'
        )
    if len(p["ground"]["z"]):
        out.append(f'<geom name="ground" type="plane" pos="0 0 {_f(p["ground"]["z"][0])}" size="5 5 0.1" material="grid" {_OBS_ATTR}/>')
    for i, (c, r) in enumerate(zip(p["target"]["center"], p["target"]["radius"])):
        out.append(f'<site name="target_{i}" type="sphere" pos="{_f(c)}" size="{_f(r)}" rgba="1 0.8 0 1"/>')
    return out


def _arm_bodies(arm: Arm) -> tuple[list[str], list[str]]:
    """Body XML lines of the arm chain and the ``<contact>`` pair lines."""
    n = arm.n_joints
    T_pj = np.asarray(arm.T_parent_joint, float)
    axis = np.asarray(arm.axis, float)
    lo, hi = np.asarray(arm.lower, float), np.asarray(arm.upper, float)
    centers, radii = np.asarray(arm.sphere_center, float), np.asarray(arm.sphere_radius, float)
    link = np.asarray(arm.sphere_link)
    Tb = np.asarray(arm.T_world_base, float)

    def spheres(k: int, indent: str) -> list[str]:
        return [
            f'{indent}<geom name="{ARM_GEOM.format(s)}" type="sphere" pos="{_f(centers[s])}" size="{_f(radii[s])}" '
            f'rgba="0.3 0.45 0.85 0.9" {_ARM_ATTR}/>'
            for s in np.where(link == k)[0]
        ]

    lines = [f'<body name="{arm.link_names[0]}" pos="{_f(Tb[:3, 3])}" xyaxes="{_xyaxes(Tb[:3, :3])}">']
    lines += spheres(0, "  ")
    for i in range(n):
        ind = "  " * (i + 1)
        T = T_pj[i]
        lines.append(f'{ind}<body name="{arm.link_names[i + 1]}" pos="{_f(T[:3, 3])}" xyaxes="{_xyaxes(T[:3, :3])}">')
        lines.append(
            f'{ind}  <joint name="{arm.joint_names[i]}" type="hinge" axis="{_f(axis[i])}" range="{_f([lo[i], hi[i]])}" limited="true"/>'
        )
        lines += spheres(i + 1, ind + "  ")
    Tt = np.asarray(arm.T_link_tool, float)
    lines.append(f'{"  " * (n + 1)}<site name="tool" pos="{_f(Tt[:3, 3])}" xyaxes="{_xyaxes(Tt[:3, :3])}" size="0.01"/>')
    for i in range(n, -1, -1):
        lines.append("  " * i + "</body>")
    pairs = [
        f'<pair geom1="{ARM_GEOM.format(int(a))}" geom2="{ARM_GEOM.format(int(b))}"/>' for a, b in np.asarray(arm.self_pair)
    ]
    return lines, pairs


def to_mjcf(scene: Scene, arm: Arm | None = None, *, model_name: str = "jaxplan") -> str:
    """MJCF of the scene's obstacles (static world geoms) and, when given, the arm.

    Args:
      scene: unbatched scene.
      arm: the arm, or None for obstacles only.

    Returns:
      An MJCF string that ``mujoco.MjModel.from_xml_string`` loads and ``python -m mujoco.viewer``
      shows; the arm's joints are the first ``n`` entries of ``qpos``.

    Example:
      >>> model = mujoco.MjModel.from_xml_string(jp.scenes.to_mjcf(scene, arm))
    """
    if np.ndim(scene.ground_z) != 0:
        raise SceneError(f"to_mjcf takes one scene, got a batch (ground_z shape {np.shape(scene.ground_z)})")
    body, pairs = _arm_bodies(arm) if arm is not None else ([], [])
    world = _obstacle_geoms(scene)
    xml = [
        f'<mujoco model="{model_name}">',
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option timestep="0.002" gravity="0 0 0"/>',
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" rgb1="0.35 0.3 0.2" rgb2="0.3 0.25 0.18" width="256" height="256"/>',
        '    <material name="grid" texture="grid" texrepeat="8 8"/>',
        "  </asset>",
        "  <worldbody>",
        '    <light pos="0 0 3" dir="0 0 -1" directional="true"/>',
    ]
    xml += ["    " + line for line in body + world]
    xml.append("  </worldbody>")
    if pairs:
        xml += ["  <contact>"] + ["    " + p for p in pairs] + ["  </contact>"]
    xml.append("</mujoco>")
    return "\n".join(xml) + "\n"


def from_mjcf(xml: str) -> Scene:
    """Reads the obstacles and pick targets of an MJCF model back into a :class:`Scene`.

    MuJoCo itself compiles the model, so every orientation form it accepts is understood. Obstacles
    are the geoms of static bodies (welded to the world) that carry no jointed descendants; sites
    named ``target_*`` are pick targets; a horizontal plane is the ground.

    Raises:
      SceneError: the XML does not compile, or a geom type has no jaxplan primitive (mesh, hfield,
        sdf) or a plane is not horizontal — naming the geom.
    """
    import re

    import mujoco

    root = re.search(r"<\s*([A-Za-z_][\w.-]*)", re.sub(r"<\?.*?\?>|<!--.*?-->", "", str(xml), flags=re.DOTALL))
    if root is not None and root.group(1) != "mujoco":  # MuJoCo also compiles URDF: not a scene
        raise SceneError(f"an MJCF scene must have a <mujoco> root element, got <{root.group(1)}>")
    try:
        m = mujoco.MjModel.from_xml_string(xml)
    except Exception as e:  # mujoco raises ValueError with the parser message
        raise SceneError(f"MJCF does not load in MuJoCo: {e}") from None
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    has_joint_below = np.zeros(m.nbody, bool)
    for j in range(m.njnt):
        b = m.jnt_bodyid[j]
        while b > 0:
            has_joint_below[b] = True
            b = m.body_parentid[b]
    G = mujoco.mjtGeom
    prims: dict[str, list] = {k: [] for k in ("sphere", "capsule", "box", "cylinder", "ellipsoid")}
    ground = None
    for g in range(m.ngeom):
        b = m.geom_bodyid[g]
        if m.body_weldid[b] != 0 or has_joint_below[b]:
            continue
        t, size = m.geom_type[g], m.geom_size[g]
        pos, R = d.geom_xpos[g].copy(), d.geom_xmat[g].reshape(3, 3).copy()
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}"
        if t == G.mjGEOM_SPHERE:
            prims["sphere"].append((pos, size[0]))
        elif t == G.mjGEOM_CAPSULE:
            # MuJoCo orients a fromto capsule with +z pointing from "to" back to "from".
            prims["capsule"].append((pos + R[:, 2] * size[1], pos - R[:, 2] * size[1], size[0]))
        elif t == G.mjGEOM_BOX:
            prims["box"].append((pos, R, size[:3]))
        elif t == G.mjGEOM_CYLINDER:
            prims["cylinder"].append((pos, R, size[0], size[1]))
        elif t == G.mjGEOM_ELLIPSOID:
            prims["ellipsoid"].append((pos, R, size[:3]))
        elif t == G.mjGEOM_PLANE:
            if abs(R[2, 2] - 1.0) > 1e-6:
                raise SceneError(f"plane {name!r} is not horizontal; jaxplan's ground is the half-space z <= z0")
            ground = float(pos[2])
        else:
            raise SceneError(f"geom {name!r} has type {G(t).name}, which jaxplan does not support (sphere, capsule, box, cylinder, ellipsoid, plane)")
    targets = []
    for s in range(m.nsite):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) or ""
        if name.startswith("target_"):
            targets.append((d.site_xpos[s].copy(), m.site_size[s][0]))

    def cols(kind):
        rows = prims[kind]
        return tuple(np.array([r[i] for r in rows]) for i in range(len(rows[0]))) if rows else None

    try:
        return from_primitives(
            spheres=cols("sphere"),
            capsules=cols("capsule"),
            boxes=cols("box"),
            cylinders=cols("cylinder"),
            ellipsoids=cols("ellipsoid"),
            ground_z=ground,
            targets=(np.array([t[0] for t in targets]), np.array([t[1] for t in targets])) if targets else None,
        )
    except SceneError:
        raise
    except InputError as e:  # sizes MuJoCo accepts but jaxplan does not (absurd, ...)
        raise SceneError(f"MJCF scene: {e}") from None
