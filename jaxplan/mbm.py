"""MotionBenchMaker (MoveIt YAML) problem loader: planning scene + motion plan request → Scene, q_start, q_goal.

A MotionBenchMaker problem is a pair of MoveIt messages dumped as YAML:

* ``sceneNNNN.yaml``, a ``moveit_msgs/PlanningScene``: ``world.collision_objects[*]`` with
  ``primitives`` (``type`` box | cylinder | sphere, MoveIt ``dimensions``: box ``[x, y, z]`` full
  sizes, cylinder ``[height, radius]``, sphere ``[radius]``) and ``primitive_poses`` (``position``,
  ``orientation`` quaternion ``[x, y, z, w]``), optionally an object ``pose`` (the primitive poses are
  relative to it, MoveIt ≥ Noetic) and a ``header.frame_id`` (``world`` / empty, or a frame of
  ``fixed_frame_transforms``).
* ``requestNNNN.yaml``, a ``moveit_msgs/MotionPlanRequest``: ``start_state.joint_state`` (names,
  positions) and ``goal_constraints[0].joint_constraints`` (joint_name, position).

The data set (``ur5_problems.tar.bz2``: ``problems/<family>/sceneNNNN.yaml`` + ``requestNNNN.yaml``)
is read straight from the tarball by :func:`iter_mbm`, never extracted to disk.
"""

from __future__ import annotations

import os
import re
import tarfile
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import yaml

from .errors import SceneError
from .scene import Scene, from_primitives

__all__ = ["load_mbm", "iter_mbm", "list_mbm", "MBM_FAMILIES", "UR5_JOINT_NAMES", "quat_matrix"]

UR5_JOINT_NAMES = (
    "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
)
# The seven scene families of the MotionBenchMaker UR5 set (100 problems each).
MBM_FAMILIES = (
    "bookshelf_small_ur5", "bookshelf_tall_ur5", "bookshelf_thin_ur5", "box_ur5", "cage_ur5",
    "table_pick_ur5", "table_under_pick_ur5",
)
_WORLD_FRAMES = ("", "world", "/world")
_MEMBER = re.compile(r"(?:^|/)problems/([^/]+)/(scene|request)(\d+)\.yaml$")

_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_UNUSED_SCENE_KEYS = ("allowed_collision_matrix", "robot_state")


# ---------------------------------------------------------------------------------------------
# Small helpers.


