"""Is the tracked "ball" really the ball? A still or border-bound find is likely something else.

A colour signature that misses the real ball can still find a small object of
its colour (a sticker on the frame edge, the rig's orange surround) and report
a high detection rate. What gives it away: it never moves, or it sits on the
frame border. The watch notes every detection and keeps a thin, evenly spread
sample of frames; at the end it says what looks wrong and, by running every
named signature over the sample, which one sees the biggest round blob that
moves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ballplate.core.types import Observation

STILL_PX = 1.5  # finds this close to their median position ...
STILL_SHARE = 0.9  # ... this often: the "ball" never moved
MIN_FINDS = 10
KEEP_FRAMES = 24


@dataclass
class BallWatch:
    """Fed every located observation (``observe``); ``findings()`` and ``suggestion()`` at the end."""

    keep: int = KEEP_FRAMES
    finds: list = field(default_factory=list)  # (u, v, width, height, on_border)
    frames: list = field(default_factory=list)  # the sample (frame index, image)
    _stride: int = 1
    _seen: int = 0

    def observe(self, obs: Observation) -> None:
        frame = obs.frame
        if frame is not None:
            if self._seen % self._stride == 0:
                self.frames.append((obs.frame_index, frame))
                if len(self.frames) > self.keep:  # keep an even spread: every other one, half as often
                    self.frames = self.frames[::2]
                    self._stride *= 2
            self._seen += 1
        if obs.pixel is None or not obs.blocks:
            return
        ball = min(obs.blocks, key=lambda b: (b.x - obs.pixel[0]) ** 2 + (b.y - obs.pixel[1]) ** 2)
        border = False
        if frame is not None:
            H, W = frame.shape[:2]
            border = (ball.x - ball.width / 2 <= 1.0 or ball.y - ball.height / 2 <= 1.0
                      or ball.x + ball.width / 2 >= W - 2.0 or ball.y + ball.height / 2 >= H - 2.0)
        self.finds.append((ball.x, ball.y, ball.width, ball.height, border))

    def findings(self) -> list[str]:
        """What looks wrong with the finds (empty when nothing does)."""
        if len(self.finds) < MIN_FINDS:
            return []
        f = np.asarray([row[:4] for row in self.finds], float)
        out = []
        mu, mv = np.median(f[:, 0]), np.median(f[:, 1])
        near = int(np.count_nonzero(np.hypot(f[:, 0] - mu, f[:, 1] - mv) <= STILL_PX))
        if near >= STILL_SHARE * len(f):
            out.append(f"the 'ball' never moves: {near} of {len(f)} finds lie within {STILL_PX:g} px of "
                       f"({mu:.1f}, {mv:.1f}) px, radius {np.median(np.maximum(f[:, 2], f[:, 3])) / 2:.1f} px "
                       "(a still object of the ball's colour?)")
        border = sum(row[4] for row in self.finds)
        if border >= 0.5 * len(self.finds):
            out.append(f"the 'ball' touches the frame border in {border} of {len(self.finds)} finds")
        return out

    def suggestion(self, current: str | None = None) -> str | None:
        """Which named signature sees the biggest round blob that moves in the sample, if any."""
        from ballplate.vision.signatures import NAMED
        from ballplate.vision.tracker import BallTracker

        if len(self.frames) < 3:
            return None
        best = None
        for name, sig in NAMED.items():
            tracker = BallTracker(sig)
            centres, radii = [], []
            for _, image in self.frames:
                blocks = tracker.detect(image)
                if blocks:
                    b = blocks[0]
                    centres.append((b.x, b.y))
                    radii.append(max(b.width, b.height) / 2)
            if len(centres) < 0.5 * len(self.frames):
                continue
            c = np.asarray(centres)
            radius = float(np.median(radii))
            moves = float(max(np.ptp(c[:, 0]), np.ptp(c[:, 1])))
            if moves < max(5.0, 0.5 * radius):
                continue
            if best is None or radius > best[1]:
                best = (name, radius, moves, len(centres))
        if best is None:
            return "no named signature sees a round blob that moves in this footage; teach one " \
                   "(ballplate teach FRAME --roi X,Y,W,H)"
        name, radius, moves, n = best
        if name == current:
            return None
        return (f"signature {name} sees a round blob of radius {radius:.0f} px that moves "
                f"{moves:.0f} px across {n} of {len(self.frames)} sampled frames: try --signature {name}")

