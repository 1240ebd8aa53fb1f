"""The Pixy2 serial packet protocol as a pure codec: bytes in, packets out.

Written from Charmed Labs' public "Pixy2 Serial Protocol - Packet Reference".
Every packet is ``sync(2) type(1) length(1) [checksum(2)] payload(length)``,
little-endian. Requests to the camera use sync 0xc1ae and carry no checksum;
the camera's replies use sync 0xc1af and a 16-bit checksum that is the sum of
the payload bytes (the header is not covered). Nothing here touches a port, so
the same code serves the serial reader, the Pixy2 stand-in used by the tests
and the firmware engineer's virtual rig.

The decoder never raises on any byte stream: garbage and partial packets are
skipped (counted as resyncs), bad checksums are rejected (counted), replies
whose length cannot belong to their type are rejected (counted as malformed).
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass, field

from ballplate.core.errors import ProtocolError
from ballplate.core.types import Block

SYNC_NO_CHECKSUM = 0xC1AE  # requests (and the rare unchecked reply)
SYNC_CHECKSUM = 0xC1AF  # replies from the camera
_SYNC_NO_CHECKSUM_BYTES = struct.pack("<H", SYNC_NO_CHECKSUM)  # b"\xae\xc1"
_SYNC_CHECKSUM_BYTES = struct.pack("<H", SYNC_CHECKSUM)  # b"\xaf\xc1"

MAX_PAYLOAD = 255  # the length field is one byte

# Packet types (the reference's names).
TYPE_RESPONSE_RESULT = 0x01
TYPE_REQUEST_CHANGE_PROG = 0x02
TYPE_RESPONSE_ERROR = 0x03
TYPE_REQUEST_RESOLUTION = 0x0C
TYPE_RESPONSE_RESOLUTION = 0x0D
TYPE_REQUEST_VERSION = 0x0E
TYPE_RESPONSE_VERSION = 0x0F
TYPE_REQUEST_BRIGHTNESS = 0x10
TYPE_REQUEST_SERVO = 0x12
TYPE_REQUEST_LED = 0x14
TYPE_REQUEST_LAMP = 0x16
TYPE_REQUEST_FPS = 0x18
TYPE_REQUEST_BLOCKS = 0x20
TYPE_RESPONSE_BLOCKS = 0x21

BLOCK_SIZE = 14  # bytes per block in a getBlocks reply
MAX_BLOCKS_PER_PACKET = MAX_PAYLOAD // BLOCK_SIZE  # 18
VERSION_SIZE = 16  # hardware(2) major(1) minor(1) build(2) firmware type(10)
SIGMAP_ALL = 0xFF

_BLOCK = struct.Struct("<HHHHHhBB")  # signature x y width height angle index age
_VERSION = struct.Struct("<HBBH10s")
_RESOLUTION = struct.Struct("<HH")
_RESULT = struct.Struct("<i")


class Pixy2Result(enum.IntEnum):
    """Result and error codes of the reference (carried by result/error replies)."""

    OK = 0
    ERROR = -1  # generic: invalid request, wrong program running, bad argument
    BUSY = -2  # no new data yet (getBlocks before the next frame)
    CHECKSUM_ERROR = -3
    TIMEOUT = -4
    BUTTON_OVERRIDE = -5  # the user is holding the button (teaching)
    PROG_CHANGING = -6


def result_name(code: int) -> str:
    """A readable name for a result code, also for codes the reference does not list."""
    try:
        return Pixy2Result(code).name.lower().replace("_", " ")
    except ValueError:
        return f"unknown code {code}"


@dataclass(frozen=True)
class Packet:
    """One decoded packet; ``checked`` tells whether it carried a checksum."""

    type: int
    payload: bytes
    checked: bool = True


@dataclass(frozen=True)
class Pixy2Version:
    hardware: int
    firmware_major: int
    firmware_minor: int
    firmware_build: int
    firmware_type: str

    def __str__(self) -> str:
        return (f"hardware 0x{self.hardware:04x}, firmware {self.firmware_major}."
                f"{self.firmware_minor}.{self.firmware_build} ({self.firmware_type})")


# --------------------------------------------------------------------- encoding

def encode_packet(ptype: int, payload: bytes = b"", checksum: bool = False) -> bytes:
    """Frame a payload; with ``checksum`` it is a camera-style (0xc1af) reply."""
    payload = bytes(payload)
    if not 0 <= ptype <= 0xFF:
        raise ProtocolError(f"Pixy2 packet type {ptype} does not fit in one byte")
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"Pixy2 payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    if checksum:
        return (_SYNC_CHECKSUM_BYTES + bytes((ptype, len(payload)))
                + struct.pack("<H", sum(payload) & 0xFFFF) + payload)
    return _SYNC_NO_CHECKSUM_BYTES + bytes((ptype, len(payload))) + payload


def encode_request(ptype: int, payload: bytes = b"") -> bytes:
    return encode_packet(ptype, payload, checksum=False)


def encode_response(ptype: int, payload: bytes = b"") -> bytes:
    return encode_packet(ptype, payload, checksum=True)


def _u8(name: str, value: int) -> int:
    if not 0 <= int(value) <= 0xFF:
        raise ProtocolError(f"Pixy2 {name} must be 0..255, got {value}")
    return int(value)


def request_version() -> bytes:
    return encode_request(TYPE_REQUEST_VERSION)


def request_resolution() -> bytes:
    return encode_request(TYPE_REQUEST_RESOLUTION, b"\x00")  # one reserved byte


def request_blocks(sigmap: int = SIGMAP_ALL, max_blocks: int = 0xFF) -> bytes:
    return encode_request(TYPE_REQUEST_BLOCKS, bytes((_u8("sigmap", sigmap),
                                                      _u8("max blocks", max_blocks))))


def request_lamp(upper: bool, lower: bool) -> bytes:
    return encode_request(TYPE_REQUEST_LAMP, bytes((1 if upper else 0, 1 if lower else 0)))


def request_fps() -> bytes:
    return encode_request(TYPE_REQUEST_FPS)


def sigmap_for(signatures) -> int:
    """The getBlocks signature map for signatures 1..7 (None or empty: all)."""
    if not signatures:
        return SIGMAP_ALL
    m = 0
    for s in signatures:
        if not 1 <= int(s) <= 7:
            raise ProtocolError(f"Pixy2 signatures are 1..7, got {s}")
        m |= 1 << (int(s) - 1)
    return m


def _field(name: str, value: float, lo: int, hi: int) -> int:
    f = float(value)
    if not math.isfinite(f):
        raise ProtocolError(f"Pixy2 block {name} is {value}, not a number of pixels")
    v = math.floor(f + 0.5)  # halves up, as the simulated camera rounds
    if not lo <= v <= hi:
        raise ProtocolError(f"Pixy2 block {name} {value} is outside {lo}..{hi}")
    return v


def encode_block(block: Block) -> bytes:
    """14 bytes of one block; float fields are rounded to the camera's whole pixels."""
    return _BLOCK.pack(
        _field("signature", block.signature, 0, 0xFFFF), _field("x", block.x, 0, 0xFFFF),
        _field("y", block.y, 0, 0xFFFF), _field("width", block.width, 0, 0xFFFF),
        _field("height", block.height, 0, 0xFFFF), _field("angle", block.angle, -32768, 32767),
        _field("index", block.index, 0, 0xFF), _field("age", min(int(block.age), 255), 0, 0xFF))


