"""Every pixel <-> plate mapper against a truth built in the test: a general camera, a thick plate, a tilt.

The rig's nominal camera looks straight down from the axis with a zero-skew,
lens-free K and the default plate has no thickness, so many terms of the
mappings multiply a zero there. Here the camera is turned and shifted off the
axis, has skew, and the plate is 6 mm thick: the truth is the forward
projection (``PinholeCamera.project``) of a plate point placed with the plate
frame written out below, and for blob centres the ellipse centre of a sphere's
image from its tangent cone, tan(t - a) and tan(t + a) averaged.
"""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from ballplate.core.config import RigConfig
from ballplate.geometry.camera import PinholeCamera
from ballplate.geometry.kinematics import rotation
from ballplate.geometry.mapping import (CameraMapper, PaperLinearMapper, PointMapper, SilhouetteCorrectedMapper,
                                        corrected)
from ballplate.geometry.silhouette import silhouette_centre

pytestmark = pytest.mark.exact

RIG0 = RigConfig()
RIG = RIG0.replace(geometry=dataclasses.replace(RIG0.geometry, plate_thickness_mm=6.0))
R_BALL = RIG.ball.radius
HOME = RIG.geometry.home_height
POSE = (0.040, 0.12, -0.09)
LENS = np.array([-0.2, 0.05, 0.001, -0.002, 0.01])
K = np.array([[280.0, 0.7, 150.0], [0.0, 276.0, 110.0], [0.0, 0.0, 1.0]])
POINTS = ((0.15, -0.1), (-0.2, 0.05), (0.01, 0.02), (-0.12, -0.17))


def _rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def camera(dist=None, rig=RIG):
    """Above the plate looking down, turned 0.3 rad about the vertical and tipped a few degrees, off the axis."""
    down = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    R = _rot(2, 0.3) @ down @ _rot(0, 0.06) @ _rot(1, -0.04)
    g = rig.geometry
    top = (g.home_height_mm + g.height_offset_mm + g.plate_thickness_mm) / 1000.0
    return PinholeCamera(316, 208, K.copy(), np.zeros(5) if dist is None else np.asarray(dist, float), R,
                         np.array([0.013, -0.009, top + 0.46]))


def ball_centre(x, y, pose, rig=RIG):
    """The ball centre in the base frame for plate (x, y): the top surface is thickness along the normal."""
    h, roll, pitch = pose
    R = rotation(roll, pitch)
    g = rig.geometry
    top = np.array([0.0, 0.0, h + g.height_offset_mm / 1000.0]) + R[:, 2] * (g.plate_thickness_mm / 1000.0)
    return top + R @ np.array([x, y, rig.ball.radius])


def blob_pixel(cam, centre_b, r):
    """Centre of a sphere's image (undistorted camera): the midpoint of tan(t - a), tan(t + a) on its radial line."""
    c = (centre_b - cam.c_b) @ cam.R_bc
    d = float(np.linalg.norm(c))
    t, a = math.acos(c[2] / d), math.asin(r / d)
    rho = (math.tan(t + a) + math.tan(t - a)) / 2.0
    q = math.hypot(c[0], c[1])
    xn, yn = rho * c[0] / q, rho * c[1] / q
    return cam.K[0, 0] * xn + cam.K[0, 1] * yn + cam.K[0, 2], cam.K[1, 1] * yn + cam.K[1, 2]


# ----------------------------------------------------------------- paper sketch
def test_paper_to_pixel_exact_values_and_inverse():
    m = PaperLinearMapper(RIG)  # 316 x 208 frame, centre (158, 104), 240 mm
    assert m.to_pixel(0.0, 0.0) == (158.0, 104.0)
    assert m.to_pixel(0.24, 0.24) == pytest.approx((316.0, 208.0), abs=1e-12)
    # x is along v and y along u: 0.12 m = a quarter of 2 radii, -0.06 m = an eighth
    assert m.to_pixel(0.12, -0.06) == pytest.approx((158.0 - 316 / 8, 104.0 + 208 / 4), abs=1e-12)
    other = PaperLinearMapper(RIG, centre_px=(10.0, 20.0), radius_mm=100.0)
    assert other.to_pixel(0.05, 0.1) == pytest.approx((10.0 + 316 / 2, 20.0 + 208 / 4), abs=1e-12)
    assert other.to_plate(10.0 + 316 / 2, 20.0 + 208 / 4) == pytest.approx((0.05, 0.1), abs=1e-15)


