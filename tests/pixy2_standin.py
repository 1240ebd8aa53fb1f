"""A Pixy2 stand-in on a pseudo-terminal, written from the serial protocol reference.

It sits on the master end of ``os.openpty()``; the code under test opens the
slave end by name with real pyserial, exactly as it would open
``/dev/ttyUSB0``. It answers getVersion, getResolution, getBlocks, setLamp and
getFPS as the camera does (busy until a new frame exists, an error reply for a
request it does not know) and can misbehave on purpose: garbage before a
reply, corrupted checksums, dropped replies, replies split into pieces, an
Arduino-style banner, total silence, or garbage only.
"""

from __future__ import annotations

import os
import random
import select
import threading
import time
import tty

from ballplate.sources import pixy2_protocol

DEFAULT_VERSION = pixy2_protocol.Pixy2Version(0x2222, 3, 0, 18, "general")


class Pixy2Standin:
    """Construct, ``start()`` (or ``with``), point the reader at ``.port``."""

    def __init__(self, frames=None, *, camera_fps: float | None = None, busy_before_frame: int = 0,
                 version: pixy2_protocol.Pixy2Version = DEFAULT_VERSION, resolution=(316, 208), fps_value: int = 61,
                 garbage_before=None, corrupt_replies=(), drop_replies=(), chunk: int = 0,
                 chunk_pause_s: float = 0.002, banner: bytes = b"", silent: bool = False,
                 garbage_only: bool = False, baud: int | None = None, seed: int = 1):
        self.frames = list(frames) if frames is not None else [[]]
        self.camera_fps = camera_fps
        self.busy_before_frame = int(busy_before_frame)
        self.version = version
        self.resolution = resolution
        self.fps_value = fps_value
        self.garbage_before = garbage_before  # bytes, or callable(reply_index) -> bytes
        self.corrupt_replies = set(corrupt_replies)
        self.drop_replies = set(drop_replies)
        self.chunk = int(chunk)
        self.chunk_pause_s = chunk_pause_s
        self.banner = banner
        self.silent = silent
        self.garbage_only = garbage_only
        self.baud = baud  # pace writes like a real UART (10 bits per byte) when set
        self.rng = random.Random(seed)
        self.requests: list[pixy2_protocol.Packet] = []
        self.lamp = (0, 0)
        self.replies_sent = 0
        self.frames_served = 0
        self.busy_sent = 0
        self.frame_times: list[float] = []  # monotonic time each served frame became available
        self._busy_left = self.busy_before_frame
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._decoder = pixy2_protocol.PacketDecoder(replies=False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pixy2-standin", daemon=True)
        self._t0 = None
        self._last_frame_served = -1

    # ------------------------------------------------------------- lifecycle
    def start(self) -> "Pixy2Standin":
        self._t0 = time.monotonic()
        if self.banner:
            os.write(self._master, self.banner)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> "Pixy2Standin":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self._master], [], [], 0.02)
            if not r:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            if self.baud:  # the request itself took this long to arrive over the UART
                time.sleep(len(data) * 10.0 / self.baud)
            if self.silent:
                continue
            if self.garbage_only:
                self._send(bytes(self.rng.randrange(256) for _ in range(24)).replace(b"\xaf\xc1", b"\x00\x00"))
                continue
            for req in self._decoder.feed(data):
                self.requests.append(req)
                reply = self._answer(req)
                self._reply(reply)

    def _answer(self, req: pixy2_protocol.Packet) -> bytes:
        t = req.type
        if t == pixy2_protocol.TYPE_REQUEST_VERSION:
            return pixy2_protocol.encode_version_response(self.version)
        if t == pixy2_protocol.TYPE_REQUEST_RESOLUTION:
            return pixy2_protocol.encode_resolution_response(*self.resolution)
        if t == pixy2_protocol.TYPE_REQUEST_FPS:
            return pixy2_protocol.encode_result_response(self.fps_value)
        if t == pixy2_protocol.TYPE_REQUEST_LAMP and len(req.payload) == 2:
            self.lamp = (req.payload[0], req.payload[1])
            return pixy2_protocol.encode_result_response(pixy2_protocol.Pixy2Result.OK)
        if t == pixy2_protocol.TYPE_REQUEST_BLOCKS and len(req.payload) == 2:
            return self._blocks_reply(req.payload[0], req.payload[1])
        return pixy2_protocol.encode_error_response(pixy2_protocol.Pixy2Result.ERROR)

    def _current_frame(self) -> int:
        if self.camera_fps is None:
            return self._last_frame_served + 1
        return int((time.monotonic() - self._t0) * self.camera_fps)

    def _blocks_reply(self, sigmap: int, max_blocks: int) -> bytes:
        frame = self._current_frame()
        if frame <= self._last_frame_served or self._busy_left > 0:
            self._busy_left -= 1
            self.busy_sent += 1
            return pixy2_protocol.encode_error_response(pixy2_protocol.Pixy2Result.BUSY)
        self._last_frame_served = frame
        self.frame_times.append(time.monotonic() if self.camera_fps is None
                                else self._t0 + frame / self.camera_fps)
        self._busy_left = self.busy_before_frame
        blocks = self.frames[min(self.frames_served, len(self.frames) - 1)]
        self.frames_served += 1
        wanted = [b for b in blocks if 1 <= b.signature <= 7 and sigmap & (1 << (b.signature - 1))]
        wanted.sort(key=lambda b: -b.area)  # the camera sends the largest first
        return pixy2_protocol.encode_blocks_response(wanted, max_blocks)

    def _reply(self, reply: bytes) -> None:
        i = self.replies_sent
        self.replies_sent += 1
        if i in self.drop_replies:
            return
        if i in self.corrupt_replies:
            b = bytearray(reply)
            if len(b) > 6:
                b[6] ^= 0x5A  # a payload byte: the checksum no longer matches
            else:
                b[4] ^= 0x01  # no payload: break the checksum itself
            reply = bytes(b)
        extra = self.garbage_before(i) if callable(self.garbage_before) else (self.garbage_before or b"")
        self._send(extra + reply)

    def _send(self, data: bytes) -> None:
        step = self.chunk or (4 if self.baud else len(data))
        for k in range(0, len(data), step):
            piece = data[k:k + step]
            if self.baud:  # the bytes exist only once the UART has shifted them out
                time.sleep(len(piece) * 10.0 / self.baud)
            try:
                os.write(self._master, piece)
            except OSError:
                return
            if self.chunk and not self.baud and k + step < len(data):
                time.sleep(self.chunk_pause_s)
