"""The :class:`Scene` pytree: obstacle primitives as padded arrays with masks, plus pick targets.

Every primitive kind is stored as fixed-capacity arrays and a boolean mask, so scenes with different
numbers of obstacles pad to a common size and batch under ``vmap`` (STYLE §9). Units are metres, the
world frame is z-up. Kinds (and their MJCF counterparts, see :mod:`jaxplan.mjcf`):

=========  =============================================  ====================
kind       arrays                                          MJCF geom
=========  =============================================  ====================
sphere     center [N,3], radius [N]                        ``sphere``
capsule    a [N,3], b [N,3] (segment ends), radius [N]      ``capsule`` fromto
box        center [N,3], rot [N,3,3], half [N,3]            ``box``
cylinder   center [N,3], rot [N,3,3], radius, half_length   ``cylinder`` (axis z)
ellipsoid  center [N,3], rot [N,3,3], radii [N,3]           ``ellipsoid``
ground     ground_z scalar, has_ground                      ``plane`` (z up)
=========  =============================================  ====================

Pick targets (fruit to pick) are *not* obstacles: ``target`` [T, 3] centres, ``target_radius`` [T].
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import tempfile
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import as_float_array, check_positive
from .errors import InputError, SceneError

Array = jax.Array

KINDS = ("sphere", "capsule", "box", "cylinder", "ellipsoid")
# Scene fields of each kind, in order; the last one is the mask.
KIND_FIELDS: dict[str, tuple[str, ...]] = {
    "sphere": ("sphere_center", "sphere_radius", "sphere_mask"),
    "capsule": ("capsule_a", "capsule_b", "capsule_radius", "capsule_mask"),
    "box": ("box_center", "box_rot", "box_half", "box_mask"),
    "cylinder": ("cylinder_center", "cylinder_rot", "cylinder_radius", "cylinder_half_length", "cylinder_mask"),
    "ellipsoid": ("ellipsoid_center", "ellipsoid_rot", "ellipsoid_radii", "ellipsoid_mask"),
}
# Trailing shape of each field (after the [N] axis).
_TAIL = {
    "center": (3,), "radius": (), "mask": (), "a": (3,), "b": (3,), "rot": (3, 3), "half": (3,),
    "half_length": (), "radii": (3,),
}
_DATA_FIELDS = [f for k in KINDS for f in KIND_FIELDS[k]] + ["ground_z", "has_ground", "target", "target_radius", "target_mask"]
FORMAT_VERSION = 1
MAX_SIZE = 100.0  # m: any primitive larger than this is rejected as absurd


def _tail(field: str) -> tuple[int, ...]:
    return _TAIL[field.split("_", 1)[1]]


@functools.partial(jax.tree_util.register_dataclass, data_fields=_DATA_FIELDS, meta_fields=[])
@dataclasses.dataclass(frozen=True)
class Scene:
    """Obstacles and pick targets; see the module docstring for the fields. Masks are bool."""

    sphere_center: Array
    sphere_radius: Array
    sphere_mask: Array
    capsule_a: Array
    capsule_b: Array
    capsule_radius: Array
    capsule_mask: Array
    box_center: Array
    box_rot: Array
    box_half: Array
    box_mask: Array
    cylinder_center: Array
    cylinder_rot: Array
    cylinder_radius: Array
    cylinder_half_length: Array
    cylinder_mask: Array
    ellipsoid_center: Array
    ellipsoid_rot: Array
    ellipsoid_radii: Array
    ellipsoid_mask: Array
    ground_z: Array
    has_ground: Array
    target: Array
    target_radius: Array
    target_mask: Array

    def replace(self, **kw) -> Scene:
        """Returns a copy with fields replaced."""
        return dataclasses.replace(self, **kw)

    def capacity(self, kind: str) -> int:
        """Padded size of one primitive kind."""
        return int(getattr(self, KIND_FIELDS[kind][-1]).shape[-1])

    def count(self, kind: str) -> int:
        """Number of real (unmasked) primitives of one kind (host; unbatched scenes)."""
        return int(np.sum(np.asarray(getattr(self, KIND_FIELDS[kind][-1]))))

    @property
    def n_obstacles(self) -> int:
        """Total number of real obstacles, ground not included (host; unbatched scenes)."""
        return sum(self.count(k) for k in KINDS)


def _pad(a: np.ndarray, n: int, fill: float = 0.0) -> np.ndarray:
    out = np.full((n,) + a.shape[1:], fill, dtype=a.dtype)
    out[: len(a)] = a
    return out


def _rotations(rot: Any, n: int, name: str) -> np.ndarray:
    if rot is None:
        return np.tile(np.eye(3), (n, 1, 1))
    R = as_float_array(rot, name, (3, 3)).reshape(-1, 3, 3)
    if len(R) != n:
        raise SceneError(f"{name} must have {n} rotations, got {len(R)}")
    err = np.abs(np.einsum("nij,nkj->nik", R, R) - np.eye(3)).max(initial=0.0)
    if err > 1e-4 or np.any(np.linalg.det(R) < 0):
        raise SceneError(f"{name} must be proper rotation matrices (R Rᵀ = I, det = +1); worst error {err:.2g}")
    return R


def _column(x: Any, name: str, tail: tuple[int, ...], n: int | None) -> np.ndarray:
    a = as_float_array(x, name, tail)
    a = a.reshape((-1,) + tail)
    if n is not None and len(a) != n:
        raise SceneError(f"{name} must have {n} entries (one per primitive), got {len(a)}")
    return a


def from_primitives(
    spheres: tuple | None = None,
    boxes: tuple | None = None,
    capsules: tuple | None = None,
    cylinders: tuple | None = None,
    ellipsoids: tuple | None = None,
    ground_z: float | None = None,
    targets: tuple | np.ndarray | None = None,
    *,
    capacity: dict[str, int] | None = None,
) -> Scene:
    """Builds a :class:`Scene` from arrays or lists (metres, world frame).

    Args:
      spheres: ``(centers [N, 3], radii [N])``.
      boxes: ``(centers [N, 3], rotations [N, 3, 3] | None, half_extents [N, 3])``.
      capsules: ``(p0 [N, 3], p1 [N, 3], radii [N])``.
      cylinders: ``(centers [N, 3], rotations [N, 3, 3] | None, radii [N], half_lengths [N])``; axis = local z.
      ellipsoids: ``(centers [N, 3], rotations [N, 3, 3] | None, semi_axes [N, 3])``.
      ground_z: height of a ground half-space ``z <= ground_z`` (None: no ground).
      targets: pick targets ``(centers [T, 3], radii [T])`` or centres [T, 3] (radius 0.04 m).
      capacity: optional padded size per kind (``{"sphere": 64}``); default = count (a kind the scene
        lacks gets no slots, so the checks compile no kernel for it; spheres get at least one slot).

    Raises:
      SceneError / InputError: wrong shapes, NaN, radii or sizes not > 0 or absurd (> 100 m).
    """
    capacity = capacity or {}
    cols: dict[str, np.ndarray] = {}

    def put(kind: str, arrays: list[np.ndarray]) -> None:
        n = len(arrays[0])
        cap = int(capacity.get(kind, max(n, 1) if kind == "sphere" else n))  # one masked sphere slot keeps an empty scene's tables non-empty
        if cap < n:
            raise SceneError(f"capacity[{kind!r}] = {cap} is smaller than the {n} {kind}s given")
        for field, arr in zip(KIND_FIELDS[kind][:-1], arrays):
            fill = 1.0 if field.endswith(("radius", "half", "half_length", "radii")) else 0.0
            padded = _pad(arr, cap, fill)
            if field.endswith("rot"):
                padded[n:] = np.eye(3)
            cols[field] = padded
        cols[KIND_FIELDS[kind][-1]] = np.arange(cap) < n

    def sizes(a: np.ndarray, name: str) -> np.ndarray:
        check_positive(a, name, max_value=MAX_SIZE)
        return a

    if spheres is not None:
        c = _column(spheres[0], "spheres centers", (3,), None)
        put("sphere", [c, sizes(_column(spheres[1], "spheres radii", (), len(c)), "spheres radii")])
    else:
        put("sphere", [np.zeros((0, 3)), np.zeros(0)])
    if capsules is not None:
        a = _column(capsules[0], "capsules p0", (3,), None)
        b = _column(capsules[1], "capsules p1", (3,), len(a))
        put("capsule", [a, b, sizes(_column(capsules[2], "capsules radii", (), len(a)), "capsules radii")])
    else:
        put("capsule", [np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)])
    if boxes is not None:
        c = _column(boxes[0], "boxes centers", (3,), None)
        R = _rotations(boxes[1], len(c), "boxes rotations")
        put("box", [c, R, sizes(_column(boxes[2], "boxes half_extents", (3,), len(c)), "boxes half_extents")])
    else:
        put("box", [np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3))])
    if cylinders is not None:
        c = _column(cylinders[0], "cylinders centers", (3,), None)
        R = _rotations(cylinders[1], len(c), "cylinders rotations")
        r = sizes(_column(cylinders[2], "cylinders radii", (), len(c)), "cylinders radii")
        h = sizes(_column(cylinders[3], "cylinders half_lengths", (), len(c)), "cylinders half_lengths")
        put("cylinder", [c, R, r, h])
    else:
        put("cylinder", [np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), np.zeros(0)])
    if ellipsoids is not None:
        c = _column(ellipsoids[0], "ellipsoids centers", (3,), None)
        R = _rotations(ellipsoids[1], len(c), "ellipsoids rotations")
        put("ellipsoid", [c, R, sizes(_column(ellipsoids[2], "ellipsoids semi_axes", (3,), len(c)), "ellipsoids semi_axes")])
    else:
        put("ellipsoid", [np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3))])
    if not any(len(cols[KIND_FIELDS[k][-1]]) for k in KINDS):
        raise SceneError("a scene needs at least one obstacle slot (a masked one will do): capacity = {'sphere': 0} and no primitives leave none")

    if targets is None:
        tc, tr = np.zeros((0, 3)), np.zeros(0)
    elif isinstance(targets, tuple):
        tc = _column(targets[0], "targets centers", (3,), None)
        tr = sizes(_column(targets[1], "targets radii", (), len(tc)), "targets radii")
    else:
        tc = _column(targets, "targets", (3,), None)
        tr = np.full(len(tc), 0.04)
    tcap = int(capacity.get("target", max(len(tc), 1)))
    cols["target"] = _pad(tc, tcap)
    cols["target_radius"] = _pad(tr, tcap, 1.0)
    cols["target_mask"] = np.arange(tcap) < len(tc)
    if ground_z is not None:
        gz = as_float_array(ground_z, "ground_z")
        if gz.shape != ():
            raise SceneError(f"ground_z must be a scalar, got shape {gz.shape}")
    cols["ground_z"] = np.asarray(0.0 if ground_z is None else float(ground_z))
    cols["has_ground"] = np.asarray(ground_z is not None)
    return _to_jax(cols)


def _to_jax(cols: dict[str, np.ndarray]) -> Scene:
    out = {}
    for k, v in cols.items():
        v = np.asarray(v)
        out[k] = jnp.asarray(v, jnp.bool_) if v.dtype == np.bool_ else jnp.asarray(v, jnp.float32)
    return Scene(**out)


def as_primitives(scene: Scene) -> dict[str, dict[str, np.ndarray]]:
    """The real (unmasked) primitives of an unbatched scene as numpy arrays, by kind."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for kind in KINDS:
        fields = KIND_FIELDS[kind]
        m = np.asarray(getattr(scene, fields[-1]))
        out[kind] = {f.split("_", 1)[1]: np.asarray(getattr(scene, f), float)[m] for f in fields[:-1]}
    tm = np.asarray(scene.target_mask)
    out["target"] = {"center": np.asarray(scene.target, float)[tm], "radius": np.asarray(scene.target_radius, float)[tm]}
    out["ground"] = {"z": np.asarray([float(scene.ground_z)] if bool(scene.has_ground) else [], float)}
    return out


