"""``ballplate teach``: learn a colour signature from a frame, as Pixy2's teach button does."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("teach", parents=[common],
                       help="learn a ball colour signature (HSV range) from a region of a frame")
    p.add_argument("frame", metavar="FRAME", help="an image (PNG/JPEG) showing the ball")
    p.add_argument("--roi", required=True, metavar="X,Y,W,H",
                   help="the region around the ball, in pixels (top-left corner, width, height)")
    p.add_argument("--out", default="signature.json", metavar="FILE",
                   help="signature file to write (default: signature.json); use it as --signature FILE")
    p.add_argument("--name", default=None, help="a name stored in the file (default: the file stem)")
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
    from pathlib import Path

    import cv2

    from ballplate.core.errors import DatasetError
    from ballplate.vision.signatures import learn_signature, save_signature
    from ballplate.vision.tracker import BallTracker

    roi = parse_roi(args.roi)
    path = Path(args.frame)
    if not path.is_file():
        raise DatasetError(f"{path}: no such image")
    frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if frame is None:
        raise DatasetError(f"{path}: not a readable image")
    out = Path(args.out)
    sig = learn_signature(frame, roi, args.name or out.stem)
    ball, _ = BallTracker(sig).update(frame)
    save_signature(sig, out, {"taught_from": {"frame": str(path), "roi": list(roi)}})
    print(f"signature {sig.name}: HSV {sig.spec()} -> {out}")
    if ball is None:
        print("warning: the tracker finds no ball with it in this frame; try a tighter ROI")
    else:
        print(f"ball in this frame at ({ball.x:.2f}, {ball.y:.2f}) px, radius {max(ball.width, ball.height) / 2:.1f} px")
    return 0
