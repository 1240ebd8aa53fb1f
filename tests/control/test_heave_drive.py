"""The plate's heave as the drive makes it, against the closed forms of a time-optimal move."""

import math

import pytest

from ballplate.control.heave_drive import HeaveDrive, drive_heave_limits, measured_drive
from ballplate.core.config import load_rig
from ballplate.core.errors import ControllerError

HOME = 0.1


def test_nothing_commanded_rests_at_home():
    drive = HeaveDrive(HOME, speed=0.2, accel=3.0, delay=0.02)
    assert not drive.commanded
    assert drive.state_at(5.0) == (HOME, 0.0)


def test_a_short_step_is_a_triangle_after_the_delay():
    # d = 2 mm at a = 3 m/s^2, peak speed sqrt(a d) = 0.0775 < 0.2: accelerate for sqrt(d / a), brake as long
    d, a, delay = 0.002, 3.0, 0.02
    drive = HeaveDrive(HOME, speed=0.2, accel=a, delay=delay)
    drive.command(1.0, HOME + d)
    assert drive.state_at(1.0 + delay - 1e-9) == (HOME, 0.0)  # not yet at the motors
    half = math.sqrt(d / a)
    z, v = drive.state_at(1.0 + delay + half)
    assert z == pytest.approx(HOME + d / 2, abs=1e-12)
    assert v == pytest.approx(math.sqrt(a * d), rel=1e-12)
    z, v = drive.state_at(1.0 + delay + 0.5 * half)
    assert z == pytest.approx(HOME + 0.5 * a * (0.5 * half) ** 2, abs=1e-12)
    assert v == pytest.approx(a * 0.5 * half, rel=1e-12)
    assert drive.state_at(1.0 + delay + 2 * half + 1e-6) == (pytest.approx(HOME + d, abs=1e-12), 0.0)


def test_a_long_step_cruises_at_the_speed_limit():
    # d = 20 mm, vmax 0.05 m/s, a = 2: accelerate 25 ms (0.625 mm), cruise, brake 25 ms; total d / vmax + vmax / a
    d, vmax, a = 0.02, 0.05, 2.0
    drive = HeaveDrive(HOME, speed=vmax, accel=a, delay=0.0)
    drive.command(0.0, HOME - d)
    z, v = drive.state_at(0.2)
    assert v == pytest.approx(-vmax, rel=1e-12)
    assert z == pytest.approx(HOME - (vmax * vmax / (2 * a) + vmax * (0.2 - vmax / a)), abs=1e-12)
    end = d / vmax + vmax / a
    assert drive.state_at(end - 1e-4)[0] > HOME - d
    assert drive.state_at(end + 1e-9) == (pytest.approx(HOME - d, abs=1e-12), 0.0)


def test_a_retarget_mid_move_starts_from_the_plate_as_it_is():
    # moving up at its peak when the target is taken back to home: it brakes at a, never faster
    a = 3.0
    drive = HeaveDrive(HOME, speed=1.0, accel=a, delay=0.0)
    drive.command(0.0, HOME + 0.004)
    half = math.sqrt(0.004 / a)
    drive.command(half, HOME)
    z0, v0 = drive.state_at(half)
    assert v0 == pytest.approx(a * half)
    z, v = drive.state_at(half + 0.01)
    assert v == pytest.approx(v0 - a * 0.01, rel=1e-9)  # braking at the limit
    assert z == pytest.approx(z0 + v0 * 0.01 - 0.5 * a * 0.01 ** 2, abs=1e-12)


def test_targets_keep_their_order_when_the_clock_steps_back():
    drive = HeaveDrive(HOME, speed=1.0, accel=10.0, delay=0.01)
    drive.command(1.0, HOME + 0.001)
    drive.command(0.5, HOME + 0.002)  # a clock that went back: taken after the first
    assert drive.state_at(5.0)[0] == pytest.approx(HOME + 0.002)


def test_bad_figures_are_refused():
    with pytest.raises(ControllerError, match="accel"):
        HeaveDrive(HOME, speed=0.2, accel=0.0, delay=0.0)
    with pytest.raises(ControllerError, match="delay"):
        HeaveDrive(HOME, speed=0.2, accel=1.0, delay=-1.0)
    with pytest.raises(ControllerError, match="finite"):
        HeaveDrive(HOME, speed=0.2, accel=1.0, delay=0.0).command(0.0, math.nan)


def test_the_measured_drive_sets_the_acceleration():
    rig = load_rig("bounce")
    speed, accel = drive_heave_limits(rig)
    assert measured_drive(rig) is None
    st = rig.stepper
    half = rig.replace(stepper=st.__class__(**{**st.__dict__, "drive_accel_steps_s2": st.max_accel_steps_s2 / 2}))
    speed2, accel2 = drive_heave_limits(half)
    # the heave acceleration from rest is the motors' times the crank's slope: half the motors', half the heave's
    assert speed2 == pytest.approx(speed)
    assert accel2 == pytest.approx(accel / 2, rel=1e-6)
