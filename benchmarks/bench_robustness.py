#!/usr/bin/env python3
"""The default controller when the plant differs from the config: one difference at a time.

The rows of issue 10's table, re-measured: the 100 mm step (2 % band) on the default rig config with
the plant changed one way (``Plant`` keys), over several noise seeds; plus random plants
(``--randomize`` seeds 0-9, 12 s runs) and noise seeds 20-119 on the default plant (seeds the
benchmark's step and the tuning do not use).

    python benchmarks/bench_robustness.py [--controller lqr-rg] [--seeds 5] [--jobs 2] [--cluster tcp://host:8786]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASES = {
    "default plant (5 ms transport, 1.5 ms jitter)": {},
    "ideal plant (no transport, no jitter)": {"latency_jitter_ms": 0.0, "transport_delay_ms": 0.0},
    "plate 0.5 deg off level": {"roll_offset_deg": 0.354, "pitch_offset_deg": 0.354},
    "camera latency 1.5 frames": {"latency_frames": 1.5},
    "camera latency 2 frames": {"latency_frames": 2.0},
    "latency 1.6 frames + 9 ms transport": {"latency_frames": 1.6, "transport_delay_ms": 9.0},
    "hollow ball, config solid": {"hollow": True},
    "steppers at 10000 steps/s^2 (config 30000)": {"max_accel_steps_s2": 10000.0},
    "backlash 10 steps": {"backlash_steps": 10.0},
    "centroid noise 0.6 px (config 0.4)": {"noise_px": 0.6},
    "5 % dropouts, 2 % false blobs": {"dropout_rate": 0.05, "false_blob_rate": 0.02},
}


def run(job) -> tuple:
    from ballplate.calibration.rig_file import load_rig
    from ballplate.evaluation.simulate import run_sim
    from ballplate.sim.plant import Plant

    controller, case, seed, duration, randomize = job
    rig = load_rig("default")
    plant = None if randomize else Plant(**CASES.get(case, {}))
    m = run_sim(rig, controller, duration=duration, start_xy=(0.1, 0.0), seed=seed, plant=plant,
                randomize=randomize).metrics
    settle = m["settling_time_s"] if m["settling_time_s"] is not None else math.inf
    return case, settle, m["overshoot_pct"] or 0.0, bool(m["ball_lost"])


def summary(rows) -> str:
    s = np.array([r[1] for r in rows])
    o = np.array([r[2] for r in rows])
    fmt = (lambda v: "never" if not math.isfinite(v) else f"{v:.2f}")
    return (f"median {fmt(np.percentile(s, 50, method='higher'))} s, worst {fmt(s.max())} s, "
            f"overshoot up to {o.max():.1f} %, lost {sum(r[3] for r in rows)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="lqr-rg")
    ap.add_argument("--seeds", type=int, default=5, help="noise seeds per case (default 5)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--cluster", default=None, metavar="ADDRESS",
                    help="run on a Dask scheduler's workers (tcp://host:8786) instead of --jobs processes")
    args = ap.parse_args(argv)
    jobs = [(args.controller, case, seed, 8.0, False) for case in CASES for seed in range(args.seeds)]
    jobs += [(args.controller, "randomize", seed, 12.0, True) for seed in range(10)]
    jobs += [(args.controller, "noise seeds 20-119", seed, 6.0, False) for seed in range(20, 120)]
    from ballplate.core.errors import BallplateError
    from ballplate.evaluation.executor import map_runs

    try:
        labelled = map_runs(run, jobs, cluster=args.cluster, workers=args.jobs, progress=sys.stderr.isatty(),
                            desc="robustness runs")
    except BallplateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.controller}, 100 mm step, 2 % band; {args.seeds} noise seeds per case (8 s runs)")
    for case in list(CASES) + ["randomize", "noise seeds 20-119"]:
        rows = [r for r in labelled if r[0] == case]
        label = {"randomize": "--randomize, seeds 0-9 (12 s runs)",
                 "noise seeds 20-119": "default plant, noise seeds 20-119 (6 s runs)"}.get(case, case)
        extra = ""
        if case == "noise seeds 20-119":
            s = np.array([r[1] for r in rows])
            extra = f"; over 1.5 s: {int(np.sum(s > 1.5))} of {len(s)}"
        print(f"  {label:<48} {summary(rows)}{extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
