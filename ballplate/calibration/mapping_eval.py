"""How wrong is a pixel -> plate mapping? Measured against a known camera over the plate and tilts.

The truth is :func:`ballplate.geometry.camera.plate_to_pixel` with the true
camera: a ball centre at plate (x, y), one radius above the plate at the given
pose, lands on a pixel; each mapper maps that pixel back at the same pose and
the distance to (x, y) is its error. Only points the camera actually sees
count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.geometry.camera import PinholeCamera, plate_to_pixel


@dataclass
class MappingError:
    mapper: str
    pose: str
    points: int
    mean_mm: float
    p95_mm: float
    max_mm: float


def plate_grid(rig: RigConfig, step_mm: float = 10.0) -> np.ndarray:
    """Ball-centre positions (N, 2) m on a square grid, the ball wholly on the plate."""
    r = rig.geometry.plate_radius_mm - rig.ball.diameter_mm / 2
    ax = np.arange(-r, r + 1e-9, step_mm)
    gx, gy = np.meshgrid(ax, ax)
    pts = np.stack([gx.ravel(), gy.ravel()], -1)
    return pts[np.hypot(pts[:, 0], pts[:, 1]) <= r] / 1000.0


def _in_image(px: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """Which projected pixels (N, 2) are finite and inside the camera's frame."""
    return (np.all(np.isfinite(px), axis=1) & (px[:, 0] >= 0) & (px[:, 0] <= camera.width - 1)
            & (px[:, 1] >= 0) & (px[:, 1] <= camera.height - 1))


def test_poses(rig: RigConfig) -> dict[str, tuple[float, float, float]]:
    """Level, and the tilt limit about plate x, plate y and the diagonal."""
    h = rig.geometry.home_height
    t = math.radians(rig.loop.max_tilt_deg)
    d = t / math.sqrt(2)
    lim = f"{rig.loop.max_tilt_deg:g} deg"
    return {"level": (h, 0.0, 0.0), f"roll {lim}": (h, t, 0.0), f"pitch {lim}": (h, 0.0, t),
            f"diagonal {lim}": (h, d, d)}


def mapping_errors(rig: RigConfig, truth: PinholeCamera, mappers: dict, step_mm: float = 10.0,
                   poses: dict | None = None) -> list[MappingError]:
    """Error statistics of every mapper at every pose (mm)."""
    xy = plate_grid(rig, step_mm)
    lift = rig.ball.radius
    out = []
    for pname, pose in (poses or test_poses(rig)).items():
        px = plate_to_pixel(truth, rig, xy, pose, lift)
        seen = _in_image(px, truth)
        for mname, mapper in mappers.items():
            est = np.array([mapper.to_plate(u, v, pose) for u, v in px[seen]])
            err = np.hypot(*(est - xy[seen]).T) * 1000.0
            out.append(MappingError(mname, pname, int(seen.sum()), float(err.mean()),
                                    float(np.percentile(err, 95)), float(err.max())))
    return out


def format_table(rows: list[MappingError], title: str) -> str:
    """A Markdown table."""
    lines = [f"**{title}**", "", "| pose | mapper | points | mean mm | 95% mm | max mm |",
             "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r.pose} | {r.mapper} | {r.points} | {r.mean_mm:.3f} | {r.p95_mm:.3f} | {r.max_mm:.3f} |")
    return "\n".join(lines)


class AffineMapper:
    """The best any linear map can do: an affine pixel -> plate fit at the level home pose.

    A fairer baseline than the sketch's constants (which also get the scale
    wrong); what is left is what a linear map cannot know: the tilt and the lens.
    """

    name = "best-affine"

    def __init__(self, rig: RigConfig, camera: PinholeCamera, step_mm: float = 10.0):
        xy = plate_grid(rig, step_mm)
        home = (rig.geometry.home_height, 0.0, 0.0)
        px = plate_to_pixel(camera, rig, xy, home, rig.ball.radius)
        ok = _in_image(px, camera)
        A = np.concatenate([px[ok], np.ones((int(ok.sum()), 1))], 1)
        self.M, *_ = np.linalg.lstsq(A, xy[ok], rcond=None)

    def to_plate(self, u: float, v: float, pose=None) -> tuple[float, float]:
        x, y = np.array([u, v, 1.0]) @ self.M
        return float(x), float(y)
