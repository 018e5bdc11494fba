"""Independent validation of planned paths on the exported MJCF model: MJX (batched) and native MuJoCo.

This is jaxplan's only MJX adapter; every access to MJX's private contact fields (``data._impl``)
is in :func:`_contacts`. A path is **valid** when it starts at ``q_start`` and ends at ``q_goal``
(∞-norm within ``goal_tol`` rad), every waypoint is inside the joint limits, and no dense sample
(:func:`densify`: consecutive samples ≤ ``resolution`` rad apart, ∞-norm) has a MuJoCo contact of
distance < 0, arm–obstacle or one of the explicit self-collision ``<pair>``s of :func:`jaxplan.mjcf.to_mjcf`.

Resolution in metres: between two samples every sphere centre moves at most ``motion_bound(arm, δ)``
(:func:`jaxplan.smoothing.motion_bound`), so a valid path may still dip into an obstacle by at most
half of :func:`validation_resolution` between samples (two arm spheres: all of it).

Model: ``to_mjcf(scene, arm)`` plus one explicit ``<pair>`` per (base sphere, obstacle). MuJoCo (native
and MJX) never collides geoms of bodies welded to the world with world geoms (making the base a
mocap body does not help natively), so the base spheres would otherwise go unchecked, while
jaxplan's clearance checks them. Models are cached per XML string.

What MJX 3.17 collides (``mjx._src.collision_driver``), for the arm's spheres, measured against
native MuJoCo / exact distances on 6 shapes × 2048 random UR5 configurations:

* sphere–sphere, –capsule, –plane (closed form) and –box (``sphere_convex``): exact to float32.
* sphere–cylinder and sphere–ellipsoid: SDF, 10 gradient-descent steps, *approximate* and 30–100×
  slower. Cylinder: distance over-estimated by up to 3.2 cm, so 13 of 465 penetrations (≤ 3 mm
  deep) were missed. Ellipsoid: −15 cm to +0.9 cm, i.e. false contacts up to 4.8 cm away.
  Fix: MJX decides only the exact pairs; a sample whose approximate pair reads < ``sdf_band``
  (0.05 m) is re-checked with native MuJoCo. MJX then agrees with native on every sample tested.
* explicit ``<pair>``s: supported. Meshes, hfields, flex and several non-sphere pairs are not
  (``mjx.put_model`` raises ``NotImplementedError``). For those models, or when MJX's contact table
  lacks a pair native MuJoCo checks, :func:`validate_mjx` warns and uses native MuJoCo (or raises
  :class:`jaxplan.errors.JaxplanError` with ``on_unsupported="raise"``): nothing is skipped.

XLA:CPU: with the default new CPU fusion emitters ``mjx.kinematics`` of this chain ran at ~300
configurations/s; with ``xla_cpu_use_fusion_emitters=False`` at ~80 000/s. The MJX kernels are
compiled with that option on CPU (:data:`_CPU_COMPILER_OPTIONS`), per executable, no global flags.
Even so, on a 2-core CPU MJX beats native MuJoCo only without SDF pairs (UR5 + one ball: ~100k vs
~53k configurations/s); the test scene with every kind ran ~2k vs ~11k/s and an orchard with 105
ellipsoids 57 vs 15k/s. There, prefer ``backend="native"`` unless a GPU runs MJX.
"""

from __future__ import annotations

import functools
import inspect
import warnings
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ._checks import as_float_array, check_arm, check_scalar
from .compiling import jit
from .errors import ConfigError, InputError, JaxplanError
from .kinematics import Arm
from .mjcf import ARM_GEOM, to_mjcf
from .scene import Scene
from .smoothing import motion_bound, densify_samples, segment_counts
from .types import PlanResult

Array = jax.Array

__all__ = ["densify", "motion_bound", "validation_resolution", "validate", "validate_mjx", "validate_native", "first_contact"]

_BUCKETS = (512, 4096)  # padded MJX batch sizes: few shapes, so few compiles
MEMORY_BUDGET = 256 * 2**20  # bytes of XLA temporaries per MJX chunk
SDF_BAND = 0.05  # m; > the 3.2 cm worst over-estimate of MJX's SDF pairs measured (module docstring)
_CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
_G, _GEOM, _BODY = mujoco.mjtGeom, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY
_APPROX = {int(_G.mjGEOM_CYLINDER), int(_G.mjGEOM_ELLIPSOID)}  # MJX collides these by SDF descent
_ARM_PREFIX = ARM_GEOM.split("{")[0]  # "arm_s"


