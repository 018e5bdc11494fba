"""Monte-Carlo evaluation: N random picking problems over random trees, one call, with error bars.

:func:`monte_carlo` draws ``n_trees`` seeded orchards (:func:`jaxplan.scenes.orchard`), builds
picking problems in each (:func:`jaxplan.problems.orchard_problems`: random collision-free start
poses × IK goals at the fruit targets), stacks the trees (:func:`jaxplan.scenes.stack`) and plans
every problem against its own tree with the batched planner, chunk by chunk. Problem j lives in tree
``j mod n_trees`` and plans with key ``fold_in(k_plan, j)``, so the rows equal one
:func:`jaxplan.plan_batch` call on the same problems with ``key=k_plan``
(:func:`problem_set` gives them; ``k_tree, k_prob, k_plan = jax.random.split(key, 3)``).

The report gives the success rate with its 95 % Wilson score interval (exact enough at any n and at
rates near 0 or 1, unlike the normal approximation), and the distribution (median, 5th and 95th
percentile) of path lengths, planning and execution times and A* nodes; :meth:`MonteCarloReport.histograms`
writes them as PNG. With ``out=`` the rows stream to a :class:`jaxplan.records.RowLog` and a killed
run resumes, as :func:`jaxplan.sweep.sweep`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, NamedTuple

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
from .sweep import Progress, _digest, chunk_size, key_data, params_dict, run_rows, scene_digest

DISTRIBUTIONS = ("joint_path_length", "ee_path_length", "planning_time", "execution_time", "astar_nodes")
Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default ``z``).

    ``(p̂ + z²/2n ± z √(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n)``; ``(0, 1)`` for ``n = 0``.
    """
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


class ProblemSet(NamedTuple):
    """Problems of a Monte-Carlo run.

    Attributes:
      scene: the trees stacked, leading axis T (:func:`jaxplan.scenes.stack`).
      tree: [N] tree of each problem; target: [N] its fruit target within the tree.
      q_start, q_goal: [N, n] rad.
      tree_seeds: [T] orchard seeds; obstacle_ratios: [T] measured ratios.
      k_plan: the planning key (problem j uses ``fold_in(k_plan, j)``).
    """

    scene: Scene
    tree: np.ndarray
    target: np.ndarray
    q_start: np.ndarray
    q_goal: np.ndarray
    tree_seeds: np.ndarray
    obstacle_ratios: np.ndarray
    k_plan: jax.Array

    def scenes(self, idx: Any = None) -> Scene:
        """Per-problem batched scene (problem ``idx``, default all): tree ``tree[j]`` for problem j."""
        t = self.tree if idx is None else self.tree[np.asarray(idx)]
        return jax.tree.map(lambda x: x[t], self.scene)


def problem_set(arm: Arm, n: int, *, key: Any, obstacle_ratio: float = 0.25, fruit: str = "apple", n_trees: int = 8,
                n_targets: int = 8, margin: float = 0.01) -> ProblemSet:
    """The problems :func:`monte_carlo` plans (same arguments): n problems over ``n_trees`` random trees.

    Tree t is ``orchard(seed=tree_seeds[t], ...)`` with seeds drawn from ``k_tree``; its
    ``ceil``/``floor(n / n_trees)`` problems come from ``orchard_problems(arm, tree, ·, key=fold_in(k_prob, t))``.

    Raises:
      InputError: ``n < 1``, ``n_trees < 1`` or more trees than problems; errors of the orchard
        generator (fruit, ratio) and of the problem builder (a tree with no reachable target).
    """
    from . import orchard, problems
    from .scene import stack

    for name, v in (("n", n), ("n_trees", n_trees)):
        check_count(v, name, 1)
    if n_trees > n:
        raise InputError(f"n_trees ({n_trees}) must not exceed n ({n}): every tree gets at least one problem")
    key = _check_key(key)
    k_tree, k_prob, k_plan = jax.random.split(key, 3)
    seeds = np.asarray(jax.random.randint(k_tree, (n_trees,), 0, np.iinfo(np.int32).max), np.int64)
    tree = np.arange(n) % n_trees
    target = np.zeros(n, np.int64)
    qs = np.zeros((n, arm.n_joints))
    qg = np.zeros((n, arm.n_joints))
    scenes, ratios = [], []
    for t, seed in enumerate(seeds):
        sc, info = orchard.orchard(seed=int(seed), obstacle_ratio=obstacle_ratio, fruit=fruit, n_targets=n_targets, return_info=True)
        rows = np.where(tree == t)[0]
        p = problems.orchard_problems(arm, sc, len(rows), key=jax.random.fold_in(k_prob, t), approach=-info["approach"], margin=margin)
        qs[rows], qg[rows], target[rows] = p.q_start, p.q_goal, p.target
        scenes.append(sc)
        ratios.append(info["obstacle_ratio"])
    return ProblemSet(scene=stack(scenes), tree=tree, target=target, q_start=qs, q_goal=qg, tree_seeds=seeds,
                      obstacle_ratios=np.asarray(ratios), k_plan=k_plan)


