"""`balance --live` against `sim-rig` with each mapping: the "Live runs against sim-rig" table of docs/benchmarks/link.md.

    python benchmarks/bench_live_mappings.py [--seeds 1,2,3] [--duration 10]

For each mapping and seed: ``ballplate sim-rig --seed N`` in its own process (the firmware's own core,
the simulated plant and Pixy2 behind a pseudo-terminal) and ``balance --live`` through the Python
API for ``--duration`` seconds. The figures are the run's metrics (on the estimate: a live run has no
truth) and whether the ball was still on the plate when the rig disabled its motors (the rig's own
log). A run that ends early (exit code 1: the health stage stopped it) is named in the ball column
and left out of the figures. Prints the page's Markdown table.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_faults import Child, nominal_calibration  # noqa: E402

from ballplate.app.balance import BalanceOptions, balance  # noqa: E402

MAPPINGS = [  # (the table's first cell, the balance options beyond the port and duration)
    ("`--calibration sim-rig.toml` (the exact nominal calibration)", {"calibration": "CAL"}),
    ("`--uncalibrated` (the nominal camera)", {"uncalibrated": True}),
    ("`--uncalibrated --mapping paper-linear --controller pid-paper`",
     {"uncalibrated": True, "mapping": "paper-linear", "controller": "pid-paper"}),
]


def one_run(tmp: Path, cal: Path, seed: int, options: dict, duration: float) -> dict:
    link = str(tmp / f"rig{seed}")
    rig = Child(["-m", "ballplate", "sim-rig", "--link", link, "--seed", str(seed), "--duration", "120"])
    try:
        given = {k: (str(cal) if v == "CAL" else v) for k, v in options.items()}
        report = balance(BalanceOptions(mode="live", port=link, duration_s=duration, progress=False, **given))
        m = report.metrics
        try:
            rig.wait_for(r"IDLE disabled", 10)
            ball_line = rig.lines[rig.wait_for(r" ball ", 5)]
        except RuntimeError:
            ball_line = ""
    finally:
        rig.stop()
    stop = report.result.stop
    return {"seed": seed, "overshoot": m["overshoot_pct"], "rms": m["rms_error_mm"], "code": report.exit_code,
            "why": stop.message if stop is not None else "",
            "kept": bool(re.search(r"ball \((-?[\d.]+), (-?[\d.]+)\) mm", ball_line))}


def _span(values, fmt: str) -> str:
    lo, hi = f"{min(values):{fmt}}", f"{max(values):{fmt}}"
    return lo if lo == hi else f"{lo}-{hi}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = ["| mapping | overshoot | RMS error over the run | ball |", "|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cal = nominal_calibration(tmp / "sim-rig.toml")
        for label, options in MAPPINGS:
            every = [one_run(tmp, cal, s, options, args.duration) for s in seeds]
            runs = [r for r in every if r["code"] == 0] or every  # the figures of the runs that ran their course
            note = " (in its mis-scaled mm)" if options.get("mapping") == "paper-linear" else ""
            kept = sum(r["kept"] for r in every)
            early = "".join(f"; seed {r['seed']} ended early ({r['why'].split(';')[0]})" for r in every if r["code"])
            rows.append(f"| {label} | {_span([r['overshoot'] for r in runs], '.1f')} %{note} | "
                        f"{_span([r['rms'] for r in runs], '.1f')} mm | "
                        f"{'kept' if kept == len(every) else 'lost'}, {kept} of {len(every)}{early} |")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
