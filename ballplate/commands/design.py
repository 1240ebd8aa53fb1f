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
    t.add_argument("--vary", default=None, metavar="A,B",
                   help="parameters to search, its own or the estimator values it was tuned with "
                        "(default: its tunable set)")
    t.add_argument("--seeds", type=int, default=3,
                   help="runs per candidate: randomised plants, or noise seeds with --nominal/--plant (default 3)")
    t.add_argument("--plants", type=int, default=0, metavar="N",
                   help="also score on N random tuning plants (seeds from 1000; the benchmark's held-out "
                        "seeds are never used) by median, p90 and worst settling")
    t.add_argument("--plant", metavar="FILE.toml|ideal|random:N", help="the true plant of the seed runs")
    t.add_argument("--start", action="append", metavar="KEY=VALUE",
                   help="start the search from this parameter value (repeatable)")
    t.add_argument("--jobs", type=int, default=1, help="processes to run candidates in (default 1)")
    t.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="run the candidates' runs on a Dask scheduler's workers, e.g. tcp://host:8786 "
                        "(pip install 'ballplate[cluster]'; the same trials; docs/guides/sweeps.md)")
    t.add_argument("--run-s", type=float, default=None, metavar="S",
                   help="each run's length (default 3 x --spec-settle-s; the benchmark's is 6)")
    t.add_argument("--budget", type=int, default=24,
                   help="trials in the study, the default included (default 24; a resumed study runs the rest)")
    t.add_argument("--sampler", choices=("cmaes", "tpe"), default="cmaes",
                   help="Optuna's sampler: CMA-ES (default) or TPE")
    t.add_argument("--seed", type=int, default=0, help="the sampler's seed: the same seed, the same search (default 0)")
    t.add_argument("--study", default=None, metavar="NAME", help="keep the study under this name in --storage")
    t.add_argument("--storage", default=None, metavar="URL",
                   help="database of studies, e.g. sqlite:///tune.db: a study of the same name and settings resumes")
    t.add_argument("--prune-after", type=int, default=None, metavar="RUNS",
                   help="stop a trial after this many runs (seed runs first) once it cannot beat the best "
                        "(default: a quarter of its runs; 0: never)")
    t.add_argument("--nominal", action="store_true", help="the seed runs on the default plant (noise seeds) instead of randomised plants")
    t.add_argument("--spec-settle-s", type=float, default=1.5, help="settling spec, s (default 1.5)")
    t.add_argument("--spec-nominal-s", type=float, default=None,
                   help="with --plants: the seed runs' worst settling spec (default: --spec-settle-s)")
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
    if args.report:
        from ballplate.core.files import check_folder_output

        check_folder_output(args.report, "--report")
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

    from ballplate.calibration.rig_file import load_rig
    from ballplate.evaluation.tuning_table import format_table
    from ballplate.evaluation.tuning import Spec, tune
    from ballplate.core.files import write_text_atomic

    for name, value in (("--spec-settle-s", args.spec_settle_s), ("--spec-overshoot-pct", args.spec_overshoot_pct),
                        ("--step-mm", args.step_mm)):
        if not (value > 0 and math.isfinite(value)):
            raise BallplateError(f"{name}: must be positive, got {value}")
    rig = load_rig(args.rig)
    vary = [v.strip() for v in args.vary.split(",") if v.strip()] if args.vary else None
    if args.spec_nominal_s is not None and not (args.spec_nominal_s > 0 and math.isfinite(args.spec_nominal_s)):
        raise BallplateError(f"--spec-nominal-s: must be positive, got {args.spec_nominal_s}")
    spec = Spec(settle_s=args.spec_settle_s, overshoot_pct=args.spec_overshoot_pct,
                max_tilt_deg=args.spec_tilt_deg, seeds_settle_s=args.spec_nominal_s)
    from ballplate.sim.plant import resolve_plant
    from ballplate.commands.balance import parse_params

    if args.run_s is not None and not (math.isfinite(args.run_s) and 1.0 <= args.run_s <= 120.0):
        raise BallplateError(f"--run-s: 1-120 s, got {args.run_s}")
    if args.jobs < 1:
        raise BallplateError(f"--jobs: need at least 1, got {args.jobs}")
    plant = resolve_plant(args.plant) if args.plant else None
    start = None
    if args.start:
        try:
            start = {k: float(v) for k, v in parse_params(args.start, "--start").items()}
        except ValueError:
            raise BallplateError(f"--start: expected KEY=NUMBER, got {args.start}") from None
    result = tune(rig, args.controller, seeds=args.seeds, budget=args.budget, spec=spec,
                  step_m=args.step_mm / 1000.0, vary=vary, progress=sys.stderr.isatty(),
                  randomize=not (args.nominal or args.plant), plant=plant, plants=args.plants,
                  workers=args.jobs, start=start, duration=args.run_s, sampler=args.sampler,
                  rng_seed=args.seed, study=args.study, storage=args.storage, prune_after=args.prune_after,
                  cluster=args.cluster)
    print(format_table(result))
    if args.out:
        out = Path(args.out)
        write_text_atomic(out, format_table(result, markdown=True) + "\n")
        print(f"written {out}")
    return 0