@dataclasses.dataclass(frozen=True)
class MonteCarloReport:
    """What :func:`monte_carlo` returns.

    Attributes:
      rows: one dict per problem, by ``id`` (= problem index): ``tree``, ``tree_seed``, ``target``,
        ``q_start``, ``q_goal`` and the outcome fields of :func:`jaxplan.sweep.result_rows`.
      n, successes, success_rate: counts and the rate.
      ci95: the 95 % Wilson interval of the success rate.
      distributions: ``{field: {"median", "p5", "p95", "mean", "n"}}`` over the successful problems
        (``astar_nodes``: over all problems), fields :data:`DISTRIBUTIONS`.
      status_counts: ``{Status name: count}``; stage_counts: ``{"apf", "apf+astar", "irrt", "rrt-connect", "failed"}``.
      trees: ``{"seeds": [...], "obstacle_ratios": [...]}``.
    """

    rows: list[dict]
    n: int
    successes: int
    success_rate: float
    ci95: tuple[float, float]
    distributions: dict[str, dict[str, float | None]]
    status_counts: dict[str, int]
    stage_counts: dict[str, int]
    trees: dict[str, list]

    def to_dict(self) -> dict:
        """The report without the rows (JSON-ready)."""
        d = dataclasses.asdict(self)
        d.pop("rows")
        d["ci95"] = list(self.ci95)
        return d

    def histograms(self, path: str) -> str:
        """One PNG with a histogram per distribution (:func:`jaxplan.plots.histograms`)."""
        from . import plots

        ok = [r for r in self.rows if r["success"]]
        labels = {"joint_path_length": "joint-space path length (rad)", "ee_path_length": "tool path length (m)",
                  "planning_time": "planning time (s, per chunk)", "execution_time": "execution time (s)", "astar_nodes": "A* nodes"}
        data = {labels[k]: np.array([np.nan if r[k] is None else r[k] for r in (self.rows if k == "astar_nodes" else ok)], float)
                for k in DISTRIBUTIONS}
        lo, hi = self.ci95
        return plots.histograms(data, path, f"{self.n} problems: success {100 * self.success_rate:.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)")


def _distribution(v: list) -> dict[str, float | None]:
    x = np.array([a for a in v if a is not None], float)
    if not len(x):
        return {"median": None, "p5": None, "p95": None, "mean": None, "n": 0}
    p5, med, p95 = np.percentile(x, [5, 50, 95])
    return {"median": float(med), "p5": float(p5), "p95": float(p95), "mean": float(x.mean()), "n": len(x)}


def report_of(rows: list[dict], trees: dict[str, list]) -> MonteCarloReport:
    """Aggregates Monte-Carlo rows into a :class:`MonteCarloReport`."""
    n = len(rows)
    ok = [r for r in rows if r["success"]]
    k = len(ok)
    dist = {f: _distribution([r[f] for r in (rows if f == "astar_nodes" else ok)]) for f in DISTRIBUTIONS}
    status: dict[str, int] = {}
    for r in rows:
        status[r["status"]] = status.get(r["status"], 0) + 1
    names = {0: "apf", 1: "apf+astar", 2: "irrt", 3: "rrt-connect", -1: "failed"}
    stages = {v: sum(r["stage"] == s for r in rows) for s, v in names.items()}
    return MonteCarloReport(rows=rows, n=n, successes=k, success_rate=k / n if n else 0.0, ci95=wilson_interval(k, n),
                            distributions=dist, status_counts=status, stage_counts=stages, trees=trees)


