"""What a run produces: one record per frame, and the result with why it ended.

Why the run stopped is a field (:class:`Stop`), never a phrase to search a
message for: the metrics, the exit code and the closing line of every command
read ``result.stop.reason``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ballplate.core.types import BallState, Reference, TiltCommand


class StopReason(str, enum.Enum):
    """Why a run ended. The first two are a run that did what it was asked."""

    DURATION = "duration"  # the requested time has passed
    SOURCE_ENDED = "source ended"  # a replay, video or bounded source has no more frames
    BALL_LOST = "ball lost"  # the ball left the plate (live: the estimate did, or it was not seen for too long)
    FEED_DEGRADED = "feed degraded"  # frame rate, detection or the serial link below the health limits
    FAULT = "fault"  # the controller raised or returned an invalid command; the plate was levelled
    RIG_STOPPED = "rig stopped"  # the firmware stopped the run (watchdog HOLD, ESTOP, FAULT)
    ERROR = "error"  # a device or file failed under the run
    INTERRUPTED = "interrupted"  # Ctrl-C


@dataclass(frozen=True)
class Stop:
    """A reason and, when the run ended early, the line that says why."""

    reason: StopReason
    message: str | None = None

    @property
    def completed(self) -> bool:
        return self.reason in (StopReason.DURATION, StopReason.SOURCE_ENDED)


@dataclass
class FrameRecord:
    """Everything one frame produced, for metrics, datasets and Rerun.

    ``seen``: the locate stage found a ball; ``measured``: it also mapped to a
    finite plate position (what the estimator was given). In a run without a
    controller (``track``) ``ref``, ``tilt`` and ``steps`` are None, and ``tilt``
    is the recorded commanded tilt when the source had one.
    """

    frame: int
    t: float  # capture time of the observation
    t_cmd: float  # when the command was computed and sent (the receive time)
    seen: bool
    measured: bool
    u: float
    v: float
    x_meas: float
    y_meas: float
    est: BallState | None
    ref: Reference | None
    tilt: TiltCommand | None
    steps: tuple[int, int, int] | None
    limited: bool = False
    updated: bool = False  # the controller ran on this frame (it may run slower than the camera)
    truth: dict | None = None
    cost_s: float = 0.0  # estimator + controller time on this frame (not safety, IK, actuator)
    step_s: float = 0.0  # the whole step: locate, mapping, estimator, controller, safety, IK, actuator
    # the motor positions the drive reports and the loop time they refer to (None: it reports none);
    # they tell the drive's real motion from the targets, which ``identify`` needs to tell the
    # actuator's lag from the camera's
    drive: tuple[float, tuple[int, int, int]] | None = None
    # why the health stage refused the located pixel: "outside_frame" (an impossible pixel, not a
    # detection) or "off_plate" (mapped beyond the plate's margin); None when it took it or none was located
    rejected: str | None = None


@dataclass
class RunResult:
    """A finished run: its records, its metrics, and why it stopped.

    Attributes
    ----------
    records : list of FrameRecord
        One per frame, in order.
    metrics : dict
        The run metrics (:func:`ballplate.pipeline.metrics.compute_metrics`) when
        a controller ran; empty for a tracking run.
    stop : Stop
        Why it ended.
    counters : dict
        What the pipeline counted on the way (frames skipped by a slow sink, the
        health monitor's rejections, ...).
    error : BaseException, optional
        The error that ended the run (``stop.reason`` is ERROR), when the caller
        asked to have it returned instead of raised.
    """

    records: list[FrameRecord]
    metrics: dict
    stop: Stop
    counters: dict = field(default_factory=dict)
    error: BaseException | None = None

    @property
    def message(self) -> str | None:
        """Why the run ended early, or None when it ran its course."""
        return None if self.stop.completed else self.stop.message

    @property
    def ok(self) -> bool:
        """True when the run did what it was asked (the ball may still have been lost)."""
        return self.stop.reason not in (StopReason.FAULT, StopReason.RIG_STOPPED, StopReason.ERROR,
                                        StopReason.FEED_DEGRADED)

    @property
    def ball_lost(self) -> bool:
        return self.stop.reason is StopReason.BALL_LOST or bool(self.metrics.get("ball_lost"))

    @property
    def interrupted(self) -> bool:
        return self.stop.reason is StopReason.INTERRUPTED

    def array(self, name: str) -> np.ndarray:
        """A column over all frames, e.g. ``array('truth_x')``, ``array('truth_z')`` or ``array('roll')``."""
        nan = math.nan
        getters: dict[str, Callable[[FrameRecord], float]] = {
            "t": lambda r: r.t_cmd,
            "x": lambda r: r.est.x if r.est else nan, "y": lambda r: r.est.y if r.est else nan,
            "vx": lambda r: r.est.vx if r.est else nan, "vy": lambda r: r.est.vy if r.est else nan,
            "ref_x": lambda r: r.ref.x if r.ref else nan, "ref_y": lambda r: r.ref.y if r.ref else nan,
            "roll": lambda r: r.tilt.roll if r.tilt else nan,
            "pitch": lambda r: r.tilt.pitch if r.tilt else nan,
            "x_meas": lambda r: r.x_meas, "y_meas": lambda r: r.y_meas,
            "truth_x": lambda r: r.truth["x"] if r.truth else nan,
            "truth_y": lambda r: r.truth["y"] if r.truth else nan,
            # the ball centre's height above the plate and its rate (m, m/s), once it has left the plate
            "truth_z": lambda r: r.truth.get("z_mm", nan) / 1000.0 if r.truth else nan,
            "truth_vz": lambda r: r.truth.get("vz_mm_s", nan) / 1000.0 if r.truth else nan,
            "cost": lambda r: r.cost_s,
            "step": lambda r: r.step_s,
        }
        return np.array([getters[name](r) for r in self.records])


def exit_code(outcome: "Stop | RunResult") -> int:
    """The exit code of every run command (one table, docs/reference/exit-codes.md).

    ======  ==========================================================================
    0       done: the run lasted its duration or its source ended
    1       the run failed: the ball was lost (also a completed run whose ball left the
            plate), the feed or link degraded, a controller fault, the rig stopped it,
            a device or file failed under the run
    2       bad input: raised before a run starts (one line on stderr, nothing written)
    130     interrupted (Ctrl-C)
    ======  ==========================================================================
    """
    stop = outcome.stop if isinstance(outcome, RunResult) else outcome
    if stop.reason is StopReason.INTERRUPTED:
        return 130
    if isinstance(outcome, RunResult) and outcome.ball_lost:
        return 1
    return 0 if stop.completed else 1
