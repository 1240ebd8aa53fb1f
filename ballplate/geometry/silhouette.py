"""The perspective offset of a ball's image, and a mapping that takes it out.

A sphere seen off-axis images as an ellipse whose centre lies outward of the
projection of the sphere's centre: the tangent cone of half-angle a around a
direction at angle t from the optical axis meets the image plane between
tan(t - a) and tan(t + a), whose midpoint is sin t cos t / (cos^2 t - sin^2 a)
rather than tan t. Colour trackers (ours and the Pixy2) measure the ellipse;
the plate mapping wants the ray through the sphere's centre. On the default
rig the difference is up to about 0.3 px at 316x208 (0.55 px at 640x480; about
0.4 mm on the plate) near the rim;
lens distortion changes it (barrel distortion squeezes the outer side), so
with distortion the outline is traced through the lens model; without it the
formula is exact and costs a few floating-point operations
(:func:`ballplate.geometry.camera.silhouette_scale`), which is what the simulated Pixy2 and its mapping use.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.geometry.camera import PinholeCamera, pixel_to_plate, plate_frame, silhouette_scale


@functools.lru_cache(maxsize=8)
def _circle(points: int) -> tuple[np.ndarray, np.ndarray]:
    phi = np.linspace(0.0, 2 * math.pi, points, endpoint=False)
    return np.cos(phi), np.sin(phi)


def silhouette_centre(camera: PinholeCamera, centre_b: np.ndarray, radius: float,
                      points: int = 96) -> tuple[float, float]:
    """Pixel centroid of the image of a sphere (centre in the base frame, m).

    Without distortion the closed form; with it, the outline is the tangent
    cone's rim traced through the lens model and its polygon centroid taken.
    """
    cc = (np.asarray(centre_b, float) - camera.c_b) @ camera.R_bc  # camera frame
    d = float(np.linalg.norm(cc))
    if not np.any(camera.dist):
        k = silhouette_scale(cc[2] / d, min(radius / d, 0.999999)) / cc[2]
        K = camera.K
        return (float(K[0, 0] * cc[0] * k + K[0, 1] * cc[1] * k + K[0, 2]),
                float(K[1, 1] * cc[1] * k + K[1, 2]))
    n = cc / d
    sin_a = min(radius / d, 0.999999)
    cos_a = math.sqrt(1.0 - sin_a * sin_a)
    nx, ny, nz = float(n[0]), float(n[1]), float(n[2])
    # e1, e2: unit vectors across the cone's axis (n x z, or n x x near the axis's pole)
    e1 = (ny, -nx, 0.0) if abs(nz) < 0.9 else (0.0, nz, -ny)
    k = 1.0 / math.sqrt(e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2)
    e1 = (e1[0] * k, e1[1] * k, e1[2] * k)
    e2 = (ny * e1[2] - nz * e1[1], nz * e1[0] - nx * e1[2], nx * e1[1] - ny * e1[0])
    cos_phi, sin_phi = _circle(points)
    rim = [cos_a * c + sin_a * (cos_phi * a + sin_phi * b) for c, a, b in zip((nx, ny, nz), e1, e2)]
    xd, yd = camera._distort(rim[0] / rim[2], rim[1] / rim[2])
    u = camera.K[0, 0] * xd + camera.K[0, 1] * yd + camera.K[0, 2]
    v = camera.K[1, 1] * yd + camera.K[1, 2]
    un, vn = np.concatenate((u[1:], u[:1])), np.concatenate((v[1:], v[:1]))
    cross = u * vn - un * v
    area = cross.sum() / 2.0
    return float(((u + un) * cross).sum() / (6 * area)), float(((v + vn) * cross).sum() / (6 * area))


def centre_pixel(camera: PinholeCamera, rig: RigConfig, uv: tuple[float, float],
                 pose: tuple[float, float, float], radius: float, iterations: int = 3,
                 to_plate=None) -> tuple[float, float]:
    """The projected sphere centre that gives the measured silhouette centre ``uv`` for a ball on the plate.

    ``to_plate(u, v, pose)``, when given, is a faster scalar form of the camera's
    pixel-to-plate mapping (``CameraMapper.to_plate``), used for the guesses.
    """
    R, origin = plate_frame(rig, pose)
    target = np.asarray(uv, float)
    guess = target.copy()
    for _ in range(iterations):
        if to_plate is not None:
            xy = np.array(to_plate(float(guess[0]), float(guess[1]), pose))
        else:
            xy = pixel_to_plate(camera, rig, guess[None, :], pose, radius)[0]
        centre_b = origin + R @ np.array([xy[0], xy[1], radius])
        # offset = silhouette centre - projected centre, at the current guess of the ball
        offset = np.asarray(silhouette_centre(camera, centre_b, radius)) - camera.project(centre_b[None])[0]
        guess = target - offset
    return float(guess[0]), float(guess[1])