_densify_jit = jit(densify_samples, static_argnums=3)
_counts_jit = jit(segment_counts)


def densify(path: Array, n_waypoints: Array, resolution: float | Array, max_samples: int | None = None) -> tuple[Array, Array]:
    """Samples every segment of a batch of padded paths so consecutive samples are ≤ ``resolution`` apart.

    Segment j of ∞-norm length ``L_j`` gets ``max(1, ceil(L_j / resolution))`` evenly spaced samples
    starting at waypoint j; the last waypoint closes the path, so every waypoint is a sample.

    Args:
      path: [B, W, n] rad; rows at or past ``n_waypoints`` are ignored.
      n_waypoints: [B] int in [1, W].
      resolution: max ∞-norm step between consecutive samples, rad (> 0; may be traced).
      max_samples: static capacity M. None (host only): the smallest power of two that fits the
        longest path. Under ``jit`` it is required, and a path needing more samples is cut short.

    Returns:
      ``(q_dense [B, M, n] rad, mask [B, M] bool)``; masked-out samples repeat the last waypoint.

    Raises:
      InputError: ``max_samples`` is too small for these paths (host call).
    """
    path = jnp.asarray(path)
    nw = jnp.clip(jnp.asarray(n_waypoints, jnp.int32), 1, path.shape[1])
    res = jnp.asarray(resolution, path.dtype)
    traced = any(isinstance(x, jax.core.Tracer) for x in (path, nw, res))
    k = (segment_counts if traced else _counts_jit)(path, nw, res)
    if traced:
        assert max_samples is not None, "densify under jit needs a static max_samples"
        return densify_samples(path, nw, k, max_samples)
    need = int(np.max(np.sum(np.asarray(k), -1), initial=0)) + 1
    if max_samples is None:
        max_samples = 1 << (need - 1).bit_length()
    elif max_samples < need:
        raise InputError(f"max_samples = {max_samples} is too small: a path needs {need} samples at resolution {resolution}")
    q, mask = _densify_jit(path, nw, k, int(max_samples))
    assert q.shape == path.shape[:1] + (max_samples, path.shape[2])
    return q, mask


def validation_resolution(arm: Arm, resolution: float) -> float:
    """The validator's resolution, m: ``max(motion_bound(arm, resolution))``, the farthest any sphere
    centre moves between two dense samples (≤ ``resolution`` rad apart)."""
    return float(np.max(np.asarray(motion_bound(arm, resolution)), initial=0.0))


@functools.lru_cache(maxsize=16)
def _native_model(xml: str) -> mujoco.MjModel:
    """MuJoCo model of ``xml`` plus explicit pairs (static arm geom, obstacle) (module docstring)."""
    spec = mujoco.MjSpec.from_string(xml)
    m = spec.compile()
    names = [mujoco.mj_id2name(m, _GEOM, g) or "" for g in range(m.ngeom)]
    weld = m.body_weldid[m.geom_bodyid]
    for a in (g for g in range(m.ngeom) if names[g].startswith(_ARM_PREFIX) and weld[g] == 0):
        for o in (g for g in range(m.ngeom) if m.geom_bodyid[g] == 0 and names[g]):
            if (m.geom_contype[a] & m.geom_conaffinity[o]) | (m.geom_contype[o] & m.geom_conaffinity[a]):
                pair = spec.add_pair()
                pair.geomname1, pair.geomname2 = names[a], names[o]
    return spec.compile() if len(spec.pairs) > m.npair else m


def _model(arm: Arm, scene: Scene) -> tuple[str, mujoco.MjModel]:
    xml = to_mjcf(scene, arm)
    return xml, _native_model(xml)


def _expected_pairs(m: mujoco.MjModel) -> set[tuple[int, int]]:
    """Geom pairs native MuJoCo collides in this model: explicit pairs + contype/conaffinity matches."""
    out = {tuple(sorted((int(a), int(b)))) for a, b in zip(m.pair_geom1, m.pair_geom2)}
    weld = m.body_weldid[m.geom_bodyid]
    for a in range(m.ngeom):
        for b in range(a + 1, m.ngeom):
            hit = (m.geom_contype[a] & m.geom_conaffinity[b]) | (m.geom_contype[b] & m.geom_conaffinity[a])
            if hit and weld[a] != weld[b]:
                out.add((a, b))
    return out


