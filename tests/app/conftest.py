"""Fixtures the live-rig tests share."""

import pytest

from ballplate.calibration.calibfile import CalibrationData, CameraSection
from ballplate.core.config import load_rig
from ballplate.geometry.camera import PinholeCamera


@pytest.fixture
def nominal_calibration(tmp_path):
    """The virtual rig's camera is the rig's nominal one: calibrate it exactly."""
    cam = PinholeCamera.nominal(load_rig())
    path = tmp_path / "calibration.toml"
    CalibrationData(board="nominal", source="test", camera=CameraSection(cam.width, cam.height, cam.K,
                                                                         cam.dist, 0.0)).write(path)
    return path
