"""Sources behind cv2.VideoCapture: a video file, or a live OpenCV camera; and one still frame of either kind of file."""

from __future__ import annotations

import time
from pathlib import Path

from ballplate.core.errors import DatasetError, DeviceError
from ballplate.core.types import Observation
from ballplate.sources.base import Source

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".m4v", ".webm", ".mpg", ".mpeg")


def is_video(path: str | Path) -> bool:
    """Whether ``path`` names a video (by its suffix) rather than an image."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def read_still(path: str | Path, index: int | None = None):
    """One frame (BGR array) of an image, or frame ``index`` (default 0) of a video.

    Raises
    ------
    DatasetError
        Not a readable image or video, or a video with fewer frames than ``index`` asks for.
    """
    from ballplate.sources.images import read_image

    path = Path(path)
    if not is_video(path):
        frame = read_image(path)
        if frame is None:
            raise DatasetError(f"{path}: not a readable image (or a truncated one)")
        return frame
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise DatasetError(f"{path}: not a readable video")
        want = index or 0
        for have in range(want + 1):
            ok, frame = cap.read()
            if not ok or frame is None:
                raise DatasetError(f"--frame {want}: {path} has only {have} readable frames")
        return frame
    finally:
        cap.release()


class _CaptureSource(Source):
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


class FrameRepeats:
    """Counts frames identical to the one before, so a container's rate that outruns its content shows.

    A video muxed at 250 fps from an ~11 fps camera repeats each picture ~23 times: its times
    follow the container, but the ball moves only on the distinct frames. The check is a hash of
    a small grey thumbnail (cheap, and blind to nothing a tracker could see move)."""

    THUMB = (64, 48)
    MIN_FRAMES = 10
    REPORT_SHARE = 0.2  # report when at least this share of frames repeat the one before

    def __init__(self):
        self.frames = 0
        self.repeats = 0
        self._last = None

    def add(self, frame) -> None:
        import cv2

        grey = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        key = hash(cv2.resize(grey, self.THUMB, interpolation=cv2.INTER_AREA).tobytes())
        if self._last is not None and key == self._last:
            self.repeats += 1
        self._last = key
        self.frames += 1

    def distinct_fps(self, fps: float) -> float | None:
        """Distinct frames per second at the container's ``fps`` (None before any frame)."""
        if not self.frames:
            return None
        return fps * (self.frames - self.repeats) / self.frames

    def message(self, path, fps: float) -> str | None:
        """One line when the frames repeat enough to matter, else None."""
        if self.frames < self.MIN_FRAMES or self.repeats < self.REPORT_SHARE * self.frames:
            return None
        return (f"{path}: {self.repeats} of {self.frames} frames repeat the one before: "
                f"{self.frames - self.repeats} distinct frames, about {self.distinct_fps(fps):.3g} fps "
                f"of content in a {fps:g} fps container (speeds and timing follow the container)")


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
        self.fps_from = None
        self._index = 0
        self._count = 0
        self.repeats = FrameRepeats()

    def describe(self) -> dict:
        return {"kind": self.kind, "path": str(self.path), "fps": self.fps, "frames": self._count,
                "fps_from": self.fps_from, "repeated_frames": self.repeats.repeats,
                "distinct_fps": self.repeats.distinct_fps(self.fps) if self.fps else None}

    def _total(self) -> int | None:
        return self._count or None

    def _open(self) -> None:
        import cv2

        cap = self._capture(str(self.path), DatasetError(f"{self.path}: not a readable video"))
        container = cap.get(cv2.CAP_PROP_FPS)
        if self._fps_override:
            self.fps, self.fps_from = float(self._fps_override), "--fps"
        elif container and container > 0:
            self.fps, self.fps_from = float(container), "the container's rate"
        else:
            self.fps, self.fps_from = 30.0, "assumed: the container states no rate and no --fps was given"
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
                self.repeats.add(frame)
                return Observation(t=index / self.fps, frame_index=index, pixel=None, frame=frame)
            # a failed read before the declared end is a broken frame, not the end
            if index >= self._count - 1 or failures >= self.MAX_CONSECUTIVE_FAILURES:
                if index < self._count - 1:
                    self.skipped += self._count - 1 - index
                    self.warn(f"{self.path}: video ends at frame {index} of {self._count}")
                return None
            failures += 1
            self._skip(f"{self.path} frame {index}")

    def _close(self) -> None:
        super()._close()
        message = self.repeats.message(self.path, self.fps) if self.fps else None
        if message:
            self.warn(message)


class CameraSource(_CaptureSource):
    """A live OpenCV camera (``--camera N``); t = seconds since it opened."""

    kind = "camera"
    MAX_CONSECUTIVE_FAILURES = 30

    def __init__(self, index: int, width: int | None = None, height: int | None = None,
                 fps: float | None = None, **bounds):
        super().__init__(**bounds)
        if int(index) < 0:  # OpenCV's own -1 ("any camera") crashes inside some backends
            raise DatasetError(f"--camera {index}: the index must be 0 or more")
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