def encode_blocks_response(blocks, max_blocks: int = 0xFF) -> bytes:
    """A complete getBlocks reply, as the camera sends it.

    The camera sends blocks largest first; this keeps the caller's order and
    sends at most ``max_blocks`` and at most the 18 a one-byte length allows.
    An empty list is the reply to a frame with nothing in it.
    """
    kept = list(blocks)[:min(int(max_blocks), MAX_BLOCKS_PER_PACKET)]
    return encode_response(TYPE_RESPONSE_BLOCKS, b"".join(encode_block(b) for b in kept))


def encode_version_response(version: Pixy2Version) -> bytes:
    ftype = version.firmware_type.encode("ascii", "replace")[:9]
    return encode_response(TYPE_RESPONSE_VERSION, _VERSION.pack(
        version.hardware, version.firmware_major, version.firmware_minor,
        version.firmware_build, ftype.ljust(10, b"\x00")))


def encode_resolution_response(width: int, height: int) -> bytes:
    return encode_response(TYPE_RESPONSE_RESOLUTION, _RESOLUTION.pack(width, height))


def encode_result_response(value: int) -> bytes:
    """A result reply: OK/an error code, or a value such as getFPS's frame rate."""
    return encode_response(TYPE_RESPONSE_RESULT, _RESULT.pack(int(value)))