# ----------------------------------------------------------------- camera mapping
@pytest.mark.parametrize("dist", [None, LENS])
def test_camera_to_plate_inverts_the_projection_on_a_general_camera(dist):
    cam = camera(dist)
    m = CameraMapper(RIG, cam)
    for pose in (POSE, (0.035, -0.15, 0.1)):
        for x, y in POINTS:
            u, v = cam.project(ball_centre(x, y, pose)[None])[0]
            assert m.to_plate(u, v, pose) == pytest.approx((x, y), abs=1e-11)
            assert m.to_pixel(x, y, pose) == pytest.approx((u, v), abs=1e-9)
    # no pose: the home pose, level
    u, v = cam.project(ball_centre(0.1, -0.05, (HOME, 0.0, 0.0))[None])[0]
    assert m.to_plate(u, v) == pytest.approx((0.1, -0.05), abs=1e-11)
    assert m.to_pixel(0.1, -0.05) == pytest.approx((u, v), abs=1e-9)


def test_camera_many_equals_the_truth_and_takes_one_pixel():
    cam = camera(LENS)
    m = CameraMapper(RIG, cam)
    pts = np.array(POINTS)
    px = cam.project(np.array([ball_centre(x, y, POSE) for x, y in POINTS]))
    assert m.to_plate_many(px, POSE) == pytest.approx(pts, abs=1e-11)
    home = cam.project(np.array([ball_centre(x, y, (HOME, 0.0, 0.0)) for x, y in POINTS]))
    assert m.to_plate_many(home) == pytest.approx(pts, abs=1e-11)
    one = m.to_plate_many(home[0])
    assert one.shape == (1, 2) and one[0] == pytest.approx(pts[0], abs=1e-11)


def test_camera_default_is_the_nominal_camera():
    nominal = PinholeCamera.nominal(RIG)
    m = CameraMapper(RIG)
    assert m.name == "camera" and not m.silhouette
    u, v = nominal.project(ball_centre(0.07, 0.11, POSE)[None])[0]
    assert m.to_plate(u, v, POSE) == pytest.approx((0.07, 0.11), abs=1e-12)


def test_a_ray_parallel_to_the_plate_gives_nan():
    # looking along base +x from beside the plate: the principal ray never meets the level plate
    side = PinholeCamera(316, 208, K.copy(), np.zeros(5), np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0],
                                                                    [0.0, 1.0, 0.0]]), np.array([-0.5, 0.0, 0.2]))
    for m in (CameraMapper(RIG, side), CameraMapper(RIG, side, silhouette=True)):
        x, y = m.to_plate(150.0, 110.0, (HOME, 0.0, 0.0))
        assert math.isnan(x) and math.isnan(y)


# ----------------------------------------------------------------- closed-form silhouette
def test_silhouette_needs_an_undistorted_camera():
    with pytest.raises(ValueError, match=r"^CameraMapper\(silhouette=True\) needs an undistorted camera: "
                                         r"use vision\.perspective\.corrected\(\)$"):
        CameraMapper(RIG, camera(LENS), silhouette=True)


def test_silhouette_mapper_takes_blob_centres_to_the_plate():
    cam = camera()
    m = CameraMapper(RIG, cam, silhouette=True)
    raw = CameraMapper(RIG, cam)
    assert m.name == "camera+silhouette" and m.silhouette is True
    for pose in (POSE, (0.035, -0.15, 0.1)):
        for x, y in POINTS:
            pb = ball_centre(x, y, pose)
            u, v = blob_pixel(cam, pb, R_BALL)
            assert m.to_plate(u, v, pose) == pytest.approx((x, y), abs=1e-9)
            assert m.to_pixel(x, y, pose) == pytest.approx((u, v), abs=1e-9)
            # the uncorrected mapping is off by tens of micrometres to a few tenths of a millimetre here
            assert math.dist(raw.to_plate(u, v, pose), (x, y)) > 2e-5
    u, v = blob_pixel(cam, ball_centre(-0.15, 0.12, (HOME, 0.0, 0.0)), R_BALL)
    assert m.to_plate(u, v) == pytest.approx((-0.15, 0.12), abs=1e-9)
    assert m.to_pixel(-0.15, 0.12) == pytest.approx((u, v), abs=1e-9)


