"""Shared helpers of the benchmark scripts (not an experiment itself: no ``NN_`` prefix).

Machine description, the MotionBenchMaker data location, the benchmark arm, timing statistics and
atomic JSON output, so every ``NN_*.py`` script reports the same way and ``write_benchmarks.py``
can read them all.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# FP32 (non-tensor-core) peaks of the GPUs these scripts meet, FLOP/s, from the vendors' datasheets.
# The H100 SXM (80 GB HBM3) and the H200 share the GH100 SXM die and clocks: 67 TFLOP/s FP32.
GPU_FP32_PEAK = {
    "H100 PCIe": 51.2e12,
    "H100 NVL": 60.0e12,
    "H100": 67.0e12,  # SXM, "NVIDIA H100 80GB HBM3"
    "H200": 67.0e12,
    "A100": 19.5e12,
    "L4": 30.3e12,
}


def mbm_dir() -> str | None:
    """The folder holding ``ur5_spherized.urdf`` / ``ur5.srdf`` (and maybe the problem tarball), or None.

    Looked up in ``$JAXPLAN_MBM_DIR``, ``../shared/mbm`` beside the repository, ``wheels/mbm`` (the
    device machine's copy, without the tarball).
    """
    for d in (os.environ.get("JAXPLAN_MBM_DIR"), os.path.join(ROOT, "..", "shared", "mbm"), os.path.join(ROOT, "wheels", "mbm")):
        if d and os.path.exists(os.path.join(d, "ur5_spherized.urdf")):
            return os.path.normpath(d)
    return None


def bench_arm(urdf: str | None = None, srdf: str | None = None, which: str = "auto"):
    """The benchmark arm and a label: the MotionBenchMaker UR5 sphere model when found, else ``arms.ur5()``.

    Args:
      urdf, srdf: explicit files (override the lookup).
      which: ``"auto"`` (MBM model if found), ``"mbm"`` (required), ``"ur5"`` (the D-H preset).
    """
    import jaxplan as jp

    if urdf:
        return jp.arms.from_urdf(urdf, srdf), f"from_urdf({os.path.basename(urdf)})"
    d = mbm_dir() if which in ("auto", "mbm") else None
    if d is not None:
        s = os.path.join(d, "ur5.srdf")
        return jp.arms.from_urdf(os.path.join(d, "ur5_spherized.urdf"), s if os.path.exists(s) else None), "mbm ur5_spherized.urdf + ur5.srdf"
    if which == "mbm":
        raise SystemExit("the MotionBenchMaker UR5 model was asked for but ur5_spherized.urdf was not found (set JAXPLAN_MBM_DIR)")
    return jp.arms.ur5(), "arms.ur5() (D-H preset)"


def whole_self_table(arm):
    """``arm`` testing its whole S × S self-collision table (the layout before ``Arm.self_blocks``): the
    baseline of that layout's A/B runs (01's ``is_free_whole_table``, 18's ``arm.self_blocks=whole``)."""
    return arm.replace(self_blocks=((0, arm.n_spheres, 0, arm.n_spheres),))


def smoke_cache() -> str | None:
    """For ``--small`` runs only: JAX's persistent compilation cache in ``<tmp>/jaxplan_smoke_xla``.

    The smoke tests compile the same planner stages in several scripts and on every run; the cache
    lets later ones load them. Never used for measured runs (their compile times are reported).
    """
    import tempfile

    from jaxplan.cli import enable_compile_cache

    return enable_compile_cache(os.path.join(tempfile.gettempdir(), "jaxplan_smoke_xla"))


def cpu_fp32_peak() -> float:
    """FP32 peak of this host's CPUs, FLOP/s: cores × clock × FMA lanes (an upper bound; base clock read
    from /proc/cpuinfo, 2 FMA units of 8 (AVX2) or 16 (AVX-512) lanes, 2 FLOP each)."""
    mhz, wide = 2000.0, 8
    try:
        with open("/proc/cpuinfo") as f:
            text = f.read()
        for line in text.splitlines():
            if line.startswith("cpu MHz"):
                mhz = float(line.split(":")[1])
                break
        if " avx512f" in text:
            wide = 16
    except OSError:
        pass
    return (os.cpu_count() or 1) * mhz * 1e6 * 2 * wide * 2


def code_version(root: str = ROOT) -> dict[str, Any]:
    """When a run measured, and on what code.

    ``measured_at``: the UTC time. ``git_commit``: the commit checked out at ``root``, and
    ``git_dirty``: whether the package or the experiment scripts differ from it (results files do not
    count); both None outside a git checkout, as on the device machine, which gets a copy of the
    working tree without its history. ``source_sha``: :func:`jaxplan.compiling.source_hash`, the same
    on every copy of the same code, so a device result can still be matched to a commit.
    """
    from jaxplan import compiling

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", "-C", root, *args], check=False, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "--short=12", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no", "--", "jaxplan", "experiments/*.py", "experiments/*.sh") if commit else None
    return {
        "measured_at": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%MZ"),
        "git_commit": commit,
        "git_dirty": None if status is None else bool(status),
        "source_sha": compiling.source_hash()[:12],
    }


