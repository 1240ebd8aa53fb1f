"""The Pixy2 as a block source: one :class:`Observation` per new camera frame.

The camera does the colour segmentation; this source asks for the blocks of
each new frame, picks the ball with :func:`select_ball` (the largest block of
the ball's signature, or the one nearest ``predicted`` when the estimator
sets it) and time-stamps the observation with the host's monotonic clock when
the reply arrived. A frame with no block is an observation with no ball.
"""

from __future__ import annotations

import time

from ..errors import DeviceError
from ..observation import Observation, SourceBase, select_ball
from . import pixy2_protocol as pp
from .pixy2_serial import DEFAULT_BAUD, Pixy2Serial


class Pixy2Blocks(SourceBase):
    """What the Pixy2 sources share: the ball's signature, the prediction, and one
    time-stamped Observation per frame's blocks."""

    def __init__(self, signature: int | None, clock):
        if signature is not None and not 1 <= int(signature) <= 7:
            raise DeviceError(f"a Pixy2 colour signature is 1..7, got {signature}")
        self.signature = None if signature is None else int(signature)
        self.clock = clock
        self.predicted: tuple[float, float] | None = None
        self.frame_index = 0
        self.frames_with_ball = 0

    def set_prediction(self, pixel: tuple[float, float] | None) -> None:
        """Where the estimator expects the ball next (pixels), or None for 'largest'."""
        self.predicted = None if pixel is None else (float(pixel[0]), float(pixel[1]))

    def _observe(self, blocks) -> Observation:
        """The frame's Observation, stamped now, with the ball picked among its blocks."""
        t = self.clock()
        ball = select_ball(blocks, self.signature, self.predicted)
        obs = Observation(t=t, frame_index=self.frame_index,
                          pixel=None if ball is None else (ball.x, ball.y),
                          blocks=blocks, received_t=t)
        self.frame_index += 1
        if ball is not None:
            self.frames_with_ball += 1
        return obs


class Pixy2Source(Pixy2Blocks):
    """``with Pixy2Source("/dev/ttyUSB0") as src: obs = src.read()``.

    ``signature`` is the ball's colour signature (1..7; None: any block);
    ``only_signature`` asks the camera to send only that signature, which
    saves link time at 19200 baud; ``max_blocks`` bounds a reply. Any other
    keyword goes to :class:`Pixy2Serial` (timeouts, retries).
    """

    def __init__(self, port: str, baud: int = DEFAULT_BAUD, signature: int | None = 1, *,
                 max_blocks: int = 0xFF, only_signature: bool = False, clock=time.monotonic,
                 link: Pixy2Serial | None = None, **serial_options):
        super().__init__(signature, clock)
        self.sigmap = pp.sigmap_for([self.signature] if only_signature and self.signature else None)
        self.max_blocks = int(max_blocks)
        pp.request_blocks(self.sigmap, self.max_blocks)  # validates both now, not at the first read
        self.link = link if link is not None else Pixy2Serial(port, baud, **serial_options)

    # ------------------------------------------------------------- lifecycle
    def open(self) -> "Pixy2Source":
        self.link.open()
        return self

    def close(self) -> None:
        self.link.close()

    # ------------------------------------------------------------ properties
    @property
    def resolution(self) -> tuple[int, int] | None:
        """(width, height) in pixels as the camera reported it at open()."""
        return self.link.resolution

    @property
    def version(self) -> pp.Pixy2Version | None:
        return self.link.version

    @property
    def stats(self) -> dict:
        d = self.link.stats_dict()
        d.update(frames=self.frame_index, frames_with_ball=self.frames_with_ball)
        return d

    # ------------------------------------------------------------------ read
    def read(self) -> Observation:
        """Block until the camera has a new frame, then return what it saw."""
        if not self.link.is_open:
            self.open()
        return self._observe(self.link.get_blocks(self.sigmap, self.max_blocks))


def make_pixy2_source(port: str, baud: int = DEFAULT_BAUD, signature: int | None = 1, **options):
    """The source a ``--pixy2 PORT`` flag names: ``usb`` for the vendor binding, else a serial port."""
    if port.strip().lower() == "usb":
        from .pixy2_usb import Pixy2UsbSource

        return Pixy2UsbSource(signature, **{k: v for k, v in options.items() if k in ("max_blocks", "clock")})
    return Pixy2Source(port, baud, signature, **options)
