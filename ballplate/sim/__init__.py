"""The simulated rig: ball-on-plate physics, stepper actuators and a Pixy2 sensor model."""

from ballplate.sim.params import RANDOM_RANGES, SimParams
from ballplate.sim.plant import Plant, load_plant, random_plant, resolve_plant
from ballplate.sim.pixy2 import SimPixy2
from ballplate.sim.rig import SimRig, SimState, SimulationError

__all__ = ["SimRig", "SimPixy2", "SimState", "SimParams", "SimulationError", "RANDOM_RANGES", "Plant",
           "load_plant", "random_plant", "resolve_plant"]
