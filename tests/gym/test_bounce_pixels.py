"""The bounce environment's pixel observations: the API contract, and frames that carry the ball's
position and height as the camera model projects the simulator's truth."""

import math

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from scipy import ndimage  # noqa: E402

from ballplate.core.config import load_rig  # noqa: E402
from ballplate.geometry.camera import PinholeCamera, plate_frame  # noqa: E402
from ballplate.gym import BOUNCE_ID, BounceEnv, EnvError  # noqa: E402
from ballplate.sim.plant import HELD_OUT_SEEDS  # noqa: E402

RIG = load_rig("bounce")
HOME = RIG.geometry.home_height
BALL_R = RIG.ball.diameter_mm / 2000.0
ORANGE_MARGIN = 60  # red less blue (DN): the orange ball is ~220, the grey plate 8, its shadow less


def ball_blob(frame: np.ndarray) -> tuple[float, float, float] | None:
    """(u, v, radius px) of the largest orange blob in a BGR frame: its centroid and the radius of
    the disc of its area (glare holes filled). Plain thresholding, not the loop's tracker."""
    mask = frame[..., 2].astype(int) - frame[..., 0].astype(int) > ORANGE_MARGIN
    labels, n = ndimage.label(mask)
    if n == 0:
        return None
    sizes = ndimage.sum(mask, labels, range(1, n + 1))
    blob = ndimage.binary_fill_holes(labels == 1 + int(np.argmax(sizes)))
    rows, cols = np.nonzero(blob)
    return float(cols.mean()), float(rows.mean()), math.sqrt(len(rows) / math.pi)


def projected_ball(camera: PinholeCamera, truth: dict) -> tuple[float, float, float, float]:
    """(u, v, radius px, height m) of the ball the frame was captured of: its centre (one radius
    above its lowest point) projected by the pinhole model, and a sphere's image radius
    f R / sqrt(d^2 - R^2) at distance d from the optical centre."""
    height = truth.get("ball_height_mm", 0.0) / 1000.0
    R, origin = plate_frame(RIG, (truth["height"], truth["roll"], truth["pitch"]))
    centre = origin + R @ np.array([truth["x"], truth["y"], BALL_R + height])
    u, v = camera.project(centre[None, :])[0]
    d = float(np.linalg.norm(centre - camera.c_b))
    return float(u), float(v), camera.K[0, 0] * BALL_R / math.sqrt(d * d - BALL_R * BALL_R), height


def test_pixels_pass_the_env_checker_with_the_frame_as_the_space():
    env = BounceEnv(RIG, duration_s=0.5, observation="pixels")
    assert env.camera == "opencv"
    assert env.observation_space.shape == (RIG.camera.height_px, RIG.camera.width_px, 3)
    assert env.observation_space.dtype == np.uint8
    check_env(env, skip_render_check=True)
    env.close()


def test_the_id_takes_the_pixel_option():
    env = gymnasium.make(BOUNCE_ID, duration_s=0.5, observation="pixels")
    frame, info = env.reset(seed=3)
    assert frame.shape == (208, 316, 3) and frame.dtype == np.uint8 and env.action_space.shape == (3,)
    assert "state" in info and "ref" in info  # the 3D estimate stays in info
    env.close()


def test_the_frames_show_the_ball_where_the_camera_model_projects_the_truth_and_larger_when_higher():
    """Held-out plant 0 (its camera errors included), the ball dropped from 30 mm and the plate tilted so
    it also rolls: every frame's orange blob sits where the camera model projects the simulator's ball
    of that capture, and its radius grows with the ball's height as f R / sqrt(d^2 - R^2) says."""
    env = BounceEnv(RIG, duration_s=1.0, observation="pixels")
    frame, info = env.reset(options={"plant": "held-out", "index": 0})
    assert info["plant"] == f"random:{HELD_OUT_SEEDS[0]}" and info["start"] == (0.0, 0.0)
    camera = PinholeCamera.nominal(env.loop.sim.params.camera_rig(RIG))
    seen, done = [], False
    while not done:
        seen.append((ball_blob(frame), projected_ball(camera, env.loop.tap.observation.truth)))
        frame, _, terminated, truncated, _ = env.step(np.array([0.0, 0.02, HOME], dtype=np.float32))
        done = terminated or truncated
    env.close()
    blobs = np.array([b for b, _ in seen])
    truth = np.array([p for _, p in seen])
    assert len(seen) > 50
    # where: sub-pixel agreement while the ball falls, hops and rolls (measured: at most 0.25 px)
    assert np.max(np.hypot(blobs[:, 0] - truth[:, 0], blobs[:, 1] - truth[:, 1])) < 0.5
    assert np.ptp(truth[:, 1]) > 5.0  # it moved across the image
    # how high: the hops take it from the plate to 30 mm, 0.9 px of radius on this camera
    assert truth[:, 3].max() > 0.025 and truth[:, 3].min() < 0.001
    slope, bias = np.polyfit(truth[:, 2], blobs[:, 2], 1)
    assert slope == pytest.approx(1.0, abs=0.2)
    assert np.corrcoef(truth[:, 3], blobs[:, 2])[0, 1] > 0.9  # the blob grows as the ball rises
    residual = blobs[:, 2] - (slope * truth[:, 2] + bias)
    assert np.max(np.abs(residual)) < 0.15


def test_the_pixel_option_changes_only_the_observation():
    """Same seeds, same actions: the pixel env's loop (its 3D estimate in ``info``, its truth) is the
    state env's on the same OpenCV camera, step for step."""
    actions = [np.array([0.0, 0.004 * (k % 3), HOME + 0.001 * (k % 2)], dtype=np.float32) for k in range(12)]
    runs = []
    for observation in ("state", "pixels"):
        env = BounceEnv(RIG, duration_s=0.5, camera="opencv", observation=observation)
        obs, info = env.reset(seed=7)
        steps = [(info["state"], obs)]
        for a in actions:
            obs, reward, _, _, info = env.step(a)
            steps.append((info["state"], reward))
        runs.append((steps, env.loop.sim.state))
        env.close()
    (state_steps, state_truth), (pixel_steps, pixel_truth) = runs
    assert [s for s, _ in state_steps] == [s for s, _ in pixel_steps]
    assert [r for _, r in state_steps[1:]] == [r for _, r in pixel_steps[1:]]
    assert state_truth == pixel_truth
    est = state_steps[0][0]
    assert np.array_equal(state_steps[0][1], [est.x, est.y, est.vx, est.vy, est.z, est.vz, 0.0, 0.0, 0.030])


def test_pixels_need_the_opencv_camera():
    with pytest.raises(EnvError, match="opencv"):
        BounceEnv(RIG, observation="pixels", camera="pixy2")
    with pytest.raises(EnvError, match="unknown observation"):
        BounceEnv(RIG, observation="depth")
