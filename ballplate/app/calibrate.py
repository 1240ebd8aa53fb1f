"""``calibrate``: a board calibration (intrinsics, plate pose) or the Pixy2 point calibration.

:class:`CalibrateOptions` holds every setting; :func:`calibrate` runs the
calibration, writes the file (never replacing a better one unless ``force``)
and returns the lines to print.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

from ballplate.calibration.rig_file import resolve_rig
from ballplate.calibration.calibfile import default_path
from ballplate.calibration.point_file import store_points
from ballplate.core.config import RigConfig
from ballplate.core.errors import CalibrationError
from ballplate.core.files import check_folder_output, check_outputs_apart, check_writable


@dataclass
class CalibrateOptions:
    """Every setting of ``calibrate``.

    Attributes
    ----------
    rig : RigConfig or str, optional
        The rig (its camera size, home pose and ball radius).
    board : str, optional
        Board mode: the board's spec (``chessboard:9x6:25``, ``charuco:7x5:30:22:DICT_6X6_250``).
    points : bool
        Point mode: the Pixy2 with the ball on known marks.
    images : str, optional
        Board mode: a folder of images (or one video) of the board, for the intrinsics.
    camera : int, optional
        Board mode: capture ``views`` views from this OpenCV camera instead.
    plate_images : str, optional
        Board mode: views of the board lying on the plate at the home pose (camera-to-plate pose).
    board_offset_mm, board_thickness_mm, board_yaw_deg
        Where the board lies on the plate.
    reject_outliers : bool
        Drop views whose error is far above the others'.
    marks, blocks, port, samples, record
        Point mode: the marks CSV, recorded blocks (or a live Pixy2 on ``port``,
        ``samples`` per mark, optionally recorded to ``record``).
    out : str, optional
        The calibration file (default: ``default_path()``).
    force : bool
        Replace the file even if the new result is worse.
    report : str, optional
        A folder for PNGs of detections, errors, coverage and a preview.
    save : str, optional
        A Rerun recording of the detections.
    """

    rig: RigConfig | str | None = None
    board: str | None = None
    points: bool = False
    images: str | None = None
    camera: int | None = None
    views: int = 20
    plate_images: str | None = None
    board_offset_mm: tuple[float, float] = (0.0, 0.0)
    board_thickness_mm: float = 0.0
    board_yaw_deg: float = 0.0
    reject_outliers: bool = True
    marks: str | None = None
    blocks: str | None = None
    port: str | None = None
    samples: int = 30
    record: str | None = None
    out: str | None = None
    force: bool = False
    report: str | None = None
    save: str | None = None

    def validate(self) -> tuple[RigConfig, Path]:
        rig = resolve_rig(self.rig)
        if (self.board is None) == (not self.points):
            raise CalibrationError("give one mode: --board SPEC or --points")
        if self.points:
            for flag, value in (("--images", self.images), ("--camera", self.camera),
                                ("--plate-images", self.plate_images), ("--report", self.report),
                                ("--save", self.save)):
                if value is not None:
                    raise CalibrationError(f"{flag} applies to --board only")
        else:
            for flag, value in (("--marks", self.marks), ("--blocks", self.blocks), ("--port", self.port),
                                ("--record", self.record)):
                if value is not None:
                    raise CalibrationError(f"{flag} applies to --points only")
        if not all(math.isfinite(v) for v in self.board_offset_mm):
            raise CalibrationError("--board-offset-mm: must be finite")
        for name, val in (("--board-thickness-mm", self.board_thickness_mm), ("--board-yaw-deg", self.board_yaw_deg)):
            if not math.isfinite(val):
                raise CalibrationError(f"{name}: must be finite")
        if self.board_thickness_mm < 0:
            raise CalibrationError("--board-thickness-mm: must not be negative")
        if self.save and not self.save.endswith(".rrd"):
            raise CalibrationError(f"--save {self.save}: expected a .rrd file name")
        if self.report and Path(self.report).exists() and not Path(self.report).is_dir():
            raise CalibrationError(f"--report {self.report}: exists and is not a folder")
        out = Path(self.out) if self.out else default_path()
        if self.out:
            check_writable(out, "--out")
        for flag, path in (("--save", self.save), ("--report", self.report), ("--record", self.record)):
            if path:
                (check_folder_output if flag != "--save" else check_writable)(path, flag)
        check_outputs_apart({"--images": self.images, "--plate-images": self.plate_images, "--marks": self.marks,
                             "--blocks": self.blocks},
                            {"--out": out, "--report": self.report, "--save": self.save, "--record": self.record})
        return rig, out


def calibrate(options: CalibrateOptions, say=print, ask=input) -> list[str]:
    """Run ``calibrate``: fit, check against the file in place, write it, report.

    Parameters
    ----------
    options : CalibrateOptions
        The run's settings (validated here first).
    say, ask : callable, optional
        Talk to the user in point mode with a live Pixy2 (where to put the ball).

    Returns
    -------
    list of str
        The report: views used and dropped, reprojection errors, plate pose, or the
        point fit's residuals, and the file written.
    """
    rig, out = options.validate()
    if options.points:
        return run_points(options, rig, out, say=say, ask=ask)
    return _run_board(options, rig, out)


def _run_board(options: CalibrateOptions, rig: RigConfig, out: Path) -> list[str]:
    from ballplate.calibration.boards import BoardSpec
    from ballplate.calibration.run import format_report, run_board
    from ballplate.calibration.views import camera_views, open_views

    spec = BoardSpec.parse(options.board)
    views = label = None
    if options.images:
        views, label = open_views(options.images), options.images
    elif options.camera is not None:
        from tqdm import tqdm

        from ballplate.calibration.boards import Detection, detect

        if options.views < 4:
            raise CalibrationError("--views: need at least 4")
        frames = camera_views(options.camera, options.views, lambda f: isinstance(detect(spec, f), Detection))
        views = list(tqdm(frames, total=options.views, desc="capturing (move the board)", unit="view",
                          file=sys.stderr, disable=not sys.stderr.isatty(), leave=False))
        label = f"camera {options.camera}"
    plate = plate_label = None
    if options.plate_images:
        plate, plate_label = open_views(options.plate_images), options.plate_images
    result = run_board(spec, views, label or "", plate, plate_label or "", out, options.force,
                       options.reject_outliers, options.board_offset_mm, options.board_thickness_mm,
                       options.board_yaw_deg, rig.ball.radius, write=False,
                       keep_images=bool(options.report or options.save))
    cam = result.data.camera
    if cam is not None and (cam.width, cam.height) != (rig.camera.width_px, rig.camera.height_px):
        result.notes.append(f"note: this camera is {cam.width}x{cam.height} but the rig's is "
                            f"{rig.camera.width_px}x{rig.camera.height_px}; track/balance will refuse the "
                            "file until camera.width_px/height_px in the rig config match")
    if options.report or options.save:
        from ballplate.calibration.report import write_report, write_rerun

        if options.report:
            write_report(result, spec, rig, Path(options.report))
        if options.save:
            write_rerun(result, Path(options.save))
    result.wrote = result.data.write(out)
    return [format_report(result)]


def run_points(options: CalibrateOptions, rig: RigConfig, out: Path, say=print, ask=input) -> list[str]:
    """``calibrate --points``: fit, store in ``out`` (keeping its other sections), report."""
    from ballplate.calibration.points import average_marks, fit_points, mark_samples, read_marks

    marks = read_marks(options.marks)
    samples, width, height, source = mark_samples(marks, (rig.camera.width_px, rig.camera.height_px),
                                                  options.blocks, options.port, options.samples, options.record,
                                                  ask, say)
    fits = average_marks(marks, samples)
    section = fit_points(fits, width, height)
    store_points(out, options.force, section, source, width, height)
    lines = [f"point calibration ({section.model}) from {len(fits)} of {len(marks)} marks:"]
    for f in fits:
        lines.append(f"  {f.name:>8}: ({f.x_mm:7.1f}, {f.y_mm:7.1f}) mm <- ({f.u_px:7.2f}, {f.v_px:7.2f}) px, "
                     f"{f.samples} blocks, residual {f.residual_mm:.2f} mm")
    missing = [n for n in marks if n not in {f.name for f in fits}]
    if missing:
        lines.append(f"  no usable blocks for: {', '.join(missing)}")
    lines.append(f"residual RMS {section.rms_mm:.3f} mm, max {section.max_mm:.3f} mm")
    lines.append(f"wrote {out}")
    return lines
