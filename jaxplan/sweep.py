"""Parameter sweeps: settings of the APF gains × a problem set, one vmapped planner call per chunk.

A sweep evaluates S settings of :class:`~jaxplan.potentials.APFParams` fields (``k_a``, ``k_r``,
``d0``, … any field) on the same N problems. The S·N (setting, problem) pairs are flattened into
rows, row ``id = s·N + i``, and planned in chunks of rows by :func:`jaxplan.batch._plan_batch` with
*per-row* gains ([rows] leaves of ``APFParams``). Gains are traced, so every chunk runs the same
compiled stages: the planner core compiles once per padded batch size (bucket), never per setting.

Row (s, i) plans problem i with key ``fold_in(key, i)`` and the gains of setting s, so its result
equals row i of ``plan_batch(arm, scene, q_starts, q_goals, params=APFParams(**setting), key=key)``.

With ``out=`` the rows go to a :class:`jaxplan.records.RowLog` chunk by chunk (atomic appends); a
sweep started again with the same arguments skips the rows on disk, so a killed sweep resumes where
it stopped with no row lost or repeated. The log's header holds the settings, hashes of the
problems and scene, the key and the configuration; resuming under different ones raises
:class:`~jaxplan.errors.ConfigError`.

Timing fields are measured per chunk: ``planning_time`` is the wall time from the start of the
chunk's batch until the row's stage finished, shared by the rows of a chunk; rank settings by it
only across chunks of equal size. The summary ranks by success rate, then median joint-space path
length, then median execution time of the smoothed trajectory (per-row quantities).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import batch as _batch
from . import sharding as _sh
from ._checks import _check_key, check_count
from .errors import InputError
from .kinematics import Arm
from .potentials import APFParams
from .rrt import RRTParams
from .scene import Scene
from .types import PlanResult, Status

GAINS = tuple(f.name for f in dataclasses.fields(APFParams))
MODES = ("grid", "random")
DEFAULT_CHUNK = 1024
# Per-row timing fields: they differ between two runs of the same sweep.
TIMING_FIELDS = ("planning_time", "batch_time")
Progress = Callable[[str, int, int], None]


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """What :func:`sweep` returns.

    Attributes:
      rows: one dict per (setting, problem), ordered by ``id = setting·N + problem``: the setting's
        values, ``setting``, ``problem``, ``success``, ``status`` (a :class:`Status` name), ``stage``
        (which stage solved it: 0 APF, 1 APF+A*, 2 IRRT, 3 the RRT-Connect fallback of
        ``PlannerConfig.fallback``, -1 failed), ``n_waypoints``, ``joint_path_length`` (rad),
        ``ee_path_length`` (m), ``execution_time`` (s; ``None`` where failed), ``planning_time``,
        ``batch_time`` (s, per chunk), ``apf_steps``, ``escapes``, ``astar_nodes``, ``rrt_iterations``.
      settings: the S settings, dicts ``{field: value}``.
      summary: one dict per setting, best first (:func:`summarize`).
      names: the swept fields, in grid order.
      mode: ``"grid"`` or ``"random"``.
    """

    rows: list[dict]
    settings: list[dict]
    summary: list[dict]
    names: tuple[str, ...]
    mode: str = "grid"

    @property
    def best(self) -> dict:
        """The best setting's summary row."""
        return self.summary[0]

    def column(self, name: str) -> np.ndarray:
        """One field of every row as an array (``None`` → NaN for float fields)."""
        if not self.rows or name not in self.rows[0]:
            raise InputError(f"no column {name!r}; columns are {sorted(self.rows[0]) if self.rows else []}")
        v = [r[name] for r in self.rows]
        return np.array([np.nan if x is None else x for x in v]) if any(x is None or isinstance(x, float) for x in v) else np.array(v)


