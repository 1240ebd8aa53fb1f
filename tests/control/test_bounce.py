"""The bounce controller's planner against closed forms, and the closed loop in the simulator."""

import math

import pytest

from dataclasses import replace

from ballplate.control.controllers.bounce import (
    Bounce, heave_hold, measured_drive, plate_speed_for, rebound_speed, restitution_from_hops, steering_tilt,
    time_to_fall, trapezoid_heave, triangle_heave)
from ballplate.control.heave_bounds import heave_limits, steady_bounce_plate_speed
from ballplate.control.registry import get_controller
from ballplate.core.config import G, load_rig
from ballplate.core.types import BallState, Reference


def test_registered():
    assert get_controller("bounce") is Bounce


@pytest.mark.parametrize("e", [0.5, 0.75, 0.887])
def test_steady_plate_speed_is_the_feasibility_closed_form(e):
    # a steady hop falls and rises at the same speed u: V = u (1 - e) / (1 + e)
    u = math.sqrt(2 * G * 0.03)
    assert plate_speed_for(u, u, e) == pytest.approx(steady_bounce_plate_speed(e, 0.03), rel=1e-12)


def test_impact_law_inverts():
    for v_in, v_out, e in ((0.9, 0.77, 0.8), (0.3, 0.77, 0.6), (1.2, 0.5, 0.9)):
        assert rebound_speed(v_in, plate_speed_for(v_in, v_out, e), e) == pytest.approx(v_out, abs=1e-12)
    # a still plate: the rebound is e v_in; a plate rising at V adds (1 + e) V
    assert rebound_speed(1.0, 0.0, 0.7) == pytest.approx(0.7)
    assert rebound_speed(1.0, 0.1, 0.7) - rebound_speed(1.0, 0.0, 0.7) == pytest.approx(0.17)


def test_time_to_fall_is_the_ballistic_root():
    # from rest, a fall of h takes sqrt(2 h / g); thrown up at u it comes back after 2 u / g
    assert time_to_fall(0.03, 0.0) == pytest.approx(math.sqrt(2 * 0.03 / G))
    assert time_to_fall(1e-12, 0.5) == pytest.approx(2 * 0.5 / G, rel=1e-6)
    assert time_to_fall(0.0, 1.0) == 0.0


def test_triangle_heave_meets_both_impacts_and_has_zero_mean_speed():
    v, period, home = 0.085, 0.156, 0.03775
    # at each impact: at home, moving up at V; at mid-hop: at home, moving down at V
    for since, until in ((0.0, period), (period, 0.0), (period / 2, period / 2)):
        h, s = triangle_heave(since, until, v, v, home)
        assert h == pytest.approx(home, abs=1e-12)
        assert s == pytest.approx(-v if since == until else v, abs=1e-12)
    # stroke peak to peak V T / 4 (docs/reference/bounce-feasibility.md)
    heights = [triangle_heave(k * period / 400, period - k * period / 400, v, v, home)[0] for k in range(401)]
    assert max(heights) - min(heights) == pytest.approx(v * period / 4, rel=1e-3)
    # the slope is 4 V / T everywhere
    s1 = triangle_heave(0.01, period - 0.01, v, v, home)[1]
    s2 = triangle_heave(0.02, period - 0.02, v, v, home)[1]
    assert (s1 - s2) / 0.01 == pytest.approx(4 * v / period, rel=1e-9)


