"""The 3D estimator: the plane exactly as the 2-D filter, the height against closed-form hops,
the plate's surface under the ball against a rotation matrix, and the loop against the simulator."""

import math

import numpy as np
import pytest

from ballplate.control.estimator import KalmanEstimator
from ballplate.control.estimator_3d import (Kalman3DEstimator, height_meas_noise, plate_surface_z,
                                            with_height)
from ballplate.control.passthrough import PassthroughEstimator
from ballplate.core.config import G, load_rig
from ballplate.core.errors import ControllerError
from ballplate.core.types import TiltCommand

RIG = load_rig("default")
DT = RIG.control_period
R = RIG.ball.radius


def drop_truth(h0: float, e: float, t: np.ndarray, rest_speed: float = 0.14) -> np.ndarray:
    """The lowest point's height of a ball dropped from rest at h0 on a still level plate (closed form):
    it lands after sqrt(2 h0 / g), each hop lasts 2 v_k / g with v_{k+1} = e v_k."""
    impacts, speeds = [math.sqrt(2.0 * h0 / G)], [e * math.sqrt(2.0 * G * h0)]
    while speeds[-1] >= rest_speed:
        impacts.append(impacts[-1] + 2.0 * speeds[-1] / G)
        speeds.append(e * speeds[-1])
    z = np.zeros_like(t)
    for i, ti in enumerate(t):
        if ti < impacts[0]:
            z[i] = h0 - 0.5 * G * ti * ti
            continue
        k = int(np.searchsorted(impacts, ti, side="right")) - 1
        if speeds[k] >= rest_speed:
            s = ti - impacts[k]
            z[i] = max(speeds[k] * s - 0.5 * G * s * s, 0.0)
    return z


def test_the_plane_is_the_2d_filter_bit_for_bit():
    rng = np.random.default_rng(3)
    flat, deep = KalmanEstimator(RIG, DT), Kalman3DEstimator(KalmanEstimator(RIG, DT), RIG)
    for k in range(400):
        tilt = TiltCommand(0.02 * math.sin(k / 30), 0.03 * math.cos(k / 17))
        meas = None if k % 37 == 5 else (0.05 * math.sin(k / 50) + rng.normal(0, 0.002),
                                          0.03 + rng.normal(0, 0.002))
        if k % 53 == 7:
            meas = (0.2, -0.2)  # a false blob, gated out
        height = R + 0.03 * abs(math.sin(k / 20)) + rng.normal(0, 0.004)
        a = flat.update(k * DT, meas, tilt)
        b = deep.update(k * DT, meas, tilt, height=height, pose=(RIG.geometry.home_height, tilt.roll, tilt.pitch))
        assert (a.x, a.y, a.vx, a.vy, a.valid, a.ax_bias, a.ay_bias) == (b.x, b.y, b.vx, b.vy, b.valid,
                                                                          b.ax_bias, b.ay_bias)
    assert deep.total_rejects == flat.total_rejects > 0  # the 2-D filter's attributes show through


def test_plate_surface_under_the_ball_is_the_rotated_plate_point():
    for roll, pitch, x, y in [(0.1, -0.05, 0.08, -0.03), (-0.2, 0.15, -0.1, 0.12), (0.0, 0.0, 0.1, 0.1)]:
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        world = ry @ rx @ np.array([x, y, 0.0])
        assert plate_surface_z((0.04, roll, pitch), x, y) == pytest.approx(0.04 + world[2], abs=1e-12)


def test_height_noise_is_one_pixel_of_width_scaled():
    # the floor of the issue: at 316x208 and 460 mm, about 15-18 mm of range per pixel of width
    cam = RIG.camera
    d = cam.height_mm / 1000.0 - R
    per_px = d * d / (2.0 * cam.focal_px * R)  # the far-field D^2 / (2 f r)
    sigma = height_meas_noise(RIG) / math.sqrt(cam.noise_px ** 2 + 1.0 / 12.0)
    assert sigma == pytest.approx(per_px, rel=0.01)
    assert 0.012 < per_px < 0.02


def run_drop(h0, e, noise, seed=0, dropouts=()):
    rng = np.random.default_rng(seed)
    est = Kalman3DEstimator(KalmanEstimator(RIG, DT), RIG, height_noise=noise, restitution=e)
    lat = est.latency_s
    t = np.arange(0, 2.0, DT)
    z_seen = drop_truth(h0, e, t)
    z_then = drop_truth(h0, e, t + lat)  # the state handed out is for capture + latency
    out = []
    for k, tk in enumerate(t):
        seen = k not in dropouts
        height = R + z_seen[k] + rng.normal(0, noise) if seen else None
        out.append(est.update(tk, (0.0, 0.0) if seen else None, TiltCommand(0.0, 0.0), height=height))
    return t, z_then, out


@pytest.mark.parametrize("noise", [0.001, 0.008])
def test_a_dropped_ball_is_followed_through_its_hops(noise):
    h0, e = 0.08, 0.8
    t, truth, out = run_drop(h0, e, noise)
    est = np.array([s.z for s in out])
    hops = truth > 0.002
    rms = float(np.sqrt(np.mean((est[hops] - truth[hops]) ** 2)))
    # a generous bar: well under the hop heights (80, 51, 33 mm ...) and under the camera's floor
    assert rms < 0.006 + noise / 2
    assert out[5].mode == "flight"
    # the rate of z before the first impact (0.128 s) is the free fall's, -g (t + latency)
    lat = RIG.camera.latency_s
    assert out[6].vz == pytest.approx(-G * (t[6] + lat), abs=0.1 + 20 * noise)
    assert sum(s.mode == "impact" for s in out) >= 3
    assert out[-1].mode == "rolling" and out[-1].z == 0.0  # the micro-bounces end: it rolls again


