"""The simulated cameras see a ball in the air at its true size (Pixy2 blocks, rendered frames)."""

import dataclasses
import math

import numpy as np
import pytest

from ballplate.core.config import RigConfig
from ballplate.geometry.camera import PinholeCamera, plate_frame
from ballplate.sim import SimPixy2, SimRig
from ballplate.sim.opencv_camera import SimOpenCVCamera
from ballplate.vision.render import RenderOptions, RigRenderer
from ballplate.vision.tracker import BallTracker
from sphere_images import pixy_box, sphere_image

RIG = RigConfig()
QUIET = RIG.replace(camera=dataclasses.replace(RIG.camera, noise_px=0.0))
HOME = (RIG.geometry.home_height, 0.0, 0.0)


@pytest.mark.parametrize("lift", [0.0, 0.005, 0.03, 0.08])
@pytest.mark.parametrize("xy", [(0.0, 0.0), (0.1, -0.12), (-0.09, 0.15)])
def test_pixy2_block_is_the_whole_pixel_box_of_the_lifted_sphere(lift, xy):
    cam = SimPixy2(SimRig(QUIET, start_xy=(0.0, 0.0)))
    pose = (HOME[0] + 0.01, 0.04, -0.03)
    obs = cam.frame_of(xy[0], xy[1], pose, height=lift)
    R, origin = plate_frame(QUIET, pose)
    r = QUIET.ball.radius
    centre_b = origin + R @ np.array([xy[0], xy[1], r + lift])
    _, _, bw, bh = pixy_box(*sphere_image(cam.camera, centre_b, r))
    (block,) = obs.blocks
    assert (block.width, block.height) == (bw, bh)
    assert obs.truth.get("ball_height", 0.0) == lift


def test_a_lifted_ball_images_larger_by_the_inverse_distance():
    cam = SimPixy2(SimRig(QUIET, start_xy=(0.0, 0.0)))
    widths = [cam.frame_of(0.0, 0.0, HOME, height=h).blocks[0].width for h in (0.0, 0.08)]
    lens_to_centre = QUIET.camera.height_mm / 1000.0 - QUIET.ball.radius
    f, d = QUIET.camera.focal_px, 2 * QUIET.ball.radius
    assert widths[0] == math.floor(f * d / lens_to_centre) + 1
    assert widths[1] == math.floor(f * d / (lens_to_centre - 0.08)) + 1


def test_the_rig_cameras_take_the_ball_height_from_the_rig():
    """A plant that models flight has ``ball_height``; both cameras draw the ball where it is."""
    sim = SimRig(QUIET, start_xy=(0.0, 0.0))
    sim.ball_height = 0.06
    cam = SimPixy2(sim)
    obs = cam.read()
    assert obs.truth["ball_height"] == 0.06
    assert obs.blocks[0].width == math.floor(QUIET.camera.focal_px * 0.04 / (0.44 - 0.06)) + 1

    sim = SimRig(QUIET, start_xy=(0.0, 0.0))
    sim.ball_height = 0.06
    obs = SimOpenCVCamera(sim).read()
    assert obs.truth["ball_height_mm"] == pytest.approx(60.0)


def test_a_rolling_balls_frames_are_unchanged_by_the_height_argument():
    opts = RenderOptions(noise_std=0.0)
    a, ta = RigRenderer(RIG, options=opts).render((0.05, -0.04), HOME)
    b, tb = RigRenderer(RIG, options=opts).render((0.05, -0.04), HOME, height=0.0)
    assert np.array_equal(a, b) and ta == tb and "ball_height_mm" not in tb


def _rendered(lift, width=640, height=480, **opts):
    rig = RIG.replace(camera=dataclasses.replace(RIG.camera, width_px=width, height_px=height))
    renderer = RigRenderer(rig, options=RenderOptions.side_lit(azimuth_deg=30.0, elevation_deg=40.0,
                                                               noise_std=0.0, **opts))
    return renderer, renderer.render((0.03, -0.02), HOME, height=lift)


@pytest.mark.parametrize("lift", [0.0, 0.04, 0.08])
def test_rendered_ball_in_the_air_has_the_size_of_the_lifted_sphere(lift):
    renderer, (frame, truth) = _rendered(lift)
    R, origin = plate_frame(renderer.rig, HOME)
    r = RIG.ball.radius
    _, _, w, h = sphere_image(renderer.camera, origin + R @ np.array([0.03, -0.02, r + lift]), r)
    ball, _ = BallTracker().update(frame)
    assert ball is not None
    assert abs(ball.size_u - w) < 0.5 and abs(ball.size_v - h) < 0.5, (ball.size_u, ball.size_v, w, h)


def test_shadow_of_a_ball_in_the_air_falls_away_from_it_on_the_plate():
    """The light is 40 deg up: the shadow lies (r + lift) / tan(40 deg) from under the ball, on the plate."""
    renderer, (frame, truth) = _rendered(0.08)
    R, origin = plate_frame(renderer.rig, HOME)
    light = np.asarray(renderer.light)
    r = RIG.ball.radius
    centre = origin + R @ np.array([0.03, -0.02, r + 0.08])
    foot = centre - light * ((r + 0.08) / light[2])  # where the light's ray through the centre meets the plate
    u, v = renderer.camera.project(foot[None])[0]
    far = centre - light * (0.5 * (r + 0.08) / light[2])  # on the plate halfway toward the ball: lit
    u2, v2 = renderer.camera.project((far - np.array([0, 0, far[2] - origin[2]]))[None])[0]
    lum = frame.astype(float).mean(axis=2)
    shadow, lit = lum[int(round(v)), int(round(u))], lum[int(round(v2)), int(round(u2))]
    assert shadow < 0.5 * lit, (shadow, lit)
    # and the ball is not drawn there: the tracker finds it where its centre projects
    ball, _ = BallTracker().update(frame)
    assert math.hypot(ball.x - truth["centre_u_px"], ball.y - truth["centre_v_px"]) < 1.5
