"""``ballplate identify DATASET --out FILE.toml``: the rig's level error, latency and ball from a recorded run."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("identify", parents=[common],
                       help="estimate the plate's level error, the loop latency and the ball from a recorded run",
                       description="Fit what the rig really is to a recorded closed-loop run (balance --record, "
                                   "simulated or live) and write it as a rig file --rig takes. A still ball "
                                   "says little: record a circle (balance --trajectory wobble:60:5:4:0.7 --duration 30 "
                                   "--record DIR). Each estimate is printed with its uncertainty; what the run "
                                   "cannot determine is said so and left as it was.")
    p.add_argument("dataset", metavar="DATASET", help="a recorded run (a dataset directory)")
    p.add_argument("--out", metavar="FILE.toml", help="write the identified rig file here")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar (the default when stderr is not a terminal)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ballplate.app.identify import IdentifyOptions, identify

    import sys

    ident = identify(IdentifyOptions(dataset=args.dataset, out=args.out, rig=args.rig, force=args.force,
                                     progress=sys.stderr.isatty() and not args.no_progress))
    for line in ident.lines():
        print(line)
    if args.out:
        print(f"  rig file: {args.out} (use it with --rig {args.out})")
    return 0
