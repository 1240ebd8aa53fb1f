"""The Pixy2 sensor model: geometry, latency, integer blocks, noise and glitch rates."""

import dataclasses
import math

import numpy as np
import pytest

from ballplate.core.config import RigConfig
from ballplate.geometry.camera import PinholeCamera, plate_to_pixel
from ballplate.geometry.kinematics import Kinematics
from ballplate.geometry.mapping import CameraMapper
from ballplate.geometry.projection import BallProjector
from ballplate.sim import Plant, SimPixy2, SimRig
from ballplate.vision.locate import BallLocator


def located(camera):
    """The camera's next observation with the ball picked as the pipeline's locate stage does."""
    return BallLocator().locate(camera.read())


def rig_cam(**camera):
    rig = RigConfig()
    return rig.replace(camera=dataclasses.replace(rig.camera, **camera))


def test_plate_centre_at_home_is_the_image_centre():
    rig = rig_cam(noise_px=0.0)
    cam = SimPixy2(SimRig(rig, start_xy=(0.0, 0.0)))
    for _ in range(5):
        obs = located(cam)
        assert obs.pixel == (158.0, 104.0)
        assert (obs.truth["u"], obs.truth["v"]) == pytest.approx((158.0, 104.0), abs=1e-9)
        (b,) = obs.blocks
        assert (b.x, b.y, b.signature) == (158, 104, 1)
        # 40 mm ball 440 mm below the lens: f * d / z = 273.7 * 0.04 / 0.44 = 24.9 px wide
        assert b.width == b.height == 25


def test_image_axes_follow_the_plate_axes():
    rig = rig_cam(noise_px=0.0)
    obs_x = located(SimPixy2(SimRig(rig, start_xy=(0.05, 0.0))))
    obs_y = located(SimPixy2(SimRig(rig, start_xy=(0.0, 0.05))))
    assert obs_x.pixel[1] > 104 and obs_x.pixel[0] == 158  # plate +x is image down
    assert obs_y.pixel[0] > 158 and obs_y.pixel[1] == 104  # plate +y is image right


def test_fast_projection_matches_camera_model_with_distortion():
    rig = RigConfig()
    cam = PinholeCamera.nominal(rig)
    cam.dist = np.array([-0.21, 0.05, 0.001, -0.002, 0.01])
    cam.K = cam.K.copy()
    cam.K[0, 1] = 0.3
    proj = BallProjector(cam, rig)
    rng = np.random.default_rng(3)
    for _ in range(50):
        pose = (0.03 + 0.02 * rng.random(), *(rng.uniform(-0.15, 0.15, 2)))
        xy = rng.uniform(-0.15, 0.15, 2)
        ref = plate_to_pixel(cam, rig, xy[None], pose, lift=0.02)[0]
        u, v, _, _ = proj.project(xy[0], xy[1], 0.02, *pose)
        assert (u, v) == pytest.approx(tuple(ref), abs=1e-9)


def test_block_is_the_ball_image_centre_and_the_loop_mapping_removes_the_offset():
    """Off axis the ball images as an ellipse centred outward of its projected centre."""
    from ballplate.calibration.mapper_choice import choose_mapper
    from ballplate.geometry.camera import plate_frame
    from ballplate.geometry.silhouette import silhouette_centre

    rig = rig_cam(noise_px=0.0)
    xy = (0.14, -0.12)
    obs = located(SimPixy2(SimRig(rig, start_xy=xy)))
    xy = (obs.truth["x"], obs.truth["y"])
    pose = (obs.truth["height"], obs.truth["roll"], obs.truth["pitch"])  # the plate as captured
    proj = BallProjector(PinholeCamera.nominal(rig), rig)
    u, v, su, sv, w, h = proj.silhouette(*xy, rig.ball.radius, *pose)
    R, origin = plate_frame(rig, pose)
    traced = silhouette_centre(proj.camera, origin + R @ np.array([*xy, rig.ball.radius]), rig.ball.radius,
                               points=720)
    assert (su, sv) == pytest.approx(traced, abs=1e-6)
    assert 0.2 < math.hypot(su - u, sv - v) < 0.6  # outward, a fraction of a pixel
    assert math.hypot(su - 158, sv - 104) > math.hypot(u - 158, v - 104)
    (b,) = obs.blocks
    assert (b.x, b.y) == (math.floor(su + 0.5), math.floor(sv + 0.5))
    assert (obs.truth["u"], obs.truth["v"]) == pytest.approx((u, v), abs=1e-9)
    # the loop's mapping takes the unrounded image centre back to the plate position
    mapper = choose_mapper(rig, mapping="camera").mapper
    assert mapper.to_plate(su, sv, pose) == pytest.approx(xy, abs=1e-7)
    raw = CameraMapper(rig).to_plate(su, sv, pose)
    assert math.hypot(raw[0] - xy[0], raw[1] - xy[1]) > 3e-4  # uncorrected: off by ~0.5 mm


