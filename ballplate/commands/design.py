"""``ballplate design``: the paper's PID design recomputed."""

from __future__ import annotations

import math

from ..errors import BallplateError


def _gains(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise BallplateError(f"--gains: expected KP,KI,KD, got {text!r}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise BallplateError(f"--gains: expected three numbers KP,KI,KD, got {text!r}") from None
    if not all(math.isfinite(v) and v >= 0 for v in values):
        raise BallplateError(f"--gains: gains must be finite and >= 0, got {text!r}")
    return values  # type: ignore[return-value]


def register(sub, common) -> None:
    p = sub.add_parser("design", parents=[common],
                       help="recompute the paper's PID design with python-control",
                       description="Plant eqs 30-33, ZOH eq 35, PID eq 36, closed loop, step metrics, "
                                   "root locus; a table of every number the paper prints against what "
                                   "its own equations give.")
    p.add_argument("--sample-time", type=float, default=0.2, metavar="S",
                   help="sample time of the requested loop, s (default 0.2, the paper's)")
    p.add_argument("--gains", default=None, metavar="KP,KI,KD",
                   help="PID gains of the requested loop (default: the sketch's 0.072,0.0025,0.07)")
    p.add_argument("--gain-units", choices=("sketch", "design"), default="sketch",
                   help="sketch: moveTo units per mm, as programmed; design: rad per m, as in eq 36")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="write report.md, step_response.png and root_locus.png here")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path
    import os
    import sys
    import tempfile

    from ..control import design

    if not (args.sample_time > 0 and math.isfinite(args.sample_time)):
        raise BallplateError(f"--sample-time: must be positive, got {args.sample_time}")
    gains = _gains(args.gains) if args.gains else design.SKETCH_GAINS
    kwargs = {"gains_design": gains} if args.gain_units == "design" else {"gains_sketch": gains}
    if args.report and Path(args.report).exists() and not Path(args.report).is_dir():
        raise BallplateError(f"--report {args.report}: exists and is not a directory")
    rep = design.build_report(args.sample_time, progress=sys.stderr.isatty(), **kwargs)
    print(design.report_text(rep))
    if args.report:
        out = Path(args.report)
        out.mkdir(parents=True, exist_ok=True)
        figures = design.save_figures(rep, out)
        fd, tmp = tempfile.mkstemp(suffix=".md", dir=out)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(design.report_markdown(rep, {k: v for k, v in figures.items()}))
        os.replace(tmp, out / "report.md")
        print(f"\nreport written to {out / 'report.md'} (+ {', '.join(figures.values())})")
    return 0
