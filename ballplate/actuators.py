"""Actuators: where step targets go. Each returns what it actually commanded.

The firmware link's actuator lives in ``ballplate.link``; this module holds the
simulated one and the travel-limit check every actuator applies before sending.
"""

from __future__ import annotations

import math

import numpy as np

from .config import RigConfig
from .kinematics import Kinematics


def travel_limits_steps(rig: RigConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) step positions of the motor travel limits (steps fall as the angle rises)."""
    kin = Kinematics(rig)
    a = kin.angles_to_steps(np.full(3, math.radians(rig.stepper.min_angle_deg)))
    b = kin.angles_to_steps(np.full(3, math.radians(rig.stepper.max_angle_deg)))
    return np.minimum(a, b), np.maximum(a, b)


class SimActuator:
    """Sends step targets to the simulated steppers, clamped to the travel limits."""

    def __init__(self, rig: RigConfig, sim):
        self.sim = sim
        self.low, self.high = travel_limits_steps(rig)

    def send(self, steps: np.ndarray) -> np.ndarray:
        steps = np.clip(np.asarray(steps, dtype=np.int64), self.low, self.high)
        self.sim.set_step_targets([int(s) for s in steps])
        return steps