def encode_error_response(code: int) -> bytes:
    return encode_response(TYPE_RESPONSE_ERROR, struct.pack("<b", int(code)))


# ---------------------------------------------------------------------- parsing

def _expect(packet: Packet, ptype: int, name: str) -> None:
    if packet.type != ptype:
        raise ProtocolError(f"expected a Pixy2 {name} reply (type 0x{ptype:02x}), "
                            f"got type 0x{packet.type:02x}")


def parse_blocks(packet: Packet) -> list[Block]:
    _expect(packet, TYPE_RESPONSE_BLOCKS, "blocks")
    p = packet.payload
    if len(p) % BLOCK_SIZE:
        raise ProtocolError(f"Pixy2 blocks reply of {len(p)} bytes is not a multiple of {BLOCK_SIZE}")
    out = []
    for sig, x, y, w, h, angle, index, age in _BLOCK.iter_unpack(p):
        out.append(Block(sig, float(x), float(y), float(w), float(h), float(angle), index, age))
    return out


def parse_version(packet: Packet) -> Pixy2Version:
    _expect(packet, TYPE_RESPONSE_VERSION, "version")
    if len(packet.payload) != VERSION_SIZE:
        raise ProtocolError(f"Pixy2 version reply of {len(packet.payload)} bytes, expected {VERSION_SIZE}")
    hw, major, minor, build, ftype = _VERSION.unpack(packet.payload)
    name = ftype.split(b"\x00", 1)[0].decode("ascii", "replace")
    return Pixy2Version(hw, major, minor, build, name)


def parse_resolution(packet: Packet) -> tuple[int, int]:
    _expect(packet, TYPE_RESPONSE_RESOLUTION, "resolution")
    if len(packet.payload) != _RESOLUTION.size:
        raise ProtocolError(f"Pixy2 resolution reply of {len(packet.payload)} bytes, expected 4")
    return _RESOLUTION.unpack(packet.payload)


def parse_result(packet: Packet) -> int:
    _expect(packet, TYPE_RESPONSE_RESULT, "result")
    if len(packet.payload) != _RESULT.size:
        raise ProtocolError(f"Pixy2 result reply of {len(packet.payload)} bytes, expected 4")
    return _RESULT.unpack(packet.payload)[0]


def parse_error(packet: Packet) -> int:
    _expect(packet, TYPE_RESPONSE_ERROR, "error")
    if not packet.payload:
        raise ProtocolError("Pixy2 error reply without an error code")
    return struct.unpack("<b", packet.payload[:1])[0]


def _reply_length_ok(ptype: int, length: int) -> bool:
    """Whether a reply of this type may have this payload length (shape check)."""
    if ptype == TYPE_RESPONSE_BLOCKS:
        return length % BLOCK_SIZE == 0
    if ptype == TYPE_RESPONSE_RESOLUTION:
        return length == _RESOLUTION.size
    if ptype == TYPE_RESPONSE_VERSION:
        return length == VERSION_SIZE
    if ptype == TYPE_RESPONSE_RESULT:
        return length == _RESULT.size
    if ptype == TYPE_RESPONSE_ERROR:
        return 1 <= length <= 4
    return False  # a type the camera's serial interface never sends in this program