def device_info() -> dict[str, Any]:
    """Platform, device kind, count, host CPU, JAX version, the FP32 peak used for roofline fractions and
    :func:`code_version`."""
    import jax

    from jaxplan import compiling

    dev = jax.devices()[0]
    kind = getattr(dev, "device_kind", "") or ""
    peak, source = None, ""
    if dev.platform == "gpu":
        for name, v in GPU_FP32_PEAK.items():  # most specific names first
            if name.lower() in kind.lower():
                peak, source = v, f"datasheet FP32 non-tensor peak of {name}"
                break
    elif dev.platform == "cpu":
        peak, source = cpu_fp32_peak(), "cores x clock x 2 FMA x SIMD lanes x 2 (estimate)"
    return {
        "platform": dev.platform,
        "device_kind": kind,
        "device": f"{dev.platform}:{kind}",
        "n_devices": jax.device_count(),
        "host": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "fp32_peak_flops": peak,
        "fp32_peak_source": source,
        "contended": os.environ.get("JAXPLAN_BENCH_CONTENDED", "1" if (os.cpu_count() or 1) <= 2 else "0") == "1",
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "compiler_options": compiling.compiler_options(),
        **code_version(),
    }


#: Seconds of back-to-back calls before a GPU timing: an idle GPU sits at a low clock (345 MHz read on
#: the device tool's H100 and H200 before a run, 1,980 MHz under load), and a timing of a few calls
#: of a millisecond each would start from it.
GPU_WARM_UP_S = 0.5


def warm_up(fn: Callable[[], Any]) -> int:
    """Calls ``fn`` (which must block until its result is ready) back to back for :data:`GPU_WARM_UP_S`
    where JAX's default device is a GPU; elsewhere not at all. Returns the calls made."""
    import jax

    if jax.default_backend() != "gpu":
        return 0
    end, n = time.perf_counter() + GPU_WARM_UP_S, 0
    while time.perf_counter() < end:
        fn()
        n += 1
    return n


def timed(fn: Callable[[], Any], repeats: int) -> tuple[Any, list[float]]:
    """Runs ``fn`` ``repeats`` times; returns the last result and the wall times, s."""
    times, out = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, times


def streamed(fn: Callable[[], Any], calls: int, rounds: int = 1) -> list[float]:
    """Seconds a call of ``fn`` (which must *not* block) when ``calls`` calls are enqueued back to back
    and waited for together, one figure a round: the throughput of a stream of batches, where JAX's
    asynchronous dispatch hides each call's host launch and wake-up behind the device's work."""
    import jax

    times = []
    for _ in range(max(1, rounds)):
        t0 = time.perf_counter()
        jax.block_until_ready([fn() for _ in range(max(1, calls))])
        times.append((time.perf_counter() - t0) / max(1, calls))
    return times


def stats(x: Any) -> dict[str, float | None]:
    """Median, 95th percentile, min and count of a list of numbers (None when empty)."""
    a = np.asarray([v for v in np.ravel(np.asarray(x, float)) if np.isfinite(v)])
    if a.size == 0:
        return {"median": None, "p95": None, "min": None, "n": 0}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "min": float(a.min()), "n": int(a.size)}


def command_line() -> str:
    """The command that ran this script, as a user would type it."""
    argv = [os.path.relpath(sys.argv[0], ROOT) if os.path.isabs(sys.argv[0]) else sys.argv[0]] + sys.argv[1:]
    return "python " + " ".join(argv)


def write_json(out_dir: str, name: str, data: dict[str, Any]) -> str:
    """Writes ``<out_dir>/<name>.json`` atomically (NaN/inf become null); returns the path."""
    from jaxplan.cli import _jsonable
    from jaxplan.scene import atomic_write_text

    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, name + ".json")
    atomic_write_text(path, json.dumps(_jsonable(data), indent=1))
    return path