def test_latency_is_one_frame_and_truth_is_the_state_at_capture():
    rig = rig_cam(noise_px=0.0)
    sim = SimRig(rig, start_xy=(-0.1, 0.0), start_v=(0.3, 0.1), plant=Plant(latency_jitter_ms=0.0))
    cam = SimPixy2(sim)
    period = rig.camera.frame_period
    states = {0.0: sim.state}
    for k in range(1, 30):
        obs = located(cam)
        assert obs.received_t == pytest.approx(k * period, abs=1e-12)
        assert obs.t == pytest.approx(obs.received_t - period, abs=1e-12)
        assert sim.t == pytest.approx(obs.received_t, abs=1e-12)
        s = states[round(obs.t, 9)]
        assert (obs.truth["x"], obs.truth["y"]) == (s.x, s.y)
        states[round(sim.t, 9)] = sim.state
    # the pixel maps back to the captured truth through the camera (one-pixel rounding)
    xy = CameraMapper(rig).to_plate(*obs.pixel)
    assert math.hypot(xy[0] - obs.truth["x"], xy[1] - obs.truth["y"]) < 2.5e-3


def test_fractional_latency_captures_between_frames():
    rig = rig_cam(noise_px=0.0)
    rig = rig.replace(ball=dataclasses.replace(rig.ball, rolling_resistance=0.0))
    # the camera's latency is the plant's (the config's latency_frames is what the estimator assumes)
    sim = SimRig(rig, start_xy=(0.0, 0.0), start_v=(0.2, 0.0), plant=Plant(latency_frames=1.7, latency_jitter_ms=0.0))
    cam = SimPixy2(sim)
    period = rig.camera.frame_period
    for k in range(1, 10):
        obs = located(cam)
        assert obs.t == pytest.approx(max(k * period - 1.7 * period, 0.0), abs=1e-12)
        assert obs.truth["x"] == pytest.approx(0.2 * obs.t, abs=1e-12)


def test_blocks_are_integers_inside_the_frame():
    rig = rig_cam(noise_px=1.5, false_blob_rate=0.3)
    sim = SimRig(rig, start_xy=(0.05, -0.1), start_v=(-0.05, 0.1))
    cam = SimPixy2(sim, seed=4)
    n_blocks = 0
    for _ in range(120):
        for b in located(cam).blocks:
            n_blocks += 1
            for val in (b.x, b.y, b.width, b.height):
                assert isinstance(val, int)
            assert 0 <= b.x <= 315 and 0 <= b.y <= 207 and b.width >= 1 and b.height >= 1
    assert n_blocks > 120


def test_noise_has_the_configured_spread():
    rig = rig_cam(noise_px=1.0)
    cam = SimPixy2(SimRig(rig, start_xy=(0.03, 0.02)), seed=7)
    err = []
    for _ in range(2000):
        obs = located(cam)
        err.append((obs.pixel[0] - obs.truth["u"], obs.pixel[1] - obs.truth["v"]))
    err = np.array(err)
    # Gaussian 1 px then rounding: std sqrt(1 + 1/12)
    assert np.std(err, axis=0) == pytest.approx([math.sqrt(1 + 1 / 12)] * 2, rel=0.08)
    assert np.abs(np.mean(err, axis=0)).max() < 0.1