def _from_kind_dict(prims: dict[str, dict[str, Any]], capacity: dict[str, int] | None = None) -> Scene:
    def get(kind: str, *keys: str):
        d = prims.get(kind)
        if d is None or len(np.asarray(d.get(keys[0], []))) == 0:
            return None
        return tuple(d.get(k) for k in keys)

    g = prims.get("ground", {}).get("z", [])
    t = prims.get("target")
    return from_primitives(
        spheres=get("sphere", "center", "radius"),
        capsules=get("capsule", "a", "b", "radius"),
        boxes=get("box", "center", "rot", "half"),
        cylinders=get("cylinder", "center", "rot", "radius", "half_length"),
        ellipsoids=get("ellipsoid", "center", "rot", "radii"),
        ground_z=float(as_float_array(g, "ground z").reshape(-1)[0]) if np.size(g) else None,
        targets=(t["center"], t["radius"]) if t is not None and len(np.asarray(t["center"])) else None,
        capacity=capacity,
    )


def pad(scene: Scene, capacity: dict[str, int]) -> Scene:
    """Pads an unbatched scene to at least ``capacity[kind]`` primitives per kind (and ``"target"``)."""
    cap = {k: max(scene.capacity(k), capacity.get(k, 0)) for k in KINDS}
    cap["target"] = max(int(scene.target.shape[-2]), capacity.get("target", 0))
    return _from_kind_dict(as_primitives(scene), cap)


