"""The ball in three dimensions: the 2-D Kalman filter on the plate, with the vertical channel beside it.

Why a composition, not one bigger filter: the ball's position on the plate and its height are
seen by different measurements (the blob's centre, the blob's size) whose noises differ by an
order of magnitude, and the height needs modes (on the plate, in flight, landing) that the
plane's linear model has no use for. So the plane keeps its filter unchanged, bit for bit (the
2-D figures must not move), and :class:`~ballplate.control.vertical.VerticalEstimator` follows
the height, with the plate's surface under the ball computed from the commanded pose at the
filter's own x/y estimate. Dropouts and latency are handled in both the same way: a missing
sighting coasts (on the plate, or ballistically), and the state handed out is the one at
capture + latency.

Heights: an observation's ``z_mm`` is the ball CENTRE above the plate's surface (the radius when
it rolls); the vertical channel and :class:`~ballplate.core.types.BallState`'s ``z`` are the
ball's lowest point above it (0 on the plate), as the simulator's ``SimState.z``; ``vz`` is its
rate, relative to the plate (the channel's world speed less the plate's).
"""

from __future__ import annotations

import dataclasses
import math

from ballplate.control.base import Estimator
from ballplate.control.estimator import KalmanEstimator
from ballplate.control.vertical import VerticalEstimator
from ballplate.core.config import RigConfig
from ballplate.core.errors import ControllerError
from ballplate.core.types import BallState, TiltCommand


def height_meas_noise(rig: RigConfig) -> float:
    """Height noise (m, 1 sigma) of a ball resting on the plate, from the camera's size resolution.

    The image width is about ``2 f r / D`` px, so a pixel of width is ``D^2 / (2 f r)`` of range
    (:func:`ballplate.geometry.ball_range.range_per_pixel`); the width is a whole number of pixels
    plus the centroid's noise (the Pixy2's case; a sub-pixel tracker does better, so this is safe).
    The camera looks down, so range and height are nearly the same axis.
    """
    cam, radius = rig.camera, rig.ball.radius
    distance = cam.height_mm / 1000.0 - radius
    f = cam.focal_px
    if not (distance > radius and f > 0):
        raise ControllerError(f"3D estimator: the camera ({cam.height_mm} mm up) must be above the ball")
    # dD/dw of w = 2 f r / sqrt(D^2 - r^2), as ball_range.range_per_pixel (without building a camera)
    root = math.sqrt(distance * distance - radius * radius)
    per_px = root ** 3 / (2.0 * f * radius * distance)
    sigma_px = math.sqrt(cam.noise_px ** 2 + 1.0 / 12.0)
    return per_px * sigma_px


def plate_surface_z(pose: tuple[float, float, float], x: float, y: float) -> float:
    """World height (m, over the pose's height reference) of the plate's surface at plate (x, y).

    ``pose`` is (height m, roll rad, pitch rad) with R = Ry(pitch) Rx(roll): the plate point
    (x, y, 0) rises by the third row of R, (-sin pitch, cos pitch sin roll, .) . (x, y).
    """
    height, roll, pitch = pose
    return height - x * math.sin(pitch) + y * math.cos(pitch) * math.sin(roll)


