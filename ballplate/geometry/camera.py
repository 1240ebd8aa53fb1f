"""A pinhole camera fixed to the base frame, and the pixel <-> plate geometry.

The nominal camera comes from the rig config (the Pixy2 460 mm above the plate,
looking straight down); a calibration replaces it with fitted intrinsics,
distortion and pose. Both the simulator's sensor model and the tilt-aware
pixel-to-plate mapping use this one model, so they agree by construction only
when the calibration is right.

Frames: base (z up), plate (x toward leg A, z along the normal), camera
(OpenCV: x right, y down, z forward). Lengths in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.geometry.kinematics import rotation


def silhouette_scale(cos_t: float, sin_a: float) -> float:
    """Undistorted image of a sphere: its ellipse centre / the projected centre (both from the axis).

    ``cos_t``: cosine of the angle between the optical axis and the direction to
    the sphere's centre; ``sin_a``: sphere radius / distance. The ratio of
    sin t cos t / (cos^2 t - sin^2 a) to tan t; 1 on the axis, growing outward.
    """
    c2 = cos_t * cos_t
    return c2 / (c2 - sin_a * sin_a)


def silhouette_axes(cos_t: float, sin_a: float) -> tuple[float, float]:
    """Semi-axes (radial, tangential) of the undistorted ellipse, in normalised image units."""
    q = cos_t * cos_t - sin_a * sin_a
    cos_a = math.sqrt(1.0 - sin_a * sin_a)
    return sin_a * cos_a / q, sin_a / math.sqrt(q)



def distortion_coefficients(dist) -> tuple[float, float, float, float, float]:
    """OpenCV's distortion vector as the five floats (k1, k2, p1, p2, k3) the model uses."""
    return tuple(float(v) for v in (list(np.ravel(dist)) + [0.0] * 5)[:5])


def brown_conrady(x, y, k1: float, k2: float, p1: float, p2: float, k3: float):
    """Ideal normalised image coordinates through the lens (OpenCV's Brown-Conrady model).

    Plain arithmetic: ``x`` and ``y`` may be floats (the per-frame paths) or arrays.
    """
    r2 = x * x + y * y
    radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    return (x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)


def undistort(xd, yd, coeffs, iterations: int = 30, tol: float = 1e-15):
    """The inverse of :func:`brown_conrady` by fixed-point iteration (floats or arrays)."""
    if not any(coeffs):
        return xd, yd
    scalar = isinstance(xd, float)
    x, y = xd, yd
    for _ in range(iterations):
        fx, fy = brown_conrady(x, y, *coeffs)
        dx, dy = xd - fx, yd - fy
        x, y = x + dx, y + dy
        if scalar:
            if abs(dx) < tol and abs(dy) < tol:
                break
        elif np.all(np.abs(dx) < tol) and np.all(np.abs(dy) < tol):
            break
    return x, y


