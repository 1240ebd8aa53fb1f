"""OpenCV's own sample photos must give OpenCV's published calibration (its test tolerances)."""

import copy
from pathlib import Path

import numpy as np
import pytest

from ballplate.calibration.boards import BoardSpec
from ballplate.calibration.intrinsics import calibrate
from ballplate.calibration.run import detect_views
from ballplate.calibration.views import open_views

DATA = Path(__file__).resolve().parents[2] / "datasets" / "opencv-chessboard-left"
# opencv/opencv modules/calib3d/misc/python/test/test_calibration.py
RMS_REF = 0.196334638034
K_REF = np.array([[532.80992189, 0.0, 342.4952186], [0.0, 532.93346422, 233.8879292], [0.0, 0.0, 1.0]])
DIST_REF = np.array([-2.81325576e-01, 2.91130406e-02, 1.21234330e-03, -1.40825372e-04, 1.54865844e-01])


@pytest.fixture(scope="module")
def detected():
    """The 13 views detected once for both tests (detection is most of their time); each test gets a copy."""
    return detect_views(BoardSpec.parse("chessboard:9x6:1"), open_views(DATA), "left", progress=False)


def test_reproduces_opencv_reference(detected):
    ds = copy.deepcopy(detected)
    assert len(ds.detections) == 13 and not ds.rejections
    intr = calibrate(ds.detections)
    assert intr.rejected == []  # no view of OpenCV's set is an outlier
    assert abs(intr.rms_px - RMS_REF) < 0.01  # eps
    assert np.abs(intr.K - K_REF).sum() < 10.0  # normCamEps, L1
    assert np.abs(intr.dist - DIST_REF).sum() < 0.05  # normDistEps, L1
    assert len(intr.view_errors_px) == 13 and max(intr.view_errors_px) < 0.3
    assert 0.3 < intr.coverage < 1.0


def test_outlier_view_is_dropped(detected):
    """Corrupt one view's corners: it must be named and dropped, and the rest still match OpenCV."""
    ds = copy.deepcopy(detected)
    bad = ds.detections[4]
    rng = np.random.default_rng(1)
    bad.image_points = bad.image_points + rng.normal(0, 3.0, bad.image_points.shape)
    intr = calibrate(ds.detections)
    assert [n for n, _ in intr.rejected] == [bad.name]
    assert bad.name not in intr.views
    assert np.abs(intr.K - K_REF).sum() < 10.0
