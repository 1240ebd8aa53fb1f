"""The serial link to the firmware: handshake, acknowledged commands, telemetry, reconnection.

One reader thread decodes everything the firmware sends: answers wake the command
that waits for them, STATUS and EVENT update the latest state, BLOCKS go to a queue
for the block source. Commands are retransmitted with the same sequence number when
their answer is late (the firmware answers a repeat without redoing it). If the port
fails (a USB hiccup) the reader reopens it by path, identifies again and calls the
``on_reconnect`` hooks; meanwhile fire-and-forget sends are counted as dropped instead
of raising, so the control loop keeps its rhythm.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from ballplate import __version__
from ballplate.core.errors import DeviceError, ProtocolError, RigStoppedError
from ballplate.link import protocol_table
from ballplate.link.framing import FrameDecoder, encode_frame
from ballplate.link.messages import pack, unpack
from ballplate.link.portlock import PortLock

ANSWERS = {protocol_table.BY_NAME["IDENTIFY"].id: protocol_table.BY_NAME["IDENTIFY_REPLY"].id,
           protocol_table.BY_NAME["PING"].id: protocol_table.BY_NAME["PONG"].id}
ACK_ID = protocol_table.BY_NAME["ACK"].id
CLAMPED = protocol_table.BY_CODE_NAME["CLAMPED"]


@dataclass
class LinkStats:
    """Counters since open(); rtt_s holds the last answer round trips (s)."""

    frames_out: int = 0
    frames_in: int = 0
    bytes_out: int = 0
    bytes_in: int = 0
    crc_errors: int = 0
    frame_errors: int = 0
    unknown_frames: int = 0
    retransmits: int = 0
    timeouts: int = 0
    dropped_sends: int = 0  # fire-and-forget sends while the port was down
    reconnects: int = 0
    telemetry_gaps: int = 0  # firmware frames lost, from gaps in its sequence numbers
    duplicates: int = 0  # firmware frames received twice (ignored)
    status_frames: int = 0
    block_frames: int = 0
    nacks: int = 0  # answers with an error code (CLAMPED excluded)
    clamped: int = 0
    rtt_s: collections.deque = field(default_factory=lambda: collections.deque(maxlen=2000))

    def as_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "rtt_s"}
        if self.rtt_s:
            r = sorted(self.rtt_s)
            d["rtt_median_ms"] = 1000 * r[len(r) // 2]
            d["rtt_p99_ms"] = 1000 * r[min(len(r) - 1, int(0.99 * len(r)))]
        return d


class _Pending:
    __slots__ = ("msg", "event", "reply", "t_sent")

    def __init__(self, msg: int):
        self.msg = msg
        self.event = threading.Event()
        self.reply: tuple[str, dict] | None = None
        self.t_sent = 0.0


class FirmwareLink:
    """A connection to the ballplate firmware on ``port`` (a path such as /dev/ttyACM0)."""

    def __init__(self, port: str, baudrate: int = 115200, timeout: float = 0.05, retries: int = 3,
                 identify_timeout: float = 5.0, reconnect: bool = True, serial_factory=None):
        self.port = port
        self.baudrate = baudrate
        self.timeout = timeout
        self.retries = retries
        self.identify_timeout = identify_timeout
        self.reconnect = reconnect
        self._factory = serial_factory
        self._port_lock = PortLock(port)  # held from open() to close(), across reconnects
        self.stats = LinkStats()
        self.identity: dict | None = None
        self.status: dict | None = None
        self.state: int | None = None
        self.events: collections.deque = collections.deque(maxlen=256)
        self.blocks: collections.deque = collections.deque(maxlen=64)
        self.blocks_cv = threading.Condition()
        self.on_reconnect: list[Callable[["FirmwareLink"], None]] = []
        self.on_event: list[Callable[[dict], None]] = []
        self._ser = None
        self._seq = 0
        self._pending: dict[int, _Pending] = {}
        self._plock = threading.Lock()
        self._wlock = threading.Lock()
        self._connected = threading.Event()
        self._closing = threading.Event()
        self._reader: threading.Thread | None = None
        self._decoder = FrameDecoder()
        self._fw_seq: int | None = None
        self.last_write = 0.0  # time.monotonic() of the last frame written
        # the firmware's received-frame counter (STATUS rx_frames, unwrapped) and how many
        # frames the host had sent when that STATUS arrived: the loss toward the firmware
        self._fw_rx_raw: int | None = None
        self._fw_rx_total = 0
        self._sent_at_status = 0

    # ------------------------------------------------------------ open/close
    def _open_port(self):
        import serial  # pyserial

        factory = self._factory or serial.Serial
        # exclusive: a process that ignores our lock file (a terminal program) cannot open it meanwhile
        extra = {} if self._factory else {"exclusive": True}
        try:
            ser = factory(self.port, self.baudrate, timeout=0.01, write_timeout=0.2, **extra)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"cannot open {self.port}: {exc}") from None
        try:
            ser.reset_input_buffer()
        except Exception:
            pass
        return ser

    def open(self) -> "FirmwareLink":
        """Take the port's lock, open it and identify the firmware; a busy port is refused naming its user."""
        self._port_lock.acquire()
        try:
            self._ser = self._open_port()
        except BaseException:
            self._port_lock.release()
            raise
        self._decoder.resync()  # the input flush on opening may have cut a frame in two
        self._connected.set()
        self._closing.clear()
        self._reader = threading.Thread(target=self._read_loop, name="firmware-link", daemon=True)
        self._reader.start()
        try:
            self.identify()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        self._closing.set()
        self._lost_port()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=1.0)
        with self._plock:
            for p in self._pending.values():
                p.event.set()
            self._pending.clear()
        self._port_lock.release()

    def __enter__(self) -> "FirmwareLink":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    # ------------------------------------------------------------ writing
    def _next_seq(self) -> int:
        with self._plock:
            s = self._seq
            self._seq = (self._seq + 1) & 0xFF
            return s

    def _write(self, data: bytes) -> bool:
        with self._wlock:
            ser = self._ser
            if ser is None or not self._connected.is_set():
                return False
            try:
                ser.write(data)
            except Exception:  # SerialException, OSError, SerialTimeoutException
                self._lost_port()
                return False
            self.stats.frames_out += 1
            self.stats.bytes_out += len(data)
            self.last_write = time.monotonic()
        return True

    def send_nowait(self, name: str, **fields) -> int | None:
        """Send a command without waiting (SET_TARGETS); its ACK is counted when it comes.

        Returns the sequence number, or None if the port is down right now.
        """
        msg_id, payload = pack(name, **fields)
        seq = self._next_seq()
        p = _Pending(msg_id)
        p.t_sent = time.perf_counter()
        with self._plock:
            self._pending[seq] = p
            while len(self._pending) > 64:  # answers that never came: forget the oldest
                if not self._pending.pop(next(iter(self._pending))).event.is_set():
                    self.stats.timeouts += 1
        if not self._write(encode_frame(seq, msg_id, payload)):
            with self._plock:
                self._pending.pop(seq, None)
            self.stats.dropped_sends += 1
            return None
        return seq

    def request(self, name: str, *, ok_codes: tuple[int, ...] = (0,), timeout: float | None = None,
                retries: int | None = None, deadline: float | None = None, **fields) -> dict:
        """Send a command and wait for its answer, retransmitting with the same seq.

        Tries ``retries`` times, ``timeout`` apart; with ``deadline`` (s) it keeps
        retransmitting every ``timeout`` until that much time has passed instead, so a
        noisy line costs setup time, not the run (at 5 % byte corruption one try in
        three gets through). Returns the answer's fields (ACK: req_seq, req_msg, code).
        An ACK whose code is not in ``ok_codes`` raises DeviceError naming the code.
        """
        msg_id, payload = pack(name, **fields)
        timeout = self.timeout if timeout is None else timeout
        retries = self.retries if retries is None else retries
        seq = self._next_seq()
        frame = encode_frame(seq, msg_id, payload)
        p = _Pending(msg_id)
        with self._plock:
            self._pending[seq] = p
        end = time.monotonic() + deadline if deadline is not None else None
        try:
            attempt = 0
            while True:
                if attempt:
                    self.stats.retransmits += 1
                attempt += 1
                p.t_sent = time.perf_counter()
                if not self._write(frame):
                    self._connected.wait(timeout)
                elif p.event.wait(timeout) and p.reply is not None:
                    break
                if (end is None and attempt >= retries) or (end is not None and time.monotonic() >= end):
                    self.stats.timeouts += 1
                    if end is not None:
                        raise DeviceError(f"{self.port}: no answer to {name} within {deadline:.1f} s "
                                          f"({attempt} tries)")
                    raise DeviceError(f"{self.port}: no answer to {name} after {retries} tries "
                                      f"({timeout * 1000:.0f} ms each)")
        finally:
            with self._plock:
                self._pending.pop(seq, None)
        rname, values = p.reply
        if rname == "ACK" and values["code"] not in ok_codes:
            code = values["code"]
            # a firmware in HOLD (its watchdog, ESTOP) stopped the rig itself: a refusal of that kind says so
            held = protocol_table.CODE_NAMES.get(code) == "IN_HOLD"
            raise (RigStoppedError if held else DeviceError)(
                f"firmware refused {name}: {protocol_table.CODE_NAMES.get(code, code)} "
                f"({protocol_table.CODE_TEXT.get(code, 'unknown code')})")
        return values

    def identify(self) -> dict:
        """Handshake: the firmware must speak our protocol version and table.

        One IDENTIFY (one seq) is resent every 50 ms and an answer to any copy counts, so a
        late answer is not thrown away and a noisy line costs tries, not the start: at 5 %
        byte corruption both ways few exchanges get through whole. Between half-second rounds
        the decoder is asked whether a protocol v1 firmware is talking.
        """
        end = time.monotonic() + self.identify_timeout
        reply = None
        while reply is None:
            try:
                left = max(0.05, end - time.monotonic())
                reply = self.request("IDENTIFY", timeout=0.05, deadline=min(0.5, left))
            except DeviceError:
                if self._decoder.stats.v1_frames >= 2:
                    raise ProtocolError(
                        f"{self.port}: the firmware speaks protocol v1 (CRC-16 frames); ballplate "
                        f"{__version__} needs protocol v{protocol_table.PROTOCOL_VERSION}: flash firmware/ballplate_fw "
                        "from this ballplate version (docs/guides/firmware.md)") from None
                if time.monotonic() > end:
                    raise DeviceError(
                        f"{self.port}: no answer to IDENTIFY within {self.identify_timeout:.1f} s: "
                        f"is the ballplate firmware flashed and the baud rate {self.baudrate}?") from None
        if reply["protocol_version"] != protocol_table.PROTOCOL_VERSION or reply["table_hash"] != protocol_table.TABLE_HASH:
            raise ProtocolError(
                f"{self.port}: firmware speaks protocol v{reply['protocol_version']} (table "
                f"0x{reply['table_hash']:08x}); ballplate {__version__} needs protocol "
                f"v{protocol_table.PROTOCOL_VERSION} (table 0x{protocol_table.TABLE_HASH:08x}): flash firmware/ballplate_fw "
                "from this ballplate version (docs/guides/firmware.md)")
        self.identity = reply
        self.state = reply["state"]
        return reply

    def ping(self) -> float:
        """Round trip time (s) of one PING."""
        t0 = time.perf_counter()
        self.request("PING", token=int(t0 * 1e6) & 0xFFFFFFFF)
        return time.perf_counter() - t0

    # ------------------------------------------------------------ reading
    def _lost_port(self) -> None:
        self._connected.clear()
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:
                pass

    def _read_loop(self) -> None:
        while not self._closing.is_set():
            ser = self._ser
            if ser is None or not self._connected.is_set():
                if not self.reconnect:
                    return
                self._try_reconnect()
                continue
            try:
                data = ser.read(max(1, ser.in_waiting))
            except Exception:  # the port vanished
                self._lost_port()
                continue
            if data:
                self.stats.bytes_in += len(data)
                for f in self._decoder.feed(data):
                    self._dispatch(f)
                d = self._decoder.stats
                self.stats.crc_errors, self.stats.frame_errors = d.crc_errors, d.frame_errors

    def _try_reconnect(self) -> None:
        time.sleep(0.05)
        if self._closing.is_set():
            return
        try:
            ser = self._open_port()
        except DeviceError:
            return
        self._decoder.resync()  # a frame cut by the unplugging; the error counts so far stay
        self._fw_seq = None
        self._fw_rx_raw = None  # a new session may have restarted the firmware's counters
        self._ser = ser
        self._connected.set()
        self.stats.reconnects += 1
        threading.Thread(target=self._after_reconnect, name="firmware-reconnect", daemon=True).start()

    def _after_reconnect(self) -> None:
        try:
            self.identify()
            for hook in list(self.on_reconnect):
                hook(self)
        except Exception as exc:  # keep the loop alive; the next failure retries
            self.events.append({"host_t": time.monotonic(), "error": str(exc)})

    def _dispatch(self, f) -> None:
        got = unpack(f.msg, f.payload)
        if got is None:
            self.stats.unknown_frames += 1
            return
        m, values = got
        self.stats.frames_in += 1
        if self._fw_seq is not None:
            ahead = (f.seq - self._fw_seq) & 0xFF
            if ahead == 0 or ahead > 128:  # a frame seen already (duplicated on the line)
                self.stats.duplicates += 1
                return
            self.stats.telemetry_gaps += ahead - 1
        self._fw_seq = f.seq
        now = time.perf_counter()
        if m.name in ("ACK", "IDENTIFY_REPLY", "PONG"):
            with self._plock:
                p = self._pending.get(values["req_seq"])
            if p is None:
                return
            expected = ANSWERS.get(p.msg, ACK_ID)
            if m.id != expected or (m.id == ACK_ID and values["req_msg"] != p.msg):
                return
            if m.name == "ACK":
                code = values["code"]
                if code == CLAMPED:
                    self.stats.clamped += 1
                elif code != 0:
                    self.stats.nacks += 1
            if not p.event.is_set():
                self.stats.rtt_s.append(now - p.t_sent)
                p.reply = (m.name, values)
                p.event.set()
        elif m.name == "STATUS":
            self.stats.status_frames += 1
            rx = values["rx_frames"]
            if self._fw_rx_raw is not None:
                self._fw_rx_total += (rx - self._fw_rx_raw) & 0xFFFF
            self._fw_rx_raw = rx
            self._sent_at_status = self.stats.frames_out
            values["host_t"] = now  # time.perf_counter() when it arrived: the drive's positions are placed by it
            self.status = values
            self.state = values["state"]
        elif m.name == "EVENT":
            values["host_t"] = now
            self.state = values["state"]
            self.events.append(values)
            for hook in list(self.on_event):
                hook(values)
        elif m.name == "BLOCKS":
            self.stats.block_frames += 1
            values["host_t"] = now
            with self.blocks_cv:
                self.blocks.append(values)
                self.blocks_cv.notify_all()

    def health_counters(self) -> dict:
        """Cumulative counts for the loop's health monitor (both directions of the line).

        ``sent``: frames the host wrote; ``fw_received``: frames the firmware took as
        valid, by its STATUS, and ``sent_at_status``: what the host had written when that
        STATUS arrived; ``received``: frames the host decoded; ``lost``: firmware frames
        that never arrived (gaps in their sequence numbers).
        """
        return {"sent": self.stats.frames_out, "fw_received": self._fw_rx_total,
                "sent_at_status": self._sent_at_status, "received": self.stats.frames_in,
                "lost": self.stats.telemetry_gaps}

    # ------------------------------------------------------------ helpers
    def wait_status(self, predicate: Callable[[dict], bool], timeout: float,
                    keepalive_s: float = 0.0) -> dict:
        """Wait until a STATUS satisfies ``predicate``; DeviceError on timeout.

        With ``keepalive_s`` > 0 it pings that often while waiting, so a long wait
        (levelling the plate) never looks like a silent host to the firmware's
        250 ms watchdog; without, a wait for the watchdog itself works.
        """
        end = time.monotonic() + timeout
        next_ping = time.monotonic() + keepalive_s
        while time.monotonic() < end:
            s = self.status
            if s is not None and predicate(s):
                return s
            if keepalive_s and time.monotonic() >= next_ping:
                self.send_nowait("PING", token=0)
                next_ping = time.monotonic() + keepalive_s
            time.sleep(0.005)
        raise DeviceError(f"{self.port}: firmware status did not reach the expected state "
                          f"within {timeout:.1f} s (state {self.state_name})")

    @property
    def state_name(self) -> str:
        return protocol_table.STATE_NAMES.get(self.state, "unknown") if self.state is not None else "unknown"
