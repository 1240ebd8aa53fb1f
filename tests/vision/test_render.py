"""The renderer's truth, its options, and the simulator running the OpenCV path end to end."""

import math

import numpy as np
import pytest

from ballplate.core.config import load_rig
from ballplate.geometry.camera import plate_to_pixel
from ballplate.vision.render import RenderOptions, RigRenderer
from ballplate.vision.tracker import BallTracker

RIG = load_rig(None)
HOME = RIG.geometry.home_height


def test_truth_matches_the_camera_model_and_the_silhouette_is_near_it():
    r = RigRenderer(RIG, seed=0)
    pose = (HOME, 0.05, -0.04)
    frame, truth = r.render((0.08, -0.1), pose)
    assert frame.shape == (208, 316, 3) and frame.dtype == np.uint8
    expected = plate_to_pixel(r.camera, RIG, np.array([[0.08, -0.1]]), pose, RIG.ball.radius)[0]
    assert (truth["centre_u_px"], truth["centre_v_px"]) == pytest.approx(tuple(expected), abs=1e-9)
    # off axis the silhouette's centre sits a little outward of the projected centre
    off = math.hypot(truth["u_px"] - truth["centre_u_px"], truth["v_px"] - truth["centre_v_px"])
    assert 0.05 < off < 0.6
    assert truth["visible"] and truth["x_mm"] == pytest.approx(80.0) and truth["roll_deg"] == pytest.approx(
        math.degrees(0.05))


def test_no_ball_and_noise_free_frames_are_deterministic():
    opts = RenderOptions(noise_std=0.0)
    a, ta = RigRenderer(RIG, options=opts).render(None)
    b, _ = RigRenderer(RIG, options=opts).render(None)
    assert np.array_equal(a, b) and ta["visible"] is False and ta["ball"] is False
    noisy, _ = RigRenderer(RIG, seed=4).render(None)
    assert 1.0 < float(np.std(noisy.astype(float) - a.astype(float))) < 3.0  # the 2 DN sensor noise


def test_motion_blur_smears_along_the_motion_and_keeps_the_centre():
    sharp, _ = RigRenderer(RIG, options=RenderOptions(noise_std=0.0)).render((0.0, 0.0))
    blurred, truth = RigRenderer(RIG, options=RenderOptions(noise_std=0.0, exposure_s=0.02)).render(
        (0.0, 0.0), None, (0.0, 1.0))  # 1 m/s along plate y = image u, over 20 ms
    row_s, row_b = sharp[104].astype(int), blurred[104].astype(int)
    tint_s = np.flatnonzero(row_s[:, 2] - row_s[:, 0] > 25)  # red minus blue: the ball's colour
    tint_b = np.flatnonzero(row_b[:, 2] - row_b[:, 0] > 25)
    assert tint_b.min() < tint_s.min() - 4 and tint_b.max() > tint_s.max() + 4  # smeared both ways
    ball, _ = BallTracker().update(blurred)
    assert math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]) < 0.5


def test_lens_distortion_moves_the_image_and_the_truth_together():
    straight = RigRenderer(RIG, seed=1)
    barrel = RigRenderer(RIG, seed=1, distortion=(-0.3, 0.08, 0, 0, 0))
    xy = (0.12, 0.15)
    _, t0 = straight.render(xy)
    frame, t1 = barrel.render(xy)
    assert math.hypot(t1["u_px"] - t0["u_px"], t1["v_px"] - t0["v_px"]) > 5  # pulled toward the centre
    ball, _ = BallTracker().update(frame)
    assert math.hypot(ball.x - t1["u_px"], ball.y - t1["v_px"]) < 0.3


def test_jpeg_option_compresses():
    frame, _ = RigRenderer(RIG, options=RenderOptions(jpeg_quality=30)).render((0.0, 0.0))
    clean, _ = RigRenderer(RIG, options=RenderOptions(noise_std=0.0)).render((0.0, 0.0))
    assert 0 < float(np.abs(frame.astype(int) - clean.astype(int)).mean()) < 10
    assert BallTracker().update(frame)[0] is not None


def test_simulated_rig_balances_on_rendered_frames_through_the_tracker():
    from ballplate.calibration.mapper_choice import choose_mapper
    from ballplate.control.registry import make_controller, make_estimator
    from ballplate.pipeline.loop import Pipeline
    from ballplate.sim import SimRig
    from ballplate.sim.actuator import SimActuator
    from ballplate.sim.opencv_camera import SimOpenCVCamera
    from ballplate.vision.locate import BallLocator

    sim = SimRig(RIG, seed=2, start_xy=(0.08, -0.05))
    sharp = RigRenderer(RIG, options=RenderOptions(), seed=3)  # blur is tested above; keep this quick
    camera = SimOpenCVCamera(sim, renderer=sharp)
    controller = make_controller("pid", RIG, RIG.control_period, None)
    loop = Pipeline(RIG, camera, BallLocator(BallTracker()), choose_mapper(RIG, mapping="camera").mapper,
                    make_estimator(RIG, controller), controller, SimActuator(RIG, sim))
    result = loop.run(2.0)
    recs = result.records
    assert len(recs) >= 110 and all(r.measured for r in recs)
    errors = [math.hypot(r.u - r.truth["u_px"], r.v - r.truth["v_px"]) for r in recs]
    assert math.sqrt(np.mean(np.square(errors))) < 0.3
    end = sim.state
    assert math.hypot(end.x, end.y) < 0.03  # from 94 mm off centre to within 30 mm in 2 s
