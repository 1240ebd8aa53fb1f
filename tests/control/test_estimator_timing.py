"""When a commanded tilt takes effect in the Kalman filter's model: one latency after the capture
of the frame it was computed from, not a frame earlier or later (exact, on a noiseless ball)."""

import math

import pytest

from ballplate.control.estimator import KalmanEstimator, ball_acceleration
from ballplate.core.config import load_rig
from ballplate.core.types import TiltCommand

DT = 1.0 / 60.0
LATENCY = 0.05  # three frame periods


def coasting_filter():
    rig = load_rig()
    kf = KalmanEstimator(rig, DT, latency_s=LATENCY)
    first = kf.update(0.0, (0.0, 0.0), None)  # the ball at rest at the centre
    assert (first.x, first.y, first.vx, first.vy) == (0.0, 0.0, 0.0, 0.0)
    return rig, kf


def test_a_command_takes_effect_one_latency_after_the_capture_it_was_computed_from():
    rig, kf = coasting_filter()
    tilt = TiltCommand(math.radians(-1.0), math.radians(2.0))
    ax, ay = ball_acceleration(rig, tilt)
    assert ax > 0 and ay > 0
    for k in range(1, 6):
        # the controller computed `tilt` from the previous frame (capture (k-1) dt); it is in force
        # from (k-1) dt + LATENCY, so at this frame's prediction time k dt + LATENCY it has acted
        # for exactly k frames (the first command acts from 0 + LATENCY on)
        est = kf.update(k * DT, None, tilt)
        acted = k * DT
        assert est.x == pytest.approx(0.5 * ax * acted ** 2, rel=1e-9, abs=1e-15)
        assert est.y == pytest.approx(0.5 * ay * acted ** 2, rel=1e-9, abs=1e-15)
        assert est.vx == pytest.approx(ax * acted, rel=1e-9)
        # the filter's own time is the capture time: the command has acted there only after LATENCY
        acted_at_capture = max(0.0, k * DT - LATENCY)
        assert kf.px == pytest.approx(0.5 * ax * acted_at_capture ** 2, rel=1e-9, abs=1e-15)


def test_a_new_command_replaces_the_old_one_exactly_at_its_own_start():
    rig, kf = coasting_filter()
    a = TiltCommand(0.0, math.radians(2.0))
    b = TiltCommand(0.0, math.radians(-1.0))
    ax_a, _ = ball_acceleration(rig, a)
    ax_b, _ = ball_acceleration(rig, b)
    kf.update(DT, None, a)  # a: in force from LATENCY
    est = kf.update(2 * DT, None, b)  # b: computed at capture DT, in force from DT + LATENCY
    # at the prediction time 2 DT + LATENCY: a acted for DT, then b for DT
    x1, v1 = 0.5 * ax_a * DT ** 2, ax_a * DT
    x2 = x1 + v1 * DT + 0.5 * ax_b * DT ** 2
    assert est.x == pytest.approx(x2, rel=1e-9)
    assert est.vx == pytest.approx(v1 + ax_b * DT, rel=1e-9)
