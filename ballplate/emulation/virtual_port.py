"""The firmware's own core behind a pseudo-terminal, in real time: a board without hardware.

:class:`VirtualFirmware` runs :class:`~ballplate.emulation.corelib.CoreRig` on a thread,
moves bytes between it and a pty at the UART's byte rate (115200 baud: 11 520 bytes/s),
and calls hooks for the plant (step positions) and the camera (Pixy2 frames through the
firmware's SPI path). ``path`` is a stable symlink to the pty, so ``vanish()`` and
``reappear()`` act like a USB serial adapter unplugged and plugged back.

The board's clock follows the wall clock, as a real board's does: when the thread is starved
by the OS, the board catches up on the time it missed in ticks of ``period_s`` (its plant and
camera with it), so a busy machine delays the board's bytes, as it delays a real host's, but
does not slow its physics; the host's frames that came in meanwhile are fed spread over the stall.
Only a stall longer than ``MAX_CATCH_UP_S`` is not caught up. In a pass of normal length the host's
bytes reach the firmware at the pass's end, when the select woke on them, never at a board time before
they arrived; a camera frame delivered inside a pass reaches the bus at its end, and the board's part
of the latency (``blocks_transport_s``) is timed from the camera's delivery.
"""

from __future__ import annotations

import collections
import errno
import os
import select
import tempfile
import threading
import time
import tty
from typing import Callable

from ballplate.core.errors import DeviceError
from ballplate.emulation.corelib import CoreRig
from ballplate.link.framing import cobs_decode
from ballplate.link.protocol_table import BY_NAME

MSG_BLOCKS = BY_NAME["BLOCKS"].id
MSG_SET_TARGETS = BY_NAME["SET_TARGETS"].id

MAX_TICK_S = 0.010  # the longest single advance of the board (a normal tick is about period_s)
# The longest stall the board catches up on (the host's frames that waited in the pty spread over it,
# so a host that kept sending keeps the watchdog quiet); a longer one is a machine too busy to emulate
# a rig in real time, and its clock falls behind by the rest.
MAX_CATCH_UP_S = 0.5


def split_frames(data: bytes) -> list[bytes]:
    """``data`` cut after each frame's 0x00 delimiter (a partial frame at the end is a piece of its own)."""
    pieces = [p + b"\x00" for p in data.split(b"\x00")]
    pieces[-1] = pieces[-1][:-1]
    return [p for p in pieces if p]


def whole_frames(partial: bytes, data: bytes) -> tuple[list[bytes], bytes]:
    """The encoded frames (delimiters off) that ``partial`` then ``data`` complete, and the piece left over."""
    parts = (partial + data).split(b"\x00")
    rest = parts.pop()
    return [p for p in parts if p], rest


def message_id(encoded: bytes) -> int | None:
    """The message id of one encoded frame (None when it does not decode)."""
    frame = cobs_decode(encoded)
    return frame[1] if frame is not None and len(frame) > 1 else None


def check_link_path(path: str | os.PathLike) -> None:
    """The pty's symlink may only replace nothing or an old symlink, never a user's file."""
    path = os.fspath(path)
    if os.path.lexists(path) and not os.path.islink(path):
        raise DeviceError(f"{path} exists and is not a symlink: refusing to replace it")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise DeviceError(f"{path}: directory {parent} does not exist")


