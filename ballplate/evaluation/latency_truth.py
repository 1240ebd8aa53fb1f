"""The latency a simulated recording truly has, from the simulator's own plate: what ``identify`` is judged on.

The latency the estimator predicts over (and ``identify`` writes) runs from a target leaving the
host to the ball's response received, with the plate modelled as following the targets at the rig
file's stepper limits. On the simulator it has two parts that need no ball to measure: the camera's
latency (the plant's ``latency_frames``: a frame's exposure to its arrival), and the plate's lag
behind that model (the transport, a slower drive, the shafts' backlash), which is the time shift that
best lays the rig file's replay of the targets sent onto the plate's true tilt, each frame's truth at
its exposure. A benchmark tool only: no rig has its plate's truth.

On ``sim-rig`` the loop has a link between host and board as well: :func:`live_latency_frames`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

SETTLE_S = 1.0  # the first second (the plate levelling, the ball put down) is left out
LAG_GRID_S = np.arange(-0.02, 0.1 + 1e-9, 0.0005)  # the shifts looked at: faster drives to very slow ones


def true_tilt(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(exposure time s, roll rad, pitch rad) of the plate in every frame of a simulated recording."""
    from ballplate.sources.dataset_format import DatasetReader

    t, roll, pitch = [], [], []
    for row in DatasetReader(path).rows():
        truth = row.get("truth")
        if isinstance(truth, dict) and isinstance(truth.get("roll"), (int, float)):
            t.append(float(row["t_s"]))
            roll.append(float(truth["roll"]))
            pitch.append(float(truth["pitch"]))
    return np.array(t), np.array(roll), np.array(pitch)


def lag_behind(t: np.ndarray, roll: np.ndarray, pitch: np.ndarray, grid: np.ndarray, model_roll: np.ndarray,
               model_pitch: np.ndarray) -> float:
    """The shift d (s) for which ``model(t - d)`` best matches the true tilt (least squares over both
    axes, each with its own constant: the plate's level error), refined by the parabola through the least."""
    from ballplate.calibration.identification import _best  # the fit's own parabola through the grid's least

    keep = t >= t[0] + SETTLE_S
    tk = t[keep]
    cost = np.array([np.var(roll[keep] - np.interp(tk - d, grid, model_roll))
                     + np.var(pitch[keep] - np.interp(tk - d, grid, model_pitch)) for d in LAG_GRID_S])
    return _best(LAG_GRID_S, cost)


def true_latency_frames(path: str | Path, camera_latency_frames: float) -> float:
    """The latency a ``balance --sim --plant`` recording truly has, in frames: the plant's camera latency
    plus the plate's true lag behind the rig file's replay of the targets the run sent."""
    from ballplate.calibration.identification import plate_tilt, read_recording

    rec = read_recording(path)
    t, roll, pitch = true_tilt(path)
    if t.size < 2:
        return math.nan
    lag = lag_behind(t, roll, pitch, *plate_tilt(rec))
    return camera_latency_frames + lag / rec.rig.camera.frame_period


def backlash_lag_frames(path: str | Path) -> float:
    """The plate's true lag behind its motors' reported positions, in frames: what a drive's step counts
    cannot show (the shafts' backlash), on a simulated recording with the drive's positions."""
    from ballplate.calibration.identification import drive_plate_tilt, read_recording

    rec = read_recording(path)
    t, roll, pitch = true_tilt(path)
    if rec.drive_t is None or t.size < 2:
        return math.nan
    return lag_behind(t, roll, pitch, *drive_plate_tilt(rec)) / rec.rig.camera.frame_period


def live_latency_frames(camera_frames: float, board_ms: float, host_ms: float, backlash_frames: float,
                        fps: float, hold_ms: float = 0.0) -> float:
    """The latency a live run on ``sim-rig`` truly has, in frames: the camera's, the link's two parts (ms,
    on the board's clock: a camera frame's delivery to its BLOCKS leaving the board, and that BLOCKS leaving
    to the command it brings arriving), the plate's lag behind its motors, and ``hold_ms``, the mean time the
    emulated plate had held its count at a frame's exposure (it takes the firmware's counts at the end of
    each pass of the board's thread, a real shaft at each pulse).

    Why the link's parts add as they are, with frames timed on the board's clock
    (:mod:`ballplate.link.frame_clock`): frame j, delivered by the camera at d_j (exposed the camera's
    latency c before), is read by the firmware and stamped s_j = d_j + w_j (w_j: the wait for the board's
    pass and for its poll of the Pixy2), leaves in BLOCKS at s_j + u_j, is placed by the host at
    T_j = s_j + m (m the clock's typical delay), and the command it brings is stamped T_j too and reaches
    the board at s_j + u_j + h_j. A command stamped T_k shows in the first frame j exposed after it reached
    the plate (and the backlash b, and the hold z): d_j - c = s_k + u_k + h_k + b + z, so
    T_j - T_k = c + w_j + u_k + h_k + b + z: m cancels, and the latency is the camera's plus the board's part
    (w + u, delivery to BLOCKS leaving) plus the host's (h) plus the plate's lag behind the count (b + z).
    A least-squares shift (``identify``'s fit, as :func:`lag_behind`) reads their time means, so
    ``board_ms``, ``host_ms`` and ``hold_ms`` are the parts' means (a link whose delay has a long tail, a
    busy host's, has its mean above its median).
    """
    return camera_frames + (board_ms + host_ms + hold_ms) / 1000.0 * fps + backlash_frames
