"""``plan_batch`` under several :class:`jaxplan.PlannerConfig` variants, one process, the same problems.

Each variant is a name and field overrides, ``name:field=value,stage.field=value`` (an empty list is
the default configuration); e.g. the trees of one extension a pass for 1,500 passes, the planner's
defaults before session 27, against today's:

  python experiments/18_config_ab.py --B 4096 --variants \\
      "k1:rrt.extensions=1,rrt.max_iters=1500,fallback.extensions=1,fallback.max_iters=1500" "default:"
  python experiments/18_config_ab.py --small       # smoke test

On ``--B`` problems of ``--set`` (experiment 02's sets: ``tabletop20``, the default, or an orchard,
``orchard0.25`` …), each variant gets one first call (compilation; variants share the programs they
have in common, so a later variant's first call can read low), then ``--repeats`` warm calls; the
variants' warm calls alternate, so a drift of the machine touches them alike. Per variant: first-call
and median warm time, plans per second, success, median joint path length of the solved, how many
problems each stage solved (APF / after A* escapes / IRRT / RRT-Connect), and the stage times of its
last call. E.g. the A* escape rounds (``max_escapes``, 3 by default) on the orchard:

  python experiments/18_config_ab.py --set orchard0.25 --B 256 --variants "default:" "esc1:max_escapes=1" "esc0:max_escapes=0"

An ``arm.self_blocks=whole`` item makes the arm test its whole self-collision table (the layout
before ``Arm.self_blocks``): ``--variants "default:" "whole:arm.self_blocks=whole"``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

import jaxplan as jp

NAME = "18_config_ab"


def override(cfg: jp.PlannerConfig, spec: str) -> jp.PlannerConfig:
    """``cfg`` with the overrides of ``spec`` (``field=value`` or ``stage.field=value``, comma-separated);
    each value is converted to the type of the field it replaces. ``arm.*`` items are the arm's
    (:func:`arm_override`)."""
    for item in filter(None, spec.split(",")):
        path, _, val = item.partition("=")
        if path.strip().startswith("arm."):
            continue
        *outer, leaf = path.strip().split(".")
        parent = getattr(cfg, outer[0]) if outer else cfg
        if len(outer) > 1 or not dataclasses.is_dataclass(parent) or not hasattr(parent, leaf):
            raise SystemExit(f"unknown PlannerConfig field {path!r} in variant {spec!r}")
        old = getattr(parent, leaf)
        new = (val.strip().lower() in ("1", "true", "yes")) if isinstance(old, bool) else type(old)(val)
        parent = dataclasses.replace(parent, **{leaf: new})
        cfg = dataclasses.replace(cfg, **{outer[0]: parent}) if outer else parent
    return cfg


def arm_override(arm: jp.Arm, spec: str) -> jp.Arm:
    """``arm`` with the ``arm.*`` items of ``spec``: ``arm.self_blocks=whole`` tests the whole S × S
    self-collision table instead of the arm's rectangles."""
    for item in filter(None, spec.split(",")):
        path, _, val = item.partition("=")
        if not path.strip().startswith("arm."):
            continue
        if (path.strip(), val.strip()) != ("arm.self_blocks", "whole"):
            raise SystemExit(f"unknown arm override {item!r} in variant {spec!r} (known: arm.self_blocks=whole)")
        arm = _bench.whole_self_table(arm)
    return arm


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--B", type=int, default=256)
    p.add_argument("--set", default="tabletop20", choices=_bench.PROBLEM_SETS, help="problem set (experiment 02's)")
    p.add_argument("--variants", nargs="+", default=["k1:rrt.extensions=1,rrt.max_iters=1500,fallback.extensions=1,fallback.max_iters=1500", "default:"])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--arm", choices=["auto", "mbm", "ur5"], default="auto")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        _bench.smoke_cache()
        args.B, args.repeats, args.arm = 2, 1, "ur5"
        args.variants = ["k1:rrt.extensions=1,rrt.max_iters=40,fallback.extensions=1,fallback.max_iters=40",
                         "k4:rrt.extensions=4,rrt.max_iters=10,fallback.extensions=4,fallback.max_iters=10"]
    variants = [(name, spec, override(jp.PlannerConfig(), spec)) for name, _, spec in (v.partition(":") for v in args.variants)]
    dev = _bench.device_info()
    ps = _bench.problem_set(args.set, args.B, args.seed, _bench.orchard_scenes([args.set], args.seed), arm=args.arm)
    print(dev["device"], ps["describe"])
    clock = _bench.StageClock()

    def call(cfg, spec):
        clock.start()
        t0 = time.perf_counter()
        res = jp.plan_batch(arm_override(ps["arm"], spec), ps["scene"], ps["q_start"], ps["q_goal"], key=jax.random.PRNGKey(args.seed + 1),
                            on_invalid="status", progress=clock, config=cfg)
        return res, time.perf_counter() - t0

    rows = [{"variant": name, "overrides": spec, "B": args.B, "warm_s": []} for name, spec, _ in variants]
    for row, (_, spec, cfg) in zip(rows, variants):
        res, row["first_s"] = call(cfg, spec)
        sm = _bench.summary(res)
        row.update(success=sm["success"], median_joint_path_rad=sm["median_joint_path_length_rad"], solved_by_stage=sm["stages"])
    for _ in range(args.repeats):
        for row, (_, spec, cfg) in zip(rows, variants):
            row["warm_s"].append(call(cfg, spec)[1])
            row["stage_s"] = dict(clock.seconds)
    print(f"{'variant':>10} {'first s':>8} {'warm s':>8} {'plans/s':>8} {'success':>8} {'path rad':>9} {'by stage':>15}  stages of the last call")
    for row in rows:
        row["median_s"] = float(np.median(row["warm_s"]))
        row["plans_per_s"] = args.B / row["median_s"]
        L, by = row["median_joint_path_rad"], row["solved_by_stage"]
        print(f"{row['variant']:>10} {row['first_s']:8.1f} {row['median_s']:8.3f} {row['plans_per_s']:8.1f} {row['success']:8.3f} "
              f"{L if L is not None else float('nan'):9.3f} {'/'.join(str(by[k]) for k in ('apf', 'apf_astar', 'irrt', 'rrt_connect')):>15}  " + " ".join(f"{k} {v:.2f}s" for k, v in row["stage_s"].items()))
    out = {"experiment": NAME, "command": _bench.command_line(), "set": args.set, "describe": ps["describe"], "repeats": args.repeats, "rows": rows, **dev}
    _bench.write_json(args.out, NAME, out)
    return out


if __name__ == "__main__":
    main()
