"""The perspective offset of a ball's image, and a mapping that takes it out.

A sphere seen off-axis images as an ellipse whose centre lies outward of the
projection of the sphere's centre: the tangent cone of half-angle a around a
direction at angle t from the optical axis meets the image plane between
tan(t - a) and tan(t + a), whose midpoint is sin t cos t / (cos^2 t - sin^2 a)
rather than tan t. Colour trackers (ours and the Pixy2) measure the ellipse;
the plate mapping wants the ray through the sphere's centre. On the default
rig the difference is up to about 0.6 px (1 mm on the plate) near the rim;
lens distortion changes it (barrel distortion squeezes the outer side), so
the outline is traced through the lens model rather than by the formula.
"""

from __future__ import annotations

import math

import numpy as np

from ..camera_model import PinholeCamera, pixel_to_plate, plate_to_pixel
from ..config import RigConfig


def silhouette_centre(camera: PinholeCamera, centre_b: np.ndarray, radius: float,
                      points: int = 96) -> tuple[float, float]:
    """Pixel centroid of the image of a sphere (centre in the base frame, m).

    The outline is the tangent cone's rim, traced through the lens model
    (distortion included), and its polygon centroid taken.
    """
    cc = (np.asarray(centre_b, float) - camera.c_b) @ camera.R_bc  # camera frame
    d = float(np.linalg.norm(cc))
    n = cc / d
    sin_a = min(radius / d, 0.999999)
    cos_a = math.sqrt(1.0 - sin_a * sin_a)
    e1 = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    phi = np.linspace(0.0, 2 * math.pi, points, endpoint=False)
    rim = cos_a * n[None, :] + sin_a * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    xd, yd = camera._distort(rim[:, 0] / rim[:, 2], rim[:, 1] / rim[:, 2])
    u = camera.K[0, 0] * xd + camera.K[0, 1] * yd + camera.K[0, 2]
    v = camera.K[1, 1] * yd + camera.K[1, 2]
    un, vn = np.roll(u, -1), np.roll(v, -1)
    cross = u * vn - un * v
    area = cross.sum() / 2.0
    return float(((u + un) * cross).sum() / (6 * area)), float(((v + vn) * cross).sum() / (6 * area))


def centre_pixel(camera: PinholeCamera, rig: RigConfig, uv: tuple[float, float],
                 pose: tuple[float, float, float], radius: float, iterations: int = 3) -> tuple[float, float]:
    """The projected sphere centre that gives the measured silhouette centre ``uv`` for a ball on the plate."""
    from ..camera_model import plate_frame

    R, origin = plate_frame(rig, pose)
    target = np.asarray(uv, float)
    guess = target.copy()
    for _ in range(iterations):
        xy = pixel_to_plate(camera, rig, guess[None, :], pose, radius)[0]
        centre_b = origin + R @ np.array([xy[0], xy[1], radius])
        offset = np.asarray(silhouette_centre(camera, centre_b, radius)) - \
            plate_to_pixel(camera, rig, xy[None, :], pose, radius)[0]
        guess = target - offset
    return float(guess[0]), float(guess[1])


class SilhouetteCorrectedMapper:
    """Wraps a camera mapping (``camera``, ``rig``, ``lift`` attributes): measured blob centre -> plate."""

    def __init__(self, inner):
        self.inner = inner
        self.camera = inner.camera
        self.rig = inner.rig
        self.radius = inner.lift
        self.home = (inner.rig.geometry.home_height, 0.0, 0.0)
        self.name = f"{getattr(inner, 'name', 'camera')}+silhouette"

    def to_plate(self, u: float, v: float, pose=None) -> tuple[float, float]:
        pose = pose or self.home
        cu, cv = centre_pixel(self.camera, self.rig, (u, v), pose, self.radius)
        return self.inner.to_plate(cu, cv, pose)

    def to_pixel(self, x: float, y: float, pose=None) -> tuple[float, float]:
        from ..camera_model import plate_frame

        pose = pose or self.home
        R, origin = plate_frame(self.rig, pose)
        return silhouette_centre(self.camera, origin + R @ np.array([x, y, self.radius]), self.radius)


def corrected(mapper):
    """The mapper with the silhouette correction when it is a camera mapping; else unchanged."""
    if all(hasattr(mapper, a) for a in ("camera", "rig", "lift")):
        return SilhouetteCorrectedMapper(mapper)
    return mapper