def test_a_hop_coasts_ballistically_through_dropouts():
    h0, e, noise = 0.08, 0.8, 0.004
    drops = set(range(12, 24))  # 0.2 s blind, about the first impact (0.128 s) and after
    t, truth, out = run_drop(h0, e, noise, dropouts=drops)
    est = np.array([s.z for s in out])
    blind = sorted(drops)
    assert float(np.max(np.abs(est[blind] - truth[blind]))) < 0.012
    assert all(out[k].valid for k in blind)


def test_a_rolling_ball_stays_on_the_plate():
    rng = np.random.default_rng(1)
    noise = height_meas_noise(RIG)
    est = Kalman3DEstimator(KalmanEstimator(RIG, DT), RIG)
    for k in range(600):
        s = est.update(k * DT, (0.05 * math.cos(k / 40), 0.0), TiltCommand(0.0, 0.0),
                       height=R + rng.normal(0, noise))
        assert s.mode == "rolling" and s.z == 0.0 and s.vz == 0.0


def test_a_tilted_plate_puts_the_resting_ball_at_its_surface():
    est = Kalman3DEstimator(KalmanEstimator(RIG, DT, latency_s=0.0), RIG)
    pose = (0.04, 0.0, 0.1)
    for k in range(10):
        est.update(k * DT, (0.1, 0.0), None, height=R, pose=pose)
    assert est.vertical.z == pytest.approx(0.04 - 0.1 * math.sin(0.1), abs=2e-3)  # the filter's x settles
    assert est.last_vertical.height == 0.0


def test_only_the_kalman_filter_gains_a_height():
    assert isinstance(with_height(KalmanEstimator(RIG, DT), RIG), Kalman3DEstimator)
    raw = PassthroughEstimator()
    assert with_height(raw, RIG) is raw
    with pytest.raises(ControllerError):
        Kalman3DEstimator(raw, RIG)


def _hop_rms(result, min_height=0.002):
    """(frames, RMS m) of the estimate against the camera's truth while the ball is in the air. The
    truth is at the capture, the estimate one latency later (up to ~17 mm apart at 1 m/s): only a
    generous bar can be held this way; bench_height_estimate compares them at one instant."""
    est, truth = [], []
    for r in result.records:
        if r.est is None or not r.est.valid or r.truth is None:
            continue
        h = r.truth.get("ball_height", r.truth.get("ball_height_mm", 0.0) / 1000.0)
        if h > min_height:
            truth.append(h)
            est.append(r.est.z)
    return len(truth), float(np.sqrt(np.mean((np.array(est) - np.array(truth)) ** 2)))


def test_the_simulated_loop_estimates_the_hops_of_a_dropped_ball():
    from ballplate.evaluation.simulate import run_sim

    res = run_sim(RIG, duration=1.5, start_xy=(0.0, 0.0), start_z=0.08, seed=0)
    modes = {r.est.mode for r in res.records if r.est is not None}
    assert {"flight", "impact"} <= modes
    n, rms = _hop_rms(res)
    assert n > 20
    assert rms < 0.02  # generous: the Pixy2's floor is ~15 mm a pixel; measured in bench_height_estimate


def test_the_simulated_loop_keeps_the_2d_estimate_when_the_height_is_added(monkeypatch):
    from ballplate.evaluation import simulate

    with_z = simulate.run_sim(RIG, duration=1.0, seed=2)
    monkeypatch.setattr(simulate, "sees_height", lambda mapper, source: False)
    flat = simulate.run_sim(RIG, duration=1.0, seed=2)
    assert len(with_z.records) == len(flat.records)
    for a, b in zip(with_z.records, flat.records):
        assert (a.est.x, a.est.y, a.est.vx, a.est.vy) == (b.est.x, b.est.y, b.est.vx, b.est.vy)
        assert a.steps == b.steps
    assert all(r.est.mode == "rolling" for r in with_z.records[1:])


def test_the_estimated_hops_rise_to_e_squared_of_the_last():
    from ballplate.control.estimator_3d import estimated_hops

    h0, e = 0.08, 0.8
    _, _, out = run_drop(h0, e, noise=0.001)
    impacts, apexes = estimated_hops(out)
    assert impacts >= 4
    # frames sample each hop every 16.7 ms: the highest frame is within g dt^2 / 8 (0.3 mm) of the apex
    for n in (1, 2, 3):
        assert apexes[n] == pytest.approx(e ** (2 * n) * h0, abs=0.003)


def test_the_opencv_sim_measures_its_size_offset_and_follows_the_first_hop():
    from ballplate.evaluation.simulate import run_sim

    res = run_sim(RIG, duration=0.45, start_xy=(0.0, 0.0), start_z=0.08, seed=0, camera="opencv")
    n, rms = _hop_rms(res)
    assert n > 15 and rms < 0.015
    assert any(r.est.mode == "impact" for r in res.records)
