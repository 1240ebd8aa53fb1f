"""The lqr controller piece by piece, against its formulas (ballplate/control/controllers/lqr.py).

What is pinned, each from an independent statement of the model written out here:

- ``tilt_limits``: (max tilt, rate, acceleration) = (max_tilt_deg, min(stepper speed / W, loop rate
  limit), stepper acceleration / W), W the worst leg's |steps - home steps| per radian over seven
  tilt directions on a half circle at 1 deg from the home pose, read off the kinematics here.
- ``actuator_delay``: dt / 2 + sqrt(0.3 rate dt / acc) / 2.
- ``axis_model``: p+ = p + dt v + dt^2/2 a, v+ = v + dt a (a the oldest buffered command, or c for a
  one-period delay), the buffer shifting toward its oldest end and taking c last, c+ = c + dt cd +
  dt^2/2 w, cd+ = cd + dt w, z+ = z + dt p; checked as literal matrices and against the matrix
  exponential of the continuous double integrators.
- the design: Bryson weights (1 / excursion^2), K = (R + B'PB)^-1 B'PA with P from SciPy's discrete
  Riccati solver, the softer holding design dividing the p, v and z weights by softness^2.
- one axis step (``_axis``): w = ff r_s - K e, clamps of w, cd and c (c clamped: cd = 0), c by the
  trapezoid of cd, the buffer shift, the integral only inside the band and not while saturated
  against the error, clamped to c_max / |K_z| (mm units), the holding blend.
- ``_reference_derivatives``: second-order backward differences, exact for a quadratic on any grid.
- ``prepare`` and ``update``: step length clamps, rolling and stiction feed-forward, bias band,
  the no-ball path, the holding distance, the tilt clip; ``estimator_options``, ``describe``.

Controllers are built inside each test; where a test sets a gain or a limit by hand it is to make
the step's arithmetic hand-checkable, the design itself being pinned by its own tests.
"""

import math

import numpy as np
import pytest
import scipy.linalg

from ballplate.control.controllers.lqr import LQR, actuator_delay, axis_model, tilt_limits
from ballplate.core.config import BallConfig, LoopConfig, StepperConfig, load_rig
from ballplate.core.errors import ControllerError
from ballplate.core.types import BallState, Reference, TiltCommand
from ballplate.geometry.kinematics import Kinematics

pytestmark = pytest.mark.exact

KG = 9.81 * 5.0 / 7.0  # a solid ball's acceleration per sin(tilt), m/s^2
TOL = dict(rel=1e-12, abs=1e-15)


def rig(**sections):
    r = load_rig()
    assert not r.ball.hollow  # KG above is the solid ball's
    return r.replace(**sections) if sections else r


def worst_steps_per_rad(r) -> float:
    """The worst leg's step change per radian of tilt: 7 directions on a half circle, 1 deg each."""
    kin = Kinematics(r)
    h = r.geometry.home_height_mm / 1000.0
    eps = math.pi / 180.0
    ang = np.arange(7) * (math.pi / 6.0)  # 0, 30, ..., 180 deg
    sol = kin.solve_batch(np.full(7, h), eps * np.sin(ang), eps * np.cos(ang))
    assert sol["valid"].all()
    home = np.asarray(kin.solve(h, 0.0, 0.0).steps, dtype=float)
    return float(np.max(np.abs(sol["steps"] - home))) / eps


def stepper_ctrl(delay_steps=3, integral=True, dt=0.02, r=None, **params):
    """An LQR with a chosen delay chain; its gain and limits are then set by the test."""
    c = LQR(r or rig(), dt, delay_s=delay_steps * dt, int_mm_s=50.0 if integral else 0.0, **params)
    assert c.delay_steps == delay_steps and c.integral == integral
    return c


def dare_gain(A, B, q, r):
    P = scipy.linalg.solve_discrete_are(A, B, np.diag(q), np.array([[r]]))
    return np.linalg.solve(np.array([[r]]) + B.T @ P @ B, B.T @ P @ A).ravel()


# --- tilt limits and actuator delay ------------------------------------------------------

@pytest.mark.parametrize("sections", [
    {},  # the stepper's speed binds the rate
    {"loop": LoopConfig(max_tilt_deg=7.5, max_tilt_rate_deg_s=30.0)},  # the loop's rate limit binds
    {"stepper": StepperConfig(microsteps_per_rev=32000, max_speed_steps_s=50000.0, max_accel_steps_s2=2e5)},
    # leg A's 1 deg count (83 steps) just past a rounding edge: only the leg-aligned direction reaches it
    {"stepper": StepperConfig(gear_ratio=5.16608785)},
], ids=["default", "loop-rate", "fine-steps", "step-edge"])
def test_tilt_limits_are_the_stepper_profile_over_the_worst_legs_steps_per_radian(sections):
    r = rig(**sections)
    worst = worst_steps_per_rad(r)
    tilt, rate, acc = tilt_limits(r)
    assert tilt == pytest.approx(math.radians(r.loop.max_tilt_deg), **TOL)
    speed_rate = r.stepper.max_speed_steps_s / worst
    assert rate == pytest.approx(min(speed_rate, math.radians(r.loop.max_tilt_rate_deg_s)), **TOL)
    assert acc == pytest.approx(r.stepper.max_accel_steps_s2 / worst, **TOL)
    if not sections or "gear_ratio=5.166" in repr(sections):
        assert worst == pytest.approx(83 * 180.0 / math.pi, **TOL)  # 83 steps for 1 deg, leg A
        assert rate == pytest.approx(speed_rate, **TOL)
    elif "loop" in sections:
        assert rate == pytest.approx(math.radians(30.0), **TOL) and speed_rate > rate


def test_tilt_limits_refuse_a_rig_whose_legs_do_not_move_a_step_for_one_degree():
    from ballplate.core.config import from_dict

    # a valid rig file (0.5 steps per motor degree, joints 1 mm from the centre) whose 1 deg tilt
    # moves no leg by a whole step: a one-line error, not a division by zero
    r = from_dict({"geometry": {"base_radius_mm": 1.0, "platform_radius_mm": 1.0},
                   "stepper": {"microsteps_per_rev": 24, "gear_ratio": 7.5}})
    with pytest.raises(ControllerError) as err:
        tilt_limits(r)
    assert str(err.value) == ("lqr: a 1 deg tilt moves no leg by a step on this rig (the drive train is too coarse "
                              "for the joint radii): no tilt rate or acceleration limit can be derived")
    with pytest.raises(ControllerError):
        LQR(r, 0.02)


