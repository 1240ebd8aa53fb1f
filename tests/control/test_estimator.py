"""The Kalman estimator against an exact simulation of a ball under a known tilt sequence."""

import math

import numpy as np
import pytest

from ballplate.control.estimator import KalmanEstimator, ball_acceleration, default_meas_noise
from ballplate.core.config import G, load_rig
from ballplate.core.errors import BallplateError, ControllerError
from ballplate.core.types import TiltCommand

RIG = load_rig("default")
DT = RIG.control_period


def command(k: int) -> TiltCommand:
    t = k * DT
    return TiltCommand(roll=math.radians(2.0) * math.cos(2 * math.pi * t / 1.7),
                       pitch=math.radians(3.0) * math.sin(2 * math.pi * t / 1.3))


def simulate(n: int, noise: float, seed: int = 0, dropouts=(), outliers=(), latency_frames: int = 1,
             bias=(0.0, 0.0)):
    """Truth and measurements: command k (issued after capture k) acts from capture k + latency."""
    rng = np.random.default_rng(seed)
    p = np.array([0.05, -0.03])
    v = np.array([0.1, 0.0])
    truth, meas = [], []
    cmds = [TiltCommand(0.0, 0.0)] * latency_frames + [command(k) for k in range(n)]
    for k in range(n):
        truth.append((p.copy(), v.copy()))
        if k in dropouts:
            meas.append(None)
        elif k in outliers:
            meas.append((p[0] + 0.08, p[1] - 0.06))
        else:
            m = p + rng.normal(0.0, noise, 2)
            meas.append((float(m[0]), float(m[1])))
        a = np.array(ball_acceleration(RIG, cmds[k])) + bias  # the command acting during [k, k+1)
        p = p + v * DT + 0.5 * a * DT * DT
        v = v + a * DT
    return truth, meas


def run_filter(est, meas, n):
    out = []
    last = TiltCommand(0.0, 0.0)
    for k in range(n):
        out.append(est.update(k * DT, meas[k], last))
        last = command(k)
    return out


def test_acceleration_signs_follow_the_frame_convention():
    ax, ay = ball_acceleration(RIG, TiltCommand(roll=0.0, pitch=0.1))
    assert ax == pytest.approx(5 / 7 * G * math.sin(0.1)) and ay == 0.0
    ax, ay = ball_acceleration(RIG, TiltCommand(roll=0.1, pitch=0.0))
    assert ax == 0.0 and ay == pytest.approx(-5 / 7 * G * math.sin(0.1))


def test_invalid_until_first_sighting_then_valid():
    est = KalmanEstimator(RIG, DT)
    assert not est.update(0.0, None, None).valid
    assert not est.update(DT, None, None).valid
    s = est.update(2 * DT, (0.01, 0.02), None)
    assert s.valid and s.x == pytest.approx(0.01) and s.y == pytest.approx(0.02)


def test_filter_beats_raw_measurement_and_predicts_over_latency():
    n = 600
    noise = 0.001
    truth, meas = simulate(n, noise)
    one_frame = RIG.camera.frame_period  # the simulated latency; the config's default adds the transport
    est = KalmanEstimator(RIG, DT, latency_s=one_frame, meas_noise_mm=1.0, process_accel=0.1)  # the model is exact
    states = run_filter(est, meas, n)
    # The output at capture k is the state at k + 1 frame (the latency).
    err = [math.hypot(states[k].x - truth[k + 1][0][0], states[k].y - truth[k + 1][0][1])
           for k in range(60, n - 1)]
    raw = [math.hypot(meas[k][0] - truth[k + 1][0][0], meas[k][1] - truth[k + 1][0][1])
           for k in range(60, n - 1)]
    verr = [math.hypot(states[k].vx - truth[k + 1][1][0], states[k].vy - truth[k + 1][1][1])
            for k in range(60, n - 1)]
    rms = float(np.sqrt(np.mean(np.square(err))))
    rms_raw = float(np.sqrt(np.mean(np.square(raw))))
    # measured (seed 0): rms 0.62 mm = 0.18 of raw's 3.5 mm, velocity 3.5 mm/s; bounds ~1.3-1.5x
    assert rms < 0.25 * rms_raw  # raw is also a frame stale
    assert rms < 0.0008
    assert float(np.sqrt(np.mean(np.square(verr)))) < 0.005
    # The default (looser) process noise still filters and compensates the latency.
    est = KalmanEstimator(RIG, DT, latency_s=one_frame, meas_noise_mm=1.0)
    states = run_filter(est, meas, n)
    err = [math.hypot(states[k].x - truth[k + 1][0][0], states[k].y - truth[k + 1][0][1])
           for k in range(60, n - 1)]
    assert float(np.sqrt(np.mean(np.square(err)))) < 0.4 * rms_raw  # measured 0.29


