"""The simulator's truth in the estimator's place: what a controller does with a perfect estimate.

Why: when a bounce (or any task) fails in the simulator, either the estimate or the controller
falls short. Fed the ball's true state at the moment each command goes out, the controller is
judged on its own; the gap to the estimated run is what the estimate costs. A benchmark tool
only: no rig has this.
"""

from __future__ import annotations

from ballplate.core.types import BallState


class TruthEstimator:
    """An estimator whose every state is the simulated rig's truth at the loop's current time.

    The loop calls it once a frame, when the frame arrives and the command is computed, so the
    state is the ball as it is when the command is sent (no capture latency, no noise, no lost
    frames); ``latency_s`` is None, so the reference is taken at that same moment.
    """

    wants_height = False
    latency_s = None

    def __init__(self, sim):
        self.sim = sim

    def reset(self) -> None:
        """Nothing to forget: the truth has no memory."""

    def update(self, t: float, meas, tilt) -> BallState:
        """The ball now (plate frame; its height and rate over the plate; rolling, flight or impact)."""
        s = self.sim.state
        return BallState(s.x, s.y, s.vx, s.vy, valid=not s.lost, z=s.z, vz=s.vz, mode=s.mode)