def _contacts(d: Any) -> tuple[Array, Array]:
    """``(dist [ncon], geom [ncon, 2])`` of MJX's contact slots, one per candidate pair (no broad
    phase; dist ≥ 0 where the pair does not touch): the one access to ``d._impl``."""
    return d._impl.contact.dist, d._impl.contact.geom


class _MjxChecker:
    """MJX model, template data and compiled batched collision kernels (one per bucket size)."""

    def __init__(self, m: mujoco.MjModel, n: int):
        from mujoco import mjx

        self.n, self.fns, self.unsupported = n, {}, None
        try:
            self.mx = mjx.put_model(m)
        except NotImplementedError as e:
            self.unsupported = f"MJX cannot collide this model ({e})"
            return
        self.d0 = mjx.make_data(self.mx)
        with jax.numpy_rank_promotion("allow"):  # MJX relies on implicit rank promotion
            geom = np.asarray(jit(lambda: _contacts(mjx.collision(self.mx, self.d0))[1])())  # constants only
        missing = sorted(_expected_pairs(m) - {tuple(sorted(map(int, g))) for g in geom})
        if missing:
            names = [tuple(mujoco.mj_id2name(m, _GEOM, g) for g in p) for p in missing[:3]]
            self.unsupported = f"MJX's contact table lacks geom pairs such as {names}"
        t = m.geom_type[geom.reshape(-1)].reshape(geom.shape) if len(geom) else np.zeros((0, 2), int)
        plane = np.any(t == int(_G.mjGEOM_PLANE), -1)
        self.approx = np.any(np.isin(t, list(_APPROX)), -1) & ~plane  # [ncon] slots computed by SDF descent
        # XLA temporaries measured at ~54 B per contact slot and sample; this is a bound.
        self.bytes_per_sample = 4 * (16 * len(geom) + 12 * m.ngeom + 24 * m.nbody)

    def chunk(self, budget: int) -> int:
        fits = [b for b in _BUCKETS if b * self.bytes_per_sample <= budget]
        return fits[-1] if fits else _BUCKETS[0]

    def fn(self, size: int):
        """Compiled ``(q [size, n], band []) -> code [size] int8``: 1 contact, 2 ask native, 0 free."""
        if size not in self.fns:
            from mujoco import mjx

            mx, d0, n, approx = self.mx, self.d0, self.n, jnp.asarray(self.approx)

            def one(q: Array, band: Array) -> Array:
                d = mjx.kinematics(mx, d0.replace(qpos=d0.qpos.at[:n].set(q)))
                dist, _ = _contacts(mjx.collision(mx, d))
                hit = jnp.any((dist < 0.0) & ~approx)
                near = jnp.any((dist < band) & approx)
                return jnp.where(hit, 1, jnp.where(near, 2, 0)).astype(jnp.int8)

            dt = d0.qpos.dtype
            with jax.numpy_rank_promotion("allow"):
                spec = jax.ShapeDtypeStruct((size, n), dt), jax.ShapeDtypeStruct((), dt)
                lowered = jit(jax.vmap(one, (0, None))).lower(*spec)
            try:
                opts = _CPU_COMPILER_OPTIONS if jax.default_backend() == "cpu" else None
                self.fns[size] = lowered.compile(compiler_options=opts)
            except Exception:  # an XLA without that option: compile as is (slower on CPU, still correct)
                self.fns[size] = lowered.compile()
        return self.fns[size]


@functools.lru_cache(maxsize=16)
def _mjx_checker(xml: str, n: int) -> _MjxChecker:
    return _MjxChecker(_native_model(xml), n)


