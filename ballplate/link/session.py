"""One session with the live rig: connect, configure, enable; on the way out level, disable, close.

Every command that talks to the firmware goes through :class:`RigSession` (as LeRobot's robots
go through ``connect``/``disconnect``), so the order that keeps the plate safe is written once:

* :meth:`RigSession.connect`: open the port, the IDENTIFY handshake (protocol version and table
  hash), and with a rig: the actuator, and the firmware's compiled-in envelope checked against
  this rig's geometry, all before anything moves; then (``enable=True``) :meth:`RigSession.enable`.
* :meth:`RigSession.enable`: telemetry, limits and home configured, a freshly booted firmware
  zeroed at the home pose, the motors enabled, a HOLD resumed, the keepalive started.
* :meth:`RigSession.disconnect`: level the plate and disable the motors, then close the actuator
  and the port; every step is tried whatever failed before it, and the first error is the one
  returned (the context manager raises it unless the body already raised).

:func:`probe_identity` asks a port IDENTIFY without assuming our protocol version, for ``flash``
to see what a board runs before it writes over it.

Both hold the port's lock (:mod:`ballplate.link.portlock`) while the port is open: one process per rig.
"""

from __future__ import annotations

import struct
import time
from typing import Callable

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.core.errors import DeviceError
from ballplate.link import protocol_table
from ballplate.link.devices import FirmwareActuator
from ballplate.link.framing import FrameDecoder, encode_frame
from ballplate.link.link import FirmwareLink
from ballplate.link.messages import unpack
from ballplate.link.portlock import PortLock

HOLD_PERIOD_S = 0.02  # how often hold() and reach() restream their target (the watchdog wants one per 250 ms)


class RigSession:
    """The link and, with a rig, the actuator of one command on the live rig.

    Parameters
    ----------
    port : str
        The firmware's serial port (or ``ballplate sim-rig``'s pseudo-terminal).
    rig : RigConfig, optional
        The rig as built. Without one the session only identifies the firmware (``ports``, ``flash``).
    baud, timeout_s, identify_timeout_s, reconnect
        As for :class:`~ballplate.link.link.FirmwareLink`.
    pixy : bool
        Ask the firmware to forward the Pixy2's blocks.
    """

    def __init__(self, port: str, rig: RigConfig | None = None, *, baud: int = 115200, timeout_s: float = 0.05,
                 identify_timeout_s: float = 5.0, reconnect: bool = True, pixy: bool = True):
        self.port = port
        self.rig = rig
        self.pixy = pixy
        self.link = FirmwareLink(port, baudrate=baud, timeout=timeout_s, identify_timeout=identify_timeout_s,
                                 reconnect=reconnect)
        self.actuator: FirmwareActuator | None = None

    # ------------------------------------------------------------ connect
    def connect(self, enable: bool = True, check_envelope: bool = True) -> "RigSession":
        """Open, identify and check the firmware; with ``enable`` also :meth:`enable` it.

        ``check_envelope=False`` leaves the envelope check to :meth:`enable`, for a caller that
        reports who answered before judging it (``rig check``). On any failure what was opened
        is closed again before the error propagates.
        """
        self.link.open()
        try:
            if self.rig is not None:
                self.actuator = FirmwareActuator(self.link, self.rig, pixy=self.pixy)
                if check_envelope:
                    self.actuator.check_identity()
                if enable:
                    self.enable()
        except BaseException:
            self.close()
            raise
        return self

    def enable(self) -> None:
        """Check the envelope, configure the firmware (limits, home, telemetry), zero a fresh boot, enable."""
        self._need_actuator().open()

    def level(self, timeout_s: float = 5.0) -> None:
        """Drive to the level home pose and wait until the firmware reports it reached."""
        self._need_actuator().level(timeout_s)

    @property
    def identity(self) -> dict:
        """The firmware's IDENTIFY_REPLY fields (empty before :meth:`connect`)."""
        return self.link.identity or {}

    @property
    def home_steps(self) -> np.ndarray:
        """The level home pose's step targets."""
        return np.array(self._need_actuator().home_steps, dtype=np.int64)

    def _need_actuator(self) -> FirmwareActuator:
        if self.actuator is None:
            raise DeviceError(f"{self.port}: this session has no rig to move (connect it with one)")
        return self.actuator

    # ------------------------------------------------------------ moving
    def hold(self, steps, seconds: float, record: Callable[[], None] | None = None) -> None:
        """Stream ``steps`` for ``seconds`` (the watchdog stays fed), calling ``record`` as it goes."""
        act = self._need_actuator()
        end = time.monotonic() + seconds
        while True:
            act.send(steps)
            if record is not None:
                record()
            if time.monotonic() >= end:
                return
            time.sleep(HOLD_PERIOD_S)

    def reach(self, steps, timeout_s: float = 5.0) -> dict:
        """Stream ``steps`` until the firmware reports them reached; its STATUS then."""
        act = self._need_actuator()
        target = [int(v) for v in act.clamp(steps)]
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            act.send(target)
            status = self.link.status
            if status is not None and list(status["position"]) == target:
                return status
            time.sleep(HOLD_PERIOD_S)
        raise DeviceError(f"{self.link.port}: the motors did not reach {target} within {timeout_s:.0f} s "
                          f"(at {self.link.status['position'] if self.link.status else '?'})")

    # ------------------------------------------------------------ disconnect
    @property
    def may_be_moving(self) -> bool:
        """There is an actuator and a live link: :meth:`stop` has a plate to level."""
        return self.actuator is not None and self.link.connected

    def stop(self) -> BaseException | None:
        """Level the plate and disable the motors; the error (Ctrl-C included) returned, not raised."""
        if not self.may_be_moving:
            return None
        try:
            self.actuator.shutdown()
        except (Exception, KeyboardInterrupt) as exc:  # noqa: BLE001 - the caller reports it
            return exc
        return None

    def close(self) -> BaseException | None:
        """Close the actuator (its keepalive) and the port; the first error returned, not raised."""
        first = None
        for close in ((self.actuator.close if self.actuator is not None else None), self.link.close):
            if close is None:
                continue
            try:
                close()
            except Exception as exc:  # noqa: BLE001 - every close is tried
                first = first or exc
        return first

    def disconnect(self) -> BaseException | None:
        """:meth:`stop`, then :meth:`close` whatever happened; the first error, or None."""
        stopped = self.stop()
        closed = self.close()
        return stopped or closed

    def __enter__(self) -> "RigSession":
        if not self.link.connected:
            self.connect()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        error = self.disconnect()
        if error is not None and exc_type is None:
            raise error