def settings_of(grid: Mapping[str, Sequence[float]], *, mode: str = "grid", n_samples: int | None = None,
                key: Any = None) -> list[dict]:
    """The settings a sweep evaluates.

    Args:
      grid: ``{field: values}`` over :class:`APFParams` fields. ``mode="grid"``: the Cartesian
        product of the values, in dict order (last field fastest). ``mode="random"``: ``n_samples``
        settings, each field drawn uniformly in ``[min(values), max(values)]``.
      mode: ``"grid"`` or ``"random"``.
      n_samples: settings to draw, an int >= 1 (random mode only).
      key: PRNG key of the random draw (random mode; the sweep passes ``fold_in(its key, 2**32 - 1)``).

    Returns:
      S dicts ``{field: float}``.

    Raises:
      InputError: unknown fields, empty or non-finite values, a bad mode or ``n_samples``.
    """
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    if not isinstance(grid, Mapping) or not grid:
        raise InputError(f"grid must be a non-empty dict {{field: values}} over {GAINS}, got {grid!r}")
    vals = {}
    for name, v in grid.items():
        if name not in GAINS:
            raise InputError(f"grid field {name!r} is not an APFParams field; allowed: {', '.join(GAINS)}")
        try:
            a = np.asarray(v, np.float64).ravel()
        except (TypeError, ValueError):
            raise InputError(f"grid[{name!r}] must be a sequence of numbers, got {v!r}") from None
        if a.size == 0 or not np.all(np.isfinite(a)):
            raise InputError(f"grid[{name!r}] must hold at least one finite number, got {v!r}")
        vals[name] = a
    if mode == "grid":
        if n_samples is not None:
            raise InputError("n_samples is for mode='random'; a grid sweep evaluates every combination")
        names = list(vals)
        return [dict(zip(names, map(float, combo))) for combo in itertools.product(*(vals[k] for k in names))]
    if n_samples is None:
        raise InputError("mode='random' needs n_samples, an int >= 1 (settings to draw)")
    n_samples = check_count(n_samples, "n_samples", 1)  # no silent int() of 2.7 or True
    if key is None:
        raise InputError("mode='random' needs a key")
    u = np.asarray(jax.random.uniform(jnp.asarray(key), (n_samples, len(vals))), np.float64)
    lo = np.array([v.min() for v in vals.values()])
    hi = np.array([v.max() for v in vals.values()])
    x = (lo + u * (hi - lo)).astype(np.float32)  # the planner runs in float32; keep exactly those values
    return [dict(zip(vals, map(float, row))) for row in x]


def _digest(*arrays: Any) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a))
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def key_data(key: Any) -> list[int]:
    """A PRNG key's raw words as a list of ints (for run metadata)."""
    k = jnp.asarray(key)
    if jnp.issubdtype(k.dtype, jax.dtypes.prng_key):
        k = jax.random.key_data(k)
    return [int(x) for x in np.asarray(k).ravel()]


def scene_digest(scene: Scene) -> str:
    """A short hash of every array of a scene (batched or not)."""
    return _digest(*jax.tree.leaves(scene))


def params_dict(params: Any) -> dict:
    """A gains dataclass (:class:`APFParams` / :class:`RRTParams`) as ``{field: float or list}``."""
    return {f.name: np.asarray(getattr(params, f.name)).tolist() for f in dataclasses.fields(params)}


def result_rows(res: PlanResult, ids: np.ndarray, extra: Sequence[dict]) -> list[dict]:
    """Result rows of a :class:`PlanResult` of len(ids) problems: ``{"id", **extra[j], outcome...}``.

    Float fields of failed problems (NaN) become ``None``; the rows are JSON-ready.
    """
    s = res.stats

    def f(x):
        x = float(x)
        return x if np.isfinite(x) else None

    out = []
    for j, rid in enumerate(ids):
        out.append({
            "id": int(rid),
            **extra[j],
            "success": bool(res.success[j]),
            "status": Status(int(res.status[j])).name,
            "stage": int(s["stage"][j]),
            "n_waypoints": int(res.n_waypoints[j]),
            "joint_path_length": f(s["joint_path_length"][j]),
            "ee_path_length": f(s["ee_path_length"][j]),
            "execution_time": f(s["execution_time"][j]),
            "planning_time": f(s["planning_time"][j]),
            "batch_time": f(s["batch_time"][j]),
            **{k: int(s[k][j]) for k in ("apf_steps", "escapes", "astar_nodes", "rrt_iterations")},
        })
    return out


def _median(x: list) -> float | None:
    v = [a for a in x if a is not None]
    return float(np.median(v)) if v else None


