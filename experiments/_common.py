"""Helpers shared by the paper-reproduction experiments (11–16): problem sets, planner runs, JSON output.

Not an experiment itself (no ``NN_`` prefix, so the smoke test does not run it). Every helper keeps the
experiments on the public API: ``jp.scenes.orchard``, ``jp.problems.orchard_problems``,
``jp.plan_batch`` with ``jp.batch.for_method``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from typing import Any

import jax
import numpy as np

import jaxplan as jp
from jaxplan.cli import _jsonable
from jaxplan.scene import atomic_write_text

#: The paper's planners (Table 3's columns) and the jaxplan method that plays each one.
#: "Reference [21]" is the classic APF (eq. 7–8, no escape), as issue 4 maps it.
PLANNERS = {"IRRT": "irrt", "IAPF": "iapf", "classic APF [21]": "apf", "research": "research"}


def enable_compile_cache(path: str = ".jax_cache") -> None:
    """Persistent XLA compilation cache, so a rerun (or the next experiment) skips recompiling.

    Only the command-line entry points call it: the test process keeps JAX's defaults.
    """
    from jaxplan.cli import enable_compile_cache as enable

    enable(os.path.abspath(path))


def machine() -> dict[str, Any]:
    """Where a run happened: CPU model, cores, load average at the start, JAX device and version."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    dev = jax.devices()[0]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"cpu": cpu, "cpu_count": os.cpu_count(), "load_avg_1min": load,
            "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}", "jax": jax.__version__}


