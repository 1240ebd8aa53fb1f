"""The definitions docs/reference/metrics.md quotes, on hand-made series: settling time, overshoot, RMS; and the
safety stage's limits (tilt magnitude, tilt rate, workspace) one command at a time."""

import math

import numpy as np
import pytest

from ballplate.core.config import from_dict
from ballplate.core.types import BallState, Reference, TiltCommand
from ballplate.geometry.kinematics import Kinematics
from ballplate.pipeline.metrics import SETTLE_FRACTION, SETTLE_MIN_BAND_M, compute_metrics, settling_time
from ballplate.pipeline.records import FrameRecord
from ballplate.pipeline.safety import Safety


def records(xy, ref=(0.0, 0.0), dt=0.1, tilt_deg=0.0):
    return [FrameRecord(frame=k, t=k * dt, t_cmd=k * dt, seen=True, measured=True, u=0.0, v=0.0,
                        x_meas=x, y_meas=y, est=BallState(x, y), ref=Reference(*ref),
                        tilt=TiltCommand(math.radians(tilt_deg), 0.0), steps=(0, 0, 0))
            for k, (x, y) in enumerate(xy)]


# ---- settling time ------------------------------------------------------------------------------

def test_the_settling_band_is_2_percent_of_the_initial_error_with_a_2mm_floor():
    assert SETTLE_FRACTION == 0.02 and SETTLE_MIN_BAND_M == 0.002


def test_settling_is_the_last_entry_into_a_2_percent_band_not_the_first():
    # initial error 200 mm: the band is 4 mm. In at 0.2 s, out again (4.5 mm: inside a 5 % band),
    # back in for good at 0.4 s
    t = np.arange(6) * 0.1
    dist = np.array([0.2, 0.1, 0.003, 0.0045, 0.003, 0.001])
    assert settling_time(t, dist, 0.2) == pytest.approx(0.4)


def test_settling_uses_the_2mm_floor_for_a_small_initial_error():
    # initial error 50 mm: 2 % is 1 mm, the floor 2 mm decides; 1.5 mm is inside from 0.1 s
    t = np.arange(4) * 0.1
    assert settling_time(t, np.array([0.05, 0.0015, 0.0019, 0.0005]), 0.05) == pytest.approx(0.1)
    assert settling_time(t, np.array([0.05, 0.0021, 0.0019, 0.0005]), 0.05) == pytest.approx(0.2)


def test_settling_is_none_when_the_last_sample_is_outside_and_t0_when_never_outside():
    t = np.arange(4) * 0.1
    assert settling_time(t, np.array([0.2, 0.001, 0.001, 0.0041]), 0.2) is None
    assert settling_time(t + 1.0, np.array([0.001, 0.001, 0.001, 0.001]), 0.2) == pytest.approx(1.0)


def test_compute_metrics_settling_on_a_diagonal_step():
    # from (60, -80) mm (100 mm away): band 2 mm; the last sample outside is at 0.3 s (2.5 mm)
    xy = [(0.06, -0.08), (0.03, -0.04), (0.0015, 0.0), (0.0025, 0.0), (0.001, 0.0), (0.0, 0.0)]
    m = compute_metrics(records(xy))
    assert m["initial_error_mm"] == pytest.approx(100.0)
    assert m["settling_time_s"] == pytest.approx(0.4)
    assert m["reference"] == "fixed"


# ---- overshoot ----------------------------------------------------------------------------------

def test_overshoot_is_the_largest_excursion_past_the_setpoint_along_the_initial_error():
    # from +100 mm along x, past the centre to -20 mm, then back: 20 %; a sideways excursion of
    # 50 mm along y is no overshoot
    xy = [(0.1, 0.0), (0.02, 0.05), (-0.02, 0.0), (-0.01, 0.0), (0.0, 0.0)]
    assert compute_metrics(records(xy))["overshoot_pct"] == pytest.approx(20.0)


def test_overshoot_along_a_diagonal_projects_on_the_initial_direction():
    # initial error (0, 0) -> ball at (-60, 80) mm: direction (-0.6, 0.8). The ball reaches (6, -8) mm:
    # 10 mm past the setpoint along that direction -> 10 %
    xy = [(-0.06, 0.08), (-0.02, 0.03), (0.006, -0.008), (0.0, 0.0)]
    assert compute_metrics(records(xy))["overshoot_pct"] == pytest.approx(10.0)


def test_no_overshoot_from_one_side_is_zero_and_rms_is_the_distance_rms():
    xy = [(0.1, 0.0), (0.05, 0.0), (0.0, 0.0), (0.0, 0.0)]
    m = compute_metrics(records(xy))
    assert m["overshoot_pct"] == 0.0
    assert m["rms_error_mm"] == pytest.approx(math.sqrt((100 ** 2 + 50 ** 2) / 4))
    assert compute_metrics(records(xy), rms_from_s=0.1)["rms_error_mm"] == pytest.approx(math.sqrt(50 ** 2 / 3))


def test_overshoot_relative_to_a_setpoint_off_centre():
    xy = [(0.03, 0.02), (0.015, 0.02), (0.005, 0.02), (0.01, 0.02)]  # setpoint (10, 20) mm, from 20 mm away
    m = compute_metrics(records(xy, ref=(0.01, 0.02)))
    assert m["overshoot_pct"] == pytest.approx(25.0)


# ---- safety -------------------------------------------------------------------------------------

def safety(max_tilt_deg=10.0, rate_deg_s=400.0):
    rig = from_dict({"loop": {"max_tilt_deg": max_tilt_deg, "max_tilt_rate_deg_s": rate_deg_s}})
    return rig, Safety(rig, Kinematics(rig), rig.control_period)


