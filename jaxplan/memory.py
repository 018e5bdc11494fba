"""Device-memory estimate of :func:`jaxplan.plan_batch`, checked before anything is compiled.

Every vmapped stage of the pipeline evaluates, for each problem of the padded batch at once, the
distance of every arm sphere (S) to every obstacle slot of the scene (N, padding included, ground
counted) at a number of configurations Q. XLA keeps about two float32 values per (configuration,
sphere, obstacle) triple live (the distance and the penetration/mask term), so a stage needs

    bytes ≈ P · Q · S · N · 8,    P = bucket(B) (the planner's padded batch size)

with Q per stage:

==========  ==========================================================================
stage       Q (configurations checked at once per problem)
==========  ==========================================================================
APF         candidates of the neighbourhood + the goal step (paper36: 37)
IRRT        ``rows_per_pass`` of :class:`jaxplan.rrt.RRTConfig` (default 40)
finish      the dense re-checks' chunk, :data:`jaxplan.smoothing.CHECK_CHUNK` (256): the
            input's and the smoothed curve's 1,024–2,048 samples go through the collision
            test that many at a time; plus :data:`BYTES_PER_CURVE_SAMPLE` for each of the
            smoothed curve's ``max(1024, 8 · capacity)`` samples
            (:func:`jaxplan.smoothing.curve_check_samples`; the smoothing's own
            arrays, whatever the scene)
A*          host backend: ``chunk`` rows of :class:`jaxplan.astar.AStarConfig`, whatever B;
            device backend: a round's rows per problem (:func:`jaxplan.astar.device_rows`: 240
            at the defaults), its Open/Closed table of ``1 + max_nodes · O`` slots twice (a
            call's tables in and out: the search runs in calls, :data:`jaxplan.astar.DEVICE_ROUNDS`)
            and a round's key lookup (``E · O`` neighbours against every slot, 4 bytes each)
==========  ==========================================================================

Calibration (XLA:CPU, jaxlib 0.10, orchard scene N = 152, UR5 S = 36, ``compiled.memory_analysis()``
temp bytes at P = 8 and 32): APF 2.0 MB per problem measured against 1.6 MB by the formula; IRRT
3.6 vs 3.5 MB. The finish stage, measured the same way on 2026-12-19: 1.9 MB per problem against
12.0 MB by the formula (orchard), 0.83 against 2.6 MB (40-sphere UR5, table-top scene, N = 22); with
1 to 8 spheres (N = 2 to 9) 0.66 MB at capacity 128 and 1.33 MB at 256 whatever N (647 bytes per
curve sample), so the formula bounds it from above. When it checked all its samples at once it
measured 14.8 and 6.1 MB (the formula then refused a table-top batch of 16,384 on a 141 GB GPU).
The estimate is compared with the memory the device has free (:func:`available_bytes`) before
planning starts.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import numpy as np

from .errors import BatchTooLargeError
from .smoothing import CHECK_CHUNK, curve_check_samples

BYTES_PER_TRIPLE = 8  # float32 distance + one float32 temporary per (configuration, sphere, obstacle); calibrated above
BYTES_PER_CURVE_SAMPLE = 768  # the finish stage's scene-independent part per smoothed-curve sample (647 measured, above)
USABLE_FRACTION = 0.9  # of the free memory; the rest is left to XLA's own buffers and the host


class MemoryEstimate(NamedTuple):
    """Largest stage buffer of one :func:`jaxplan.plan_batch` call.

    Attributes:
      stage: name of the largest stage (``"apf"``, ``"irrt"``, ``"finish"`` or ``"astar"``).
      bytes: its estimated peak temporary memory, bytes.
      per_problem: bytes per padded problem of that stage.
      padded: P, the padded batch size.
      stages: bytes of every stage.
    """

    stage: str
    bytes: int
    per_problem: int
    padded: int
    stages: dict[str, int]


def _bucket(n: int) -> int:
    from .batch import bucket  # the planner's padding (imported late: batch imports this module's users)

    return bucket(n)


def _obstacle_slots(scene: Any) -> int:
    """N: obstacle slots of a (possibly batched) scene, padding included, plus one for the ground."""
    from .scene import KIND_FIELDS, KINDS

    return 1 + sum(int(np.shape(getattr(scene, KIND_FIELDS[k][-1]))[-1]) for k in KINDS)


def estimate(arm: Any, scene: Any, batch_size: int, config: Any) -> MemoryEstimate:
    """Estimates the peak memory of the largest stage of ``plan_batch`` (module docstring).

    Args:
      arm: the :class:`~jaxplan.kinematics.Arm` (S = its collision spheres).
      scene: the :class:`~jaxplan.scene.Scene` (one or batched).
      batch_size: B, problems in the call.
      config: the :class:`~jaxplan.batch.PlannerConfig`.

    Returns:
      :class:`MemoryEstimate`.
    """
    from .apf import neighbourhood_offsets

    S = int(np.shape(arm.sphere_radius)[-1])
    N = _obstacle_slots(scene)
    P = _bucket(batch_size)
    per = S * N * BYTES_PER_TRIPLE
    method = getattr(config, "method", "research")
    q: dict[str, int] = {}
    if method in ("research", "apf", "iapf"):
        q["apf"] = len(neighbourhood_offsets(arm.n_joints, config.apf.neighbourhood)) + int(config.apf.goal_step)
    if method in ("research", "rrt", "irrt"):
        trees = [getattr(config, "rrt_program", config.rrt)] + ([config.fallback_tree] if getattr(config, "fallback_tree", None) else [])
        q["irrt"] = max(int(t.rows_per_pass) for t in trees)
    q["finish"] = CHECK_CHUNK
    stages = {k: P * v * per for k, v in q.items()}
    stages["finish"] += P * curve_check_samples(int(config.capacity)) * BYTES_PER_CURVE_SAMPLE  # _finish_batch: n_out = capacity
    host_astar = False
    if method in ("research", "astar", "iapf") or getattr(config, "max_escapes", 0) > 0:
        if config.astar.resolved_backend() == "device":  # every problem's round at once, plus its tables
            from .astar import device_rows

            rows, slots, lookup = device_rows(config.astar, arm.n_joints)
            stages["astar"] = P * (rows * per + 2 * slots * (arm.n_joints + 6) * 4 + 4 * lookup)  # tables into and out of a call
        else:
            stages["astar"] = int(config.astar.chunk) * per  # configurations per device call, bounded by the chunk whatever B
            host_astar = True
    stage = max(stages, key=lambda k: stages[k])
    per_problem = stages[stage] // P if not (stage == "astar" and host_astar) else 0
    return MemoryEstimate(stage=stage, bytes=int(stages[stage]), per_problem=int(per_problem), padded=P, stages=stages)


def available_bytes() -> tuple[int, str]:
    """Free memory of the default JAX device, bytes, and where the number comes from.

    Accelerators: ``bytes_limit − bytes_in_use`` of ``jax.devices()[0].memory_stats()``. CPU (no
    memory stats): the host's ``MemAvailable`` (``/proc/meminfo``), else free physical pages
    (``os.sysconf``). Returns ``(0, reason)`` when nothing is known; the check is then skipped.
    """
    import jax

    dev = jax.devices()[0]
    try:
        st = dev.memory_stats()
    except (NotImplementedError, RuntimeError, AttributeError):  # some backends do not implement it
        st = None
    if st and "bytes_limit" in st:
        return int(st["bytes_limit"]) - int(st.get("bytes_in_use", 0)), f"{dev.platform} device memory"
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "available host RAM"
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE")), "free host RAM"
    except (ValueError, OSError, AttributeError):
        return 0, "unknown"


def _gib(b: float) -> str:
    return f"{b / 2**30:.1f} GiB"


def max_batch(arm: Any, scene: Any, config: Any, *, available: int | None = None) -> int:
    """The largest batch (a power of two) of such problems that :func:`check_batch` accepts; 0 if none.

    For splitting a long run into calls that fit: ``plan_batch`` on at most this many problems at a
    time. Unbounded memory (unknown free memory) reads as ``2**30``.
    """
    one, two = estimate(arm, scene, 1, config).stages, estimate(arm, scene, 2, config).stages  # stages are linear in P
    if available is None:
        available, _ = available_bytes()
    if available <= 0:
        return 1 << 30
    usable = USABLE_FRACTION * available
    fixed = {k: 2 * one[k] - two[k] for k in one}  # the B-independent part (the host A* stage's chunk)
    if any(v > usable for v in fixed.values()):  # a B-independent stage alone does not fit
        return 0
    fits = min(int((usable - fixed[k]) // max(two[k] - one[k], 1)) for k in one)
    return min(1 << (fits.bit_length() - 1), 1 << 30) if fits >= 1 else 0


def check_batch(arm: Any, scene: Any, batch_size: int, config: Any, *, available: int | None = None) -> MemoryEstimate:
    """Raises :class:`~jaxplan.errors.BatchTooLargeError` when a ``plan_batch`` call would not fit in memory.

    Args:
      arm, scene, batch_size, config: as :func:`estimate`.
      available: free bytes to compare with (default :func:`available_bytes`).

    Returns:
      The :class:`MemoryEstimate` (when it fits).

    Raises:
      BatchTooLargeError: the largest stage needs more than :data:`USABLE_FRACTION` of the free
        memory; the message gives the stage, the bytes, the memory and how many problems fit per call.
    """
    est = estimate(arm, scene, batch_size, config)
    where = "given"
    if available is None:
        available, where = available_bytes()
    if available <= 0:
        return est
    usable = USABLE_FRACTION * available
    if est.bytes <= usable:
        return est
    if est.per_problem == 0:  # a B-independent stage (A*) alone does not fit: B does not help
        raise BatchTooLargeError(
            f"the {est.stage} stage needs ~{_gib(est.bytes)} whatever the batch size, more than {_gib(usable)} "
            f"({USABLE_FRACTION:.0%} of {_gib(available)} {where}); lower config.astar.chunk"
        )
    fits = max_batch(arm, scene, config, available=available)  # a power of two: a batch that size runs unpadded
    hint = (f"at most {fits} problems fit per call: split the batch into chunks of {fits}" if fits
            else "not even one problem fits: use a scene with fewer obstacles or a smaller config.capacity")
    raise BatchTooLargeError(
        f"a batch of {batch_size} problems (padded to {est.padded}) needs ~{_gib(est.bytes)} in the {est.stage} stage "
        f"({est.per_problem / 2**20:.1f} MiB per problem: {arm.sphere_radius.shape[-1]} arm spheres x {_obstacle_slots(scene)} "
        f"obstacle slots), more than {_gib(usable)} ({USABLE_FRACTION:.0%} of {_gib(available)} {where}); {hint}"
    )