def stack(scenes: Sequence[Scene]) -> Scene:
    """Pads scenes to common capacities and stacks them on a new leading batch axis."""
    if len(scenes) == 0:
        raise SceneError("stack needs at least one scene, got 0")
    cap = {k: max(s.capacity(k) for s in scenes) for k in KINDS}
    cap["target"] = max(int(s.target.shape[-2]) for s in scenes)
    # A scene repeated (one per problem) is padded and copied to the host once; one at capacity is not padded.
    # Stacked on the host: jnp.stack would compile anew for every count of scenes.
    host: dict[int, Scene] = {}
    for s in scenes:
        if id(s) not in host:
            full = all(s.capacity(k) == cap[k] for k in KINDS) and int(s.target.shape[-2]) == cap["target"]
            host[id(s)] = jax.tree.map(np.asarray, s if full else pad(s, cap))
    return jax.tree.map(lambda *xs: jnp.asarray(np.stack(xs)), *[host[id(s)] for s in scenes])


# ---------------------------------------------------------------------------------------------
# JSON save / load (versioned, validated).


def to_dict(scene: Scene) -> dict[str, Any]:
    """JSON-ready dictionary of an unbatched scene (format version :data:`FORMAT_VERSION`)."""
    prims = as_primitives(scene)
    return {
        "format": "jaxplan.scene",
        "version": FORMAT_VERSION,
        "primitives": {k: {f: v.tolist() for f, v in d.items()} for k, d in prims.items()},
    }


