"""The two PID controllers, one step and a few steps at a time, against their formulas.

``pid`` (ballplate/control/controllers/pid.py): the acceleration
a = kp (b r - x) + ki I + kd D + ff r_acc, D = c r_vel - v (first-order filtered with
alpha = dt / (tau_d + dt) when tau_d > 0), turned into a tilt by the rolling-ball model
(pitch = asin(a_x / kg), roll = asin(-a_y / (kg cos pitch)), kg = 9.81 * 5/7 for the solid
ball), clipped to the tilt limit along its direction, then moved toward by at most
rate * dt per axis; the integrator gains dt (e + kaw * sat / ki) per step, where sat is the
acceleration the limits removed and e = r - x only within the integral zone.

``pid-paper`` (ballplate/control/controllers/pid_paper.py): the sketch's PID on the error in
mm, its integral clamp, derivative over the measured time between frames (none on the first
frame), output in moveTo units, tilt_deg = out * 7 / (5 * 9.81), pitch from -out_x, roll from
+out_y, and a level plate for a frame without a ball.

Every controller is built inside its test; the expected values are hand-computed literals or
the formulas above written out here.
"""

import math

import pytest

from ballplate.control.controllers.pid import PID
from ballplate.control.controllers.pid_paper import PaperPID
from ballplate.core.config import LoopConfig, load_rig
from ballplate.core.types import BallState, Reference, TiltCommand

pytestmark = pytest.mark.exact

KG = 9.81 * 5.0 / 7.0  # a solid ball's acceleration per sin(tilt), m/s^2
MOVE_TO_DEG = 7.0 / (5.0 * 9.81)  # the sketch's moveTo unit, deg
TOL = dict(rel=1e-12, abs=1e-15)


def solid_rig(**loop):
    rig = load_rig()
    assert not rig.ball.hollow  # KG above is the solid ball's
    return rig.replace(loop=LoopConfig(**loop)) if loop else rig


def model_tilt(ax, ay):
    """(roll, pitch) giving the ball the acceleration (ax, ay), inside asin's range."""
    pitch = math.asin(ax / KG)
    return math.asin(-ay / (KG * math.cos(pitch))), pitch


def pid(dt=0.02, rig=None, **params):
    return PID(rig or solid_rig(), dt, **params)


# --- pid: the unsaturated law ------------------------------------------------------------

def test_pid_one_and_two_steps_are_the_weighted_law_plus_the_integral_of_the_unweighted_error():
    c = pid(kp=7.0, ki=2.0, kd=4.0, b=0.5, c=0.25, feedforward=0.5, i_zone_mm=0.0)
    state = BallState(0.02, -0.01, 0.05, -0.03)
    ref = Reference(0.01, 0.02, 0.1, 0.2, 0.3, -0.2)
    # by hand: ax = 7 (0.5*0.01 - 0.02) + 4 (0.25*0.1 - 0.05) + 0.5*0.3 = -0.055
    #          ay = 7 (0.5*0.02 + 0.01) + 4 (0.25*0.2 + 0.03) - 0.5*0.2 = 0.36
    out = c.update(0.0, state, ref)
    roll, pitch = model_tilt(-0.055, 0.36)
    assert (out.roll, out.pitch) == (pytest.approx(roll, **TOL), pytest.approx(pitch, **TOL))
    # integral of r - x (no setpoint weight): 0.02 * (-0.01), 0.02 * 0.03
    assert c.integral == [pytest.approx(-0.0002, **TOL), pytest.approx(0.0006, **TOL)]
    out = c.update(0.02, state, ref)
    roll, pitch = model_tilt(-0.055 + 2.0 * -0.0002, 0.36 + 2.0 * 0.0006)
    assert (out.roll, out.pitch) == (pytest.approx(roll, **TOL), pytest.approx(pitch, **TOL))
    assert c.integral == [pytest.approx(-0.0004, **TOL), pytest.approx(0.0012, **TOL)]
    assert c.last == out