class Kalman3DEstimator(Estimator):
    """x/y from the 2-D Kalman filter, z/vz/mode from the vertical channel.

    ``update(t, meas, tilt, height=None, pose=None)``: ``meas`` and ``tilt`` as the 2-D filter's;
    ``height`` the ball centre's height above the plate seen at ``t`` (m, ``Observation.z_mm``
    / 1000) or None; ``pose`` the plate's commanded pose at ``t`` (height, roll, pitch), None for
    the home pose. The loop passes the last two when ``wants_height`` is set. Every other
    attribute (``latency_s``, ``last_event``, ``describe`` ...) is the 2-D filter's.
    ``impact_fit``: the vertical channel re-times each impact from the sightings on both sides of it
    (:mod:`ballplate.control.hop_fit`); off by default (measured on the bounce benchmark's page).
    """

    wants_height = True

    @property
    def latency_s(self) -> float:
        """The 2-D filter's prediction horizon (s): both channels are read at the same moment."""
        return self.planar.latency_s

    def __init__(self, planar: KalmanEstimator, rig: RigConfig, height_noise: float | None = None,
                 restitution: float | None = None, impact_fit: bool = False):
        if not isinstance(planar, KalmanEstimator):
            raise ControllerError("3D estimator: it composes the Kalman filter, not "
                                  f"{type(planar).__name__}")
        self.planar = planar
        self.rig = rig
        self.radius = rig.ball.radius
        self.home = (rig.geometry.home_height, 0.0, 0.0)
        noise = height_meas_noise(rig) if height_noise is None else float(height_noise)
        self.vertical = VerticalEstimator(
            noise, latency_s=planar.latency_s,
            restitution=rig.ball.restitution if restitution is None else restitution, hop_fit=impact_fit)
        self._plate: tuple[float, float] | None = None  # (t, plate surface z) at the last update
        self.last_vertical = None

    def __getattr__(self, name):
        # only called for what this class lacks: the 2-D filter's attributes and methods
        if name == "planar":
            raise AttributeError(name)
        return getattr(self.planar, name)

    def reset(self) -> None:
        """Forget the ball in both channels."""
        self.planar.reset()
        self.vertical.reset()
        self._plate = None
        self.last_vertical = None

    def update(self, t: float, meas: tuple[float, float] | None, tilt: TiltCommand | None,
               height: float | None = None, pose: tuple[float, float, float] | None = None) -> BallState:
        state = self.planar.update(t, meas, tilt)
        if not self.planar.initialized:
            return state  # never seen: nothing to put the plate under
        planar = self.planar
        t = planar.t  # the 2-D filter's time (it treats a clock that steps back as simultaneous)
        plate_z = plate_surface_z(pose if pose is not None else self.home, planar.px, planar.py)
        plate_vz = 0.0
        if self._plate is not None and t > self._plate[0]:
            plate_vz = (plate_z - self._plate[1]) / (t - self._plate[0])
        self._plate = (t, plate_z)
        seen = None
        # a sighting the 2-D filter gated out (a false blob) or a non-finite size is no height either
        if (meas is not None and height is not None and math.isfinite(height)
                and planar.last_event in ("init", "update", "relock")):
            seen = float(height) - self.radius  # below 0 too: the vertical channel clips it where it must
        vs = self.vertical.update(t, seen, plate_z, plate_vz)
        self.last_vertical = vs
        # z and its rate relative to the plate under the ball (the plate's speed held over the latency,
        # as the vertical channel predicts it): 0 and 0 on the plate, as the simulator's SimState
        rate = 0.0 if vs.mode.value == "rolling" else vs.vz - self.vertical.plate_vz
        return dataclasses.replace(state, z=vs.height, vz=rate, mode=vs.mode.value)

    def describe(self) -> dict:
        v = self.vertical
        out = {**self.planar.describe(), "height_noise_m": math.sqrt(v.r),
               "restitution_prior": v.prior_restitution}
        if v.hop_fit:  # the record of a run without it stays as it was
            out["impact_fit"] = True
        return out


def with_height(estimator, rig: RigConfig, **options):
    """The 3-D estimator over ``estimator`` when it is the Kalman filter; anything else unchanged
    (a raw-measurement controller's passthrough has no model to carry a height)."""
    if isinstance(estimator, KalmanEstimator):
        return Kalman3DEstimator(estimator, rig, **options)
    return estimator


def estimated_hops(states) -> tuple[int, list[float]]:
    """(impacts, apexes m) of a run's estimates, in order: each apex is the highest estimated
    height of one stretch in the air (the first is the drop itself when the ball started there).

    ``states``: the run's BallStates (None or invalid ones are skipped).
    """
    impacts, apexes, top, in_air = 0, [], 0.0, False
    for s in states:
        if s is None or not s.valid:
            continue
        if s.mode == "impact":
            impacts += 1
        if s.mode == "flight":
            top, in_air = max(top, s.z) if in_air else s.z, True
        elif in_air:
            apexes.append(top)
            in_air = False
    if in_air:
        apexes.append(top)
    return impacts, apexes
