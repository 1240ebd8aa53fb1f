"""A third-party controller for ballplate: PD on the estimated state, nothing else.

It is the template for writing your own: subclass ``Controller``, give it a
``name``, declare its ``params`` (validated and listed for you), implement
``update`` and return a ``TiltCommand`` in radians. The safety stage after it
clamps whatever it returns, and a controller that raises or returns NaN ends
the run with the plate levelled.
"""

from ballplate.control.base import Controller, Param, accel_to_tilt
from ballplate.core.types import BallState, Reference, TiltCommand


class DemoPD(Controller):
    name = "demo-pd"
    description = "example plugin: PD on the estimated state (tests/plugin_example)"
    params = (
        Param("kp", 9.0, "ball acceleration per metre of error", 0.0, 100.0, "1/s^2"),
        Param("kd", 5.0, "ball acceleration per m/s of velocity error", 0.0, 100.0, "1/s"),
    )

    def update(self, t: float, state: BallState, ref: Reference) -> TiltCommand:
        if not state.valid:
            return TiltCommand(0.0, 0.0)
        kp, kd = self.p["kp"], self.p["kd"]
        ax = kp * (ref.x - state.x) + kd * (ref.vx - state.vx) + ref.ax
        ay = kp * (ref.y - state.y) + kd * (ref.vy - state.vy) + ref.ay
        return accel_to_tilt(ax, ay, self.rig, self.max_tilt)
