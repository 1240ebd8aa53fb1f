"""The lqr controller: its model, its design, and closed loops on the model and in the simulator."""

import math

import numpy as np
import pytest

from ballplate.evaluation.simulate import run_sim
from ballplate.control.controllers.lqr import LQR, axis_model, tilt_limits
from ballplate.control.registry import make_controller
from ballplate.core.config import load_rig
from ballplate.core.errors import ControllerError
from ballplate.core.types import BallState, Reference

DEFAULT = load_rig("default")
PAPER = load_rig("paper")


def test_axis_model_is_a_delayed_double_integrator_behind_the_tilt_chain():
    dt = 0.02
    A, B, idx = axis_model(dt, 3, integral=True)
    x = np.zeros(A.shape[0])
    x[idx["c"]] = 1.0  # a commanded acceleration of 1 m/s^2 ...
    for _ in range(2):  # ... reaches the ball after the two buffered steps
        x = A @ x
        assert x[idx["v"]] == 0.0
    x = A @ x
    assert x[idx["v"]] == pytest.approx(dt)
    assert x[idx["p"]] == pytest.approx(0.5 * dt * dt)
    assert x[idx["z"]] == 0.0
    with pytest.raises(ControllerError):
        axis_model(dt, 0, integral=False)


def test_limits_follow_the_stepper_profile():
    _, rate_d, acc_d = tilt_limits(DEFAULT)
    _, rate_p, acc_p = tilt_limits(PAPER)
    assert acc_d / acc_p == pytest.approx(30000 / 3500, rel=1e-9)
    assert math.degrees(acc_d) == pytest.approx(30000 / 83, rel=0.05)  # ~83 steps per deg, worst leg
    assert rate_p < rate_d


@pytest.mark.parametrize("rig", [DEFAULT, PAPER], ids=["default", "paper"])
def test_design_is_stable_at_the_loops_own_sample_time(rig):
    c = LQR(rig, rig.control_period)
    assert c.dt == rig.control_period
    assert np.all(np.abs(c.poles) < 1.0)
    closed = c.A - c.B @ c.K[None, :]
    assert np.max(np.abs(np.linalg.eigvals(closed))) < 1.0


def test_exact_model_step_settles_within_limits():
    rig = DEFAULT
    c = LQR(rig, rig.control_period)
    dt = c.dt
    p, v = 0.1, 0.0
    hist = [0.0] * c.delay_steps
    tilts = []
    for k in range(int(4 / dt)):
        cmd = c.update(k * dt, BallState(p, 0.0, v, 0.0), Reference())
        tilts.append(cmd.pitch)
        hist.append(rig.ball.accel_gain * 9.81 * math.sin(cmd.pitch))
        a = hist.pop(0)
        p, v = p + v * dt + 0.5 * a * dt * dt, v + a * dt
    assert abs(p) < 0.002
    rates = np.abs(np.diff(tilts)) / dt
    _, rate, acc = tilt_limits(rig)
    assert rates.max() <= rate * 1.001
    assert np.max(np.abs(np.diff(rates))) / dt <= acc * 1.01 + 1e-9
    assert max(abs(t) for t in tilts) <= math.radians(rig.loop.max_tilt_deg) + 1e-12


def test_lost_ball_brings_the_plate_level():
    c = LQR(DEFAULT, DEFAULT.control_period)
    for k in range(30):
        c.update(k * c.dt, BallState(0.08, 0.0, 0.0, 0.0), Reference())
    cmd = None
    for k in range(30, 200):
        cmd = c.update(k * c.dt, BallState(0.0, 0.0, valid=False), Reference())
    assert abs(cmd.pitch) < math.radians(0.05) and abs(cmd.roll) < math.radians(0.05)


def test_bad_weights_are_one_line_errors():
    with pytest.raises(ControllerError):
        make_controller("lqr", DEFAULT, DEFAULT.control_period, {"pos_mm": -1})
    with pytest.raises(ControllerError):
        make_controller("lqr", DEFAULT, DEFAULT.control_period, {"nope": 1})


@pytest.mark.parametrize("rig", [DEFAULT, PAPER], ids=["default", "paper"])
def test_simulated_step_meets_the_settling_target(rig):
    res = run_sim(rig, "lqr", duration=4.0, start_xy=(0.1, 0.0), seed=0)
    m = res.metrics
    assert not m["ball_lost"] and res.ok
    assert m["settling_time_s"] is not None and m["settling_time_s"] < 2.5
    assert m["overshoot_pct"] < 5.0
    assert m["max_tilt_deg"] <= rig.loop.max_tilt_deg + 1e-9


def test_a_measured_level_sets_the_bias_states_prior_and_slows_its_drift():
    """A rig file whose level was measured (`identify` writes `[plate] level_sigma_deg`) has that level
    cancelled already: the bias state starts from its uncertainty and barely drifts; an unmeasured one
    starts from the controller's own prior."""
    from dataclasses import replace

    from ballplate.control.registry import make_estimator

    ctl = make_controller("lqr-rg", DEFAULT, DEFAULT.control_period)
    est = make_estimator(DEFAULT, ctl)
    assert est.p["bias_accel"] == 0.01 and est.p["init_bias"] == 0.08717  # lqr-rg's tuned values
    measured = replace(DEFAULT, plate=replace(DEFAULT.plate, level_sigma_deg=0.02))
    ctl = make_controller("lqr-rg", measured, measured.control_period)
    est = make_estimator(measured, ctl)
    kg = 5.0 / 7.0 * 9.81
    assert est.p["init_bias"] == pytest.approx(kg * math.sin(math.radians(0.02)), rel=1e-12)
    assert est.p["bias_accel"] == 0.001
    est = make_estimator(measured, ctl, {"measured_level_drift": 0.5})
    assert est.p["bias_accel"] == 0.01  # never faster than the unmeasured drift
    est = make_estimator(measured, ctl, {"bias_accel": 0.0})
    assert est.p["bias_accel"] == 0.0 and not est.with_bias  # no bias state asked for: none
    assert est.p["init_bias"] == 0.08717  # and the measured level's prior is not forced on it
