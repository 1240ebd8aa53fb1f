"""``ballplate bench control``: every controller side by side on the simulated targets."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("bench", help="benchmarks in the simulator (bench control)")
    bench_sub = p.add_subparsers(dest="bench_command", metavar="WHAT")
    c = bench_sub.add_parser("control", parents=[common],
                             help="all controllers: 100 mm step, 80 mm circle, still ball, push, cost",
                             description="Runs every built-in controller (pid-paper first, as the "
                                         "baseline) on the simulated rig and prints the issue's targets "
                                         "side by side; without --rig on both the default and the "
                                         "paper rig.")
    c.add_argument("--controllers", default=None, metavar="A,B,...",
                   help="controllers to compare (default: every built-in, pid-paper first)")
    c.add_argument("--out", default=None, metavar="FILE.md", help="also write the tables as Markdown")
    c.add_argument("--quick", action="store_true", help="shorter runs and one step seed (CI smoke test)")
    c.add_argument("--step-seeds", type=int, default=20, metavar="N",
                   help="noise seeds for the step (worst and median reported; default 20)")
    c.set_defaults(func=run_control)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def run_control(args) -> int:
    import sys
    from pathlib import Path

    from ballplate.app.rig import load_rig
    from ballplate.app import bench as benchmark
    from ballplate.control.registry import builtin_controllers, get_controller
    from ballplate.core.errors import BallplateError
    from ballplate.core.files import write_text_atomic

    if args.controllers:
        names = [n.strip() for n in args.controllers.split(",") if n.strip()]
        if not names:
            raise BallplateError("--controllers: empty list")
        for n in names:
            get_controller(n)  # unknown names: one-line error before any run
    else:
        found = sorted(builtin_controllers())
        names = (["pid-paper"] if "pid-paper" in found else []) + [n for n in found if n != "pid-paper"]
    if args.step_seeds < 1:
        raise BallplateError(f"--step-seeds: need at least 1, got {args.step_seeds}")
    step_seeds = 1 if args.quick else args.step_seeds
    rigs = [load_rig(args.rig)] if args.rig else [load_rig("default"), load_rig("paper")]
    out_path = Path(args.out) if args.out else None
    if out_path is not None and out_path.is_dir():
        raise BallplateError(f"--out {out_path}: is a directory")
    tables_md = []
    for rig in rigs:
        bench = benchmark.bench_rig(rig, names, quick=args.quick, progress=sys.stderr.isatty(),
                                    step_seeds=step_seeds)
        print(benchmark.table(bench, markdown=False))
        print()
        tables_md.append(benchmark.table(bench, markdown=True))
    if out_path is not None:
        text = ("# Control benchmark (`ballplate bench control`)\n\n"
                "Simulated rig, nominal parameters, sensor noise on; positions are the simulator's "
                "truth; the step over several noise seeds, worst case reported. Targets: step settle <= 1.5 s with overshoot < 5 %, circle RMS < 3 mm, "
                "still RMS < 1 mm, push back within 2 mm in < 2 s.\n\n" + "\n\n".join(tables_md) + "\n")
        write_text_atomic(out_path, text)
        print(f"written {out_path}")
    return 0
