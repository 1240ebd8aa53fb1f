"""One board calibration run, start to finish: views -> detections -> intrinsics -> plate pose -> file.

The CLI parses and prints; this module does the work and returns a
:class:`BoardRun` so tests drive the same path the command does. The rule for
the output file: a run that failed, or is worse than the good file already
there, leaves that file untouched unless ``force``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ballplate.calibration.boards import BoardSpec, Detection, Rejection, detect
from ballplate.calibration.calibfile import CalibrationData, CameraSection, PlateSection, now_iso, read_existing
from ballplate.calibration.intrinsics import MIN_COVERAGE, Intrinsics, calibrate, check_sizes
from ballplate.core.errors import CalibrationError

WORSE_FACTOR = 1.10  # a new RMS more than 10% (and 0.02 px) above the old one is "worse"
WORSE_SLACK_PX = 0.02
MAX_LISTED = 12
SAME_POSE_PX = 1.0


@dataclass
class DetectionSet:
    detections: list[Detection] = field(default_factory=list)
    rejections: list[Rejection] = field(default_factory=list)
    total: int = 0
    images: dict = field(default_factory=dict)  # name -> image, only when a report needs them


def detect_views(spec: BoardSpec, views, label: str, progress: bool = True,
                 keep_images: bool = False, dedupe: bool = False) -> DetectionSet:
    """Detect the board in every view, with a progress bar; unusable views are kept with a reason.

    With ``dedupe`` a view showing the board where an earlier one did (video
    frames, a camera left still) is dropped: it adds no geometry, only weight.
    """
    from tqdm import tqdm

    out = DetectionSet()
    try:
        total = len(views)
    except TypeError:
        total = None
    bar = tqdm(views, total=total, desc=f"detecting {label}", unit="view", file=sys.stderr,
               disable=not progress or not sys.stderr.isatty(), leave=False)
    for name, image in bar:
        out.total += 1
        if image is None or isinstance(image, str):
            out.rejections.append(Rejection(name, image or "cannot decode the image"))
            continue
        res = detect(spec, image, name)
        if keep_images:
            out.images[name] = image
        if dedupe and isinstance(res, Detection):
            twin = _same_pose(res, out.detections)
            if twin is not None:
                res = Rejection(name, f"same board pose as {twin} (corners within {SAME_POSE_PX:g} px)")
        (out.detections if isinstance(res, Detection) else out.rejections).append(res)
    if out.total == 0:
        raise CalibrationError(f"{label}: no views")
    if not out.detections:
        names = [r.name for r in out.rejections]
        shown = ", ".join(names[:MAX_LISTED]) + (f" and {len(names) - MAX_LISTED} more" if len(names) > MAX_LISTED else "")
        larger = [r for r in out.rejections if "larger chessboard" in r.reason]
        if len(larger) * 2 >= len(out.rejections):
            raise CalibrationError(f"{spec}: {len(larger)} of the {out.total} views of {label} show a larger board "
                                   f"({larger[0].reason.split('(')[1].split(' inner')[0]} inner corners): "
                                   "check the --board spec")
        reasons = sorted({r.reason for r in out.rejections})
        why = f" ({reasons[0]})" if len(reasons) == 1 else ""
        raise CalibrationError(f"no {spec} board found in any of the {out.total} views of {label}{why}: {shown}")
    check_sizes(out.detections)
    return out


def _same_pose(det: Detection, kept: list[Detection]) -> str | None:
    for k in kept:
        if k.count == det.count and np.array_equal(k.ids, det.ids):
            if float(np.mean(np.hypot(*(k.image_points - det.image_points).T))) < SAME_POSE_PX:
                return k.name
    return None


@dataclass
class BoardRun:
    data: CalibrationData
    intrinsics: Intrinsics | None
    views: DetectionSet | None
    plate_views: DetectionSet | None
    notes: list[str] = field(default_factory=list)
    wrote: Path | None = None


def run_board(spec: BoardSpec, views=None, views_label: str = "", plate_views=None, plate_label: str = "",
              out: Path | None = None, force: bool = False, reject_outliers: bool = True,
              offset_mm=(0.0, 0.0), thickness_mm: float = 0.0, yaw_deg: float = 0.0,
              lift: float = 0.02, progress: bool = True, write: bool = True,
              keep_images: bool = False) -> BoardRun:
    """Calibrate from ``views`` and/or solve the plate pose from ``plate_views``; write ``out``."""
    from ballplate.calibration.plate_pose import derived_constants, solve_plate_pose

    if views is None and plate_views is None:
        raise CalibrationError("nothing to calibrate: give --images/--camera and/or --plate-images")
    old = read_existing(out, force) if out is not None else None
    notes: list[str] = []
    data = CalibrationData(board=str(spec), source=views_label or plate_label, date=now_iso())
    if old is not None:
        data.camera, data.plate, data.points = old.camera, old.plate, old.points
        data.source = old.source
    intr = None
    dets = None
    if views is not None:
        dets = detect_views(spec, views, views_label or "views", progress, keep_images, dedupe=True)
        intr = calibrate(dets.detections, reject_outliers=reject_outliers)
        if intr.coverage < MIN_COVERAGE:
            notes.append(f"warning: the views cover only {intr.coverage * 100:.0f}% of the image (under "
                         f"{MIN_COVERAGE * 100:.0f}%): the distortion is known only there; add views with "
                         "the board near the edges and corners")
        cam = CameraSection(intr.width, intr.height, intr.K, intr.dist, intr.rms_px)
        if old is not None and old.camera is not None and not force:
            if (old.camera.width, old.camera.height) != (cam.width, cam.height):
                raise CalibrationError(
                    f"{out} holds a {old.camera.width}x{old.camera.height} camera, these views are "
                    f"{cam.width}x{cam.height}; not replacing it (use --force or another --out)")
            if cam.rms_px > old.camera.rms_px * WORSE_FACTOR + WORSE_SLACK_PX:
                raise CalibrationError(
                    f"new RMS {cam.rms_px:.3f} px is worse than {old.camera.rms_px:.3f} px in {out}; "
                    "kept the old file (use --force to replace it)")
        data.camera = cam
        data.source = views_label
        pts = data.points
        if pts is not None and pts.width and (pts.width, pts.height) != (cam.width, cam.height):
            notes.append(f"dropped the old [points] fit (made for {pts.width}x{pts.height})")
            data.points = None
        if data.plate is not None and plate_views is None:
            notes.append("dropped the old [plate] pose (solved with the old intrinsics); "
                         "run again with --plate-images")
            data.plate = None
    pdets = None
    if plate_views is not None:
        if data.camera is None:
            raise CalibrationError("the plate pose needs intrinsics: give --images (or --camera), or an "
                                   "--out file that already has a [camera] section")
        pdets = detect_views(spec, plate_views, plate_label or "plate views", progress, keep_images)
        size = pdets.detections[0].image_size
        if size != (data.camera.width, data.camera.height):
            raise CalibrationError(f"plate views are {size[0]}x{size[1]} but the camera was calibrated "
                                   f"at {data.camera.width}x{data.camera.height}")
        pose = solve_plate_pose(spec, pdets.detections, data.camera.K, data.camera.dist,
                                offset_mm, thickness_mm, yaw_deg)
        if (old is not None and old.plate is not None and views is None and not force
                and pose.rms_px > old.plate.rms_px * WORSE_FACTOR + WORSE_SLACK_PX):
            raise CalibrationError(f"new plate RMS {pose.rms_px:.3f} px is worse than {old.plate.rms_px:.3f} px "
                                   f"in {out}; kept the old file (use --force to replace it)")
        derived = derived_constants(pose.rvec, pose.tvec, data.camera.K, data.camera.dist, lift)
        data.plate = PlateSection(pose.rvec, pose.tvec, pose.rms_px, pose.views, tuple(offset_mm),
                                  thickness_mm, derived)
    run = BoardRun(data, intr, dets, pdets, notes)
    if write and out is not None:
        run.wrote = data.write(out)
    return run


def format_report(run: BoardRun) -> str:
    """The text the command prints: views used and dropped, RMS, per-view errors, coverage, plate."""
    lines = []
    for label, ds in (("view", run.views), ("plate view", run.plate_views)):
        if ds is None:
            continue
        lines.append(f"{label}s: {len(ds.detections)} of {ds.total} usable")
        for r in ds.rejections:
            lines.append(f"  dropped {r.name}: {r.reason}")
    intr = run.intrinsics
    if intr is not None:
        for name, why in intr.rejected:
            lines.append(f"  dropped {name}: {why}")
        K, d = intr.K, intr.dist
        lines.append(f"camera {intr.width}x{intr.height}: RMS reprojection error {intr.rms_px:.4f} px "
                     f"over {len(intr.views)} views")
        lines.append(f"  fx {K[0, 0]:.3f}  fy {K[1, 1]:.3f}  cx {K[0, 2]:.3f}  cy {K[1, 2]:.3f} px")
        lines.append("  distortion k1 {:.5f} k2 {:.5f} p1 {:.6f} p2 {:.6f} k3 {:.5f}".format(*d))
        lines.append(f"  coverage: {intr.coverage * 100:.0f}% of the image inside the board outlines, "
                     f"{intr.grid_coverage * 100:.0f}% of 8x6 cells reached")
        lines.append("  per-view RMS px: " + ", ".join(f"{n} {e:.3f}" for n, e in zip(intr.views, intr.view_errors_px)))
    p = run.data.plate
    if p is not None and run.plate_views is not None:
        dv = p.derived
        lines.append(f"plate pose (camera from plate): rvec {np.round(p.rvec, 5).tolist()} rad, "
                     f"tvec {np.round(p.tvec * 1000, 2).tolist()} mm, RMS {p.rms_px:.4f} px")
        lines.append(f"  plate centre at ({dv['centre_px'][0]:.2f}, {dv['centre_px'][1]:.2f}) px "
                     f"(ball centre ({dv['ball_centre_px'][0]:.2f}, {dv['ball_centre_px'][1]:.2f}) px); "
                     f"plate +x points {dv['plate_x_image_deg']:.2f} deg in the image, +y "
                     f"{dv['plate_y_image_deg']:.2f} deg; axis swap: {'yes' if dv['axis_swap'] else 'no'}; "
                     f"scale {dv['mm_per_px']:.4f} mm/px")
    lines.extend(run.notes)
    if run.wrote is not None:
        lines.append(f"wrote {run.wrote}")
    return "\n".join(lines)