def test_dropout_and_false_blob_rates():
    rig = rig_cam(dropout_rate=0.1, false_blob_rate=0.2)
    cam = SimPixy2(SimRig(rig, start_xy=(0.0, 0.0)), seed=11)
    n = 3000
    empty = extra = 0
    for _ in range(n):
        obs = located(cam)
        if not obs.blocks:
            empty += 1
            assert obs.pixel is None
        elif len(obs.blocks) == 2:
            extra += 1
            ball, blob = obs.blocks  # largest first: the ball, then the smaller false blob
            assert blob.area < ball.area and blob.signature == 1
            assert obs.pixel == (ball.x, ball.y)
            assert math.hypot(blob.x - ball.x, blob.y - ball.y) > ball.width
    assert empty / n == pytest.approx(0.1, abs=0.02)
    assert extra / (n - empty) == pytest.approx(0.2, abs=0.025)


def test_no_block_outside_the_frame_or_when_lost():
    rig = rig_cam(noise_px=0.0)
    # plate x = 0.2 m is beyond the 208-px image height (about 0.17 m) but on the plate
    obs = located(SimPixy2(SimRig(rig, start_xy=(0.2, 0.0))))
    assert obs.blocks == [] and obs.pixel is None and obs.truth["v"] > 207
    sim = SimRig(rig, start_xy=(0.0, 0.2), start_v=(0.0, 1.0))
    cam = SimPixy2(sim)
    for _ in range(10):
        obs = located(cam)
    assert obs.truth["lost"] and obs.blocks == []


def test_ball_near_the_edge_gives_its_clipped_block():
    rig = rig_cam(noise_px=0.0)
    full = located(SimPixy2(SimRig(rig, start_xy=(0.0, 0.0)))).blocks[0]
    # ball centre 5 px inside the bottom edge: box clipped to the frame
    x = (207 - 5 - 104) / rig.camera.focal_px * 0.44
    obs = located(SimPixy2(SimRig(rig, start_xy=(x, 0.0))))
    (b,) = obs.blocks
    assert obs.truth["v"] == pytest.approx(202, abs=0.01)
    assert b.height < full.height and b.width == full.width
    assert b.y + b.height // 2 <= 207 and b.y < obs.truth["v"]


def test_same_seed_same_run_randomized():
    def run(seed, cam_seed):
        rig = rig_cam(dropout_rate=0.05, false_blob_rate=0.05)
        sim = SimRig(rig, seed=seed, start_xy=(0.08, -0.05), randomize=True)
        cam = SimPixy2(sim, seed=cam_seed)
        kin = Kinematics(rig)
        out = []
        for k in range(90):
            obs = located(cam)
            tilt = math.radians(2.0) * math.sin(k / 10)
            sim.set_step_targets(tuple(int(s) for s in kin.solve(kin.home_height, tilt, -tilt).steps))
            out.append((obs.t, obs.pixel, tuple(obs.blocks), sim.state))
        return out, sim.params

    a, pa = run(5, 1)
    b, pb = run(5, 1)
    assert a == b and pa == pb
    c, pc = run(6, 1)
    assert pc != pa and c != a
    d, _ = run(5, 2)
    assert [o[1] for o in d] != [o[1] for o in a]
    assert [o[3] for o in d] == [o[3] for o in a]  # camera noise does not touch the physics


def test_captures_are_exact_whoever_drives_the_clock():
    """Control ticks at 50 Hz between 60 fps frames must not shift the exposure times."""
    rig = rig_cam(noise_px=0.0, latency_frames=1.0)
    a = SimRig(rig, start_xy=(0.0, 0.0), start_v=(0.2, 0.1))
    cam_a = SimPixy2(a)
    b = SimRig(rig, start_xy=(0.0, 0.0), start_v=(0.2, 0.1))
    cam_b = SimPixy2(b)
    ref = {o.frame_index: o for o in (located(cam_a) for _ in range(40))}
    got = []
    for tick in range(1, 30):
        b.advance_to(tick * 0.02)  # a 20 ms control loop, like the paper's, reads the newest
        got.append(located(cam_b))
    assert cam_b.frames_skipped > 0
    for g in got:
        r = ref[g.frame_index]
        assert g.t == r.t and g.received_t == r.received_t and g.truth == r.truth


def test_a_late_reader_gets_the_newest_frame():
    rig = rig_cam(noise_px=0.0)
    sim = SimRig(rig, start_xy=(0.0, 0.0))
    cam = SimPixy2(sim)
    located(cam)
    sim.advance_to(0.5)  # 30 frames delivered while nobody read
    obs = located(cam)
    assert obs.received_t == pytest.approx(0.5) and cam.frames_skipped == 28
    assert len(cam._captures) <= 1
