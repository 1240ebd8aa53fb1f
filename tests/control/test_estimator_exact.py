"""The Kalman estimator's arithmetic against independent matrix computations.

The filter does its covariance algebra in plain floats for speed; these tests
redo each step with numpy matrices (F P F^T + Q, the least-squares line of a
re-lock, the first sighting's prior) and demand the same numbers, so a wrong
coefficient anywhere is a failure, not a slightly worse estimate.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from ballplate.control.estimator import KalmanEstimator, default_meas_noise
from ballplate.core.config import G, load_rig
from ballplate.core.errors import ControllerError
from ballplate.core.types import TiltCommand

pytestmark = pytest.mark.exact

LEVEL = TiltCommand(0.0, 0.0)


@pytest.fixture
def rig():
    return load_rig("default")


def _full(p6):
    a, b, c, d, e, f = p6
    return np.array([[a, b, c], [b, d, e], [c, e, f]])


def _continuous_q(q, qb, h):
    """Process noise of white acceleration (density q) and a random-walk bias (density qb) over h,
    by numerical integration of Phi(s) G W G^T Phi(s)^T (independent of the closed form)."""
    s = np.linspace(0.0, h, 4001)
    w = np.full(s.size, s[1] - s[0])
    w[[0, -1]] *= 0.5  # the trapezoid rule
    # Phi(s) applied to the noise inputs: velocity (white acceleration) and bias (random walk)
    accel = np.stack([s, np.ones_like(s), np.zeros_like(s)])
    bias = np.stack([0.5 * s * s, s, np.ones_like(s)])
    return q * (accel * w) @ accel.T + qb * (bias * w) @ bias.T


@pytest.mark.parametrize("h", [0.004, 1 / 60, 0.05])
def test_covariance_propagation_is_F_P_Ft_plus_the_integrated_noise(rig, h):
    est = KalmanEstimator(rig, 1 / 60, process_accel=0.7, bias_accel=0.9)
    rng = np.random.default_rng(3)
    m = rng.normal(size=(3, 3))
    P0 = m @ m.T * 1e-3 + np.eye(3) * 1e-4
    est.P = [P0[0, 0], P0[0, 1], P0[0, 2], P0[1, 1], P0[1, 2], P0[2, 2]]
    est._propagate_cov(h)
    F = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    want = F @ P0 @ F.T + _continuous_q(0.7 ** 2 / 60, 0.9 ** 2, h)
    assert _full(est.P) == pytest.approx(want, rel=1e-6, abs=1e-15)


def test_process_noise_density_is_the_per_period_sigma_squared_times_the_period(rig):
    est = KalmanEstimator(rig, 0.02, process_accel=0.5)
    assert est.q == pytest.approx(0.5 ** 2 * 0.02, rel=1e-12)
    est.P = [0.0] * 6
    est._propagate_cov(0.1)
    assert est.P[3] == pytest.approx(0.5 ** 2 * 0.02 * 0.1, rel=1e-12)  # velocity variance grows by q h


def test_a_zero_step_leaves_the_covariance_alone(rig):
    est = KalmanEstimator(rig, 1 / 60, bias_accel=0.5)
    est.P = [1.0, 0.1, 0.01, 2.0, 0.02, 3.0]
    est._propagate_cov(0.0)
    assert est.P == [1.0, 0.1, 0.01, 2.0, 0.02, 3.0]


def test_the_first_sighting_sets_the_prior_exactly(rig):
    est = KalmanEstimator(rig, 1 / 60, init_speed=0.3, bias_accel=0.02, init_bias=0.07, meas_noise_mm=0.8)
    assert est.position_std == 0.0 and est.last_event == "none" and est.last_d2 == 0.0
    s = est.update(0.0, (0.01, -0.02), LEVEL)
    assert est.last_event == "init"
    assert est.P == pytest.approx([0.0008 ** 2, 0.0, 0.0, 0.3 ** 2, 0.0, 0.07 ** 2], rel=1e-12, abs=0)
    assert (s.x, s.y) == pytest.approx((0.01, -0.02), abs=1e-12) and (s.vx, s.vy) == (0.0, 0.0)
    est.reset()
    assert est.P == [0.0] * 6 and not est.initialized and est.last_event == "none"
    assert (est.px, est.py, est.vx, est.vy, est.bx, est.by) == (0.0,) * 6


def test_without_a_bias_state_the_bias_prior_is_zero(rig):
    est = KalmanEstimator(rig, 1 / 60, init_bias=0.5)
    est.update(0.0, (0.0, 0.0), LEVEL)
    assert est.P[5] == 0.0 and est.P[2] == 0.0 and est.P[4] == 0.0


def test_a_measurement_update_is_the_kalman_update_of_the_matrices(rig):
    est = KalmanEstimator(rig, 1 / 60, bias_accel=0.3, meas_noise_mm=0.5)
    est.update(0.0, (0.0, 0.0), LEVEL)
    est.update(1 / 60, (0.001, -0.002), LEVEL)
    P_before = _full(est.P)
    x_before = np.array([est.px, est.vx, est.bx])
    y_before = np.array([est.py, est.vy, est.by])
    t = 2 / 60
    # predict with the matrices, then update
    h = 1 / 60
    F = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    P_pred = F @ P_before @ F.T + _continuous_q(est.q, est.qb, h)
    xp, yp = F @ x_before, F @ y_before
    z = (0.0035, -0.001)
    est.update(t, z, LEVEL)
    H = np.array([[1.0, 0.0, 0.0]])
    S = float((H @ P_pred @ H.T)[0, 0]) + est.r
    K = (P_pred @ H.T / S).ravel()
    assert est.last_d2 == pytest.approx(((z[0] - xp[0]) ** 2 + (z[1] - yp[0]) ** 2) / S, rel=1e-5)
    assert [est.px, est.vx, est.bx] == pytest.approx(xp + K * (z[0] - xp[0]), rel=1e-5, abs=1e-12)
    assert [est.py, est.vy, est.by] == pytest.approx(yp + K * (z[1] - yp[0]), rel=1e-5, abs=1e-12)
    assert _full(est.P) == pytest.approx(P_pred - np.outer(K, H @ P_pred), rel=1e-5, abs=1e-15)


def _relock_run(rig, points, max_rejects=3):
    """A ball seen at rest at the centre for half a second (the filter is sure of it), then ``points``."""
    est = KalmanEstimator(rig, 1 / 60, max_rejects=max_rejects, meas_noise_mm=0.5, bias_accel=0.2)
    for k in range(31):
        est.update(k / 60, (0.0, 0.0), LEVEL)
    assert est.last_event == "update"
    bb = est.P[5]
    events = []
    for t, x, y in points:
        est.update(t, (x, y), LEVEL)
        events.append(est.last_event)
    return est, events, bb


def test_a_relock_restarts_on_the_least_squares_line_of_the_rejected_sightings(rig):
    # three sightings far away (a push), not on a perfect line: the fit is a real regression
    pts = [(0.6, 0.050, -0.040), (0.62, 0.0531, -0.0436), (0.65, 0.0578, -0.0497)]
    est, events, bb = _relock_run(rig, pts)
    assert events == ["reject", "reject", "relock"]
    ts = np.array([p[0] for p in pts])
    xs = np.array([p[1] for p in pts])
    ys = np.array([p[2] for p in pts])
    sx, ix = np.polyfit(ts, xs, 1)
    sy, iy = np.polyfit(ts, ys, 1)
    assert (est.vx, est.vy) == pytest.approx((sx, sy), rel=1e-9)
    assert (est.px, est.py) == pytest.approx((ix + sx * 0.65, iy + sy * 0.65), rel=1e-9)
    assert est.t == 0.65 and est.last_seen == 0.65
    # the covariance of a fitted line's end point and slope, from the design matrix
    A = np.column_stack([np.ones(3), ts - 0.65])
    cov = est.r * np.linalg.inv(A.T @ A)
    span = 0.65 - 0.6
    assert est.P[0] == pytest.approx(cov[0, 0], rel=1e-9)
    assert est.P[1] == pytest.approx(cov[0, 1], rel=1e-9)
    assert est.P[3] == pytest.approx(cov[1, 1] + est.q * span, rel=1e-9)
    assert est.P[2] == 0.0 and est.P[4] == 0.0
    assert est.P[5] == pytest.approx(bb + est.qb * (0.65 - 0.5), rel=1e-3)  # the plate's bias survives a relock
    assert est.rejects == 0 and est.rejected == []


def test_a_relock_on_sightings_at_one_instant_restarts_at_the_last_one(rig):
    pts = [(0.6, 0.05, -0.04), (0.6, 0.06, -0.05)]
    est, events, _ = _relock_run(rig, pts, max_rejects=2)
    assert events == ["reject", "relock"]
    assert (est.px, est.py, est.vx, est.vy) == (0.06, -0.05, 0.0, 0.0)
    assert est.t == 0.6


def test_a_relock_after_a_single_rejection_when_the_limit_is_one(rig):
    est, events, _ = _relock_run(rig, [(0.6, 0.07, 0.02)], max_rejects=1)
    assert events == ["relock"]
    assert (est.px, est.py, est.vx, est.vy) == (0.07, 0.02, 0.0, 0.0)


def test_rejections_count_from_zero_after_every_accepted_sighting(rig):
    est = KalmanEstimator(rig, 1 / 60, max_rejects=2, meas_noise_mm=0.5)
    assert est.rejects == 0
    est.update(0.0, (0.0, 0.0), LEVEL)
    assert est.rejects == 0
    est.update(1 / 60, (0.08, 0.0), LEVEL)
    assert est.last_event == "reject" and est.rejects == 1 and est.total_rejects == 1
    est.update(2 / 60, (0.0, 0.0), LEVEL)
    assert est.last_event == "update" and est.rejects == 0
    est.update(3 / 60, (0.08, 0.0), LEVEL)
    assert est.last_event == "reject"  # one rejection again, not the second of a run


def test_default_measurement_noise_is_the_centroid_noise_and_rounding_through_the_lens(rig):
    cam = rig.camera
    want = cam.height_mm / 1000.0 / cam.focal_px * math.sqrt(cam.noise_px ** 2 + 1.0 / 12.0)
    assert default_meas_noise(rig) == pytest.approx(want, rel=1e-12)
    assert KalmanEstimator(rig, 1 / 60).describe()["meas_noise_m"] == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("mm, want", [(0.5, 0.0005), (0.0, 1e-5), (2.0, 0.002)])
def test_an_explicit_measurement_noise_is_used_as_given_floored_at_10_um(rig, mm, want):
    d = KalmanEstimator(rig, 1 / 60, meas_noise_mm=mm).describe()
    assert d["meas_noise_m"] == pytest.approx(want, rel=1e-12)
    assert d["meas_noise_mm"] == mm


def test_describe_reports_the_latency_and_every_parameter(rig):
    d = KalmanEstimator(rig, 1 / 60, latency_s=0.025, gate=9.0).describe()
    assert d["latency_s"] == 0.025 and d["gate"] == 9.0
    assert {p.name for p in KalmanEstimator.params} <= set(d)


@pytest.mark.parametrize("dt", [0.0, -0.01, math.nan, math.inf])
def test_a_bad_period_is_refused_with_its_value(rig, dt):
    with pytest.raises(ControllerError, match=r"control period must be positive, got"):
        KalmanEstimator(rig, dt)


@pytest.mark.parametrize("lat", [-0.001, math.nan, math.inf])
def test_a_bad_latency_is_refused_with_its_value(rig, lat):
    with pytest.raises(ControllerError, match=r"latency must be >= 0 s, got"):
        KalmanEstimator(rig, 1 / 60, latency_s=lat)


def test_a_zero_latency_is_accepted(rig):
    assert KalmanEstimator(rig, 1 / 60, latency_s=0.0).latency_s == 0.0


def test_an_unknown_parameter_names_itself_and_the_known_ones(rig):
    with pytest.raises(ControllerError) as err:
        KalmanEstimator(rig, 1 / 60, gain_of_nothing=1.0)
    msg = str(err.value)
    assert "unknown parameter 'gain_of_nothing'" in msg
    assert "known: meas_noise_mm, process_accel, init_speed" in msg


def test_the_bias_random_walk_enters_the_position_variance_as_h5_over_20(rig):
    """Only the bias's random walk acting (no white acceleration, zero prior): each entry is its own
    term of the integrated noise, so no term can hide behind a larger one."""
    est = KalmanEstimator(rig, 1 / 60, process_accel=1e-4, bias_accel=2.0)
    est.q = 0.0
    est.P = [0.0] * 6
    h = 0.2
    est._propagate_cov(h)
    want = _continuous_q(0.0, 4.0, h)
    assert _full(est.P) == pytest.approx(want, rel=1e-5)


def test_ball_acceleration_couples_roll_with_the_cosine_of_pitch(rig):
    from ballplate.control.estimator import ball_acceleration

    k = rig.ball.accel_gain * 9.81
    ax, ay = ball_acceleration(rig, TiltCommand(roll=0.05, pitch=0.3))
    assert ax == pytest.approx(k * math.sin(0.3), rel=1e-12)
    assert ay == pytest.approx(-k * math.sin(0.05) * math.cos(0.3), rel=1e-12)
    assert ball_acceleration(rig, None) == (0.0, 0.0)


def test_before_the_first_sighting_the_state_is_an_invalid_zero(rig):
    est = KalmanEstimator(rig, 1 / 60)
    s = est.update(0.0, None, LEVEL)
    assert est.last_event == "none" and s.valid is False
    assert (s.x, s.y, s.vx, s.vy) == (0.0, 0.0, 0.0, 0.0)


def test_commands_sent_before_the_first_sighting_still_move_the_prediction(rig):
    """The ball is unseen for three frames while the plate tilts; when it appears, the command already
    on its way (it takes effect one latency after the frame it was computed from) is in the prediction."""
    dt = 1 / 60
    est = KalmanEstimator(rig, dt, latency_s=dt)
    tilt = TiltCommand(0.0, 0.05)
    est.update(0.0, None, LEVEL)
    est.update(dt, None, tilt)
    est.update(2 * dt, None, tilt)
    s = est.update(3 * dt, (0.01, 0.0), tilt)
    a = rig.ball.accel_gain * 9.81 * math.sin(0.05)
    # from the capture (3 dt) over the latency (dt) under the tilt sent after frame 2 (in force from 3 dt)
    assert s.x == pytest.approx(0.01 + 0.5 * a * dt * dt, rel=1e-9)
    assert s.vx == pytest.approx(a * dt, rel=1e-9)


def test_a_clock_that_steps_back_is_taken_as_simultaneous(rig):
    est = KalmanEstimator(rig, 1 / 60)
    est.update(1.0, (0.0, 0.0), LEVEL)
    s = est.update(0.9, (0.0005, 0.0), LEVEL)
    assert est.t == 1.0 and s.valid and est.last_event == "update"


def test_a_ball_lost_after_the_coast_limit_is_invalid_by_value(rig):
    est = KalmanEstimator(rig, 1 / 60, coast_limit_s=0.1)
    est.update(0.0, (0.0, 0.0), LEVEL)
    assert est.update(0.05, None, LEVEL).valid is True and est.last_event == "coast"
    s = est.update(0.15, None, LEVEL)
    assert est.last_event == "lost" and s.valid is False


def test_a_rejected_sighting_keeps_the_state_valid_only_within_the_coast_limit(rig):
    dt = 1 / 60
    # late in a run (times far from zero) and soon after the last good sighting: valid
    est = KalmanEstimator(rig, dt, coast_limit_s=0.5, max_rejects=5, meas_noise_mm=0.5)
    for k in range(60):
        est.update(10.0 + k * dt, (0.0, 0.0), LEVEL)
    s = est.update(10.0 + 60 * dt, (0.2, 0.0), LEVEL)
    assert est.last_event == "reject" and s.valid is True
    # a rejected sighting after a longer gap than the coast limit: the state is no longer valid
    est = KalmanEstimator(rig, dt, coast_limit_s=0.1, max_rejects=5, meas_noise_mm=0.5, process_accel=0.01,
                          init_speed=0.001)
    for k in range(60):
        est.update(k * dt, (0.0, 0.0), LEVEL)
    t_last = 59 * dt
    est.update(t_last + 0.2, None, LEVEL)
    s = est.update(t_last + 0.22, (0.2, 0.0), LEVEL)
    assert est.last_event == "reject" and s.valid is False


def test_a_relock_on_two_sightings_takes_the_line_through_them(rig):
    pts = [(0.6, 0.050, -0.040), (0.62, 0.054, -0.046)]
    est, events, _ = _relock_run(rig, pts, max_rejects=2)
    assert events == ["reject", "relock"]
    assert (est.vx, est.vy) == pytest.approx((0.004 / 0.02, -0.006 / 0.02), rel=1e-9)
    assert (est.px, est.py) == pytest.approx((0.054, -0.046), rel=1e-9)


# --- the prediction horizon's allowance ---------------------------------------------------

@pytest.mark.parametrize("extra_ms", [25.0, 7.5, -10.0])
def test_a_latency_allowance_in_milliseconds_is_added_to_the_cameras_latency(rig, extra_ms):
    camera = rig.camera.latency_frames / rig.camera.fps  # 1.3 frames at 60 fps: 21.7 ms
    est = KalmanEstimator(rig, 1 / 60, latency_extra_ms=extra_ms)
    assert est.latency_s == pytest.approx(camera + extra_ms / 1000.0, rel=1e-12)
    assert est.describe()["latency_s"] == est.latency_s


def test_an_allowance_below_minus_the_cameras_latency_predicts_no_further_than_the_capture(rig):
    assert KalmanEstimator(rig, 1 / 60, latency_extra_ms=-50.0).latency_s == 0.0


# --- a level the rig file measured --------------------------------------------------------

def _measured(rig, sigma_deg):
    return rig.replace(plate=replace(rig.plate, level_sigma_deg=sigma_deg))


@pytest.mark.parametrize("drift, bias_accel", [(0.02, 0.02), (0.5, 0.3)])
def test_a_measured_level_starts_the_bias_from_its_sigma_and_caps_its_drift(rig, drift, bias_accel):
    # the level's 1-sigma residual, 0.05 deg, pushes the ball by k g sin(0.05 deg): the bias's prior;
    # its drift is bias_accel held to measured_level_drift
    prior = rig.ball.accel_gain * G * math.sin(math.radians(0.05))
    est = KalmanEstimator(_measured(rig, 0.05), 0.02, bias_accel=0.3, init_bias=0.2, measured_level_drift=drift)
    assert est.p["bias_accel"] == bias_accel
    assert est.p["init_bias"] == pytest.approx(prior, rel=1e-12)
    # in the filter: the first sighting's bias variance is that prior squared, then a random walk of
    # bias_accel^2 per second
    est.update(0.0, (0.0, 0.0), LEVEL)
    assert est.P[5] == pytest.approx(prior ** 2, rel=1e-12)
    est.update(0.25, None, LEVEL)
    assert est.P[5] == pytest.approx(prior ** 2 + bias_accel ** 2 * 0.25, rel=1e-12)


@pytest.mark.parametrize("sigma_deg, drift, bias_accel", [(0.0, 0.02, 0.3), (0.05, -1.0, 0.3), (0.05, 0.02, 0.0)])
def test_the_measured_level_rule_needs_a_measured_level_a_drift_and_a_bias_state(rig, sigma_deg, drift, bias_accel):
    est = KalmanEstimator(_measured(rig, sigma_deg), 0.02, bias_accel=bias_accel, init_bias=0.2,
                          measured_level_drift=drift)
    assert est.p["bias_accel"] == bias_accel and est.p["init_bias"] == 0.2


def test_a_measured_level_that_may_not_drift_leaves_no_bias_state(rig):
    # a drift of 0 holds bias_accel to 0, which is no bias state
    est = KalmanEstimator(_measured(rig, 0.05), 0.02, bias_accel=0.3, measured_level_drift=0.0)
    assert est.p["bias_accel"] == 0.0
    est.update(0.0, (0.0, 0.0), LEVEL)
    assert est.P[5] == 0.0


# --- the rolling drag ---------------------------------------------------------------------

def _rolling(rig, resistance=0.05, rolling_drag=1.0):
    """A filter modelling the rolling drag on a ball of this resistance, and the drag (m/s^2): mu k g."""
    r = rig.replace(ball=replace(rig.ball, rolling_resistance=resistance))
    return KalmanEstimator(r, 0.02, rolling_drag=rolling_drag), rolling_drag * resistance * r.ball.accel_gain * G


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("accel", [0.0, 0.5])
def test_a_rolling_ball_travels_v_t_plus_half_its_net_acceleration_t_squared(rig, axis, accel):
    # along a straight line the drag's direction never changes: constant acceleration (tilt - drag)
    est, drag = _rolling(rig)  # 0.35 m/s^2
    v, a = [0.0, 0.0], [0.0, 0.0]
    v[axis], a[axis] = 0.3, accel
    px, py, vx, vy = est._roll(0.0, 0.0, v[0], v[1], a[0], a[1], 0.02)
    assert (px, py)[axis] == pytest.approx(0.3 * 0.02 + 0.5 * (accel - drag) * 0.02 ** 2, rel=1e-12)
    assert (vx, vy)[axis] == pytest.approx(0.3 + (accel - drag) * 0.02, rel=1e-12)
    assert (px, py)[1 - axis] == 0.0 and (vx, vy)[1 - axis] == 0.0


def test_the_drag_turns_with_the_velocity_within_a_sub_step(rig):
    # 20 mm/s along +x with the tilt pushing back at 1 m/s^2 for 40 ms: the model's own motion is 1.35 m/s^2
    # of deceleration down to 5 mm/s, no drag through the static band (+-5 mm/s, 10 ms at 1 m/s^2), then
    # 0.65 m/s^2 the other way; the drag's direction lags by at most one 4 ms sub-step at each of the two
    # crossings, 2 drag h of velocity in all
    est, drag = _rolling(rig)
    v0, a, span, h = 0.02, -1.0, 0.04, 0.004
    t_slow = (v0 - 0.005) / (drag - a)
    t_back = t_slow + 0.010 / -a
    exact = -0.005 + (a + drag) * (span - t_back)
    _, _, vx, vy = est._roll(0.0, 0.0, v0, 0.0, a, 0.0, span)
    assert abs(vx - exact) <= 2.0 * drag * h and vy == 0.0
    # the whole span in one step would keep the first direction's drag: far off
    assert abs(v0 + (a - drag) * span - exact) > 4.0 * drag * h


@pytest.mark.parametrize("span, n", [(0.003, 1), (0.004, 1), (0.008, 2), (0.0081, 3), (0.02, 5)])
def test_a_span_is_rolled_in_equal_sub_steps_of_at_most_4_ms(rig, span, n):
    """The rule the module states: ``n`` equal sub-steps (the fewest of at most 4 ms: 8 ms is exactly two),
    each at constant acceleration with the drag against the velocity at its start; checked on a curving
    ball (0.3 m/s along x, pushed at 3 m/s^2 along y), whose drag turns from one sub-step to the next."""
    est, drag = _rolling(rig)
    px = py = 0.0
    vx, vy, ax, ay = 0.3, 0.0, 0.0, 3.0
    dt = span / n
    for _ in range(n):
        speed = math.hypot(vx, vy)
        dx, dy = -drag * vx / speed, -drag * vy / speed
        px, py = px + vx * dt + 0.5 * (ax + dx) * dt * dt, py + vy * dt + 0.5 * (ay + dy) * dt * dt
        vx, vy = vx + (ax + dx) * dt, vy + (ay + dy) * dt
    got = est._roll(0.0, 0.0, 0.3, 0.0, ax, ay, span)
    assert got == pytest.approx((px, py, vx, vy), rel=1e-12, abs=1e-18)
