#!/usr/bin/env python3
"""The figures docs/ quotes outside the benchmark tables, each measured from a run.

    python scripts/figures.py                  # the cheap figures (a few seconds)
    python scripts/figures.py --all            # also the slow ones (rendered frames, the real clip)
    python scripts/figures.py --only tilt      # figures whose name contains "tilt"

Every line is ``name: value`` followed by where the docs quote it and how it was measured;
tests/docs/test_doc_figures.py checks that the docs quote what the cheap figures print. The control
benchmark tables come from ``ballplate bench control``, the calibration tables from
``benchmarks/``; this script is for the single figures in the prose.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def reachable_tilt() -> dict:
    """The largest tilt reachable at home height, smallest and largest over the directions.

    Every 0.2 deg of direction, bisected to 0.001 deg of tilt."""
    from ballplate.core.config import load_rig
    from ballplate.core.errors import WorkspaceError
    from ballplate.geometry.kinematics import Kinematics

    rig = load_rig()
    kin = Kinematics(rig)
    h = rig.geometry.home_height

    def ok(phi: float, theta: float) -> bool:
        try:
            kin.solve(h, phi * math.cos(theta), phi * math.sin(theta))
            return True
        except WorkspaceError:
            return False

    edges = []
    for k in range(1800):
        theta = math.radians(k * 0.2)
        lo, hi = 0.0, math.radians(60.0)
        while hi - lo > math.radians(0.001):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ok(mid, theta) else (lo, mid)
        edges.append(math.degrees(lo))
    return {"reachable_tilt_min_deg": round(min(edges), 1), "reachable_tilt_max_deg": round(max(edges), 1)}


def estimator() -> dict:
    """The Kalman filter on tests/control/test_estimator.py's exact ball (seed 0).

    RMS of the latency-compensated output under a known tilt sequence with 1 mm noise, the worst
    error over half a second of dropout (0.5 mm noise), and the cost of one update."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "tests" / "control"))
    import test_estimator as T
    from ballplate.control.estimator import KalmanEstimator
    from ballplate.core.types import TiltCommand

    def rms(states, truth, lo, hi):
        return float(np.sqrt(np.mean([math.hypot(states[k].x - truth[k + 1][0][0], states[k].y - truth[k + 1][0][1])
                                      ** 2 for k in range(lo, hi)])))

    n = 600
    truth, meas = T.simulate(n, 0.001)
    one = T.RIG.camera.frame_period
    exact = T.run_filter(KalmanEstimator(T.RIG, T.DT, latency_s=one, meas_noise_mm=1.0, process_accel=0.1), meas, n)
    default = T.run_filter(KalmanEstimator(T.RIG, T.DT, latency_s=one, meas_noise_mm=1.0), meas, n)
    raw = float(np.sqrt(np.mean([math.hypot(meas[k][0] - truth[k + 1][0][0], meas[k][1] - truth[k + 1][0][1]) ** 2
                                 for k in range(60, n - 1)])))
    n2, drop = 240, set(range(100, 130))
    truth2, meas2 = T.simulate(n2, 0.0005, dropouts=drop)
    coast = T.run_filter(KalmanEstimator(T.RIG, T.DT, meas_noise_mm=0.5, process_accel=0.1), meas2, n2)
    blind_f = KalmanEstimator(T.RIG, T.DT, meas_noise_mm=0.5, process_accel=0.1)
    blind = [blind_f.update(k * T.DT, meas2[k], None) for k in range(n2)]

    def worst(ss):
        return max(math.hypot(ss[k].x - truth2[k + 1][0][0], ss[k].y - truth2[k + 1][0][1]) for k in drop)

    kf = KalmanEstimator(T.RIG, T.DT, meas_noise_mm=1.0)
    tilt = TiltCommand(0.01, -0.02)
    kf.update(0.0, (0.0, 0.0), tilt)
    reps = 20000
    t0 = time.perf_counter()
    for k in range(1, reps + 1):
        kf.update(k * T.DT, (0.001 * math.sin(k * 0.01), 0.0), tilt)
    cost_us = (time.perf_counter() - t0) / reps * 1e6
    return {"estimator_rms_exact_model_mm": round(rms(exact, truth, 60, n - 1) * 1000, 1),
            "estimator_rms_default_mm": round(rms(default, truth, 60, n - 1) * 1000, 1),
            "estimator_rms_raw_mm": round(raw * 1000, 1),
            "estimator_dropout_worst_mm": round(worst(coast) * 1000, 1),
            "estimator_dropout_blind_mm": round(worst(blind) * 1000),
            "estimator_cost_us": round(cost_us)}


def sim_camera_opencv() -> dict:
    """``balance --sim --sim-camera opencv --controller lqr-rg --duration 2.5``, seed 0.

    Wall time of the whole run (rendering and the OpenCV tracker every frame) and the settling time."""
    from ballplate.evaluation.simulate import run_sim
    from ballplate.core.config import load_rig

    t0 = time.perf_counter()
    res = run_sim(load_rig(), "lqr-rg", duration=2.5, camera="opencv")
    wall = time.perf_counter() - t0
    settle = res.metrics["settling_time_s"]
    return {"sim_camera_opencv_wall_s": round(wall, 1),
            "sim_camera_opencv_settling_s": round(settle, 2) if settle is not None else None}


def real_clip_jitter() -> dict:
    """``track --replay datasets/real-footage/clip_3200-4299.mp4 --signature green``: detection, jitter at rest."""
    import json
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "s.json"
        subprocess.run([sys.executable, "-m", "ballplate", "track", "--replay", str(ROOT / "datasets" / "real-footage" / "clip_3200-4299.mp4"),
                        "--signature", "green", "--no-progress", "--summary-json", str(out)],
                       cwd=ROOT, check=True, capture_output=True, text=True)
        s = json.loads(out.read_text())
    return {"real_clip_detected_pct": round(100.0 * s["detected"] / s["frames"], 1),
            "real_clip_jitter_px": round(s["jitter_px"], 2)}


# name: (function, slow, where the docs quote it)
FIGURES: dict[str, tuple[Callable[[], dict], bool, str]] = {
    "tilt": (reachable_tilt, False, "docs/reference/kinematics.md"),
    "estimator": (estimator, False, "docs/reference/controllers.md 'State estimation'"),
    "sim-camera-opencv": (sim_camera_opencv, True, "docs/reference/commands.md and docs/guides/simulator.md (--sim-camera)"),
    "real-clip": (real_clip_jitter, True, "docs/benchmarks/vision.md (the real clip)"),
}


def measure(names: list[str]) -> dict:
    out = {}
    for name in names:
        out.update(FIGURES[name][0]())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--all", action="store_true", help="also the slow figures")
    ap.add_argument("--only", default="", help="only figures whose name contains this")
    args = ap.parse_args(argv)
    names = [n for n, (_, slow, _) in FIGURES.items() if (args.all or not slow) and args.only in n]
    for name in names:
        fn, slow, where = FIGURES[name]
        t0 = time.perf_counter()
        values = fn()
        for key, value in values.items():
            print(f"{key}: {value}")
        print(f"  # {where}; {fn.__doc__.split(chr(10))[0].strip()} ({time.perf_counter() - t0:.1f} s)",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
