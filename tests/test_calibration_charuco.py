"""A ChArUco calibration from rendered views, some of them partial (part of the board off the frame)."""

import numpy as np

from ballplate.calibration.boards import BoardSpec
from ballplate.calibration.intrinsics import calibrate
from ballplate.calibration.render import random_board_poses, render_view
from ballplate.calibration.run import detect_views

SIZE = (400, 300)
K = np.array([[380.0, 0.0, 203.0], [0.0, 381.0, 148.5], [0.0, 0.0, 1.0]])
DIST = np.array([-0.15, 0.04, 0.0, 0.0, 0.0])


def test_charuco_calibration_with_partial_views():
    spec = BoardSpec.parse("charuco:6x5:30:22:DICT_4X4_50")
    rng = np.random.default_rng(11)
    poses = random_board_poses(spec, K, DIST, SIZE, 8, rng, distance_m=(0.35, 0.6), max_tilt_deg=45)
    # push three boards half out of the frame: partial views must still count
    for i, side in ((1, 1), (4, -1), (6, 1)):
        R, t = poses[i]
        poses[i] = (R, t + np.array([side * 0.09, 0.0, 0.0]))
    views = [(f"v{i}", render_view(spec, K, DIST, SIZE, R, t, supersample=2, rng=rng))
             for i, (R, t) in enumerate(poses)]
    ds = detect_views(spec, views, "charuco", progress=False)
    counts = {d.name: d.count for d in ds.detections}
    assert len(counts) == 8, ds.rejections
    assert min(counts[n] for n in ("v1", "v4", "v6")) < spec.corner_count  # partial
    intr = calibrate(ds.detections)
    assert abs(intr.K[0, 0] / K[0, 0] - 1) < 0.01 and abs(intr.K[1, 1] / K[1, 1] - 1) < 0.01
    assert abs(intr.K[0, 2] - K[0, 2]) < 2 and abs(intr.K[1, 2] - K[1, 2]) < 2
    assert intr.rms_px < 0.3
