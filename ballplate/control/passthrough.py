"""The "raw" estimator: the latest measurement, no model, no velocity.

For controllers that, like the paper's sketch, do their own differencing and
want to see each detection as it came (``Controller.estimator = "raw"``).
"""

from __future__ import annotations

from ballplate.control.base import Estimator
from ballplate.core.types import BallState


class PassthroughEstimator(Estimator):
    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.last: BallState | None = None

    def update(self, t: float, meas, tilt) -> BallState:
        if meas is None:
            return BallState(self.last.x if self.last else 0.0, self.last.y if self.last else 0.0,
                             valid=False)
        self.last = BallState(float(meas[0]), float(meas[1]))
        return self.last
