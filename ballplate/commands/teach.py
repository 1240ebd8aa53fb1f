"""``ballplate teach``: learn a colour signature from a frame, as Pixy2's teach button does."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("teach", parents=[common],
                       help="learn a ball colour signature (HSV range) from a region of a frame",
                       description="Learn a colour signature from the ball inside --roi, check that it finds "
                                   "the ball there, and write it (use it as --signature FILE).")
    p.add_argument("frame", metavar="FRAME", help="an image (PNG/JPEG) or a video showing the ball")
    p.add_argument("--roi", required=True, metavar="X,Y,W,H",
                   help="the region around the ball, in pixels (top-left corner, width, height)")
    p.add_argument("--frame", dest="frame_index", type=int, default=None, metavar="N",
                   help="with a video: learn from its frame N (counting from 0; default 0)")
    p.add_argument("--out", default="signature.json", metavar="FILE",
                   help="signature file to write (default: signature.json); use it as --signature FILE")
    p.add_argument("--name", default=None, help="a name stored in the file (default: the file stem)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --out even when the new signature finds no ball in the ROI")
    p.set_defaults(func=run)


def parse_roi(text: str) -> tuple[int, int, int, int]:
    from ballplate.core.errors import ConfigError

    parts = text.split(",")
    try:
        values = tuple(int(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise ConfigError(f"--roi {text}: expected four integers X,Y,W,H")
    return values  # type: ignore[return-value]


def run(args) -> int:
    import sys

    from ballplate.app.teach import TeachOptions, teach

    report = teach(TeachOptions(frame=args.frame, roi=parse_roi(args.roi), out=args.out, name=args.name,
                                frame_index=args.frame_index, force=args.force))
    for line in report.lines:
        print(line, file=sys.stderr if line.startswith("warning:") else sys.stdout)
    return 0
