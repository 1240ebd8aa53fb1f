"""Calibration figures: pixel -> plate mapping error (paper's linear map vs ours), and mapper speed.

Run: python benchmarks/bench_calibration.py   (about half a minute; prints Markdown tables)
     python benchmarks/bench_calibration.py --charuco   (ChArUco corner refinement, a few minutes)
The truth is camera_model.plate_to_pixel through the true camera; 'ours (calibrated)' is the
CameraMapper loaded from a calibration of the rendered datasets/board1 views.
"""

from __future__ import annotations

import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ballplate.calibration.boards import BoardSpec  # noqa: E402
from ballplate.calibration.calibfile import load_calibration  # noqa: E402
from ballplate.calibration.mapping_eval import AffineMapper, format_table, mapping_errors  # noqa: E402
from ballplate.calibration.render import board1_camera  # noqa: E402
from ballplate.calibration.run import run_board  # noqa: E402
from ballplate.calibration.views import open_views  # noqa: E402
from ballplate.core.config import RigConfig  # noqa: E402
from ballplate.geometry.camera import PinholeCamera  # noqa: E402
from ballplate.geometry.mapping import CameraMapper, PaperLinearMapper  # noqa: E402


class HomePoseOnly:
    """Our camera mapper told the plate is always level: isolates what the tilt costs."""

    def __init__(self, mapper):
        self.mapper = mapper

    def to_plate(self, u, v, pose=None):
        return self.mapper.to_plate(u, v, None)


def main() -> None:
    rig = RigConfig()
    nominal = PinholeCamera.nominal(rig)
    lens = PinholeCamera.nominal(rig)
    lens.dist = np.array([-0.18, 0.05, 0.0, 0.0, 0.0])
    ideal_lensless = CameraMapper(rig, PinholeCamera.nominal(rig))

    print(format_table(mapping_errors(rig, nominal, {
        "paper linear (sketch constants)": PaperLinearMapper(rig),
        "best affine fit at level": AffineMapper(rig, nominal),
        "ours, assuming level": HomePoseOnly(CameraMapper(rig, nominal)),
        "ours": CameraMapper(rig, nominal)}), "Nominal Pixy2 (no lens distortion)"))
    print()
    print(format_table(mapping_errors(rig, lens, {
        "paper linear (sketch constants)": PaperLinearMapper(rig),
        "best affine fit at level": AffineMapper(rig, lens),
        "ours without the lens model": ideal_lensless,
        "ours": CameraMapper(rig, lens)}), "Pixy2 with barrel distortion k1 = -0.18, k2 = 0.05"))
    print()
    data = ROOT / "datasets" / "board1"
    truth = tomllib.loads((data / "truth.toml").read_text())
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "calibration.toml"
        t0 = time.perf_counter()
        run_board(BoardSpec.parse(truth["board"]), open_views(data / "intrinsics"), "intrinsics",
                  open_views(data / "plate"), "plate", out, offset_mm=tuple(truth["board_offset_mm"]),
                  thickness_mm=truth["board_thickness_mm"], lift=rig.ball.radius, progress=False)
        t_cal = time.perf_counter() - t0
        cal = load_calibration(out, rig)
        true_cam = board1_camera(rig)
        print(format_table(mapping_errors(rig, true_cam, {
            "paper linear (sketch constants)": PaperLinearMapper(rig),
            "best affine fit at level": AffineMapper(rig, true_cam),
            "ours (calibrated from board1)": cal.mapper()}),
            "board1 camera (moved 12/-7/-15 mm, turned 4 deg, lens), ours calibrated from its views"))
        print()
        print(f"board calibration of board1 (30 + 2 views, 316x208): {t_cal:.2f} s")
        mapper = cal.mapper()
        pose = (rig.geometry.home_height, 0.1, -0.05)
        n = 2000
        t0 = time.perf_counter()
        for i in range(n):
            mapper.to_plate(100.0 + (i % 100), 80.0 + (i % 50), pose)
        dt = (time.perf_counter() - t0) / n
        frame = rig.camera.frame_period
        print(f"CameraMapper.to_plate: {dt * 1e6:.1f} us per call = {dt / frame * 100:.3f} % of a "
              f"{frame * 1000:.1f} ms frame")