def test_pid_derivative_filter_is_first_order_with_alpha_dt_over_tau_plus_dt():
    dt, tau = 0.02, 0.05
    alpha = dt / (tau + dt)  # 2/7
    vels = [(0.1, -0.05), (0.1, 0.3), (-0.2, 0.0)]
    c = pid(dt=dt, kp=0.0, ki=0.0, kd=4.0, feedforward=0.0, tau_d=tau)
    for k, (vx, vy) in enumerate(vels):
        out = c.update(k * dt, BallState(0.0, 0.0, vx, vy), Reference())
        # closed form from a zero start: f_k = sum_j alpha (1 - alpha)^(k - j) (-v_j)
        fx = sum(alpha * (1 - alpha) ** (k - j) * -v[0] for j, v in enumerate(vels[:k + 1]))
        fy = sum(alpha * (1 - alpha) ** (k - j) * -v[1] for j, v in enumerate(vels[:k + 1]))
        assert c.dfilt == [pytest.approx(fx, **TOL), pytest.approx(fy, **TOL)]
        roll, pitch = model_tilt(4.0 * fx, 4.0 * fy)
        assert (out.roll, out.pitch) == (pytest.approx(roll, **TOL), pytest.approx(pitch, **TOL))
    c.reset()
    assert c.dfilt == [0.0, 0.0] and c.integral == [0.0, 0.0] and c.last == TiltCommand(0.0, 0.0)
    out = c.update(0.0, BallState(0.0, 0.0, 0.1, -0.05), Reference())
    roll, pitch = model_tilt(4.0 * alpha * -0.1, 4.0 * alpha * 0.05)
    assert (out.roll, out.pitch) == (pytest.approx(roll, **TOL), pytest.approx(pitch, **TOL))


def test_pid_unfiltered_derivative_has_no_memory_a_non_finite_velocity_is_forgotten_next_frame():
    dt = 1.0 / 60.0
    c = pid(dt=dt, kp=0.0, ki=0.0, kd=4.0, feedforward=0.0)  # tau_d = 0: D = c r_vel - v, no state
    out = c.update(0.0, BallState(0.0, 0.0, math.inf, 0.0), Reference())
    # asin saturates at -90 deg, the 10 deg clip and then the 400 deg/s rate limit bring it to -400/60 deg
    assert out.pitch == pytest.approx(-math.radians(400.0) * dt, **TOL)
    assert out.roll == 0.0
    out = c.update(dt, BallState(0.0, 0.0, 0.05, 0.0), Reference())
    assert out.pitch == pytest.approx(math.asin(-0.2 / KG), rel=1e-12)
    assert out.roll == 0.0


# --- pid: limits -------------------------------------------------------------------------

@pytest.mark.parametrize("limit_deg, params, loop", [
    (0.5, {"max_tilt_deg": 0.5}, {}),  # the controller's own limit, below one degree
    (2.0, {}, {"max_tilt_deg": 2.0}),  # 0: the rig's loop limit
], ids=["own", "rig"])
def test_pid_tilt_limit_scales_the_command_along_its_direction(limit_deg, params, loop):
    c = pid(rig=solid_rig(**loop), kp=10.0, ki=0.0, kd=0.0, feedforward=0.0, i_zone_mm=0.0, **params)
    out = c.update(0.0, BallState(-0.04, 0.02), Reference())
    roll, pitch = model_tilt(0.4, -0.2)  # about 1.6 and 3.3 deg: above the limit
    scale = math.radians(limit_deg) / math.hypot(roll, pitch)
    assert scale < 1.0
    assert (out.roll, out.pitch) == (pytest.approx(roll * scale, **TOL), pytest.approx(pitch * scale, **TOL))


@pytest.mark.parametrize("dt, params, loop", [
    (0.01, {"max_rate_deg_s": 100.0}, {}),  # the controller's own rate: 1 deg per 10 ms period
    (0.02, {}, {"max_tilt_rate_deg_s": 50.0}),  # 0: the rig's loop rate, 1 deg per 20 ms period
], ids=["own", "rig"])
def test_pid_rate_limit_moves_each_axis_at_most_rate_times_dt_per_period(dt, params, loop):
    c = pid(dt=dt, rig=solid_rig(**loop), kp=10.0, ki=0.0, kd=0.0, feedforward=0.0, i_zone_mm=0.0,
            **params)
    roll, pitch = model_tilt(0.4, -0.2)  # about 1.64 and 3.27 deg, inside the 10 deg limit
    step = math.radians(1.0)
    for k in range(1, 6):
        out = c.update(k * dt, BallState(-0.04, 0.02), Reference())
        assert out.roll == pytest.approx(min(roll, k * step), **TOL)
        assert out.pitch == pytest.approx(min(pitch, k * step), **TOL)
    assert (out.roll, out.pitch) == (pytest.approx(roll, **TOL), pytest.approx(pitch, **TOL))


def saturating_step(ki, kaw):
    """One step whose command is clipped at 10 deg and then rate limited on pitch; (controller, out,
    expected out, the command before the limits)."""
    dt = 0.02
    c = pid(dt=dt, kp=60.0, ki=ki, kd=0.0, feedforward=0.0, kaw=kaw, i_zone_mm=0.0)
    out = c.update(0.0, BallState(0.05, -0.03), Reference())
    roll, pitch = model_tilt(-3.0, 1.8)  # about -16.5 and -25.4 deg
    scale = math.radians(10.0) / math.hypot(roll, pitch)
    step = math.radians(400.0) * dt  # 8 deg
    want = (max(-step, roll * scale), max(-step, pitch * scale))
    assert roll * scale > -step and pitch * scale < -step  # roll only clipped, pitch rate limited too
    return c, out, want, (roll, pitch)


