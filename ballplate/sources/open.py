"""The source a command names: ``--replay PATH``, ``--camera N`` or ``--pixy2 PORT``."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from ballplate.core.errors import DatasetError
from ballplate.sources.base import Source, stderr_warning
from ballplate.sources.dataset import DatasetSource
from ballplate.sources.images import IMAGE_SUFFIXES, ImageFolderSource
from ballplate.sources.pixy2 import Pixy2Source
from ballplate.sources.pixy2_serial import DEFAULT_BAUD
from ballplate.sources.video import CameraSource, VideoSource


def open_source(replay: str | Path | None = None, camera: int | None = None,
                frames: int | None = None, duration: float | None = None,
                fps: float | None = None, warn: Callable[[str], None] = stderr_warning) -> Source:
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
        return ImageFolderSource(path, fps=fps, **bounds)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        raise DatasetError(f"{path}: a single image; replay the folder that holds it")
    return VideoSource(path, fps=fps, **bounds)


def make_pixy2_source(port: str, baud: int = DEFAULT_BAUD, signature: int | None = 1, **options) -> Source:
    """The source a ``--pixy2 PORT`` flag names: ``usb`` for the vendor binding, else a serial port.

    ``frames``/``duration`` bound it; other options go to the serial source.
    """
    if port.strip().lower() == "usb":
        from ballplate.sources.pixy2_usb import Pixy2UsbSource

        keep = ("max_blocks", "clock", "frames", "duration")
        return Pixy2UsbSource(signature, **{k: v for k, v in options.items() if k in keep})
    return Pixy2Source(port, baud, signature, **options)
