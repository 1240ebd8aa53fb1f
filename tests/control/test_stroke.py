"""The drive's rest-to-rest strokes against closed forms and the simulator's stepper model."""

import math

import pytest

from ballplate.control.stroke import impact_on_stroke, move_state, move_time, stroke_for
from ballplate.core.config import G
from ballplate.sim.steppers import StepperAxis


@pytest.mark.parametrize("distance", [0.003, -0.002])
def test_a_rest_to_rest_move_is_half_accelerating_half_braking(distance):
    a = 3.0
    tau = move_time(distance, a)
    assert tau == pytest.approx(2.0 * math.sqrt(abs(distance) / a))
    offset, speed = move_state(distance, a, tau / 2.0)
    assert offset == pytest.approx(distance / 2.0)
    assert abs(speed) == pytest.approx(math.sqrt(a * abs(distance)))  # the peak, sqrt(a D)
    assert move_state(distance, a, tau) == (distance, 0.0)
    assert move_state(distance, a, -0.01) == (0.0, 0.0)
    # the speed is the offset's derivative everywhere
    for k in range(1, 20):
        s, h = k * tau / 20.0, 1e-7
        slope = (move_state(distance, a, s + h)[0] - move_state(distance, a, s - h)[0]) / (2 * h)
        assert slope == pytest.approx(move_state(distance, a, s)[1], rel=1e-5, abs=1e-9)


@pytest.mark.parametrize("since, speed", [(0.03, 0.07), (0.04, 0.11), (0.012, 0.03)])
def test_the_stroke_passes_the_asked_speed_on_its_braking_half(since, speed):
    a = 2.8
    d = stroke_for(since, speed, a)
    offset, got = move_state(d, a, since)
    assert got == pytest.approx(speed, rel=1e-12)
    assert since >= move_time(d, a) / 2.0  # braking: since >= speed / a
    assert offset == pytest.approx(d - speed * speed / (2.0 * a), rel=1e-12)


@pytest.mark.parametrize("gap, w, wait, speed", [(0.03, 0.0, 0.02, 0.07), (0.02, -0.2, 0.0, 0.05),
                                                 (0.02, 0.6, 0.05, 0.04)])
def test_the_impact_is_where_the_falling_ball_meets_the_braking_plate(gap, w, wait, speed):
    a = 2.8
    since = impact_on_stroke(gap, w, wait, speed, a)
    assert since is not None
    d = stroke_for(since, speed, a)
    t = wait + since
    ball = gap + w * t - 0.5 * G * t * t
    assert ball == pytest.approx(move_state(d, a, since)[0], abs=1e-12)
    assert w - G * t < 0.0  # the ball is falling there
    # and no earlier meeting: the ball stays above the plate from the stroke's start to the impact
    for k in range(1, 100):
        s = k * since / 100.0
        assert gap + w * (wait + s) - 0.5 * G * (wait + s) ** 2 > move_state(d, a, s)[0]


def test_no_impact_when_the_ball_is_already_below_and_falling():
    assert impact_on_stroke(-0.01, -1.0, 0.0, 0.05, 2.8) is None


def test_a_target_sent_while_braking_lets_the_stepper_stop_then_start_from_rest():
    # the premise of the planner, on the simulator's stepper model (steps, steps/s, steps/s^2): a move
    # up, then a target back down sent during its braking half, is two rest-to-rest moves end to end
    amax, up, down = 150000.0, 120, -80
    axis = StepperAxis(0, 8000.0, amax)
    axis.retarget(0.0, up)
    tau_up = move_time(up, amax)
    sent = 0.75 * tau_up
    axis.retarget(sent, up + down)
    for k in range(60):  # from the new target on (the axis keeps only the move in force)
        t = sent + k * (tau_up - sent + move_time(down, amax)) / 59.0
        if t <= tau_up:
            want = move_state(up, amax, t)
        else:
            off, v = move_state(down, amax, t - tau_up)
            want = (up + off, v)
        p, v, _ = axis.state_at(t)
        assert p == pytest.approx(want[0], abs=1e-6)
        assert v == pytest.approx(want[1], abs=1e-3)
