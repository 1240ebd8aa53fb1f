"""Rerun logging of a balance run (rerun-sdk 0.41).

Entity layout (hierarchical, static geometry logged once):

* ``plate/ball``, ``plate/setpoint``, ``plate/trail``: the plate seen from above, mm (2D)
* ``series/ball/{x,y}``, ``series/ref/{x,y}``: position time series, mm
* ``series/tilt/{roll,pitch}``: commanded tilt, deg
* ``series/heave/height``: commanded plate height (the sketch's ``hz``), mm
* ``series/height/{ball,estimate}``: the ball's lowest point above the plate (truth, estimate), mm;
  ``series/height/impact`` marks each impact
* ``series/error/{x,y,distance}``: ball - reference, mm; ``series/error/unseen`` marks frames without the ball
* ``camera/image``, ``camera/ball``: the frame and the ball found in it, when the loop runs on frames
* ``rig``: Z-up view coordinates (logged once)
* ``series/steps/{A,B,C}``: motor step targets
* ``rig/...``: 3D view of the platform (base, motor joints, legs, plate, ball), mm

Two timelines: ``frame`` (sequence) and ``time`` (capture time, s).
Frames are buffered and sent as columns twice a second (:mod:`ballplate.pipeline.rerun_frames`),
logged from the sink's own thread (:class:`RerunSink`) or, for ``--save``, from a writer process
of its own (:mod:`ballplate.pipeline.rerun_file_sink`), so logging stays off the control path.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.geometry.fastkin import FastKinematics
from ballplate.geometry.kinematics import LEG_NAMES, Kinematics
from ballplate.pipeline.records import RunResult
from ballplate.pipeline.rerun_columns import (FrameTable, equal_strips, per_row, points_columns, same_colour, send,
                                              strips_array, trailing_windows)
from ballplate.pipeline.rerun_frames import RerunFrameSink, metrics_text
from ballplate.pipeline.rerun_rig import rig_lines

COLORS = {"ball": (255, 140, 0), "ref": (60, 200, 90), "plate": (150, 160, 175),
          "base": (90, 90, 100), "leg": (70, 130, 220), "crank": (220, 80, 60)}


def _circle(radius: float, n: int = 96) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, n)
    return np.stack([radius * np.cos(a), radius * np.sin(a)], -1)


class RerunLogger:
    """Logs a run's batches of frames to a Rerun recording stream as columns, one ``rr.send_columns`` an entity.

    :meth:`start` logs the static geometry and the series' styles once,
    :meth:`send_batch` a batch ``(table, camera)`` of a :class:`RerunFrameSink`,
    :meth:`finish` the run's metrics. ``after_entity`` is called after each
    entity's columns (the in-process sink's pacing, :meth:`BatchSender.pause`).
    The same logger runs in this process (:class:`RerunSink`) or in a writer
    process of its own (:mod:`ballplate.pipeline.rerun_writer`).
    """

    def __init__(self, rig: RigConfig, rr, recording=None, trail: int = 240,
                 after_entity: Callable[[], None] | None = None):
        self.rr = rr
        self.rec = recording
        self.rig = rig
        self.kin = Kinematics(rig)
        self.trail_len = trail
        self._after_entity = after_entity
        self._trail_tail = np.zeros((0, 2))  # the last trail_len - 1 ball positions already sent, mm
        self._impacts_before = 0.0  # impacts counted by the batches already sent
        self.guess = (rig.geometry.home_height, 0.0, 0.0)
        self._fk = FastKinematics(self.kin)  # warm-started: 6-7 us a pose, not Newton on finite differences' 500
        self._guess_at: tuple | None = None  # the last solved pose's motor angles and inverse Jacobian
        self._base_mm = self.kin.base_joints * 1000.0
        self._rim = np.column_stack([_circle(rig.geometry.plate_radius), np.zeros(96)])  # plate frame, m

    def _send_entity(self, entity: str, frames, times, columns) -> None:
        """One entity's columns, then room for the loop if its frame is due."""
        send(self.rr, self.rec, entity, frames, times, columns)
        if self._after_entity is not None:
            self._after_entity()

    def _log(self, path, item, static=False):
        self.rr.log(path, item, static=static, recording=self.rec)

    def start(self, meta: dict) -> None:
        rr, g = self.rr, self.rig.geometry
        r_mm = g.plate_radius_mm
        self._log("plate/outline", rr.LineStrips2D([_circle(r_mm)], colors=[COLORS["plate"]]), static=True)
        self._log("plate/axes", rr.Arrows2D(origins=[[0, 0], [0, 0]], vectors=[[60, 0], [0, 60]],
                                            colors=[(230, 60, 60), (60, 200, 60)], labels=["x (leg A)", "y"]),
                  static=True)
        # the rig is built Z-up (base frame); Rerun's 3D view would otherwise open it on its side
        self._log("rig", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        base = self._base_mm
        self._log("rig/base", rr.LineStrips3D([np.vstack([base, base[:1]])], colors=[COLORS["base"]],
                                              radii=[2.0]), static=True)
        self._log("rig/base/joints", rr.Points3D(base, radii=[5.0], colors=[COLORS["base"]],
                                                 labels=list(LEG_NAMES)), static=True)
        for name, color in (("ball", COLORS["ball"]), ("ref", COLORS["ref"])):
            for axis in ("x", "y"):
                self._log(f"series/{name}/{axis}", rr.SeriesLines(colors=[color], names=[f"{name} {axis} mm"]),
                          static=True)
        for axis in ("roll", "pitch"):
            self._log(f"series/tilt/{axis}", rr.SeriesLines(names=[f"{axis} deg"]), static=True)
        self._log("series/heave/height", rr.SeriesLines(names=["plate height mm"]), static=True)
        self._log("series/height/ball", rr.SeriesLines(colors=[COLORS["ball"]], names=["ball above the plate mm"]),
                  static=True)
        self._log("series/height/estimate", rr.SeriesLines(colors=[(255, 255, 255)], names=["estimate mm"]),
                  static=True)
        self._log("series/height/impact", rr.SeriesPoints(colors=[(255, 60, 60)], names=["impact"],
                                                          markers=["diamond"], marker_sizes=[5.0]), static=True)
        for axis, color in (("x", (230, 90, 60)), ("y", (60, 160, 230)), ("distance", (240, 240, 240))):
            self._log(f"series/error/{axis}", rr.SeriesLines(colors=[color], names=[f"error {axis} mm"]),
                      static=True)
        self._log("series/error/unseen", rr.SeriesPoints(colors=[(255, 60, 60)], names=["frame without the ball"],
                                                         markers=["cross"], marker_sizes=[4.0]), static=True)
        if meta:
            text = "\n".join(f"- **{k}**: {v}" for k, v in meta.items() if not isinstance(v, dict))
            self._log("run/info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    def _poses(self, T: FrameTable, angles: np.ndarray) -> np.ndarray:
        """Every frame's pose: the simulator's truth, else forward kinematics of the steps (warm-started)."""
        poses = np.column_stack([T["height"], T["pose_roll"], T["pose_pitch"]])
        for k in np.flatnonzero(np.isnan(poses[:, 0])):
            target = tuple(float(a) for a in angles[k])
            guess_angles, guess_inv = self._guess_at or (None, None)
            try:
                self.guess, inv = self._fk.forward(target, self.guess, guess_angles, guess_inv)
                self._guess_at = (target, inv)
            except Exception:
                self.guess = (float(T["heave"][k]), float(T["roll"][k]), float(T["pitch"][k]))
                self._guess_at = None
            poses[k] = self.guess
        return poses

    def send_batch(self, batch) -> None:
        """A batch's frames as columns, one call an entity; its camera images."""
        table, camera = batch
        if table is not None:
            self._send_plate(table)
            self._send_series(table)
            self._send_rig(table)
        self._send_camera(camera)

    def _send_plate(self, T: FrameTable) -> None:
        rr, rec = self.rr, self.rec
        frames, times = T["frame"], T["t"]
        ball = T.xy("bx", "by") * 1000.0
        self._send_entity("plate/ball", frames, times,
             points_columns(rr, ball, self.rig.ball.diameter_mm / 2, COLORS["ball"]))
        self._send_entity("plate/estimate", frames, times,
             points_columns(rr, T.xy("est_x", "est_y") * 1000.0, 3.0, (255, 255, 255)))
        seen = T["measured"] != 0
        if seen.any():
            self._send_entity("plate/measured", frames[seen], times[seen],
                 points_columns(rr, T.xy("x_meas", "y_meas")[seen] * 1000.0, 2.0, (255, 60, 200)))
        self._send_entity("plate/setpoint", frames, times,
             points_columns(rr, T.xy("ref_x", "ref_y") * 1000.0, 6.0, COLORS["ref"]))
        flat, offsets, self._trail_tail = trailing_windows(self._trail_tail, ball, self.trail_len)
        n = len(T)
        self._send_entity("plate/trail", frames, times, rr.LineStrips2D.columns(
            strips=strips_array(rr, flat, offsets), colors=same_colour(COLORS["ball"], n),
            radii=np.full(n, 0.8, np.float32)))

    def _send_series(self, T: FrameTable) -> None:
        rr, rec = self.rr, self.rec
        frames, times = T["frame"], T["t"]

        def series(name, values, where=None):
            if where is None:
                self._send_entity(f"series/{name}", frames, times, rr.Scalars.columns(scalars=values))
            elif where.any():
                self._send_entity(f"series/{name}", frames[where], times[where],
                     rr.Scalars.columns(scalars=np.asarray(values)[where]))

        bx, by, rx, ry = T["bx"], T["by"], T["ref_x"], T["ref_y"]
        for name, val in (("ball/x", bx), ("ball/y", by), ("ref/x", rx), ("ref/y", ry)):
            series(name, val * 1000.0)
        ex, ey = (bx - rx) * 1000.0, (by - ry) * 1000.0
        series("error/x", ex)
        series("error/y", ey)
        dist = np.array([math.hypot(x, y) for x, y in zip(ex.tolist(), ey.tolist())])
        series("error/distance", dist)
        series("error/unseen", dist, where=T["measured"] == 0)  # a dropped view: marked on the error plot
        series("tilt/roll", np.array([math.degrees(v) for v in T["roll"].tolist()]))
        series("tilt/pitch", np.array([math.degrees(v) for v in T["pitch"].tolist()]))
        series("heave/height", T["heave"] * 1000.0)
        series("height/ball", T["bz"] * 1000.0)
        series("height/estimate", T["est_z"] * 1000.0)
        landed = np.diff(np.concatenate([[self._impacts_before], T["impacts"]])) > 0
        self._impacts_before = float(T["impacts"][-1])
        series("height/impact", T["bz"] * 1000.0, where=landed)  # marked on the height plot
        for name in LEG_NAMES:
            series(f"steps/{name}", T[f"steps_{name}"])

    def _send_camera(self, rows: list) -> None:
        rr, rec = self.rr, self.rec
        for f, t, image, _ in rows:
            rr.set_time("frame", sequence=f, recording=rec)
            rr.set_time("time", duration=t, recording=rec)
            self._log("camera/image", rr.Image(image, color_model="BGR"))
        seen = [(f, t, p) for f, t, _, p in rows if p is not None]
        lost = [(f, t) for f, t, _, p in rows if p is None]
        if seen:
            self._send_entity("camera/ball", [r[0] for r in seen], [r[1] for r in seen],
                 points_columns(rr, np.array([r[2] for r in seen], float), 3.0, COLORS["ball"]))
        if lost:
            self._send_entity("camera/ball", [r[0] for r in lost], [r[1] for r in lost],
                 rr.Clear.columns(is_recursive=[False] * len(lost)))

    def _send_rig(self, T: FrameTable) -> None:
        rr, rec, n = self.rr, self.rec, len(T)
        frames, times = T["frame"], T["t"]
        angles = self.kin.steps_to_angles(np.column_stack([T[f"steps_{name}"] for name in LEG_NAMES]))
        lines = rig_lines(self.kin, self._base_mm, self._rim, self._poses(T, angles), angles,
                          T.xy("bx", "by"), self.rig.ball.radius, T["bz"])
        self._send_entity("rig/plate", frames, times, rr.LineStrips3D.columns(
            strips=equal_strips(rr, lines.plate), colors=same_colour(COLORS["plate"], n),
            radii=np.full(n, 1.5, np.float32)))
        base = np.broadcast_to(self._base_mm, lines.tips.shape)
        cranks = np.stack([base, lines.tips], axis=2).reshape(3 * n, 2, 3)  # frame-major, three legs a frame
        rods = np.stack([lines.tips, lines.joints], axis=2).reshape(3 * n, 2, 3)
        for entity, strips, color, radius in (("rig/cranks", cranks, COLORS["crank"], 3.0),
                                              ("rig/rods", rods, COLORS["leg"], 2.0)):
            self._send_entity(entity, frames, times, per_row(
                rr.LineStrips3D.columns(strips=equal_strips(rr, strips)),
                rr.LineStrips3D.columns(colors=same_colour(color, n), radii=np.full(n, radius, np.float32)), 3, n))
        r = self.rig.ball.diameter_mm / 2
        self._send_entity("rig/ball", frames, times, rr.Ellipsoids3D.columns(
            centers=lines.ball, half_sizes=np.full((n, 3), r), colors=same_colour(COLORS["ball"], n),
            fill_mode=[rr.components.FillMode.Solid] * n))

    def finish(self, metrics: str) -> None:
        """The run's metrics (:func:`metrics_text`), logged once at the end."""
        self._log("run/metrics", self.rr.TextDocument(metrics, media_type=self.rr.MediaType.MARKDOWN), static=True)


class RerunSink(RerunFrameSink):
    """Logs every frame of a run to a Rerun recording stream in this process, sent as columns twice a second.

    The frames go as batches (:class:`RerunFrameSink`) to the sink's own sender
    thread, which logs them with a :class:`RerunLogger`: the recording holds every
    frame's values while the SDK is called twice a second (``flush_s``: each send
    has a fixed cost in the SDK) instead of 21 times a frame. The sender sends an
    entity at a time within ``pace_s`` of the loop's last frame
    (:meth:`BatchSender.pause`), so its work falls between the loop's frames.
    ``--save`` writes its file from a process of its own instead
    (:class:`ballplate.pipeline.rerun_file_sink.RerunFileSink`).
    """

    def __init__(self, rig: RigConfig, recording=None, trail: int = 240, flush_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic, queue_batches: int = 8, pace_s: float | None = 0.004):
        import rerun as rr

        super().__init__(rig, flush_s=flush_s, clock=clock, queue_batches=queue_batches, pace_s=pace_s)
        self.logger = RerunLogger(rig, rr, recording, trail=trail, after_entity=self.sender.pause)

    def start(self, meta: dict) -> None:
        self.logger.start(meta)

    def _send_batch(self, batch) -> None:
        """On the sender thread: the batch logged."""
        self.logger.send_batch(batch)

    def end(self, result: RunResult) -> None:
        """Send the rest, count what was dropped, log the metrics."""
        self._send_rest(result)
        self.logger.finish(metrics_text(result))

    def abort(self) -> None:
        self.sender.close()


def balance_blueprint():
    """The default layout: plate from above, the 3D rig, and the time series."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="plate", name="plate (mm, from above)"),
                rrb.Spatial3DView(origin="rig", name="platform"),
                rrb.Spatial2DView(origin="camera", name="camera (when the loop runs on frames)"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="series/ball", name="ball (mm)"),
                rrb.TimeSeriesView(origin="series/ref", name="reference (mm)"),
                rrb.TimeSeriesView(origin="series/error", name="error: ball - reference (mm; x = no ball seen)"),
                rrb.TimeSeriesView(origin="series/tilt", name="tilt (deg)"),
                rrb.TimeSeriesView(origin="series/heave", name="plate height (mm)"),
                rrb.TimeSeriesView(origin="series/height", name="ball above the plate (mm; diamonds: impacts)"),
                rrb.TimeSeriesView(origin="series/steps", name="step targets"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )
