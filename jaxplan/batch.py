"""Batched planning: the pipeline of DESIGN §1 run for B problems at once.

``plan_batch`` runs every stage for the whole batch, vmapping the single-problem algorithms once
and regrouping on the host between stages (DESIGN §2, "Batching rules"):

1. APF (:func:`jaxplan.apf.apf`) for all problems, one device call;
2. for the problems at a local minimum: temporary target (eq. 10, vmapped) → A* escape
   (:func:`jaxplan.astar.host_search`, the search of ``astar_batch`` with its paths kept on the
   host: a host loop over batched device calls, or a vmapped ``while_loop`` in a few regrouped
   calls on an accelerator) → APF again from the escape point; up
   to ``max_escapes`` rounds;
3. a dense JAX re-check of the APF/A* paths; IRRT (:func:`jaxplan.rrt.rrt`, vmapped) re-plans the
   problems that are still unsolved or whose path collides; the trees it leaves unsolved go to the
   RRT-Connect fallback (``PlannerConfig.fallback``, stage 3);
4. shortcut + 4th-degree B-spline smoothing (vmapped), re-checked;
5. statistics (lengths, execution time) and, if asked, validation in MuJoCo (MJX or native).

Batches are padded to buckets (two sizes per octave, :func:`bucket`) so a new batch size rarely
compiles anew; on the CPU a stage call runs at most :data:`CALL_ROWS` rows (a larger subset as
several calls), so each stage compiles for one size whatever the batch; on an accelerator a stage's
shrinking subsets pad to 256 · 2^k rows (:data:`SUBSET_GROWTH`). Every gain lives in traced
pytrees, so a sweep over gains never recompiles: every leaf of ``params`` /
``rrt_params`` may be a scalar (shared) or a [B] array (one value per problem), and the stages always
vmap over a [B] copy, so shared and per-problem gains run the same compiled programs
(:func:`jaxplan.sweep.sweep` relies on it). With several devices the batch axis of every stage is
split over them (:mod:`jaxplan.sharding`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import compiling, fused, smoothing
from . import sharding as _sh
from ._checks import _check_key, as_float_array, check_arm, check_count, check_plan_call
from .apf import APFConfig, apf_advance, apf_init, apf_result, apf_running, temporary_target
from .astar import AStarConfig, host_search
from .compiling import jit
from .errors import CollisionError, ConfigError, InputError
from .geometry import clearance, sphere_clearance, within_limits
from .kinematics import Arm
from .potentials import APFParams
from .rrt import RRTConfig, RRTParams, plain_rrt_params, rrt_grow, rrt_init, rrt_result, rrt_running
from .rrt import _check_params as _check_rrt_params
from .scene import Scene
from .types import PlanResult, Status

METHODS = ("research", "apf", "iapf", "astar", "rrt", "irrt")
Progress = Callable[[str, int, int], None]


#: :attr:`PlannerConfig.collision` choices.
COLLISIONS = ("auto", "xla", "fused")


#: Passes of the research pipeline's IRRT stage (16 extensions each) before a tree is handed to the
#: RRT-Connect fallback, and of the fallback and of the tree baselines (``"rrt"``, ``"irrt"``, where
#: the tree is the whole planner): :class:`PlannerConfig`'s ``rrt`` and ``fallback``.
IRRT_PASSES, TREE_PASSES = 64, 375


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static configuration of the pipeline (hashable; changing it may recompile).

    Attributes:
      method: ``"research"`` (APF + A* escape + IRRT + smoothing, the paper's method), or a baseline:
        ``"apf"`` (classic repulsive eq. 7, no escape), ``"iapf"`` (improved repulsive + temporary
        target reached by the field itself, no A*), ``"astar"`` (joint-space A* alone), ``"rrt"``,
        ``"irrt"``.
      apf, astar, rrt: stage configurations. The escape's lattice edges (0.1 rad) are checked at one
        interior point, 0.05 rad apart as the trees' edges are (every path is re-checked densely at
        ``resolution`` before it counts): against 3 points, half the A* rows, and on the 2-core CPU
        (``experiments/18_config_ab.py``, B = 128) table-top 11.12 → 10.33 s and orchard 35.14 →
        35.23 s, the same problems solved by the same stages. The trees (``rrt`` and ``fallback``) extend K = 16
        samples a pass for 375 passes (:attr:`RRTConfig.extensions`; the paper's IRRT extends one, and
        jaxplan's default was 1,500 passes of one). Measured on the 2-core CPU, the two defaults in one
        process: 128 table-top problems in one ``plan_batch`` 20.7 s warm either way (median of 3),
        solved 88.3 → 89.8 %, the retries of rejected tree paths 1.06 → 0.10 s; ``plan`` one problem at
        a time (16 problems) median 217 / 231 ms, p95 608 → 432 ms, solved 75 → 81 %; 112
        MotionBenchMaker problems (16 a family) solved 79 → 90 of 111 valid (cage 0 → 3, thin shelf
        12 → 15, table under-pick 12 → 15), 255 → 194 s. A pass of 16 extensions costs a launch-bound
        GPU little more than one of 1 (:mod:`jaxplan.rrt`), so there the trees need a quarter of the
        passes. IRRT grows for :data:`IRRT_PASSES` (64) and hands the trees it leaves to the
        fallback, which grows for :data:`TREE_PASSES` (375), both in one compiled program
        (:attr:`rrt_program`): IRRT's solved trees had a median of 17 passes, and its failing ones
        spent all 375 before RRT-Connect (stronger in clutter) got them. Against 375 IRRT passes on
        the 2-core CPU (``experiments/18_config_ab.py``, 3 alternated warm calls): 128 table-top
        problems 9.85 → 8.56 s (another run 9.90 → 7.53 s), the same 89.8 % solved (IRRT 87 → 74,
        RRT-Connect 24 → 37), median path 6.19 → 6.27 rad; 64 orchard picks the same stages and
        paths (their IRRT trees all finish within 32 passes); 112 MotionBenchMaker problems (16 a
        family) 90 of 111 solved either way, the same median path in every family; ``plan`` one
        problem at a time (20 table-top problems, 4 interleaved calls each) median 116.5 → 110.0 ms,
        p95 277 → 244 ms.
      max_escapes: local-minimum escapes per problem (rounds of the paper's A* escape, then APF again).
        Where the trees solve what the escapes solve, fewer rounds are faster for the same answers: on
        the H100, 4,096 table-top problems took 3.25 s with 3 rounds, 2.80 s with 1 and 2.28 s with 0,
        92.4 % solved in each; on 128 orchard picks (2-core CPU) the escapes solved 9 problems and
        cost no measurable time, 99.2 % either way (``experiments/18_config_ab.py``).
      rrt_retries: fresh IRRT trees for a problem whose IRRT path fails the final dense re-check (its
        edges are checked at ``rrt_params.resolution``, coarser than ``resolution``; at the millimetre
        margins of :func:`endpoint_margin` a gap between samples can hide a contact). A rejected
        RRT-Connect path is re-planned the same way, by its own kind of tree; where the two kinds
        share a program (:attr:`rrt_program`) the retries of both grow side by side in one run.
      fallback: the research pipeline's last stage, for the problems whose IRRT tree ran out of
        passes: a bidirectional RRT (RRT-Connect, :class:`~jaxplan.rrt.RRTConfig` ``bidirectional``)
        with ``fallback_params`` and the IRRT's margin; ``None`` leaves them failed. On the 15 of 64
        table-top problems IRRT left (trees of one extension a pass), 1,500 passes of it solved 9,
        IRRT's own biases with the same two trees 3 (field attraction and effect-area pushes steer
        into the clutter). Its buffers are the IRRT's, so both stages run one compiled program
        (:attr:`rrt_program`); on 256
        table-top problems (8 scenes × 32, seed 0) its 0.5 rad steps solved 35 (231 solved in all),
        1 rad steps (twice the edge buffer, a program of its own) 32 (228); on the 100
        MotionBenchMaker cage problems 2 against 7. Both stages in a 1 rad buffer instead: the same
        trees, IRRT 32 % slower.
      fallback_params: its traced knobs (default: no field biases, 0.5 rad steps, 5 % goal bias).
      capacity: waypoint capacity W of the returned paths.
      smooth: run shortcut + B-spline smoothing on solved paths.
      resolution: joint-space resolution of every dense JAX re-check, rad (∞-norm).
      validate: ``"none"``, ``"native"`` (MuJoCo) or ``"mjx"``: solved paths must also pass it.
      collision: how the stages test configurations: ``"xla"`` (:func:`jaxplan.geometry.is_free` as
        XLA programs), ``"fused"`` (the arm baked into :mod:`jaxplan.fused`'s one-kernel test,
        :func:`jaxplan.fused.with_kernel`: a GPU kernel; on a CPU it runs in Pallas' interpreter, far
        slower, which the tests use) or ``"auto"`` (the default: ``"fused"`` where the planner's
        devices are GPUs, else ``"xla"``). The field's distances and gradients are XLA programs
        either way. On an H200, 4,096 table-top problems (``experiments/18_config_ab.py``, one
        process, warm calls alternated): 2.90 → **2.10 s** warm, the same 92.4 % solved by the same
        stages with the same median path; the first call compiles longer, 58 → 187 s (a Triton kernel
        per stage program and bucket; JAX's persistent compilation cache stores them with the programs,
        not yet timed; :data:`jaxplan.fused.MIN_ROWS` since spares the smallest calls a kernel). On
        an H100 (02), 16,384 table-top problems with the kernel: 7.52 s warm (2,178 plans/s), first
        call 323 s; one problem at a time: 227 ms median with the kernel, 234 ms without (12
        problems, one process each, same machine).
    """

    method: str = "research"
    apf: APFConfig = APFConfig()
    astar: AStarConfig = AStarConfig(max_nodes=200, max_path=128, edge_samples=1)
    rrt: RRTConfig = RRTConfig(capacity=1024, max_iters=IRRT_PASSES, max_path=128, extensions=16)
    max_escapes: int = 3
    rrt_retries: int = 2
    fallback: RRTConfig | None = RRTConfig(capacity=1024, max_iters=TREE_PASSES, max_path=128, bidirectional=True, extensions=16)
    fallback_params: RRTParams = plain_rrt_params(step=0.5, goal_bias=0.05)
    capacity: int = 128
    smooth: bool = True
    resolution: float = 0.02
    validate: str = "none"
    collision: str = "auto"

    def __post_init__(self):
        if self.method not in METHODS:
            raise ConfigError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.collision not in COLLISIONS:
            raise ConfigError(f"collision must be one of {COLLISIONS}, got {self.collision!r}")
        if self.validate not in ("none", "native", "mjx"):
            raise ConfigError(f"validate must be 'none', 'native' or 'mjx', got {self.validate!r}")
        for name, lo in (("rrt_retries", 0), ("capacity", 2)):
            check_count(getattr(self, name), name, lo, ConfigError)
        if not isinstance(self.smooth, (bool, np.bool_)):
            raise ConfigError(f"smooth must be True or False, got {self.smooth!r}")
        if self.fallback is not None and not isinstance(self.fallback, RRTConfig):
            raise ConfigError(f"fallback must be an RRTConfig or None, got {type(self.fallback).__name__}")
        if not isinstance(self.fallback_params, RRTParams):
            raise ConfigError(f"fallback_params must be an RRTParams, got {type(self.fallback_params).__name__}")

    @property
    def fallback_tree(self) -> RRTConfig | None:
        """The fallback's RRTConfig where it runs (the research method only; the baselines never use it)."""
        return self.fallback if self.method == "research" else None

    @property
    def shares_tree_program(self) -> bool:
        """Whether IRRT and the fallback run one compiled program (:attr:`rrt_program`): their
        RRTConfigs differ only in ``bidirectional`` and ``max_iters``."""
        fb = self.fallback_tree
        return fb is not None and dataclasses.replace(fb, bidirectional=self.rrt.bidirectional, max_iters=self.rrt.max_iters) == self.rrt

    @property
    def rrt_program(self) -> RRTConfig:
        """The RRTConfig the IRRT stage compiles: where the two stages share a program
        (:attr:`shares_tree_program`), the fallback's with the larger of the two pass budgets (IRRT's
        own tree count traced and each tree's own budget the cap of its rounds; a compilation per
        bucket saved), else ``rrt``."""
        if self.shares_tree_program:
            return dataclasses.replace(self.fallback_tree, max_iters=max(self.fallback_tree.max_iters, self.rrt.max_iters))
        return self.rrt


