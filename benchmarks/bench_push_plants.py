#!/usr/bin/env python3
"""The bench's push cases on held-out random plants, not only on the default plant.

`ballplate bench control` measures the 0.3 m/s push (four cases, worst reported) on the default plant
only. Here the same cases (``ballplate.evaluation.scenarios.push_cases``) run on held-out plants 10000 up, once
with the controller's defaults and once with ``--compare PARAM=VALUE`` (by default ``rg_walk_margin=0``,
the walk home after a push at ``rg_margin`` as before it had a margin of its own). Noise seed = plant seed.

    python benchmarks/bench_push_plants.py [--controller lqr-rg] [--plants 100] [--jobs 2] [--cluster tcp://host:8786]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def run(job) -> tuple:
    from ballplate.evaluation.scenarios import push_cases
    from ballplate.calibration.rig_file import load_rig
    from ballplate.sim.plant import random_plant

    controller, params, seed = job
    figures, _, _ = push_cases(load_rig("default"), controller, params, seed=seed, plant=random_plant(seed))
    worst = figures["push_recover_s"]
    return seed, math.inf if worst is None else worst, figures["push_lost"]


def summary(rows) -> str:
    w = np.array([r[1] for r in rows])
    fmt = (lambda v: "never" if not math.isfinite(v) else f"{v:.2f} s")
    return (f"worst of the cases per plant: median {fmt(np.percentile(w, 50, method='higher'))}, "
            f"p90 {fmt(np.percentile(w, 90, method='higher'))}; under 2 s on {int(np.sum(w < 2.0))}, "
            f"not back within 6 s on {int(np.sum(~np.isfinite(w)))}, a ball lost on {sum(r[2] for r in rows)} "
            f"of {len(rows)}")


def main(argv=None) -> int:
    from ballplate.sim.plant import HELD_OUT_SEEDS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="lqr-rg")
    ap.add_argument("--plants", type=int, default=100)
    ap.add_argument("--compare", default="rg_walk_margin=0", help="PARAM=VALUE for the second run")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cluster", default=None, metavar="ADDRESS",
                    help="run on a Dask scheduler's workers (tcp://host:8786) instead of --jobs processes")
    args = ap.parse_args(argv)
    key, _, value = args.compare.partition("=")
    try:
        other = {key: float(value)}
    except ValueError:
        print(f"error: --compare must be PARAM=NUMBER, got {args.compare!r}", file=sys.stderr)
        return 2
    seeds = list(HELD_OUT_SEEDS[:args.plants])
    from ballplate.core.errors import BallplateError
    from ballplate.evaluation.executor import map_runs

    jobs = [(args.controller, None, s) for s in seeds] + [(args.controller, other, s) for s in seeds]
    try:  # both sets in one sweep, so that the workers run them side by side
        rows = map_runs(run, jobs, cluster=args.cluster, workers=args.jobs, progress=sys.stderr.isatty(),
                        desc="push runs")
    except BallplateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    mine, theirs = rows[:len(seeds)], rows[len(seeds):]
    print(f"{args.controller}, 0.3 m/s push (the bench's four cases), held-out plants "
          f"{seeds[0]}-{seeds[-1]}, 6 s after each push")
    print(f"  defaults:       {summary(mine)}")
    print(f"  {args.compare + ':':<15} {summary(theirs)}")
    better = sum(a[1] < b[1] for a, b in zip(mine, theirs))
    worse = sum(a[1] > b[1] for a, b in zip(mine, theirs))
    print(f"  defaults sooner on {better} plants, later on {worse}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
