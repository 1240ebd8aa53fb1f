"""The stepper model: trapezoidal moves under the speed/accel limits, exact arrival, retargets."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.core.config import RigConfig
from ballplate.geometry.kinematics import Kinematics
from ballplate.sim import SimRig, SimulationError
from ballplate.sim.steppers import StepperAxis, plan_move

VMAX, AMAX = 6000.0, 30000.0


def sample(axis, t0, t1, n=2000):
    ts = [t0 + (t1 - t0) * i / n for i in range(n + 1)]
    return ts, [axis.state_at(t) for t in ts]


def check_limits(ts, states, vmax=VMAX, amax=AMAX):
    for (t, (p, v, a)) in zip(ts, states):
        assert abs(v) <= vmax * (1 + 1e-12)
        assert abs(a) <= amax * (1 + 1e-12)
    # the velocity really is the derivative of the position, and bounded in change
    for i in range(1, len(ts)):
        dt = ts[i] - ts[i - 1]
        dv = states[i][1] - states[i - 1][1]
        assert abs(dv) <= amax * dt * (1 + 1e-9) + 1e-9
        dp = states[i][0] - states[i - 1][0]
        assert abs(dp) <= vmax * dt * (1 + 1e-9) + 1e-9


@pytest.mark.parametrize("dist", [1, 7, 150, 900, 4000, -3, -2500])
def test_rest_to_rest_is_time_optimal_and_exact(dist):
    axis = StepperAxis(100, VMAX, AMAX)
    axis.retarget(0.5, 100 + dist)
    d = abs(dist)
    if d <= VMAX ** 2 / AMAX:  # triangle: accelerate half way, brake the rest
        expected = 2.0 * math.sqrt(d / AMAX)
    else:
        expected = d / VMAX + VMAX / AMAX
    assert axis.finish_time - 0.5 == pytest.approx(expected, rel=1e-12)
    ts, states = sample(axis, 0.5, axis.finish_time + 0.01)
    check_limits(ts, states)
    # monotonic: no overshoot from rest
    pos = [p for p, _, _ in states]
    assert min(pos) >= min(100, 100 + dist) - 1e-9 and max(pos) <= max(100, 100 + dist) + 1e-9
    assert axis.steps_at(axis.finish_time + 1e-6) == 100 + dist
    assert axis.state_at(axis.finish_time + 1.0) == (100 + dist, 0.0, 0.0)
    assert isinstance(axis.steps_at(0.6), int)


def test_retarget_reverse_mid_move_is_continuous_and_brakes():
    axis = StepperAxis(0, VMAX, AMAX)
    axis.retarget(0.0, 4000)
    t_r = 0.25  # cruising at full speed by now
    before = axis.state_at(t_r)
    assert before[1] == pytest.approx(VMAX)
    axis.retarget(t_r, 500)  # already past 500: must brake, overshoot, come back
    after = axis.state_at(t_r)
    assert after[0] == pytest.approx(before[0], abs=1e-9)
    assert after[1] == pytest.approx(before[1], abs=1e-9)
    ts, states = sample(axis, t_r, axis.finish_time + 0.01, 4000)
    check_limits(ts, states)
    peak = max(p for p, _, _ in states)
    # overshoot is exactly the braking distance, no more
    assert peak == pytest.approx(before[0] + VMAX ** 2 / (2 * AMAX), abs=1e-6)
    assert axis.steps_at(axis.finish_time) == 500


def test_retarget_short_of_stopping_distance_overshoots_only_as_physics_requires():
    axis = StepperAxis(0, VMAX, AMAX)
    axis.retarget(0.0, 3000)
    t_r = 0.1
    p, v, _ = axis.state_at(t_r)
    new = int(p) + 100  # ahead, but closer than the 600-step braking distance
    axis.retarget(t_r, new)
    ts, states = sample(axis, t_r, axis.finish_time, 4000)
    check_limits(ts, states)
    assert max(s[0] for s in states) == pytest.approx(p + v * v / (2 * AMAX), abs=1e-6)
    assert axis.steps_at(axis.finish_time + 1e-9) == new


def test_retarget_further_ahead_keeps_accelerating():
    axis = StepperAxis(0, VMAX, AMAX)
    axis.retarget(0.0, 100)
    p, v, a = axis.state_at(0.02)
    assert a == AMAX
    axis.retarget(0.02, 5000)
    assert axis.state_at(0.02)[2] == AMAX  # no needless braking
    ts, states = sample(axis, 0.02, axis.finish_time)
    check_limits(ts, states)
    assert max(s[0] for s in states) <= 5000 + 1e-9
    assert axis.steps_at(axis.finish_time) == 5000


def test_same_target_does_not_replan():
    axis = StepperAxis(0, VMAX, AMAX)
    axis.retarget(0.0, 1000)
    end, plan = axis.finish_time, axis._segs
    axis.retarget(0.05, 1000)
    # a replan from mid-move would end at the same time too: the plan itself must be kept
    assert axis.finish_time == end and axis._segs is plan


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.001, 0.08), st.integers(-3000, 3000)),
                min_size=1, max_size=8))
def test_random_retarget_sequences_respect_limits_and_arrive(moves):
    axis = StepperAxis(0, VMAX, AMAX)
    t = 0.0
    last_state = axis.state_at(0.0)
    for gap, target in moves:
        axis.retarget(t, target)
        now = axis.state_at(t)
        assert now[0] == pytest.approx(last_state[0], abs=1e-6)
        assert now[1] == pytest.approx(last_state[1], abs=1e-6)
        ts, states = sample(axis, t, t + gap, 200)
        check_limits(ts, states)
        t += gap
        last_state = axis.state_at(t)
    end = max(t, axis.finish_time) + 1e-9
    ts, states = sample(axis, t, end + 0.001, 400)
    check_limits(ts, states)
    assert axis.steps_at(end) == moves[-1][1]
    assert axis.state_at(end)[1] == 0.0


def test_plan_move_segments_end_at_target_at_rest():
    for p0, v0, tgt in [(0.0, 5000.0, 10.0), (0.0, -4000.0, 300.0), (50.0, 0.0, 50.0),
                        (0.0, 3000.0, 0.0), (10.0, 6000.0, 5000.0)]:
        p, v = p0, v0
        for dur, a in plan_move(p0, v0, tgt, VMAX, AMAX):
            assert dur > 0 and abs(a) <= AMAX
            p += v * dur + 0.5 * a * dur * dur
            v += a * dur
        assert p == pytest.approx(tgt, abs=1e-8)
        assert v == pytest.approx(0.0, abs=1e-8)


def test_sim_rig_steppers_reach_targets_and_clamp_travel():
    rig = RigConfig()
    kin = Kinematics(rig)
    sim = SimRig(rig)
    assert sim.state.steps == tuple(int(s) for s in kin.solve(rig.geometry.home_height, 0, 0).steps)
    lo, hi = sim.step_limits
    assert (lo, hi) == tuple(sorted(int(s) for s in kin.angles_to_steps(
        [math.radians(rig.stepper.min_angle_deg), math.radians(rig.stepper.max_angle_deg)])))
    target = tuple(int(s) for s in kin.solve(0.05, math.radians(3), math.radians(-2)).steps)
    assert sim.set_step_targets(target) == target
    sim.advance_to(0.5)
    st_ = sim.state
    assert st_.steps == target and all(isinstance(s, int) for s in st_.steps)
    assert st_.height == pytest.approx(0.05, abs=2e-5)
    assert math.degrees(st_.roll) == pytest.approx(3, abs=0.02)
    assert math.degrees(st_.pitch) == pytest.approx(-2, abs=0.02)
    assert sim.set_step_targets((hi + 500, lo - 500, st_.steps[2])) == (hi, lo, st_.steps[2])


def test_sim_rig_step_speed_limit_in_whole_steps():
    rig = RigConfig()
    sim = SimRig(rig)
    start = sim.state.steps
    sim.set_step_targets((start[0] + 3000, start[1] - 3000, start[2]))
    prev, t = sim.state.steps, 0.0
    fastest = 0
    for i in range(1, 300):
        t = i * 0.002
        sim.advance_to(t)
        now = sim.state.steps
        for a, b in zip(prev, now):
            assert abs(b - a) <= rig.stepper.max_speed_steps_s * 0.002 + 1
            fastest = max(fastest, abs(b - a))
        prev = now
    assert fastest >= rig.stepper.max_speed_steps_s * 0.002 - 1  # the limit was reached, not just obeyed


def test_bad_targets_are_errors():
    sim = SimRig(RigConfig())
    with pytest.raises(SimulationError):
        sim.set_step_targets((1, 2))
    with pytest.raises(SimulationError):
        sim.set_step_targets((1.5, 2, 3))
    with pytest.raises(SimulationError):
        sim.set_step_targets(("a", 2, 3))
    with pytest.raises(SimulationError):
        sim.advance_to(-1.0)


def test_lowered_speed_limit_mid_move_brakes_to_it_without_a_jump():
    axis = StepperAxis(0, VMAX, AMAX)
    axis.retarget(0.0, 5000)
    p, v, _ = axis.state_at(0.25)
    assert v == pytest.approx(VMAX)
    axis.retarget(0.25, 5000, vmax=2000.0)
    assert axis.state_at(0.25)[1] == pytest.approx(v)
    t_slow = 0.25 + (VMAX - 2000.0) / AMAX
    assert axis.state_at(t_slow + 1e-6)[1] == pytest.approx(2000.0, abs=0.1)
    ts, states = sample(axis, 0.25, axis.finish_time + 0.01, 4000)
    check_limits(ts, states)
    assert max(s[0] for s in states) <= 5000 + 1e-9
    assert axis.steps_at(axis.finish_time) == 5000


def test_per_move_limits_like_the_paper_sketch():
    rig = RigConfig()
    sim = SimRig(rig)
    home = sim.home_steps
    # the sketch: speed = 500 x distance (capped), acceleration = 0.7 x speed
    dist = 4
    speed = 500.0 * dist
    sim.set_step_targets((home[0] + dist, home[1], home[2]), max_speed=speed,
                         max_accel=(0.7 * speed, 0.0, 0.0))
    expected = 2.0 * math.sqrt(dist / (0.7 * speed))  # triangle at that acceleration
    assert sim.moves_done_at() == pytest.approx(expected, rel=1e-12)
    sim.advance_to(sim.moves_done_at())
    assert sim.state.steps == (home[0] + dist, home[1], home[2])
    # limits above the rig's are capped at them
    sim.set_step_targets((home[0] + 3000, home[1], home[2]), max_speed=1e9, max_accel=1e9)
    t0 = sim.t
    far = 3000 - dist
    vmax, amax = rig.stepper.max_speed_steps_s, rig.stepper.max_accel_steps_s2
    assert sim.moves_done_at() - t0 == pytest.approx(far / vmax + vmax / amax, rel=1e-12)
    with pytest.raises(SimulationError):
        sim.set_step_targets(home, max_speed=(1.0, 2.0))
    with pytest.raises(SimulationError):
        sim.set_step_targets(home, max_accel=float("nan"))
