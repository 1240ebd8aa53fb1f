"""``ballplate bench control`` and ``bench bounce``: the controllers and the bounce on the simulated targets."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("bench", help="benchmarks in the simulator (bench control, bench bounce)")
    bench_sub = p.add_subparsers(dest="bench_command", metavar="WHAT")
    c = bench_sub.add_parser("control", parents=[common],
                             help="all controllers: 100 mm step, 80 mm circle, still ball, push, cost",
                             description="Runs every built-in controller (pid-paper first, as the "
                                         "baseline) on the simulated rig and prints, side by side, the "
                                         "figures against the targets: a 100 mm step settling within 2 % "
                                         "in <= 1.5 s with < 5 % overshoot, an 80 mm / 4 s circle tracked "
                                         "to < 3 mm RMS, a still ball held to < 1 mm RMS, a 0.3 m/s push "
                                         "back within 2 mm in < 2 s; without --rig on both the default "
                                         "and the paper rig.")
    c.add_argument("--controllers", default=None, metavar="A,B,...",
                   help="controllers to compare (default: every built-in, pid-paper first)")
    c.add_argument("--out", default=None, metavar="FILE.md", help="also write the tables as Markdown")
    c.add_argument("--quick", action="store_true", help="shorter runs and one step seed (CI smoke test)")
    c.add_argument("--step-seeds", type=int, default=20, metavar="N",
                   help="noise seeds for the step (worst and median reported; default 20)")
    c.add_argument("--held-out-plants", type=int, default=100, metavar="N",
                   help="random plants of the held-out seeds for the robustness rows (default 100; 10 with "
                        "--quick; 0: none)")
    c.add_argument("--plant", metavar="FILE.toml|ideal|random:N",
                   help="the true plant of the nominal scenarios (default: the default plant, docs/reference/plant-model.md)")
    c.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="local processes to run the held-out plants in (default 1: this one; the same rows)")
    c.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="run the held-out plants on a Dask scheduler's workers, e.g. tcp://host:8786 "
                        "(pip install 'ballplate[cluster]'; the same rows; docs/guides/sweeps.md)")
    c.set_defaults(func=run_control)
    b = bench_sub.add_parser("bounce", parents=[common],
                             help="the bounce controller on held-out plants: steady, circle, launch, catch",
                             description="Runs the bounce controller on held-out random plants (restitution "
                                         "0.75-0.92, latency, jitter, noise, stepper limits) and prints per "
                                         "case the apex RMS error, hops within 10 % of the asked height, the "
                                         "landing point RMS, balls lost and the catch's time to rest, each "
                                         "beside its physical bound; --rig defaults to the bounce profile.")
    b.add_argument("--camera", default="pixy2", metavar="pixy2|opencv",
                   help="the simulated camera (default pixy2; opencv renders every frame, about 100 ms each)")
    b.add_argument("--plants", type=int, default=None, metavar="N",
                   help="held-out plants per case (default 20; 3 with --quick)")
    b.add_argument("--quick", action="store_true", help="shorter runs (10 s steady, one circle; a smoke test)")
    b.add_argument("--controller", default="bounce", metavar="NAME",
                   help="the bounce controller (default bounce; a plugin's whose task is a bounce)")
    b.add_argument("--truth", action="store_true",
                   help="feed the controller the simulator's true state in place of the camera's estimate")
    b.add_argument("--out", default=None, metavar="FILE.md", help="also write the table as Markdown")
    b.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="local processes to run the runs in (default 1: this one; the same rows)")
    b.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="run them on a Dask scheduler's workers, e.g. tcp://host:8786 (the same rows)")
    b.set_defaults(func=run_bounce)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def run_control(args) -> int:
    import sys

    from ballplate.app.bench import BenchOptions, bench
    from ballplate.evaluation.bench_table import table
    from ballplate.core.errors import BallplateError

    names = []
    if args.controllers is not None:
        names = [n.strip() for n in args.controllers.split(",") if n.strip()]
        if not names:
            raise BallplateError("--controllers: empty list")
    results = bench(BenchOptions(rigs=[args.rig] if args.rig else [], controllers=names, quick=args.quick,
                                 step_seeds=args.step_seeds, held_out_plants=args.held_out_plants,
                                 plant=args.plant, out=args.out, progress=sys.stderr.isatty(), jobs=args.jobs,
                                 cluster=args.cluster))
    for result in results:
        print(table(result, markdown=False))
        print()
    if args.out:
        print(f"written {args.out}")
    return 0


def run_bounce(args) -> int:
    import sys

    from ballplate.app.bench import BounceBenchOptions, bench_bounce
    from ballplate.evaluation.bounce_table import table

    result = bench_bounce(BounceBenchOptions(rig=args.rig or "bounce", camera=args.camera, plants=args.plants,
                                             quick=args.quick, out=args.out, progress=sys.stderr.isatty(),
                                             jobs=args.jobs, cluster=args.cluster, controller=args.controller,
                                             truth=args.truth))
    print(table(result, markdown=False))
    if args.out:
        print(f"written {args.out}")
    return 0
