"""``track --out FILE.csv``: the per-frame table, complete or absent.

Columns ``frame,t_s,detected,u_px,v_px,x_mm,y_mm``, ``z_mm`` (the ball centre's
height above the plate, from a height stage) when asked for, and ``rejected``: why the
health stage that ``balance`` runs refused the located pixel. A pixel outside the frame
(``outside_frame``, a Pixy2 block beyond its 316x208 px) is impossible: no detection, and
its row leaves the pixel columns empty; a ball mapped beyond the plate's margin
(``off_plate``) is seen but not measured (its mm columns are empty). The table goes to a
temporary file beside the target and is renamed into place when the run ends
(also after Ctrl-C, which ends a live run on purpose); a run that never started
leaves nothing.
"""

from __future__ import annotations

import csv
import math

from ballplate.core.files import atomic_file
from ballplate.core.types import Observation
from ballplate.pipeline.records import FrameRecord, RunResult, StopReason
from ballplate.pipeline.sinks import Sink

CSV_COLUMNS = ["frame", "t_s", "detected", "u_px", "v_px", "x_mm", "y_mm"]


def _csv_number(v: float | None, digits: int) -> str:
    return "" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


class CsvSink(Sink):
    """Writes one CSV row per frame."""

    def __init__(self, path: str, height: bool = False):
        self.path = path
        self.height = height
        self._ctx = atomic_file(path, "w", newline="")
        self.fh = self._ctx.__enter__()
        self.writer = csv.writer(self.fh)
        self.writer.writerow(CSV_COLUMNS + (["z_mm"] if height else []) + ["rejected"])

    def frame(self, rec: FrameRecord, obs: Observation) -> None:
        scale = 1000.0 if rec.measured else math.nan
        impossible = rec.rejected == "outside_frame"
        pixel = (math.nan, math.nan) if impossible else (rec.u, rec.v)
        row = [rec.frame, f"{rec.t:.6f}", int(rec.seen and not impossible), _csv_number(pixel[0], 3), _csv_number(pixel[1], 3),
               _csv_number(rec.x_meas * scale, 3), _csv_number(rec.y_meas * scale, 3)]
        if self.height:
            row.append(_csv_number(obs.z_mm, 3) if not impossible else "")
        row.append(rec.rejected or "")
        self.writer.writerow(row)

    def end(self, result: RunResult) -> None:
        if result.stop.reason is StopReason.ERROR:  # a run that failed leaves no table
            self.abort()
            return
        self._ctx.__exit__(None, None, None)

    def abort(self) -> None:
        err = RuntimeError("aborted")
        try:
            self._ctx.__exit__(RuntimeError, err, None)
        except RuntimeError:
            pass
