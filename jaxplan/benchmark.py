"""Benchmark runners behind the ``jaxplan mbm`` command: the MotionBenchMaker UR5 problem set.

:func:`mbm_benchmark` plans every problem of a MotionBenchMaker set (``problems/<family>/sceneNNNN.yaml``
+ ``requestNNNN.yaml``, the 7 × 100 UR5 problems) with :func:`jaxplan.plan_batch` on the
spherized UR5 the set was made for, and summarises per scene family: problems, *valid* problems
(start and goal inside the joint limits and collision-free under jaxplan's conservative sphere
model — an invalid one is not planned), success among the valid ones, median per-problem time and
median joint-space path length of the solved ones. Successes may also be validated in native
MuJoCo on the exported MJCF (``validate="native"``).

Time per problem: the problems are planned in batches of ``batch`` (one scene per problem,
padded to one capacity so that one compile serves all); a problem's time is its batch's wall time
divided by the batch size (the throughput view). The first batch is planned twice: its first call
(compilation included) is reported apart as ``compile_s``, its second, warm one is timed.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np

from .errors import InputError, SceneError
from .kinematics import Arm
from .types import Status

_INVALID = (Status.START_IN_COLLISION, Status.GOAL_IN_COLLISION, Status.OUT_OF_LIMITS)


def mbm_arm(data_dir: str, urdf: str | None = None, srdf: str | None = None) -> Arm:
    """The MotionBenchMaker UR5 sphere model: ``urdf``/``srdf``, or ``ur5_spherized.urdf`` + ``ur5.srdf`` in ``data_dir``.

    Raises:
      InputError: the URDF is not found.
    """
    from .arms import from_urdf

    urdf = urdf or os.path.join(data_dir, "ur5_spherized.urdf")
    if not os.path.exists(urdf):
        raise InputError(f"UR5 sphere model {urdf!r} not found (give --urdf; it sits beside ur5_problems.tar.bz2 in MotionBenchMaker's data)")
    if srdf is None:
        cand = os.path.join(os.path.dirname(urdf), "ur5.srdf")
        srdf = cand if os.path.exists(cand) else None
    return from_urdf(urdf, srdf)


def select_problems(path: str, *, limit: int | None = None, families: Sequence[str] | None = None) -> list[tuple[str, int, Any, np.ndarray, np.ndarray]]:
    """The problems of a set as ``iter_mbm`` yields them, at most ``limit`` taken round-robin over families.

    Round-robin order means a quick run (``limit`` = 7) already sees every family. The archive is
    read once and only the chosen problems are parsed.

    Raises:
      InputError: ``limit < 1`` or no problem of ``families``. SceneError: as :func:`jaxplan.mbm.iter_mbm`.
    """
    from . import mbm

    if limit is not None and limit < 1:
        raise InputError(f"limit must be >= 1, got {limit}")
    members = mbm._read_members(os.fspath(path))
    by_family: dict[str, list[int]] = {}
    for f, i in sorted({(f, i) for (f, i, _) in members}):
        if families is None or f in families:
            by_family.setdefault(f, []).append(i)
    if not by_family:
        raise InputError(f"no problems of families {list(families or [])} in {os.fspath(path)!r}")
    n_total = sum(len(v) for v in by_family.values())
    n = min(n_total, limit or n_total)
    chosen: list[tuple[str, int]] = []
    for k in range(max(len(v) for v in by_family.values())):
        chosen += [(f, v[k]) for f, v in sorted(by_family.items()) if k < len(v)]
    out = []
    for f, i in chosen[:n]:
        for part in ("scene", "request"):
            if (f, i, part) not in members:
                raise SceneError(f"MotionBenchMaker problem {f}/{i:04d} has no {part}{i:04d}.yaml")
        try:
            scene, q0, q1 = mbm.load_mbm(
                mbm._as_dict(members[(f, i, "scene")], f"{f}/scene{i:04d}.yaml", mbm._UNUSED_SCENE_KEYS),
                mbm._as_dict(members[(f, i, "request")], f"{f}/request{i:04d}.yaml"),
            )
        except SceneError as e:
            raise SceneError(f"MotionBenchMaker problem {f}/{i:04d}: {e}") from None
        out.append((f, i, scene, q0, q1))
    return out


def mbm_benchmark(
    path: str,
    arm: Arm,
    *,
    limit: int | None = None,
    families: Sequence[str] | None = None,
    batch: int = 64,
    seed: int = 0,
    validate: str = "native",
    progress: Callable[[str, int, int], None] | None = None,
    on_batch: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Plans the MotionBenchMaker problems under ``path`` and summarises them per family (module docstring).

    Args:
      path: ``ur5_problems.tar.bz2`` or its extracted folder.
      arm: the robot (:func:`mbm_arm`).
      limit: at most this many problems (round-robin over families); None = all.
      families: only these families.
      batch: problems per ``plan_batch`` call.
      seed: PRNG seed (problem i uses ``fold_in(key, i)`` within its batch).
      validate: ``"native"`` (successes re-checked in MuJoCo), ``"mjx"`` or ``"none"``.
      progress: optional ``progress(stage, done, total)``.
      on_batch: optional; called after every batch with the result so far (the same dict as the
        return value, over the problems planned so far), so a caller can save a run cut short.

    Returns:
      ``{"families": [row per family], "overall": row, "problems": [per problem], "compile_s", ...}``;
      ``n_planned`` of ``n_problems`` were planned (all, unless ``on_batch`` raised).
    """
    from .batch import PlannerConfig, plan_batch
    from .scene import stack

    if batch < 1:
        raise InputError(f"batch must be >= 1, got {batch}")
    tick = progress or (lambda *_: None)
    t0 = time.perf_counter()
    probs = select_problems(path, limit=limit, families=families)
    load_s = time.perf_counter() - t0
    scenes = stack([p[2] for p in probs])  # one capacity for all: one compile
    qs = np.stack([p[3] for p in probs])
    qg = np.stack([p[4] for p in probs])
    cfg = PlannerConfig(validate=validate)
    key = jax.random.PRNGKey(seed)
    n = len(probs)
    status = np.zeros(n, np.int64)
    success = np.zeros(n, bool)
    length = np.full(n, np.nan)
    per_time = np.full(n, np.nan)
    done = np.zeros(n, bool)
    batch_times = []
    compile_s = None

    def summary() -> dict[str, Any]:
        return _mbm_summary(probs, done, status, success, length, per_time, path=path, arm=arm, batch=batch,
                            validate=validate, load_s=load_s, compile_s=compile_s, batch_times=batch_times)

    tick("mbm", 0, n)
    for b0 in range(0, n, batch):
        idx = np.arange(b0, min(n, b0 + batch))
        sc = jax.tree.map(lambda x: x[idx], scenes)

        def call():
            return plan_batch(arm, sc, qs[idx], qg[idx], key=jax.random.fold_in(key, b0), config=cfg, on_invalid="status")  # noqa: B023

        t = time.perf_counter()
        res = call()
        dt = time.perf_counter() - t
        if compile_s is None:  # the first batch compiled: report it apart and time it again, warm
            compile_s = dt
            t = time.perf_counter()
            res = call()
            dt = time.perf_counter() - t
        batch_times.append(dt)
        status[idx] = np.asarray(res.status)
        success[idx] = np.asarray(res.success)
        length[idx] = np.asarray(res.stats["joint_path_length"])
        per_time[idx] = dt / len(idx)
        done[idx] = True
        tick("mbm", int(idx[-1]) + 1, n)
        if on_batch is not None:
            on_batch(summary())
    return summary()


