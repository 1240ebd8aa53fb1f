"""The simulated rig as the loop's source: a camera model on the rig's clock, with scheduled pushes."""

from __future__ import annotations

from ballplate.core.types import Observation
from ballplate.sources.base import Source


class SimulatedSource(Source):
    """A simulated camera (``SimPixy2`` or ``SimOpenCVCamera``) with pushes applied at their time.

    Parameters
    ----------
    sim : SimRig
        The plant.
    camera : RigCamera
        The sensor model that looks at it.
    pushes : iterable of (t_s, dvx, dvy)
        Velocity kicks (m/s) given to the ball at those times.

    Each observation's truth also holds the ball where it is when the command
    goes out (``x_now``, ``y_now``), so metrics compare ball and reference at one
    time.
    """

    kind = "sim"

    def __init__(self, sim, camera, pushes=()):
        super().__init__()
        self.sim = sim
        self.camera = camera
        self.pushes = sorted(pushes)
        self.fps = camera.fps
        self.width, self.height = camera.width, camera.height

    @property
    def ball_lost(self) -> bool:
        return self.sim.state.lost

    def _next(self) -> Observation | None:
        next_t = self.sim.t + self.camera.frame_period
        while self.pushes and self.pushes[0][0] <= next_t:
            when, dvx, dvy = self.pushes.pop(0)
            self.sim.advance_to(max(when, self.sim.t))
            self.sim.push(dvx, dvy)
        obs = self.camera.read()
        if obs is not None and obs.truth is not None:
            now = self.sim.state
            obs.truth = {**obs.truth, "x_now": now.x, "y_now": now.y}
        return obs
