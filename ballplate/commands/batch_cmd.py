"""``ballplate batch``: replay datasets through the whole pipeline and check them against expectations."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("batch", parents=[common],
                       help="replay datasets through tracker, estimator, controller and IK (no hardware)",
                       description="Replay each DATASET through the whole pipeline in batch mode and "
                                   "compare with its stored expected.jsonl (regression check).")
    p.add_argument("datasets", nargs="*", metavar="DATASET",
                   help="dataset directories (default: every dataset under ./datasets, or the "
                        "repository's datasets/)")
    p.add_argument("--controller", default=None,
                   help="the controller the datasets are replayed through (default: the one each "
                        "dataset's expected.jsonl was made with, else pid)")
    p.add_argument("--update-expected", action="store_true",
                   help="rewrite each dataset's expected.jsonl from this run (on purpose!); a dataset "
                        "with fewer frames than its expectation needs --force")
    p.add_argument("--force", action="store_true",
                   help="with --update-expected: rewrite even an expectation longer than the dataset")
    p.add_argument("--out", metavar="FILE.jsonl", help="also write this run's rows here (one dataset only)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ballplate.app.batch import BatchOptions, batch

    report = batch(BatchOptions(rig=args.rig, datasets=args.datasets, controller=args.controller,
                                update_expected=args.update_expected, out=args.out, force=args.force))
    for line in report.lines:
        print(line)
    return report.exit_code
