"""Where the ball is in one observation: the pipeline's "locate" stage.

Sources deliver what they saw (a frame, or the blocks a Pixy2 found) and leave
the choice of the ball to this one place: a frame goes through the OpenCV
tracker (frames -> blocks -> ball); blocks alone give the largest block of the
ball's signature, or the one nearest a prediction. A source that already knows
the ball (a replayed detection) keeps its pixel.
"""

from __future__ import annotations

import time

from ballplate.core.types import Block, Observation


def select_ball(blocks: list[Block], signature: int | None = 1,
                predicted: tuple[float, float] | None = None) -> Block | None:
    """Pick the ball among blocks: nearest the prediction if given, else the largest.

    Parameters
    ----------
    blocks : list of Block
        One frame's blocks.
    signature : int or None
        Only blocks of this colour signature count (None accepts any).
    predicted : (float, float), optional
        Where the ball is expected (pixels).

    Returns
    -------
    Block or None
        The ball, or None when no block qualifies.
    """
    cands = [b for b in blocks if signature is None or b.signature == signature]
    if not cands:
        return None
    if predicted is not None:
        pu, pv = predicted
        return min(cands, key=lambda b: (b.x - pu) ** 2 + (b.y - pv) ** 2)
    return max(cands, key=lambda b: b.area)


class BallLocator:
    """Fills ``obs.pixel`` for every observation, whatever the source.

    Parameters
    ----------
    tracker : BallTracker, optional
        Runs on observations that carry a frame; without one, frames are ignored
        and the blocks decide.
    signature : int or None
        The ball's colour signature among blocks (1, the Pixy2's first).
    watch : object, optional
        Its ``observe(obs)`` sees every located observation (a
        :class:`~ballplate.vision.ball_watch.BallWatch`).
    """

    def __init__(self, tracker=None, signature: int | None = 1, watch=None):
        self.tracker = tracker
        self.watch = watch  # optional: told of every located observation (``watch.observe(obs)``)
        self.signature = signature
        self.predicted: tuple[float, float] | None = None
        self.seconds = 0.0  # time spent locating (the tracker's cost, for the summary)

    def set_prediction(self, pixel: tuple[float, float] | None) -> None:
        """Where the ball is expected next (pixels), or None for 'the largest block'."""
        self.predicted = None if pixel is None else (float(pixel[0]), float(pixel[1]))

    def locate(self, obs: Observation) -> Observation:
        """``obs`` with ``pixel`` set to the ball's centre, or None when there is no ball."""
        tic = time.perf_counter()
        if self.tracker is not None and obs.frame is not None:
            self.tracker.process(obs)
        elif obs.pixel is None and obs.blocks:
            ball = select_ball(obs.blocks, self.signature, self.predicted)
            obs.pixel = (ball.x, ball.y) if ball is not None else None
        self.seconds += time.perf_counter() - tic
        if self.watch is not None:
            self.watch.observe(obs)
        return obs