class VirtualFirmware:
    def __init__(self, path: str | os.PathLike | None = None, baud: int = 115200,
                 on_step: Callable[[float, tuple[int, int, int]], None] | None = None,
                 on_event: Callable[[float, int, int], None] | None = None,
                 pixy_frames: Callable[[float], tuple[float, list] | None] | None = None,
                 period_s: float = 0.001):
        """``pixy_frames(t)``: at the end of a pass at board time ``t`` (s), None, or a frame the camera delivered
        in it as (its delivery time, its blocks): it reaches the bus now, and the board's part of the latency
        runs from its delivery."""
        if path is not None:
            check_link_path(path)  # before the (possibly slow) library build
        self.core = CoreRig()
        self._tmpdir = None
        self.path = None if path is None else str(path)  # None: a directory of its own, made when it starts
        self.byte_rate = baud / 10.0  # 8N1
        self.on_step = on_step
        self.on_event = on_event
        self.pixy_frames = pixy_frames
        self.period_s = period_s
        self.max_step_s = MAX_TICK_S
        self.caught_up_s = 0.0  # wall time the board caught up on after a stall (s)
        self.behind_s = 0.0  # wall time it did not catch up on: its clock is that much behind (s)
        self.bytes_out = self.bytes_in = self.write_drops = 0
        self._master = self._slave = -1
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0
        self._final_time: float | None = None
        self._credit = 0.0
        self._pending = b""
        self.error: BaseException | None = None
        # fault injection, for tests: drop host frames, silence the board, add bytes
        self.drop_host_frames = 0
        self.mute = False
        self._dropping = False
        self._at_boundary = True
        self._inject = b""
        self.recent_frames: collections.deque = collections.deque(maxlen=64)
        # board-clock seconds from each camera frame's delivery to its BLOCKS leaving on the UART (the wait for
        # the pass's end, the firmware's poll of the Pixy2, the SPI read, the bytes queued behind others): the
        # board's part of the latency
        self.blocks_transport_s: collections.deque = collections.deque(maxlen=4096)
        self._frame_t: float | None = None
        self._out_partial = b""
        # board-clock seconds from a BLOCKS leaving to the next SET_TARGETS arriving: the host's whole part of
        # the loop (the pty both ways, its reader, estimator and controller), measured where the loop closes
        self.targets_round_trip_s: collections.deque = collections.deque(maxlen=4096)
        self._blocks_left_t: float | None = None
        self._in_partial = b""

    # ------------------------------------------------------------ the pty
    def _open_pty(self) -> None:
        check_link_path(self.path)
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        target = os.ttyname(slave)
        tmp = self.path + ".tmp"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(target, tmp)
        os.replace(tmp, self.path)
        self._master, self._slave = master, slave

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1
        if self.path is not None and os.path.lexists(self.path):
            os.unlink(self.path)

    def vanish(self) -> None:
        """The port disappears (USB unplugged); the firmware keeps running."""
        with self._lock:
            self._close_pty()
            self._pending = b""

    def reappear(self) -> None:
        """The port comes back at the same path."""
        with self._lock:
            if self._master < 0:
                self._open_pty()

    # ------------------------------------------------------------ running
    def start(self) -> "VirtualFirmware":
        if self.path is None:
            self._tmpdir = tempfile.mkdtemp(prefix="ballplate-vrig-")
            self.path = os.path.join(self._tmpdir, "ttyBP0")
        self._open_pty()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="virtual-firmware", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            self._close_pty()
            self._final_time = self.now()
            self.core.close()
        if self._tmpdir:
            try:
                os.rmdir(self._tmpdir)
            except OSError:
                pass

    def __enter__(self) -> "VirtualFirmware":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def now(self) -> float:
        """Virtual rig time (s) = the firmware's clock."""
        if self._final_time is not None:
            return self._final_time
        return self.core.time_us * 1e-6

    def _run(self) -> None:
        try:
            last = time.monotonic()
            while not self._stop.is_set():
                with self._lock:
                    master = self._master
                if master >= 0:
                    try:
                        ready, _, _ = select.select([master], [], [], self.period_s)
                    except (OSError, ValueError):
                        ready = []
                else:
                    time.sleep(self.period_s)
                    ready = []
                now = time.monotonic()
                dt = now - last
                last = now
                with self._lock:
                    self._step(dt, bool(ready))
        except BaseException as exc:  # surfaced by the owner (sim-rig prints it)
            self.error = exc

    def _step(self, dt: float, readable: bool) -> None:
        """One pass of the board's thread, ``dt`` of wall time after the last: the host's bytes in,
        then the board advanced by ``dt`` (in ticks of ``period_s`` when it has fallen behind)."""
        stalled = dt > self.max_step_s
        data = self._read_host() if (readable or stalled) and self._master >= 0 else b""
        if not stalled:
            # the bytes came in during the pass (the select woke on them): the firmware gets them at its end,
            # never at a board time before they arrived
            self._tick(max(int(dt * 1e6), 1))
            if data:
                self._time_targets(data, self.core.time_us * 1e-6)
                self.core.rx(data)
            return
        # Starved by the OS: the physics did not stop meanwhile, so the board catches up on the
        # time it missed, tick by tick (each frame of its camera at its own time), up to a limit.
        catch_up = min(dt, MAX_CATCH_UP_S)
        self.behind_s += dt - catch_up
        self.caught_up_s += catch_up
        tick_us = max(int(self.period_s * 1e6), 1)
        ticks = max(-(-int(catch_up * 1e6) // tick_us), 1)
        # the host's frames came in during the stall: spread evenly over it, as they were sent
        frames = split_frames(data)
        due = [j * ticks // len(frames) for j in range(len(frames))]
        left_us = int(catch_up * 1e6)
        j = 0
        for i in range(ticks):
            while j < len(frames) and due[j] == i:  # due is in order: the frames of this tick
                self._time_targets(frames[j], self.core.time_us * 1e-6)
                self.core.rx(frames[j])
                j += 1
            self._tick(max(min(tick_us, left_us), 1))
            left_us -= tick_us

    def _read_host(self) -> bytes:
        """The host's bytes waiting in the pty (less the frames a test drops)."""
        try:
            data = os.read(self._master, 4096)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise
            data = b""
        if not data:
            return b""
        self.bytes_in += len(data)
        return self._filter_in(data)

    def _tick(self, dt_us: int) -> None:
        """The board ``dt_us`` further: the core, the plant and camera hooks, its events, the UART out."""
        core = self.core
        t_prev = core.time_us
        core.advance(dt_us)
        t = core.time_us * 1e-6
        if self.on_step is not None:
            self.on_step(t, core.positions())
        if self.pixy_frames is not None:
            frame = self.pixy_frames(t)
            if frame is not None:
                self._frame_t, blocks = frame
                core.pixy_frame(blocks)
        for t_us, state, reason in core.events():
            if self.on_event is not None:
                self.on_event(t_us * 1e-6, state, reason)
        # the UART: at most byte_rate bytes per second leave the board
        self._credit = min(self._credit + self.byte_rate * (core.time_us - t_prev) * 1e-6, 64.0)
        room = int(self._credit) - len(self._pending)
        if room > 0:
            out = core.tx(room)
            self._note_frames(out)
            if not self.mute:
                self._pending += out
        if self._inject and not self._out_partial:  # between the board's frames, never inside one
            self._pending += self._inject
            self._inject = b""
        self._write_host()

    def _write_host(self) -> None:
        """The board's pending bytes onto the pty (lost, as on a wire, when nobody is listening)."""
        if self._pending and self._master >= 0:
            try:
                n = os.write(self._master, self._pending)
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EIO):
                    raise
                n = 0
                if exc.errno == errno.EIO:  # nobody listening: the bytes are lost, as on a wire
                    self.write_drops += len(self._pending)
                    self._pending = b""
            self._credit -= n
            self.bytes_out += n
            self._pending = self._pending[n:]
        elif self._pending and self._master < 0:
            self.write_drops += len(self._pending)
            self._pending = b""

    def inject(self, data: bytes) -> None:
        """Put raw bytes on the line toward the host (garbage, a duplicated frame...), at the next boundary
        between the board's own frames: what is injected is counted alone, never with a frame it split."""
        with self._lock:
            self._inject += bytes(data)

    def _filter_in(self, data: bytes) -> bytes:
        """Drop whole host frames while drop_host_frames > 0 (a frame lost on the wire)."""
        out = bytearray()
        for b in data:
            if self.drop_host_frames > 0 and self._at_boundary:
                self._dropping = True
                self._at_boundary = False
            if self._dropping:
                if b == 0:
                    self._dropping = False
                    self.drop_host_frames -= 1
                    self._at_boundary = True
                continue
            out.append(b)
            self._at_boundary = b == 0
        return bytes(out)

    def _note_frames(self, out: bytes) -> None:
        if not out:
            return
        frames, self._out_partial = whole_frames(self._out_partial, out)
        for p in frames:
            self.recent_frames.append(p + b"\x00")
            self._time_blocks(p)

    def _time_blocks(self, encoded: bytes) -> None:
        """A frame leaving the board: when it is BLOCKS, how long after the camera's latest frame."""
        if self._frame_t is None or message_id(encoded) != MSG_BLOCKS:
            return
        self.blocks_transport_s.append(self.core.time_us * 1e-6 - self._frame_t)
        self._blocks_left_t = self.core.time_us * 1e-6

    def _time_targets(self, data: bytes, t: float) -> None:
        """Host bytes arriving at ``t`` (board clock, s): each SET_TARGETS, how long after the latest BLOCKS
        left (once per BLOCKS)."""
        frames, self._in_partial = whole_frames(self._in_partial, data)
        for p in frames:
            if self._blocks_left_t is not None and message_id(p) == MSG_SET_TARGETS:
                self.targets_round_trip_s.append(t - self._blocks_left_t)
                self._blocks_left_t = None
