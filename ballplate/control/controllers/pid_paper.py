"""``pid-paper``: the paper's PID exactly as its Arduino sketch runs it.

Its gains (kp 0.072, ki 0.0025, kd 0.07), its units (error in the sketch's
millimetres, output in ``moveTo`` units where tilt_deg = out * 7/(5 g)), its
integral clamp (+-1000 mm s), its derivative on the error over the measured
time between detections, and its ball-lost policy: a frame without a ball
commands a level plate and leaves the PID state untouched. It takes raw
measurements (``estimator = "raw"``), as the sketch has no estimator.

Signs: the sketch calls ``moveTo(hz, -out_x, -out_y)``. In our right-handed
plate frame (x toward leg A, B at +120 deg) a ball at +y needs a positive roll
to come back, so the y output enters with the opposite sign; with the sketch's
own wiring the mirror sits in its camera-to-plate axis swap instead.
"""

from __future__ import annotations

import math

from ballplate.control.base import Controller, Param
from ballplate.core.config import G
from ballplate.core.types import BallState, Reference, TiltCommand

MOVE_TO_DEG = 7.0 / (5.0 * G)  # moveTo units -> degrees (InverseKinematics.cpp COEFF)


class PaperPID(Controller):
    name = "pid-paper"
    description = "the paper's sketch: PID on mm error, gains 0.072/0.0025/0.07, integral clamp 1000"
    estimator = "raw"
    params = (
        Param("kp", 0.072, "proportional gain, moveTo units per mm", 0.0, 10.0),
        Param("ki", 0.0025, "integral gain, moveTo units per mm s", 0.0, 10.0),
        Param("kd", 0.07, "derivative gain, moveTo units per mm/s", 0.0, 10.0),
        Param("integral_limit", 1000.0, "integral clamp, mm s", 0.0, 1e6),
    )

    def reset(self) -> None:
        self.integral = [0.0, 0.0]
        self.prev_error: list[float] | None = None
        self.prev_t: float | None = None
        self.out = [0.0, 0.0]

    def update(self, t: float, state: BallState, ref: Reference) -> TiltCommand:
        if not state.valid:  # findBall() saw no single ball: moveTo(hz, 0, 0)
            return TiltCommand(0.0, 0.0)
        dt = (t - self.prev_t) if self.prev_t is not None else 0.0
        self.prev_t = t
        error = [(state.x - ref.x) * 1000.0, (state.y - ref.y) * 1000.0]
        lim = self.p["integral_limit"]
        for i in range(2):
            self.integral[i] = max(-lim, min(lim, self.integral[i] + error[i] * dt))
            # the sketch's first dt is the time since boot, so its first derivative
            # is negligible; we start with none
            deriv = 0.0 if self.prev_error is None or dt <= 0 else (error[i] - self.prev_error[i]) / dt
            self.out[i] = self.p["kp"] * error[i] + self.p["ki"] * self.integral[i] + self.p["kd"] * deriv
        self.prev_error = error
        pitch = math.radians(-self.out[0] * MOVE_TO_DEG)
        roll = math.radians(self.out[1] * MOVE_TO_DEG)
        return TiltCommand(roll, pitch)


CONTROLLERS = [PaperPID]
