"""A recording's measurements re-mapped at another plate pose: the pose each frame was mapped at, and the
mapping's derivative, against the camera's own projection of a ball on a plate at a known pose."""

import math

import numpy as np
import pytest

from ballplate.calibration.calibfile import CalibrationData, CameraSection
from ballplate.calibration.pose_remap import mapped_poses, pose_sensitivity, recorded_mapper
from ballplate.core.config import RigConfig
from ballplate.geometry.camera import PinholeCamera
from ballplate.geometry.mapping import CameraMapper, PaperLinearMapper
from ballplate.geometry.projection import BallProjector

RIG = RigConfig()
HOME = RIG.geometry.home_height


def test_each_frame_is_mapped_at_the_last_pose_commanded_by_its_capture():
    t_cmd = np.array([0.5, 0.1, 0.3])  # out of order, as rows may be
    poses = np.array([[0.05, 0.5, 0.6], [0.05, 0.1, 0.2], [0.05, 0.3, 0.4]])
    got = mapped_poses(np.array([0.0, 0.1, 0.2, 0.3, 0.45, 0.9]), t_cmd, poses, HOME)
    assert got.tolist() == [[HOME, 0.0, 0.0], [0.05, 0.1, 0.2], [0.05, 0.1, 0.2], [0.05, 0.3, 0.4],
                            [0.05, 0.3, 0.4], [0.05, 0.5, 0.6]]


def _seen(x, y, pose):
    """The blob centre the rig's nominal camera sees of a rolling ball at plate (x, y) m, the plate at ``pose``."""
    proj = BallProjector(PinholeCamera.nominal(RIG), RIG)
    u, v, su, sv, _, _ = proj.silhouette(x, y, RIG.ball.radius, *pose)
    return su, sv


@pytest.mark.parametrize("x, y", [(0.0, 0.0), (0.08, -0.05), (-0.12, 0.1)])
def test_a_pixel_re_mapped_by_the_derivative_lands_where_the_ball_was(x, y):
    """A ball seen on a plate at ``true`` but mapped at a pose 0.3 deg off (as the loop maps at the pose it
    commanded): the derivative times the difference takes it back to where it was, to a micrometre."""
    mapper = CameraMapper(RIG).with_silhouette()
    true = (HOME, math.radians(0.6), math.radians(-0.4))
    used = (HOME, math.radians(0.9), math.radians(-0.7))
    u, v = _seen(x, y, true)
    measured = np.array([mapper.to_plate(u, v, used)])
    assert np.abs(measured[0] - (x, y)).max() > 5e-5  # mapped at the wrong pose, it is off by tens of um
    jac = pose_sensitivity(mapper, np.array([[u, v]]), np.array([used]), measured)
    back = measured[0] + jac[0] @ (np.array(true[1:]) - np.array(used[1:]))
    assert back == pytest.approx([x, y], abs=1.5e-6)


def test_rows_it_cannot_reproduce_and_mappings_that_ignore_the_pose_get_no_derivative():
    mapper = CameraMapper(RIG).with_silhouette()
    u, v = _seen(0.05, 0.05, (HOME, 0.0, 0.0))
    here = mapper.to_plate(u, v, (HOME, 0.0, 0.0))
    pixels = np.array([[u, v], [u, v], [math.nan, math.nan]])
    poses = np.tile([HOME, 0.0, 0.0], (3, 1))
    measured = np.array([here, (here[0] + 1e-3, here[1]), (math.nan, math.nan)])  # the second: another mapping's
    jac = pose_sensitivity(mapper, pixels, poses, measured)
    assert np.abs(jac[0]).max() > 0.01 and not jac[1].any() and not jac[2].any()
    linear = PaperLinearMapper(RIG)
    flat = np.array([linear.to_plate(u, v)])
    assert not pose_sensitivity(linear, pixels[:1], poses[:1], flat).any()
    assert not pose_sensitivity(None, pixels, poses, measured).any()


def test_the_mapping_is_the_one_the_recording_names():
    assert isinstance(recorded_mapper({"mapping": {"kind": "camera"}}, RIG), CameraMapper)
    assert recorded_mapper({"mapping": {"kind": "paper-linear"}}, RIG) is None
    assert recorded_mapper({}, RIG) is None
    # a calibration it cannot read back is no mapping to re-map with
    assert recorded_mapper({"mapping": {"kind": "calibration"}, "calibration": {"format": "nope"}}, RIG) is None


def test_a_recorded_calibration_is_mapped_with_its_own_camera():
    """The calibration a live run recorded in its metadata (the file's content): its intrinsics, not the nominal ones."""
    nominal = PinholeCamera.nominal(RIG)
    K = nominal.K.copy()
    K[0, 0] *= 1.05  # a focal length 5 % off the nominal camera's
    data = CalibrationData("board", "test", "2026-01-01", CameraSection(nominal.width, nominal.height, K,
                                                                          np.zeros(5), 0.2))
    mapper = recorded_mapper({"mapping": {"kind": "calibration"}, "calibration": {"path": "gone.toml",
                                                                                  **data.to_dict()}}, RIG)
    assert mapper.camera.K[0, 0] == pytest.approx(K[0, 0]) and mapper.camera.K[0, 0] != nominal.K[0, 0]
