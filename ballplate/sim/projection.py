"""Scalar projection of the ball through a pinhole camera, for the sensor's per-frame path.

The same geometry as :func:`ballplate.camera_model.plate_to_pixel` (and tested
against it), unrolled into plain floats because a numpy call per frame would
cost more than the physics of that frame.
"""

from __future__ import annotations

import math

from ..camera_model import PinholeCamera
from ..config import RigConfig


class BallProjector:
    """Plate-frame ball centre at a plate pose -> distorted pixel and apparent diameter."""

    def __init__(self, camera: PinholeCamera, rig: RigConfig):
        self.camera = camera
        K = camera.K
        self.fx, self.skew, self.cx = float(K[0, 0]), float(K[0, 1]), float(K[0, 2])
        self.fy, self.cy = float(K[1, 1]), float(K[1, 2])
        d = [float(v) for v in list(camera.dist) + [0.0] * 5][:5]
        self.k1, self.k2, self.p1, self.p2, self.k3 = d
        self.distorted = any(d)
        self.R = [float(v) for v in camera.R_bc.ravel()]  # camera -> base, row-major
        self.c = [float(v) for v in camera.c_b]
        self.offset = rig.geometry.height_offset_mm / 1000.0
        self.thickness = rig.geometry.plate_thickness_mm / 1000.0
        self.width = camera.width
        self.height = camera.height

    def project(self, x: float, y: float, lift: float, height: float, roll: float,
                pitch: float, radius: float = 0.0):
        """(u, v, diameter_u, diameter_v) in pixels, or None if behind the camera.

        The diameters are the ball's silhouette (radius in m) at its depth.
        """
        ca, sa = math.cos(roll), math.sin(roll)
        cb, sb = math.cos(pitch), math.sin(pitch)
        z = lift + self.thickness
        # base = R(roll, pitch) @ (x, y, z) + (0, 0, height + offset)
        bx = cb * x + sa * sb * y + sb * ca * z
        by = ca * y - sa * z
        bz = -sb * x + cb * sa * y + ca * cb * z + height + self.offset
        dx, dy, dz = bx - self.c[0], by - self.c[1], bz - self.c[2]
        R = self.R
        xc = R[0] * dx + R[3] * dy + R[6] * dz
        yc = R[1] * dx + R[4] * dy + R[7] * dz
        zc = R[2] * dx + R[5] * dy + R[8] * dz
        if zc <= 0.0:
            return None
        xn, yn = xc / zc, yc / zc
        if self.distorted:
            r2 = xn * xn + yn * yn
            radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2 + self.k3 * r2 * r2 * r2
            xd = xn * radial + 2.0 * self.p1 * xn * yn + self.p2 * (r2 + 2.0 * xn * xn)
            yd = yn * radial + self.p1 * (r2 + 2.0 * yn * yn) + 2.0 * self.p2 * xn * yn
        else:
            xd, yd = xn, yn
        u = self.fx * xd + self.skew * yd + self.cx
        v = self.fy * yd + self.cy
        dist = math.sqrt(xc * xc + yc * yc + zc * zc)
        # a sphere's silhouette subtends 2 asin(r / dist); at the image centre that is f * tan
        half = math.tan(math.asin(min(radius / dist, 1.0))) if radius > 0.0 else 0.0
        return u, v, 2.0 * self.fx * half, 2.0 * self.fy * half
