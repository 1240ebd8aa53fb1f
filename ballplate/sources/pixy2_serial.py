"""A Pixy2 over a serial port (its UART through a USB adapter, or an Arduino passing bytes through).

Request/response over pyserial with the codec of :mod:`pixy2_protocol`. The
camera answers ``busy`` to getBlocks until it has a new frame; the reader
retries after a short sleep rather than spinning. A reply that never comes is
retried a few times and then becomes one clear :class:`DeviceError`; a port
that only produces bytes no Pixy2 would send becomes a :class:`ProtocolError`.
An Arduino resets when its port opens and may print a banner first, so the
handshake keeps asking for the version for a few seconds and treats the
banner as garbage.
"""

from __future__ import annotations

import errno
import time
from dataclasses import dataclass

from ballplate.core.errors import DeviceError, ProtocolError
from ballplate.core.types import Block
from ballplate.sources import pixy2_protocol

DEFAULT_BAUD = 19200  # the Pixy2 UART's factory default


@dataclass
class Pixy2Stats:
    """Counters for the link; ``as_dict`` merges in the decoder's."""

    requests: int = 0
    timeouts: int = 0  # requests whose reply never came (each try counts)
    busy_retries: int = 0
    unexpected: int = 0  # valid packets of a type that did not answer the request
    stale: int = 0  # packets that arrived before the request they would answer
    bytes_in: int = 0
    bytes_out: int = 0


def _open_error(port: str, exc: Exception) -> DeviceError:
    """Turn pyserial's open failure into one line that says what to do."""
    err = getattr(exc, "errno", None)
    text = str(exc)
    if err == errno.ENOENT or "No such file" in text or "could not open port" in text and "[Errno 2]" in text:
        return DeviceError(f"serial port {port} does not exist{_available_ports()}")
    if err in (errno.EBUSY, errno.EAGAIN) or "exclusively lock" in text or "[Errno 16]" in text:
        return DeviceError(f"serial port {port} is busy (another program has it open)")
    if err == errno.EACCES or "[Errno 13]" in text:
        return DeviceError(f"no permission to open {port} (on Linux add yourself to the dialout group)")
    if err in (errno.ENOTTY, errno.EISDIR) or "Inappropriate ioctl" in text or "[Errno 21]" in text:
        return DeviceError(f"{port} is not a serial port{_available_ports()}")
    return DeviceError(f"cannot open serial port {port}: {text.splitlines()[0] if text else exc!r}")


def _available_ports() -> str:
    try:
        from serial.tools import list_ports

        names = sorted(p.device for p in list_ports.comports())
    except Exception:  # listing is a courtesy; never let it mask the real error
        return ""
    return f" (available: {', '.join(names)})" if names else " (no serial ports found)"