def test_without_latency_the_state_refers_to_the_capture_time():
    n = 300
    truth, meas = simulate(n, 0.0005, latency_frames=0)
    est = KalmanEstimator(RIG, DT, latency_s=0.0, meas_noise_mm=0.5)
    last = TiltCommand(0.0, 0.0)
    errs = []
    for k in range(n):
        s = est.update(k * DT, meas[k], last)
        last = command(k)
        if k > 60:
            errs.append(math.hypot(s.x - truth[k][0][0], s.y - truth[k][0][1]))
    assert float(np.sqrt(np.mean(np.square(errs)))) < 0.0005


def test_coasts_through_dropouts_using_the_commanded_tilt():
    n = 240
    drop = set(range(100, 130))  # half a second without the ball
    truth, meas = simulate(n, 0.0005, dropouts=drop)
    est = KalmanEstimator(RIG, DT, meas_noise_mm=0.5, process_accel=0.1)
    states = run_filter(est, meas, n)
    blind = KalmanEstimator(RIG, DT, meas_noise_mm=0.5, process_accel=0.1)
    blind_states = [blind.update(k * DT, meas[k], None) for k in range(n)]  # ignores the tilt
    for k in sorted(drop):
        assert states[k].valid
    def worst(ss):
        return max(math.hypot(ss[k].x - truth[k + 1][0][0], ss[k].y - truth[k + 1][0][1]) for k in drop)

    # measured: 0.59 mm coasting on the commanded tilt, 52 mm ignoring it
    assert worst(states) < 0.001 and worst(blind_states) > 0.03
    assert est.last_event == "update"


def test_state_becomes_invalid_after_the_coast_limit():
    est = KalmanEstimator(RIG, DT, coast_limit_s=0.1)
    est.update(0.0, (0.0, 0.0), None)
    states = [est.update(k * DT, None, None) for k in range(1, 12)]
    assert states[4].valid and not states[-1].valid
    assert est.last_event == "lost"


def test_outliers_are_gated_and_do_not_move_the_estimate():
    n = 300
    outl = {100, 101, 180, 250}
    truth, meas = simulate(n, 0.0005, outliers=outl)
    est = KalmanEstimator(RIG, DT, meas_noise_mm=0.5)
    states = run_filter(est, meas, n)
    assert est.total_rejects == len(outl)
    for k in outl:
        # measured worst 1.55 mm (an outlier is 100 mm off)
        assert math.hypot(states[k].x - truth[k + 1][0][0], states[k].y - truth[k + 1][0][1]) < 0.0025


def test_relocks_when_the_ball_really_jumped():
    est = KalmanEstimator(RIG, DT, meas_noise_mm=0.5, max_rejects=3)
    for k in range(30):
        est.update(k * DT, (0.0, 0.0), None)
    events = []
    for k in range(30, 34):
        s = est.update(k * DT, (0.1, 0.05), None)
        events.append(est.last_event)
    assert events[:3] == ["reject", "reject", "relock"]
    # re-locked on the three identical sightings themselves, at rest (exact up to rounding)
    assert s.x == pytest.approx(0.1, abs=1e-9) and s.y == pytest.approx(0.05, abs=1e-9)
    assert s.vx == pytest.approx(0.0, abs=1e-9) and s.vy == pytest.approx(0.0, abs=1e-9)


def test_nan_measurement_is_a_dropout():
    est = KalmanEstimator(RIG, DT)
    est.update(0.0, (0.01, 0.0), None)
    s = est.update(DT, (float("nan"), 0.0), None)
    assert s.valid and math.isfinite(s.x) and est.last_event == "coast"