def fused_collision(config: PlannerConfig, mesh: Any = None) -> bool:
    """Whether the stages run :mod:`jaxplan.fused`'s kernel (:attr:`PlannerConfig.collision`): ``"fused"``,
    or ``"auto"`` where the planner's devices (``mesh``'s, else JAX's default) are GPUs."""
    if config.collision != "auto":
        return config.collision == "fused"
    device = mesh.devices.flat[0] if mesh is not None else jax.devices()[0]
    return device.platform == "gpu"


def for_method(method: str, **kw) -> PlannerConfig:
    """The :class:`PlannerConfig` of one of :data:`METHODS` (classic APF switches to eq. 7)."""
    cfg = PlannerConfig(method=method, **kw)
    if method == "apf":
        cfg = dataclasses.replace(cfg, apf=dataclasses.replace(cfg.apf, repulsive="classic"), max_escapes=0)
    if method in ("rrt", "irrt") and "rrt" not in kw:  # the tree is the whole planner: the fallback's budget, not a first stage's
        cfg = dataclasses.replace(cfg, rrt=dataclasses.replace(cfg.rrt, max_iters=TREE_PASSES))
    if method == "astar" and "astar" not in kw:  # a whole problem, not a short escape: coarser lattice, bigger budget
        cfg = dataclasses.replace(cfg, astar=AStarConfig(step=0.2, max_nodes=4000, max_path=cfg.capacity))
    return cfg


def bucket(n: int) -> int:
    """Padded batch size: the smallest 2^k or 3 · 2^(k-1) that holds n (1, 2, 3, 4, 6, 8, 12, 16, 24, …).

    Two sizes per octave: a padded row costs at most half a real one more (192 problems run as 192
    rows, 200 as 256), and a batch of B and its shrinking subsets compile for ~2 log2(B) sizes only
    (the multiples of 64 used before gave 66 sizes up to B = 4096, each a compile of every stage).
    """
    n = max(1, int(n))
    p = 1 << (n - 1).bit_length()  # the power of two that holds n
    return 3 * p // 4 if n <= 3 * p // 4 else p


#: Smallest padded size of a later stage's subset (the stuck problems, an escape round's few), per
#: platform: on the CPU, where every padded row costs a real one, 16 (a round of 1, 2 or 5 problems
#: reuses a compiled program instead of compiling the stage for its size); on a GPU or TPU, where a
#: stage round of a few hundred rows is bound by its sequential steps rather than by its rows, 256,
#: so a batch compiles each stage for the sizes 256 … B only.
SUBSET_BUCKET = {"cpu": 16, "accelerator": 256}