def test_pid_back_calculation_bleeds_the_integrator_by_the_acceleration_the_limits_removed():
    c, out, want, cmd = saturating_step(ki=0.5, kaw=1.5)
    assert (out.roll, out.pitch) == (pytest.approx(want[0], **TOL), pytest.approx(want[1], **TOL))
    removed_x = KG * (math.sin(want[1]) - math.sin(cmd[1]))  # x: +kg sin(pitch)
    removed_y = -KG * (math.sin(want[0]) - math.sin(cmd[0]))  # y: -kg sin(roll)
    assert removed_x > 0 and removed_y < 0
    e = (0.0 - 0.05, 0.0 + 0.03)
    assert c.integral == [pytest.approx(0.02 * (e[0] + 1.5 * removed_x / 0.5), rel=1e-12),
                          pytest.approx(0.02 * (e[1] + 1.5 * removed_y / 0.5), rel=1e-12)]


def test_pid_without_integral_gain_integrates_the_error_only_and_does_not_divide_by_zero():
    c, out, want, _ = saturating_step(ki=0.0, kaw=1.5)
    assert (out.roll, out.pitch) == (pytest.approx(want[0], **TOL), pytest.approx(want[1], **TOL))
    assert c.integral == [pytest.approx(0.02 * -0.05, **TOL), pytest.approx(0.02 * 0.03, **TOL)]


# --- pid: the integral zone --------------------------------------------------------------

@pytest.mark.parametrize("zone_mm, ref, ball, inside", [
    (10.0, (0.05, -0.04), (0.052, -0.043), True),  # 3.6 mm from an off-centre reference
    (10.0, (0.0, 0.0), (0.009995, 0.0), True),  # 9.995 mm: just inside
    (10.0, (0.0, 0.0), (0.01, 0.0), False),  # exactly on the edge: "within" is strict
    (10.0, (0.0, 0.0), (0.0, 0.0105), False),  # 10.5 mm along y
    (10.0, (0.02, 0.03), (0.02, 0.0195), False),  # 10.5 mm from an off-centre reference
    (0.0, (0.0, 0.0), (0.1, -0.05), True),  # zone 0: always
], ids=["off-centre", "just-inside", "edge", "outside-y", "outside-off-centre", "zone-0"])
def test_pid_integrates_only_within_the_zone_around_the_reference(zone_mm, ref, ball, inside):
    dt = 0.02
    c = pid(dt=dt, kp=1.0, ki=2.0, kd=0.0, feedforward=0.0, i_zone_mm=zone_mm)
    out = c.update(0.0, BallState(*ball), Reference(*ref))
    roll, pitch = model_tilt(ref[0] - ball[0], ref[1] - ball[1])  # unsaturated: nothing to bleed
    assert (out.roll, out.pitch) == (pytest.approx(roll, **TOL), pytest.approx(pitch, **TOL))
    if inside:
        assert c.integral == [pytest.approx(dt * (ref[0] - ball[0]), **TOL),
                              pytest.approx(dt * (ref[1] - ball[1]), **TOL)]
    else:
        assert c.integral == [0.0, 0.0]


# --- pid: no ball ------------------------------------------------------------------------

def test_pid_invalid_state_holds_the_last_command_and_all_state():
    c = pid(kp=7.0, ki=2.0, kd=4.0, tau_d=0.05, i_zone_mm=0.0)
    assert c.update(0.0, BallState(0.0, 0.0, valid=False), Reference()) == TiltCommand(0.0, 0.0)
    first = c.update(0.02, BallState(0.01, -0.02, 0.1, 0.05), Reference())
    held = (list(c.integral), list(c.dfilt))
    assert first != TiltCommand(0.0, 0.0)
    assert c.update(0.04, BallState(0.3, 0.3, 1.0, 1.0, valid=False), Reference(0.1, 0.1)) == first
    assert (c.integral, c.dfilt, c.last) == (held[0], held[1], first)


# --- pid-paper ---------------------------------------------------------------------------

def paper_tilt(out_x, out_y):
    """TiltCommand for the sketch's outputs: moveTo(-out_x, -out_y) in our frame, y mirrored."""
    return math.radians(out_y * MOVE_TO_DEG), math.radians(-out_x * MOVE_TO_DEG)


def approx_tilt(out, roll, pitch):
    return (out.roll, out.pitch) == (pytest.approx(roll, **TOL), pytest.approx(pitch, **TOL))