def _mbm_summary(probs, done, status, success, length, per_time, **meta) -> dict[str, Any]:
    """:func:`mbm_benchmark`'s result over the problems planned so far (``done``)."""
    valid = done & ~np.isin(status, [int(s) for s in _INVALID])
    fams = np.array([p[0] for p in probs])

    def row(mask: np.ndarray, name: str) -> dict[str, Any]:
        v, ok = mask & valid, mask & success
        return {
            "family": name,
            "problems": int((mask & done).sum()),
            "valid": int(v.sum()),
            "solved": int(ok.sum()),
            "success": float(ok.sum() / v.sum()) if v.any() else None,
            "median_time_s": float(np.median(per_time[v])) if v.any() else None,
            "median_joint_path_length_rad": float(np.median(length[ok])) if ok.any() else None,
            "invalid": {s.name: int(np.sum(mask & done & (status == s))) for s in _INVALID if np.any(mask & done & (status == s))},
            "failures": {Status(int(s)).name: int(c) for s, c in zip(*np.unique(status[mask & valid & ~success], return_counts=True))},
        }

    rows = [row(fams == f, str(f)) for f in sorted(set(fams.tolist()))]
    return {
        "path": os.fspath(meta["path"]),
        "arm": meta["arm"].name,
        "n_problems": len(probs),
        "n_planned": int(done.sum()),
        "batch": meta["batch"],
        "validate": meta["validate"],
        "load_s": meta["load_s"],
        "compile_s": meta["compile_s"],
        "batches_s": list(meta["batch_times"]),
        "families": rows,
        "overall": row(np.ones(len(probs), bool), "all"),
        "problems": [
            {"family": p[0], "index": int(p[1]), "status": Status(int(status[i])).name, "success": bool(success[i]),
             "time_s": float(per_time[i]), "joint_path_length_rad": None if np.isnan(length[i]) else float(length[i])}
            for i, p in enumerate(probs) if done[i]
        ],
    }


def format_mbm_table(result: dict[str, Any]) -> str:
    """The per-family table of :func:`mbm_benchmark`, as text."""
    lines = [f"  {'family':<22} {'problems':>8} {'valid':>6} {'solved':>6} {'success':>8} {'median s':>9} {'path rad':>9}"]
    for r in result["families"] + [result["overall"]]:
        s = "-" if r["success"] is None else f"{100 * r['success']:.1f} %"
        t = "-" if r["median_time_s"] is None else f"{r['median_time_s']:.3f}"
        L = "-" if r["median_joint_path_length_rad"] is None else f"{r['median_joint_path_length_rad']:.3f}"
        lines.append(f"  {r['family']:<22} {r['problems']:>8} {r['valid']:>6} {r['solved']:>6} {s:>8} {t:>9} {L:>9}")
    return "\n".join(lines)