def summarize(rows: Sequence[dict], settings: Sequence[dict]) -> list[dict]:
    """Per-setting statistics, best first.

    Order: success rate (descending), then median joint-space path length of the successes
    (ascending), then their median execution time (ascending); settings without a success last.

    Returns:
      dicts with the setting's values and ``setting``, ``n``, ``successes``, ``success_rate``,
      ``median_joint_path_length`` (rad), ``median_ee_path_length`` (m), ``median_execution_time``
      (s), ``median_planning_time`` (s, per chunk), ``mean_astar_nodes``.
    """
    by = {s: [] for s in range(len(settings))}
    for r in rows:
        by[r["setting"]].append(r)
    out = []
    for s, rs in by.items():
        ok = [r for r in rs if r["success"]]
        out.append({
            "setting": s,
            **settings[s],
            "n": len(rs),
            "successes": len(ok),
            "success_rate": len(ok) / len(rs) if rs else 0.0,
            "median_joint_path_length": _median([r["joint_path_length"] for r in ok]),
            "median_ee_path_length": _median([r["ee_path_length"] for r in ok]),
            "median_execution_time": _median([r["execution_time"] for r in ok]),
            "median_planning_time": _median([r["planning_time"] for r in rs]),
            "mean_astar_nodes": float(np.mean([r["astar_nodes"] for r in rs])) if rs else 0.0,
        })
    inf = float("inf")
    out.sort(key=lambda r: (-r["success_rate"],
                            inf if r["median_joint_path_length"] is None else r["median_joint_path_length"],
                            inf if r["median_execution_time"] is None else r["median_execution_time"], r["setting"]))
    return out


def _row_params(base: APFParams, settings: Sequence[dict], s_idx: np.ndarray) -> APFParams:
    """[rows] gains: the base value of every field, the setting's value where it is swept."""
    out = {}
    for name in GAINS:
        b = np.broadcast_to(np.asarray(getattr(base, name), np.float64), (len(s_idx),))
        v = np.array([settings[s].get(name, np.nan) for s in s_idx], np.float64)
        out[name] = np.where(np.isnan(v), b, v)
    return APFParams(**out)


def run_rows(
    arm: Arm, n_rows: int, make_chunk: Callable[[np.ndarray], tuple[Scene, np.ndarray, np.ndarray, jax.Array, APFParams, list[dict]]],
    *, rrt_params: RRTParams | None, config: _batch.PlannerConfig, margin: float, on_invalid: str, chunk: int,
    log: Any, progress: Progress | None, mesh: Any, stage: str,
) -> list[dict]:
    """Plans rows ``0..n_rows-1`` chunk by chunk, skipping those already in ``log``; returns every row by id.

    ``make_chunk(ids)`` gives the chunk's (scene, q_starts, q_goals, [rows] keys, [rows] gains,
    per-row extra fields). Shared by :func:`sweep` and :func:`jaxplan.montecarlo.monte_carlo`.
    """
    done = set(log.done) if log is not None else set()
    rows: list[dict] = log.rows() if log is not None else []
    todo = np.array([i for i in range(n_rows) if i not in done], np.int64)
    tick = progress or (lambda *_: None)
    tick(stage, n_rows - len(todo), n_rows)
    for c in range(0, len(todo), chunk):
        ids = todo[c : c + chunk]
        sc, qs, qg, keys, params, extra = make_chunk(ids)
        res = _batch._plan_batch(arm, sc, qs, qg, keys, params=params, rrt_params=rrt_params, config=config,
                                 margin=margin, on_invalid=on_invalid, progress=None, mesh=mesh)
        new = result_rows(res, ids, extra)
        if log is not None:
            log.append(new)
        rows.extend(new)
        tick(stage, n_rows - len(todo) + c + len(ids), n_rows)
    rows.sort(key=lambda r: r["id"])
    if [r["id"] for r in rows] != list(range(n_rows)):
        raise InputError(f"row log holds ids outside 0..{n_rows - 1}: it belongs to another run")
    return rows