class Pixy2Serial:
    """The camera's request/response commands over one serial port.

    Parameters are SI: ``reply_timeout_s`` bounds one reply, ``busy_sleep_s``
    is the pause between busy retries, ``frame_timeout_s`` bounds the wait for
    a new frame, ``handshake_s`` the time the camera (or an Arduino that has
    just reset) gets to answer its first getVersion.
    """

    def __init__(self, port: str, baud: int = DEFAULT_BAUD, *, reply_timeout_s: float = 0.1,
                 retries: int = 3, busy_sleep_s: float = 0.002, frame_timeout_s: float = 0.5,
                 handshake_s: float = 2.5, serial_factory=None):
        if int(baud) <= 0:
            raise DeviceError(f"baud rate must be positive, got {baud}")
        if reply_timeout_s <= 0 or frame_timeout_s <= 0 or busy_sleep_s < 0 or retries < 1:
            raise DeviceError("Pixy2 timeouts must be positive and retries at least 1")
        self.port = port
        self.baud = int(baud)
        self.reply_timeout_s = float(reply_timeout_s)
        self.retries = int(retries)
        self.busy_sleep_s = float(busy_sleep_s)
        self.frame_timeout_s = float(frame_timeout_s)
        self.handshake_s = float(handshake_s)
        self._serial_factory = serial_factory
        self._ser = None
        self.decoder = pixy2_protocol.PacketDecoder(replies=True)
        self.stats = Pixy2Stats()
        self.version: pixy2_protocol.Pixy2Version | None = None
        self.resolution: tuple[int, int] | None = None

    # ------------------------------------------------------------- lifecycle
    def open(self) -> "Pixy2Serial":
        """Open the port and check that a Pixy2 answers (version + resolution)."""
        if self._ser is not None:
            return self
        import serial

        factory = self._serial_factory or serial.Serial
        try:
            # A short read timeout so each read blocks briefly in select(), never spins.
            self._ser = factory(self.port, self.baud, timeout=min(self.reply_timeout_s, 0.02),
                                write_timeout=1.0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._ser = None
            raise _open_error(self.port, exc) from None
        try:
            self.version = self._handshake()
            self.resolution = self.get_resolution()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:
                pass

    def __enter__(self) -> "Pixy2Serial":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def stats_dict(self) -> dict:
        d = dict(self.stats.__dict__)
        d.update(self.decoder.stats.as_dict())
        return d

    # --------------------------------------------------------------- commands
    def get_version(self) -> pixy2_protocol.Pixy2Version:
        return pixy2_protocol.parse_version(self._command(pixy2_protocol.request_version(), pixy2_protocol.TYPE_RESPONSE_VERSION, "getVersion"))

    def get_resolution(self) -> tuple[int, int]:
        return pixy2_protocol.parse_resolution(self._command(pixy2_protocol.request_resolution(), pixy2_protocol.TYPE_RESPONSE_RESOLUTION,
                                                 "getResolution"))

    def get_fps(self) -> int:
        return pixy2_protocol.parse_result(self._command(pixy2_protocol.request_fps(), pixy2_protocol.TYPE_RESPONSE_RESULT, "getFPS"))

    def set_lamp(self, upper: bool, lower: bool = False) -> None:
        code = pixy2_protocol.parse_result(self._command(pixy2_protocol.request_lamp(upper, lower), pixy2_protocol.TYPE_RESPONSE_RESULT,
                                             "setLamp"))
        if code < 0:
            raise ProtocolError(f"Pixy2 on {self.port} refused setLamp: {pixy2_protocol.result_name(code)}")

    def get_blocks(self, sigmap: int = pixy2_protocol.SIGMAP_ALL, max_blocks: int = 0xFF) -> list[Block]:
        """The blocks of the next new frame (an empty list when it shows nothing)."""
        return pixy2_protocol.parse_blocks(self._command(pixy2_protocol.request_blocks(sigmap, max_blocks),
                                             pixy2_protocol.TYPE_RESPONSE_BLOCKS, "getBlocks"))

    # -------------------------------------------------------------- internals
    def _require_open(self):
        if self._ser is None:
            raise DeviceError(f"Pixy2 on {self.port} is not open")
        return self._ser

    def _handshake(self) -> pixy2_protocol.Pixy2Version:
        """Ask for the version until it answers or ``handshake_s`` runs out."""
        deadline = time.monotonic() + self.handshake_s
        while True:
            try:
                return self.get_version()
            except (DeviceError, ProtocolError) as exc:
                # An Arduino that has just reset prints or drops bytes: keep asking.
                last = exc
                if time.monotonic() >= deadline:
                    break
        if self.decoder.stats.packets:
            raise last  # it speaks Pixy2 but refused or stopped: its own message says how
        if self.decoder.stats.packets == 0 and self.stats.bytes_in > 0:
            raise ProtocolError(f"the device on {self.port} does not answer like a Pixy2 "
                                f"({self.stats.bytes_in} bytes in {self.handshake_s:g} s, no valid "
                                f"packet; wrong baud rate or wrong device?)")
        raise DeviceError(f"no Pixy2 reply on {self.port} within {self.handshake_s:g} s "
                          f"(powered? TX/RX crossed? interface set to UART at {self.baud} baud?)")

    def _command(self, request: bytes, reply_type: int, name: str) -> pixy2_protocol.Packet:
        """Send a request until its reply arrives; waits out busy, retries lost replies."""
        ser = self._require_open()
        busy_deadline = None
        lost = bad = 0
        while True:
            self._drain_stale(ser)
            self._write(ser, request)
            pkt, rejected = self._await_reply(ser, reply_type)
            if pkt is None:
                if rejected:
                    bad += 1
                else:
                    self.stats.timeouts += 1
                lost += 1
                if lost < self.retries:
                    continue
                if self.decoder.stats.packets == 0 and self.stats.bytes_in > 0:
                    raise ProtocolError(f"the device on {self.port} does not answer like a Pixy2 "
                                        f"({self.stats.bytes_in} bytes, no valid packet; "
                                        f"wrong baud rate or wrong device?)")
                why = f", {bad} with a bad checksum: noisy line?" if bad else ""
                raise DeviceError(f"Pixy2 on {self.port} did not answer {name} "
                                  f"({self.retries} tries of {self.reply_timeout_s:g} s{why})")
            if pkt.type == reply_type:
                return pkt
            code = pixy2_protocol.parse_error(pkt)
            if code in (pixy2_protocol.Pixy2Result.BUSY, pixy2_protocol.Pixy2Result.PROG_CHANGING, pixy2_protocol.Pixy2Result.BUTTON_OVERRIDE):
                now = time.monotonic()
                if busy_deadline is None:
                    busy_deadline = now + self.frame_timeout_s
                elif now >= busy_deadline:
                    raise DeviceError(f"Pixy2 on {self.port} stayed {pixy2_protocol.result_name(code)} for "
                                      f"{self.frame_timeout_s:g} s on {name}")
                self.stats.busy_retries += 1
                if self.busy_sleep_s:
                    time.sleep(self.busy_sleep_s)
                continue
            hint = " (is the colour connected components program running?)" if name == "getBlocks" else ""
            raise ProtocolError(f"Pixy2 on {self.port} rejected {name}: {pixy2_protocol.result_name(code)}{hint}")

    def _write(self, ser, data: bytes) -> None:
        import serial

        try:
            ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"lost the serial port {self.port}: {exc}") from None
        self.stats.requests += 1
        self.stats.bytes_out += len(data)

    def _read(self, ser, n: int) -> bytes:
        import serial

        try:
            data = ser.read(n)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"lost the serial port {self.port}: {exc}") from None
        self.stats.bytes_in += len(data)
        return data

    def _drain_stale(self, ser) -> None:
        """Decode and drop what arrived unasked (a late reply to an abandoned request)."""
        try:
            waiting = ser.in_waiting
        except (OSError, Exception):
            waiting = 0
        if waiting:
            self.stats.stale += len(self.decoder.feed(self._read(ser, waiting)))
        self.decoder.reset()

    def _await_reply(self, ser, reply_type: int) -> tuple[pixy2_protocol.Packet | None, bool]:
        """The reply (or an error reply), or None after the timeout or a rejected reply.

        The flag says the reply came but was rejected (bad checksum), so the
        caller can ask again at once instead of counting a timeout.
        """
        deadline = time.monotonic() + self.reply_timeout_s
        cs0 = self.decoder.stats.checksum_errors
        while True:
            try:
                waiting = ser.in_waiting
            except Exception:
                waiting = 0
            data = self._read(ser, max(1, waiting))
            if data or self.decoder.pending:
                # Quiet line with bytes held back: a false start, look past it.
                found = self.decoder.feed(data) if data else self.decoder.abandon_partial()
                for pkt in found:
                    if pkt.type == reply_type or pkt.type == pixy2_protocol.TYPE_RESPONSE_ERROR:
                        return pkt, False
                    self.stats.unexpected += 1
                if self.decoder.stats.checksum_errors != cs0 and self.decoder.pending == 0:
                    return None, True
            if time.monotonic() >= deadline:
                self.decoder.reset()
                return None, False
