"""Camera intrinsics and distortion from board detections (OpenCV ``calibrateCamera``).

Views whose reprojection error stands far above the others (a mis-detected
corner, motion blur) are dropped one at a time and the camera is solved again,
so one bad frame cannot bend the lens model. Coverage says how much of the
image the board corners reached: distortion is only known where it was seen.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ballplate.calibration.boards import Detection
from ballplate.core.errors import CalibrationError

MIN_VIEWS = 4
OUTLIER_FACTOR = 3.0  # a view is an outlier above this many times the median view error ...
OUTLIER_FLOOR_PX = 0.5  # ... and above this absolute error
COVERAGE_GRID = (8, 6)
# Below this fraction of the image inside the board outlines the distortion is fitted on a patch and
# extrapolated over the rest (the OpenCV sample set covers 43 %, a careful set over half).
MIN_COVERAGE = 0.40


@dataclass
class Intrinsics:
    """The fitted camera: ``K`` 3x3 (px), ``dist`` (k1, k2, p1, p2, k3), image size."""

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    rms_px: float
    views: list[str] = field(default_factory=list)
    view_errors_px: list[float] = field(default_factory=list)
    rejected: list[tuple[str, str]] = field(default_factory=list)
    coverage: float = 0.0  # fraction of the image inside the union of board hulls
    grid_coverage: float = 0.0  # fraction of COVERAGE_GRID cells holding a corner
    rvecs: list[np.ndarray] = field(default_factory=list)
    tvecs: list[np.ndarray] = field(default_factory=list)


def check_sizes(detections: list[Detection]) -> tuple[int, int]:
    """All views must come from one camera mode; mixed sizes are a user error."""
    sizes = {}
    for d in detections:
        sizes.setdefault(d.image_size, []).append(d.name)
    if len(sizes) > 1:
        parts = [f"{w}x{h} ({len(n)} views, e.g. {n[0]})" for (w, h), n in sizes.items()]
        raise CalibrationError("views have mixed image sizes: " + "; ".join(parts))
    return next(iter(sizes))


def calibrate(detections: list[Detection], reject_outliers: bool = True, flags: int = 0) -> Intrinsics:
    """Solve K and distortion from ``detections`` (all one image size)."""
    if len(detections) < MIN_VIEWS:
        raise CalibrationError(f"too few usable views: {len(detections)} (need at least {MIN_VIEWS})")
    size = check_sizes(detections)
    kept = list(detections)
    rejected: list[tuple[str, str]] = []
    while True:
        result = _solve(kept, size, flags)
        errs = np.asarray(result[5])
        if not reject_outliers or len(kept) <= MIN_VIEWS:
            break
        med = float(np.median(errs))
        worst = int(np.argmax(errs))
        limit = max(OUTLIER_FACTOR * med, OUTLIER_FLOOR_PX)
        if errs[worst] <= limit:
            break
        rejected.append((kept[worst].name, f"outlier: reprojection error {errs[worst]:.3f} px "
                                          f"> {limit:.3f} px ({OUTLIER_FACTOR:g} x median)"))
        kept.pop(worst)
    rms, K, dist, rvecs, tvecs, errs = result
    cov, grid = coverage(kept, size)
    return Intrinsics(size[0], size[1], K, dist.ravel()[:5].copy(), float(rms),
                      [d.name for d in kept], [float(e) for e in errs], rejected, cov, grid,
                      [np.asarray(r).ravel() for r in rvecs], [np.asarray(t).ravel() for t in tvecs])


def _solve(dets: list[Detection], size: tuple[int, int], flags: int):
    import cv2

    obj = [d.object_points.astype(np.float32).reshape(-1, 1, 3) for d in dets]
    img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for d in dets]
    try:
        rms, K, dist, rvecs, tvecs, _std_in, _std_ex, per_view = cv2.calibrateCameraExtended(
            obj, img, size, None, None, flags=flags)
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "failed"
        raise CalibrationError(f"calibrateCamera failed: {msg}") from None
    if not np.all(np.isfinite(K)) or not np.isfinite(rms):
        raise CalibrationError("calibrateCamera returned a non-finite camera; add views at more angles")
    return rms, K, dist, rvecs, tvecs, np.asarray(per_view).ravel()


def coverage(dets: list[Detection], size: tuple[int, int]) -> tuple[float, float]:
    """(area fraction inside the union of the board hulls, fraction of grid cells with a corner)."""
    import cv2

    w, h = size
    scale = min(1.0, 400.0 / max(w, h))
    mask = np.zeros((max(1, int(h * scale)), max(1, int(w * scale))), np.uint8)
    gx, gy = COVERAGE_GRID
    cells = np.zeros((gy, gx), bool)
    for d in dets:
        pts = d.image_points
        hull = cv2.convexHull((pts * scale).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 1)
        ix = np.clip((pts[:, 0] / w * gx).astype(int), 0, gx - 1)
        iy = np.clip((pts[:, 1] / h * gy).astype(int), 0, gy - 1)
        cells[iy, ix] = True
    return float(mask.mean()), float(cells.mean())


def reprojection_errors(intr: Intrinsics, dets: list[Detection]) -> list[np.ndarray]:
    """Per-corner reprojection residual vectors (N, 2) px for the kept views."""
    import cv2

    by_name = {d.name: d for d in dets}
    out = []
    for name, r, t in zip(intr.views, intr.rvecs, intr.tvecs):
        d = by_name[name]
        proj, _ = cv2.projectPoints(d.object_points, r, t, intr.K, intr.dist)
        out.append(proj.reshape(-1, 2) - d.image_points)
    return out