def quat_matrix(q: Sequence[float], where: str = "orientation") -> np.ndarray:
    """[3, 3] rotation of a ROS quaternion ``[x, y, z, w]`` (normalised; must not be zero)."""
    q = _vec(q, 4, where)
    n = np.linalg.norm(q)
    if n < 1e-9:
        raise SceneError(f"{where}: quaternion must be non-zero, got {q.tolist()}")
    x, y, z, w = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _vec(v: Any, n: int, where: str) -> np.ndarray:
    try:
        a = np.asarray(v, float).reshape(-1)
    except (TypeError, ValueError):
        raise SceneError(f"{where}: expected {n} numbers, got {v!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise SceneError(f"{where}: expected {n} finite numbers, got {v!r}")
    return a


def _pose(p: Any, where: str) -> np.ndarray:
    """[4, 4] of a ``geometry_msgs/Pose`` dict (``position``, ``orientation`` [x, y, z, w]); None → identity."""
    T = np.eye(4)
    if p is None:
        return T
    if not isinstance(p, dict):
        raise SceneError(f"{where}: a pose must be a mapping with position/orientation, got {type(p).__name__}")
    T[:3, 3] = _vec(p.get("position", [0, 0, 0]), 3, f"{where} position")
    T[:3, :3] = quat_matrix(p.get("orientation", [0, 0, 0, 1]), f"{where} orientation")
    return T


def _drop_top_level(text: str, keys: Sequence[str]) -> str:
    """Removes top-level ``key:`` blocks (the key's line and its indented continuation) from YAML text.

    A PlanningScene's ``allowed_collision_matrix`` is ~400 booleans, most of the parse time, and
    unused here; block YAML keeps a top-level entry's content on lines that start with a space.
    """
    out, skip = [], False
    for line in text.splitlines(keepends=True):
        if line[:1] not in (" ", "\t", "\n", "\r", "#", "-", ""):  # a new top-level key
            skip = line.split(":", 1)[0].strip() in keys
        if not skip:
            out.append(line)
    return "".join(out)


def _as_dict(src: Any, what: str, drop: Sequence[str] = ()) -> dict:
    """A YAML document from a dict, a path, or YAML text (``drop``: top-level keys not needed)."""
    if isinstance(src, dict):
        return src
    if isinstance(src, bytes):
        text, where = src.decode("utf-8", errors="replace"), f"{what} bytes"
    elif isinstance(src, (str, os.PathLike)):
        path = os.fspath(src)
        if os.path.isfile(path):
            with open(path, encoding="utf-8") as f:
                text, where = f.read(), f"{what} file {path!r}"
        elif isinstance(src, str) and "\n" in src:
            text, where = src, f"{what} text"
        else:
            raise SceneError(f"{what} file {path!r} does not exist")
    else:
        raise SceneError(f"{what} must be a path, YAML text or a dict, got {type(src).__name__}")
    d = None
    if drop:
        try:
            d = yaml.load(_drop_top_level(text, drop), Loader=_Loader)
        except yaml.YAMLError:
            d = None  # unusual layout: parse the whole document below
    if not isinstance(d, dict):
        try:
            d = yaml.load(text, Loader=_Loader)
        except yaml.YAMLError as e:
            raise SceneError(f"{where} is not valid YAML: {e}") from None
    if not isinstance(d, dict):
        raise SceneError(f"{where} must hold a YAML mapping, got {type(d).__name__}")
    return d


# ---------------------------------------------------------------------------------------------
# Scene and request.


def _frames(scene: dict) -> dict[str, np.ndarray]:
    """Frame name → [4, 4] world pose, from ``fixed_frame_transforms`` (world = identity)."""
    frames = {f: np.eye(4) for f in _WORLD_FRAMES}
    for k, t in enumerate(scene.get("fixed_frame_transforms") or []):
        if not isinstance(t, dict):
            continue
        child = t.get("child_frame_id")
        parent = (t.get("header") or {}).get("frame_id", "")
        tr = t.get("transform") or {}
        T = np.eye(4)
        T[:3, 3] = _vec(tr.get("translation", [0, 0, 0]), 3, f"fixed_frame_transforms[{k}] translation")
        T[:3, :3] = quat_matrix(tr.get("rotation", [0, 0, 0, 1]), f"fixed_frame_transforms[{k}] rotation")
        if child in _WORLD_FRAMES:
            continue  # the planning frame itself
        if parent not in frames:
            raise SceneError(f"fixed_frame_transforms[{k}]: parent frame {parent!r} of {child!r} is unknown")
        frames[child] = frames[parent] @ T
    return frames


def _mbm_scene(scene: dict) -> Scene:
    """Builds the :class:`Scene` of a PlanningScene mapping."""
    world = scene.get("world")
    if not isinstance(world, dict):
        raise SceneError("planning scene has no 'world' mapping")
    objects = world.get("collision_objects") or []
    if not isinstance(objects, list):
        raise SceneError(f"world.collision_objects must be a list, got {type(objects).__name__}")
    frames = _frames(scene)
    acc: dict[str, list] = {"box": [], "cylinder": [], "sphere": []}
    for k, obj in enumerate(objects):
        if not isinstance(obj, dict):
            raise SceneError(f"collision_objects[{k}] must be a mapping, got {type(obj).__name__}")
        oid = obj.get("id", f"#{k}")
        if obj.get("meshes") or obj.get("planes"):
            raise SceneError(f"collision object {oid!r}: meshes and planes are not supported (primitives only)")
        frame = (obj.get("header") or {}).get("frame_id", "")
        if frame not in frames:
            raise SceneError(f"collision object {oid!r}: frame_id {frame!r} is unknown (world or a fixed frame)")
        T_obj = frames[frame] @ _pose(obj.get("pose"), f"object {oid!r} pose")
        prims = obj.get("primitives") or []
        poses = obj.get("primitive_poses") or []
        if len(prims) != len(poses):
            raise SceneError(f"collision object {oid!r}: {len(prims)} primitives but {len(poses)} primitive_poses")
        for p, (prim, pose) in enumerate(zip(prims, poses)):
            where = f"object {oid!r} primitive {p}"
            if not isinstance(prim, dict):
                raise SceneError(f"{where} must be a mapping, got {prim!r}")
            T = T_obj @ _pose(pose, where)
            kind = prim.get("type")
            dims = prim.get("dimensions")
            if kind == "box":
                acc["box"].append((T[:3, 3], T[:3, :3], 0.5 * _vec(dims, 3, f"{where} box dimensions")))
            elif kind == "cylinder":
                h, r = _vec(dims, 2, f"{where} cylinder dimensions [height, radius]")
                acc["cylinder"].append((T[:3, 3], T[:3, :3], r, 0.5 * h))
            elif kind == "sphere":
                acc["sphere"].append((T[:3, 3], _vec(dims, 1, f"{where} sphere dimensions [radius]")[0]))
            else:
                raise SceneError(f"{where}: unknown primitive type {kind!r}; allowed: box, cylinder, sphere")

    def cols(kind: str):
        rows = acc[kind]
        return tuple(np.asarray(c) for c in zip(*rows)) if rows else None

    try:
        return from_primitives(boxes=cols("box"), cylinders=cols("cylinder"), spheres=cols("sphere"))
    except SceneError:
        raise
    except ValueError as e:  # InputError from the shared checks (non-positive size, ...)
        raise SceneError(f"planning scene: {e}") from None


def _joint_values(names: Any, positions: Any, joint_names: Sequence[str], where: str) -> np.ndarray:
    if not isinstance(names, list) or not isinstance(positions, list) or len(names) != len(positions):
        raise SceneError(f"{where}: needs equal-length name and position lists, got {names!r}, {positions!r}")
    vals = dict(zip(names, positions))
    missing = [j for j in joint_names if j not in vals]
    if missing:
        raise SceneError(f"{where}: missing joint(s) {missing} (has {list(names)})")
    return _vec([vals[j] for j in joint_names], len(joint_names), where)


def _mbm_request(req: dict, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    js = (req.get("start_state") or {}).get("joint_state")
    if not isinstance(js, dict):
        raise SceneError("motion plan request has no start_state.joint_state")
    q_start = _joint_values(js.get("name"), js.get("position"), joint_names, "start_state.joint_state")
    goals = req.get("goal_constraints")
    if not isinstance(goals, list) or not goals or not isinstance(goals[0], dict):
        raise SceneError("motion plan request has no goal_constraints[0]")
    jc = goals[0].get("joint_constraints")
    if not isinstance(jc, list) or not all(isinstance(c, dict) for c in jc):
        raise SceneError("goal_constraints[0].joint_constraints must be a list of {joint_name, position}")
    q_goal = _joint_values(
        [c.get("joint_name") for c in jc], [c.get("position") for c in jc], joint_names, "goal_constraints[0].joint_constraints"
    )
    return q_start, q_goal


def load_mbm(
    scene_yaml: Any, request_yaml: Any, *, joint_names: Sequence[str] | None = None
) -> tuple[Scene, np.ndarray, np.ndarray]:
    """Loads one MotionBenchMaker problem.

    Args:
      scene_yaml: the PlanningScene: a path, YAML text, or an already-parsed dict.
      request_yaml: the MotionPlanRequest: a path, YAML text, or an already-parsed dict.
      joint_names: the arm's joint order (default :data:`UR5_JOINT_NAMES`); joint values are mapped
        onto it by name, other joints (the gripper's) are ignored.

    Returns:
      ``(scene, q_start [n], q_goal [n])``: obstacles in the world (planning) frame, metres; joint
      values in rad, float64. Boxes keep their orientation with half-extents = dimensions / 2;
      cylinders have axis = local z and half_length = height / 2.

    Raises:
      SceneError: missing file, malformed YAML, unknown primitive type, bad dimensions or poses,
        a joint missing from the start state or goal.

    Example:
      >>> scene, q0, q1 = load_mbm("problems/box_ur5/scene0001.yaml", "problems/box_ur5/request0001.yaml")
    """
    joint_names = tuple(joint_names) if joint_names is not None else UR5_JOINT_NAMES
    scene = _mbm_scene(_as_dict(scene_yaml, "MBM scene", _UNUSED_SCENE_KEYS))
    q_start, q_goal = _mbm_request(_as_dict(request_yaml, "MBM request"), joint_names)
    return scene, q_start, q_goal


# ---------------------------------------------------------------------------------------------
# The data set.


def _read_members(path: str) -> dict[tuple[str, int, str], bytes]:
    """(family, index, 'scene'|'request') → file bytes, from a tarball (one pass) or a folder."""
    out: dict[tuple[str, int, str], bytes] = {}
    if os.path.isdir(path):
        for dirpath, _, files in os.walk(path):
            for fn in files:
                full = os.path.join(dirpath, fn)
                m = _MEMBER.search(full.replace(os.sep, "/"))
                if m:
                    with open(full, "rb") as f:
                        out[(m.group(1), int(m.group(3)), m.group(2))] = f.read()
        return out
    if not os.path.isfile(path):
        raise SceneError(f"MotionBenchMaker data {path!r} does not exist (a .tar.bz2 or an extracted folder)")
    try:
        # Stream mode: bz2 has no random access, so read every member in one sequential pass.
        with tarfile.open(path, "r|*") as tar:
            for member in tar:
                m = _MEMBER.search(member.name)
                if m and member.isfile():
                    f = tar.extractfile(member)
                    out[(m.group(1), int(m.group(3)), m.group(2))] = f.read()
    except (tarfile.TarError, OSError, EOFError) as e:
        raise SceneError(f"MotionBenchMaker archive {path!r} cannot be read: {e}") from None
    return out


def list_mbm(path: str | os.PathLike) -> list[tuple[str, int]]:
    """Sorted ``(family, index)`` of every complete problem (scene and request present) under ``path``."""
    members = _read_members(os.fspath(path))
    return sorted({(f, i) for (f, i, _) in members if (f, i, "scene") in members and (f, i, "request") in members})


def iter_mbm(
    path: str | os.PathLike,
    *,
    families: Sequence[str] | None = None,
    joint_names: Sequence[str] | None = None,
) -> Iterator[tuple[str, int, Scene, np.ndarray, np.ndarray]]:
    """Iterates over the problems of a MotionBenchMaker set, sorted by family then index.

    Args:
      path: the ``.tar.bz2`` (read in memory, not extracted) or an extracted folder holding
        ``problems/<family>/sceneNNNN.yaml`` and ``requestNNNN.yaml``.
      families: only these families (default: every family found).
      joint_names: passed to :func:`load_mbm`.

    Yields:
      ``(family, index, scene, q_start [n], q_goal [n])``.

    Raises:
      SceneError: unreadable archive, a scene without its request (or vice versa), a bad problem
        (the message names the family and index).
    """
    members = _read_members(os.fspath(path))
    keys = sorted({(f, i) for (f, i, _) in members})
    if not keys:
        raise SceneError(f"no problems/<family>/sceneNNNN.yaml found in {os.fspath(path)!r}")
    for f, i in keys:
        if families is not None and f not in families:
            continue
        for part in ("scene", "request"):
            if (f, i, part) not in members:
                raise SceneError(f"MotionBenchMaker problem {f}/{i:04d} has no {part}{i:04d}.yaml")
        try:
            scene, q0, q1 = load_mbm(
                _as_dict(members[(f, i, "scene")], f"{f}/scene{i:04d}.yaml", _UNUSED_SCENE_KEYS),
                _as_dict(members[(f, i, "request")], f"{f}/request{i:04d}.yaml"),
                joint_names=joint_names,
            )
        except SceneError as e:
            raise SceneError(f"MotionBenchMaker problem {f}/{i:04d}: {e}") from None
        yield f, i, scene, q0, q1
