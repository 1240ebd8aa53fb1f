"""What ``ballplate track`` does once its flags are parsed: source -> tracker -> mapping -> outputs.

Frames go through the OpenCV tracker; a source that delivers blocks (a Pixy2, a
dataset recorded without images) has its ball chosen by
:func:`~ballplate.observation.select_ball`. Each frame then goes to the CSV,
the Rerun log and the dataset recorder, and the rows feed the summary. The CSV
is written to a temporary file and renamed at the end (also after Ctrl-C, which
ends a live run on purpose; any error removes it).
"""

from __future__ import annotations

import csv
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..observation import Observation, locate_ball
from .track_stats import TrackRow, TrackSummary, summarize

CSV_COLUMNS = ["frame", "t_s", "detected", "u_px", "v_px", "x_mm", "y_mm"]


def _fmt(v: float | None, digits: int) -> str:
    return "" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


class CsvOut:
    """The ``--out FILE.csv`` table, complete or absent (temp file, then rename)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        fd, self.tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".partial",
                                        dir=self.path.parent if str(self.path.parent) else ".")
        self.fh = os.fdopen(fd, "w", newline="", encoding="utf-8")
        self.writer = csv.writer(self.fh)
        self.writer.writerow(CSV_COLUMNS)

    def row(self, obs: Observation, xy_mm) -> None:
        u, v = obs.pixel if obs.pixel is not None else (None, None)
        x, y = xy_mm if xy_mm is not None else (None, None)
        self.writer.writerow([obs.frame_index, f"{obs.t:.6f}", int(obs.pixel is not None),
                              _fmt(u, 3), _fmt(v, 3), _fmt(x, 3), _fmt(y, 3)])

    def close(self) -> None:
        self.fh.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self.fh.close()
        if os.path.exists(self.tmp):
            os.unlink(self.tmp)


def pose_of(row: dict | None, home_height: float) -> tuple[float, float, float]:
    """The commanded plate pose recorded with a frame (``roll_deg``/``pitch_deg``), else home."""
    if row:
        roll, pitch = row.get("roll_deg"), row.get("pitch_deg")
        if isinstance(roll, (int, float)) and isinstance(pitch, (int, float)):
            return home_height, math.radians(roll), math.radians(pitch)
    return home_height, 0.0, 0.0


@dataclass
class TrackRun:
    """One pass of a source through the tracker and its outputs."""

    source: Any
    tracker: Any = None
    mapper: Any = None
    home_height: float = 0.0
    csv: CsvOut | None = None
    rerun: Any = None  # TrackRerunLog
    writer: Any = None  # DatasetWriter
    realtime: bool = False
    progress: bool = False
    expect_size: tuple[int, int] | None = None  # the frame size the mapping is for
    warn: Any = None
    rows: list[TrackRow] = field(default_factory=list)
    interrupted: bool = False
    decode_s: float = 0.0
    track_s: float = 0.0
    estimator: Any = None  # a KalmanEstimator: filtered positions for offline tuning

    def _ball(self, obs: Observation) -> Observation:
        t0 = time.perf_counter()
        locate_ball(obs, self.tracker)
        self.track_s += time.perf_counter() - t0
        return obs

    def _map(self, obs: Observation, pose):
        if self.mapper is None:
            return None
        if self.expect_size is not None and obs.frame is not None:
            h, w = obs.frame.shape[:2]
            if (w, h) != tuple(self.expect_size):
                self.warn(f"frames are {w}x{h} but the mapping is for {self.expect_size[0]}x"
                          f"{self.expect_size[1]}: x_mm, y_mm left empty (give --rig with this camera "
                          "size, or --calibration)")
                self.mapper = None
                return None
            self.expect_size = None  # checked once
        if obs.pixel is None:
            return None
        x, y = self.mapper.to_plate(obs.pixel[0], obs.pixel[1], pose)
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        return x * 1000.0, y * 1000.0

    def _estimate(self, obs: Observation, xy_mm, pose):
        """The estimator's position (mm) at this frame, driven by the recorded commanded tilt."""
        if self.estimator is None:
            return None
        from ..control.base import TiltCommand

        _, roll, pitch = pose
        meas = (xy_mm[0] / 1000.0, xy_mm[1] / 1000.0) if xy_mm is not None else None
        state = self.estimator.update(obs.t, meas, TiltCommand(roll, pitch))
        return (state.x * 1000.0, state.y * 1000.0) if state.valid else None

    def run(self) -> TrackSummary:
        from tqdm import tqdm

        total = getattr(self.source, "expected_frames", lambda: None)()
        bar = tqdm(total=total, unit="frame", desc="track", file=sys.stderr,
                   disable=not (self.progress and sys.stderr.isatty()))
        wall0 = t0 = None
        ok = False
        try:
            while True:
                d0 = time.perf_counter()
                obs = self.source.read()
                self.decode_s += time.perf_counter() - d0
                if obs is None:
                    break
                if self.realtime:
                    if wall0 is None:
                        wall0, t0 = time.monotonic(), obs.t
                    delay = (obs.t - t0) - (time.monotonic() - wall0)
                    if delay > 0:
                        time.sleep(delay)
                self._ball(obs)
                pose = pose_of(getattr(self.source, "last_row", None), self.home_height)
                xy = self._map(obs, pose)
                est = self._estimate(obs, xy, pose)
                self.rows.append(TrackRow(obs.frame_index, obs.t, obs.pixel, xy, obs.truth, est))
                if self.csv is not None:
                    self.csv.row(obs, xy)
                if self.rerun is not None:
                    mask = None
                    if self.rerun.log_masks and obs.frame is not None and self.tracker is not None:
                        mask = self.tracker.mask(obs.frame)
                    self.rerun.frame(obs, xy, mask, getattr(self.source, "last_encoded", None))
                if self.writer is not None:
                    extra = {"x_mm": xy[0], "y_mm": xy[1]} if xy is not None else {}
                    self.writer.write_frame(obs, **extra)
                obs.frame = None  # rows keep no images
                bar.update(1)
            ok = True
        except KeyboardInterrupt:
            self.interrupted = True  # a deliberate stop: keep what was tracked
            ok = True
        finally:
            bar.close()
            self._finish(ok)
        fps = getattr(self.source, "fps", None)
        summary = summarize(self.rows, fps, skipped=getattr(self.source, "skipped", 0))
        if self.tracker is not None:
            st = self.tracker.stats
            summary.extra.update(window_searches=st.window_searches, wide_searches=st.wide_searches,
                                 full_searches=st.full_searches)
        return summary

    def _finish(self, ok: bool) -> None:
        for out in (self.csv, self.rerun):
            if out is None:
                continue
            if ok:
                out.close()
            else:
                out.abort()
        if self.writer is not None:
            self.writer.close()
        self.source.close()