def test_default_noise_comes_from_the_camera_model():
    sigma = default_meas_noise(RIG)
    assert 0.0007 < sigma < 0.001  # 0.83 mm: about a pixel at 460 mm over a 316 px, 60 deg view


@pytest.mark.parametrize("kwargs", [{"gate": -1}, {"bogus": 1}, {"process_accel": "x"}])
def test_bad_parameters_are_one_line_errors(kwargs):
    with pytest.raises(ControllerError) as err:
        KalmanEstimator(RIG, DT, **kwargs)
    assert isinstance(err.value, BallplateError) and "\n" not in str(err.value)


def test_reset_forgets_the_ball():
    est = KalmanEstimator(RIG, DT)
    est.update(0.0, (0.02, 0.0), None)
    est.reset()
    assert not est.update(DT, None, None).valid


def test_bias_state_learns_a_plate_that_is_not_level():
    """0.3 deg off level pushes the ball by 0.037 m/s^2 that no tilt command explains."""
    n = 600
    bias = (5 / 7 * G * math.sin(math.radians(0.3)), -5 / 7 * G * math.sin(math.radians(0.2)))
    truth, meas = simulate(n, 0.001, bias=bias)
    plain = run_filter(KalmanEstimator(RIG, DT, meas_noise_mm=1.0, process_accel=0.1), meas, n)
    with_bias = run_filter(KalmanEstimator(RIG, DT, meas_noise_mm=1.0, process_accel=0.1, bias_accel=0.01),
                           meas, n)
    late = range(300, n - 1)
    est_bias = np.array([(with_bias[k].ax_bias, with_bias[k].ay_bias) for k in late])
    # measured 0.09e-3 m/s^2 off; bound 0.2e-3 m/s^2 (0.0016 deg of level)
    assert np.abs(est_bias.mean(axis=0) - bias).max() < 0.0002
    assert all(s.ax_bias == 0.0 and s.ay_bias == 0.0 for s in plain)  # off by default

    def verr(states):
        return math.sqrt(np.mean([(states[k].vx - truth[k + 1][1][0]) ** 2 + (states[k].vy - truth[k + 1][1][1]) ** 2
                                  for k in late]))

    # the velocity no longer lags the unexplained push (measured 0.56: 4.3 against 7.6 mm/s)
    assert verr(with_bias) < 0.7 * verr(plain)


def _rolling_run(rolling_drag: float, seed: int = 3):
    """A ball rolled across a level plate in the simulator (its own rolling-resistance physics),
    seen with 0.3 mm noise by a filter that has a bias state: the bias estimates while it rolls."""
    from dataclasses import replace

    from ballplate.sim.rig import SimRig

    rig = replace(RIG, ball=replace(RIG.ball, rolling_resistance=0.004))
    sim = SimRig(rig, seed=seed, start_xy=(-0.1, 0.02), start_v=(0.12, -0.02))
    est = KalmanEstimator(rig, DT, latency_s=0.0, meas_noise_mm=0.3, process_accel=0.2, bias_accel=0.02,
                          init_bias=0.05, rolling_drag=rolling_drag)
    rng = np.random.default_rng(seed)
    level = TiltCommand(0.0, 0.0)
    biases = []
    for k in range(120):  # 2 s: the ball slows from 122 to 66 mm/s and keeps rolling
        sim.advance_to(k * DT)
        s = sim.state
        state = est.update(k * DT, (s.x + rng.normal(0, 3e-4), s.y + rng.normal(0, 3e-4)), level)
        biases.append((state.ax_bias, state.ay_bias, s.vx, s.vy))
    return rig, biases


def test_a_rolling_balls_drag_is_not_taken_for_a_level_error():
    rig, off = _rolling_run(0.0)
    _, on = _rolling_run(1.0)
    drag = 0.004 * rig.ball.accel_gain * G  # 28 mm/s^2 against the motion
    late = slice(40, 120)

    def along_motion(rows):
        # the bias estimate's component along the ball's direction of travel, mean over the last 1.3 s
        return float(np.mean([(bx * vx + by * vy) / math.hypot(vx, vy) for bx, by, vx, vy in rows[late]]))

    # measured on seeds 1-8: without the drag in the model the bias reads -19 to -27 mm/s^2 along the
    # motion (a "plate" sloping against it), with it -3.5 to +4.8 (seed 3 here: -18.8 and +4.8)
    assert along_motion(off) < -0.5 * drag
    assert abs(along_motion(on)) < 0.25 * drag


