"""The one stream every source produces: observations of blocks (Pixy2 style).

A Pixy2 colour-connected-components block and the OpenCV tracker's detection
share :class:`Block`, so nothing downstream cares where a ball came from.
Pixel coordinates follow the image convention: u right, v down, origin at the
top-left pixel's centre.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Block:
    """One colour-connected component, as the Pixy2 reports it (pixels)."""

    signature: int
    x: float  # centroid u
    y: float  # centroid v
    width: float
    height: float
    angle: float = 0.0  # colour-code angle, deg (0 for plain signatures)
    index: int = 0  # tracking index
    age: int = 0  # frames this block has been tracked

    @property
    def area(self) -> float:
        return self.width * self.height

    def to_dict(self) -> dict:
        return {"sig": self.signature, "x": self.x, "y": self.y, "w": self.width,
                "h": self.height, "angle": self.angle, "index": self.index, "age": self.age}

    @classmethod
    def from_dict(cls, d: dict) -> "Block":
        return cls(int(d["sig"]), float(d["x"]), float(d["y"]), float(d["w"]), float(d["h"]),
                   float(d.get("angle", 0.0)), int(d.get("index", 0)), int(d.get("age", 0)))


@dataclass
class Observation:
    """What a source saw at one frame.

    ``t`` is the capture time (s) on the source's clock; ``pixel`` is the
    selected ball centre (u, v) or None when no ball was seen (an observation
    with no ball, not an error). ``frame`` is the image when the source has
    one, ``truth`` the simulator's ground truth when there is one.
    """

    t: float
    frame_index: int
    pixel: tuple[float, float] | None
    blocks: list[Block] = field(default_factory=list)
    frame: Any = None
    truth: dict | None = None
    received_t: float | None = None  # when the host got it (latency bookkeeping)

    @property
    def detected(self) -> bool:
        return self.pixel is not None


class SourceBase:
    """The lifecycle every source shares: ``open()`` (returning the source), ``close()``
    and the context manager; a source with nothing to open or close keeps these."""

    def open(self):
        return self

    def close(self) -> None:
        pass

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


def select_ball(blocks: list[Block], signature: int | None = 1,
                predicted: tuple[float, float] | None = None) -> Block | None:
    """Pick the ball among blocks: nearest the prediction if given, else the largest.

    Only blocks of ``signature`` count (None accepts any signature).
    """
    cands = [b for b in blocks if signature is None or b.signature == signature]
    if not cands:
        return None
    if predicted is not None:
        pu, pv = predicted
        return min(cands, key=lambda b: (b.x - pu) ** 2 + (b.y - pv) ** 2)
    return max(cands, key=lambda b: b.area)


def locate_ball(obs: Observation, tracker=None) -> Observation:
    """Fill ``obs.pixel``: the tracker on its frame when there is one, else the ball among its blocks."""
    if tracker is not None and obs.frame is not None:
        return tracker.process(obs)
    if obs.pixel is None and obs.blocks:
        ball = select_ball(obs.blocks)
        obs.pixel = (ball.x, ball.y) if ball is not None else None
    return obs
