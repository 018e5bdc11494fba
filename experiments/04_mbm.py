"""MotionBenchMaker UR5: all 700 problems (7 scene families × 100), per family valid / success / time / length.

Runs :func:`jaxplan.benchmark.mbm_benchmark` (what ``jaxplan mbm PATH`` runs) on
``ur5_problems.tar.bz2`` with the spherized UR5 beside it: problems planned in batches of
``--batch`` (time per problem = batch wall time / batch size, warm; the first call, compilation
included, apart), successes re-checked in native MuJoCo. ``--limit N`` takes N problems
round-robin over the families. Without the data (``$JAXPLAN_MBM_DIR``, ``../shared/mbm``) the
script records that it skipped. Writes ``<out>/04_mbm.json``.

  python experiments/04_mbm.py                 # all 700
  python experiments/04_mbm.py --limit 70      # 10 per family
  python experiments/04_mbm.py --small         # smoke test (2 problems)
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _bench

from jaxplan import benchmark

NAME = "04_mbm"


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--path", default=None, help="ur5_problems.tar.bz2 (default: found beside the UR5 model)")
    p.add_argument("--limit", type=int, default=None)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--validate", choices=("native", "mjx", "none"), default="native")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default="experiments/results")
    args = p.parse_args(argv)
    if args.small:
        _bench.smoke_cache()
        args.limit, args.batch = 2, 2
    dev = _bench.device_info()
    d = _bench.mbm_dir()
    path = args.path or (os.path.join(d, "ur5_problems.tar.bz2") if d else None)
    out = {"experiment": NAME, "command": _bench.command_line(), **dev}
    if not path or not os.path.exists(path):
        reason = f"MotionBenchMaker problems not found ({path or 'no data folder'}); set JAXPLAN_MBM_DIR or --path"
        print(reason)
        out.update(skipped=reason, rows=[{"family": "(none)", "skipped": reason}])
        _bench.write_json(args.out, NAME, out)
        return out
    arm = benchmark.mbm_arm(os.path.dirname(path))

    def save(r: dict) -> dict:  # after every batch: a run cut short keeps the problems it planned
        out.update({k: v for k, v in r.items() if k not in ("families",)}, rows=r["families"], limit=args.limit)
        _bench.write_json(args.out, NAME, out)
        print(f"{r['n_planned']}/{r['n_problems']} planned, {r['overall']['solved']} solved", flush=True)
        return out

    r = benchmark.mbm_benchmark(path, arm, limit=args.limit, batch=args.batch, seed=args.seed, validate=args.validate,
                                on_batch=save)
    print(benchmark.format_mbm_table(r))
    return save(r)


if __name__ == "__main__":
    main()