def chunk_size(arm: Arm, scene: Scene, config: _batch.PlannerConfig, n_rows: int, chunk: int | None, *, key: Any,
               margin: float, mesh: Any = None) -> int:
    """Checks a sweep's planner arguments and picks its rows per planner call.

    ``chunk=None``: the largest power of two (times the device count) whose largest stage fits in
    the free device memory (:mod:`jaxplan.memory`), at most :data:`DEFAULT_CHUNK` and ``n_rows``.
    A given ``chunk`` is checked against the memory the same way.

    Raises:
      InputError: a bad chunk or planner argument (:func:`jaxplan._checks.check_plan_call`).
      BatchTooLargeError: the given chunk does not fit (the message says how many rows do).
    """
    from ._checks import check_plan_call
    from .memory import USABLE_FRACTION, available_bytes, check_batch, estimate

    check_plan_call(arm, scene, np.zeros((1, arm.n_joints)), key=key, config=config, margin=margin)
    k = _sh.n_devices(mesh)
    if chunk is None:
        per = estimate(arm, scene, 1, config).per_problem
        avail, _ = available_bytes()
        fits = int(USABLE_FRACTION * avail // per) if per > 0 and avail > 0 else DEFAULT_CHUNK
        fits = 1 << (fits.bit_length() - 1) if fits >= 1 else 1  # batches pad to powers of two
        return max(1, min(n_rows, DEFAULT_CHUNK, fits * k))
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise InputError(f"chunk must be a positive int (rows per planner call), got {chunk!r}")
    check_batch(arm, scene, -(-int(chunk) // k), config)  # rows per device
    return int(chunk)


def sweep(
    arm: Arm,
    scene: Scene,
    q_starts: Any,
    q_goals: Any,
    grid: Mapping[str, Sequence[float]],
    *,
    key: Any,
    mode: str = "grid",
    n_samples: int | None = None,
    params: APFParams | None = None,
    rrt_params: RRTParams | None = None,
    config: _batch.PlannerConfig = _batch.PlannerConfig(),
    margin: float = 0.01,
    on_invalid: str = "raise",
    chunk: int | None = None,
    out: str | os.PathLike | None = None,
    progress: Progress | None = None,
    devices: _sh.Devices = None,
) -> SweepResult:
    """Evaluates settings of the APF gains on a problem set, as one vmapped computation per chunk.

    The gains act on the field: the APF stage and its A* escapes. A problem the field leaves goes to
    IRRT and the RRT-Connect fallback, whose knobs are ``rrt_params`` (the same for every setting),
    so its row changes with the gains only through where the field left it; on problems that only
    the trees solve (``stage`` 2 or 3 in every setting) the gains barely matter.

    Args:
      arm: the arm.
      scene: one scene, or a batched scene with one scene per problem (leading axis N).
      q_starts, q_goals: [N, n] rad, the problems.
      grid: ``{field: values}`` over :class:`APFParams` fields (see :func:`settings_of`).
      key: PRNG key; problem i uses ``fold_in(key, i)`` under every setting (random settings are
        drawn with ``fold_in(key, 2**32 - 1)``).
      mode: ``"grid"`` (every combination) or ``"random"`` (``n_samples`` uniform draws).
      n_samples: settings to draw in random mode, an int >= 1.
      params: values of the fields not swept (default :class:`APFParams`). rrt_params: IRRT gains.
      config: static planner configuration (shared by every setting).
      margin: clearance every path keeps, m.
      on_invalid: as :func:`jaxplan.batch.plan_batch` (``"raise"`` or ``"status"``).
      chunk: rows (setting × problem pairs) per planner call (default: as many as fit in memory,
        at most 1024; :func:`chunk_size`).
      out: a ``.jsonl`` row log (:class:`jaxplan.records.RowLog`): rows are appended chunk by chunk and
        a sweep rerun with the same arguments resumes from it.
      progress: callback ``progress("sweep", rows_done, rows_total)`` after every chunk
        (:class:`jaxplan.cli.ProgressBar` shows an ETA).
      devices: as :func:`jaxplan.batch.plan_batch`; the chunk's rows are split over the devices.

    Returns:
      :class:`SweepResult` (rows, settings, summary best first).

    Raises:
      InputError: bad grid, problems, chunk or key; ConfigError: ``out`` holds a different sweep.

    Example:
      >>> r = jp.sweep(arm, scene, qs, qg, {"k_r": [1e-3, 2e-3, 4e-3], "d0": [0.08, 0.1, 0.12]}, key=key)
      >>> r.best["k_r"], r.best["success_rate"]
    """
    qs, qg = _batch._check_problems(arm, scene, q_starts, q_goals)
    key = _check_key(key)
    base = APFParams() if params is None else params
    for name in GAINS:
        if np.ndim(getattr(base, name)) != 0:
            raise InputError(f"params.{name} must be a scalar in a sweep (the grid sets per-row values), got shape {np.shape(getattr(base, name))}")
    _batch._check_apf_params(base, 1)  # validates before any planning
    settings = settings_of(grid, mode=mode, n_samples=n_samples, key=jax.random.fold_in(key, np.uint32(2**32 - 1)) if mode == "random" else None)
    for st in settings:  # range checks of every setting, before any planning
        _batch._check_apf_params(dataclasses.replace(base, **st), 1)
    N, S = len(qs), len(settings)
    n_rows = S * N
    mesh = _sh.batch_mesh(devices)
    chunk = chunk_size(arm, scene, config, n_rows, chunk, key=key, margin=margin, mesh=mesh)
    batched = _batch._scene_batched(scene)
    names = tuple(grid)
    log = None
    if out is not None:
        from .records import RowLog

        log = RowLog(out, {
            "kind": "jaxplan.sweep", "version": 1, "settings": settings, "n_problems": N, "problems": _digest(qs, qg),
            "scene": scene_digest(scene), "key": key_data(key), "config": repr(config), "params": params_dict(base),
            "rrt_params": None if rrt_params is None else params_dict(rrt_params), "margin": float(margin),
        })

    def make_chunk(ids):
        s_idx, p_idx = ids // N, ids % N
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.asarray(p_idx, jnp.int32))
        sc = _batch._take(scene, p_idx) if batched else scene
        extra = [{"setting": int(s), "problem": int(i), **settings[int(s)]} for s, i in zip(s_idx, p_idx)]
        return sc, qs[p_idx], qg[p_idx], keys, _row_params(base, settings, s_idx), extra

    rows = run_rows(arm, n_rows, make_chunk, rrt_params=rrt_params, config=config, margin=margin,
                    on_invalid=on_invalid, chunk=chunk, log=log, progress=progress, mesh=mesh, stage="sweep")
    return SweepResult(rows=rows, settings=settings, summary=summarize(rows, settings), names=names, mode=mode)


def heatmap_grid(result: SweepResult, x: str, y: str | None, metric: str, bins: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A metric over one or two swept fields, pooled over the others.

    Args:
      result: a sweep's result.
      x, y: swept fields (``y=None``: a single row over ``x``; ``x == y`` is refused).
      metric: ``"success_rate"``, ``"median_joint_path_length"``, ``"median_ee_path_length"`` or
        ``"median_execution_time"`` (medians over the successful rows of a cell).
      bins: cells per axis for a random sweep (its values are binned, equal widths).

    Returns:
      ``(x_values [X], y_values [Y], Z [Y, X])``; NaN where a cell has no (successful) row. Grid
      sweeps use the grid's values; random sweeps the bin centres; ``y=None`` gives ``Y = 1``.

    Raises:
      InputError: a field that was not swept or an unknown metric.
    """
    metrics = ("success_rate", "median_joint_path_length", "median_ee_path_length", "median_execution_time")
    if metric not in metrics:
        raise InputError(f"metric must be one of {metrics}, got {metric!r}")
    for a in (x, y):
        if a is not None and a not in result.names:
            raise InputError(f"{a!r} was not swept; swept fields: {', '.join(result.names)}")
    if x == y:
        raise InputError(f"heat-map axes must differ, got {x!r} twice")

    def axis(name):
        if name is None:
            return np.array([np.nan]), np.zeros(len(result.settings), int)
        v = np.array([st[name] for st in result.settings])
        if result.mode == "grid":
            u = np.unique(v)
            return u, np.searchsorted(u, v)  # one cell per grid value
        edges = np.linspace(v.min(), v.max(), bins + 1)
        return 0.5 * (edges[1:] + edges[:-1]), np.clip(np.digitize(v, edges[1:-1]), 0, bins - 1)

    xs, xi = axis(x)
    ys, yi = axis(y)
    cells: dict[tuple[int, int], list[dict]] = {}
    for r in result.rows:
        cells.setdefault((int(yi[r["setting"]]), int(xi[r["setting"]])), []).append(r)
    Z = np.full((len(ys), len(xs)), np.nan)
    field = metric.removeprefix("median_")
    for (j, i), rs in cells.items():
        if metric == "success_rate":
            Z[j, i] = np.mean([r["success"] for r in rs])
        else:
            m = _median([r[field] for r in rs if r["success"]])
            Z[j, i] = np.nan if m is None else m
    return xs, ys, Z


def heatmaps(result: SweepResult, out_dir: str, x: str | None = None, y: str | None = None) -> list[str]:
    """PNG heat maps of success rate, median path length and median execution time over ``x``, ``y``.

    ``x``, ``y`` default to the first two swept fields (one swept field: a single-row map). Writes
    ``sweep_success_rate.png``, ``sweep_path_length.png`` and ``sweep_execution_time.png`` into
    ``out_dir``; returns their paths.
    """
    from . import plots

    x = x or result.names[0]
    if y is None:
        y = next((n for n in result.names if n != x), None)
    os.makedirs(out_dir, exist_ok=True)
    files = []
    for metric, fname, label in (("success_rate", "sweep_success_rate.png", "success rate"),
                                 ("median_joint_path_length", "sweep_path_length.png", "median joint-space path length (rad)"),
                                 ("median_execution_time", "sweep_execution_time.png", "median execution time (s)")):
        xs, ys, Z = heatmap_grid(result, x, y, metric)
        files.append(plots.heatmap(xs, ys, Z, os.path.join(out_dir, fname), xlabel=x, ylabel=y or "", title=label))
    return files
