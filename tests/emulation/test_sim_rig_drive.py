"""Why sim-rig's motors take the firmware's counts as they are (test_sim_rig.py checks that they do): the
simulator's own stepper model, fed a moving count every millisecond, plans a stop at each and trails it."""

import math

from ballplate.core.config import load_rig
from ballplate.sim.plant import random_plant
from ballplate.sim.rig import SimRig

SPEED = 660.0  # steps/s: the wobble run's drive speed
PLANT = 10_000  # a plant whose own drive accelerates at 0.888x the rig file's


def _trail(sim, seconds=0.5) -> float:
    """Motor A fed a ramp at SPEED, its target renewed every millisecond (as the firmware's count reaches
    the plant): how many steps the motor trails the count by at the end."""
    start = sim.state.steps[0]
    target = start
    for k in range(1, int(seconds * 1000) + 1):
        t = k * 0.001
        sim.advance_to(t)
        target = start + round(SPEED * t)
        sim.set_step_targets((target, *sim.state.steps[1:]))
    sim.advance_to(seconds + 0.001)
    return target - sim.state.steps[0]


def test_the_plant_at_its_own_limits_trails_a_moving_count_by_v2_over_2a():
    """The reason for following: a move planned to stop at each new count trails it by v^2 / (2 a)."""
    rig, plant = load_rig(), random_plant(PLANT)
    sim = SimRig(rig, seed=0, start_xy=(0.0, 0.0), plant=plant)
    accel = rig.stepper.max_accel_steps_s2 * plant.accel_scale
    assert math.isclose(_trail(sim), SPEED ** 2 / (2 * accel), abs_tol=2.0)  # 8.2 steps, 12 ms