def probe_identity(port: str, baud: int = 115200, timeout_s: float = 3.0) -> dict | None:
    """What a port answers to IDENTIFY, read without assuming it speaks our protocol version.

    Returns ``protocol_version``, ``table_hash`` and, when the reply has this version's layout,
    its other fields; ``None`` when nothing answered in ``timeout_s`` (a blank board, another
    sketch, a board still in its bootloader). The first fields of IDENTIFY_REPLY (req_seq u8,
    protocol_version u16, table_hash u32) are where every protocol version puts them.
    """
    with PortLock(port):
        return _probe_locked(port, baud, timeout_s)


def _probe_locked(port: str, baud: int, timeout_s: float) -> dict | None:
    import serial  # pyserial

    try:
        ser = serial.Serial(port, baud, timeout=0.05, write_timeout=0.5, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise DeviceError(f"cannot open {port}: {exc}") from None
    decoder = FrameDecoder()
    end = time.monotonic() + timeout_s
    seq = 0
    try:
        while time.monotonic() < end:
            seq = (seq + 1) & 0xFF
            try:
                ser.write(encode_frame(seq, protocol_table.BY_NAME["IDENTIFY"].id, b""))
            except (serial.SerialException, OSError):
                return None
            reply = _identify_reply(ser, decoder, min(end, time.monotonic() + 0.25))
            if reply is not None:
                return reply
    finally:
        ser.close()
    return None


def _identify_reply(ser, decoder: FrameDecoder, until: float) -> dict | None:
    """The first IDENTIFY_REPLY read before ``until`` (monotonic), or None."""
    import serial  # pyserial

    reply_id = protocol_table.BY_NAME["IDENTIFY_REPLY"].id
    while time.monotonic() < until:
        try:
            data = ser.read(256)
        except (serial.SerialException, OSError):  # a board resetting as the port opens
            time.sleep(0.05)
            continue
        for frame in decoder.feed(data):
            if frame.msg == reply_id and len(frame.payload) >= 7:
                _, version, table = struct.unpack_from("<BHI", frame.payload)
                reply = {"protocol_version": version, "table_hash": table}
                if version == protocol_table.PROTOCOL_VERSION and len(frame.payload) == protocol_table.BY_NAME["IDENTIFY_REPLY"].fixed_size:
                    got = unpack(frame.msg, frame.payload)
                    if got is not None:
                        reply.update(got[1])
                return reply
    return None
