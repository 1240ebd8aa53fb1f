"""``teach``: learn a colour signature from the ball in a region of a frame (Pixy2's teach button).

The learned signature is checked on the same frame before it is written: the
ball it finds must lie inside the region it was taught from (else the range is
too broad, or the region missed the ball), and an existing file is only
replaced by a signature that finds the ball, unless ``force``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ballplate.core.errors import BallplateError, ConfigError, DatasetError
from ballplate.core.files import check_outputs_apart, check_writable
from ballplate.sources.video import is_video, read_still


@dataclass
class TeachOptions:
    """Settings of ``teach``.

    Attributes
    ----------
    frame : str
        An image or a video (``frame_index`` picks its frame, default 0).
    roi : (int, int, int, int)
        x, y, w, h in pixels around the ball.
    out : str
        The signature file; ``name`` is stored in it (default: the file's stem).
    force : bool
        Write over an existing file even when the signature does not find the ball.
    """

    frame: str
    roi: tuple[int, int, int, int]
    out: str = "signature.json"
    name: str | None = None
    frame_index: int | None = None
    force: bool = False

    def validate(self) -> None:
        path = Path(self.frame)
        if not path.exists():
            raise DatasetError(f"{path}: no such image or video")
        if path.is_dir():
            raise DatasetError(f"{path}: a folder; give one image or a video (with --frame N)")
        if self.frame_index is not None:
            if not is_video(path):
                raise BallplateError(f"--frame applies to a video; {path} is an image")
            if self.frame_index < 0:
                raise BallplateError(f"--frame {self.frame_index}: must not be negative")
        check_writable(self.out, "--out")
        check_outputs_apart({"FRAME": self.frame}, {"--out": self.out})


@dataclass
class TeachReport:
    """What ``teach`` gives back.

    Attributes
    ----------
    signature : ColorSignature
        The learned signature.
    ball : Block or None
        The ball it finds inside the ROI.
    lines : list of str
        The report, as the command prints it.
    written : bool
        Whether the file was written.
    """

    signature: object
    ball: object | None  # the Block found inside the ROI, or None
    lines: list[str] = field(default_factory=list)
    written: bool = False


def teach(options: TeachOptions) -> TeachReport:
    """Learn, check on the frame, and write the signature (see the module docstring).

    Parameters
    ----------
    options : TeachOptions

    Returns
    -------
    TeachReport
    """
    from ballplate.vision.signatures import learn_signature, save_signature
    from ballplate.vision.tracker import BallTracker

    options.validate()
    frame = read_still(options.frame, options.frame_index)
    out = Path(options.out)
    x, y, w, h = options.roi
    sig = learn_signature(frame, options.roi, options.name or out.stem)
    tracker = BallTracker(sig)
    H, W = frame.shape[:2]
    # the ball may stick out of a tight ROI: look in it with a margin of half its size
    mx, my = w // 2 + 2, h // 2 + 2
    window = (max(0, x - mx), max(0, y - my), min(W, x + w + mx), min(H, y + h + my))
    inside = [b for b in tracker.detect(frame, window) if x <= b.x < x + w and y <= b.y < y + h]
    ball = inside[0] if inside else None
    first = tracker.detect(frame)
    lines = [f"signature {sig.name}: HSV {sig.spec()}"]
    if ball is None:
        where = (f"; it finds one at ({first[0].x:.1f}, {first[0].y:.1f}) px instead" if first else "")
        problem = f"the signature learned from --roi {x},{y},{w},{h} finds no ball inside it{where}"
        if out.exists() and not options.force:
            raise ConfigError(f"{problem}: {out} not replaced (--force to write it anyway)")
        lines.append(f"warning: {problem}; try a tighter ROI around the ball")
    else:
        lines.append(f"ball in this frame at ({ball.x:.2f}, {ball.y:.2f}) px, radius "
                     f"{max(ball.width, ball.height) / 2:.1f} px (inside the ROI)")
        if first and math.hypot(first[0].x - ball.x, first[0].y - ball.y) > max(ball.width, ball.height) / 2:
            lines.append(f"warning: it also finds a larger blob at ({first[0].x:.1f}, {first[0].y:.1f}) px, "
                         "which a fresh start would take for the ball")
    taught = {"frame": str(options.frame), "roi": list(options.roi)}
    if options.frame_index is not None:
        taught["frame_index"] = options.frame_index
    save_signature(sig, out, {"taught_from": taught})
    lines.insert(1, f"written to {out}")
    return TeachReport(sig, ball, lines, True)
