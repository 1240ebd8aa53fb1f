"""Looking at a calibration: a folder of PNGs, and the detections as a Rerun recording.

``corners/<view>.png``  each view with the detected corners (green) and, for kept
                        views, the reprojected ones (red, error x10 arrows)
``errors.png``          per-view RMS and every corner's residual vector
``coverage.png``        where in the image the corners were (distortion is known only there)
``preview.png``         the first plate view (or view) undistorted, with the plate outline and axes
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ballplate.calibration.boards import BoardSpec
from ballplate.calibration.run import BoardRun
from ballplate.core.errors import CalibrationError
from ballplate.core.files import atomic_path


def _write_png(path: Path, img: np.ndarray) -> None:
    import cv2

    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(tmp, img):
            raise CalibrationError(f"{path}: cannot write the PNG")


def _bgr(img: np.ndarray) -> np.ndarray:
    import cv2

    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img.copy()


def _scale_for(img: np.ndarray) -> int:
    """Small frames (a PixyMon 316x208) are drawn enlarged so the marks can be seen."""
    return max(1, int(math.ceil(640 / img.shape[1])))


def _enlarged(img: np.ndarray, interpolation: int) -> tuple[np.ndarray, int]:
    """A BGR copy of ``img`` scaled by :func:`_scale_for`, and that scale."""
    import cv2

    s = _scale_for(img)
    return cv2.resize(_bgr(img), None, fx=s, fy=s, interpolation=interpolation), s


def corner_images(run: BoardRun) -> dict[str, np.ndarray]:
    import cv2

    out = {}
    intr = run.intrinsics
    reproj = dict(zip(intr.views, zip(intr.rvecs, intr.tvecs))) if intr is not None else {}
    for ds in (run.views, run.plate_views):
        if ds is None:
            continue
        for d in ds.detections:
            img = ds.images.get(d.name)
            if img is None:
                continue
            canvas, s = _enlarged(img, cv2.INTER_NEAREST)
            pts = (d.image_points + 0.5) * s - 0.5
            for p in pts:
                cv2.circle(canvas, (int(round(p[0])), int(round(p[1]))), 3, (0, 200, 0), 1, cv2.LINE_AA)
            if d.name in reproj:
                r, t = reproj[d.name]
                proj, _ = cv2.projectPoints(d.object_points, r, t, intr.K, intr.dist)
                proj = (proj.reshape(-1, 2) + 0.5) * s - 0.5
                for a, b in zip(pts, pts + (proj - pts) * 10):
                    cv2.arrowedLine(canvas, tuple(int(round(v)) for v in a), tuple(int(round(v)) for v in b),
                                    (0, 0, 230), 1, cv2.LINE_AA, tipLength=0.3)
            cv2.putText(canvas, f"{d.name}: {d.count} corners", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (0, 255, 255), 1, cv2.LINE_AA)
            out[d.name] = canvas
        for rej in ds.rejections:
            img = ds.images.get(rej.name)
            if img is None:
                continue
            canvas, _ = _enlarged(img, cv2.INTER_NEAREST)
            cv2.putText(canvas, f"dropped: {rej.reason}"[:80], (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                        (0, 0, 255), 1, cv2.LINE_AA)
            out[rej.name] = canvas
    return out


def write_report(run: BoardRun, spec: BoardSpec, rig, folder: Path) -> list[Path]:
    """Write every PNG of the report into ``folder`` (created); returns the files written."""
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "corners").mkdir(exist_ok=True)
    for stale in (folder / "corners").glob("*.png"):  # a reused folder: no views of an earlier run
        stale.unlink()
    written = []
    for name, img in corner_images(run).items():
        p = folder / "corners" / (Path(name.replace("#", "_")).stem + ".png")
        _write_png(p, img)
        written.append(p)
    intr = run.intrinsics
    if intr is not None and run.views is not None:
        from ballplate.calibration.intrinsics import reprojection_errors

        res = reprojection_errors(intr, run.views.detections)
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
        a1.bar(range(len(intr.views)), intr.view_errors_px, color="tab:blue", label="view used")
        a1.axhline(intr.rms_px, color="k", lw=1, ls="--", label=f"overall RMS {intr.rms_px:.3f} px")
        # the views that were not used, marked where they would stand (their reason in the tick label)
        dropped = [(r.name, r.reason) for r in run.views.rejections] + list(intr.rejected)
        xs = list(range(len(intr.views), len(intr.views) + len(dropped)))
        if dropped:
            top = max(intr.view_errors_px or [intr.rms_px]) * 1.05
            a1.plot(xs, [top * 0.05] * len(xs), "x", color="tab:red", ms=8, mew=2,
                    label=f"dropped ({len(dropped)}): no usable board or outlier")
        a1.set_xticks(range(len(intr.views) + len(dropped)),
                      list(intr.views) + [f"{n} ({r.split(':')[0][:18]})" for n, r in dropped],
                      rotation=75, fontsize=7)
        for tick in a1.get_xticklabels()[len(intr.views):]:
            tick.set_color("tab:red")
        a1.set_xlabel("view")
        a1.set_ylabel("view RMS reprojection error (px)")
        a1.legend(fontsize=8, loc="upper left", framealpha=0.85)
        allres = np.concatenate(res) if res else np.zeros((0, 2))
        a2.scatter(allres[:, 0], allres[:, 1], s=4, alpha=0.5)
        lim = max(0.1, float(np.abs(allres).max()) * 1.1) if len(allres) else 1.0
        a2.set_xlim(-lim, lim)
        a2.set_ylim(-lim, lim)
        a2.set_aspect("equal")
        a2.set_xlabel("du (px)")
        a2.set_ylabel("dv (px)")
        a2.set_title("corner residuals")
        fig.tight_layout()
        p = folder / "errors.png"
        _save_fig(fig, p)
        written.append(p)

        fig, ax = plt.subplots(figsize=(7, 7 * intr.height / intr.width + 0.6))
        from ballplate.calibration.intrinsics import COVERAGE_GRID

        gx, gy = COVERAGE_GRID
        counts = np.zeros((gy, gx))
        for d in run.views.detections:
            if d.name not in intr.views:
                continue
            ix = np.clip((d.image_points[:, 0] / intr.width * gx).astype(int), 0, gx - 1)
            iy = np.clip((d.image_points[:, 1] / intr.height * gy).astype(int), 0, gy - 1)
            np.add.at(counts, (iy, ix), 1)
            hull = cv2.convexHull(d.image_points.astype(np.float32)).reshape(-1, 2)
            ax.fill(hull[:, 0], hull[:, 1], alpha=0.08, color="tab:blue")
            ax.plot(d.image_points[:, 0], d.image_points[:, 1], ".", ms=2, color="tab:blue")
        ax.imshow(counts > 0, extent=(0, intr.width, intr.height, 0), cmap="Greens", alpha=0.25, vmin=0, vmax=1)
        ax.set_xlim(0, intr.width)
        ax.set_ylim(intr.height, 0)
        ax.set_xlabel("u (px, image right)")
        ax.set_ylabel("v (px, image down)")
        from matplotlib.patches import Patch

        ax.legend(handles=[Patch(color="tab:blue", alpha=0.25, label="board outline (one per view)"),
                           plt.Line2D([], [], ls="", marker=".", color="tab:blue", label="detected corner"),
                           Patch(color="tab:green", alpha=0.35, label=f"grid cell reached ({gx}x{gy})")],
                  loc="upper right", fontsize=8, framealpha=0.85)
        ax.set_title(f"coverage: {intr.coverage * 100:.0f}% of the image, "
                     f"{intr.grid_coverage * 100:.0f}% of {gx}x{gy} cells")
        p = folder / "coverage.png"
        _save_fig(fig, p)
        written.append(p)
    preview = _preview(run, rig)
    if preview is not None:
        p = folder / "preview.png"
        _write_png(p, preview)
        written.append(p)
    return written


def _save_fig(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)


def _preview(run: BoardRun, rig) -> np.ndarray | None:
    """Undistorted view with the plate outline (its rim) and the plate axes drawn through the pose."""
    import cv2

    cam = run.data.camera
    if cam is None:
        return None
    src = None
    for ds in (run.plate_views, run.views):
        if ds is not None and ds.detections and ds.detections[0].name in ds.images:
            src = ds.images[ds.detections[0].name]
            break
    if src is None:
        return None
    und, s = _enlarged(cv2.undistort(src, cam.K, cam.dist), cv2.INTER_LINEAR)
    plate = run.data.plate
    if plate is not None:
        r = rig.geometry.plate_radius
        a = np.linspace(0, 2 * math.pi, 181)
        rim = np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], -1)
        axes = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], float)
        K = cam.K.copy()
        K[:2] *= s
        K[0, 2] += (s - 1) / 2
        K[1, 2] += (s - 1) / 2
        rim_px, _ = cv2.projectPoints(rim, plate.rvec, plate.tvec, K, np.zeros(5))
        ax_px, _ = cv2.projectPoints(axes, plate.rvec, plate.tvec, K, np.zeros(5))
        cv2.polylines(und, [np.round(rim_px.reshape(-1, 2)).astype(np.int32)], False, (255, 160, 0), 2, cv2.LINE_AA)
        o, x, y = (tuple(int(round(v)) for v in p) for p in ax_px.reshape(-1, 2))
        cv2.arrowedLine(und, o, x, (0, 0, 255), 2, cv2.LINE_AA, tipLength=0.15)
        cv2.arrowedLine(und, o, y, (0, 200, 0), 2, cv2.LINE_AA, tipLength=0.15)
        cv2.putText(und, "x", x, cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 255), 2, cv2.LINE_AA)
        cv2.putText(und, "y", y, cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 200, 0), 2, cv2.LINE_AA)
    return und


def write_rerun(run: BoardRun, path: Path) -> Path:
    """The views, detected corners and rejections as a Rerun recording (one ``view`` per step)."""
    import rerun as rr

    rec = rr.RecordingStream("ballplate_calibrate")
    with atomic_path(path, suffix=".rrd") as tmp:
        rec.save(tmp)
        step = 0
        for kind, ds in (("views", run.views), ("plate", run.plate_views)):
            if ds is None:
                continue
            for d in ds.detections:
                rec.set_time("view", sequence=step)
                img = ds.images.get(d.name)
                if img is not None:
                    rec.log(f"{kind}/image", rr.Image(img if img.ndim == 2 else img[..., ::-1]))
                rec.log(f"{kind}/image/corners", rr.Points2D(d.image_points, radii=1.5, colors=[(0, 220, 0)]))
                rec.log("log", rr.TextLog(f"{d.name}: {d.count} corners"))
                step += 1
            for rej in ds.rejections:
                rec.set_time("view", sequence=step)
                img = ds.images.get(rej.name)
                if img is not None:
                    rec.log(f"{kind}/image", rr.Image(img if img.ndim == 2 else img[..., ::-1]))
                rec.log(f"{kind}/image/corners", rr.Clear(recursive=False))
                rec.log("log", rr.TextLog(f"{rej.name}: dropped: {rej.reason}", level="WARN"))
                step += 1
        if run.intrinsics is not None:
            for i, (name, e) in enumerate(zip(run.intrinsics.views, run.intrinsics.view_errors_px)):
                rec.set_time("view", sequence=i)
                rec.log("errors/view_rms_px", rr.Scalars(e))
        rec.flush()
        rec.disconnect()
    return path
