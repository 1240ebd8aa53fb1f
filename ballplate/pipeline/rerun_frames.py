"""The loop's side of a Rerun recording: each frame's numbers kept as a row, handed over in batches.

Everything here runs without the Rerun SDK: the rows become plain numpy columns
(:class:`ballplate.pipeline.rerun_columns.FrameTable`) that a logger in this
process (:class:`ballplate.pipeline.rerun_sink.RerunSink`) or in a writer
process of its own (:class:`ballplate.pipeline.rerun_file_sink.RerunFileSink`)
turns into the recording.
"""

from __future__ import annotations

import math
import time
from typing import Callable

from ballplate.core.config import RigConfig
from ballplate.core.types import Observation
from ballplate.geometry.kinematics import LEG_NAMES
from ballplate.pipeline.records import FrameRecord, RunResult
from ballplate.pipeline.rerun_columns import FrameRows
from ballplate.pipeline.rerun_sender import BatchSender
from ballplate.pipeline.sinks import Sink

# what the sink keeps of each frame until it sends (m, rad, steps; measured is 0 or 1; the pose is
# the simulator's, NaN on a real rig: forward kinematics then runs where the batch is logged)
FIELDS = ("frame", "t", "bx", "by", "est_x", "est_y", "ref_x", "ref_y", "measured", "x_meas", "y_meas",
          "roll", "pitch", "heave", *(f"steps_{name}" for name in LEG_NAMES), "height", "pose_roll", "pose_pitch",
          "bz", "est_z", "impacts")


def metrics_text(result: RunResult) -> str:
    """The run's metrics and how it ended, as the recording's ``run/metrics`` markdown."""
    lines = [f"- **{k}**: {v}" for k, v in result.metrics.items()]
    if result.message:
        lines.append(f"- **ended**: {result.message}")
    return "\n".join(lines)


class RerunFrameSink(Sink):
    """Keeps each frame as one row and hands the rows over as a batch every ``flush_s`` seconds of wall time.

    A frame costs the loop one tuple appended to a list. The batch (a
    :class:`FrameTable` and the frame's camera images, when the loop runs on
    frames) goes to :meth:`_send_batch` on a :class:`BatchSender` thread; when that
    thread is ``queue_batches`` batches behind, a batch is dropped and its frames
    counted (``dropped``; the run's ``sink_frames_dropped`` counter and summary).
    Subclasses say where a batch goes.
    """

    def __init__(self, rig: RigConfig, flush_s: float = 0.5, clock: Callable[[], float] = time.monotonic,
                 queue_batches: int = 8, pace_s: float | None = None):
        self.rig = rig
        self.flush_s = float(flush_s)
        self.clock = clock
        self._next_send = clock() + self.flush_s
        self.rows = FrameRows(FIELDS)
        self._camera: list[tuple[int, float, object, tuple | None]] = []  # each camera image, the ball in it
        self.batches = 0  # how many times the buffer was handed to the sender (a few a second, not one a frame)
        self.sender = BatchSender(self._send_batch, maxsize=queue_batches, pace_s=pace_s)

    def _send_batch(self, batch) -> None:
        """On the sender thread: one batch ``(table, camera)`` to wherever the recording is made."""
        raise NotImplementedError

    def frame(self, rec: FrameRecord, obs: Observation) -> None:
        f, t = int(rec.frame), float(rec.t_cmd)
        bx, by = (rec.truth["x"], rec.truth["y"]) if rec.truth else (rec.est.x, rec.est.y)
        measured = bool(rec.measured)
        xm, ym = (rec.x_meas, rec.y_meas) if measured else (math.nan, math.nan)
        self.rows.add((f, t, bx, by, rec.est.x, rec.est.y, rec.ref.x, rec.ref.y, measured, xm, ym,
                       rec.tilt.roll, rec.tilt.pitch, rec.tilt.height(self.rig.geometry.home_height), *rec.steps,
                       *self._truth_pose(rec), *self._ball_height(rec)))
        if obs is not None and getattr(obs, "frame", None) is not None:
            # the loop runs on frames (--sim-camera opencv, a live OpenCV camera): show what it saw
            self._camera.append((f, t, obs.frame, None if obs.pixel is None else tuple(obs.pixel)))
        if self.clock() >= self._next_send:
            self.send()
        self.sender.tick()

    def _ball_height(self, rec: FrameRecord) -> tuple:
        """The ball's lowest point above the plate (m; the simulator's when it has one), the estimate's, and the
        impacts so far: the third dimension of a bounce."""
        est_z = float(rec.est.z)
        truth = rec.truth or {}
        if "z_mm" in truth:
            return truth["z_mm"] / 1000.0 - self.rig.ball.radius, est_z, float(truth.get("impacts", 0))
        return est_z, est_z, 0.0

    @staticmethod
    def _truth_pose(rec: FrameRecord) -> tuple:
        """The simulator's plate pose (height, roll, pitch); NaN when there is none (found where it is logged)."""
        if rec.truth and "roll" in rec.truth:
            return rec.truth["height"], rec.truth["roll"], rec.truth["pitch"]
        return math.nan, math.nan, math.nan

    def send(self, wait: bool = False) -> None:
        """Hand every buffered frame to the sender thread now (dropped and counted if its queue is full)."""
        table, camera = self.rows.take(), self._camera
        self._camera = []
        self.sender.put((table, camera), len(table) if table is not None else len(camera), wait=wait)
        self.batches += 1
        self._next_send = self.clock() + self.flush_s

    @property
    def dropped(self) -> int:
        """Frames lost because the sender fell a whole queue of batches behind."""
        return self.sender.dropped_frames

    def _send_rest(self, result: RunResult) -> None:
        """At the end: the last batch (waiting now is fine: the loop is over), the sender stopped, drops counted."""
        self.send(wait=True)
        try:
            self.sender.close()
        finally:
            if self.dropped:
                result.counters.setdefault("sink_frames_dropped", {})[self.name] = self.dropped
