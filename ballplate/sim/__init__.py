"""The simulated rig: ball-on-plate physics, stepper actuators and a Pixy2 sensor model."""

from .params import RANDOM_RANGES, SimParams
from .rig import SimRig, SimState, SimulationError

__all__ = ["SimRig", "SimState", "SimParams", "SimulationError", "RANDOM_RANGES"]
