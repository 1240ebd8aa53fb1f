"""How a recording's measurements depend on the plate pose they were mapped at.

The loop maps each pixel onto the plate at the pose it *commanded* for the frame's capture
time; the plate is not there yet (the transport, the drive and its backlash lag behind the
command), so a moving plate leaves a small error in each measurement that follows its tilt
rate, which a latency fit reads as a shorter latency. :func:`pose_sensitivity` gives, for each
recorded pixel, the mapping's derivative with respect to the plate's roll and pitch at the pose
it was mapped at, so that the fit can put each measurement where the plate it models really was
(``x_true = x_measured + J (pose_true - pose_mapped)``). A mapping that ignores the pose (the
paper's linear map, a point calibration) has J = 0 and needs nothing.
"""

from __future__ import annotations

import math

import numpy as np

from ballplate.core.config import RigConfig

STEP_RAD = 1e-4  # the finite difference of the derivative (the mapping is smooth over far more)
MATCH_M = 5e-5  # a row is corrected only where re-mapping its pixel reproduces its recorded position


def recorded_mapper(meta: dict, rig: RigConfig):
    """The mapper a recording's metadata names (its calibration's when it holds one, else the rig's
    nominal camera), or None for a mapping that ignores the plate pose or one it cannot rebuild."""
    from ballplate.calibration.calibfile import Calibration, _parse
    from ballplate.core.errors import BallplateError
    from ballplate.geometry.mapping import CameraMapper, corrected

    mapping = meta.get("mapping") if isinstance(meta.get("mapping"), dict) else {}
    kind = mapping.get("kind")
    if kind == "camera":
        return corrected(CameraMapper(rig))
    cal = meta.get("calibration")
    if kind == "calibration" and isinstance(cal, dict):
        try:
            return corrected(Calibration(_parse({k: v for k, v in cal.items() if k != "path"}), rig).mapper())
        except (BallplateError, ValueError, TypeError, KeyError):
            return None
    return None


def pose_sensitivity(mapper, pixels: np.ndarray, poses: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """(N, 2, 2): d(x, y)/d(roll, pitch) of each pixel's mapping at the pose it was mapped at.

    ``pixels`` (N, 2) px, ``poses`` (N, 3) (heave m, roll rad, pitch rad), ``measured`` (N, 2) m the
    positions the run recorded. A row whose pixel does not map back onto its recorded position (another
    mapping was used, or none) gets zeros: it is left as it was measured.
    """
    out = np.zeros((len(pixels), 2, 2))
    if mapper is None:
        return out
    for i, ((u, v), pose, meas) in enumerate(zip(pixels.tolist(), poses.tolist(), measured.tolist())):
        if not all(math.isfinite(c) for c in (u, v, *meas)):
            continue
        base = np.array(mapper.to_plate(u, v, tuple(pose)))
        if not np.all(np.abs(base - meas) <= MATCH_M):
            continue
        for j in (1, 2):
            moved = list(pose)
            moved[j] += STEP_RAD
            out[i, :, j - 1] = (np.array(mapper.to_plate(u, v, tuple(moved))) - base) / STEP_RAD
    return out


def mapped_poses(t_capture: np.ndarray, t_cmd: np.ndarray, cmd_poses: np.ndarray, home: float) -> np.ndarray:
    """(N, 3) the pose each frame was mapped at: the last command sent at or before its capture time
    (the level pose at ``home`` before the first), as the loop's ``commanded_pose`` picks it."""
    order = np.argsort(t_cmd, kind="stable")
    k = np.searchsorted(t_cmd[order], t_capture, side="right") - 1
    level = np.array([home, 0.0, 0.0])
    return np.where((k >= 0)[:, None], cmd_poses[order][np.maximum(k, 0)], level)