#: Ratio between a later stage's padded subset sizes past :data:`SUBSET_BUCKET`, per platform
#: (``None``: :func:`bucket`'s two sizes an octave). A GPU's first call of a large batch compiles
#: every stage at every size its shrinking subsets reach, each a compile of the stage's program
#: with its kernels (~10 s each for the programs with the collision kernel). On an accelerator the
#: subsets pad to 256 · 2^k: measured on an H200 (``experiments/23_compile_buckets.py``, 4,096
#: table-top problems, three processes side by side), the first call 274 → 217 s (193 → 174
#: compiles; powers of 4: 171 s), a warm call 2.50 → 2.58 s (powers of 4: 3.27 s), the same plans.
#: On the CPU a subset's calls run :data:`CALL_ROWS` rows, so the ladder only shapes the sizes below.
SUBSET_GROWTH = {"cpu": None, "accelerator": 2}


#: Most rows (problems) one stage call runs, per platform (``None``: no limit). On the CPU 16: a
#: subset of more runs as several calls of 16 rows, padded to a multiple of 16 rather than to a
#: bucket, so each stage program compiles for one size whatever the batch (a batch of 64 compiled 110
#: programs for its buckets 16 … 64, one of 16 33); the CPU pays for its rows, not its calls, and
#: the rounds regroup their stragglers across the calls. Measured on the 2-core CPU (table-top
#: problems, fresh processes): B = 64 first call 67–70 → 27–29 s, warm 6.6 / 7.6 → 7.0 / 7.2 s;
#: B = 256 109 → 43 s, warm 20.7 → 20.6 s; the same plans (32-row calls: 64 s, 22.4 s warm). On an
#: accelerator a stage is bound by its sequential steps, so the whole subset runs as one call. With a
#: device mesh, no limit (the mesh splits the rows).
CALL_ROWS = {"cpu": 16, "accelerator": None}


def _platform() -> str:
    return "cpu" if jax.default_backend() == "cpu" else "accelerator"


def call_rows(mesh: Any = None) -> int | None:
    """The platform's :data:`CALL_ROWS` for a planner on one device; ``None`` with a mesh."""
    return CALL_ROWS[_platform()] if mesh is None else None


