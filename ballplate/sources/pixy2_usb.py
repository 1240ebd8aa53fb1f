"""The Pixy2 over USB through the vendor's Python binding (``pixy``, built from libpixyusb2).

Optional: the binding is not on PyPI (the PyPI package named ``pixy`` is an
unrelated terminal-colour library), so it is imported only when this source is
opened and checked for the calls we use. USB is the fastest link to the
camera; the binding's ``ccc_get_blocks`` waits for a new frame itself.
"""

from __future__ import annotations

import importlib
import time

from ballplate.core.errors import DeviceError
from ballplate.core.types import Block, Observation
from ballplate.sources.pixy2 import Pixy2Blocks

_NEEDED = ("init", "change_prog", "ccc_get_blocks", "BlockArray", "get_frame_width", "get_frame_height")
CCC_PROGRAM = "color_connected_components"


def load_binding(name: str = "pixy"):
    """Import the vendor binding, or raise one line saying how to get it."""
    try:
        mod = importlib.import_module(name)
    except ImportError:
        raise DeviceError("the Pixy2 USB source needs the vendor binding 'pixy' from libpixyusb2 "
                          "(pixy2/scripts/build_python_demos.sh); or use --pixy2 PORT over the UART") from None
    missing = [n for n in _NEEDED if not hasattr(mod, n)]
    if missing:
        raise DeviceError(f"the importable module '{name}' is not the Pixy2 binding from libpixyusb2 "
                          f"(it lacks {', '.join(missing)})")
    return mod


def block_from_binding(b) -> Block:
    """Our Block from one element of the binding's BlockArray."""
    return Block(int(b.m_signature), float(b.m_x), float(b.m_y), float(b.m_width), float(b.m_height),
                 float(b.m_angle), int(b.m_index), int(b.m_age))


class Pixy2UsbSource(Pixy2Blocks):
    """Same interface as :class:`~ballplate.sources.pixy2.Pixy2Source`, over USB."""

    def __init__(self, signature: int | None = 1, *, max_blocks: int = 32, clock=time.monotonic,
                 binding=None, frames: int | None = None, duration: float | None = None):
        super().__init__(signature, clock, frames=frames, duration=duration)
        if max_blocks < 1:
            raise DeviceError(f"max blocks must be at least 1, got {max_blocks}")
        self.max_blocks = int(max_blocks)
        self._binding = binding
        self._pixy = None
        self._array = None
        self.resolution: tuple[int, int] | None = None

    def describe(self) -> dict:
        return {"kind": self.kind, "path": "usb"}

    def _open(self) -> None:
        if self._pixy is not None:
            return
        pixy = self._binding if self._binding is not None else load_binding()
        rc = pixy.init()
        if rc is not None and rc < 0:
            raise DeviceError(f"no Pixy2 on USB (libpixyusb2 init returned {rc}; plugged in? "
                              f"udev rule installed? PixyMon closed?)")
        rc = pixy.change_prog(CCC_PROGRAM)
        if rc is not None and rc < 0:
            raise DeviceError(f"the Pixy2 on USB refused the {CCC_PROGRAM} program (code {rc})")
        self._pixy = pixy
        self._array = pixy.BlockArray(self.max_blocks)
        self.resolution = (int(pixy.get_frame_width()), int(pixy.get_frame_height()))
        self.width, self.height = self.resolution

    def _close(self) -> None:
        self._pixy = None  # the binding keeps one global camera; nothing to release

    @property
    def stats(self) -> dict:
        return {"frames": self.frame_index}

    def _next(self) -> Observation:
        n = self._pixy.ccc_get_blocks(self.max_blocks, self._array)
        if n < 0:
            raise DeviceError(f"the Pixy2 on USB stopped answering (ccc_get_blocks returned {n})")
        return self._observe([block_from_binding(self._array[i]) for i in range(min(n, self.max_blocks))])
