#!/usr/bin/env python3
"""A live run against ``sim-rig --plant P`` beside ``balance --sim --plant P``, both judged on the ball's truth.

For each plant: ``ballplate sim-rig --plant P --seed S --place-on-run --metrics truth.json`` on a pty,
``ballplate balance --live --port PTY --calibration (the nominal camera) --duration D`` against it
(the host's own metrics, on its estimate, kept aside), then ``sim-rig`` stopped with SIGTERM (its
truth metrics written on the way out), and ``balance --sim --plant P --seed S --duration D``: the
100 mm hold from (100, 0) mm, settling (2 % band), overshoot, RMS, lost, side by side (and the live
run's settling as the host judged it on its own estimate, which a Pixy2 pixel's wander delays), with the
frames the virtual rig's camera delivered while the firmware ran (of 60 a second) and the host loop's
p99 latency from a block received to its targets written (a loaded machine shows in both). The same
plant, the same controller design; what differs is everything between the host and the plant:
the real link's bytes and timing, the firmware's planner, the Pixy2 blocks through the firmware's
SPI path, and a loop in wall time on a shared machine.

    python benchmarks/bench_live_vs_sim.py [--plants random:700,random:701,...] [--duration 6]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_rig_process import nominal_calibration, start_sim_rig, stop_sim_rig  # noqa: E402

DEFAULT_PLANTS = "default,random:700,random:701,random:702,random:703"


def live_run(plant: str, seed: int, duration: float, work: Path) -> tuple[dict, dict]:
    """(sim-rig's truth metrics, the host's own metrics) of one live run against ``sim-rig --plant``."""
    port = work / "tty"
    truth, host = work / "truth.json", work / "host.json"
    sim = start_sim_rig("--link", str(port), "--plant", plant, "--seed", str(seed), "--place-on-run", "--metrics",
                        str(truth), "--duration", "300")
    try:
        subprocess.run([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port),
                        "--calibration", str(nominal_calibration(work / "cal.toml")), "--duration", str(duration),
                        "--metrics", str(host)], capture_output=True, text=True, timeout=120)
    finally:
        stop_sim_rig(sim)
    return json.loads(truth.read_text()), json.loads(host.read_text())


def sim_run(plant: str, seed: int, duration: float) -> dict:
    from ballplate.api import BalanceOptions, balance

    return balance(BalanceOptions(plant=plant, seed=seed, duration_s=duration)).metrics


def cell(v, fmt=".2f") -> str:
    return "never" if v is None else format(v, fmt)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default=DEFAULT_PLANTS, help=f"comma-separated plant specs (default {DEFAULT_PLANTS})")
    ap.add_argument("--seed", type=int, default=0, help="the noise seed of both runs (default 0)")
    ap.add_argument("--duration", type=float, default=6.0)
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    print(f"{'plant':>12} {'settle sim':>10} {'settle live':>11} {'host est.':>9} {'live/sim':>8} {'os sim %':>8} {'os live %':>9} "
          f"{'rms sim':>7} {'rms live':>8} {'lost':>9} {'frames':>7} {'loop p99 ms':>11} {'rig s/wall s':>12}")
    ratios = []
    for plant in args.plants.split(","):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.monotonic()
            truth, host = live_run(plant, args.seed, args.duration, Path(tmp))
            wall = time.monotonic() - t0
        sim = sim_run(plant, args.seed, args.duration)
        s_sim, s_live = sim["settling_time_s"], truth["settling_time_s"]
        ratio = s_live / s_sim if s_sim and s_live else None
        if ratio is not None:
            ratios.append(ratio)
        print(f"{plant:>12} {cell(s_sim):>10} {cell(s_live):>11} {cell(host.get('settling_time_s')):>9} {cell(ratio, '.3f'):>8} "
              f"{cell(sim['overshoot_pct'], '.1f'):>8} {cell(truth['overshoot_pct'], '.1f'):>9} "
              f"{cell(sim['rms_error_mm'], '.1f'):>7} {cell(truth['rms_error_mm'], '.1f'):>8} "
              f"{str(sim['ball_lost'])[0]}/{str(truth['ball_lost'])[0]:>7} "
              f"{truth['frames']:>4}/{round(args.duration * 60):<3} {cell((host.get('loop_latency') or {}).get('p99_ms'), '.1f'):>10} "
              f"{cell(truth.get('rig_clock_per_wall_s'), '.3f'):>12}"
              f"   ({wall:.0f} s wall, load {os.getloadavg()[0]:.1f})", flush=True)
    if ratios:
        within = sum(abs(r - 1.0) <= 0.10 for r in ratios)
        print(f"\nlive/sim settling ratio: min {min(ratios):.3f}, max {max(ratios):.3f}; within 10 % on "
              f"{within} of {len(ratios)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