def subset_bucket(n: int, B: int, cap: int | None = None) -> int:
    """Padded size of a subset of n problems of a batch of B: at least
    ``floor = min(SUBSET_BUCKET[platform], bucket(B))`` (so a single problem still runs unpadded),
    then :func:`bucket` or, with a :data:`SUBSET_GROWTH`, the smallest ``floor · growth^k`` (at most
    ``bucket(B)``); past a call cap (:data:`CALL_ROWS`) the next multiple of the cap instead (the
    subset runs in calls of ``cap`` rows)."""
    floor, growth = min(SUBSET_BUCKET[_platform()], bucket(B)), SUBSET_GROWTH[_platform()]
    if growth is None:
        size = max(bucket(n), floor)
    else:  # floor · growth^k, at most the batch's own bucket
        size = floor
        while size < n:
            size *= growth
        size = min(size, bucket(B))
    return -(-int(n) // cap) * cap if cap is not None and size > cap else size


def _smaller_sizes(P: int, B: int) -> list[int]:
    """The padded subset sizes of a batch of B (:func:`subset_bucket`, no call cap) below P, ascending."""
    out, size = [], subset_bucket(1, B)
    while size < P:
        out.append(size)
        size = subset_bucket(size + 1, B)
    return out


def _scene_batched(scene: Scene) -> bool:
    return np.ndim(scene.ground_z) == 1


def _take(scene: Scene, idx: np.ndarray) -> Scene:
    return _sh.take_rows(scene, idx)


# ---------------------------------------------------------------------------------------------
# Jitted, vmapped single-problem stages (compiled once per static arguments; jaxplan.compiling.jit).

#: Each vmapped stage's arguments after (arm, scene): ``0`` a row per problem, ``None`` shared. The
#: stages' maps and :func:`_plan_batch`'s row-capped calls (:data:`CALL_ROWS`) both read them.
ROW_AXES = {
    "_apf_init_batch": (0, 0, 0, 0),
    "_apf_advance_batch": (0, 0, 0, 0, None),
    "_temp_batch": (0, 0, 0, 0),
    "_segment_batch": (0, 0, None, 0),
    "_path_free_batch": (0, 0, None, 0),
    "_rrt_init_batch": (0, 0, 0, 0, 0),
    "_rrt_grow_batch": (0, 0, 0, 0, 0),
    "_finish_batch": (0, 0, 0, None, 0),
}


def _in_axes(name: str, scene_axis: int | None) -> tuple[int | None, ...]:
    return (None, scene_axis) + ROW_AXES[name]


@jit(static_argnames=("config", "scene_axis", "mesh"))
def _apf_init_batch(arm, scene, qs, qg, params, margin, *, config: APFConfig, scene_axis, mesh=None):
    def one(arm, s, a, b, p, m):
        return apf_init(arm, s, a, b, p, m, config=config)

    return _sh.batch_map(one, _in_axes("_apf_init_batch", scene_axis), mesh)(arm, scene, qs, qg, params, margin)


@jit(static_argnames=("config", "scene_axis", "mesh"))
def _apf_advance_batch(arm, scene, state, qg, params, margin, until, *, config: APFConfig, scene_axis, mesh=None):
    """Steps B APF runs up to step ``until`` (traced: every round reuses one program per bucket).

    Returns the states, their :class:`~jaxplan.apf.APFResult` and [B] "still running".
    """

    def one(arm, s, c, b, p, m, until):
        c = apf_advance(arm, s, c, b, p, m, until, config=config)
        return c, apf_result(c), apf_running(c, config)

    return _sh.batch_map(one, _in_axes("_apf_advance_batch", scene_axis), mesh)(arm, scene, state, qg, params, margin, until)


@jit(static_argnames=("scene_axis", "mesh"))
def _temp_batch(arm, scene, q, qg, params, margin, *, scene_axis, mesh=None):
    return _sh.batch_map(temporary_target, _in_axes("_temp_batch", scene_axis), mesh)(arm, scene, q, qg, params, margin)


@jit(static_argnames=("scene_axis", "mesh"))
def _segment_batch(arm, scene, qa, qb, resolution, margin, *, scene_axis, mesh=None):
    return _sh.batch_map(smoothing.segment_free, _in_axes("_segment_batch", scene_axis), mesh)(arm, scene, qa, qb, resolution, margin)


@jit(static_argnames=("scene_axis", "mesh"))
def _path_free_batch(arm, scene, path, n, resolution, margin, *, scene_axis, mesh=None):
    return _sh.batch_map(smoothing.path_free, _in_axes("_path_free_batch", scene_axis), mesh)(arm, scene, path, n, resolution, margin)


@jit(static_argnames=("config", "scene_axis", "mesh"))
def _rrt_init_batch(arm, scene, qs, qg, keys, params, two_trees, *, config: RRTConfig, scene_axis, mesh=None):
    def one(arm, s, a, b, k, p, two):
        return rrt_init(arm, s, a, b, k, p, config, two)

    return _sh.batch_map(one, _in_axes("_rrt_init_batch", scene_axis), mesh)(arm, scene, qs, qg, keys, params, two_trees)


@jit(static_argnames=("config", "scene_axis", "mesh"))
def _rrt_grow_batch(arm, scene, qs, qg, params, state, until, *, config: RRTConfig, scene_axis, mesh=None):
    """Grows B IRRT trees, tree b up to pass ``until[b]`` ([B], traced: every round reuses one program per bucket).

    Returns the grown states, their :class:`~jaxplan.rrt.RRTResult` and [B] "still running".
    """

    def one(arm, s, a, b, p, st, until):
        st = rrt_grow(arm, s, a, b, p, config, st, until)
        return st, rrt_result(st, b, config), rrt_running(st, config)

    return _sh.batch_map(one, _in_axes("_rrt_grow_batch", scene_axis), mesh)(arm, scene, qs, qg, params, state, until)


#: Steps after which the APF stage sets aside the finished runs and regroups the rest into a smaller
#: bucket, instead of stepping every run in lockstep with the slowest (64 table-top runs: median 27
#: steps, max 203). Rounds about 1.5x apart computed fewer steps (128 orchard picks: 164.1 → 151.6 a
#: problem, the call 34.2 → 32.9 s on the 2-core CPU) but reach more bucket sizes: a sweep's second
#: grid then compiled the APF program for two more sizes (one with doubling), so the doubling stays.
APF_ROUNDS = (16, 32, 64, 128, 256)

#: Passes after which the IRRT stage sets aside the solved (or exhausted) trees and regroups the rest
#: into a smaller bucket, instead of growing every tree in lockstep with the slowest (about 1.5x
#: apart, then doubling, then ``RRTConfig.max_iters``). Against doubling from 32 (2-core CPU, 128
#: table-top problems, 3 alternated warm calls in one process, the same trees): the tree rows computed
#: per problem, padding and finished trees included, 30,471 → 27,621, the call 12.1 → 11.4 s; a round
#: every 16 passes computed 26,671 rows in 12.2 s (41 calls, more regrouping).
RRT_ROUNDS = (16, 32, 48, 64, 96, 128, 192, 256, 320, 512, 1024, 2048)


@jit(static_argnames=("scene_axis", "n_out", "do_smooth", "mesh"))
def _finish_batch(arm, scene, path, n, keys, resolution, margin, *, scene_axis, n_out, do_smooth, mesh=None):
    """Dense re-check, smoothing, lengths and timing of B padded paths."""

    def one(arm, s, p, c, k, resolution, margin):
        if do_smooth:  # the input's dense re-check shares the curve's collision call
            sm = smoothing.smooth(arm, s, p, c, k, n_out=n_out, resolution=resolution, margin=margin, check_input=smoothing.PATH_SAMPLES)
            free, p2, c2, used = sm.input_free, sm.path, sm.n_waypoints, sm.used_smoothed
        else:
            free = smoothing.path_free(arm, s, p, c, resolution, margin)
            p2, c2, used = p, c, jnp.bool_(False)
        _, duration = smoothing.time_scale(arm, p2, c2, curve=used)  # a smoothed curve runs without stops
        return dict(
            free=free,
            path=p2,
            n=c2,
            smoothed=used,
            joint_path_length=smoothing.path_length(p2, c2),
            ee_path_length=smoothing.ee_path_length(arm, p2, c2),
            execution_time=duration,
        )

    return _sh.batch_map(one, _in_axes("_finish_batch", scene_axis), mesh)(arm, scene, path, n, keys, resolution, margin)


# ---------------------------------------------------------------------------------------------
# Host helpers.


def _check_problems(arm: Arm, scene: Scene, q_starts: Any, q_goals: Any) -> tuple[np.ndarray, np.ndarray]:
    n = check_arm(arm).n_joints
    qs = as_float_array(q_starts, "q_starts", (n,))
    qg = as_float_array(q_goals, "q_goals", (n,))
    if qs.ndim != 2 or qg.ndim != 2 or len(qs) != len(qg) or len(qs) == 0:
        raise InputError(f"q_starts and q_goals must both be [B, {n}] with the same B >= 1, got {qs.shape} and {qg.shape}")
    if _scene_batched(scene) and np.shape(scene.ground_z)[0] != len(qs):
        raise InputError(f"a batched scene must have one scene per problem: {np.shape(scene.ground_z)[0]} scenes for {len(qs)} problems")
    return qs, qg


@jit(static_argnames=("scene_axis",))
def _clearance_batch(arm, scene, q, *, scene_axis):
    """[B] clearance (obstacles and self), [B] obstacle clearance (the one a margin applies to,
    :func:`jaxplan.geometry.is_free`) and [B] within the joint limits, of B configurations (scene
    shared or one per row)."""
    both = lambda s, x: (clearance(arm, s, x), jnp.min(sphere_clearance(arm, s, x), axis=-1), within_limits(arm, x))
    return jax.vmap(both, in_axes=(scene_axis, 0))(scene, q)


def _input_status(arm, scene, qs, qg, scene_axis, on_invalid: str) -> tuple[np.ndarray, np.ndarray]:
    """Status per problem from start/goal limits and collisions, and the [B] smaller obstacle clearance
    of each problem's start and goal (m); raises when ``on_invalid='raise'``."""
    B = len(qs)
    (c_s, o_s, lim_s), (c_g, o_g, lim_g) = (jax.tree.map(np.asarray, _clearance_batch(arm, scene, np.asarray(q, np.float32), scene_axis=scene_axis))
                                            for q in (qs, qg))
    lim = np.concatenate([lim_s, lim_g])
    free_s, free_g = c_s > 0, c_g > 0
    status = np.full(B, Status.NOT_RUN, np.int32)
    status[~free_g] = Status.GOAL_IN_COLLISION
    status[~free_s] = Status.START_IN_COLLISION
    status[~(lim[:B] & lim[B:])] = Status.OUT_OF_LIMITS
    bad = np.where(status != Status.NOT_RUN)[0]
    if on_invalid == "raise" and len(bad):
        i = int(bad[0])
        which = "start" if status[i] in (Status.START_IN_COLLISION,) or (status[i] == Status.OUT_OF_LIMITS and not lim[i]) else "goal"
        q = (qs if which == "start" else qg)[i]
        if status[i] == Status.OUT_OF_LIMITS:
            lo, hi = np.asarray(arm.lower), np.asarray(arm.upper)
            j = int(np.argmax((q < lo) | (q > hi)))
            raise InputError(
                f"problem {i}: {which} joint {arm.joint_names[j]} = {q[j]:.4f} rad is outside its limits [{lo[j]:.4f}, {hi[j]:.4f}]"
            )
        raise CollisionError(f"problem {i}: {which} configuration {np.round(q, 4).tolist()} is in collision{_contact_text(arm, scene, q, i)}")
    return status, np.minimum(o_s, o_g)


def endpoint_margin(margin: Any, c_end: np.ndarray) -> np.ndarray:
    """[B] margin each problem plans with: ``margin``, or half its endpoints' obstacle clearance ``c_end``
    where a start or goal is closer than ``margin`` to an obstacle without touching it (MotionBenchMaker's
    grasp poses are), so that problem can still leave its start and reach its goal, with positive
    clearance all along. Problems whose endpoints keep the margin plan exactly as before."""
    m = np.broadcast_to(np.asarray(margin, np.float32), np.shape(c_end))
    return np.where(c_end > m, m, 0.5 * np.maximum(c_end, 0.0)).astype(np.float32)


def _contact_text(arm: Arm, scene: Scene, q: np.ndarray, i: int) -> str:
    try:
        from .validate import first_contact

        s = _take(scene, np.array(i)) if _scene_batched(scene) else scene
        c = first_contact(arm, s, q)
        return f" ({c[0]} touches {c[1]})" if c else ""
    except Exception:  # the message is a courtesy; never mask the real error
        return ""


def _is_key(x: Any) -> bool:
    return jax.dtypes.issubdtype(getattr(x, "dtype", np.float32), jax.dtypes.prng_key)


def _host_rows(tree: Any) -> Any:
    """Every leaf on the host as numpy (a view of a CPU array), typed PRNG keys left as JAX arrays."""
    return jax.tree.map(lambda x: x if _is_key(x) else np.asarray(x), tree)


def _pad_rows(x: np.ndarray, size: int) -> np.ndarray:
    return np.concatenate([x, np.repeat(x[-1:], size - len(x), 0)]) if size > len(x) else x


def _to_capacity(paths: list[list[np.ndarray]], W: int) -> tuple[np.ndarray, np.ndarray]:
    """Joins each path's segments (dropping repeated joints) and fits it into W rows: [B, W, n]
    float32 paths (past its count a path's last row repeats) and [B] int32 counts, for all B paths
    in a few array operations (a loop over 4,096 paths cost 100–255 ms on a 2-core CPU, this 71 ms).

    Too long a path is thinned to W waypoints, keeping both ends; the dense re-check that follows
    catches any thinned segment that would cut a corner.
    """
    segs = [g for p in paths for g in p]
    per_path = np.array([sum(len(g) for g in p) for p in paths])
    owner = np.repeat(np.arange(len(paths)), per_path)
    flat = np.concatenate(segs)  # repeated rows are found in the segments' own precision, then stored as float32
    keep = np.ones(len(flat), bool)  # a path's first row, and every row that moves from the one before
    keep[1:] = (owner[1:] != owner[:-1]) | np.any(np.abs(np.diff(flat, axis=0)) > 1e-9, axis=1)
    flat, owner = np.compress(keep, flat, axis=0).astype(np.float32, copy=False), owner[keep]  # compress: ~2x a mask
    count = np.bincount(owner, minlength=len(paths))
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    row = np.minimum(np.arange(W), count[:, None] - 1)
    long = count > W
    if long.any():
        row[long] = np.round(np.linspace(0, count[long] - 1, W, axis=1)).astype(int)
    return np.take(flat, start[:, None] + row, axis=0), np.minimum(count, W).astype(np.int32)  # take: ~4x a fancy index


_POSITIVE_GAINS = ("d0", "d_min", "step", "goal_tol", "m")  # the rest of APFParams must be >= 0


def _check_apf_params(params: Any, B: int) -> APFParams:
    """Validates :class:`APFParams`; returns it with every leaf a [B] array (scalars broadcast).

    Raises:
      InputError: not an ``APFParams``; a leaf that is not a scalar or [B], not finite, or out of
        range (``d0, d_min, step, goal_tol, m`` > 0, the others >= 0).
    """
    if not isinstance(params, APFParams):
        raise InputError(f"params must be an APFParams, got {type(params).__name__}")
    out = {}
    for f in dataclasses.fields(APFParams):
        a = as_float_array(getattr(params, f.name), f"params.{f.name}")
        if a.shape not in ((), (B,)):
            raise InputError(f"params.{f.name} must be a scalar or have shape ({B},) (one per problem), got {a.shape}")
        bad = (a <= 0) if f.name in _POSITIVE_GAINS else (a < 0)
        if np.any(bad):
            raise InputError(f"params.{f.name} must be {'> 0' if f.name in _POSITIVE_GAINS else '>= 0'}, got {np.ravel(a)[np.ravel(bad)][0]}")
        out[f.name] = np.broadcast_to(a.astype(jnp.result_type(float)), (B,))
    return APFParams(**out)


def _problem_keys(key: Any, B: int) -> jax.Array:
    """[B] keys, ``fold_in(key, i)`` for problem i."""
    return _fold_in_each(_check_key(key), np.arange(B, dtype=np.int32), one_key=True)


@jit
def _select_rows(mask: jax.Array, a: Any, b: Any) -> Any:
    """Row i of every leaf from ``b`` where ``mask[i]``, else from ``a`` (pytrees of [B, ...] leaves, PRNG keys too)."""
    return jax.tree.map(lambda x, y: jax.vmap(jax.lax.select)(mask, y, x), a, b)


@jit(static_argnames=("one_key",))
def _fold_in_each(keys: jax.Array, data: jax.Array, *, one_key: bool = False) -> jax.Array:
    """[B] keys ``fold_in(keys[i], data[i])``, or ``fold_in(keys, data[i])`` with ``one_key``: one program."""
    return jax.vmap(jax.random.fold_in, in_axes=(None if one_key else 0, 0))(keys, data)


def plan_batch(
    arm: Arm,
    scene: Scene,
    q_starts: Any,
    q_goals: Any,
    *,
    key: Any,
    params: APFParams | None = None,
    rrt_params: RRTParams | None = None,
    config: PlannerConfig = PlannerConfig(),
    margin: float = 0.01,
    on_invalid: str = "raise",
    progress: Progress | None = None,
    devices: _sh.Devices = None,
) -> PlanResult:
    """Plans B problems at once with the paper's method (or a baseline, ``config.method``).

    Args:
      arm: the arm.
      scene: one scene shared by all problems, or a batched scene (leading axis B, :func:`jaxplan.scenes.stack`).
      q_starts, q_goals: [B, n] rad.
      key: PRNG key; problem i uses ``jax.random.fold_in(key, i)``, so ``plan(..., key=fold_in(key, i))``
        plans row i with the same random numbers. Its result equals row i up to float32 rounding
        (a few µrad): XLA vectorises a batch of another size differently, and a last-bit difference
        can, rarely, flip a comparison after which the paths part (README, "determinism").
      params: APF gains (traced; default :class:`APFParams`); each leaf a scalar (shared) or a [B]
        array (one value per problem). rrt_params: IRRT gains, likewise.
      config: static pipeline configuration.
      margin: obstacle clearance every configuration of a path keeps, m. A problem whose start or
        goal is closer than that to an obstacle (without touching it) plans with half its endpoints'
        clearance instead (:func:`endpoint_margin`; ``stats["margin"]`` holds each problem's).
      on_invalid: ``"raise"`` (default: a start/goal out of limits or in collision raises
        :class:`~jaxplan.errors.InputError` / :class:`~jaxplan.errors.CollisionError`) or
        ``"status"`` (mark those problems with a :class:`Status` and plan the rest).
      progress: optional callback ``progress(stage, done, total)``, called as each stage starts
        (``done`` 0) and ends (``done == total``, the problems it took): ``apf``, ``escape`` (once per
        round), ``astar``, ``irrt``, ``connect`` (the fallback), ``smooth``, ``retry``, ``validate``;
        :class:`jaxplan.cli.ProgressBar` draws them.
      devices: where the device stages run: ``None`` (all of :func:`jax.devices`; the batch axis is
        split over them when there are several), an int k (the first k) or a list of devices
        (:func:`jaxplan.sharding.batch_mesh`). Results do not depend on it.

    Returns:
      :class:`PlanResult` with ``[B, W, n]`` paths; ``stats`` also holds ``q_start`` and ``q_goal``.

    Example:
      >>> res = jp.plan_batch(arm, scene, q_starts, q_goals, key=jax.random.PRNGKey(0))
      >>> res.success.mean()
    """
    check_plan_call(arm, scene, q_starts, key=key, config=config, margin=margin)  # types, key, margin, memory
    qs, qg = _check_problems(arm, scene, q_starts, q_goals)
    return _plan_batch(arm, scene, qs, qg, _problem_keys(key, len(qs)), params=params, rrt_params=rrt_params,
                       config=config, margin=margin, on_invalid=on_invalid, progress=progress, mesh=_sh.batch_mesh(devices))


def _plan_batch(arm, scene, qs, qg, keys, *, params, rrt_params, config, margin, on_invalid, progress, mesh=None) -> PlanResult:
    """:func:`plan_batch` on checked [B, n] numpy inputs with one PRNG key per problem ([B] keys).

    ``mesh``: :func:`jaxplan.sharding.batch_mesh` (``None``: one device).
    """
    t_begin = time.perf_counter()
    if on_invalid not in ("raise", "status"):
        raise ConfigError(f"on_invalid must be 'raise' or 'status', got {on_invalid!r}")
    B, W = len(qs), config.capacity
    method = config.method
    if fused_collision(config, mesh) and arm.collision_kernel is None:
        arm = fused.with_kernel(arm)
    params = _check_apf_params(APFParams() if params is None else params, B)
    if rrt_params is None:
        rrt_params = plain_rrt_params() if method == "rrt" else RRTParams()
    rrt_params = _check_rrt_params(rrt_params, B, config.rrt)
    batched = _scene_batched(scene)
    shared_scene = None if batched else _sh.put(scene, mesh, batched=False)
    ax = 0 if batched else None
    tick = progress or (lambda *_: None)

    status, c_end = _input_status(arm, scene, qs, qg, ax, on_invalid)
    valid = status == Status.NOT_RUN
    m_b = endpoint_margin(margin, c_end)  # [B]: margin, lowered only for endpoints closer than it
    rrt_params = dataclasses.replace(rrt_params, margin=np.asarray(endpoint_margin(np.asarray(rrt_params.margin), c_end),
                                                                   jnp.result_type(float)))
    fallback = config.fallback_tree
    if fallback is not None:
        fb_params = dataclasses.replace(_check_rrt_params(config.fallback_params, B, fallback), margin=rrt_params.margin)
    stats = {k: np.zeros(B, np.int64) for k in ("apf_steps", "escapes", "astar_nodes", "rrt_iterations")}
    stats["stage"] = np.full(B, -1, np.int64)
    t_done = np.full(B, np.nan)
    segments: list[list[np.ndarray]] = [[qs[i : i + 1]] for i in range(B)]
    tip = np.array(qs, np.result_type(qs, np.float32))  # [B, n] each path's last waypoint so far

    def extend(i: int, seg: np.ndarray) -> None:
        """Appends a segment to problem i's path and keeps ``tip[i]`` its last waypoint, so an escape round
        reads every path's end without joining every path's segments."""
        segments[i].append(seg)
        if len(seg):
            tip[i] = seg[-1]

    cap = call_rows(mesh)
    ahead = mesh is None and cap is None and compiling.ahead_workers() > 0
    first_calls: set = set()  # (stage, static arguments) called so far

    def call(name: str, *args: Any, **kw: Any) -> Any:
        """The stage ``name`` (a module function, looked up now) on ``args`` in calls of at most ``cap``
        rows: the arguments its :data:`ROW_AXES` mark sliced along their rows, the outputs' rows
        joined (numpy); one call where no cap applies. Where programs compile ahead
        (:func:`jaxplan.compiling.compile_ahead`), a stage's first call starts the compiles of its
        smaller subset sizes, which its later rounds reach."""
        fn, in_axes = globals()[name], _in_axes(name, ax)
        P = len(jax.tree.leaves(args[in_axes.index(0)])[0])
        if ahead:
            compiling.wait_ahead(fn, args, kw)
            first = (name, tuple(sorted(kw.items())))
            if first not in first_calls:
                first_calls.add(first)
                compiling.compile_rows_ahead(fn, args, kw, [x == 0 for x in in_axes],
                                             reversed(_smaller_sizes(P, B)))  # the next one needed first
        if cap is None or P <= cap:
            return fn(*args, **kw)
        args = [a if x is None else _host_rows(a) for a, x in zip(args, in_axes)]  # CPU arrays: views
        outs = [fn(*[a if x is None else jax.tree.map(lambda y, lo=lo: y[lo : lo + cap], a) for a, x in zip(args, in_axes)], **kw)
                for lo in range(0, P, cap)]  # all dispatched before the first is read
        return jax.tree.map(lambda *xs: (jnp if _is_key(xs[0]) else np).concatenate(xs), *map(_host_rows, outs))

    def sub(idx: np.ndarray):
        """Scene of the problems ``idx`` and their row indices, padded to a bucket (a multiple of the devices)."""
        P = _sh.padded_size(subset_bucket(len(idx), B, cap), mesh)
        pidx = _pad_rows(idx, P)
        return (_sh.put(_take(scene, pidx), mesh) if batched else shared_scene), pidx

    def rows(x: Any, P: int, dtype: Any = jnp.float32):
        """[len, ...] rows padded to P and placed for the stage (split over the mesh)."""
        return _sh.put(_pad_rows(np.asarray(x, dtype), P), mesh)  # numpy on one device: the jitted call copies it in C++

    def take(tree: Any, pidx: np.ndarray):
        """Per-problem leaves (gains, keys) of rows ``pidx``, placed for the stage."""
        return _sh.put(_sh.take_rows(tree, pidx), mesh)

    def regroup(problems: np.ndarray, pos: np.ndarray, P: int, s: Scene, state: Any):
        """The rows ``pos`` (problems ``problems``) of a P-row stage ``state`` moved into the smallest
        bucket that holds them, when that is smaller; returns (state, scene, P, pos)."""
        P2 = _sh.padded_size(subset_bucket(len(problems), B, cap), mesh)
        if P2 >= P:
            return state, s, P, pos
        rows_kept = _pad_rows(pos, P2)
        state = _sh.put(_sh.take_rows(state, rows_kept), mesh)
        return state, sub(problems)[0], P2, np.arange(len(problems))

    def run_apf(idx: np.ndarray, q_from: np.ndarray, q_to: np.ndarray):
        """APF for the problems ``idx`` in rounds (:data:`APF_ROUNDS`), the finished runs set aside and the
        rest regrouped into the smallest bucket after each (same runs as one call); returns the
        :class:`~jaxplan.apf.APFResult` of each, [len(idx), ...] numpy arrays."""
        s, pidx = sub(idx)
        P = len(pidx)
        b, p, m = rows(q_to, P), take(params, pidx), rows(m_b[idx], P)
        st = call("_apf_init_batch", arm, s, rows(q_from, P), b, p, m, config=config.apf, scene_axis=ax, mesh=mesh)
        out, live, pos = None, np.arange(len(idx)), np.arange(len(idx))  # unfinished runs and their rows
        for until in [u for u in APF_ROUNDS if u < config.apf.max_steps] + [config.apf.max_steps]:
            st, r, running = call("_apf_advance_batch", arm, s, st, b, p, m, np.int32(until), config=config.apf,
                                  scene_axis=ax, mesh=mesh)
            r, running = _sh.host((r, running))
            if out is None:
                out = jax.tree.map(lambda x: np.array(x[: len(idx)]), r)
            done = ~running[pos]
            for f, x in zip(out, r):
                f[live[done]] = x[pos[done]]
            live, pos = live[~done], pos[~done]
            if not len(live):
                break
            (st, b, p, m), s, P, pos = regroup(idx[live], pos, P, s, (st, b, p, m))
        return out

    def run_rrt(idx: np.ndarray, stages: Any, attempt: int = 0):
        """IRRT (stage 2) or the fallback RRT-Connect (stage 3), per problem ``stages``, for the problems
        ``idx`` in rounds (:data:`RRT_ROUNDS`): after each, the finished trees are read out and the rest
        regrouped into the smallest bucket that holds them (same trees as one call). Trees of both kinds
        grow side by side in one run where the two share a program (:attr:`PlannerConfig.rrt_program`):
        the retries of both kinds then cost one run of rounds instead of two."""
        stage_of = np.full(B, 2, np.int64)
        stage_of[idx] = np.broadcast_to(np.asarray(stages), idx.shape)
        kinds = sorted(set(stage_of[idx].tolist()))
        shared = config.shares_tree_program
        if len(kinds) > 1 and not shared:  # two programs: one run each
            for k in kinds:
                run_rrt(idx[stage_of[idx] == k], k, attempt)
            return
        cfg = fallback if kinds == [3] and not shared else config.rrt_program  # mixed: the programs are one
        budget = np.where(stage_of == 3, fallback.max_iters if fallback is not None else 0, config.rrt.max_iters)  # each tree's passes
        if kinds == [2]:
            prm, tk = rrt_params, tree_keys(2, attempt)
        elif kinds == [3]:
            prm, tk = fb_params, tree_keys(3, attempt)
        else:
            prm, tk = _select_rows(stage_of == 3, (rrt_params, tree_keys(2, attempt)), (fb_params, tree_keys(3, attempt)))
        two = np.where(stage_of == 3, fallback is not None and fallback.bidirectional, config.rrt.bidirectional)  # each tree's own count
        s, pidx = sub(idx)
        P = len(pidx)
        a, b, p = rows(qs[idx], P), rows(qg[idx], P), take(prm, pidx)
        st = call("_rrt_init_batch", arm, s, a, b, take(tk, pidx), p, rows(two[idx], P, bool), config=cfg,
                  scene_axis=ax, mesh=mesh)
        live, pos = idx, np.arange(len(idx))  # problems still growing and their rows in the padded state
        top = int(budget[idx].max())
        for until in [u for u in RRT_ROUNDS if u < top] + [top]:
            cap_rows = np.zeros(P, np.int32)  # padding and finished rows do not grow
            cap_rows[pos] = np.minimum(until, budget[live])  # a tree stops at its own stage's budget
            st, rr, running = call("_rrt_grow_batch", arm, s, a, b, p, st, rows(cap_rows, P, np.int32), config=cfg,
                                   scene_axis=ax, mesh=mesh)
            rr, running = _sh.host((rr, running))
            going = running[pos] & (rr.iterations[pos] < budget[live])  # [len(live)]: still growing, within budget
            fin_i, fin_j = live[~going], pos[~going]
            stats["rrt_iterations"][fin_i] += rr.iterations[fin_j]
            ok = rr.success[fin_j].astype(bool)
            i, j = fin_i[ok], fin_j[ok]
            if len(i):
                path[i], count[i] = _to_capacity([[rr.path[k, : rr.n_waypoints[k]]] for k in j], W)
                status[i], stats["stage"][i] = Status.REACHED, stage_of[i]
                t_done[i] = time.perf_counter() - t_begin
            status[fin_i[~ok]] = Status.RRT_FAILED
            live, pos = live[going], pos[going]
            if not len(live):
                break
            (st, a, b, p), s, P, pos = regroup(live, pos, P, s, (st, a, b, p))

    def tree_keys(stage: int, attempt: int) -> jax.Array:
        """Keys of the trees of ``stage`` (2 IRRT, 3 the fallback), attempt 0 then one per retry; the
        fallback's apart from the IRRT's."""
        n = np.full(len(keys), attempt, np.int32)
        if stage == 2:
            return keys if attempt == 0 else _fold_in_each(keys, n)
        return _fold_in_each(_fold_in_each(keys, np.full(len(keys), 1 << 20, np.int32)), n)

    # Stage 1: APF, then rounds of: connect the problems in the goal's range (d1), escape the stuck ones.
    if method in ("research", "apf", "iapf"):
        idx = np.where(valid)[0]
        tick("apf", 0, len(idx))
        if len(idx):
            r = run_apf(idx, qs[idx], qg[idx])
            stats["apf_steps"][idx] += r.steps
            for j, i in enumerate(idx):
                extend(i, r.path[j, 1 : r.n_waypoints[j]])
            status[idx] = r.status
        tick("apf", len(idx), len(idx))
        to_goal = np.zeros(B, bool)  # stuck in the goal's range: escape straight to the goal
        for round_ in range(config.max_escapes + 1):
            short = np.where((status == Status.REACHED) & np.any(np.abs(tip - qg) > 1e-6, axis=1))[0]
            if len(short):
                s, pidx = sub(short)
                P = len(pidx)
                free = _sh.host(call("_segment_batch", arm, s, rows(tip[short], P), rows(qg[short], P),
                                     np.float32(config.resolution), rows(m_b[short], P), scene_axis=ax, mesh=mesh))[: len(short)]
                for i in short[free]:
                    extend(i, qg[i : i + 1])
                status[short[~free]] = Status.LOCAL_MINIMUM
                to_goal[short[~free]] = True
            stuck = np.where(status == Status.LOCAL_MINIMUM)[0]
            if not len(stuck) or round_ == config.max_escapes or method == "apf":
                break
            tick("escape", 0, len(stuck))  # a round: temporary targets, A* (or the field), APF from the escape points
            q_here = tip[stuck]  # a copy; this round extended only problems now REACHED
            s, pidx = sub(stuck)
            P = len(pidx)
            q_temp, _, _ = call("_temp_batch", arm, s, rows(q_here, P), rows(qg[stuck], P), take(params, pidx),
                                rows(m_b[stuck], P), scene_axis=ax, mesh=mesh)
            q_temp = np.where(to_goal[stuck, None], qg[stuck], _sh.host(q_temp)[: len(stuck)])
            to_goal[stuck] = False
            stats["escapes"][stuck] += 1
            if method == "iapf":  # the field itself carries the arm to the temporary target
                r = run_apf(stuck, q_here, q_temp)
                escaped = r.status == Status.REACHED
                for j, i in enumerate(stuck):
                    extend(i, r.path[j, 1 : r.n_waypoints[j]])
                stats["apf_steps"][stuck] += r.steps
            else:
                a = host_search(arm, scene, q_here, q_temp, config=config.astar, margin=m_b[stuck], scene_index=stuck if batched else None)
                escaped = a.success
                stats["astar_nodes"][stuck] += a.nodes_expanded
                for j, i in enumerate(stuck):
                    if escaped[j]:
                        extend(i, a.path[j, 1 : a.n_waypoints[j]])
            status[stuck[~escaped]] = Status.NO_ESCAPE
            go = stuck[escaped]
            at_goal = np.array([np.all(np.abs(segments[i][-1][-1] - qg[i]) <= 1e-6) if len(segments[i][-1]) else False for i in go], bool)
            status[go[at_goal]] = Status.REACHED
            go = go[~at_goal]
            if len(go):
                r = run_apf(go, tip[go], qg[go])
                stats["apf_steps"][go] += r.steps
                for j, i in enumerate(go):
                    extend(i, r.path[j, 1 : r.n_waypoints[j]])
                status[go] = r.status
            tick("escape", len(stuck), len(stuck))
        status[(status == Status.REACHED) & np.any(np.abs(tip - qg) > 1e-6, axis=1)] = Status.LOCAL_MINIMUM
        stats["stage"][status == Status.REACHED] = np.where(stats["escapes"][status == Status.REACHED] > 0, 1, 0)
    elif method == "astar":
        idx = np.where(valid)[0]
        tick("astar", 0, len(idx))
        if len(idx):
            a = host_search(arm, scene, qs[idx], qg[idx], config=config.astar, margin=m_b[idx], scene_index=idx if batched else None)
            stats["astar_nodes"][idx] = a.nodes_expanded
            ok = a.success
            for j, i in enumerate(idx):
                if ok[j]:
                    extend(i, a.path[j, 1 : a.n_waypoints[j]])
            status[idx] = np.where(ok, Status.REACHED, a.status)
            stats["stage"][idx[ok]] = 1
        tick("astar", len(idx), len(idx))

    # Assemble the APF/A* paths and re-check them densely (JAX); colliding ones go to IRRT.
    path, count = _to_capacity(segments, W)
    reached = np.where(status == Status.REACHED)[0]
    if method == "research" and len(reached):  # the field and lattice check sparsely: re-check, IRRT re-plans misses
        s, pidx = sub(reached)
        P = len(pidx)
        free = _sh.host(call("_path_free_batch", arm, s, rows(path[reached], P), rows(count[reached], P, np.int32),
                             np.float32(config.resolution), rows(m_b[reached], P), scene_axis=ax, mesh=mesh))[: len(reached)]
        status[reached[~free]] = Status.PATH_IN_COLLISION
        reached = reached[free]
    t_done[reached] = time.perf_counter() - t_begin

    # Stage 3: IRRT for what is left (or everything, for the RRT baselines).
    if method in ("research", "rrt", "irrt"):
        todo = np.where(valid & (status != Status.REACHED))[0]
        tick("irrt", 0, len(todo))
        if len(todo):
            run_rrt(todo, 2)
        tick("irrt", len(todo), len(todo))
        left = todo[status[todo] == Status.RRT_FAILED] if fallback is not None else todo[:0]
        if len(left):  # the trees that ran out of passes: both ends, no field biases
            tick("connect", 0, len(left))
            run_rrt(left, 3)
            tick("connect", len(left), len(left))

    # Stage 4: dense re-check, smoothing, statistics; an IRRT path the re-check rejects is re-planned
    # with a fresh tree (config.rrt_retries times).
    def finish(idx: np.ndarray) -> dict:
        s, pidx = sub(idx)
        P = len(pidx)
        f = call("_finish_batch", arm, s, rows(path[idx], P), rows(count[idx], P, np.int32), take(keys, pidx),
                 np.float32(config.resolution), rows(m_b[idx], P), scene_axis=ax, n_out=W, do_smooth=config.smooth, mesh=mesh)
        return jax.tree.map(lambda x: np.array(x[: len(idx)]), _sh.host(f))

    tick("smooth", 0, B)
    fin = finish(np.arange(B))
    tick("smooth", B, B)
    retry = np.where((status == Status.REACHED) & ~fin["free"] & (stats["stage"] >= 2))[0]
    for attempt in range(1, config.rrt_retries + 1):  # only tree paths (stages 2, 3) are retried, by their own tree
        if not len(retry):
            break
        tick("retry", 0, len(retry))
        run_rrt(retry, stats["stage"][retry], attempt)  # each path re-planned by the kind of tree that found it
        again = retry[status[retry] == Status.REACHED]
        tick("retry", len(again), len(retry))
        if len(again):
            f = finish(again)
            for k in fin:
                fin[k][again] = f[k]
        retry = again[~fin["free"][again]]
    solved = status == Status.REACHED
    collide = solved & ~fin["free"]
    status[collide] = Status.PATH_IN_COLLISION
    solved &= fin["free"]
    out_path = np.where(solved[:, None, None], fin["path"], path)
    out_n = np.where(solved, fin["n"], count).astype(np.int32)
    status[solved] = Status.SUCCESS

    if config.validate != "none":
        from .validate import validate_mjx, validate_native

        check = validate_mjx if config.validate == "mjx" else validate_native
        tick("validate", 0, int(solved.sum()))
        idx = np.where(solved)[0]
        if len(idx):
            ok = np.asarray(check(arm, _take(scene, idx) if batched else scene, out_path[idx], out_n[idx], qs[idx], qg[idx],
                                  resolution=config.resolution))
            status[idx[~ok]] = Status.VALIDATION_FAILED
            solved[idx[~ok]] = False
        tick("validate", int(solved.sum()), int(solved.sum()))

    total = time.perf_counter() - t_begin
    stats.update(
        joint_path_length=np.where(solved, fin["joint_path_length"], np.nan),
        ee_path_length=np.where(solved, fin["ee_path_length"], np.nan),
        execution_time=np.where(solved, fin["execution_time"], np.nan),
        smoothed=fin["smoothed"] & solved,
        planning_time=np.where(np.isnan(t_done), total, t_done),
        batch_time=np.full(B, total),
        q_start=qs,
        q_goal=qg,
        margin=m_b,
    )
    stats["stage"][~solved] = -1
    if ahead:
        compiling.cancel_ahead()  # the sizes this call did not reach
    return PlanResult(path=out_path, n_waypoints=out_n, success=solved, status=status, stats=stats)


def plan(
    arm: Arm,
    scene: Scene,
    q_start: Any,
    q_goal: Any,
    *,
    key: Any,
    params: APFParams | None = None,
    rrt_params: RRTParams | None = None,
    config: PlannerConfig = PlannerConfig(),
    margin: float = 0.01,
    on_invalid: str = "raise",
    progress: Progress | None = None,
) -> PlanResult:
    """Plans one problem (q_start, q_goal [n] rad); the result has no batch axis.

    Same pipeline and arguments as :func:`plan_batch`; ``plan(..., key=k)`` plans row i of
    ``plan_batch(..., key=key)`` with its random numbers when ``k = jax.random.fold_in(key, i)``
    (equal up to float32 rounding: see ``key`` in :func:`plan_batch`).

    Example:
      >>> res = jp.plan(arm, scene, q0, q1, key=jax.random.PRNGKey(0)); res.success
    """
    check_plan_call(arm, scene, None, key=key, config=config, margin=margin)  # types, key, margin
    n = arm.n_joints
    qs, qg = as_float_array(q_start, "q_start", (n,)), as_float_array(q_goal, "q_goal", (n,))
    for name, a in (("q_start", qs), ("q_goal", qg)):
        if a.shape != (n,):
            raise InputError(f"plan takes one problem: {name} must be [{n}] rad, got shape {a.shape} (plan_batch takes [B, {n}])")
    qs, qg = qs.reshape(1, n), qg.reshape(1, n)
    if _scene_batched(scene):
        raise InputError("plan takes one scene; use plan_batch for a batch of scenes")
    res = _plan_batch(arm, scene, qs, qg, _check_key(key)[None], params=params, rrt_params=rrt_params, config=config,
                      margin=margin, on_invalid=on_invalid, progress=progress)
    return PlanResult(
        path=res.path[0], n_waypoints=res.n_waypoints[0], success=res.success[0], status=res.status[0],
        stats={k: v[0] for k, v in res.stats.items()},
    )