# --------------------------------------------------------------------- decoding

@dataclass
class DecoderStats:
    packets: int = 0  # accepted packets
    checksum_errors: int = 0  # rejected for a checksum mismatch
    malformed: int = 0  # rejected headers (unknown type, impossible length)
    resyncs: int = 0  # times the decoder had to hunt for the next sync word
    garbage_bytes: int = 0  # bytes thrown away while hunting

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class PacketDecoder:
    """Incremental decoder: ``feed(bytes) -> [Packet]``; it never raises.

    ``replies=True`` (the host side) accepts only checksummed camera replies of
    the known types with a plausible length, so that a stray sync word in
    garbage is rejected as early as possible. ``replies=False`` (the camera
    side, used by the stand-in) accepts requests of any type, with or without a
    checksum, so the stand-in can answer an unknown request with an error.
    After any rejection it resumes one byte after the rejected sync word, so a
    real packet hidden behind a false start is still found.
    """

    replies: bool = True
    stats: DecoderStats = field(default_factory=DecoderStats)

    def __post_init__(self) -> None:
        self._buf = bytearray()
        self._hunting = False  # inside a run of garbage (count one resync per run)

    @property
    def pending(self) -> int:
        """Bytes held back, waiting for the rest of a packet."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial packet (e.g. after a timeout)."""
        if self._buf:
            self._discard(len(self._buf))
        self._hunting = False

    def abandon_partial(self) -> list[Packet]:
        """Treat the held-back partial packet as a false start and rescan past it.

        A stray sync word with a plausible header would otherwise sit waiting
        for bytes that never come while the real reply is already buffered
        behind it; the reader calls this when the line has gone quiet.
        """
        if not self._buf:
            return []
        self._discard(1)
        return self.feed(b"")

    def feed(self, data: bytes) -> list[Packet]:
        self._buf += data
        out: list[Packet] = []
        while True:
            pkt = self._next()
            if pkt is None:
                return out
            out.append(pkt)

    def _discard(self, n: int) -> None:
        if n <= 0:
            return
        if not self._hunting:
            self.stats.resyncs += 1
            self._hunting = True
        self.stats.garbage_bytes += n
        del self._buf[:n]

    def _find_sync(self) -> int:
        """Index of the first sync word, or -1 (a lone trailing sync low byte is kept)."""
        buf = self._buf
        i = buf.find(_SYNC_CHECKSUM_BYTES)
        if not self.replies:
            j = buf.find(_SYNC_NO_CHECKSUM_BYTES)
            if j >= 0 and (i < 0 or j < i):
                i = j
        return i

    def _next(self) -> Packet | None:
        buf = self._buf
        while True:
            i = self._find_sync()
            if i < 0:
                keep = 1 if buf and buf[-1] in (0xAF, 0xAE) else 0
                self._discard(len(buf) - keep)
                return None
            self._discard(i)
            checked = buf[0] == 0xAF
            header = 6 if checked else 4
            if len(buf) < 4:
                return None
            ptype, length = buf[2], buf[3]
            if self.replies and not _reply_length_ok(ptype, length):
                self.stats.malformed += 1
                self._discard(1)
                continue
            if len(buf) < header + length:
                return None
            payload = bytes(buf[header:header + length])
            if checked:
                expected = buf[4] | (buf[5] << 8)
                if (sum(payload) & 0xFFFF) != expected:
                    self.stats.checksum_errors += 1
                    self._discard(1)
                    continue
            del buf[:header + length]
            self._hunting = False
            self.stats.packets += 1
            return Packet(ptype, payload, checked)