def test_silhouette_mapper_on_the_image_axes_and_on_a_wide_angle_camera():
    # the nominal orientation and no skew: a ball in the camera's y-z (x-z) plane images on u = cx (v = cy)
    down = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    k = np.array([[270.0, 0.0, 158.0], [0.0, 270.0, 104.0], [0.0, 0.0, 1.0]])
    cam = PinholeCamera(316, 208, k, np.zeros(5), down, np.array([0.013, -0.009, 0.6]))
    m = CameraMapper(RIG, cam, silhouette=True)
    level = (HOME, 0.0, 0.0)
    u, v = blob_pixel(cam, ball_centre(0.16, -0.009, level), R_BALL)
    assert u == 158.0 and v > 150.0
    assert m.to_plate(u, v, level) == pytest.approx((0.16, -0.009), abs=1e-9)
    u, v = blob_pixel(cam, ball_centre(0.013, -0.2, level), R_BALL)
    assert v == 104.0 and u < 50.0
    assert m.to_plate(u, v, level) == pytest.approx((0.013, -0.2), abs=1e-9)
    # 120 degrees across the frame, 10 cm above the ball: rays more than 45 degrees off the axis
    wide = np.array([[60.0, 0.0, 158.0], [0.0, 60.0, 104.0], [0.0, 0.0, 1.0]])
    top = ball_centre(0.0, 0.0, level)[2]
    cam = PinholeCamera(316, 208, wide, np.zeros(5), down, np.array([0.0, 0.0, top + 0.1]))
    m = CameraMapper(RIG, cam, silhouette=True)
    for x, y in ((0.15, 0.0), (0.14, 0.05), (-0.12, -0.09)):
        u, v = blob_pixel(cam, ball_centre(x, y, level), R_BALL)
        assert 0 <= u <= 316 and 0 <= v <= 208
        assert m.to_plate(u, v, level) == pytest.approx((x, y), abs=1e-9)


def test_silhouette_mapper_with_the_camera_on_the_ball_centre_plane():
    # zero range along every ray: no correction possible, the hit is the camera itself
    rig = RIG0.replace(geometry=dataclasses.replace(RIG0.geometry, height_offset_mm=0.0, plate_thickness_mm=0.0))
    down45 = np.array([[0.0, 0.8, 0.6], [1.0, 0.0, 0.0], [0.0, 0.6, -0.8]])
    cam = PinholeCamera(316, 208, K.copy(), np.zeros(5), down45, np.array([0.013, -0.009, 0.5 + rig.ball.radius]))
    m = CameraMapper(rig, cam, silhouette=True)
    assert m.to_plate(150.0, 110.0, (0.5, 0.0, 0.0)) == pytest.approx((0.013, -0.009), abs=1e-15)


def test_with_silhouette_is_the_same_camera_corrected():
    cam = camera()
    m = CameraMapper(RIG, cam).with_silhouette()
    assert isinstance(m, CameraMapper) and m.silhouette is True and m.camera is cam and m.rig is RIG
    u, v = blob_pixel(cam, ball_centre(0.15, -0.1, POSE), R_BALL)
    assert m.to_plate(u, v, POSE) == pytest.approx((0.15, -0.1), abs=1e-9)


# ----------------------------------------------------------------- traced silhouette (a lens)
def test_traced_silhouette_mapper_on_a_lens_camera():
    cam = camera(LENS)
    raw = CameraMapper(RIG, cam)
    m = SilhouetteCorrectedMapper(raw)
    assert m.name == "camera+silhouette" and m.inner is raw and m.camera is cam and m.radius == R_BALL
    for pose, xy in ((POSE, (0.15, -0.1)), ((0.035, -0.15, 0.1), (-0.2, 0.05)), (None, (0.01, -0.18))):
        pb = ball_centre(*xy, pose or (HOME, 0.0, 0.0))
        u, v = silhouette_centre(cam, pb, R_BALL)
        assert m.to_pixel(*xy, pose) == pytest.approx((u, v), abs=1e-9)
        assert m.to_plate(u, v, pose) == pytest.approx(xy, abs=1e-9)
        assert math.dist(raw.to_plate(u, v, pose), xy) > 2e-5


def test_traced_silhouette_guesses_through_the_inner_mapping():
    # the inner's own (fast, scalar) mapping makes the guesses, not only the final answer
    raw = CameraMapper(RIG, camera(LENS))
    calls = []

    def counting(u, v, pose=None):
        calls.append((u, v))
        return raw.to_plate(u, v, pose)

    inner = SimpleNamespace(camera=raw.camera, rig=RIG, lift=R_BALL, to_plate=counting)
    xy = SilhouetteCorrectedMapper(inner).to_plate(200.0, 60.0, POSE)
    assert len(calls) > 1
    assert xy == pytest.approx(SilhouetteCorrectedMapper(raw).to_plate(200.0, 60.0, POSE), abs=1e-12)


def test_traced_silhouette_name_of_an_unnamed_inner():
    inner = SimpleNamespace(camera=camera(), rig=RIG, lift=R_BALL)
    assert SilhouetteCorrectedMapper(inner).name == "camera+silhouette"
    inner.name = "mine"
    assert SilhouetteCorrectedMapper(inner).name == "mine+silhouette"


