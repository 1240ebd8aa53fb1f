"""Gear backlash and a ball in flight: a contact inside a step meets the plate as it is then.

The output shafts are committed at each step's end before the ball is advanced through the step;
a contact inside it must find them followed from the step's start, or a leg still taking up its
play (or one already past it) reads as standing still and the rebound loses the plate's speed.
"""

import pytest

from ballplate.core.config import load_rig
from ballplate.sim import Plant, SimRig


def apex_after_a_rising_plate(backlash: float, drop: float) -> tuple[float, float]:
    """(approach m/s, highest height over the plate after the impact m) of a ball dropped from ``drop``
    onto a plate rising steadily (every leg engaged, the play taken up before the impact)."""
    rig = load_rig("bounce")
    sim = SimRig(rig, start_xy=(0.0, 0.0), start_z=drop,
                 plant=Plant(backlash_steps=backlash, latency_jitter_ms=0.0, transport_delay_ms=0.0))
    sim.set_step_targets([s - 300 for s in sim.home_steps], max_speed=2000.0)  # up at 0.05 m/s of heave
    top, t = 0.0, 0.0
    while t < 0.25:
        t += 0.0005
        sim.advance_to(t)
        if sim.impacts:
            top = max(top, sim.state.z)
    return sim.impacts[0].approach, top


@pytest.mark.parametrize("drop", [0.020, 0.023, 0.026, 0.029, 0.032, 0.035])
def test_backlash_taken_up_leaves_the_rebound_as_without_it(drop):
    approach0, top0 = apex_after_a_rising_plate(0.0, drop)
    approach, top = apex_after_a_rising_plate(8.0, drop)
    # the engaged shafts trail the motors by half the play (0.1 mm of heave): the same impact, a
    # hair later, and the same rebound
    assert approach == pytest.approx(approach0, abs=2e-3)
    assert top == pytest.approx(top0, abs=0.3e-3)
