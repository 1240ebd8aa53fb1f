"""The Pixy2 as a block source: one :class:`Observation` per new camera frame.

The camera does the colour segmentation; this source asks for the blocks of
each new frame and time-stamps the observation with the host's monotonic clock
when the reply arrived. Which block is the ball is the pipeline's locate stage
(:mod:`ballplate.vision.locate`); a frame with no block is an observation with
no ball.
"""

from __future__ import annotations

import time

from ballplate.core.errors import DeviceError
from ballplate.core.types import Block, Observation
from ballplate.sources import pixy2_protocol
from ballplate.sources.base import Source
from ballplate.sources.pixy2_serial import DEFAULT_BAUD, Pixy2Serial


class Pixy2Blocks(Source):
    """What the Pixy2 sources share: the ball's signature and one time-stamped
    Observation per frame's blocks (host clock)."""

    kind = "pixy2"
    host_clock = True

    def __init__(self, signature: int | None, clock, **bounds):
        super().__init__(**bounds)
        if signature is not None and not 1 <= int(signature) <= 7:
            raise DeviceError(f"a Pixy2 colour signature is 1..7, got {signature}")
        self.signature = None if signature is None else int(signature)
        self.clock = clock
        self.frame_index = 0

    def _observe(self, blocks: list[Block]) -> Observation:
        """The frame's Observation, stamped now."""
        t = self.clock()
        obs = Observation(t=t, frame_index=self.frame_index, pixel=None, blocks=blocks, received_t=t)
        self.frame_index += 1
        return obs


class Pixy2Source(Pixy2Blocks):
    """``with Pixy2Source("/dev/ttyUSB0") as src: obs = src.read()``.

    ``signature`` is the ball's colour signature (1..7; None: any block);
    ``only_signature`` asks the camera to send only that signature, which
    saves link time at 19200 baud; ``max_blocks`` bounds a reply. ``frames`` and
    ``duration`` bound the source; any other keyword goes to :class:`Pixy2Serial`
    (timeouts, retries).
    """

    def __init__(self, port: str, baud: int = DEFAULT_BAUD, signature: int | None = 1, *,
                 max_blocks: int = 0xFF, only_signature: bool = False, clock=time.monotonic,
                 link: Pixy2Serial | None = None, frames: int | None = None,
                 duration: float | None = None, **serial_options):
        super().__init__(signature, clock, frames=frames, duration=duration)
        self.port = port
        self.sigmap = pixy2_protocol.sigmap_for([self.signature] if only_signature and self.signature else None)
        self.max_blocks = int(max_blocks)
        pixy2_protocol.request_blocks(self.sigmap, self.max_blocks)  # validates both now, not at the first read
        self.link = link if link is not None else Pixy2Serial(port, baud, **serial_options)

    def describe(self) -> dict:
        return {"kind": self.kind, "path": self.port}

    # ------------------------------------------------------------- lifecycle
    def _open(self) -> None:
        self.link.open()
        if self.link.resolution:
            self.width, self.height = self.link.resolution

    def _close(self) -> None:
        self.link.close()

    # ------------------------------------------------------------ properties
    @property
    def resolution(self) -> tuple[int, int] | None:
        """(width, height) in pixels as the camera reported it at open()."""
        return self.link.resolution

    @property
    def version(self) -> pixy2_protocol.Pixy2Version | None:
        return self.link.version

    @property
    def stats(self) -> dict:
        d = self.link.stats_dict()
        d.update(frames=self.frame_index)
        return d

    # ------------------------------------------------------------------ read
    def _next(self) -> Observation:
        """Block until the camera has a new frame, then return what it saw."""
        if not self.link.is_open:
            self.link.open()
        return self._observe(self.link.get_blocks(self.sigmap, self.max_blocks))
