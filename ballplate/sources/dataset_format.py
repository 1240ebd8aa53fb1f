"""Datasets: a recorded run on disk, written crash-safe and read back as observations.

Format ``ballplate-dataset`` version 1 (documented in docs/vision.md and
datasets/FORMAT.md)::

    DIR/meta.json      metadata: format, version, source, fps, resolution, rig and
                       calibration in force, synthetic or real, notes. Written at
                       open (complete=false) and rewritten at close (complete=true,
                       frame count), each time via a temp file and a rename.
    DIR/frames.jsonl   one JSON object per frame, append-only: frame, t_s,
                       detected, u_px, v_px, blocks, truth, image, and any extra
                       columns the caller adds (commanded tilt, step targets, ...).
    DIR/frames/        optional images, NNNNNN.png or .jpg, named by frame index.

Crash safety: rows are flushed to the OS at least once per second (by the
writer and by a timer while it is idle), images are renamed into place before
their row is written, and the reader drops a final partial line. A run killed
at any moment therefore keeps everything up to its last second and stays
readable. Video files are not written: a killed video writer leaves a file
without its index, which is exactly what this format avoids.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from ballplate.core.errors import DatasetError
from ballplate.core.files import jsonable, write_bytes_atomic, write_json_atomic
from ballplate.core.types import Block, Observation, TiltCommand
from ballplate.sources.images import read_image

FORMAT = "ballplate-dataset"
FORMAT_VERSION = 1
META = "meta.json"
ROWS = "frames.jsonl"
FRAMES_DIR = "frames"
RESERVED = {"frame", "t_s", "detected", "u_px", "v_px", "blocks", "truth", "image", "received_t_s"}


def _clean_float(x: float | None) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


class DatasetWriter:
    """Append observations to a dataset directory; use as a context manager.

    ``meta`` is stored as given (plus format fields); put ``source``, ``fps``,
    ``width_px``, ``height_px``, ``synthetic``, ``rig`` and ``calibration`` in
    it. ``save_frames`` = "png" or "jpg" also stores each observation's image.
    """

    def __init__(self, path: str | Path, meta: dict, save_frames: str | None = None,
                 jpeg_quality: int = 92, flush_interval_s: float = 1.0, overwrite: bool = False):
        self.path = Path(path)
        if save_frames not in (None, "png", "jpg"):
            raise DatasetError(f"save_frames: expected 'png', 'jpg' or None, got {save_frames!r}")
        if self.path.exists() and not self.path.is_dir():
            raise DatasetError(f"{self.path}: exists and is not a directory")
        if self.path.is_dir() and any(self.path.iterdir()) and not overwrite:
            raise DatasetError(f"{self.path}: directory not empty; choose a new dataset directory")
        created = not self.path.exists()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            if overwrite:
                for name in (ROWS, META):
                    if (self.path / name).exists():
                        (self.path / name).unlink()
            if save_frames:
                (self.path / FRAMES_DIR).mkdir(exist_ok=True)
        except OSError as exc:
            raise DatasetError(f"{self.path}: cannot create: {exc.strerror}") from None
        self.save_frames = save_frames
        self.jpeg_quality = int(jpeg_quality)
        self.frames = 0
        self.meta = {"format": FORMAT, "format_version": FORMAT_VERSION,
                     "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                     **meta, "frames_dir": FRAMES_DIR if save_frames else None,
                     "complete": False}
        try:
            json.dumps(self.meta, default=jsonable, allow_nan=False)  # strict: no NaN in a dataset
            write_json_atomic(self.path / META, self.meta)
        except (TypeError, ValueError) as exc:
            if created:
                import shutil

                shutil.rmtree(self.path, ignore_errors=True)
            raise DatasetError(f"meta: {exc}") from None
        self._fh = open(self.path / ROWS, "a", encoding="utf-8", buffering=1 << 16)
        self._lock = threading.Lock()
        self._dirty = False
        self._last_flush = time.monotonic()
        self._interval = float(flush_interval_s)
        self._closed = False
        self._stop = threading.Event()
        self._timer = threading.Thread(target=self._flush_loop, name="dataset-flush", daemon=True)
        self._timer.start()

    # ------------------------------------------------------------ flushing
    def _flush_loop(self) -> None:
        while not self._stop.wait(self._interval / 2):
            with self._lock:
                if self._dirty and not self._closed:
                    self._flush_locked()

    def _flush_locked(self) -> None:
        self._fh.flush()
        self._dirty = False
        self._last_flush = time.monotonic()

    # ------------------------------------------------------------- writing
    def _save_image(self, index: int, frame: np.ndarray) -> str:
        import cv2

        name = f"{index:06d}.{self.save_frames}"
        params = [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality] if self.save_frames == "jpg" else []
        ok, buf = cv2.imencode("." + self.save_frames, frame, params)
        if not ok:
            raise DatasetError(f"frame {index}: cannot encode the image")
        write_bytes_atomic(self.path / FRAMES_DIR / name, buf.tobytes(), sync=False)
        return f"{FRAMES_DIR}/{name}"

    def write_frame(self, obs: Observation, **extra_columns: Any) -> None:
        """Append one row (and its image when frames are saved)."""
        if self._closed:
            raise DatasetError(f"{self.path}: writer is closed")
        clash = RESERVED & set(extra_columns)
        if clash:
            raise DatasetError(f"extra column(s) {', '.join(sorted(clash))} are reserved names")
        pixel = obs.pixel
        row: dict[str, Any] = {
            "frame": int(obs.frame_index), "t_s": float(obs.t), "detected": int(pixel is not None),
            "u_px": _clean_float(pixel[0]) if pixel else None,
            "v_px": _clean_float(pixel[1]) if pixel else None,
            "blocks": [b.to_dict() for b in obs.blocks],
        }
        if obs.received_t is not None:
            row["received_t_s"] = float(obs.received_t)
        if obs.truth is not None:
            row["truth"] = obs.truth
        if self.save_frames and obs.frame is not None:
            row["image"] = self._save_image(int(obs.frame_index), obs.frame)
        row.update(extra_columns)
        try:
            line = json.dumps(row, default=jsonable, allow_nan=False, separators=(",", ":"))
        except (TypeError, ValueError) as exc:
            raise DatasetError(f"frame {obs.frame_index}: cannot store row: {exc}") from None
        with self._lock:
            self._fh.write(line + "\n")
            self._dirty = True
            self.frames += 1
            if time.monotonic() - self._last_flush >= self._interval:
                self._flush_locked()

    def close(self, **final_meta: Any) -> None:
        """Flush, sync and mark the dataset complete (idempotent)."""
        if self._closed:
            return
        self._stop.set()
        self._timer.join()
        with self._lock:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._closed = True
        self.meta.update(final_meta, frames=self.frames, complete=True)
        write_json_atomic(self.path / META, self.meta)

    def __enter__(self) -> "DatasetWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DatasetReader:
    """Read a dataset directory: ``meta``, iterate rows (dicts) or ``observations()``."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise DatasetError(f"{self.path}: no such dataset")
        meta_path = self.path / META
        if not meta_path.is_file():
            raise DatasetError(f"{self.path}: not a dataset (no {META})")
        try:
            self.meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{meta_path}: unreadable metadata: {exc}") from None
        if not isinstance(self.meta, dict) or self.meta.get("format") != FORMAT:
            raise DatasetError(f"{meta_path}: not a {FORMAT} metadata file")
        version = self.meta.get("format_version")
        if version != FORMAT_VERSION:
            raise DatasetError(f"{meta_path}: format version {version!r} not supported "
                               f"(this build reads version {FORMAT_VERSION})")
        if not (self.path / ROWS).is_file():
            raise DatasetError(f"{self.path}: no {ROWS}")
        self.bad_lines = 0  # partial or corrupt lines skipped on the last pass

    @property
    def complete(self) -> bool:
        return bool(self.meta.get("complete"))

    @property
    def fps(self) -> float | None:
        fps = self.meta.get("fps")
        return float(fps) if isinstance(fps, (int, float)) and fps > 0 else None

    def rows(self) -> Iterator[dict]:
        """Rows in order; a partial last line (killed writer) or a corrupt line is skipped and counted."""
        self.bad_lines = 0
        with open(self.path / ROWS, "rb") as fh:
            for raw in fh:
                if not raw.endswith(b"\n"):
                    self.bad_lines += 1  # the writer died mid-line
                    break
                try:
                    row = json.loads(raw)
                    if not isinstance(row, dict) or "frame" not in row or "t_s" not in row:
                        raise ValueError("not a frame row")
                except (ValueError, UnicodeDecodeError):
                    self.bad_lines += 1
                    continue
                yield row

    __iter__ = rows

    def __len__(self) -> int:
        return sum(1 for _ in self.rows())

    def line_count(self) -> int:
        """Complete lines in the row file, without parsing them (for progress bars)."""
        with open(self.path / ROWS, "rb") as fh:
            return sum(chunk.count(b"\n") for chunk in iter(lambda: fh.read(1 << 20), b""))

    def image_path(self, row: dict) -> Path | None:
        image = row.get("image")
        return self.path / image if image else None

    def observations(self, load_frames: bool = True) -> Iterator[Observation]:
        """Rows as observations; ``frame`` is loaded (or None if missing and counted by the caller)."""
        for row in self.rows():
            yield self.row_to_observation(row, load_frames)

    def row_to_observation(self, row: dict, load_frames: bool = True) -> Observation:
        frame = None
        if load_frames and row.get("image"):
            frame = read_image(self.path / row["image"])
        pixel = None
        if row.get("detected") and row.get("u_px") is not None and row.get("v_px") is not None:
            pixel = (float(row["u_px"]), float(row["v_px"]))
        blocks = [Block.from_dict(b) for b in row.get("blocks") or []]
        roll, pitch = row.get("roll_deg"), row.get("pitch_deg")
        commanded = None
        if isinstance(roll, (int, float)) and isinstance(pitch, (int, float)):
            commanded = TiltCommand(math.radians(roll), math.radians(pitch))
        return Observation(t=float(row["t_s"]), frame_index=int(row["frame"]), pixel=pixel,
                           blocks=blocks, frame=frame, truth=row.get("truth"),
                           received_t=row.get("received_t_s"), commanded=commanded)