def test_paper_first_frame_is_proportional_only_in_mm_and_moveto_units():
    c = PaperPID(load_rig(), 1.0 / 60.0)
    out = c.update(5.0, BallState(0.012, -0.007, 9.0, 9.0), Reference(0.002, 0.003))
    # errors 10 mm and -10 mm; no time yet, so no integral and no derivative
    assert approx_tilt(out, *paper_tilt(0.072 * 10.0, 0.072 * -10.0))
    assert c.integral == [0.0, 0.0]
    assert c.prev_error == [pytest.approx(10.0, **TOL), pytest.approx(-10.0, **TOL)]
    assert c.prev_t == 5.0


def test_paper_next_frames_add_the_integral_and_the_derivative_over_the_measured_time():
    kp, ki, kd = 0.072, 0.0025, 0.07
    c = PaperPID(load_rig(), 1.0 / 60.0)
    frames = [(1.00, 0.010, -0.004), (1.02, 0.006, -0.001), (1.05, -0.003, 0.002)]
    errors = [(x * 1000.0, y * 1000.0) for _, x, y in frames]  # mm: the reference is the centre
    integral = [0.0, 0.0]
    for k, (t, x, y) in enumerate(frames):
        out = c.update(t, BallState(x, y), Reference())
        dt = t - frames[k - 1][0] if k else 0.0
        outs = []
        for i in range(2):
            integral[i] += errors[k][i] * dt
            deriv = (errors[k][i] - errors[k - 1][i]) / dt if k else 0.0
            outs.append(kp * errors[k][i] + ki * integral[i] + kd * deriv)
        assert c.integral == [pytest.approx(integral[0], **TOL), pytest.approx(integral[1], **TOL)]
        assert approx_tilt(out, *paper_tilt(*outs))
    # by hand for the last frame's x: integral 6*0.02 - 3*0.03 = 0.03 mm s, derivative -9/0.03 = -300 mm/s
    assert integral[0] == pytest.approx(0.03, rel=1e-12)
    assert c.out[0] == pytest.approx(0.072 * -3.0 + 0.0025 * 0.03 + 0.07 * -300.0, rel=1e-12)


def test_paper_repeated_or_backward_timestamp_gives_no_derivative():
    c = PaperPID(load_rig(), 1.0 / 60.0, ki=0.0)
    c.update(2.0, BallState(0.01, 0.0), Reference())
    out = c.update(2.0, BallState(0.02, -0.01), Reference())  # same time: dt = 0
    assert approx_tilt(out, *paper_tilt(0.072 * 20.0, 0.072 * -10.0))
    out = c.update(1.5, BallState(0.005, 0.004), Reference())  # clock stepped back: dt < 0
    assert approx_tilt(out, *paper_tilt(0.072 * 5.0, 0.072 * 4.0))


def test_paper_integral_is_clamped_both_ways():
    c = PaperPID(load_rig(), 1.0 / 60.0, kp=0.0, kd=0.0, ki=1.0, integral_limit=5.0)
    c.update(0.0, BallState(0.0, 0.0), Reference())
    out = c.update(1.0, BallState(0.003, -0.004), Reference())  # +3, -4 mm s: inside
    assert c.integral == [pytest.approx(3.0, **TOL), pytest.approx(-4.0, **TOL)]
    out = c.update(2.0, BallState(0.003, -0.004), Reference())  # +6, -8: clamped to +-5
    assert c.integral == [5.0, -5.0]
    assert approx_tilt(out, *paper_tilt(5.0, -5.0))
    c.update(3.0, BallState(-0.002, 0.001), Reference())  # back off the clamp at once
    assert c.integral == [pytest.approx(3.0, **TOL), pytest.approx(-4.0, **TOL)]


def test_paper_frame_without_ball_commands_level_and_leaves_the_pid_untouched():
    c = PaperPID(load_rig(), 1.0 / 60.0)
    c.update(1.0, BallState(0.01, 0.02), Reference())
    first = c.update(1.02, BallState(0.012, 0.018), Reference())
    assert first != TiltCommand(0.0, 0.0)
    held = (list(c.integral), list(c.prev_error), c.prev_t)
    none = c.update(1.04, BallState(0.0, 0.0, valid=False), Reference())
    assert none == TiltCommand(0.0, 0.0)
    assert (c.integral, c.prev_error, c.prev_t) == held
    # the next frame's dt runs from the last frame with a ball: 0.04 s
    out = c.update(1.06, BallState(0.014, 0.02), Reference())
    ex, ey = 14.0, 20.0
    ix, iy = held[0][0] + ex * 0.04, held[0][1] + ey * 0.04
    dx, dy = (ex - 12.0) / 0.04, (ey - 18.0) / 0.04
    assert approx_tilt(out, *paper_tilt(0.072 * ex + 0.0025 * ix + 0.07 * dx,
                                        0.072 * ey + 0.0025 * iy + 0.07 * dy))