def test_actuator_delay_is_half_a_period_plus_half_the_time_to_cover_a_periods_motion():
    for r, dt in ((rig(), 0.02), (rig(), 1.0 / 60.0), (load_rig("paper"), 0.02)):
        _, rate, acc = tilt_limits(r)
        expected = 0.5 * dt + 0.5 * math.sqrt(0.3 * rate * dt / acc)
        assert actuator_delay(r, dt) == pytest.approx(expected, **TOL)
    # the default rig at 50 Hz: 0.3 rate dt / acc = 0.3 * 6000 * 0.02 / 30000 = 0.0012 (the step counts cancel)
    assert actuator_delay(rig(), 0.02) == pytest.approx(0.01 + 0.5 * math.sqrt(0.0012), **TOL)


# --- the model ---------------------------------------------------------------------------

def test_axis_model_with_a_one_period_delay_and_no_integral_is_the_literal_matrix():
    dt = 0.125  # dt^2 / 2 = 0.0078125, exact in binary
    A, B, idx = axis_model(dt, 1, integral=False)
    assert idx == {"p": 0, "v": 1, "c": 2, "cd": 3}
    np.testing.assert_array_equal(A, [[1.0, dt, 0.0078125, 0.0],
                                      [0.0, 1.0, dt, 0.0],
                                      [0.0, 0.0, 1.0, dt],
                                      [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(B, [[0.0], [0.0], [0.0078125], [dt]])


def test_axis_model_with_a_three_period_delay_and_the_integral_is_the_literal_matrix():
    dt = 0.125
    A, B, idx = axis_model(dt, 3, integral=True)
    assert idx == {"p": 0, "v": 1, "b0": 2, "b1": 3, "c": 4, "cd": 5, "z": 6}
    #               p    v    b0     b1   c    cd   z
    expected = [[1.0, dt, 0.0078125, 0.0, 0.0, 0.0, 0.0],  # the ball feels the oldest command b0
                [0.0, 1.0, dt, 0.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],   # b0 <- b1
                [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],   # b1 <- c
                [0.0, 0.0, 0.0, 0.0, 1.0, dt, 0.0],
                [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                [dt, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]    # z integrates p
    np.testing.assert_array_equal(A, expected)
    np.testing.assert_array_equal(B, [[0.0], [0.0], [0.0], [0.0], [0.0078125], [dt], [0.0]])


@pytest.mark.parametrize("delay", [1, 2, 3, 4])
@pytest.mark.parametrize("integral", [False, True])
def test_axis_model_blocks_are_the_zero_order_hold_of_two_double_integrators(delay, integral):
    dt = 0.037
    A, B, idx = axis_model(dt, delay, integral)
    n = delay + 3 + int(integral)
    assert A.shape == (n, n) and B.shape == (n, 1)
    # the continuous chain x' = y, y' = u with u held over dt: exp([[0,1,0],[0,0,1],[0,0,0]] dt)
    zoh = scipy.linalg.expm(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]) * dt)
    applied = idx["b0"] if delay > 1 else idx["c"]
    ball = A[np.ix_([0, 1], [0, 1, applied])]
    tilt = np.hstack([A[np.ix_([idx["c"], idx["cd"]], [idx["c"], idx["cd"]])], B[[idx["c"], idx["cd"]]]])
    np.testing.assert_allclose(ball, zoh[:2], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(tilt, zoh[:2], rtol=1e-12, atol=1e-15)
    # nothing else drives the ball or the tilt chain; the buffer is a pure shift ending at c
    assert np.count_nonzero(A[[0, 1]]) == 5 and np.count_nonzero(B) == 2
    chain = [idx[f"b{j}"] for j in range(delay - 1)] + [idx["c"]]
    for j in range(delay - 1):
        row = np.zeros(n)
        row[chain[j + 1]] = 1.0
        np.testing.assert_array_equal(A[chain[j]], row)
    if integral:
        assert idx["z"] == n - 1
        row = np.zeros(n)
        row[0] = dt
        row[n - 1] = 1.0
        np.testing.assert_array_equal(A[n - 1], row)
    # a command of 1 reaches the ball's velocity exactly `delay` periods later
    x = np.zeros(n)
    x[idx["c"]] = 1.0
    for _ in range(delay - 1):
        x = A @ x
        assert x[1] == 0.0
    x = A @ x
    assert x[1] == pytest.approx(dt, **TOL)


@pytest.mark.parametrize("delay", [0, -1])
def test_axis_model_refuses_a_delay_under_one_period(delay):
    with pytest.raises(ControllerError, match="^lqr: the model delay must be at least one control period$"):
        axis_model(0.02, delay, integral=False)


# --- the design --------------------------------------------------------------------------

def test_design_limits_delay_and_gain_follow_brysons_rule_and_the_riccati_equation():
    r = rig()
    dt = 0.02
    params = dict(pos_mm=7.0, vel_mm_s=40.0, tilt_frac=0.5, rate_frac=0.8, accel_frac=0.2, int_mm_s=60.0,
                  rate_margin=0.7, accel_margin=0.8, delay_s=0.05)
    c = LQR(r, dt, **params)
    tilt, rate, acc = tilt_limits(r)
    assert c.kg == pytest.approx(KG, **TOL)
    assert c.tilt_max == pytest.approx(math.radians(10.0), **TOL)
    assert c.c_max == pytest.approx(KG * math.sin(math.radians(10.0)), **TOL)
    assert c.cd_max == pytest.approx(KG * rate * 0.7, **TOL)
    assert c.w_max == pytest.approx(KG * acc * 0.8, **TOL)
    assert c.delay_s == 0.05 and c.delay_steps == 2  # round(2.5) -> 2 (even) in Python
    assert c.integral is True
    A, B, idx = axis_model(dt, 2, True)
    np.testing.assert_array_equal(c.A, A)
    np.testing.assert_array_equal(c.B, B)
    assert c.idx == idx
    q = np.zeros(6)  # p v b0 c cd z
    q[0] = 1.0 / 0.007 ** 2
    q[1] = 1.0 / 0.040 ** 2
    q[3] = 1.0 / (0.5 * KG * math.sin(tilt)) ** 2
    q[4] = 1.0 / (0.8 * KG * rate) ** 2
    q[5] = 1.0 / 0.060 ** 2
    rr = 1.0 / (0.2 * KG * acc) ** 2
    K = dare_gain(A, B, q, rr)
    np.testing.assert_allclose(c.K, K, rtol=1e-7)
    assert c.K.shape == (6,)
    np.testing.assert_allclose(np.sort_complex(c.poles), np.sort_complex(np.linalg.eigvals(A - B @ K[None, :])),
                               rtol=1e-6, atol=1e-9)
    assert c.K_hold is None  # hold_band_mm 0: no second design
    assert c.describe()["gain"] == [float(k) for k in c.K]


def test_design_without_integral_and_with_the_default_delay():
    r = rig()
    dt = 0.01
    c = LQR(r, dt, int_mm_s=0.0)
    assert c.integral is False and "z" not in c.idx
    assert c.delay_s == pytest.approx(actuator_delay(r, dt), **TOL)
    assert c.delay_steps == round(actuator_delay(r, dt) / dt) == 2  # 1.72 periods
    _, rate, acc = tilt_limits(r)
    A, B, _ = axis_model(dt, 2, False)
    q = [1.0 / 0.00915 ** 2, 1.0 / 0.0506 ** 2, 0.0, 1.0 / (0.733 * c.c_max) ** 2, 1.0 / (KG * rate) ** 2]
    np.testing.assert_allclose(c.K, dare_gain(A, B, q, 1.0 / (0.159 * KG * acc) ** 2), rtol=1e-7)


@pytest.mark.parametrize("delay_s, steps", [(0.0, 1), (0.0049, 1), (0.0299, 1), (0.0301, 2),
                                            (0.049, 2), (0.051, 3)])
def test_delay_steps_are_the_delay_rounded_to_periods_and_at_least_one(delay_s, steps):
    c = LQR(rig(), 0.02, delay_s=delay_s, int_mm_s=0.0)
    assert c.delay_s == delay_s
    assert c.delay_steps == steps
    assert len(c.K) == 3 + steps


@pytest.mark.parametrize("integral", [True, False])
def test_holding_design_divides_position_velocity_and_integral_weights_by_softness_squared(integral):
    r = rig()
    dt = 0.02
    c = LQR(r, dt, hold_band_mm=5.0, hold_softness=3.0, delay_s=0.04, int_mm_s=80.0 if integral else 0.0)
    _, rate, acc = tilt_limits(r)
    A, B, _ = axis_model(dt, 2, integral)
    stiff = [1.0 / 0.00915 ** 2, 1.0 / 0.0506 ** 2, 0.0, 1.0 / (0.733 * c.c_max) ** 2, 1.0 / (KG * rate) ** 2]
    soft = [stiff[0] / 9.0, stiff[1] / 9.0] + stiff[2:]
    if integral:
        stiff.append(1.0 / 0.08 ** 2)
        soft.append(1.0 / 0.08 ** 2 / 9.0)
    rr = 1.0 / (0.159 * KG * acc) ** 2
    np.testing.assert_allclose(c.K, dare_gain(A, B, stiff, rr), rtol=1e-7)
    np.testing.assert_allclose(c.K_hold, dare_gain(A, B, soft, rr), rtol=1e-7)
    assert isinstance(c.K_hold, np.ndarray) and c.K_hold.shape == c.K.shape


def test_any_positive_integral_weight_or_holding_band_switches_them_on():
    c = LQR(rig(), 0.02, int_mm_s=1.0, hold_band_mm=1.0)
    assert c.integral is True and "z" in c.idx and len(c.K) == len(c.idx)
    assert c.K_hold is not None
    c = LQR(rig(), 0.02, int_mm_s=0.0, hold_band_mm=0.0)
    assert c.integral is False and "z" not in c.idx and c.K_hold is None


def test_a_failing_design_is_a_one_line_controller_error(monkeypatch):
    from ballplate.control import riccati

    def broken(*args, **kwargs):
        raise ValueError("no stabilising solution")

    monkeypatch.setattr(riccati, "discrete_lqr", broken)
    with pytest.raises(ControllerError, match="^lqr: design failed for these weights: no stabilising solution$"):
        LQR(rig(), 0.02)


def test_reset_clears_the_chain_the_reference_history_and_the_clock():
    c = stepper_ctrl(delay_steps=2)
    n = len(c.K)
    for k in range(4):
        c.update(0.02 * k, BallState(0.03, -0.02, 0.1, 0.0), Reference(ax=0.1 * k))
    assert c.t_prev == pytest.approx(0.06) and len(c.ref_hist) == 3
    assert np.any(c.x_int[0] != 0.0) and np.any(c.x_int[1] != 0.0)
    c.reset()
    assert c.t_prev is None and c.ref_hist == []
    assert len(c.x_int) == 2
    for x in c.x_int:
        np.testing.assert_array_equal(x, np.zeros(n))
    assert c.x_int[0] is not c.x_int[1]


# --- the reference's derivatives -------------------------------------------------------

def quad(t, a, b, g):
    return a + b * t + g * t * t


def test_reference_derivatives_are_exact_for_a_quadratic_acceleration_on_an_uneven_grid():
    c = LQR(rig(), 0.02, int_mm_s=0.0)
    cx, cy = (0.3, -2.0, 5.0), (-0.1, 1.5, -3.0)  # a(t) = a + b t + g t^2 per axis
    times = [0.1, 0.13, 0.18]
    outs = [c._reference_derivatives(t, Reference(ax=quad(t, *cx), ay=quad(t, *cy))) for t in times]
    assert outs[0] == (0.0, 0.0, 0.0, 0.0) and outs[1] == (0.0, 0.0, 0.0, 0.0)  # fewer than three samples
    jx, jy, sx, sy = outs[2]
    t0 = times[-1]
    assert jx == pytest.approx(cx[1] + 2.0 * cx[2] * t0, rel=1e-9)  # -0.2
    assert jy == pytest.approx(cy[1] + 2.0 * cy[2] * t0, rel=1e-9)  # 0.42
    assert sx == pytest.approx(2.0 * cx[2], rel=1e-9)
    assert sy == pytest.approx(2.0 * cy[2], rel=1e-9)
    # a fourth sample: the oldest one drops out (it is off the new quadratic)
    c.reset()
    dx = (1.0, 0.5, -4.0)
    for t in (0.0, 0.05, 0.07, 0.12):
        a = 9.0 if t == 0.0 else quad(t, *dx)
        out = c._reference_derivatives(t, Reference(ax=a, ay=0.0))
    assert len(c.ref_hist) == 3 and c.ref_hist[0][0] == 0.05
    assert out[0] == pytest.approx(dx[1] + 2.0 * dx[2] * 0.12, rel=1e-9)
    assert out[2] == pytest.approx(2.0 * dx[2], rel=1e-9)
    assert out[1] == 0.0 and out[3] == 0.0


def test_reference_derivatives_are_zero_for_a_repeated_or_backward_time():
    c = LQR(rig(), 0.02, int_mm_s=0.0)
    for times in ((0.0, 0.1, 0.1), (0.0, 0.0, 0.1), (0.0, 0.1, 0.05), (0.1, 0.05, 0.2)):
        c.reset()
        for k, t in enumerate(times):
            out = c._reference_derivatives(t, Reference(ax=0.1 * k * k, ay=-0.2 * k))
        assert out == (0.0, 0.0, 0.0, 0.0), times


def test_reference_derivatives_beyond_the_rate_or_acceleration_limit_are_a_jump():
    # a = 0, 0, 0.5 at t = 0, 0.5, 1: jerk 1.5, snap 2 (by hand)
    def last(cd_max, w_max, axis):
        c = LQR(rig(), 0.02, int_mm_s=0.0)
        c.cd_max, c.w_max = cd_max, w_max
        for t, a in ((0.0, 0.0), (0.5, 0.0), (1.0, 0.5)):
            out = c._reference_derivatives(t, Reference(ax=a if axis == 0 else 0.0, ay=a if axis == 1 else 0.0))
        return out
    assert last(1.5, 2.0, 0) == (1.5, 0.0, 2.0, 0.0)  # at the limits exactly: still smooth
    assert last(1.5, 2.0, 1) == (0.0, 1.5, 0.0, 2.0)
    for cd_max, w_max in ((1.4999, 2.0), (1.5, 1.9999)):
        assert last(cd_max, w_max, 0) == (0.0, 0.0, 0.0, 0.0)
        assert last(cd_max, w_max, 1) == (0.0, 0.0, 0.0, 0.0)
    # a negative jerk and snap: the magnitude is what counts
    c = LQR(rig(), 0.02, int_mm_s=0.0)
    c.cd_max, c.w_max = 1.5, 2.0
    for t, a in ((0.0, 0.0), (0.5, 0.0), (1.0, -0.5)):
        out = c._reference_derivatives(t, Reference(ax=a, ay=-a))
    assert out == (-1.5, 1.5, -2.0, 2.0)
    c.cd_max = 1.4999
    c.reset()
    for t, a in ((0.0, 0.0), (0.5, 0.0), (1.0, -0.5)):
        out = c._reference_derivatives(t, Reference(ax=0.0, ay=a))
    assert out == (0.0, 0.0, 0.0, 0.0)


# --- the error state and one axis step ---------------------------------------------------

def test_error_state_subtracts_the_references_constant_jerk_chain():
    c = stepper_ctrl(delay_steps=3, feedforward=0.5)  # p v b0 b1 c cd z
    x = np.array([7.0, 8.0, 0.1, 0.2, 0.3, 0.4, 0.05])
    c.x_int[1] = x.copy()
    dt = 0.02
    e = c.error_state(1, 0.012, 0.03, 0.01, 0.02, 0.4, 1.0)
    expected = [0.012 - 0.01,
                0.03 - 0.5 * 0.02,
                0.1 - 0.5 * 0.4,  # b0: the reference's acceleration now
                0.2 - 0.5 * (0.4 + dt * 1.0),  # b1: one period later
                0.3 - 0.5 * (0.4 + 2 * dt * 1.0),  # c: two periods later
                0.4 - 0.5 * 1.0,
                0.05]  # z: the integral as it is
    np.testing.assert_allclose(e, expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(c.x_int[1], x)  # a copy: the chain itself is untouched
    np.testing.assert_array_equal(c.x_int[0], np.zeros(7))


# one step of axis 0 from the chain below, with gain K: by hand
#   e = (0.002, 0.02, -0.1, -0.01, 0.08, -0.1, 0.05)   (see the error-state test)
#   K e = 0.2 + 0.2 - 0.1 - 0.02 + 0.24 - 0.4 + 0.25 = 0.37, w = 0.5 * 2 - 0.37 = 0.63
CHAIN = np.array([0.0, 0.0, 0.1, 0.2, 0.3, 0.4, 0.05])
GAIN = np.array([100.0, 10.0, 1.0, 2.0, 3.0, 4.0, 5.0])
ARGS = dict(pos=0.012, vel=0.03, r_p=0.01, r_v=0.02, r_a=0.4, r_j=1.0, r_s=2.0, h=0.02)


def axis_ctrl(c_max=10.0, cd_max=10.0, w_max=10.0, chain=CHAIN, gain=GAIN, **params):
    c = stepper_ctrl(delay_steps=3, feedforward=0.5, **params)
    c.K = gain.copy()
    c.c_max, c.cd_max, c.w_max = c_max, cd_max, w_max
    c.x_int[0] = chain.copy()
    return c


def step(c, **changes):
    return c._axis(0, **{**ARGS, **changes})


def test_axis_step_unclamped_integrates_the_tilt_chain_shifts_the_buffer_and_the_integral():
    c = axis_ctrl()
    out = step(c)
    w = 0.63
    cd = 0.4 + 0.02 * w
    cnew = 0.3 + 0.5 * 0.02 * (0.4 + cd)
    assert out == pytest.approx(cnew, **TOL)
    x = c.x_int[0]
    assert x[4] == pytest.approx(cnew, **TOL) and x[5] == pytest.approx(cd, **TOL)
    assert (x[2], x[3]) == (0.2, 0.3)  # b0 <- b1, b1 <- the c sent last period
    assert x[6] == pytest.approx(0.05 + 0.02 * 0.002, **TOL)
    assert (x[0], x[1]) == (0.0, 0.0)
    np.testing.assert_array_equal(c.x_int[1], np.zeros(7))  # the other axis is not touched


def test_axis_step_clamps_w_and_integrates_only_when_the_error_agrees_with_it():
    c = axis_ctrl(w_max=0.5)
    out = step(c)  # w = 0.63 -> 0.5: saturated, but it pushes with the error: integrate
    cd = 0.4 + 0.02 * 0.5
    assert out == pytest.approx(0.3 + 0.01 * (0.4 + cd), **TOL)
    assert c.x_int[0][5] == pytest.approx(cd, **TOL)
    assert c.x_int[0][6] == pytest.approx(0.05 + 0.02 * 0.002, **TOL)
    c = axis_ctrl(w_max=0.5)
    out = step(c, r_s=-100.0)  # w = -50.37 -> -0.5, against the +2 mm error: the integral holds
    cd = 0.4 - 0.02 * 0.5
    assert out == pytest.approx(0.3 + 0.01 * (0.4 + cd), **TOL)
    assert c.x_int[0][5] == pytest.approx(cd, **TOL)
    assert c.x_int[0][6] == 0.05
    c = axis_ctrl(w_max=0.7)
    step(c, r_s=0.0)  # w = -0.37, inside its limit, against the error: not saturated, integrate
    assert c.x_int[0][5] == pytest.approx(0.4 - 0.02 * 0.37, **TOL)
    assert c.x_int[0][6] == pytest.approx(0.05 + 0.02 * 0.002, **TOL)


def test_axis_step_clamps_the_tilt_rate_both_ways():
    c = axis_ctrl(cd_max=0.405)
    out = step(c)  # cd 0.4126 -> 0.405
    assert c.x_int[0][5] == 0.405
    assert out == pytest.approx(0.3 + 0.01 * (0.4 + 0.405), **TOL)
    c = axis_ctrl(cd_max=0.405, chain=np.array([0.0, 0.0, 0.1, 0.2, -0.3, -0.4, 0.05]))
    out = step(c, r_s=-20.0)  # K e = -4.63, w = -5.37: cd -0.4 - 0.107 clamped at -0.405
    assert c.x_int[0][5] == -0.405
    assert out == pytest.approx(-0.3 - 0.01 * (0.4 + 0.405), **TOL)


def test_axis_step_clamps_the_tilt_and_stops_its_rate():
    c = axis_ctrl(c_max=0.305)
    out = step(c)  # c 0.308126 -> 0.305, cd -> 0; saturated with the error: integrate
    assert out == 0.305 and c.x_int[0][4] == 0.305 and c.x_int[0][5] == 0.0
    assert c.x_int[0][6] == pytest.approx(0.05 + 0.02 * 0.002, **TOL)
    c = axis_ctrl(c_max=0.305)
    out = step(c, r_s=0.0)  # w = -0.37: c = 0.3 + 0.01 (0.8 - 0.0074) still beyond 0.305, against the error
    assert out == 0.305 and c.x_int[0][5] == 0.0
    assert c.x_int[0][6] == 0.05
    c = axis_ctrl(c_max=0.305, chain=np.array([0.0, 0.0, 0.1, 0.2, -0.3, -0.4, 0.05]))
    out = step(c, r_s=-20.0)
    assert out == -0.305 and c.x_int[0][4] == -0.305 and c.x_int[0][5] == 0.0
    # exactly at the limit is saturated (>=): h 0.5, cd 1 -> 0.5 with w = -1, c 0.125 -> 0.5 = c_max;
    # w pushes against the +2 mm error, so the integral holds
    c = axis_ctrl(c_max=0.5, gain=np.zeros(7), chain=np.array([0.0, 0.0, 0.1, 0.2, 0.125, 1.0, 0.05]))
    out = step(c, r_s=-2.0, h=0.5)
    assert out == 0.5 and c.x_int[0][5] == 0.5
    assert c.x_int[0][6] == 0.05


def test_axis_step_integral_edge_of_the_band_and_its_clamp():
    c = axis_ctrl()  # int_band_mm 15: the error 15 mm exactly is inside
    step(c, pos=0.015, r_p=0.0)
    assert c.x_int[0][6] == pytest.approx(0.05 + 0.02 * 0.015, **TOL)
    c = axis_ctrl()
    step(c, pos=0.0151, r_p=0.0)
    assert c.x_int[0][6] == 0.05
    c = axis_ctrl(int_band_mm=1.0)
    step(c)  # 2 mm off, outside a 1 mm band
    assert c.x_int[0][6] == 0.05
    # zmax = c_max / |K_z| * 1000 = 10 / 2e5 * 1e3 = 0.05 (z in m s, K_z per mm s)
    big = GAIN.copy()
    big[6] = 2e5
    c = axis_ctrl(w_max=1e6, cd_max=1e6, gain=big, chain=np.array([0.0, 0.0, 0.1, 0.2, 0.3, 0.4, -0.05]))
    step(c, pos=0.008)  # -2 mm: z would go to -0.05004
    assert c.x_int[0][6] == pytest.approx(-0.05, **TOL)
    big[6] = -2e5
    c = axis_ctrl(w_max=1e6, cd_max=1e6, gain=big, chain=np.array([0.0, 0.0, 0.1, 0.2, 0.3, 0.4, 0.05]))
    step(c)
    assert c.x_int[0][6] == pytest.approx(0.05, **TOL)
    small = GAIN.copy()
    small[6] = 1e-12  # the gain's floor 1e-9: zmax = 10 / 1e-9 * 1e3, far beyond
    c = axis_ctrl(gain=small)
    step(c)
    assert c.x_int[0][6] == pytest.approx(0.05 + 0.02 * 0.002, **TOL)
    # zmax = 1e-3 / 0.5 * 1e3 = 2 with a gain under 1: K e = 0.5 * 2 = 1, w = 0, the chain stays at rest
    half = np.zeros(7)
    half[6] = 0.5
    for z0, z1 in ((2.0, 2.0), (1.5, 1.5 + 0.02 * 0.002)):
        c = axis_ctrl(c_max=1e-3, gain=half, chain=np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, z0]))
        step(c, r_s=z0)  # w = 0.5 z0 - 0.5 z0 = 0
        assert c.x_int[0][6] == pytest.approx(z1, **TOL), z0


def test_axis_step_without_integral_or_buffer():
    c = LQR(rig(), 0.02, delay_s=0.02, int_mm_s=0.0, feedforward=0.5)
    assert c.delay_steps == 1 and len(c.K) == 4
    c.K = np.array([100.0, 10.0, 3.0, 4.0])
    c.c_max = c.cd_max = c.w_max = 10.0
    c.x_int[0] = np.array([0.0, 0.0, 0.3, 0.4])
    out = c._axis(0, **ARGS)
    # e = (0.002, 0.02, 0.3 - 0.2, 0.4 - 0.5): K e = 0.2 + 0.2 + 0.3 - 0.4 = 0.3, w = 1 - 0.3 = 0.7
    cd = 0.4 + 0.02 * 0.7
    assert out == pytest.approx(0.3 + 0.01 * (0.4 + cd), **TOL)
    np.testing.assert_allclose(c.x_int[0], [0.0, 0.0, out, cd], rtol=1e-12)


def test_axis_step_with_a_two_period_delay_buffers_the_last_command():
    c = LQR(rig(), 0.02, delay_s=0.04, int_mm_s=0.0, feedforward=1.0)
    assert c.delay_steps == 2
    c.K = np.zeros(5)
    c.c_max = c.cd_max = c.w_max = 10.0
    c.x_int[0] = np.array([0.0, 0.0, 0.7, 0.3, 0.0])
    out = c._axis(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.02)
    assert out == 0.3 and c.x_int[0][2] == 0.3  # b0 <- c


def test_axis_step_with_a_four_period_delay_shifts_three_buffered_commands():
    c = LQR(rig(), 0.02, delay_s=0.08, int_mm_s=0.0)
    assert c.delay_steps == 4 and list(c.idx) == ["p", "v", "b0", "b1", "b2", "c", "cd"]
    c.K = np.zeros(7)
    c.c_max = c.cd_max = c.w_max = 10.0
    c.x_int[0] = np.array([0.0, 0.0, 0.1, 0.2, 0.3, 0.4, 0.0])
    out = c._axis(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.02)
    assert out == 0.4
    np.testing.assert_array_equal(c.x_int[0], [0.0, 0.0, 0.2, 0.3, 0.4, 0.4, 0.0])


def test_axis_step_integral_sign_test_uses_the_error_from_the_reference():
    # at the tilt limit with w = 0: saturated, but w does not push against the error: integrate
    c = axis_ctrl(c_max=0.3, gain=np.zeros(7), chain=np.array([0.0, 0.0, 0.1, 0.2, 0.3, 0.0, 0.05]))
    assert step(c, r_s=0.0) == 0.3
    assert c.x_int[0][6] == pytest.approx(0.05 + 0.02 * 0.002, **TOL)
    # w clamped at +0.5 (r_s = 10): the error pos - r_p decides, not pos + r_p
    for pos, r_p, integrates in ((0.002, 0.005, False), (-0.002, -0.005, True)):
        c = axis_ctrl(w_max=0.5, gain=np.zeros(7))
        step(c, pos=pos, r_p=r_p, r_s=10.0)
        assert c.x_int[0][5] == pytest.approx(0.4 + 0.02 * 0.5, **TOL)
        expected = 0.05 + 0.02 * (pos - r_p) if integrates else 0.05
        assert c.x_int[0][6] == pytest.approx(expected, **TOL), (pos, r_p)


@pytest.mark.parametrize("distance, blend", [(0.0, 1.0), (0.0024, 1.0), (0.0025, 1.0), (0.00375, 0.5),
                                             (0.005, 0.0), (0.009, 0.0)])
def test_axis_step_blends_to_the_holding_gain_near_the_reference(distance, blend):
    c = axis_ctrl(hold_band_mm=5.0)
    assert c.K_hold is not None
    c.K_hold = 3.0 * GAIN  # K e = 1.11 with the holding gain, 0.37 with the stiff one
    c.hold_distance = distance
    step(c)
    w = 1.0 - (0.37 + blend * (1.11 - 0.37))
    assert c.x_int[0][5] == pytest.approx(0.4 + 0.02 * w, rel=1e-12)


# --- prepare and update ------------------------------------------------------------------

def test_prepare_step_length_is_dt_first_then_the_time_since_the_last_call_within_a_quarter_and_four_periods():
    c = LQR(rig(), 0.02, int_mm_s=0.0)
    hs = [c.prepare(t, Reference())[0] for t in (1.0, 1.03, 1.031, 1.2, 1.205, 1.285)]
    assert hs[0] == 0.02
    assert hs[1] == pytest.approx(0.03, **TOL)
    assert hs[2] == 0.005  # 1 ms -> a quarter period
    assert hs[3] == 0.08  # 169 ms -> four periods
    assert hs[4] == pytest.approx(0.005, **TOL)
    assert hs[5] == pytest.approx(0.08, **TOL)
    assert c.t_prev == 1.285


def test_prepare_adds_the_rolling_resistance_along_the_reference_velocity():
    r = rig(ball=BallConfig(rolling_resistance=0.01))
    c = LQR(r, 0.02, int_mm_s=0.0, rolling_ff=2.0)
    h, acc, jerk, snap = c.prepare(0.0, Reference(vx=0.3, vy=-0.4, ax=0.1, ay=0.2))
    drag = 2.0 * 0.01 * KG
    assert acc == (pytest.approx(0.1 + drag * 0.6, **TOL), pytest.approx(0.2 - drag * 0.8, **TOL))
    assert h == 0.02 and jerk == (0.0, 0.0) and snap == (0.0, 0.0)
    # at rest (1 mm/s exactly counts as rest) or with the term off: the reference's own acceleration
    assert c.prepare(0.02, Reference(vx=0.001, ax=0.1, ay=0.2))[1] == (0.1, 0.2)
    off = LQR(r, 0.02, int_mm_s=0.0, rolling_ff=0.0)
    assert off.prepare(0.0, Reference(vx=0.3, vy=-0.4, ax=0.1, ay=0.2))[1] == (0.1, 0.2)
    default = LQR(r, 0.02, int_mm_s=0.0)  # rolling_ff 1
    acc = default.prepare(0.0, Reference(vx=-0.3, vy=0.4))[1]
    assert acc == (pytest.approx(-0.01 * KG * 0.6, **TOL), pytest.approx(0.01 * KG * 0.8, **TOL))


def test_prepare_returns_the_reference_derivatives():
    c = LQR(rig(), 0.02, int_mm_s=0.0, rolling_ff=0.0)
    for t, (ax, ay) in ((0.0, (0.0, 0.0)), (0.02, (0.001, -0.002)), (0.04, (0.004, -0.008))):
        out = c.prepare(t, Reference(ax=ax, ay=ay))
    # a = 0, 1, 4 (x 1e-3) at 0, 20, 40 ms: a = 2.5 t^2 (x -2 on y): jerk 5 t = 0.2, snap 5
    assert out[2] == (pytest.approx(0.2, rel=1e-9), pytest.approx(-0.4, rel=1e-9))
    assert out[3] == (pytest.approx(5.0, rel=1e-9), pytest.approx(-10.0, rel=1e-9))


def probe(gain, r=None, **params):
    """A one-period-delay LQR without integral whose gain reads out one error-state entry:
    from rest with ff = 1, the first step's tilt acceleration w = -K e lands in x_int[i][cd] / dt."""
    c = LQR(r or rig(), 0.02, delay_s=0.02, int_mm_s=0.0, feedforward=1.0, rolling_ff=0.0, **params)
    c.K = np.array(gain, dtype=float)
    c.c_max = c.cd_max = c.w_max = 1e3
    return c


def w_of(c):
    return c.x_int[0][3] / c.dt, c.x_int[1][3] / c.dt


def test_update_feeds_each_axis_its_own_position_velocity_and_acceleration_errors():
    state = BallState(0.03, -0.02, 0.1, 0.05)
    ref = Reference(0.01, 0.005, 0.04, -0.03, 0.2, -0.3)
    for gain, expected in (([1.0, 0.0, 0.0, 0.0], (-0.02, 0.025)),  # -(p - r)
                           ([0.0, 1.0, 0.0, 0.0], (-0.06, -0.08)),  # -(v - r_v)
                           ([0.0, 0.0, 1.0, 0.0], (0.2, -0.3))):  # -(0 - r_a)
        c = probe(gain)
        out = c.update(0.0, state, ref)
        assert w_of(c) == (pytest.approx(expected[0], rel=1e-12), pytest.approx(expected[1], rel=1e-12))
        cx, cy = 0.5 * 0.02 * 0.02 * expected[0], 0.5 * 0.02 * 0.02 * expected[1]
        pitch = math.asin(cx / KG)
        roll = math.asin(-cy / (KG * math.cos(pitch)))
        assert out == TiltCommand(pytest.approx(roll, rel=1e-12), pytest.approx(pitch, rel=1e-12))


def test_update_feeds_each_axis_its_own_reference_snap():
    c = probe([0.0, 0.0, 0.0, 0.0])  # w = r_s: the snap lands in cd on the third step
    for t in (0.0, 0.02, 0.04):
        c.update(t, BallState(0.0, 0.0), Reference(ax=2.5 * t * t, ay=-5.0 * t * t))
    assert w_of(c) == (pytest.approx(5.0, rel=1e-9), pytest.approx(-10.0, rel=1e-9))


def test_update_without_a_ball_holds_as_if_it_sat_on_the_reference():
    state = BallState(0.05, 0.05, 0.3, 0.3, valid=False, ax_bias=0.5, ay_bias=0.5)
    ref = Reference(0.01, 0.005, 0.04, -0.03, 0.2, -0.3)
    for gain, expected in (([1.0, 0.0, 0.0, 0.0], (0.0, 0.0)), ([0.0, 1.0, 0.0, 0.0], (0.0, 0.0)),
                           ([0.0, 0.0, 1.0, 0.0], (0.2, -0.3))):  # no bias cancelled, no stiction term
        c = probe(gain, stiction_ff=2.0)
        c.update(0.0, state, ref)
        assert w_of(c) == (pytest.approx(expected[0], abs=1e-15), pytest.approx(expected[1], abs=1e-15))
        assert c.hold_distance == math.inf


def test_update_cancels_the_estimated_bias_within_its_band():
    ref = Reference(0.01, 0.0)
    c = probe([0.0, 0.0, 1.0, 0.0])  # band 0: everywhere
    c.update(0.0, BallState(0.2, 0.1, ax_bias=0.3, ay_bias=-0.1), ref)
    assert w_of(c) == (pytest.approx(-0.3, **TOL), pytest.approx(0.1, **TOL))
    for x, y, cancelled in ((0.02, 0.0, True), (0.0201, 0.0, False), (0.0, 0.0, True), (-0.0001, 0.0, False),
                            (0.01, 0.0101, False), (0.01, -0.0099, True)):
        c = probe([0.0, 0.0, 1.0, 0.0], bias_band_mm=10.0)  # 10 mm round the real reference
        c.update(0.0, BallState(x, y, ax_bias=0.3, ay_bias=-0.1), ref)
        assert w_of(c) == ((pytest.approx(-0.3, **TOL), pytest.approx(0.1, **TOL)) if cancelled
                           else (0.0, 0.0)), (x, y)


def test_update_stiction_breakaway_toward_a_resting_setpoint():
    r = rig(ball=BallConfig(rolling_resistance=0.01))
    drag = 2.0 * 0.01 * KG
    ref = Reference(0.01, -0.02)
    cases = [
        # (ball x, y, vx, vy, params, expected acceleration)
        ((0.016, -0.012, 0.0, 0.0), {}, (-drag * 0.6, -drag * 0.8)),  # 10 mm out: full, toward the setpoint
        ((0.0106, -0.0192, 0.0, 0.0), {}, (-drag * 0.3, -drag * 0.4)),  # 1 mm: scaled by 1 / 2 mm
        ((0.0106, -0.0192, 0.003, 0.004), {"stiction_speed_mm_s": 10.0}, (-drag * 0.15, -drag * 0.2)),  # half
        ((0.0106, -0.0192, 0.006, 0.008), {"stiction_speed_mm_s": 10.0}, (0.0, 0.0)),  # at the gate
        ((0.0106, -0.0192, 0.03, 0.04), {"stiction_speed_mm_s": 10.0}, (0.0, 0.0)),  # beyond it
        ((0.0106, -0.0192, 0.03, 0.04), {}, (-drag * 0.3, -drag * 0.4)),  # no gate: always
        ((0.016, -0.012, 0.0, 0.0), {"stiction_band_mm": 20.0}, (-drag * 0.3, -drag * 0.4)),  # a wider band
        ((0.01, -0.0202, 0.0, 0.0), {}, (0.0, drag * 0.1)),  # 0.2 mm below: pushed up
    ]
    for (x, y, vx, vy), params, expected in cases:
        c = probe([0.0, 0.0, 1.0, 0.0], r=r, stiction_ff=2.0, **params)
        c.update(0.0, BallState(x, y, vx, vy), ref)
        assert w_of(c) == (pytest.approx(expected[0], rel=1e-6, abs=1e-15),
                           pytest.approx(expected[1], rel=1e-6, abs=1e-15)), (x, y, params)
    # a weight of 1, and a resting reference with an acceleration of its own on each axis
    c = probe([0.0, 0.0, 1.0, 0.0], r=r, stiction_ff=1.0)
    c.update(0.0, BallState(0.016, -0.012), Reference(0.01, -0.02, ax=0.1, ay=-0.2))
    assert w_of(c) == (pytest.approx(0.1 - 0.5 * drag * 0.6, rel=1e-12), pytest.approx(-0.2 - 0.5 * drag * 0.8, rel=1e-12))


def test_update_stiction_is_off_near_a_moving_reference_inside_its_dead_zone_or_by_default():
    r = rig(ball=BallConfig(rolling_resistance=0.01))
    for ref, ball, params in ((Reference(0.01, -0.02, vx=0.001), BallState(0.016, -0.012), {"stiction_ff": 2.0}),
                              (Reference(0.01, -0.02, vy=-0.3), BallState(0.016, -0.012), {"stiction_ff": 2.0}),
                              (Reference(), BallState(1e-6, 0.0), {"stiction_ff": 2.0}),  # 1 um exactly
                              (Reference(0.01, -0.02), BallState(0.016, -0.012), {})):
        c = probe([0.0, 0.0, 1.0, 0.0], r=r, **params)
        c.update(0.0, ball, ref)
        assert w_of(c) == (0.0, 0.0), (ref, ball, params)
    c = probe([0.0, 0.0, 1.0, 0.0], r=r, stiction_ff=2.0)
    c.update(0.0, BallState(1.0001e-6, 0.0), Reference())  # just beyond the dead zone: by 1 / 2 mm
    assert w_of(c) == (pytest.approx(-2.0 * 0.01 * KG * 1.0001e-6 / 0.002, rel=1e-9), 0.0)


def test_update_holding_distance_is_to_a_resting_real_reference_unless_asked_for_a_moving_one():
    c = LQR(rig(), 0.02, int_mm_s=0.0)
    ball = BallState(0.013, 0.024, 0.1, 0.0)
    c.update(0.0, ball, Reference(0.01, 0.02, vx=0.0009))
    assert c.hold_distance == pytest.approx(0.005, **TOL)
    c.update(0.02, ball, Reference(0.01, 0.02, vx=0.001))  # moving (1 mm/s counts)
    assert c.hold_distance == math.inf
    c.update(0.04, ball, Reference(0.01, 0.02, vy=-0.2))  # moving along y only
    assert c.hold_distance == math.inf
    both = LQR(rig(), 0.02, int_mm_s=0.0, hold_on_moving_ref=1.0)
    both.update(0.0, ball, Reference(0.01, 0.02, vy=0.5))
    assert both.hold_distance == pytest.approx(0.005, **TOL)
    both.update(0.02, BallState(0.0, 0.0, valid=False), Reference(0.01, 0.02))
    assert both.hold_distance == math.inf


def test_update_clips_a_diagonal_command_to_the_rigs_tilt_limit():
    c = LQR(rig(), 0.02, delay_s=0.02, int_mm_s=0.0)
    c.K = np.zeros(4)
    for i, sign in ((0, 1.0), (1, -1.0)):
        c.x_int[i] = np.array([0.0, 0.0, sign * c.c_max, 0.0])
    out = c.update(0.0, BallState(0.0, 0.0), Reference())
    pitch = math.radians(10.0)  # asin(c_max / kg)
    roll = math.asin(math.sin(pitch) / math.cos(pitch))
    scale = math.radians(10.0) / math.hypot(roll, pitch)
    assert out.roll == pytest.approx(roll * scale, **TOL) and out.pitch == pytest.approx(pitch * scale, **TOL)
    assert math.hypot(out.roll, out.pitch) == pytest.approx(math.radians(10.0), **TOL)


class Shifted(LQR):
    """The governor's hook: a fixed shift of the position reference."""

    def reference_offset(self, state, ref, acc, jerk, snap):
        return 0.003, -0.004


def test_update_hands_the_shifted_reference_to_the_loop_and_the_stiction_but_not_to_the_bias_or_hold():
    r = rig(ball=BallConfig(rolling_resistance=0.01))
    ball = BallState(0.011, -0.02)
    ref = Reference(0.01, -0.02)
    c = Shifted(r, 0.02, delay_s=0.02, int_mm_s=0.0, feedforward=1.0, rolling_ff=0.0)
    c.K = np.array([1.0, 0.0, 0.0, 0.0])
    c.c_max = c.cd_max = c.w_max = 1e3
    c.update(0.0, ball, ref)
    assert w_of(c) == (pytest.approx(-(0.011 - 0.013), **TOL), pytest.approx(-(-0.02 + 0.024), **TOL))
    assert c.hold_distance == pytest.approx(0.001, **TOL)  # to the real reference
    # stiction toward the shifted reference: (0.011, -0.02) - (0.013, -0.024) = (-2, 4) mm
    c = Shifted(r, 0.02, delay_s=0.02, int_mm_s=0.0, feedforward=1.0, rolling_ff=0.0, stiction_ff=2.0,
                bias_band_mm=1.0)
    c.K = np.array([0.0, 0.0, 1.0, 0.0])
    c.c_max = c.cd_max = c.w_max = 1e3
    c.update(0.0, BallState(0.011, -0.02, ax_bias=0.3, ay_bias=-0.1), ref)
    drag = 2.0 * 0.01 * KG
    d = math.hypot(0.002, 0.004)
    # the bias band is round the real reference (1 mm away: inside), not the shifted one (4.5 mm)
    assert w_of(c) == (pytest.approx(drag * 0.002 / d - 0.3, rel=1e-9), pytest.approx(-drag * 0.004 / d + 0.1, rel=1e-9))
    # without a ball the shift is not asked for
    c = Shifted(r, 0.02, delay_s=0.02, int_mm_s=0.0, feedforward=1.0, rolling_ff=0.0)
    c.K = np.array([1.0, 0.0, 0.0, 0.0])
    c.update(0.0, BallState(0.0, 0.0, valid=False), ref)
    assert w_of(c) == (0.0, 0.0)


def test_reference_offset_of_the_plain_lqr_is_none():
    c = LQR(rig(), 0.02, int_mm_s=0.0)
    assert c.reference_offset(BallState(0.1, 0.1), Reference(), (1.0, 1.0), (1.0, 1.0), (1.0, 1.0)) == (0.0, 0.0)


# --- what it asks of the estimator, and its description ----------------------------------

def test_estimator_options_are_the_tuned_table_and_former_param_names_map_onto_it():
    r = rig()
    expected = {"process_accel": 0.6, "bias_accel": 0.0, "init_bias": 0.05, "measured_level_drift": 0.001,
                "rolling_drag": 0.0, "bias_process_accel": 0.0, "latency_extra_ms": 0.0}
    assert LQR(r, 0.02, int_mm_s=0.0).estimator_options() == expected
    with pytest.warns(FutureWarning, match="'bias_drift' is the estimator's 'bias_accel' now"):
        c = LQR(r, 0.02, int_mm_s=0.0, process_accel=1.5, bias_drift=0.02, init_bias=0.3)
    assert c.estimator_options() == {**expected, "process_accel": 1.5, "bias_accel": 0.02, "init_bias": 0.3}
    assert "bias_drift" not in c.p and "process_accel" not in c.p
    with pytest.warns(FutureWarning, match="rolling_drag"):
        c = LQR(r, 0.02, int_mm_s=0.0, rolling_model=1.5)  # the rolling resistance, as a multiple of the rig's
    assert c.estimator_options()["rolling_drag"] == 1.5


def test_latency_extra_ms_moves_the_estimators_horizon_and_never_below_zero():
    from ballplate.control.estimator import KalmanEstimator

    r = rig()
    base = 1.3 / 60.0
    assert KalmanEstimator(r, 0.02, latency_extra_ms=12.0).latency_s == pytest.approx(base + 0.012, **TOL)
    assert KalmanEstimator(r, 0.02, latency_extra_ms=-50.0).latency_s == 0.0  # 21.7 ms - 50 ms
    assert KalmanEstimator(r, 0.02, latency_extra_ms=-20.0).latency_s == pytest.approx(base - 0.02, **TOL)
    assert KalmanEstimator(r, 0.02, latency_s=0.0, latency_extra_ms=12.0).latency_s == 0.0  # an explicit one


def test_describe_names_the_parameters_the_delay_and_the_gain():
    c = LQR(rig(), 0.02, delay_s=0.06, int_mm_s=0.0, pos_mm=8.0)
    d = c.describe()
    assert d["name"] == "lqr" and d["pos_mm"] == 8.0 and d["delay_steps"] == 3
    assert set(d) == {"name", "delay_steps", "gain", "estimator", *(p.name for p in LQR.params)}
    assert d["estimator"] == c.estimator_options()  # the filter's tuned values, apart from the controller's
    assert d["gain"] == [float(k) for k in c.K] and len(d["gain"]) == 6
    assert all(type(k) is float for k in d["gain"])
