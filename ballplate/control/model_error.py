"""How wrong the rig file may be: the model error a design must leave room for, from the file's sigmas.

Why: a controller designed on the rig file's model meets a real rig whose level,
latency and ball differ from it. How much they may differ is what the file says
about itself: ``identify`` writes each value with its 1-sigma uncertainty
(``[plate] level_sigma_deg``, ``[camera] latency_sigma_frames``, ``[ball]
gain_sigma``); a file that was not identified says nothing, and then each may be
as far off as the plants of a real build are (the bounds below, which
:data:`ballplate.sim.plant.PLANT_RANGES` draws from). Each error is expressed as a
fraction of the demand the design predicts, so they add:

- gain: a ball gain off by a fraction ``e`` scales the ball's response, and with it
  every demand the closed loop makes, by ``e``;
- latency: a delay error ``dL`` turns the loop's phase by ``w_c dL`` at its bandwidth
  ``w_c``, a relative error of the response of that size;
- level: a residual tilt ``d`` asks for ``sin(d) / sin(tilt_max)`` of the tilt limit on top.

A known value is taken ``k`` sigmas off (:data:`SIGMAS`), never further than its
unknown bound; the worst case is their sum (triangle inequality). See
docs/reference/robust-design.md for the rule that turns it into margins, and for
the one limit on top where the file measured its drive (``[stepper]
drive_accel_steps_s2``): the margin may not ask more than that drive gives.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

from ballplate.core.config import RigConfig

SIGMAS = 2.0  # a known value is taken this many of its sigmas off (95 % per key)
# How far an unidentified rig may be from its file (the plant ranges of a real build: docs/reference/plant-model.md)
LEVEL_BOUND_DEG = 0.5  # each axis's level error lies within +-0.5 deg
LATENCY_BOUND_FRAMES = 0.84  # camera 1.0-1.6 frames + transport 2-9 ms (0.12-0.54 frames) against the file's 1.3
GAIN_BOUND = 1.0 - (3.0 / 5.0) / (5.0 / 7.0)  # a hollow ball where the file says solid: 16 % less gain


@dataclass(frozen=True)
class ModelError:
    """The worst-case model error at ``k`` sigma, each part a fraction of the predicted demand.

    Attributes
    ----------
    level, latency, gain : float
        The level's residual tilt over the tilt limit, the latency's phase error at the loop's
        bandwidth, the ball gain's relative error.
    """

    level: float
    latency: float
    gain: float

    @property
    def total(self) -> float:
        """Their sum: the worst case of errors that may all point the same way."""
        return self.level + self.latency + self.gain


def _bounded(sigma: float, bound: float, known: bool) -> float:
    """``SIGMAS`` sigma for a known value, never more than its bound; the bound for an unknown one."""
    return min(SIGMAS * sigma, bound) if known else bound


def model_error(rig: RigConfig, bandwidth_rad_s: float, tilt_max_rad: float) -> ModelError:
    """The model error a design on ``rig`` must allow for, from the file's own sigmas.

    Parameters
    ----------
    rig : RigConfig
        Its ``level_sigma_deg`` (> 0: measured), ``latency_sigma_frames`` and ``gain_sigma`` (>= 0: identified).
    bandwidth_rad_s : float
        The closed loop's bandwidth (its fastest pole that is not a pure delay).
    tilt_max_rad : float
        The tilt limit the design uses.
    """
    level_deg = _bounded(rig.plate.level_sigma_deg, LEVEL_BOUND_DEG, rig.plate.level_sigma_deg > 0)
    latency_frames = _bounded(rig.camera.latency_sigma_frames, LATENCY_BOUND_FRAMES, rig.camera.latency_sigma_frames >= 0)
    gain = _bounded(rig.ball.gain_sigma, GAIN_BOUND, rig.ball.gain_sigma >= 0)
    return ModelError(level=math.sin(math.radians(level_deg)) / math.sin(tilt_max_rad),
                      latency=bandwidth_rad_s * latency_frames * rig.camera.frame_period, gain=gain)


def unknown_model_error(rig: RigConfig, bandwidth_rad_s: float, tilt_max_rad: float) -> ModelError:
    """The model error of ``rig`` with nothing identified: every part at its bound."""
    return ModelError(level=math.sin(math.radians(LEVEL_BOUND_DEG)) / math.sin(tilt_max_rad),
                      latency=bandwidth_rad_s * LATENCY_BOUND_FRAMES * rig.camera.frame_period, gain=GAIN_BOUND)


def margin_for(robust_margin: float, error: ModelError, unknown: ModelError) -> float:
    """The fraction of each limit a prediction may use when the model is off by ``error``.

    The true demand may exceed the predicted one by the fraction ``error.total``, so a
    prediction held within ``m0 / (1 + error.total)`` of the limits keeps the true demand
    within ``m0``; ``m0`` is what ``robust_margin`` is for an unidentified rig:
    ``robust_margin * (1 + unknown.total)``. An unidentified rig gets ``robust_margin`` exactly.
    """
    if error.total >= unknown.total:
        return robust_margin
    return robust_margin * (1.0 + unknown.total) / (1.0 + error.total)


def drive_margin(margin: float, robust_margin: float, rig: RigConfig, unknown: ModelError,
                 accel_margin: float) -> float:
    """``margin`` held to what the drive the file measured can give (unchanged where it measured none).

    The prediction asks ``margin * accel_margin`` of the tilt acceleration the file's
    ``max_accel_steps_s2`` gives; a drive that reaches ``r = drive_accel_steps_s2 / max_accel_steps_s2``
    of it gives ``r`` of that tilt acceleration (a leg's step acceleration over the steps a radian of
    tilt costs the worst leg). The file writes the drive's lag as a pure delay, which it is only while
    the drive keeps up, so the headroom above the prediction is the unidentified rig's
    ``1 + unknown.total``: ``margin <= r / (accel_margin (1 + unknown.total))``. Never below
    ``robust_margin``, which holds on the drives of a real build without knowing them.
    """
    drive = rig.stepper.drive_accel_steps_s2
    if drive <= 0.0:
        return margin
    share = min(1.0, drive / rig.stepper.max_accel_steps_s2)
    return min(margin, max(robust_margin, share / (accel_margin * (1.0 + unknown.total))))


def bandwidth(poles_z, dt: float) -> float:
    """The fastest closed-loop pole's natural frequency ``|ln z| / dt`` (rad/s), pure delays (poles at 0) left out."""
    freqs = [abs(cmath.log(complex(z))) / dt for z in poles_z if abs(z) > 1e-9]
    return max(freqs) if freqs else 0.0
