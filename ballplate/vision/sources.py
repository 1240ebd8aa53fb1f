"""Frame sources: one protocol over image folders, video files, datasets and cameras.

Every source is opened, read one :class:`~ballplate.observation.Observation` at
a time (``None`` at the end), closed, and works as a context manager. Frame
sources put the image in ``obs.frame`` and leave ``pixel`` empty for the
tracker; a dataset recorded without images replays its stored blocks. Any
source can be bounded by ``frames`` and ``duration`` (seconds of source time).

A frame that cannot be decoded (a corrupt or truncated file, a broken video
frame) is skipped, counted in ``skipped`` and reported once per frame through
``warn``; only a source that cannot be opened at all is an error.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable, Iterator, Protocol, runtime_checkable

import numpy as np

from ..errors import DatasetError, DeviceError
from ..observation import Observation, SourceBase

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg")


@runtime_checkable
class FrameSource(Protocol):
    def open(self) -> "FrameSource": ...

    def read(self) -> Observation | None: ...

    def close(self) -> None: ...


def stderr_warning(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def _complete(data: bytes, suffix: str) -> bool:
    """True unless the encoded image is visibly cut short (decoders often paper over that)."""
    if suffix == ".png":
        return data.startswith(b"\x89PNG\r\n\x1a\n") and b"IEND" in data[-16:]
    if suffix in (".jpg", ".jpeg"):
        return data.startswith(b"\xff\xd8") and b"\xff\xd9" in data[-16:]
    return True


def read_image(path: str | Path) -> np.ndarray | None:
    """A BGR image, or None when the file is missing, unreadable or truncated."""
    return read_image_and_bytes(path)[0]


def read_image_and_bytes(path: str | Path) -> tuple[np.ndarray | None, bytes | None]:
    """(BGR image, the file's bytes), or (None, None) when missing, unreadable or truncated."""
    import cv2

    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError:
        return None, None
    if not _complete(data, path.suffix.lower()):
        return None, None
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None or not img.size:
        return None, None
    return img, data


class BoundedSource(SourceBase):
    """Common machinery: open/close, the context manager, ``frames``/``duration`` bounds."""

    kind = "source"

    def __init__(self, frames: int | None = None, duration: float | None = None,
                 warn: Callable[[str], None] = stderr_warning):
        if frames is not None and frames < 0:
            raise DatasetError(f"--frames {frames}: must not be negative")
        if duration is not None and duration < 0:
            raise DatasetError(f"--duration {duration}: must not be negative")
        self.max_frames = frames
        self.duration = duration
        self.warn = warn
        self.skipped = 0
        self.delivered = 0
        self.fps: float | None = None
        self.width: int | None = None
        self.height: int | None = None
        self._t0: float | None = None
        self._opened = False

    def describe(self) -> dict:
        return {"kind": self.kind}

    def expected_frames(self) -> int | None:
        """How many frames a full read will give, if known (for progress bars)."""
        total = self._total()
        if total is None:
            return self.max_frames
        return total if self.max_frames is None else min(total, self.max_frames)

    def _total(self) -> int | None:
        return None

    def open(self):
        if not self._opened:
            self._open()
            self._opened = True
        return self

    def read(self) -> Observation | None:
        if not self._opened:
            self.open()
        if self.max_frames is not None and self.delivered >= self.max_frames:
            return None
        obs = self._next()
        if obs is None:
            return None
        if self._t0 is None:
            self._t0 = obs.t
        if self.duration is not None and obs.t - self._t0 >= self.duration:
            return None
        self.delivered += 1
        return obs

    def __iter__(self) -> Iterator[Observation]:
        while (obs := self.read()) is not None:
            yield obs

    def close(self) -> None:
        if self._opened:
            self._close()
            self._opened = False

    def _skip(self, what: str) -> None:
        self.skipped += 1
        self.warn(f"{what}: unreadable, skipped")

    # subclasses
    def _open(self) -> None: ...

    def _next(self) -> Observation | None: ...

    def _close(self) -> None: ...


class ImageFolderSource(BoundedSource):
    """PNG/JPEG files of a folder in name order; frame index = position, t = index / fps."""

    kind = "images"

    def __init__(self, path: str | Path, fps: float = 30.0, **bounds):
        super().__init__(**bounds)
        self.path = Path(path)
        if not self.path.is_dir():
            raise DatasetError(f"{self.path}: no such folder")
        self.files = sorted(p for p in self.path.iterdir()
                            if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not self.files:
            raise DatasetError(f"{self.path}: no PNG or JPEG images")
        if not fps > 0:
            raise DatasetError(f"--fps {fps}: must be positive")
        self.fps = float(fps)
        self._pos = 0

    def describe(self) -> dict:
        return {"kind": self.kind, "path": str(self.path), "images": len(self.files)}

    def _total(self) -> int | None:
        return len(self.files)

    def _next(self) -> Observation | None:
        while self._pos < len(self.files):
            index = self._pos
            self._pos += 1
            img = read_image(self.files[index])
            if img is None:
                self._skip(str(self.files[index]))
                continue
            self.height, self.width = img.shape[:2]
            return Observation(t=index / self.fps, frame_index=index, pixel=None, frame=img)
        return None


class _CaptureSource(BoundedSource):
    """A source behind a cv2.VideoCapture (a video file or a camera)."""

    _cap = None

    def _capture(self, target, error: Exception):
        """Open the capture, or raise ``error`` when it does not open."""
        import cv2

        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            cap.release()
            raise error
        self._cap = cap
        return cap

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class VideoSource(_CaptureSource):
    """A video file through cv2.VideoCapture; t = index / the container's fps."""

    kind = "video"
    MAX_CONSECUTIVE_FAILURES = 25

    def __init__(self, path: str | Path, fps: float | None = None, **bounds):
        super().__init__(**bounds)
        self.path = Path(path)
        if not self.path.is_file():
            raise DatasetError(f"{self.path}: no such video file")
        self._fps_override = fps
        self._index = 0
        self._count = 0

    def describe(self) -> dict:
        return {"kind": self.kind, "path": str(self.path), "fps": self.fps, "frames": self._count}

    def _total(self) -> int | None:
        return self._count or None

    def _open(self) -> None:
        import cv2

        cap = self._capture(str(self.path), DatasetError(f"{self.path}: not a readable video"))
        fps = self._fps_override or cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and fps > 0 else 30.0
        self._count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) or None
        self.height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) or None

    def _next(self) -> Observation | None:
        failures = 0
        while True:
            ok, frame = self._cap.read()
            index = self._index
            self._index += 1
            if ok and frame is not None and frame.size:
                return Observation(t=index / self.fps, frame_index=index, pixel=None, frame=frame)
            # a failed read before the declared end is a broken frame, not the end
            if index >= self._count - 1 or failures >= self.MAX_CONSECUTIVE_FAILURES:
                if index < self._count - 1:
                    self.skipped += self._count - 1 - index
                    self.warn(f"{self.path}: video ends at frame {index} of {self._count}")
                return None
            failures += 1
            self._skip(f"{self.path} frame {index}")