def charuco_refinement(views: int = 10, seeds=(1, 2)) -> None:
    """Does a cornerSubPix after CharucoDetector.detectBoard help? Rendered views with known K and lens:
    corner error against the projected truth, and the camera solved from each set of corners."""
    import cv2

    from ballplate.calibration.boards import SUBPIX_CRITERIA, Detection, detect
    from ballplate.calibration.render import random_board_poses, render_view

    k640 = np.array([[560.0, 0.0, 322.4], [0.0, 558.9, 237.1], [0.0, 0.0, 1.0]])
    d640 = np.array([-0.24, 0.09, 0.0008, -0.0004, -0.015])
    cases = {
        "400x300, charuco:6x5:30:22:DICT_4X4_50 (squares ~24 px)":
            ((400, 300), np.array([[380.0, 0, 203.0], [0, 381.0, 148.5], [0, 0, 1]]),
             np.array([-0.15, 0.04, 0, 0, 0]), "charuco:6x5:30:22:DICT_4X4_50", (0.35, 0.6)),
        "640x480, charuco:7x5:30:22:DICT_6X6_250 (squares ~40 px)":
            ((640, 480), k640, d640, "charuco:7x5:30:22:DICT_6X6_250", (0.28, 0.55)),
        "640x480, charuco:7x5:40:30:DICT_5X5_100 (squares ~40 px)":
            ((640, 480), k640, d640, "charuco:7x5:40:30:DICT_5X5_100", (0.4, 0.7)),
    }
    variants = ("detectBoard only", "+ cornerSubPix (2, 2)", "+ cornerSubPix (3, 3)", "+ cornerSubPix (5, 5)")
    print(f"| case ({views} views x {len(seeds)} seeds) | corners | RMS to truth px | calib RMS px | "
          "principal point off px | fx off % |")
    print("|---|---|---|---|---|---|")
    for name, (size, K, dist, text, distance) in cases.items():
        spec = BoardSpec.parse(text)
        err = {v: [] for v in variants}
        sets = {v: [] for v in variants}
        for seed in seeds:
            rng = np.random.default_rng(seed)
            obj_pts, img_pts = {v: [] for v in variants}, {v: [] for v in variants}
            for R, t in random_board_poses(spec, K, dist, size, views, rng, distance_m=distance, max_tilt_deg=40):
                img = render_view(spec, K, dist, size, R, t, supersample=2, rng=rng)
                d = detect(spec, img, "v")
                if not isinstance(d, Detection):
                    continue
                obj = spec.all_object_points()[d.ids]
                truth, _ = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, K, dist)
                for v in variants:
                    c = d.image_points.astype(np.float32).reshape(-1, 1, 2).copy()
                    if v != variants[0]:
                        w = int(v.split("(")[1][0])
                        cv2.cornerSubPix(img, c, (w, w), (-1, -1), SUBPIX_CRITERIA)
                    err[v].append(np.linalg.norm(c.reshape(-1, 2) - truth.reshape(-1, 2), axis=1))
                    obj_pts[v].append(obj.astype(np.float32))
                    img_pts[v].append(c)
            for v in variants:
                rms, Kc, _, _, _ = cv2.calibrateCamera(obj_pts[v], img_pts[v], size, None, None)
                sets[v].append((rms, float(np.hypot(Kc[0, 2] - K[0, 2], Kc[1, 2] - K[1, 2])),
                                abs(Kc[0, 0] / K[0, 0] - 1) * 100))
        for v in variants:
            e = np.concatenate(err[v])
            s_ = np.asarray(sets[v])
            print(f"| {name} | {v} | {np.sqrt(np.mean(e ** 2)):.4f} | {s_[:, 0].mean():.4f} | "
                  f"{s_[:, 1].mean():.2f} | {s_[:, 2].mean():.3f} |")


if __name__ == "__main__":
    if "--charuco" in sys.argv[1:]:
        charuco_refinement()
    else:
        main()
