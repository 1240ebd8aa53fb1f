"""``track --save FILE.rrd``: frames, masks, blocks, the ball and its trajectory in Rerun.

Images (and masks) are logged as they come, JPEG/PNG-encoded so the file stays
small; everything per-frame that is small (blocks, ball, truth, plate position)
is buffered and sent at the end as columns in one call each, which is what lets
a block dataset replay hundreds of times faster than real time. Two timelines:
``frame`` (sequence) and ``time`` (the source's capture time). The file is
written to a temporary name and renamed into place when complete.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ballplate.core.files import atomic_path
from ballplate.core.types import Observation
from ballplate.pipeline.records import FrameRecord, RunResult, StopReason
from ballplate.pipeline.sinks import Sink

BALL = (255, 140, 20)
TRUTH = (60, 220, 90)
BLOCK = (80, 160, 255)
MEDIA = {".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".png": "image/png"}


class TrackRerunSink(Sink):
    """A tracking run in Rerun: ``tracker`` (optional) draws the masks."""

    def __init__(self, path: str | Path, log_images: bool = True, log_masks: bool = True,
                 jpeg_quality: int = 80, meta: dict | None = None, tracker=None):
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.tracker = tracker
        self._ctx = atomic_path(self.path, suffix=".rrd")
        self.tmp = Path(self._ctx.__enter__())
        self.rec = rr.RecordingStream("ballplate-track")
        self.rec.save(str(self.tmp))
        self.log_images = log_images
        self.log_masks = log_masks
        self.jpeg_quality = int(jpeg_quality)
        self.frames: list[int] = []
        self.times: list[float] = []
        self.ball: list[tuple[float, float] | None] = []
        self.truth: list[tuple[float, float] | None] = []
        self.plate: list[tuple[float, float] | None] = []
        self.blocks: list[list] = []
        if meta:
            text = "\n".join(f"- **{k}**: {v}" for k, v in meta.items() if not isinstance(v, (dict, list)))
            rr.log("track/info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True,
                   recording=self.rec)

    def frame(self, rec: FrameRecord, obs: Observation) -> None:
        """Buffer one frame; log its image now (a replay's file bytes as they are, not re-encoded)."""
        xy_mm = (rec.x_meas * 1000.0, rec.y_meas * 1000.0) if rec.measured else None
        mask = None
        if self.log_masks and obs.frame is not None and self.tracker is not None:
            mask = self.tracker.mask(obs.frame)
        encoded = obs.encoded
        self.frames.append(int(obs.frame_index))
        self.times.append(float(obs.t))
        self.ball.append(obs.pixel)
        t = obs.truth or {}
        self.truth.append((t["u_px"], t["v_px"]) if t.get("u_px") is not None else None)
        self.plate.append(xy_mm)
        self.blocks.append([(b.x, b.y, b.width, b.height) for b in obs.blocks])
        if obs.frame is not None and (self.log_images or (self.log_masks and mask is not None)):
            self._images(obs, mask, encoded)

    def _images(self, obs: Observation, mask, encoded) -> None:
        import cv2

        rr = self.rr
        self.rec.set_time("frame", sequence=int(obs.frame_index))
        self.rec.set_time("time", duration=float(obs.t))
        if self.log_images:
            if encoded is not None and encoded[1] in MEDIA:
                self.rec.log("camera/image", rr.EncodedImage(contents=encoded[0], media_type=MEDIA[encoded[1]]))
            else:
                ok, jpg = cv2.imencode(".jpg", obs.frame, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
                if ok:
                    self.rec.log("camera/image", rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"))
        if self.log_masks and mask is not None:
            ok, png = cv2.imencode(".png", mask, [cv2.IMWRITE_PNG_BILEVEL, 1])
            if ok:
                self.rec.log("mask/image", rr.EncodedImage(contents=png.tobytes(), media_type="image/png"))

    def _points(self, entity: str, pts: list, color, radius: float, index) -> None:
        rr = self.rr
        lengths = np.array([0 if p is None else 1 for p in pts], int)
        flat = np.array([p for p in pts if p is not None], float).reshape(-1, 2)
        rr.send_columns(entity, indexes=index,
                        columns=rr.Points2D.columns(positions=flat, colors=[color] * len(flat),
                                                    radii=[radius] * len(flat)).partition(lengths),
                        recording=self.rec)

    def end(self, result: RunResult) -> None:
        """Send the buffered columns, finish the file and move it into place (a failed run: remove it)."""
        if result.stop.reason is StopReason.ERROR:
            self.abort()
            return
        rr = self.rr
        if self.frames:
            frames = np.array(self.frames, np.int64)
            index = [rr.TimeColumn("frame", sequence=frames),
                     rr.TimeColumn("time", duration=np.array(self.times, float))]
            self._points("camera/ball", self.ball, BALL, 3.0, index)
            if any(p is not None for p in self.truth):
                self._points("camera/truth", self.truth, TRUTH, 1.5, index)
            lengths = np.array([len(b) for b in self.blocks], int)
            boxes = np.array([b for bl in self.blocks for b in bl], float).reshape(-1, 4)
            rr.send_columns("camera/blocks", indexes=index,
                            columns=rr.Boxes2D.columns(centers=boxes[:, :2], half_sizes=boxes[:, 2:] / 2,
                                                       colors=[BLOCK] * len(boxes)).partition(lengths),
                            recording=self.rec)
            seen = [p for p in self.ball if p is not None]
            if seen:
                rr.log("camera/trajectory", rr.LineStrips2D([np.array(seen)], colors=[BALL], radii=[0.5]),
                       static=True, recording=self.rec)
            if any(p is not None for p in self.plate):
                self._points("plate/ball", self.plate, BALL, 4.0, index)
                keep = np.array([p is not None for p in self.plate])
                xy = np.array([p for p in self.plate if p is not None], float)
                sub = [rr.TimeColumn("frame", sequence=frames[keep]),
                       rr.TimeColumn("time", duration=np.array(self.times)[keep])]
                for axis, col in (("x_mm", 0), ("y_mm", 1)):
                    rr.send_columns(f"series/{axis}", indexes=sub, columns=rr.Scalars.columns(scalars=xy[:, col]),
                                    recording=self.rec)
                rr.log("plate/trajectory", rr.LineStrips2D([xy], colors=[BALL], radii=[0.8]), static=True,
                       recording=self.rec)
        self.rec.flush()
        self.rec.disconnect()
        self._ctx.__exit__(None, None, None)

    def abort(self) -> None:
        try:
            self.rec.disconnect()
        finally:
            err = RuntimeError("aborted")
            self._ctx.__exit__(RuntimeError, err, None)
