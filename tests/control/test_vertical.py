"""The vertical channel against closed-form hops: a ball dropped on a still plate bounces with
apexes e^2 h, e^4 h, ... at times a textbook gives, and the filter must follow it from noisy heights."""

import math

import numpy as np
import pytest

from ballplate.control.vertical import BallMode, VerticalEstimator, first_contact
from ballplate.core.config import G
from ballplate.core.errors import ControllerError

FPS = 60.0


def bounce_truth(h0: float, e: float, t: np.ndarray, rest_speed: float = 0.14):
    """Height of a ball dropped from rest at h0 on a still plate at z=0 (closed form), and the
    impact times: the first after sqrt(2 h0 / g), each hop after it 2 v_k / g with v_{k+1} = e v_k."""
    impacts = [math.sqrt(2.0 * h0 / G)]
    speeds = [e * math.sqrt(2.0 * G * h0)]
    while speeds[-1] >= rest_speed and impacts[-1] < t[-1]:
        impacts.append(impacts[-1] + 2.0 * speeds[-1] / G)
        speeds.append(e * speeds[-1])
    z = np.zeros_like(t)
    vz = np.zeros_like(t)
    for i, ti in enumerate(t):
        if ti < impacts[0]:
            z[i], vz[i] = h0 - 0.5 * G * ti * ti, -G * ti
            continue
        k = int(np.searchsorted(impacts, ti, side="right")) - 1
        if speeds[k] < rest_speed:
            continue
        s = ti - impacts[k]
        z[i], vz[i] = max(speeds[k] * s - 0.5 * G * s * s, 0.0), speeds[k] - G * s
    return z, vz, np.array(impacts), np.array(speeds)


def run(est, heights, t, plate_z=None, plate_vz=None, plate_az=None):
    out = []
    for i, ti in enumerate(t):
        pz = 0.0 if plate_z is None else plate_z[i]
        pv = 0.0 if plate_vz is None else plate_vz[i]
        pa = None if plate_az is None else plate_az[i]
        h = heights[i]
        out.append(est.update(float(ti), None if h is None else float(h), pz, pv, pa))
    return out


def test_first_contact_is_the_exact_crossing():
    # a ball 50 mm up falling from rest meets a still plate after sqrt(2 h / g)
    assert first_contact(0.05, 0.0, 1.0) == pytest.approx(math.sqrt(0.1 / G), rel=1e-12)
    # rising at 1 m/s from the plate: back after 2 v / g
    assert first_contact(1e-15, 1.0, 1.0) == pytest.approx(2.0 / G, rel=1e-9)
    assert first_contact(0.05, 0.0, 0.05) is None  # not within the span
    assert first_contact(0.0, -0.3, 0.01) == 0.0  # touching and closing: now
    assert first_contact(-0.001, 0.2, 0.01) is None  # below but leaving: no new contact


@pytest.mark.parametrize("sigma_mm, e_true", [(1.0, 0.9), (2.0, 0.82)])
def test_a_dropped_ball_is_followed_hop_by_hop_and_its_restitution_learnt(sigma_mm, e_true):
    t = np.arange(0.0, 2.5, 1.0 / FPS)
    z, _, impacts, speeds = bounce_truth(0.08, e_true, t)
    rng = np.random.default_rng(1)
    seen = z + rng.normal(0.0, sigma_mm / 1000.0, t.size)
    est = VerticalEstimator(meas_noise=sigma_mm / 1000.0, restitution=0.75)
    states = run(est, seen, t)
    height = np.array([s.height for s in states])
    flying = z > 0.005
    rms = float(np.sqrt(np.mean((height[flying] - z[flying]) ** 2)))
    assert rms < 1.5 * sigma_mm / 1000.0
    found = np.array([i.t for i in est.impacts])
    # every landing of a hop more than 10 noise sigmas high is found, within a frame of the textbook's
    apexes = np.concatenate([[0.08], speeds[:-1] ** 2 / (2.0 * G)])
    clear = impacts[apexes > 10 * sigma_mm / 1000.0]
    assert len(clear) >= 4
    assert np.max(np.min(np.abs(clear[:, None] - found[None, :]), axis=1)) < 1.0 / FPS
    assert est.restitution == pytest.approx(e_true, abs=0.03)
    assert states[-1].mode is BallMode.ROLLING  # the last hops end below the rest speed