def parser(doc: str) -> argparse.ArgumentParser:
    """The experiments' argument parser: description from the docstring, and ``--seed``, ``--small``, ``--out``."""
    p = argparse.ArgumentParser(description=doc.split("\n")[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true", help="tiny sizes for the smoke test")
    p.add_argument("--out", default="experiments/results")
    return p


def save_figure(fig, path: str) -> str:
    """Lays out, writes (small PNG, 80 dpi) and closes a matplotlib figure; returns ``path``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def run_main(main) -> None:
    """Command-line entry point of an experiment: persistent compile cache, then ``main(sys.argv[1:])``."""
    import sys

    enable_compile_cache()
    main(sys.argv[1:])


def write_json(out_dir: str, name: str, data: dict[str, Any]) -> str:
    """Writes ``<out_dir>/<name>.json`` atomically (NaN/inf become null) and returns its path."""
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{name}.json")
    atomic_write_text(path, json.dumps(_jsonable(data), indent=1))
    return path


def replot(out_dir: str, name: str, figure) -> dict[str, Any]:
    """Redraws ``<out_dir>/<name>.png`` from ``<out_dir>/<name>.json`` with ``figure(out, path)`` and records it there.

    For a run stopped before its end: its JSON holds every round it finished, but no figure yet.
    """
    with open(os.path.join(out_dir, f"{name}.json")) as fh:
        out = json.load(fh)
    path = os.path.join(out_dir, f"{name}.png")
    figure(out, path)
    out["figures"] = [path]
    write_json(out_dir, name, out)
    return out


def command(name: str, argv: list[str] | None) -> str:
    """The command line that reproduces a run (for RESULTS.md)."""
    args = " ".join(argv) if argv else ""
    return f"python experiments/{name}.py {args}".strip()


def make_scenes(specs, n_targets: int = 3) -> list:
    """``[(scene, info)]``: ``jp.scenes.orchard`` for each ``(seed, obstacle_ratio, fruit)`` of ``specs``."""
    return [jp.scenes.orchard(seed=int(sd), obstacle_ratio=r, fruit=f, n_targets=n_targets, return_info=True) for sd, r, f in specs]


def spare(n: int) -> int:
    """Scenes to generate so that ``n`` usable ones remain after skipping unreachable ones."""
    return n + max(2, n // 5)


def orchard_set(made: list, n_per_scene: int = 1, key_base: int = 0, capacity: dict[str, int] | None = None,
                n_scenes: int | None = None, standoff: float = 0.0):
    """One problem set: for each ``(scene, info)`` of ``made`` (:func:`make_scenes`), ``n_per_scene`` problems in it.

    With ``n_scenes``, stops after that many usable scenes (``made`` may hold spares for the skipped ones).
    ``standoff`` (m): goals put the tool point that far short of the fruit centre along the approach
    (a pre-grasp pose; :func:`jaxplan.problems.orchard_problems`).

    All scenes are padded to one capacity (``capacity``, default :func:`common_capacity` of the set)
    before the problems are drawn, so IK and the planner compile once for the whole set.

    Returns:
      ``(scenes, infos, q_start [B, 6], q_goal [B, 6], scene_of [B])`` — ``scene_of[i]`` indexes the
      (padded) scene of problem i. A scene without a reachable target (UnreachableError) is skipped
      and its seed listed in ``info["skipped"]`` of every scene (the set is smaller by that many).
    """
    arm = jp.problems.orchard_arm()
    cap = capacity or common_capacity([s for s, _ in made])
    scenes, infos, qs, qg, idx, skipped = [], [], [], [], [], []
    for scene, info in made:
        if n_scenes is not None and len(scenes) == n_scenes:
            break
        scene = jp.scenes.pad(scene, cap)
        try:
            pr = jp.problems.orchard_problems(arm, scene, n_per_scene, key=jax.random.PRNGKey(key_base + info["seed"]),
                                              approach=-info["approach"], standoff=standoff)
        except jp.UnreachableError:
            skipped.append(info["seed"])
            continue
        idx += [len(scenes)] * n_per_scene
        scenes.append(scene)
        infos.append({k: info[k] for k in ("obstacle_ratio", "requested_ratio", "family", "seed")})
        qs.append(pr.q_start)
        qg.append(pr.q_goal)
    if not scenes:
        raise jp.UnreachableError(f"no scene of seeds {[i['seed'] for _, i in made]} has a reachable target")
    for info in infos:
        info["skipped"] = skipped
    return scenes, infos, np.concatenate(qs), np.concatenate(qg), np.asarray(idx)


def per_problem_scene(scenes, scene_of: np.ndarray):
    """A batched scene with one entry per problem (``jp.scenes.stack`` of ``scenes[scene_of[i]]``)."""
    return jp.scenes.stack([scenes[i] for i in scene_of])


def common_capacity(scenes) -> dict[str, int]:
    """Per-kind power-of-two capacities that hold every scene: one compiled shape for them all."""
    cap = {}
    for k in jp.scene.KINDS:
        n = max(s.capacity(k) for s in scenes)
        cap[k] = 1 << max(0, n - 1).bit_length()
    n = max(int(s.target.shape[-2]) for s in scenes)
    cap["target"] = 1 << max(0, n - 1).bit_length()
    return cap


def chunk_size(arm, scene, config, *, most: int = 16, budget: float = 3 * 2**30) -> int:
    """Largest power of two ≤ ``most`` whose ``plan_batch`` call fits ``budget`` bytes (:func:`jaxplan.memory.estimate`).

    The machine is shared, so a call stays far below the free RAM that ``plan_batch`` itself checks.
    """
    from jaxplan.memory import estimate

    c = most
    while c > 1 and estimate(arm, scene, c, config).bytes > budget:
        c //= 2
    return c


def run_planner(arm, scene, qs, qg, method: str, *, seed: int, validate: str = "native", chunk: int | None = None,
                **config) -> dict[str, Any]:
    """``jp.plan_batch`` with ``jp.batch.for_method(method)``; per-problem results as numpy arrays.

    Successes are validated with MuJoCo (``validate="native"``: dense ``mj_collision`` on the MJCF of
    the arm and scene), so a reported success is collision-free in an independent model. The batch
    runs in calls of at most ``chunk`` problems (default :func:`chunk_size`); call c uses the key
    ``fold_in(PRNGKey(seed), c)``.

    Returns:
      dict: ``success``, ``status`` and every ``res.stats`` entry ([B] each), ``batch_s`` (summed wall
      time of the calls, s), ``path`` / ``n_waypoints`` (the planned paths).
    """
    cfg = jp.batch.for_method(method, validate=validate, **config)
    B = len(qs)
    batched = np.ndim(scene.ground_z) == 1
    if chunk is None:
        chunk = chunk_size(arm, scene, cfg)
    parts, wall = [], 0.0
    for c, i0 in enumerate(range(0, B, chunk)):
        sl = slice(i0, min(B, i0 + chunk))
        s = jax.tree.map(lambda x, sl=sl: x[sl], scene) if batched else scene
        t0 = time.perf_counter()
        res = jp.plan_batch(arm, s, qs[sl], qg[sl], key=jax.random.fold_in(jax.random.PRNGKey(seed), c), config=cfg,
                            on_invalid="status")
        wall += time.perf_counter() - t0
        part = {k: np.asarray(v) for k, v in res.stats.items() if np.ndim(v) >= 1}
        part.update(success=np.asarray(res.success), status=np.asarray(res.status), path=np.asarray(res.path),
                    n_waypoints=np.asarray(res.n_waypoints))
        parts.append(part)
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    out["batch_s"] = wall
    return out


def nanmean(x) -> float | None:
    """Mean of the finite entries (None if there are none)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else None


def nanmedian(x) -> float | None:
    """Median of the finite entries (None if there are none)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if len(x) else None
