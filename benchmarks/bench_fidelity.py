"""The paper's own controller on the simulated paper rig, against what the paper reports.

    python benchmarks/bench_fidelity.py            # the table of docs/benchmarks/fidelity.md

``pid-paper`` with ``--mapping paper-linear`` on ``--rig paper`` for 20 s, noise seeds 0-4, the
ball at rest 100 mm off centre; once with the profile's 20 ms loop and once with the paper's
design sample time (``[loop] period_s = 0.2``). Per run, on the simulator's truth:

* rise: the first time the ball crosses the centre (its distance along the initial error turns negative);
* overshoot: ``overshoot_pct`` of :mod:`ballplate.pipeline.metrics`;
* inside 5 mm: the time from which the ball stays within 5 mm of the centre to the end;
* inside the 2 % band: ``settling_time_s`` (2 mm, 2 % of the 100 mm start);
* ball lost: ``ball_lost``.

It prints the page's table rows; tests/docs/test_doc_figures.py checks the page quotes them.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SEEDS = (0, 1, 2, 3, 4)
DURATION_S = 20.0
SLOW_LOOP_RIG = 'profile = "paper"\n\n[loop]\nperiod_s = 0.2\n'


def _stays_within(t: np.ndarray, dist: np.ndarray, band_m: float) -> float | None:
    """The time from which ``dist`` stays within ``band_m`` to the end (None: it does not end inside)."""
    outside = np.flatnonzero(dist > band_m)
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return None
    return float(t[outside[-1] + 1])


def one_run(rig: str, seed: int) -> dict:
    """Rise, overshoot, the 5 mm and 2 % band times and loss of one 20 s run."""
    from ballplate.api import BalanceOptions, balance
    from ballplate.pipeline.metrics import _ball_xy

    report = balance(BalanceOptions(rig=rig, controller="pid-paper", mapping="paper-linear",
                                    duration_s=DURATION_S, seed=seed, progress=False))
    records = report.result.records
    t = np.array([r.t_cmd for r in records])
    xy = np.array([_ball_xy(r) for r in records])
    start = xy[0] / np.linalg.norm(xy[0])
    along = xy @ start
    crossed = np.flatnonzero(along < 0.0)
    m = report.metrics
    return {"rise_s": float(t[crossed[0]]) if crossed.size else None,
            "overshoot_pct": m["overshoot_pct"],
            "within_5mm_s": _stays_within(t, np.linalg.norm(xy, axis=1), 0.005),
            "settling_s": m["settling_time_s"],
            "lost": bool(m["ball_lost"])}


def _span(values, fmt: str) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:{fmt}}" if f"{lo:{fmt}}" == f"{hi:{fmt}}" else f"{lo:{fmt}}-{hi:{fmt}}"


def _settling_cell(runs: list[dict]) -> str:
    n = len(runs)
    five = [r["within_5mm_s"] for r in runs if r["within_5mm_s"] is not None]
    two = [r["settling_s"] for r in runs if r["settling_s"] is not None]
    parts = [f"inside 5 mm from {_span(five, '.1f')} s in {len(five)} of {n} runs" if five
             else f"never inside 5 mm to the end (0 of {n} runs)"]
    parts.append(f"inside the 2% band (2 mm) to the end from {_span(two, '.1f')} s in {len(two)} of {n} runs" if two
                 else f"never inside the 2% band (2 mm) to the end (0 of {n} runs)")
    return "; ".join(parts)


def columns(runs_fast: list[dict], runs_slow: list[dict]) -> list[str]:
    """The table rows: the paper, the 20 ms loop, the 0.2 s loop."""
    def rise(runs):
        got = [r["rise_s"] for r in runs if r["rise_s"] is not None]
        return f"{_span(got, '.1f')} s" + ("" if len(got) == len(runs) else f" ({len(got)} of {len(runs)} cross)")

    def over(runs):
        return f"{_span([r['overshoot_pct'] for r in runs], '.1f')}%"

    def lost(runs):
        k = sum(r["lost"] for r in runs)
        return f"{'yes' if k else 'no'} ({k} of {len(runs)})"

    return [
        "| | the paper | our simulated rig, `--rig paper` (20 ms loop) | same, loop at 0.2 s (`[loop] period_s = 0.2`) |",
        "|---|---|---|---|",
        f"| rise (first crossing of the centre) | 1.4 s (model) | {rise(runs_fast)} | {rise(runs_slow)} |",
        f"| overshoot | 22.57% (model); \"some\" on the rig | {over(runs_fast)} | {over(runs_slow)} |",
        f"| settling | 8.6 s (model); \"about 8 s\" on the rig | {_settling_cell(runs_fast)} | {_settling_cell(runs_slow)} |",
        f"| ball lost | no | {lost(runs_fast)} | {lost(runs_slow)} |",
    ]


def table() -> list[str]:
    """Run both loops over the seeds; the page's table."""
    with tempfile.TemporaryDirectory() as tmp:
        slow_rig = Path(tmp) / "paper-0.2s.toml"
        slow_rig.write_text(SLOW_LOOP_RIG)
        fast = [one_run("paper", s) for s in SEEDS]
        slow = [one_run(str(slow_rig), s) for s in SEEDS]
    return columns(fast, slow)


def main(argv=None) -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    print("\n".join(table()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
