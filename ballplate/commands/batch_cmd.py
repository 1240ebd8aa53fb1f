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
    p.add_argument("--controller", default="pid")
    p.add_argument("--update-expected", action="store_true",
                   help="rewrite each dataset's expected.jsonl from this run (on purpose!)")
    p.add_argument("--out", metavar="FILE.jsonl", help="also write this run's rows here (one dataset only)")
    p.set_defaults(func=run)


def default_datasets_root():
    """``./datasets`` when run from a checkout, else the repository's own next to the package."""
    from pathlib import Path

    here = Path("datasets")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[2] / "datasets"


def run(args) -> int:
    from pathlib import Path

    from ..batch import EXPECTED_NAME, compare, datasets_under, read_expected, replay, write_expected
    from ..config import load_rig
    from ..errors import DatasetError

    rig = load_rig(args.rig)
    paths = [Path(p) for p in args.datasets] or datasets_under(default_datasets_root())
    if not paths:
        raise DatasetError("no datasets found (give DATASET directories or run from the repository root)")
    if args.out and len(paths) != 1:
        raise DatasetError("--out takes exactly one DATASET")
    if args.out:
        from ..runs import check_writable

        check_writable(args.out, "--out")
    failed = 0
    for path in paths:
        if not (path / "meta.json").is_file():
            raise DatasetError(f"{path}: not a dataset (no meta.json)")
        header, rows = replay(path, rig, args.controller, progress=True)
        if args.out:
            write_expected(args.out, header, rows)
        target = path / EXPECTED_NAME
        if args.update_expected:
            write_expected(target, header, rows)
            print(f"{path}: {len(rows)} frames; expectation written to {target}")
            continue
        exp_header, expected = read_expected(target)
        diffs = compare(expected, rows)
        if exp_header.get("controller") != header["controller"]:
            diffs.insert(0, f"controller: expected {exp_header.get('controller')}, got {header['controller']}")
        if diffs:
            failed += 1
            print(f"{path}: {len(diffs)} difference(s) against {target}:")
            for line in diffs:
                print(f"  {line}")
        else:
            print(f"{path}: {len(rows)} frames match {target}")
    return 1 if failed else 0