class CameraSource(_CaptureSource):
    """A live OpenCV camera (``--camera N``); t = seconds since it opened."""

    kind = "camera"
    MAX_CONSECUTIVE_FAILURES = 30

    def __init__(self, index: int, width: int | None = None, height: int | None = None,
                 fps: float | None = None, **bounds):
        super().__init__(**bounds)
        self.index = int(index)
        self._want = (width, height, fps)
        self._frame = 0
        self._start = 0.0

    def describe(self) -> dict:
        return {"kind": self.kind, "index": self.index, "fps": self.fps}

    def _open(self) -> None:
        import cv2

        cap = self._capture(self.index, DeviceError(
            f"--camera {self.index}: no camera with that index (or it is busy)"))
        width, height, fps = self._want
        if width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if fps:
            cap.set(cv2.CAP_PROP_FPS, fps)
        self.fps = float(cap.get(cv2.CAP_PROP_FPS) or 0) or None
        self._start = time.monotonic()

    def _next(self) -> Observation | None:
        for _ in range(self.MAX_CONSECUTIVE_FAILURES):
            ok, frame = self._cap.read()
            now = time.monotonic() - self._start
            if ok and frame is not None and frame.size:
                self.height, self.width = frame.shape[:2]
                obs = Observation(t=now, frame_index=self._frame, pixel=None, frame=frame, received_t=now)
                self._frame += 1
                return obs
            self._skip(f"camera {self.index} frame {self._frame}")
            self._frame += 1
        raise DeviceError(f"--camera {self.index}: stopped delivering frames")


