"""The ball's 3D centre from its image's size, against the closed-form image of a sphere.

The image of a sphere is the conic of its tangent cone: with C its centre in the
camera frame and r its radius, the rays x with (x . C)^2 = |x|^2 (|C|^2 - r^2).
Here that conic is built as a 3x3 matrix and its centre and bounding box read off
its inverse (the dual conic) -- none of the ellipse formulas the code inverts.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from ballplate.core.config import load_rig
from ballplate.core.errors import BallplateError
from ballplate.geometry.ball_range import range_per_pixel
from ballplate.geometry.camera import PinholeCamera, plate_frame
from ballplate.geometry.mapping import CameraMapper, PaperLinearMapper, SilhouetteCorrectedMapper, require_height
from sphere_images import pixy_box, sphere_image

RIG = load_rig(None)
R_BALL = RIG.ball.radius


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = [k for k in range(3) if k != axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def _camera(width: int, height: int) -> PinholeCamera:
    """The nominal camera with unequal focal lengths, an offset principal point and a tilted axis."""
    cam = PinholeCamera.nominal(replace(RIG, camera=replace(RIG.camera, width_px=width, height_px=height)))
    f = cam.K[0, 0]
    K = np.array([[f, 0.0, width / 2.0 + 3.0], [0.0, 1.004 * f, height / 2.0 - 2.0], [0.0, 0.0, 1.0]])
    return PinholeCamera(width, height, K, np.zeros(5), cam.R_bc @ _rot(0, 0.02) @ _rot(1, -0.015), cam.c_b)


POSES = [(RIG.geometry.home_height, 0.0, 0.0), (RIG.geometry.home_height + 0.012, 0.06, -0.04)]
# the centre, and near the rim along the image's long axis and its diagonal (in view at 316x208)
SPOTS = [(0.0, 0.0), (0.005, -0.008), (0.0, 0.21), (0.0, -0.2), (0.12, 0.18), (-0.13, -0.16)]


@pytest.mark.parametrize("size", [(316, 208), (640, 480)])
@pytest.mark.parametrize("pose", POSES)
def test_exact_sphere_images_give_the_centre_to_a_nanometre(size, pose):
    cam = _camera(*size)
    mapper = CameraMapper(RIG, cam)
    R, origin = plate_frame(RIG, pose)
    for x, y in SPOTS:
        for lift in (0.0, 0.005, 0.03, 0.08):
            truth = np.array([x, y, R_BALL + lift])
            u, v, w, h = sphere_image(cam, origin + R @ truth, R_BALL)
            got = mapper.to_plate_3d(u, v, (w, h), pose)
            assert np.max(np.abs(np.array(got) - truth)) < 1e-9, (x, y, lift, got)


def test_the_silhouette_offset_is_taken_out_in_3d():
    """Near the rim the ellipse's centre is not the projected centre: intersecting its ray
    with the ball's height alone would miss by a fraction of a millimetre."""
    cam = _camera(640, 480)
    pose = POSES[0]
    R, origin = plate_frame(RIG, pose)
    truth = np.array([0.0, 0.2, R_BALL + 0.04])
    u, v, w, h = sphere_image(cam, origin + R @ truth, R_BALL)
    centre_px = cam.project((origin + R @ truth)[None])[0]
    assert math.hypot(u - centre_px[0], v - centre_px[1]) > 0.3  # the offset is real here
    got = CameraMapper(RIG, cam).to_plate_3d(u, v, (w, h), pose)
    assert np.max(np.abs(np.array(got) - truth)) < 1e-9


