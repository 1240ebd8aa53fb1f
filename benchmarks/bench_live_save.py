"""Live with ``--save`` against ``sim-rig``: watchdog stops and the loop's p99, with and without the recording.

Each round starts a fresh virtual rig (``ballplate sim-rig`` on a pseudo-terminal:
the firmware's own core, its 250 ms watchdog included) and runs ``balance --live``
on it twice in turn, once with ``--save`` and once without, so that a shared
machine's load falls on both alike. Per run it reads the metrics file: whether
the firmware's watchdog ended the run (HOLD), the loop's p99 step (block received
-> targets written) and the link's round-trip p99. It prints the counts of stops
and the ratio of the median p99s (with / without; target 0 stops in 20 runs and
within 1.2x).

    python benchmarks/bench_live_save.py [--runs 20] [--duration 6]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_rig_process import nominal_calibration, start_sim_rig, stop_sim_rig  # noqa: E402


def one_run(folder: Path, calibration: Path, duration: float, save: bool, tag: str) -> dict:
    """One ``balance --live`` run on a fresh virtual rig: what ended it and its timing figures."""
    port = folder / f"tty-{tag}"
    rig = start_sim_rig("--link", str(port), "--duration", str(duration + 30))
    metrics = folder / f"{tag}.json"
    cmd = [sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port), "--calibration",
           str(calibration), "--duration", str(duration), "--metrics", str(metrics), "--no-progress"]
    if save:
        cmd += ["--save", str(folder / f"{tag}.rrd")]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 60)
    finally:
        stop_sim_rig(rig, timeout=10)
    m = json.loads(metrics.read_text()) if metrics.exists() else {}
    message = (m.get("message") or "") + out.stderr
    return {"code": out.returncode, "watchdog": "HOLD" in message, "message": m.get("message"),
            "loop_p99_ms": (m.get("loop_latency") or {}).get("p99_ms"),
            "rtt_p99_ms": (m.get("link") or {}).get("rtt_p99_ms"), "frames": m.get("frames")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20, help="runs of each kind (default 20)")
    ap.add_argument("--duration", type=float, default=6.0, help="seconds a run (default 6)")
    args = ap.parse_args(argv)
    kinds = {"save": [], "plain": []}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        calibration = nominal_calibration(folder / "calibration.toml")
        for k in range(args.runs):
            for kind in kinds:
                r = one_run(folder, calibration, args.duration, kind == "save", f"{kind}{k}")
                kinds[kind].append(r)
                print(f"run {k} {kind:5s}: exit {r['code']}, watchdog {'STOP' if r['watchdog'] else 'no'}, "
                      f"loop p99 {r['loop_p99_ms']} ms, link rtt p99 {r['rtt_p99_ms']} ms, frames {r['frames']}"
                      + (f" ({r['message']})" if r["message"] else ""), flush=True)
    p99 = {}
    for kind, runs in kinds.items():
        stops = sum(r["watchdog"] for r in runs)
        failed = sum(r["code"] != 0 for r in runs)
        values = [r["loop_p99_ms"] for r in runs if r["loop_p99_ms"] is not None]
        p99[kind] = statistics.median(values) if values else float("nan")
        print(f"{kind:5s}: {stops} watchdog stops, {failed} non-zero exits in {len(runs)} runs; "
              f"median loop p99 {p99[kind]:.2f} ms")
    print(f"loop p99 with --save / without: {p99['save'] / p99['plain']:.2f}x (target <= 1.2x, 0 stops)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