def deg(cmd):
    return math.degrees(cmd.roll), math.degrees(cmd.pitch)


def test_the_tilt_limit_scales_a_command_along_its_own_direction():
    rig, s = safety(max_tilt_deg=8.0, rate_deg_s=100000.0)
    res = s.check(TiltCommand(math.radians(12.0), math.radians(-16.0)))  # 20 deg -> 8 deg
    assert res.limited
    assert deg(res.tilt) == pytest.approx((4.8, -6.4))
    inside = s.check(TiltCommand(math.radians(3.0), math.radians(4.0)))
    assert not inside.limited and deg(inside.tilt) == pytest.approx((3.0, 4.0))


def test_the_tilt_rate_limit_moves_at_most_rate_times_dt_per_command_along_the_change():
    rig, s = safety(max_tilt_deg=10.0, rate_deg_s=60.0)
    step = 60.0 * rig.control_period  # deg per command
    assert step < 2.0
    target = TiltCommand(math.radians(6.0), math.radians(8.0))  # 10 deg away from level
    res = s.check(target)
    assert res.limited
    assert deg(res.tilt) == pytest.approx((0.6 * step, 0.8 * step))
    n = 1
    while deg(res.tilt) != pytest.approx((6.0, 8.0)):
        prev = res.tilt
        res = s.check(target)
        n += 1
        moved = math.degrees(math.hypot(res.tilt.roll - prev.roll, res.tilt.pitch - prev.pitch))
        assert moved <= step + 1e-9
        assert n < 100
    assert n == math.ceil(10.0 / step)
    assert not s.check(target).limited  # arrived: nothing to limit


def test_the_rate_limit_also_applies_on_the_way_back_and_after_the_tilt_limit():
    rig, s = safety(max_tilt_deg=5.0, rate_deg_s=120.0)
    step = 120.0 * rig.control_period
    while s.last.roll < math.radians(5.0) - 1e-12:  # ramp up to the limit
        s.check(TiltCommand(math.radians(5.0), 0.0))
    res = s.check(TiltCommand(math.radians(-30.0), 0.0))  # clipped to -5 deg, then rate-limited
    assert res.limited and deg(res.tilt) == pytest.approx((5.0 - step, 0.0))


def test_the_commanded_steps_are_the_kinematics_of_the_limited_tilt():
    rig, s = safety(max_tilt_deg=10.0, rate_deg_s=100000.0)
    res = s.check(TiltCommand(math.radians(2.0), math.radians(-1.0)))
    expect = Kinematics(rig).solve(rig.geometry.home_height, math.radians(2.0), math.radians(-1.0)).steps
    assert res.steps.tolist() == expect.tolist()


def test_a_tilt_outside_the_workspace_is_scaled_into_it():
    rig, s = safety(max_tilt_deg=44.0, rate_deg_s=100000.0)
    kin = Kinematics(rig)
    res = s.check(TiltCommand(math.radians(40.0), 0.0))
    assert res.limited and 0 < math.degrees(res.tilt.roll) < 40.0 and res.tilt.pitch == 0.0
    h, roll = rig.geometry.home_height, res.tilt.roll  # 23.3 deg on the default rig
    assert not kin.solve(h, roll * 0.99, 0.0, clamp=True).clamped  # the edge of the workspace:
    assert kin.solve(h, roll * 1.01, 0.0, clamp=True).clamped  # a little more does not fit
    assert res.steps.tolist() == kin.solve(rig.geometry.home_height, res.tilt.roll, 0.0, clamp=True).steps.tolist()


@pytest.mark.parametrize("bad", [None, TiltCommand(math.nan, 0.0), TiltCommand(0.0, math.inf), (0.1, 0.0)])
def test_an_invalid_command_levels_the_plate_and_is_a_fault(bad):
    rig, s = safety()
    s.check(TiltCommand(0.05, 0.0))
    res = s.check(bad)
    assert res.fault and res.limited and res.tilt == TiltCommand(0.0, 0.0)
    assert res.steps.tolist() == s.level_steps.tolist()


def test_the_level_offset_is_taken_off_before_the_kinematics_and_kept_through_the_workspace_clamp():
    rig = from_dict({"loop": {"max_tilt_deg": 44.0, "max_tilt_rate_deg_s": 100000.0},
                     "plate": {"level_offset_roll_deg": 0.4, "level_offset_pitch_deg": -0.3}})
    kin = Kinematics(rig)
    s = Safety(rig, kin, rig.control_period)
    h = rig.geometry.home_height
    orr, op = math.radians(0.4), math.radians(-0.3)
    small = s.check(TiltCommand(math.radians(2.0), math.radians(-1.0)))
    assert not small.limited
    assert small.steps.tolist() == kin.solve(h, math.radians(2.0) - orr, math.radians(-1.0) - op).steps.tolist()
    cmd = (math.radians(30.0), math.radians(20.0))  # far outside the workspace
    res = s.check(TiltCommand(*cmd))
    assert res.limited
    rel = (res.tilt.roll - orr, res.tilt.pitch - op)  # what the motors are asked for
    want = (cmd[0] - orr, cmd[1] - op)
    scale = rel[0] / want[0]
    assert 0.3 < scale < 1.0 and rel[1] == pytest.approx(want[1] * scale, rel=1e-9)  # same direction
    assert res.steps.tolist() == kin.solve(h, *rel, clamp=True).steps.tolist()
    assert not kin.solve(h, rel[0] * 0.99, rel[1] * 0.99, clamp=True).clamped  # at the workspace edge
    assert kin.solve(h, rel[0] * 1.01, rel[1] * 1.01, clamp=True).clamped
