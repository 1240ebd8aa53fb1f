"""Run metrics, defined once (docs/reference/metrics.md quotes these definitions).

* ``settling_time_s``: the first time after which the distance to the setpoint
  stays within 2% of the initial error (at least 2 mm) until the end of the
  run; null if it never does, and null under a moving reference. Under a step
  reference (one that jumps and holds, ``step:X,Y:T``) it is measured from the
  last step, with the error at the step as the initial error
  (``reference: "step"``, ``step_at_s``).
* ``overshoot_pct``: the largest excursion past the setpoint along the initial
  error direction, as a percentage of the initial error (0 if none; null under
  a moving reference; from the last step under a step reference).
* ``rms_error_mm``: RMS distance between the ball and the reference over the
  run (from ``rms_from_s`` on, when given).
* ``max_tilt_deg``: the largest commanded tilt magnitude.
* ``ball_lost``: the ball left the plate.

The ball position is the simulator's truth at the moment each command is
sent (when the reference is evaluated) when there is one, else the estimate.
"""

from __future__ import annotations

import math

import numpy as np

SETTLE_FRACTION = 0.02
SETTLE_MIN_BAND_M = 0.002
MAX_STEPS = 8  # a reference that jumps at most this often (and holds between) is a step reference


def _ball_xy(r) -> tuple[float, float]:
    """The ball at a frame: the truth when the run has one (m or mm), else the estimate."""
    t = r.truth
    if t:
        if "x_now" in t:  # the simulator's truth at the command time, when the reference is taken
            return t["x_now"], t["y_now"]
        if t.get("x") is not None and t.get("y") is not None:
            return t["x"], t["y"]
        if t.get("x_mm") is not None and t.get("y_mm") is not None:  # a rendered frame's truth
            return t["x_mm"] / 1000.0, t["y_mm"] / 1000.0
    return r.est.x, r.est.y


def _positions(records) -> tuple[np.ndarray, np.ndarray]:
    xy = np.array([_ball_xy(r) for r in records], float)
    ref = np.array([(r.ref.x, r.ref.y) for r in records])
    return xy, ref


def settling_time(t: np.ndarray, dist: np.ndarray, initial: float) -> float | None:
    band = max(SETTLE_FRACTION * initial, SETTLE_MIN_BAND_M)
    outside = np.flatnonzero(dist > band)
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    if last == len(t) - 1:
        return None
    return float(t[last + 1])


def compute_metrics(records, ball_lost: bool = False, rms_from_s: float = 0.0,
                    setpoint: tuple[float, float] | None = None) -> dict:
    """The run's metrics from the loop's frame records (the truth in them when there is one)."""
    if not records:
        return _no_metrics(ball_lost)
    t = np.array([r.t_cmd for r in records])
    xy, ref = _positions(records)
    tilt = np.array([math.hypot(r.tilt.roll, r.tilt.pitch) for r in records])
    measured = [r.measured for r in records]
    return metrics_of(t, xy, ref, tilt, measured, ball_lost, rms_from_s, setpoint)


def _no_metrics(ball_lost: bool) -> dict:
    return {"settling_time_s": None, "overshoot_pct": None, "rms_error_mm": None,
            "max_tilt_deg": None, "ball_lost": ball_lost, "frames": 0, "duration_s": 0.0,
            "detection_rate": None}


def metrics_of(t: np.ndarray, xy: np.ndarray, ref: np.ndarray, tilt: np.ndarray, measured, ball_lost: bool = False,
               rms_from_s: float = 0.0, setpoint: tuple[float, float] | None = None) -> dict:
    """The metrics from a run's samples, for a caller with no frame records (``sim-rig``'s own ball).

    Parameters
    ----------
    t : (N,) array
        Sample times (s from the run's start).
    xy, ref : (N, 2) arrays
        The ball and the reference (m).
    tilt : (N,) array
        The tilt's magnitude (rad).
    measured : sequence of bool
        Whether the camera saw the ball at each sample.
    ball_lost, rms_from_s, setpoint
        As for :func:`compute_metrics`.
    """
    if len(t) == 0:
        return _no_metrics(ball_lost)
    sp = np.asarray(setpoint, float) if setpoint is not None else ref[-1]
    # settling and overshoot describe a move to one fixed setpoint: the whole run's, or
    # after a step of the reference (``step:...``) the move from the last step on; under a
    # moving reference (a circle, a figure-8) they mean nothing and are null
    jumps = np.flatnonzero(np.any(np.abs(np.diff(ref, axis=0)) > 1e-9, axis=1)) if len(ref) > 1 else []
    fixed = setpoint is not None or len(jumps) == 0
    kind = "fixed" if fixed else "moving"
    start = 0
    if not fixed and len(jumps) <= MAX_STEPS:
        fixed, kind, start = True, "step", int(jumps[-1]) + 1
    e0 = xy[start] - sp
    initial = float(np.hypot(*e0))
    dist_sp = np.hypot(*(xy[start:] - sp).T)
    settle = settling_time(t[start:], dist_sp, initial) if initial > 0 and fixed else None
    if settle is not None and kind == "step":
        settle -= float(t[start])  # measured from the step
    if not fixed:
        overshoot = None
    elif initial > 1e-9:
        along = (xy[start:] - sp) @ (e0 / initial)
        overshoot = max(0.0, float(-along.min())) / initial * 100.0
    else:
        overshoot = 0.0
    mask = t >= rms_from_s
    err = np.hypot(*(xy - ref).T)[mask]
    finite = np.isfinite(xy).all(axis=1)
    return {
        "settling_time_s": settle,
        "overshoot_pct": round(overshoot, 4) if overshoot is not None else None,
        "rms_error_mm": float(np.sqrt(np.mean(err[np.isfinite(err)] ** 2)) * 1000.0) if err.size else None,
        "max_tilt_deg": float(np.degrees(tilt.max())),
        "ball_lost": bool(ball_lost or not finite.all()),
        "frames": len(t),
        "duration_s": float(t[-1]),
        "detection_rate": float(np.mean(measured)),
        "initial_error_mm": initial * 1000.0,
        "reference": kind,
        **({"step_at_s": float(t[start])} if kind == "step" else {}),
    }
