"""Frames on the wire: CRC-32, COBS, and a streaming decoder that resynchronises.

A frame is ``COBS(seq, msg, payload, crc32 little-endian) + 0x00``. The decoder
takes arbitrary chunks of bytes; a bad frame (wrong CRC, bad COBS, too short or
too long) is counted and dropped, and decoding restarts at the next 0x00, so one
corrupted byte costs at most one frame (two when it hits a delimiter).

The CRC is zlib's CRC-32 (IEEE 802.3): a corrupted frame passes it with
probability 2^-32, where CRC-16 let a few in ten million through at 5 % byte
corruption (``benchmarks/bench_frame_check.py``).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

from ballplate.link.protocol_table import CONST

MAX_FRAME = CONST["MAX_FRAME"]  # unencoded bytes: seq + msg + payload + crc32
CRC_BYTES = 4


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC (zlib's): reflected poly 0xEDB88320, init and final xor 0xFFFFFFFF (check 0xCBF43926)."""
    return zlib.crc32(data) & 0xFFFFFFFF


def crc16_ccitt_false(data: bytes) -> int:
    """Protocol v1's check (poly 0x1021, init 0xFFFF, check 0x29B1): only to recognise an old firmware."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result has no 0x00."""
    out = bytearray([0])
    code_pos, code = 0, 1
    for b in data:
        if b == 0:
            out[code_pos] = code
            code_pos, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_pos] = code
                code_pos, code = len(out), 1
                out.append(0)
    out[code_pos] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Inverse of :func:`cobs_encode`; None when ``data`` is not valid COBS."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            return None
        end = i + code
        if end > n:
            return None
        block = data[i + 1:end]
        if 0 in block:
            return None
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(seq: int, msg: int, payload: bytes) -> bytes:
    body = bytes([seq & 0xFF, msg & 0xFF]) + payload
    if len(body) + CRC_BYTES > MAX_FRAME:
        raise ValueError(f"frame of {len(body) + CRC_BYTES} bytes exceeds {MAX_FRAME}")
    return cobs_encode(body + crc32(body).to_bytes(CRC_BYTES, "little")) + b"\x00"


@dataclass(frozen=True)
class Frame:
    seq: int
    msg: int
    payload: bytes


@dataclass
class DecoderStats:
    frames: int = 0
    crc_errors: int = 0
    frame_errors: int = 0  # bad COBS, too short, too long
    bytes_in: int = 0
    v1_frames: int = 0  # failed the CRC-32 but carry a good CRC-16: a protocol v1 firmware


class FrameDecoder:
    """Feed bytes, get whole frames; errors are counted, never raised."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self._syncing = False
        self.stats = DecoderStats()

    def resync(self) -> None:
        """The line was (re)opened mid-stream: the bytes up to the next delimiter may be the tail of a frame
        sent before anyone listened. They are kept if they make a whole good frame (the open fell between
        two) and otherwise dropped without counting an error; the counts so far are kept."""
        self._buf.clear()
        self._overflow = False
        self._syncing = True

    def feed(self, data: bytes) -> list[Frame]:
        frames: list[Frame] = []
        self.stats.bytes_in += len(data)
        start = 0
        if self._syncing:
            end = data.find(b"\x00")
            self._append(data if end < 0 else data[:end])
            if end < 0:
                return frames
            self._syncing = False
            frame = self._finish(quiet=True)
            if frame is not None:
                frames.append(frame)
            start = end + 1
        while True:
            end = data.find(b"\x00", start)
            if end < 0:
                self._append(data[start:])
                return frames
            self._append(data[start:end])
            frame = self._finish()
            if frame is not None:
                frames.append(frame)
            start = end + 1

    def _append(self, chunk: bytes) -> None:
        if self._overflow:
            return
        if len(self._buf) + len(chunk) > MAX_FRAME + 2:
            self._overflow = True
            self._buf.clear()
            return
        self._buf += chunk

    def _finish(self, quiet: bool = False) -> Frame | None:
        """The frame the buffer holds, or None; its errors counted unless ``quiet`` (the piece before the first
        delimiter after a resync, which may be a cut frame's tail)."""
        raw, overflow = bytes(self._buf), self._overflow
        self._buf.clear()
        self._overflow = False
        frame, error = (None, "frame_errors") if overflow else _parse(raw)
        if frame is not None:
            self.stats.frames += 1
        elif error is not None and not quiet:
            setattr(self.stats, error, getattr(self.stats, error) + 1)
            if error == "crc_errors" and _is_v1(raw):
                self.stats.v1_frames += 1
        return frame


def _parse(raw: bytes) -> tuple[Frame | None, str | None]:
    """(frame, None) for a good frame, (None, the stats field its error counts in), (None, None) for nothing."""
    if not raw:
        return None, None  # back-to-back delimiters: idle line, not an error
    body = cobs_decode(raw)
    if body is None or len(body) < 2 + CRC_BYTES or len(body) > MAX_FRAME:
        return None, "frame_errors"
    if crc32(body[:-CRC_BYTES]) != int.from_bytes(body[-CRC_BYTES:], "little"):
        return None, "crc_errors"
    return Frame(body[0], body[1], body[2:-CRC_BYTES]), None


def _is_v1(raw: bytes) -> bool:
    """A frame that fails the CRC-32 but carries a good CRC-16: a protocol v1 firmware."""
    body = cobs_decode(raw)
    return body is not None and crc16_ccitt_false(body[:-2]) == int.from_bytes(body[-2:], "little")