_ALLOWED_KEYS = {k: {f.split("_", 1)[1] for f in KIND_FIELDS[k][:-1]} for k in KINDS}
_ALLOWED_KEYS["target"] = {"center", "radius"}
_ALLOWED_KEYS["ground"] = {"z"}


def from_dict(d: Any) -> Scene:
    """Validates and builds a scene from :func:`to_dict`'s output.

    Raises:
      SceneError: wrong format tag or version, unknown kinds or fields, bad arrays.
    """
    if not isinstance(d, dict) or d.get("format") != "jaxplan.scene":
        raise SceneError("not a jaxplan scene: expected a JSON object with \"format\": \"jaxplan.scene\"")
    if d.get("version") != FORMAT_VERSION:
        raise SceneError(f"scene format version {d.get('version')!r} is not supported (this jaxplan reads {FORMAT_VERSION})")
    unknown = set(d) - {"format", "version", "primitives", "meta"}
    if unknown:
        raise SceneError(f"unknown scene field(s) {sorted(unknown)}; allowed: format, version, primitives, meta")
    prims = d.get("primitives")
    if not isinstance(prims, dict):
        raise SceneError("scene field \"primitives\" must be an object of kinds")
    for kind, fields in prims.items():
        if kind not in _ALLOWED_KEYS:
            raise SceneError(f"unknown primitive kind {kind!r}; allowed: {sorted(_ALLOWED_KEYS)}")
        if not isinstance(fields, dict):
            raise SceneError(f"primitives[{kind!r}] must be an object, got {type(fields).__name__}")
        bad = set(fields) - _ALLOWED_KEYS[kind]
        if bad:
            raise SceneError(f"unknown field(s) {sorted(bad)} for {kind}; allowed: {sorted(_ALLOWED_KEYS[kind])}")
        missing = _ALLOWED_KEYS[kind] - set(fields) - {"rot"}  # rotations default to the identity
        if missing:
            raise SceneError(f"{kind} lacks field(s) {sorted(missing)}; it needs {sorted(_ALLOWED_KEYS[kind] - {'rot'})}")
        for f, v in fields.items():
            if not isinstance(v, list):
                raise SceneError(f"primitives.{kind}.{f} must be a JSON array (one entry per primitive), got {type(v).__name__} {v!r}")
    try:
        return _from_kind_dict(prims)
    except SceneError:
        raise
    except InputError as e:  # the shared array checks: say it is the scene file that is bad
        raise SceneError(f"bad scene: {e}") from None