def test_a_coarse_camera_gets_each_hop_from_its_timing():
    """At the Pixy2's floor (a block's integer width: ~15 mm of height, ~4.3 mm rms quantisation
    plus noise) the hops' times still give their apexes."""
    t = np.arange(0.0, 2.0, 1.0 / FPS)
    e_true = 0.88
    z, _, impacts, speeds = bounce_truth(0.08, e_true, t)
    rng = np.random.default_rng(7)
    seen = np.round((z + rng.normal(0.0, 0.004, t.size)) / 0.015) * 0.015  # 15 mm steps
    est = VerticalEstimator(meas_noise=0.015 / math.sqrt(12.0) + 0.004, restitution=0.8)
    run(est, seen, t)
    assert est.restitution == pytest.approx(e_true, abs=0.05)
    # the apexes from the timed hops (g T^2 / 8) against the closed form v^2 / 2 g
    hops = np.diff([i.t for i in est.impacts])[:3]
    true_apex = speeds[:3] ** 2 / (2.0 * G)
    assert np.max(np.abs(G * hops ** 2 / 8.0 - true_apex)) < 0.006


def test_a_ball_at_rest_on_a_heaving_plate_never_takes_off():
    t = np.arange(0.0, 10.0, 1.0 / FPS)
    plate = 0.01 * np.sin(2 * math.pi * 0.5 * t)
    plate_v = 0.01 * 2 * math.pi * 0.5 * np.cos(2 * math.pi * 0.5 * t)
    rng = np.random.default_rng(3)
    seen = rng.normal(0.0, 0.002, t.size)  # the ball is on the plate: height 0 plus noise
    est = VerticalEstimator(meas_noise=0.002)
    states = run(est, seen, t, plate, plate_v)
    assert all(s.mode is BallMode.ROLLING and s.height == 0.0 for s in states)
    assert est.impacts == []


def test_a_plate_falling_faster_than_gravity_leaves_the_ball_at_once():
    """The plate accelerates down at 1.2 g from rest: the ball's contact force would turn
    negative, so it flies from the first frame, its height growing as the plate's lead does."""
    t = np.arange(0.0, 0.1, 1.0 / FPS)
    a = -1.2 * G
    plate = 0.5 * a * t * t
    plate_v = a * t
    ball = -0.5 * G * t * t  # free fall from rest
    est = VerticalEstimator(meas_noise=0.001)
    states = run(est, list(ball - plate), t, plate, plate_v, np.full(t.size, a))
    assert states[1].mode is BallMode.FLIGHT
    h = np.array([s.height for s in states])
    assert np.allclose(h[2:], (ball - plate)[2:], atol=0.0015)


def test_dropouts_inside_a_hop_are_bridged_by_the_flight_model():
    t = np.arange(0.0, 1.2, 1.0 / FPS)
    z, _, _, _ = bounce_truth(0.06, 0.85, t)
    rng = np.random.default_rng(5)
    seen = list(z + rng.normal(0.0, 0.001, t.size))
    gap = range(25, 33)  # eight frames missing inside the second hop
    for i in gap:
        seen[i] = None
    est = VerticalEstimator(meas_noise=0.001, restitution=0.85)
    states = run(est, seen, t)
    err = [abs(states[i].height - z[i]) for i in gap]
    assert max(err) < 0.004


def test_the_state_handed_out_is_the_one_a_latency_later_across_a_landing():
    lat = 1.3 / FPS
    t = np.arange(0.0, 1.0, 1.0 / FPS)
    z, _, _, _ = bounce_truth(0.05, 0.85, t)
    ahead, _, _, _ = bounce_truth(0.05, 0.85, t + lat)
    rng = np.random.default_rng(9)
    est = VerticalEstimator(meas_noise=0.0005, latency_s=lat, restitution=0.85)
    states = run(est, list(z + rng.normal(0.0, 0.0005, t.size)), t)
    h = np.array([s.height for s in states])
    settled = slice(10, None)
    assert float(np.sqrt(np.mean((h[settled] - ahead[settled]) ** 2))) < 0.002


def test_bad_settings_and_time_running_back_are_refused():
    with pytest.raises(ControllerError, match="restitution"):
        VerticalEstimator(meas_noise=0.001, restitution=1.0)
    with pytest.raises(ControllerError, match="noise"):
        VerticalEstimator(meas_noise=0.0)
    est = VerticalEstimator(meas_noise=0.001)
    est.update(1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ControllerError, match="time went back"):
        est.update(0.5, 0.0, 0.0, 0.0)