class StageClock:
    """``plan_batch``'s progress callback that books the wall time between two ticks to the stage
    of the later tick (``apf``, ``escape`` rounds with their A* and APF re-run, ``irrt`` — its 0 tick
    books the dense re-check before it —, ``smooth``), so a row says where its time went."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._last = None

    def start(self) -> None:
        self.seconds, self._last = {}, time.perf_counter()

    def __call__(self, stage: str, done: int, total: int) -> None:
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - self._last
        self._last = now


def tabletop_problems(n: int, n_obs: int, seed: int, scenes: int = 8, distinct: int = 256, which: str = "auto") -> dict:
    """``n`` table-top problems: ``scenes`` scenes (``n_obs`` spheres + table), at most ``distinct`` distinct
    problems tiled to ``n``; a dict of arm, per-problem scene, ``q_start``/``q_goal`` [n, 6] and a description."""
    import jax

    import jaxplan as jp

    arm, label = bench_arm(which=which)
    S = max(1, min(scenes, n))
    per = -(-min(n, distinct) // S)
    stacked, pr, _ = jp.scenes.tabletop_set(S, n_obs, n_per_scene=per, seed=seed, arm=arm)
    P = len(pr.q_start)
    idx = np.arange(n) % P
    scene = jax.tree.map(lambda x: x[idx], stacked)
    return {"arm": arm, "scene": scene, "q_start": pr.q_start[idx], "q_goal": pr.q_goal[idx], "batched": True,
            "describe": f"{S} table-top scenes x {per} problems ({n_obs} spheres + table), {label} ({arm.n_spheres} spheres)",
            "distinct": P}


#: The problem sets of experiments 02 and 18: orchards at three obstacle ratios, 20-sphere table tops.
PROBLEM_SETS = ("orchard0.15", "orchard0.25", "orchard0.35", "tabletop20")


def orchard_scenes(names: list[str], seed: int) -> dict[str, tuple]:
    """The orchard scene and info of every ``orchardR`` set, padded to one capacity per primitive kind.

    Padded slots are masked out (no effect on results), so every orchard set runs the same compiled
    executables: one compilation per batch size for all ratios. The sparser orchards pay for the
    padded slots in the distance kernels, so their times are slightly pessimistic.
    """
    import jaxplan as jp

    made = {n: jp.scenes.orchard(seed=seed, obstacle_ratio=float(n[len("orchard"):]), n_targets=8, return_info=True)
            for n in names if n.startswith("orchard")}
    if not made:
        return {}
    cap = {k: max(sc.capacity(k) for sc, _ in made.values()) for k in jp.scene.KINDS}
    cap["target"] = max(int(sc.target.shape[-2]) for sc, _ in made.values())
    return {n: (jp.scenes.pad(sc, cap), info) for n, (sc, info) in made.items()}


def problem_set(name: str, n: int, seed: int, orchards: dict, tabletop_scenes: int = 8, tabletop_distinct: int = 256,
                arm: str = "auto") -> dict:
    """Arm, scene (one, or batched per problem), ``q_start``/``q_goal`` [n, 6] and a description of the set
    ``name`` (:data:`PROBLEM_SETS`); ``orchards`` from :func:`orchard_scenes`, the table-top options as
    :func:`tabletop_problems`' ``scenes``, ``distinct`` and ``which``."""
    import jax

    import jaxplan as jp

    if name.startswith("orchard"):
        scene, info = orchards[name]
        arm = jp.problems.orchard_arm()
        pr = jp.problems.orchard_problems(arm, scene, n, key=jax.random.PRNGKey(seed), approach=-info["approach"])
        return {"arm": arm, "scene": scene, "q_start": pr.q_start, "q_goal": pr.q_goal, "batched": False,
                "describe": f"apple orchard seed {seed}, measured obstacle ratio {info['obstacle_ratio']:.3f}, "
                            f"{scene.n_obstacles} primitives (padded to the densest orchard's capacity), orchard UR5 ({arm.n_spheres} spheres)",
                "obstacle_ratio": info["obstacle_ratio"], "distinct": n}
    if name.startswith("tabletop"):
        return tabletop_problems(n, int(name[len("tabletop"):]), seed, tabletop_scenes, tabletop_distinct, arm)
    raise SystemExit(f"unknown problem set {name!r}; choose from {PROBLEM_SETS}")


def summary(res) -> dict:
    """Success, solved count, median joint / end-effector path length of the solved, and how many
    problems each stage solved, of one ``PlanResult``."""
    ok = np.asarray(res.success)
    med = (lambda k: float(np.nanmedian(res.stats[k][ok])) if ok.any() else None)
    return {"success": float(ok.mean()), "n_solved": int(ok.sum()),
            "median_joint_path_length_rad": med("joint_path_length"), "median_ee_path_length_m": med("ee_path_length"),
            "stages": {"apf": int((res.stats["stage"] == 0).sum()), "apf_astar": int((res.stats["stage"] == 1).sum()),
                       "irrt": int((res.stats["stage"] == 2).sum()), "rrt_connect": int((res.stats["stage"] == 3).sum()),
                       "failed": int((~ok).sum())}}
