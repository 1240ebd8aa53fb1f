"""The motor fit against closed forms: a ball rolling under a known jog, and the geometry's symmetry."""

import cmath
import math
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from ballplate.calibration.motor_fit import JogRecorder, accel_per_step, fit_motor, judge_motor
from ballplate.core.config import load_rig
from ballplate.geometry.kinematics import Kinematics, level_pose

D = 40  # jog steps: the ramps below move 4 steps per 10 ms status sample, so every sample is an integer
# The jog as slope changes (time s, steps/s): home -> -D by 0.2 s, -> +D by 0.7 s, back home by 1.0 s.
KNOTS = ((0.1, -10 * D), (0.2, 10 * D), (0.5, 10 * D), (0.7, -10 * D), (0.9, -10 * D), (1.0, 10 * D))
T_END = 1.3


def _jog_steps(t):
    """The commanded displacement from home (steps): a sum of ramps."""
    return sum(s * np.maximum(t - a, 0.0) for a, s in KNOTS)


def _jog_twice_integrated(t):
    """Its double integral from rest at t = 0 (steps s^2): each ramp integrates to a cube / 6."""
    return sum(s * np.maximum(t - a, 0.0) ** 3 / 6 for a, s in KNOTS)


@pytest.fixture(scope="module")
def rig():
    return load_rig()


@pytest.fixture(scope="module")
def home(rig):
    return np.array([int(v) for v in Kinematics(rig).solve(*level_pose(rig)).steps], dtype=np.int64)


@pytest.fixture(scope="module")
def u(rig, home):
    return accel_per_step(rig, home, D)


def _recording(home, motor, accel_per_step_moved, z0=0.01 - 0.02j, w0=0.03 + 0.01j):
    """What a JogRecorder would hold: 100 Hz status positions, the ball at 60 fps, rolling in closed form."""
    st = np.arange(0.0, T_END + 1e-9, 0.01)
    steps = []
    for t in st:
        pos = [int(v) for v in home]
        pos[motor] += int(round(float(_jog_steps(t))))
        steps.append((float(t), tuple(pos)))
    bt = np.arange(0.0, T_END, 1 / 60)
    z = z0 + w0 * bt + accel_per_step_moved * _jog_twice_integrated(bt)
    return SimpleNamespace(ball=[(float(t), float(p.real), float(p.imag)) for t, p in zip(bt, z)], steps=steps)


def test_the_steps_are_integers_on_the_jog():
    st = np.arange(0.0, T_END + 1e-9, 0.01)
    p = _jog_steps(st)
    assert np.allclose(p, np.round(p), atol=1e-9) and p.min() == pytest.approx(-D) and p.max() == pytest.approx(D)


def test_the_three_motors_push_the_ball_towards_their_legs_at_0_120_240_deg(u):
    # lowering leg j (more steps) tilts the plate down towards it: the ball accelerates towards the leg
    for j, leg_deg in enumerate((0.0, 120.0, -120.0)):
        assert math.degrees(cmath.phase(u[j])) == pytest.approx(leg_deg, abs=1e-3)
    assert abs(u[1]) == pytest.approx(abs(u[0]), rel=1e-5) and abs(u[2]) == pytest.approx(abs(u[0]), rel=1e-5)


@pytest.mark.parametrize("motor", range(3))
def test_a_right_motor_fits_a_gain_of_one(home, u, motor):
    rec = _recording(home, motor, u[motor])
    c, rms, n = fit_motor(rec, motor, home, u[motor])
    assert abs(c - 1) < 2e-5  # what is left is the fit's 1 ms integration grid
    assert rms < 1e-8 and n == len(rec.ball)  # nanometres over a 55 mm roll


def test_the_fit_recovers_the_gain_of_another_motor(home, u):
    # jogging A moved B's arm: the ball followed B's direction, so the fitted gain is u_B / u_A
    rec = _recording(home, 0, u[1])
    c, rms, _ = fit_motor(rec, 0, home, u[0])
    assert abs(c - u[1] / u[0]) < 2e-5 and rms < 1e-8


def test_a_right_motor_is_judged_right(rig, u):
    verdict = judge_motor(1.0 + 0j, u, 1, rig)
    assert verdict.ok and verdict.data["moves_motor"] == "B" and verdict.data["sign"] == 1
    assert verdict.data["gain"] == pytest.approx(1.0) and verdict.data["angle_error_deg"] < 1e-3


def test_swapped_cables_are_named_with_their_pins(rig, u):
    verdict = judge_motor(u[1] / u[0], u, 0, rig)
    assert not verdict.ok and verdict.seen == "jogging A moved motor B's arm"
    assert "A = D9/D8 and B = D5/D4" in verdict.fix and "backwards" not in verdict.fix
    backwards = judge_motor(-u[2] / u[0], u, 0, rig)
    assert backwards.seen == "jogging A moved motor C's arm backwards"
    assert "motor C also turns backwards" in backwards.fix


def test_a_reversed_coil_is_named(rig, u):
    verdict = judge_motor(-1.0 + 0j, u, 2, rig)
    assert not verdict.ok and verdict.data["sign"] == -1 and verdict.data["moves_motor"] == "C"
    assert verdict.seen.startswith("motor C turns the wrong way")


@pytest.mark.parametrize("factor", [2.0, 0.5, 4.0])
def test_a_driver_on_other_microsteps_is_named_with_its_setting(rig, u, factor):
    # a driver at 1/factor of the rig file's microsteps moves each step factor times as far
    per_rev = rig.stepper.microsteps_per_rev
    verdict = judge_motor(complex(factor), u, 0, rig)
    assert not verdict.ok and verdict.data["gain"] == pytest.approx(factor)
    assert f"about {int(per_rev / factor)} microsteps/rev" in verdict.fix


def test_a_gain_within_a_factor_sqrt2_passes(rig, u):
    assert judge_motor(complex(1.3), u, 0, rig).ok and not judge_motor(complex(1.5), u, 0, rig).ok


def test_too_few_samples_are_no_fit(home, u):
    rec = _recording(home, 0, u[0])
    rec.ball = rec.ball[:9]
    c, rms, n = fit_motor(rec, 0, home, u[0])
    assert math.isnan(c.real) and math.isnan(rms) and n == 9


def test_the_recorder_maps_the_balls_block_and_keeps_each_status_once():
    block = {"signature": 1, "x": 200.0, "y": 100.0, "width": 12, "height": 12, "angle": 0, "index": 0, "age": 3}
    other = {**block, "signature": 2, "x": 10.0, "width": 30, "height": 30}
    link = SimpleNamespace(blocks_cv=threading.Condition(), blocks=[{"t_us": 1}], status=None)
    mapper = SimpleNamespace(to_plate=lambda px, py, size: (px / 1000, -py / 1000))
    rec = JogRecorder(link, mapper, signature=1)
    assert link.blocks == []  # what queued up before the jog is stale
    link.blocks += [{"t_us": 2_000_000, "items": [other, block]}, {"t_us": 2_016_000, "items": [other]}]
    link.status = {"t_us": 2_010_000, "position": [1, 2, 3]}
    rec()
    rec()  # the same status again: kept once
    assert rec.frames == 2 and rec.ball == [(2.0, 0.2, -0.1)]
    assert rec.steps == [(2.01, (1, 2, 3))] and link.blocks == []
