"""``ballplate design``: the paper's PID design recomputed, or ``--tune`` in the simulator."""

from __future__ import annotations

import math

from ballplate.core.errors import BallplateError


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
                       help="recompute the paper's PID design with python-control, or --tune in the sim",
                       description="Plant eqs 30-33, ZOH eq 35, PID eq 36, closed loop, step metrics, "
                                   "root locus; a table of every number the paper prints against what "
                                   "its own equations give. With --tune: search a controller's "
                                   "parameters in the simulator against a step spec, robust over "
                                   "randomised rigs.")
    p.add_argument("--sample-time", type=float, default=0.2, metavar="S",
                   help="sample time of the requested loop, s (default 0.2, the paper's)")
    p.add_argument("--gains", default=None, metavar="KP,KI,KD",
                   help="PID gains of the requested loop (default: the sketch's 0.072,0.0025,0.07)")
    p.add_argument("--gain-units", choices=("sketch", "design"), default="sketch",
                   help="sketch: moveTo units per mm, as programmed; design: rad per m, as in eq 36")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="write report.md, step_response.png and root_locus.png here")
    t = p.add_argument_group("--tune")
    t.add_argument("--tune", action="store_true", help="search controller parameters in the simulator")
    t.add_argument("--controller", default="lqr-rg", help="controller to tune (default lqr-rg)")
    t.add_argument("--vary", default=None, metavar="A,B", help="parameters to search (default: its tunable set)")
    t.add_argument("--seeds", type=int, default=3, help="randomised rigs per candidate (default 3)")
    t.add_argument("--budget", type=int, default=24, help="candidates to evaluate (default 24)")
    t.add_argument("--nominal", action="store_true", help="nominal rigs (noise seeds) instead of randomised")
    t.add_argument("--spec-settle-s", type=float, default=1.5, help="settling spec, s (default 1.5)")
    t.add_argument("--spec-overshoot-pct", type=float, default=5.0, help="overshoot spec, %% (default 5)")
    t.add_argument("--spec-tilt-deg", type=float, default=None,
                   help="tilt spec, deg: tune with the rig's loop tilt limit lowered to this "
                        "(default: the rig's loop.max_tilt_deg)")
    t.add_argument("--step-mm", type=float, default=100.0, help="step from rest, mm (default 100)")
    t.add_argument("--out", default=None, metavar="FILE.md", help="also write the table as Markdown")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.tune:
        return _run_tune(args)
    import sys
    from pathlib import Path

    from ballplate.control import design
    from ballplate.core.files import write_text_atomic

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
        write_text_atomic(out / "report.md", design.report_markdown(rep, figures))
        print(f"\nreport written to {out / 'report.md'} (+ {', '.join(figures.values())})")
    return 0


def _run_tune(args) -> int:
    import sys
    from pathlib import Path

    from ballplate.app import tune
    from ballplate.app.rig import load_rig
    from ballplate.core.files import write_text_atomic

    for name, value in (("--spec-settle-s", args.spec_settle_s), ("--spec-overshoot-pct", args.spec_overshoot_pct),
                        ("--step-mm", args.step_mm)):
        if not (value > 0 and math.isfinite(value)):
            raise BallplateError(f"{name}: must be positive, got {value}")
    rig = load_rig(args.rig)
    vary = [v.strip() for v in args.vary.split(",") if v.strip()] if args.vary else None
    spec = tune.Spec(settle_s=args.spec_settle_s, overshoot_pct=args.spec_overshoot_pct,
                     max_tilt_deg=args.spec_tilt_deg)
    result = tune.tune(rig, args.controller, seeds=args.seeds, budget=args.budget, spec=spec,
                       step_m=args.step_mm / 1000.0, vary=vary, progress=sys.stderr.isatty(),
                       randomize=not args.nominal)
    print(tune.format_table(result))
    if args.out:
        out = Path(args.out)
        write_text_atomic(out, tune.format_table(result, markdown=True) + "\n")
        print(f"written {out}")
    return 0
