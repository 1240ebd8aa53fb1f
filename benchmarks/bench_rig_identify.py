#!/usr/bin/env python3
"""``rig identify`` against ``sim-rig --plant`` on held-out plants: the level it writes against the plant's own.

For each plant (``random:SEED``, the held-out benchmark's seeds 10000 and up by default, which nothing
tunes on): a fresh ``ballplate sim-rig --plant random:SEED --start-mm 0,0 --place-on-run`` on a pty (the
ball put down at the centre, where the guide asks for it), a rig file made
from the default profile, ``ballplate rig identify --port PTY --rig FILE --calibration (the nominal
camera) --duration D``, then the file it wrote read back: the level offsets against the plant's
``roll_offset_deg`` / ``pitch_offset_deg`` (target: within 0.05 deg), the latency estimate with its
sigma and whether it was determined (the plant's camera latency plus the real link's transport, which
varies with the machine's load, is the truth here), and the ball kind.

    python benchmarks/bench_rig_identify.py [--plants 10] [--first-seed 10000] [--duration 30]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_live_vs_sim import nominal_calibration  # noqa: E402


def one(seed: int, duration: float, work: Path) -> dict:
    from ballplate.sim.plant import random_plant

    plant = random_plant(seed)
    port, rig = work / "tty", work / "rig.toml"
    rig.write_text('# made by bench_rig_identify\nprofile = "default"\n', encoding="utf-8")
    sim = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", "--link", str(port), "--plant",
                            f"random:{seed}", "--start-mm", "0,0", "--place-on-run", "--duration", "600"], stdout=subprocess.PIPE, text=True)
    try:
        line = sim.stdout.readline()
        while line and not line.startswith("pty "):
            line = sim.stdout.readline()
        out = subprocess.run([sys.executable, "-m", "ballplate", "rig", "identify", "--port", str(port), "--rig",
                              str(rig), "--calibration", str(nominal_calibration(work / "cal.toml")),
                              "--duration", str(duration)], capture_output=True, text=True, timeout=duration + 180,
                             env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            sim.kill()
    data = tomllib.loads(rig.read_text(encoding="utf-8"))
    plate = data.get("plate", {})
    lat = re.search(r"latency \(camera\+transport\)\s+([+-][\d.]+) \+- ([\d.]+) frames(.*)", out.stdout)
    return {"seed": seed, "exit": out.returncode,
            "roll_err": plate.get("level_offset_roll_deg", 0.0) - plant.roll_offset_deg,
            "pitch_err": plate.get("level_offset_pitch_deg", 0.0) - plant.pitch_offset_deg,
            "latency": float(lat.group(1)) if lat else float("nan"),
            "latency_sigma": float(lat.group(2)) if lat else float("nan"),
            "latency_determined": bool(lat) and "NOT DETERMINED" not in lat.group(3),
            "written_latency": data.get("camera", {}).get("latency_frames"),
            "kind_right": data.get("ball", {}).get("hollow", False) == plant.hollow,
            "plant_camera_latency": plant.latency_frames,
            "why": "" if out.returncode == 0 else (out.stdout.strip().splitlines() or [out.stderr.strip()])[-1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=10_000)
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args(argv)
    print(f"{'seed':>6} {'exit':>4} {'roll err':>9} {'pitch err':>9} {'latency':>8} {'sigma':>6} {'determined':>10} "
          f"{'written':>8} {'plant cam':>9} {'kind':>5}")
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.plants):
        with tempfile.TemporaryDirectory() as tmp:
            r = one(seed, args.duration, Path(tmp))
        rows.append(r)
        print(f"{r['seed']:>6} {r['exit']:>4} {r['roll_err']:+9.3f} {r['pitch_err']:+9.3f} {r['latency']:8.2f} "
              f"{r['latency_sigma']:6.2f} {str(r['latency_determined']):>10} {str(r['written_latency']):>8} "
              f"{r['plant_camera_latency']:9.2f} {'ok' if r['kind_right'] else 'WRONG':>5}   "
              f"(load {os.getloadavg()[0]:.1f}) {r['why']}", flush=True)
    within = sum(abs(r["roll_err"]) <= 0.05 and abs(r["pitch_err"]) <= 0.05 for r in rows if r["exit"] == 0)
    print(f"\n{sum(r['exit'] == 0 for r in rows)} of {len(rows)} runs saved; level within 0.05 deg on {within}; "
          f"latency determined on "
          f"{sum(r['latency_determined'] for r in rows)} of {len(rows)}; ball kind right on "
          f"{sum(r['kind_right'] for r in rows)} of {len(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