@dataclass
class PinholeCamera:
    """Intrinsics ``K`` (3x3, px), distortion (k1, k2, p1, p2, k3) and the pose.

    ``R_bc`` rotates camera-frame vectors into the base frame and ``c_b`` is the
    optical centre in the base frame (m).
    """

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    R_bc: np.ndarray
    c_b: np.ndarray

    @classmethod
    def nominal(cls, rig: RigConfig) -> "PinholeCamera":
        cam, geo = rig.camera, rig.geometry
        f = cam.focal_px
        K = np.array([[f, 0.0, cam.width_px / 2.0], [0.0, f, cam.height_px / 2.0], [0.0, 0.0, 1.0]])
        # yaw 0: camera x -> base +y, camera y -> base +x, camera z -> base -z
        base = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        cy, sy = math.cos(math.radians(cam.yaw_deg)), math.sin(math.radians(cam.yaw_deg))
        yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        plate_top = (geo.home_height_mm + geo.height_offset_mm + geo.plate_thickness_mm) / 1000.0
        c_b = np.array([cam.offset_x_mm / 1000.0, cam.offset_y_mm / 1000.0,
                        plate_top + cam.height_mm / 1000.0])
        return cls(cam.width_px, cam.height_px, K, np.zeros(5), yaw @ base, c_b)

    # ------------------------------------------------------------ projection
    def project(self, points_b: np.ndarray) -> np.ndarray:
        """Base-frame points (N, 3) to distorted pixels (N, 2); NaN behind the camera."""
        pts = np.atleast_2d(np.asarray(points_b, float))
        pc = (pts - self.c_b) @ self.R_bc  # base -> camera
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = pc[:, 0] / z
            yn = pc[:, 1] / z
        xd, yd = self._distort(xn, yn)
        u = self.K[0, 0] * xd + self.K[0, 1] * yd + self.K[0, 2]
        v = self.K[1, 1] * yd + self.K[1, 2]
        out = np.stack([u, v], -1)
        out[z <= 0] = np.nan
        return out

    @property
    def coefficients(self) -> tuple[float, float, float, float, float]:
        """(k1, k2, p1, p2, k3) as floats."""
        return distortion_coefficients(self.dist)

    def _distort(self, x: np.ndarray, y: np.ndarray):
        coeffs = self.coefficients
        return brown_conrady(x, y, *coeffs) if any(coeffs) else (x, y)

    def undistort_normalized(self, pixels: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) to ideal normalised image coordinates (N, 2)."""
        px = np.atleast_2d(np.asarray(pixels, float))
        yd = (px[:, 1] - self.K[1, 2]) / self.K[1, 1]
        xd = (px[:, 0] - self.K[0, 2] - self.K[0, 1] * yd) / self.K[0, 0]
        return np.stack(undistort(xd, yd, self.coefficients), -1)

    def rays_base(self, pixels: np.ndarray) -> np.ndarray:
        """Unit ray directions in the base frame through pixels (N, 2)."""
        n = self.undistort_normalized(pixels)
        d = np.concatenate([n, np.ones((n.shape[0], 1))], 1) @ self.R_bc.T
        return d / np.linalg.norm(d, axis=1, keepdims=True)


def plate_frame(rig: RigConfig, pose: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(R_bp, origin_b) of the plate's top surface for a pose (height m, roll, pitch)."""
    height, roll, pitch = pose
    R = rotation(roll, pitch)
    geo = rig.geometry
    origin = np.array([0.0, 0.0, height + geo.height_offset_mm / 1000.0])
    origin = origin + R[:, 2] * (geo.plate_thickness_mm / 1000.0)
    return R, origin


def pixel_to_plate(camera: PinholeCamera, rig: RigConfig, pixels: np.ndarray,
                   pose: tuple[float, float, float], lift: float = 0.0) -> np.ndarray:
    """Intersect pixel rays with the plane ``lift`` above the plate surface; plate-frame (N, 2) m.

    With ``lift`` = the ball radius this is where the ball centre sits; the
    ball's contact point then has the same plate x, y.
    """
    R, origin = plate_frame(rig, pose)
    normal = R[:, 2]
    p0 = origin + normal * lift
    rays = camera.rays_base(pixels)
    denom = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ((p0 - camera.c_b) @ normal) / denom
    hits = camera.c_b + rays * s[:, None]
    local = (hits - origin) @ R
    return local[:, :2]


def plate_to_pixel(camera: PinholeCamera, rig: RigConfig, xy: np.ndarray,
                   pose: tuple[float, float, float], lift: float = 0.0) -> np.ndarray:
    """Plate-frame points (N, 2) m at ``lift`` above the surface to pixels (N, 2)."""
    R, origin = plate_frame(rig, pose)
    xy = np.atleast_2d(np.asarray(xy, float))
    local = np.concatenate([xy, np.full((xy.shape[0], 1), lift)], 1)
    return camera.project(local @ R.T + origin)