def _collide_native(m: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """[N] bool: a contact with distance < 0 at each configuration (plain loop)."""
    d, n = mujoco.MjData(m), q.shape[1]
    out = np.zeros(len(q), bool)
    for i, qi in enumerate(q):
        d.qpos[:n] = qi
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        out[i] = bool(np.any(d.contact.dist[: d.ncon] < 0.0))
    return out


def _collide_mjx(checker: _MjxChecker, m: mujoco.MjModel, q: np.ndarray, budget: int, sdf_band: float) -> np.ndarray:
    """[N] bool via MJX in bucket-sized chunks; samples near an SDF-collided geom go to native MuJoCo."""
    code = np.zeros(len(q), np.int8)
    size = checker.chunk(budget)
    for s in range(0, len(q), size):
        part = q[s : s + size]
        b = next(b for b in _BUCKETS + (size,) if b >= len(part))
        padded = np.concatenate([part, np.repeat(part[:1], b - len(part), 0)])
        code[s : s + len(part)] = np.asarray(checker.fn(b)(padded.astype(np.float32), np.float32(sdf_band)))[: len(part)]
    ask = code == 2
    if np.any(ask):
        code[ask] = _collide_native(m, q[ask])
    return code == 1


def _per_problem(x: Any, name: str, B: int, n: int) -> np.ndarray:
    """``x`` [n] (shared) or [B, n] (one per path) rad, as [B, n]."""
    a = as_float_array(x, name, (n,))
    if a.shape not in ((n,), (B, n)):
        raise InputError(f"{name} must be [{n}] or [B, {n}] rad with B = {B} (one row per path), got shape {a.shape}")
    return np.broadcast_to(a, (B, n))


def _as_inputs(arm: Arm, path, n_waypoints, q_start, q_goal):
    """Host ``path [B, W, n]``, ``nw [B]`` in [1, W], ``qs, qg [B, n]``; a non-finite path is data (invalid)."""
    n = arm.n_joints
    try:
        path = np.asarray(path, np.float64)  # NaN is allowed: a non-finite path is invalid, not an error
    except (TypeError, ValueError) as e:
        raise InputError(f"path must be a numeric [B, W, {n}] array: {e}") from None
    path = path[None] if path.ndim == 2 else path
    if path.ndim != 3 or path.shape[-1] != n or 0 in path.shape:
        raise InputError(f"path must be [B, W, {n}] rad with B, W >= 1, got shape {path.shape}")
    B, W, _ = path.shape
    if n_waypoints is None:
        nw = np.full(B, W)
    else:
        c = as_float_array(n_waypoints, "n_waypoints")
        if c.shape not in ((), (B,)):
            raise InputError(f"n_waypoints must be one count or [B] counts with B = {B} paths, got shape {c.shape}")
        # A path holds at least its start (one waypoint: q_start == q_goal) and at most W rows.
        bad = (c != np.round(c)) | (c < 1) | (c > W)
        if np.any(bad):
            raise InputError(f"n_waypoints must be whole numbers in [1, W = {W}], got {c[bad].ravel()[0]:g}")
        nw = np.broadcast_to(c, (B,)).astype(np.int64)
    if q_start is None or q_goal is None:
        raise InputError("validation needs q_start and q_goal ([n] or [B, n] rad)")
    return path, nw, _per_problem(q_start, "q_start", B, n), _per_problem(q_goal, "q_goal", B, n)


def _endpoints_ok(arm: Arm, path, nw, qs, qg, goal_tol: float) -> np.ndarray:
    """[B] bool: starts at qs, ends at qg (``nw`` in [1, W]), every waypoint finite and within the limits."""
    B, W, _ = path.shape
    rows = np.arange(W)[None] < nw[:, None]
    lo, hi = np.asarray(arm.lower, float), np.asarray(arm.upper, float)
    inside = np.all(np.all((path >= lo) & (path <= hi), -1) | ~rows, -1)  # NaN fails both comparisons
    last = path[np.arange(B), nw - 1]
    start_ok = np.max(np.abs(path[:, 0] - qs), -1) <= goal_tol
    return inside & start_ok & (np.max(np.abs(last - qg), -1) <= goal_tol)


def _scene_groups(scene: Scene | Sequence[Scene], B: int) -> list[tuple[Scene, np.ndarray]]:
    """Problems grouped by distinct scene (MJCF string): one scene for all, a batched Scene or a list."""
    if isinstance(scene, Scene) and np.ndim(scene.ground_z) == 0:
        return [(scene, np.arange(B))]
    if isinstance(scene, Scene):
        scenes = [jax.tree.map(lambda x, i=i: x[i], scene) for i in range(len(scene.ground_z))]
    elif isinstance(scene, Sequence) and all(isinstance(s, Scene) for s in scene):
        scenes = list(scene)
    else:
        got = type(scene).__name__
        got += f" of {sorted({type(s).__name__ for s in scene})}" if isinstance(scene, (list, tuple)) else ""
        raise InputError(f"scene must be a jaxplan Scene, a batched Scene or a list of Scenes (one per problem), got {got}")
    if len(scenes) != B:
        raise InputError(f"need one scene per problem ({B}) or a single scene, got {len(scenes)}")
    groups: dict[str, tuple[Scene, list[int]]] = {}
    for i, s in enumerate(scenes):
        groups.setdefault(to_mjcf(s), (s, []))[1].append(i)
    return [(s, np.asarray(idx)) for s, idx in groups.values()]


def _validate(arm, scene, path, n_waypoints, q_start, q_goal, resolution, goal_tol, backend, on_unsupported, budget, sdf_band):
    check_arm(arm)
    resolution = check_scalar(resolution, "resolution", strict=True)
    goal_tol = check_scalar(goal_tol, "goal_tol", strict=False)
    if backend == "mjx":
        if on_unsupported not in ("native", "raise"):
            raise InputError(f"on_unsupported must be 'native' or 'raise', got {on_unsupported!r}")
        budget, sdf_band = check_scalar(budget, "memory_budget", strict=True), check_scalar(sdf_band, "sdf_band", strict=False)
    path, nw, qs, qg = _as_inputs(arm, path, n_waypoints, q_start, q_goal)
    groups = _scene_groups(scene, len(path))
    ok = _endpoints_ok(arm, path, nw, qs, qg, goal_tol)
    for sc, idx in groups:
        idx = idx[ok[idx]]  # only problems still valid need the collision check
        if len(idx) == 0:
            continue
        sub, c = path[idx], nw[idx]
        sub = sub[np.arange(len(idx))[:, None], np.minimum(np.arange(sub.shape[1])[None], c[:, None] - 1)]
        q, mask = densify(sub.astype(np.float32), c, resolution)  # rows past the count repeat the last
        q, mask = np.asarray(q, np.float64), np.asarray(mask)
        owner = np.broadcast_to(np.arange(len(idx))[:, None], mask.shape)[mask]
        xml, m = _model(arm, sc)
        hit = None
        if backend == "mjx":
            checker = _mjx_checker(xml, arm.n_joints)
            if checker.unsupported is None:
                hit = _collide_mjx(checker, m, q[mask], budget, sdf_band)
            elif on_unsupported == "raise":
                raise JaxplanError(checker.unsupported)
            else:
                warnings.warn(f"{checker.unsupported}; validating {len(idx)} problem(s) with native MuJoCo", stacklevel=3)
        if hit is None:
            hit = _collide_native(m, q[mask])
        ok[idx] &= np.bincount(owner[hit], minlength=len(idx)) == 0
    return ok


def validate_mjx(
    arm: Arm, scene: Scene | Sequence[Scene], path: Array, n_waypoints: Array | None, q_start: Array, q_goal: Array,
    *, resolution: float = 0.01, goal_tol: float = 1e-3, on_unsupported: str = "native",
    memory_budget: int = MEMORY_BUDGET, sdf_band: float = SDF_BAND,
) -> np.ndarray:
    """Validates a batch of paths with MJX: batched ``mjx.kinematics`` + ``mjx.collision`` over all samples.

    The dense samples of all problems of one scene form one batch, split into chunks of a bucket
    size (512 or 4096, the last padded) whose XLA temporaries stay within ``memory_budget`` bytes.

    Args:
      arm: the arm. scene: one scene, a batched Scene or a list (one per problem; one model each).
      path: [B, W, n] (or [W, n]: B = 1) rad. n_waypoints: [B] (or one for all) whole numbers in
        [1, W] (None: W); a single waypoint is a valid path when ``q_start`` = ``q_goal``.
      q_start, q_goal: [n] or [B, n] rad. goal_tol: their ∞-norm tolerance, rad (finite, ≥ 0).
      resolution: dense step, rad (finite, > 0; in metres: :func:`validation_resolution`).
      on_unsupported: ``"native"`` (warn, use native MuJoCo) or ``"raise"`` where MJX cannot collide.
      memory_budget: bytes of XLA temporaries per chunk (> 0).
      sdf_band: samples whose MJX sphere–cylinder/ellipsoid distance is below it (m, ≥ 0) are
        re-checked with native MuJoCo (module docstring).

    Returns:
      [B] bool numpy array.

    Raises:
      InputError: malformed inputs (a wrong type, shape or value, named with what is allowed).
      JaxplanError: unsupported pair with ``on_unsupported="raise"``.
    """
    args = (resolution, goal_tol, "mjx", on_unsupported, memory_budget, sdf_band)
    return _validate(arm, scene, path, n_waypoints, q_start, q_goal, *args)


def validate_native(
    arm: Arm, scene: Scene | Sequence[Scene], path: Array, n_waypoints: Array | None, q_start: Array, q_goal: Array,
    *, resolution: float = 0.01, goal_tol: float = 1e-3,
) -> np.ndarray:
    """:func:`validate_mjx` with native MuJoCo, ``mj_kinematics`` + ``mj_collision`` per sample: the oracle."""
    return _validate(arm, scene, path, n_waypoints, q_start, q_goal, resolution, goal_tol, "native", "native", 0, 0.0)


def validate(
    arm: Arm, scene: Scene | Sequence[Scene], result_or_paths: PlanResult | Any, n_waypoints: Array | None = None,
    *, q_start: Array | None = None, q_goal: Array | None = None, backend: str = "mjx", **kw,
) -> np.ndarray:
    """``jp.validate(arm, scene, res)``: checks planned paths on the MJCF model (DESIGN §3).

    Takes a :class:`PlanResult` (``path``, ``n_waypoints``), a :class:`jaxplan.types.Path` or a path
    array [B, W, n] (or one path [W, n], e.g. :func:`jaxplan.plan`'s result), checked as given
    whatever ``res.success`` says. ``q_start``/``q_goal`` come from
    the arguments, else from ``res.stats["q_start"]``/``["q_goal"]``; never from the path itself.

    Args:
      backend: ``"mjx"`` (:func:`validate_mjx`) or ``"native"`` (:func:`validate_native`).
      **kw: ``resolution``, ``goal_tol`` (MJX also ``on_unsupported``, ``memory_budget``, ``sdf_band``).

    Returns:
      [B] bool numpy array; one ``numpy.bool_`` for one path [W, n].

    Raises:
      InputError: no q_start/q_goal, unknown backend, malformed inputs (:func:`validate_mjx`).
      ConfigError: a keyword the backend does not take (the message says which backend does).

    Example:
      >>> ok = jp.validate(arm, scene, res, q_start=q0, q_goal=q1)   # [B] bool
    """
    if isinstance(result_or_paths, PlanResult):
        stats = result_or_paths.stats or {}
        q_start = stats.get("q_start") if q_start is None else q_start
        q_goal = stats.get("q_goal") if q_goal is None else q_goal
        path, n_waypoints = result_or_paths.path, result_or_paths.n_waypoints
    elif hasattr(result_or_paths, "waypoints"):
        path, n_waypoints = result_or_paths.waypoints, result_or_paths.n_waypoints
    else:
        path = result_or_paths
    if q_start is None or q_goal is None:
        raise InputError("validate needs q_start and q_goal: pass them, or set res.stats['q_start'] and ['q_goal']")
    if backend not in ("mjx", "native"):
        raise InputError(f"backend must be 'mjx' or 'native', got {backend!r}")
    fn = validate_mjx if backend == "mjx" else validate_native
    allowed = _options(fn)
    for k in kw:
        if k not in allowed:
            who = "backend='mjx'" if k in _options(validate_mjx) else "no backend"
            raise ConfigError(f"{k!r} is not an option of backend={backend!r} ({who} takes it); it takes {', '.join(allowed)}")
    ok = fn(arm, scene, path, n_waypoints, q_start, q_goal, **kw)
    return ok[0] if np.ndim(path) == 2 else ok  # one path in, one answer out


def _options(fn) -> list[str]:
    """The keyword-only options of ``fn`` (``resolution``, ...): the one list of what a backend takes."""
    return [p.name for p in inspect.signature(fn).parameters.values() if p.kind is p.KEYWORD_ONLY]


def first_contact(arm: Arm, scene: Scene, q: Array) -> tuple[str, str] | None:
    """Names in the deepest penetrating contact at one configuration (native MuJoCo), for messages.

    Args:
      q: [n] rad.

    Returns:
      ``(arm link, obstacle geom)`` such as ``("forearm", "box_3")``, ``(link, link)`` for a
      self-collision, or None when no contact has distance < 0.
    """
    _, m = _model(arm, scene)
    d = mujoco.MjData(m)
    d.qpos[: arm.n_joints] = as_float_array(q, "q", (arm.n_joints,))
    mujoco.mj_kinematics(m, d)
    mujoco.mj_collision(m, d)
    dist = np.asarray(d.contact.dist[: d.ncon])
    if not np.any(dist < 0.0):
        return None
    i = int(np.argmin(dist))
    ids = [int(d.contact.geom1[i]), int(d.contact.geom2[i])]
    names = [mujoco.mj_id2name(m, _GEOM, g) or f"geom {g}" for g in ids]
    links = [mujoco.mj_id2name(m, _BODY, int(m.geom_bodyid[g])) for g in ids]
    arm = [nm.startswith(_ARM_PREFIX) for nm in names]
    a, b = (0, 1) if arm[0] else (1, 0)
    return links[a], links[b] if arm[b] else names[b]