class DatasetSource(BoundedSource):
    """Replay of a recorded dataset: its images for the tracker, or its stored blocks."""

    kind = "dataset"

    def __init__(self, path: str | Path, load_frames: bool = True, **bounds):
        super().__init__(**bounds)
        from ..record import DatasetReader

        self.reader = DatasetReader(path)
        self.path = Path(path)
        self.load_frames = load_frames
        self.fps = self.reader.fps
        self.width = self.reader.meta.get("width_px")
        self.height = self.reader.meta.get("height_px")
        self._rows = None
        self.last_row: dict | None = None  # the row behind the last observation (extra columns)
        self.last_encoded: tuple[bytes, str] | None = None  # the stored image file, as it is on disk

    @property
    def has_frames(self) -> bool:
        return bool(self.reader.meta.get("frames_dir"))

    @property
    def meta(self) -> dict:
        return self.reader.meta

    def describe(self) -> dict:
        return {"kind": self.kind, "path": str(self.path), "fps": self.fps,
                "synthetic": self.reader.meta.get("synthetic")}

    def _total(self) -> int | None:
        return self.reader.line_count()

    def _open(self) -> None:
        self._rows = self.reader.rows()

    def _next(self) -> Observation | None:
        for row in self._rows:
            self.last_row = row
            obs = self.reader.row_to_observation(row, load_frames=False)
            if self.load_frames and row.get("image"):
                obs.frame, data = read_image_and_bytes(self.reader.image_path(row))
                self.last_encoded = (data, self.reader.image_path(row).suffix.lower()) if data else None
                if obs.frame is None:
                    self._skip(str(self.reader.image_path(row)))
                    continue
                obs.pixel, obs.blocks = None, []  # the tracker decides again
            return obs
        if self.reader.bad_lines:
            self.skipped += self.reader.bad_lines
            self.warn(f"{self.path}: {self.reader.bad_lines} partial or corrupt row(s) skipped")
        return None

    def _close(self) -> None:
        self._rows = None


class WrappedSource(BoundedSource):
    """Bounds and the context manager around any object with read() (and maybe open/close)."""

    def __init__(self, inner, kind: str = "source", **bounds):
        super().__init__(**bounds)
        self.inner = inner
        self.kind = kind
        self.fps = getattr(inner, "fps", None)

    def _open(self) -> None:
        if hasattr(self.inner, "open"):
            self.inner.open()

    def _next(self) -> Observation | None:
        return self.inner.read()

    def _close(self) -> None:
        if hasattr(self.inner, "close"):
            self.inner.close()


def open_source(replay: str | Path | None = None, camera: int | None = None,
                frames: int | None = None, duration: float | None = None,
                fps: float | None = None, warn: Callable[[str], None] = stderr_warning) -> BoundedSource:
    """The source a ``--replay PATH`` or ``--camera N`` names (not yet opened)."""
    bounds = {"frames": frames, "duration": duration, "warn": warn}
    if (replay is None) == (camera is None):
        raise DatasetError("give exactly one of --replay PATH or --camera N")
    if camera is not None:
        return CameraSource(camera, fps=fps, **bounds)
    path = Path(replay)
    if not path.exists():
        raise DatasetError(f"{path}: no such file or directory")
    if path.is_dir():
        if (path / "meta.json").is_file():
            return DatasetSource(path, **bounds)
        return ImageFolderSource(path, fps=fps or 30.0, **bounds)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        raise DatasetError(f"{path}: a single image; replay the folder that holds it")
    return VideoSource(path, fps=fps, **bounds)