def test_trapezoid_heave_holds_the_impact_speed_within_the_acceleration():
    v, period, home, accel = 0.085, 0.156, 0.03775, 3.7
    hold = heave_hold(period, v, accel)
    assert hold == pytest.approx(period / 4 - v / accel)
    n = 2000
    ts = [k * period / n for k in range(n + 1)]
    pts = [trapezoid_heave(t, period - t, v, v, home, accel) for t in ts]
    # at both impacts and at mid-hop the plate is at home; +V for `hold` either side of an impact
    for t, (h, s) in zip(ts, pts):
        if t <= hold or t >= period - hold:
            assert s == pytest.approx(v, abs=1e-12)
        if abs(t - period / 2) <= hold:
            assert s == pytest.approx(-v, abs=1e-12)
    assert pts[0][0] == pytest.approx(home, abs=1e-12) and pts[-1][0] == pytest.approx(home, abs=1e-12)
    assert pts[n // 2][0] == pytest.approx(home, abs=1e-12)
    # the height is the integral of the speed (the trapezoid rule, off by a dt^2 at the kinks), and the
    # speed changes at most at `accel`
    dt = period / n
    for (h0, s0), (h1, s1) in zip(pts, pts[1:]):
        assert h1 - h0 == pytest.approx(0.5 * (s0 + s1) * dt, abs=accel * dt * dt)  # exact but at a kink
        assert abs(s1 - s0) <= accel * dt + 1e-12
    # no acceleration beyond the triangle's 4 V / T: the triangle itself
    for t in (0.01, 0.05, 0.1, 0.15):
        assert trapezoid_heave(t, period - t, v, v, home, 4 * v / period) == pytest.approx(
            triangle_heave(t, period - t, v, v, home), abs=1e-12)


def test_restitution_from_hops_recovers_e():
    # exact hops: fall at v_in onto a plate at V, rise at e v_in + (1 + e) V; plate heights differ
    e, v_in, V = 0.78, 0.8, 0.06
    h0, h1, h2 = 0.0377, 0.0380, 0.0374
    # hop 0 -> 1 arrives at h1 with downward speed v_in: it left h0 at u0 with u0 T - g T^2 / 2 = h1 - h0
    # and u0 - g T = -v_in  =>  T solves g T^2 / 2 - v_in T ... pick T, derive consistent v_in instead
    T0 = 0.16
    v_in = -((h1 - h0) / T0 - 0.5 * G * T0)
    v_out = rebound_speed(v_in, V, e)
    # hop 1 -> 2: v_out T - g T^2 / 2 = h2 - h1, the positive root
    T1 = (v_out + math.sqrt(v_out ** 2 - 2 * G * (h2 - h1))) / G
    got = restitution_from_hops(0.0, T0, T0 + T1, h0, h1, h2, V)
    assert got == pytest.approx(e, abs=1e-12)
    assert restitution_from_hops(0.0, 0.0, 0.1, h0, h1, h2, V) is None


def test_steering_tilt_signs_size_and_bound():
    closing, e = 1.0, 0.8
    roll, pitch = steering_tilt(0.018, 0.0, closing, e, math.radians(3))
    assert roll == 0.0 and pitch == pytest.approx(0.018 / 1.8)  # +x: the normal leans +x
    roll, pitch = steering_tilt(0.0, 0.018, closing, e, math.radians(3))
    assert pitch == 0.0 and roll == pytest.approx(-0.018 / 1.8)
    roll, pitch = steering_tilt(1.0, 1.0, closing, e, math.radians(3))
    assert math.hypot(roll, pitch) == pytest.approx(math.radians(3))


def test_controller_commands_home_for_a_resting_ball_and_a_trapezoid_in_flight():
    rig = load_rig("bounce")
    ctl = Bounce(rig, rig.control_period, apex_mm=30.0, lead_s=0.0, late_s=0.0)
    home = rig.geometry.home_height
    rest = ctl.update(0.0, BallState(0.0, 0.0), Reference())
    assert (rest.roll, rest.pitch, rest.heave) == (0.0, 0.0, home)
    # a ball falling through 30 mm over the plate at 0.5 m/s: the plate is below home, on the triangle
    cmd = ctl.update(0.1, BallState(0.0, 0.0, z=0.03, vz=-0.5, mode="flight"), Reference())
    u = math.sqrt(0.25 + 2 * G * 0.03)
    until, since = (u - 0.5) / G, (u + 0.5) / G
    v = plate_speed_for(u, math.sqrt(2 * G * 0.03), 0.8)
    want = trapezoid_heave(since, until, v, v, home, ctl.p["max_plate_accel"])[0]
    assert cmd.heave == pytest.approx(want, abs=1e-12)
    assert cmd.heave < home


def with_drive(rig, fraction: float):
    """``rig`` whose file says its drive was measured to reach ``fraction`` of the firmware's acceleration."""
    return rig.replace(stepper=replace(rig.stepper, drive_accel_steps_s2=fraction * rig.stepper.max_accel_steps_s2))


def test_a_measured_drive_scales_the_heave_acceleration_and_an_unmeasured_one_is_none():
    rig = load_rig("bounce")
    # from rest the heave acceleration is the smallest |dh/dtheta| times the motor's: linear in it
    assert measured_drive(with_drive(rig, 0.4)).max_accel == pytest.approx(0.4 * heave_limits(rig).max_accel, rel=1e-9)
    assert measured_drive(rig) is None  # drive_accel_steps_s2 = 0: not measured
    assert measured_drive(with_drive(rig, 1.0)) is None  # the firmware's limit binds first


def test_the_planner_strokes_within_the_drive_the_rig_file_measured():
    rig = with_drive(load_rig("bounce"), 0.4)
    ctl = Bounce(rig, rig.control_period, apex_mm=30.0, lead_s=0.0, late_s=0.0)
    home = rig.geometry.home_height
    # the measured drive's fraction of the file's heave acceleration from rest, under the planner's own
    accel = 0.4 * heave_limits(load_rig("bounce")).max_accel
    assert ctl.accel == pytest.approx(accel, rel=1e-9) and accel < ctl.p["max_plate_accel"]
    assert Bounce(load_rig("bounce"), rig.control_period).accel == ctl.p["max_plate_accel"]  # not measured
    cmd = ctl.update(0.1, BallState(0.0, 0.0, z=0.01, vz=-0.2, mode="flight"), Reference())
    u = math.sqrt(0.04 + 2 * G * 0.01)
    until, since = (u - 0.2) / G, (u + 0.2) / G
    want = plate_speed_for(u, math.sqrt(2 * G * 0.03), 0.8)
    # a ball low and slow: the impact law asks more than a triangle of this drive's slope gives (e prior
    # 0.8), so the speed is the triangle's, V = a T / 4, and the profile is that triangle, no hold
    v = accel * (since + until) / 4.0
    assert want > v and ctl.v_last == pytest.approx(v, rel=1e-9)
    assert cmd.heave == pytest.approx(triangle_heave(since, until, v, v, home)[0], abs=1e-12)


def test_balance_bounce_setting_refuses_what_the_rig_cannot_reach():
    from ballplate.app.balance import BalanceOptions
    from ballplate.control.heave_bounds import steady_bounce_min_accel
    from ballplate.core.errors import BallplateError

    # the default rig's steppers give 0.7 m/s^2 of heave; a 30 mm bounce at e = 0.8 needs 2 g (1 - e)/(1 + e)
    with pytest.raises(BallplateError, match=f"needs {steady_bounce_min_accel(0.8):.3f} m/s\\^2.*max_accel"):
        BalanceOptions(rig="default", bounce_mm=30.0).validate()
    with pytest.raises(BallplateError, match="bounce controller"):
        BalanceOptions(rig="bounce", bounce_mm=30.0, controller="pid").validate()
    with pytest.raises(BallplateError, match="positive"):
        BalanceOptions(rig="bounce", bounce_mm=-1.0).validate()
    ok = BalanceOptions(rig="bounce", bounce_mm=30.0)
    ok.validate()
    assert ok.bounce_plan() == ("bounce", {"apex_mm": 30.0}, (0.0, 0.0, 30.0))
    given = BalanceOptions(rig="bounce", bounce_mm=30.0, start_mm=(10.0, 0.0, 45.0))
    assert given.bounce_plan()[2] == (10.0, 0.0, 45.0)


def test_cli_bounce_on_the_default_rig_exits_2(capsys):
    from ballplate.cli import main

    assert main(["balance", "--sim", "--bounce", "30", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "stepper.max_accel_steps_s2" in err


def test_bounce_is_sustained_in_the_simulator_with_the_opencv_camera():
    """3 s of bounce at 30 mm on the bounce rig (OpenCV camera: the Pixy2's 9 mm of height noise
    does not hold it yet): every hop after the first stays in the air, the late hops near 30 mm.
    A plate that stays still lets the apex fall by e^2 per hop (30 mm -> under 5 mm in 3 s)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    from bench_bounce import bounce_run

    run = bounce_run(load_rig("bounce"), 0.03, 3.0, seed=0, camera="opencv")
    assert not run["lost"]
    assert run["hops"] >= 15  # a 30 mm hop lasts 0.156 s
    assert 20.0 <= run["apex_mean_mm"] <= 40.0
    assert run["within_10pct"] >= 0.3
    assert run["landing_rms_mm"] <= 20.0
