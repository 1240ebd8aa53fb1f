"""Calibration figures: pixel -> plate mapping error (paper's linear map vs ours), and mapper speed.

Run: python benchmarks/bench_calibration.py   (about half a minute; prints Markdown tables)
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


if __name__ == "__main__":
    main()