def _fsync_dir(folder: str) -> None:
    """fsyncs a folder so a rename inside it survives power loss (no-op where folders cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | os.PathLike, text: str | bytes) -> None:
    """Writes ``text`` (or bytes) to ``path`` atomically (temporary file in the same folder, fsync, rename)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp_", suffix=os.path.basename(path))
    try:
        # mkstemp makes the file 0600: keep the mode of the file replaced, else the usual 0644
        os.chmod(tmp, (os.stat(path).st_mode & 0o777) if os.path.exists(path) else 0o644)
        with os.fdopen(fd, "wb" if isinstance(text, bytes) else "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_dir(folder)  # make the rename itself durable (power loss), not just the bytes
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save(scene: Scene, path: str | os.PathLike, *, meta: dict[str, Any] | None = None) -> None:
    """Saves a scene as versioned JSON (``.json``) or as MJCF (``.xml``, obstacles only), atomically."""
    path = os.fspath(path)
    if path.endswith(".xml"):
        from .mjcf import to_mjcf

        atomic_write_text(path, to_mjcf(scene, None))
        return
    d = to_dict(scene)
    if meta:
        d["meta"] = meta
    atomic_write_text(path, json.dumps(d, indent=1))


def load_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The ``meta`` dictionary a JSON scene was saved with (``{}`` when none; MJCF has none)."""
    path = os.fspath(path)
    if path.endswith(".xml"):
        return {}
    load(path)  # validates the file first
    with open(path) as f:
        return dict(json.load(f).get("meta", {}))


def load(path: str | os.PathLike) -> Scene:
    """Loads a scene written by :func:`save` (JSON) or an MJCF file (``.xml``, see :func:`jaxplan.mjcf.from_mjcf`).

    Raises:
      SceneError: missing file, malformed JSON/MJCF, wrong version, bad values.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise SceneError(f"scene file {path!r} does not exist")
    with open(path) as f:
        text = f.read()
    if path.endswith(".xml") or text.lstrip().startswith("<"):
        from .mjcf import from_mjcf

        return from_mjcf(text)
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise SceneError(f"scene file {path!r} is not valid JSON: {e}") from None
    return from_dict(d)
