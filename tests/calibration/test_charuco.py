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
    # eight views with corners good to about 0.1 px fix the principal point to a few pixels (3.0 px here;
    # the extra (5, 5) cornerSubPix that once followed detectBoard gave 1.x px on this set by chance:
    # its corners are no better, 0.1011 vs 0.1017 px RMS, benchmarks/bench_calibration.py --section charuco)
    assert abs(intr.K[0, 2] - K[0, 2]) < 4 and abs(intr.K[1, 2] - K[1, 2]) < 4
    assert intr.rms_px < 0.3


def test_charuco_corners_are_the_detectors_own_no_second_refinement():
    """detectBoard's corners against the truth, and what a second cornerSubPix (5, 5) does to them."""
    import cv2

    from ballplate.calibration.boards import SUBPIX_CRITERIA, SUBPIX_WINDOW, Detection, detect

    size = (640, 480)
    k = np.array([[560.0, 0.0, 322.4], [0.0, 558.9, 237.1], [0.0, 0.0, 1.0]])
    dist = np.array([-0.24, 0.09, 0.0008, -0.0004, -0.015])
    spec = BoardSpec.parse("charuco:7x5:40:30:DICT_5X5_100")
    rng = np.random.default_rng(1)
    ours, refined = [], []
    for R, t in random_board_poses(spec, k, dist, size, 4, rng, distance_m=(0.4, 0.7), max_tilt_deg=40):
        img = render_view(spec, k, dist, size, R, t, supersample=2, rng=rng)
        d = detect(spec, img, "v")
        assert isinstance(d, Detection), d
        truth, _ = cv2.projectPoints(spec.all_object_points()[d.ids], cv2.Rodrigues(R)[0], t, k, dist)
        truth = truth.reshape(-1, 2)
        ours.append(np.linalg.norm(d.image_points - truth, axis=1))
        again = d.image_points.astype(np.float32).reshape(-1, 1, 2).copy()
        cv2.cornerSubPix(img, again, SUBPIX_WINDOW, (-1, -1), SUBPIX_CRITERIA)
        refined.append(np.linalg.norm(again.reshape(-1, 2) - truth, axis=1))
    rms = float(np.sqrt(np.mean(np.concatenate(ours) ** 2)))
    rms_again = float(np.sqrt(np.mean(np.concatenate(refined) ** 2)))
    assert rms < 0.07 and rms_again > 1.3 * rms, (rms, rms_again)


def _views_near(spec, centre_uv, count, rng, distance_m):
    """Rendered views of ``spec`` centred near ``centre_uv`` (px), tilted 15-40 deg, and their corners' boxes."""
    import cv2

    from ballplate.calibration.render import rotation_about

    views, boxes = [], []
    centre_b = spec.all_object_points().mean(axis=0)
    for i in range(count):
        u, v = centre_uv[0] + rng.uniform(-15, 15), centre_uv[1] + rng.uniform(-10, 10)
        z = rng.uniform(*distance_m)
        c = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
        phi = 2 * np.pi * i / count
        R = rotation_about([np.cos(phi), np.sin(phi), 0.0], np.radians(rng.uniform(15, 40)))
        t = c - R @ centre_b
        uv, _ = cv2.projectPoints(spec.all_object_points(), cv2.Rodrigues(R)[0], t, K, DIST)
        uv = uv.reshape(-1, 2)
        boxes.append((uv.min(axis=0), uv.max(axis=0)))
        views.append((f"v{i}", render_view(spec, K, DIST, SIZE, R, t, supersample=2, rng=rng)))
    return views, boxes


def test_calibrate_warns_in_one_line_when_the_views_cover_too_little_of_the_image():
    from ballplate.calibration.intrinsics import MIN_COVERAGE
    from ballplate.calibration.run import format_report, run_board

    spec = BoardSpec.parse("charuco:6x5:30:22:DICT_4X4_50")
    rng = np.random.default_rng(4)
    views, boxes = _views_near(spec, (SIZE[0] / 2, SIZE[1] / 2), 8, rng, (0.5, 0.55))
    # the union of the board outlines lies inside the union of the corners' boxes: an upper bound
    inside = np.zeros((SIZE[1], SIZE[0]), bool)
    for lo, hi in boxes:
        inside[int(lo[1]):int(np.ceil(hi[1])) + 1, int(lo[0]):int(np.ceil(hi[0])) + 1] = True
    assert inside.mean() < MIN_COVERAGE
    text = format_report(run_board(spec, views, "small", progress=False, write=False))
    warned = [line for line in text.splitlines() if line.startswith("warning: the views cover only")]
    assert len(warned) == 1 and f"under {MIN_COVERAGE * 100:.0f}%" in warned[0], text

    rng = np.random.default_rng(11)
    poses = random_board_poses(spec, K, DIST, SIZE, 8, rng, distance_m=(0.35, 0.45), max_tilt_deg=40)
    wide = [(f"w{i}", render_view(spec, K, DIST, SIZE, R, t, supersample=2, rng=rng)) for i, (R, t) in enumerate(poses)]
    text = format_report(run_board(spec, wide, "wide", progress=False, write=False))
    assert "warning: the views cover" not in text, text