def monte_carlo(
    arm: Arm,
    n: int,
    *,
    key: Any,
    obstacle_ratio: float = 0.25,
    fruit: str = "apple",
    n_trees: int = 8,
    n_targets: int = 8,
    params: APFParams | None = None,
    rrt_params: RRTParams | None = None,
    config: _batch.PlannerConfig = _batch.PlannerConfig(),
    margin: float = 0.01,
    chunk: int | None = None,
    out: str | os.PathLike | None = None,
    progress: Progress | None = None,
    devices: _sh.Devices = None,
) -> MonteCarloReport:
    """Plans ``n`` random picking problems over ``n_trees`` random trees and reports the statistics.

    Args:
      arm: the arm (the orchard scenes expect :func:`jaxplan.problems.orchard_arm`).
      n: number of problems (start pose × fruit target × tree).
      key: PRNG key of the whole run (trees, problems and planning; see :func:`problem_set`).
      obstacle_ratio: orchard obstacle ratio (paper Fig. 16: 0.15, 0.25, 0.35).
      fruit: fruit family (:data:`jaxplan.orchard.FRUIT_FAMILIES`).
      n_trees: random trees; n_targets: pick targets per tree.
      params, rrt_params, config, margin: planner gains and configuration (:func:`jaxplan.plan_batch`).
      chunk: problems per planner call (default: as many as fit in memory, at most 1024).
      out: a ``.jsonl`` row log; rows are appended chunk by chunk and a rerun resumes from it.
      progress: callback ``progress("mc", done, n)`` after every chunk.
      devices: as :func:`jaxplan.plan_batch` (the chunk is split over the devices).

    Returns:
      :class:`MonteCarloReport`.

    Raises:
      InputError: bad sizes or key; ConfigError: ``out`` holds another run.

    Example:
      >>> rep = jp.monte_carlo(jp.problems.orchard_arm(), 1000, key=jax.random.PRNGKey(0))
      >>> rep.success_rate, rep.ci95
    """
    ps = problem_set(arm, n, key=key, obstacle_ratio=obstacle_ratio, fruit=fruit, n_trees=n_trees, n_targets=n_targets, margin=margin)
    mesh = _sh.batch_mesh(devices)
    chunk = chunk_size(arm, ps.scene, config, n, chunk, key=key, margin=margin, mesh=mesh)
    base = APFParams() if params is None else params
    trees = {"seeds": ps.tree_seeds.tolist(), "obstacle_ratios": ps.obstacle_ratios.tolist()}
    log = None
    if out is not None:
        from .records import RowLog

        log = RowLog(out, {
            "kind": "jaxplan.monte_carlo", "version": 1, "n": int(n), "key": key_data(key), "obstacle_ratio": float(obstacle_ratio),
            "fruit": fruit, "n_trees": int(n_trees), "n_targets": int(n_targets), "problems": _digest(ps.q_start, ps.q_goal),
            "scene": scene_digest(ps.scene), "config": repr(config), "params": params_dict(base),
            "rrt_params": None if rrt_params is None else params_dict(rrt_params), "margin": float(margin),
        })

    def make_chunk(ids):
        keys = jax.vmap(lambda i: jax.random.fold_in(ps.k_plan, i))(jnp.asarray(ids, jnp.int32))
        extra = [{"tree": int(ps.tree[j]), "tree_seed": int(ps.tree_seeds[ps.tree[j]]), "target": int(ps.target[j]),
                  "q_start": ps.q_start[j].tolist(), "q_goal": ps.q_goal[j].tolist()} for j in ids]
        return ps.scenes(ids), ps.q_start[ids], ps.q_goal[ids], keys, base, extra

    rows = run_rows(arm, n, make_chunk, rrt_params=rrt_params, config=config, margin=margin, on_invalid="status",
                    chunk=chunk, log=log, progress=progress, mesh=mesh, stage="mc")
    return report_of(rows, trees)
