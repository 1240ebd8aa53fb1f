"""The simulated rig as the loop's actuator: step targets in, clamped to the travel limits."""

from __future__ import annotations

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.core.roles import Actuator
from ballplate.geometry.kinematics import travel_limits_steps


class SimActuator(Actuator):
    """Sends step targets to the simulated steppers, clamped to the travel limits.

    Parameters
    ----------
    rig : RigConfig
        Whose travel limits apply.
    sim : SimRig
        The plant that moves; its plant's transport delay holds each command back.
    """

    def __init__(self, rig: RigConfig, sim):
        self.sim = sim
        self.low, self.high = travel_limits_steps(rig)
        self.delay = sim.params.transport_delay_s  # host command to the motors (the plant's)

    def send(self, steps: np.ndarray) -> np.ndarray:
        """Command ``steps`` (3 ints); the motors get them ``delay`` later. Returns them after the clamp."""
        steps = np.clip(np.asarray(steps, dtype=np.int64), self.low, self.high)
        targets = [int(s) for s in steps]
        if self.delay > 0.0:
            self.sim.at(self.sim.t + self.delay, lambda sim: sim.set_step_targets(targets))
        else:
            self.sim.set_step_targets(targets)
        return steps

    def positions(self, t_loop: float = 0.0, t_host: float = 0.0) -> tuple[float, tuple[int, int, int]]:
        """The simulated motors' positions now (what the firmware's STATUS reports on a rig); the
        simulation's clock is the loop's, so the two instants are not needed."""
        return self.sim.t, tuple(int(s) for s in self.sim.state.steps)