# ----------------------------------------------------------------- corrected()
def test_corrected_picks_the_right_correction():
    plain = CameraMapper(RIG, camera())
    fast = corrected(plain)
    assert isinstance(fast, CameraMapper) and fast.silhouette is True and fast.camera is plain.camera
    assert corrected(fast) is fast  # already corrected
    lens = CameraMapper(RIG, camera(LENS))
    traced = corrected(lens)
    assert isinstance(traced, SilhouetteCorrectedMapper) and traced.inner is lens
    assert corrected(traced) is traced
    duck = SimpleNamespace(camera=camera(), rig=RIG, lift=R_BALL, to_plate=plain.to_plate)
    wrapped = corrected(duck)
    assert isinstance(wrapped, SilhouetteCorrectedMapper) and wrapped.inner is duck
    for missing in ("camera", "rig", "lift"):
        partial = SimpleNamespace(**{k: v for k, v in vars(duck).items() if k != missing})
        assert corrected(partial) is partial
    paper = PaperLinearMapper(RIG)
    assert corrected(paper) is paper


# ----------------------------------------------------------------- Pixy2 point calibration
def points_mapper():
    # x = (u' - 100) / 1000 / w, y = (v' - 50) / 500 / w with w = 1 + (u' - 100) / 10000
    H = [[0.001, 0.0, -0.1], [0.0, 0.002, -0.1], [0.0001, 0.0, 0.99]]
    return PointMapper(SimpleNamespace(H=H, k1=1e-4, centre_px=(100.0, 50.0)))


def test_points_mapper_exact_values():
    m = points_mapper()
    assert m.to_plate(100.0, 50.0) == pytest.approx((0.0, 0.0), abs=1e-15)
    # (110, 50): d = (10, 0), |d|^2 = 100, radial factor 1.01 -> u' = 110.1; w = 1.00101
    assert m.to_plate(110.0, 50.0) == pytest.approx((0.0101 / 1.00101, 0.0), rel=1e-12, abs=1e-15)
    # (100, 40): d = (0, -10) -> v' = 39.9, w = 1
    assert m.to_plate(100.0, 40.0) == pytest.approx((0.0, -0.0202), rel=1e-12)
    # (103, 54): d = (3, 4), |d|^2 = 25, factor 1.0025 -> (103.0075, 54.01), w = 1.00030075
    w = 1.0 + 3.0075 / 10000
    assert m.to_plate(103.0, 54.0) == pytest.approx((0.0030075 / w, 0.00802 / w), rel=1e-12)
    many = m.to_plate_many(np.array([[110.0, 50.0], [100.0, 40.0], [103.0, 54.0]]))
    assert many == pytest.approx(np.array([[0.0101 / 1.00101, 0.0], [0.0, -0.0202], [0.0030075 / w, 0.00802 / w]]),
                                 rel=1e-12, abs=1e-15)
    two = m.to_plate_many(np.array([[110.0, 50.0], [103.0, 54.0]]))  # rows of different radii
    assert two == pytest.approx(np.array([[0.0101 / 1.00101, 0.0], [0.0030075 / w, 0.00802 / w]]), rel=1e-12)
    assert m.to_plate_many([103.0, 54.0]) == pytest.approx(np.array([[0.0030075 / w, 0.00802 / w]]), rel=1e-12)
    assert isinstance(m.to_plate(103.0, 54.0)[0], float)


def test_points_mapper_to_pixel_inverts():
    m = points_mapper()
    assert m.to_pixel(0.0101 / 1.00101, 0.0) == pytest.approx((110.0, 50.0), abs=1e-9)
    w = 1.0 + 3.0075 / 10000
    assert m.to_pixel(0.0030075 / w, 0.00802 / w) == pytest.approx((103.0, 54.0), abs=1e-9)
    for u, v in ((80.0, 75.0), (130.0, 30.0), (115.0, 62.0)):  # k1 |d|^2 up to 0.13
        x, y = m.to_plate(u, v)
        back = m.to_pixel(x, y)
        assert back == pytest.approx((u, v), abs=1e-9)
        assert all(isinstance(c, float) for c in back)


def test_points_mapper_works_in_double_precision_from_a_single_precision_homography():
    H = np.array([[0.001, 0.0, -0.1], [0.0, 0.002, -0.1], [0.0001, 0.0, 0.99]], np.float32)
    m = PointMapper(SimpleNamespace(H=H, k1=1e-4, centre_px=(100.0, 50.0)))
    for u, v in ((80.0, 75.0), (130.0, 30.0), (115.0, 62.0)):
        assert m.to_pixel(*m.to_plate(u, v)) == pytest.approx((u, v), abs=1e-9)
