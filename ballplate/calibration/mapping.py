"""Pixel -> plate mappings used by ``track`` and ``balance``.

Two kinds behind one method, ``to_plate(u, v, pose) -> (x, y)`` in metres in
the plate frame:

* :class:`PaperLinearMapper` is the paper's sketch: subtract the hard-coded
  centre (158, 104) px, swap the axes (ball x = Pixy y) and scale the frame to
  the 240 mm circumscribed radius. It ignores the tilt and the lens.
* :class:`CameraMapper` undistorts the pixel and intersects its ray with the
  plate at the current commanded pose, lifted by the ball radius.
"""

from __future__ import annotations

import numpy as np

from ..camera_model import PinholeCamera, pixel_to_plate, plate_to_pixel
from ..config import RigConfig

SKETCH_CENTRE_PX = (158.0, 104.0)
SKETCH_RADIUS_MM = 240.0


class PaperLinearMapper:
    """``convertToMillimeters`` of the sketch, for a frame of the rig's size."""

    name = "paper-linear"

    def __init__(self, rig: RigConfig, centre_px: tuple[float, float] = SKETCH_CENTRE_PX,
                 radius_mm: float = SKETCH_RADIUS_MM):
        self.width = rig.camera.width_px
        self.height = rig.camera.height_px
        self.centre = centre_px
        self.radius = radius_mm / 1000.0

    def to_plate(self, u: float, v: float, pose=None) -> tuple[float, float]:
        x = (v - self.centre[1]) / self.height * 2.0 * self.radius
        y = (u - self.centre[0]) / self.width * 2.0 * self.radius
        return x, y

    def to_pixel(self, x: float, y: float, pose=None) -> tuple[float, float]:
        u = y / (2.0 * self.radius) * self.width + self.centre[0]
        v = x / (2.0 * self.radius) * self.height + self.centre[1]
        return u, v


class CameraMapper:
    """Tilt-aware mapping through a (calibrated or nominal) pinhole camera."""

    name = "camera"

    def __init__(self, rig: RigConfig, camera: PinholeCamera | None = None):
        self.rig = rig
        self.camera = camera or PinholeCamera.nominal(rig)
        self.lift = rig.ball.radius
        self.home = (rig.geometry.home_height, 0.0, 0.0)

    def to_plate(self, u: float, v: float, pose=None) -> tuple[float, float]:
        xy = pixel_to_plate(self.camera, self.rig, np.array([[u, v]]), pose or self.home, self.lift)[0]
        return float(xy[0]), float(xy[1])

    def to_pixel(self, x: float, y: float, pose=None) -> tuple[float, float]:
        uv = plate_to_pixel(self.camera, self.rig, np.array([[x, y]]), pose or self.home, self.lift)[0]
        return float(uv[0]), float(uv[1])