def test_whole_pixel_boxes_stay_within_the_stated_floor():
    """One pixel of width is D^2 / (2 f r) of range (the module's floor, 17.7 mm at 316x208 on the
    axis); the whole-pixel box is within a pixel of the ellipse's extent plus one, so no height
    error exceeds that, and on average the error is a fraction of it."""
    cam = PinholeCamera.nominal(RIG)
    assert range_per_pixel(cam, R_BALL, RIG.camera.height_mm / 1000.0 - R_BALL) == pytest.approx(0.0177, abs=2e-4)
    mapper = CameraMapper(RIG, cam)
    pose = POSES[0]
    R, origin = plate_frame(RIG, pose)
    rng = np.random.default_rng(3)
    scaled = []
    for _ in range(400):
        truth = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), R_BALL + rng.uniform(0.0, 0.08)])
        centre_b = origin + R @ truth
        bu, bv, bw, bh = pixy_box(*sphere_image(cam, centre_b, R_BALL))
        got = mapper.to_plate_3d(bu, bv, (bw - 1.0, bh - 1.0), pose)
        floor = range_per_pixel(cam, R_BALL, float(np.linalg.norm(centre_b - cam.c_b)))
        scaled.append((got[2] - truth[2]) / floor)
    scaled = np.abs(np.array(scaled))
    assert scaled.max() <= 1.05, scaled.max()
    rms = math.sqrt(np.mean(scaled ** 2))
    assert 0.15 < rms < 0.45, rms  # about sqrt(1/12) px of mean width: two whole-pixel ends, twice


@pytest.mark.parametrize("pose", POSES + [None])
def test_the_traced_silhouette_wrapper_gives_the_same_3d_centre(pose):
    """The wrapper's 3D centre is the exact ellipse's too (None: the home pose, POSES[0])."""
    cam = _camera(640, 480)
    mapper = SilhouetteCorrectedMapper(CameraMapper(RIG, cam))
    R, origin = plate_frame(RIG, pose or POSES[0])
    for x, y in SPOTS:
        for lift in (0.0, 0.03):
            truth = np.array([x, y, R_BALL + lift])
            u, v, w, h = sphere_image(cam, origin + R @ truth, R_BALL)
            assert np.max(np.abs(np.array(mapper.to_plate_3d(u, v, (w, h), pose)) - truth)) < 1e-9, (x, y, lift)


def test_the_home_pose_is_the_default_in_3d():
    cam = _camera(316, 208)
    R, origin = plate_frame(RIG, POSES[0])
    truth = np.array([0.05, -0.04, R_BALL + 0.02])
    u, v, w, h = sphere_image(cam, origin + R @ truth, R_BALL)
    assert np.max(np.abs(np.array(CameraMapper(RIG, cam).to_plate_3d(u, v, (w, h))) - truth)) < 1e-9


NO_SIZE = "height: the camera's observations carry no ball size (a replayed pixel without blocks or frames)"


@pytest.mark.parametrize("make", [lambda: CameraMapper(RIG), lambda: SilhouetteCorrectedMapper(CameraMapper(RIG))])
def test_height_without_a_size_is_a_one_line_error(make):
    mapper = make()
    with pytest.raises(BallplateError) as err:
        mapper.to_plate_3d(158.0, 104.0, None)
    assert str(err.value) == NO_SIZE
    with pytest.raises(BallplateError, match="positive size"):
        mapper.to_plate_3d(158.0, 104.0, (0.0, 12.0))


def test_a_height_is_refused_before_the_run_without_a_camera_or_a_size():
    no_camera = ("mapping has no camera (K, distortion, plate pose) to measure it with; use a camera calibration")
    with pytest.raises(BallplateError) as err:
        require_height(PaperLinearMapper(RIG), True)
    assert str(err.value) == f"height: the paper-linear {no_camera}"
    with pytest.raises(BallplateError) as err:
        require_height(object(), True)
    assert str(err.value) == f"height: the chosen {no_camera}"
    no_size = "gives no ball size (pixels only); it needs frames for the tracker or blocks with their width and height"
    with pytest.raises(BallplateError) as err:
        require_height(CameraMapper(RIG), False)
    assert str(err.value) == f"height: the source {no_size}"
    with pytest.raises(BallplateError) as err:
        require_height(SilhouetteCorrectedMapper(CameraMapper(RIG)), False, "the replay")
    assert str(err.value) == f"height: the replay {no_size}"
    for mapper in (CameraMapper(RIG), CameraMapper(RIG).with_silhouette(), SilhouetteCorrectedMapper(CameraMapper(RIG))):
        assert require_height(mapper, True) is None
