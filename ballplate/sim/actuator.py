"""The simulated rig as the loop's actuator: step targets in, clamped to the travel limits."""

from __future__ import annotations

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.geometry.kinematics import travel_limits_steps


class SimActuator:
    """Sends step targets to the simulated steppers, clamped to the travel limits.

    Parameters
    ----------
    rig : RigConfig
        Whose travel limits apply.
    sim : SimRig
        The plant that moves.
    """

    def __init__(self, rig: RigConfig, sim):
        self.sim = sim
        self.low, self.high = travel_limits_steps(rig)

    def send(self, steps: np.ndarray) -> np.ndarray:
        """Command ``steps`` (3 ints); returns what was commanded after the clamp."""
        steps = np.clip(np.asarray(steps, dtype=np.int64), self.low, self.high)
        self.sim.set_step_targets([int(s) for s in steps])
        return steps
