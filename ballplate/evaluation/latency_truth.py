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
                        fps: float) -> float:
    """The latency a live run on ``sim-rig`` truly has, in frames: the camera's, the link's two parts (ms,
    on the board's clock: a camera frame to its BLOCKS leaving the board, and that BLOCKS leaving to the
    command it brings arriving), and the plate's lag behind its motors.

    Why the link's parts add as they are, with frames timed on the board's clock
    (:mod:`ballplate.link.frame_clock`): frame k, stamped s_k on the board as the camera delivered it, is
    placed at T_k = s_k + m
    (m the clock's typical delay) and the command it brings is stamped T_k too; that command reaches the
    board at s_k + D_k, D_k its own trip (the board's part, the pty both ways, the host's loop). The ball
    in frame j, exposed the camera's latency c before s_j, shows the plate as the commands that had
    reached it then (and the backlash b) left it, so T_j - T_k = c + D_k + b: m cancels, and the latency
    is the camera's plus each command's own trip. A least-squares shift (``identify``'s fit, as
    :func:`lag_behind`) reads the time mean of D_k, so ``board_ms`` and ``host_ms`` are the parts' means (a
    link whose delay has a long tail, a busy host's, has its mean above its median).
    """
    return camera_frames + (board_ms + host_ms) / 1000.0 * fps + backlash_frames
