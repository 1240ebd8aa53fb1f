"""``--record DIR``: a loop sink that writes the run as a dataset (ballplate.record format).

Beyond what the source saw, each row carries what the loop did with it: the
ball estimate, the reference, the commanded tilt and the step targets, so a
recorded ``balance`` run can be replayed and compared offline.
"""

from __future__ import annotations

import math

from .config import RigConfig
from .loop import FrameRecord, RunResult, Sink
from .observation import Observation


def _mm(v: float) -> float | None:
    return round(v * 1000.0, 4) if math.isfinite(v) else None


class DatasetSink(Sink):
    def __init__(self, path: str, rig: RigConfig, source: str, extra_meta: dict | None = None,
                 save_frames: str | None = None):
        from .record import DatasetWriter

        cam = rig.camera
        meta = {"source": source, "fps": cam.fps, "width_px": cam.width_px, "height_px": cam.height_px,
                "synthetic": source == "sim", "rig": rig.to_dict(), "calibration": None,
                **(extra_meta or {})}
        self.writer = DatasetWriter(path, meta, save_frames=save_frames)

    def start(self, meta: dict) -> None:
        self.run_meta = meta

    def frame(self, rec: FrameRecord, obs: Observation) -> None:
        self.writer.write_frame(
            obs,
            est_x_mm=_mm(rec.est.x), est_y_mm=_mm(rec.est.y),
            est_vx_mm_s=_mm(rec.est.vx), est_vy_mm_s=_mm(rec.est.vy),
            ref_x_mm=_mm(rec.ref.x), ref_y_mm=_mm(rec.ref.y),
            x_mm=_mm(rec.x_meas), y_mm=_mm(rec.y_meas),
            roll_deg=round(math.degrees(rec.tilt.roll), 6), pitch_deg=round(math.degrees(rec.tilt.pitch), 6),
            steps=list(rec.steps), t_cmd_s=rec.t_cmd, controller_updated=rec.updated)

    def end(self, result: RunResult) -> None:
        self.writer.close(run=getattr(self, "run_meta", {}), metrics=result.metrics, ended=result.message)
