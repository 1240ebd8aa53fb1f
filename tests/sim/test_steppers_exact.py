"""The trapezoid planner and the stepper's state lookup on cases the other tests miss (found by
mutation testing): sub-step and short moves, slow starts, any query order, queries before a move."""

import math

import numpy as np
import pytest

from ballplate.sim.steppers import StepperAxis, plan_move

pytestmark = pytest.mark.exact

VMAX, AMAX = 6000.0, 30000.0


def run_out(p0, v0, segs):
    p, v, t = p0, v0, 0.0
    vpeak = abs(v0)
    for dur, a in segs:
        assert dur > 0 and abs(a) <= AMAX + 1e-9
        p += v * dur + 0.5 * a * dur * dur
        v_end = v + a * dur
        vpeak = max(vpeak, abs(v_end))
        v = v_end
        t += dur
    return p, v, t, vpeak


@pytest.mark.parametrize("seed", range(3))
def test_every_plan_ends_at_rest_on_the_target_within_the_limits(seed):
    rng = np.random.default_rng(seed)
    for _ in range(300):
        p0 = float(rng.uniform(-2000, 2000))
        kind = rng.integers(4)
        d = float(rng.choice([rng.uniform(-0.9, 0.9), rng.uniform(-30, 30), rng.uniform(-3000, 3000)]))
        v0 = 0.0 if kind == 0 else float(rng.uniform(-1, 1) * (VMAX * (1.5 if kind == 3 else 1.0)))
        if kind == 1:
            v0 = float(rng.uniform(0, 2.0)) * (1 if d >= 0 else -1)  # a slow start toward the target
        p, v, t, vpeak = run_out(p0, v0, plan_move(p0, v0, p0 + d, VMAX, AMAX))
        assert p == pytest.approx(p0 + d, abs=1e-6) and v == pytest.approx(0.0, abs=1e-6)
        assert vpeak <= max(VMAX, abs(v0)) + 1e-6


@pytest.mark.parametrize("d", [0.3, 0.9, 5.0, 1000.0, 5000.0])
def test_a_move_from_rest_takes_the_time_optimal_trapezoid(d):
    for sign in (1, -1):
        _, _, t, vpeak = run_out(0.0, 0.0, plan_move(0.0, 0.0, sign * d, VMAX, AMAX))
        if d < VMAX * VMAX / AMAX:  # a triangle: accelerate half way, brake half way
            assert t == pytest.approx(2 * math.sqrt(d / AMAX), rel=1e-12)
            assert vpeak == pytest.approx(math.sqrt(d * AMAX), rel=1e-12)
        else:
            assert t == pytest.approx(d / VMAX + VMAX / AMAX, rel=1e-12)
            assert vpeak == pytest.approx(VMAX, rel=1e-12)


def test_a_slow_start_toward_the_target_is_not_turned_around():
    segs = plan_move(0.0, 0.5, 100.0, VMAX, AMAX)
    assert all(a > 0 for _, a in segs[:1])  # it speeds up from 0.5 steps/s, no braking first
    _, _, t, _ = run_out(0.0, 0.5, segs)
    peak = math.sqrt(AMAX * 100.0 + 0.5 * 0.25)
    assert t == pytest.approx((peak - 0.5) / AMAX + peak / AMAX, rel=1e-12)


def test_an_axis_at_rest_reports_its_position_and_nothing_moving():
    ax = StepperAxis(5, VMAX, AMAX)
    assert ax.target == 5 and ax.state_at(0.0) == (5.0, 0.0, 0.0) and ax.state_at(9.0) == (5.0, 0.0, 0.0)
    ax.retarget(1.0, 5)
    assert ax.finish_time == 0.0


@pytest.mark.parametrize("target", [3, 200, 2000, -7000])
def test_the_state_does_not_depend_on_the_order_of_the_queries(target):
    def axis():
        a = StepperAxis(0, VMAX, AMAX)
        a.retarget(0.5, target)
        return a

    end = axis().finish_time
    times = np.linspace(0.4, end + 0.2, 60)
    forward = [axis().state_at(t) for t in times]  # a fresh axis per query: no cache at all
    cached = axis()
    rng = np.random.default_rng(target & 0xFF)
    for k in list(rng.permutation(len(times))) + list(range(len(times)))[::-1]:
        assert cached.state_at(times[k]) == pytest.approx(forward[k], abs=1e-9)


def test_a_query_before_the_move_starts_is_the_start_state():
    ax = StepperAxis(10, VMAX, AMAX)
    ax.retarget(1.0, 500)
    ax.state_at(1.05)
    assert ax.state_at(0.9) == pytest.approx((10.0, 0.0, AMAX))  # the first segment, not yet begun


@pytest.mark.parametrize("p0,v0,d", [
    (0.0, 0.0, 1e-5),  # a move of 1e-5 steps: the peak speed is below 1 step/s
    (0.0, 0.0, VMAX * VMAX / AMAX + 0.5),  # just past the triangle: half a step of cruise
    (0.0, 7000.0, 7000.0 ** 2 / (2 * AMAX) + 0.5),  # over a lowered limit, half a step to spare
    (0.0, 100.0, (100.2 ** 2 - 0.5 * 100.0 ** 2) / AMAX),  # already near the peak speed
])
def test_edge_moves_end_exactly_on_the_target(p0, v0, d):
    p, v, _, _ = run_out(p0, v0, plan_move(p0, v0, p0 + d, VMAX, AMAX))
    assert p == pytest.approx(p0 + d, abs=1e-9) and v == pytest.approx(0.0, abs=1e-9)
