"""``ballplate calibration show FILE``: a summary of a calibration file."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("calibration", parents=[common], help="inspect a calibration file")
    action = p.add_subparsers(dest="action", metavar="ACTION")
    show = action.add_parser("show", parents=[common], help="print a summary of a calibration file")
    show.add_argument("file", nargs="?", default=None, help="calibration file (default: the default location)")
    show.set_defaults(func=run_show)
    p.set_defaults(func=run_show, file=None)


def run_show(args) -> int:
    from pathlib import Path

    from ..calibration.calibfile import default_path, read_calibration
    from ..calibration.summary import summarize

    path = Path(args.file) if args.file else default_path()
    print(summarize(read_calibration(path), path))
    return 0