def test_no_drag_is_modelled_on_a_ball_at_rest():
    """Below 5 mm/s the ball may sit in the static zone: the model must not pull it backwards."""
    est = KalmanEstimator(RIG, DT, latency_s=0.0, rolling_drag=2.0)
    est.update(0.0, (0.01, 0.0), TiltCommand(0.0, 0.0))
    state = est.update(DT, (0.01, 0.0), TiltCommand(0.0, 0.0))
    assert abs(state.vx) < 1e-6 and abs(state.x - 0.01) < 1e-6
    # a ball creeping at 3 mm/s keeps its speed over 0.1 s (drag would reverse it: 2 x 14 mm/s^2); one rolling
    # at 50 mm/s loses exactly drag x 0.1 s along its motion
    drag = 2.0 * RIG.ball.rolling_resistance * RIG.ball.accel_gain * G
    _, _, vx, vy = est._propagate_mean(0.0, 0.0, 0.003, 0.0, est.t, est.t + 0.1)
    assert vx == pytest.approx(0.003, abs=1e-9) and vy == 0.0
    _, _, vx, vy = est._propagate_mean(0.0, 0.0, 0.03, 0.04, est.t, est.t + 0.1)
    assert math.hypot(vx, vy) == pytest.approx(0.05 - 0.1 * drag, abs=1e-9)
    assert vx / vy == pytest.approx(0.75, abs=1e-9)  # against the velocity, not along an axis


def _level_error_runs(seed: int) -> tuple[float, float]:
    """Mean error (m/s^2) of lqr-rg's bias estimate over 0.4-1.4 s of a 100 mm step on a plate 0.4 deg
    (pitch) and -0.3 deg (roll) off level, everything else as the config says: one filter, then the split."""
    from ballplate.evaluation.simulate import run_sim
    from ballplate.sim.plant import Plant

    rig = load_rig("default")
    plant = Plant(roll_offset_deg=-0.3, pitch_offset_deg=0.4)
    # the push of a plate held at that tilt: the same law the filter applies to a commanded one
    true = ball_acceleration(rig, TiltCommand(math.radians(-0.3), math.radians(0.4)))
    out = []
    for split in (0.0, 0.4):
        run = run_sim(rig, "lqr-rg", estimator_params={"bias_process_accel": split}, duration=1.5,
                      start_xy=(0.1, 0.0), seed=seed, plant=plant)
        out.append(float(np.mean([math.hypot(r.est.ax_bias - true[0], r.est.ay_bias - true[1])
                                  for r in run.records if 0.4 <= r.t <= 1.4])))
    return out[0], out[1]


@pytest.mark.parametrize("seed", [0, 2])
def test_a_quieter_bias_filter_learns_a_level_error_sooner(seed):
    # measured on noise seeds 0-5: one filter 29-39 mm/s^2 off on average over 0.4-1.4 s, the split
    # (the bias learnt at process noise 0.4 instead of 0.6) 20-31, 0.65-0.81 of it (seed 2 the closest)
    single, split = _level_error_runs(seed)
    assert split < 0.9 * single


def test_the_split_bias_filter_is_a_filter_of_its_own_noise():
    est = KalmanEstimator(RIG, DT, latency_s=0.0, bias_accel=0.02, bias_process_accel=0.3)
    alone = KalmanEstimator(RIG, DT, latency_s=0.0, bias_accel=0.02, process_accel=0.3)
    for i in range(31):  # a ball accelerating at 50 mm/s^2 on a level-commanded plate
        t = i * DT
        state = est.update(t, (0.025 * t * t, 0.0), TiltCommand(0.0, 0.0))
        alone.update(t, (0.025 * t * t, 0.0), TiltCommand(0.0, 0.0))
    # the bias is the quieter filter's, exactly; the position is this filter's own (process noise 0.6)
    assert state.ax_bias == alone.bx and state.ax_bias > 0.01
    assert est.px != alone.px
    est.reset()
    assert not est.bias_filter.initialized
