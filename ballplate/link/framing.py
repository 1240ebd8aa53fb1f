"""Frames on the wire: CRC-16/CCITT-FALSE, COBS, and a streaming decoder that resynchronises.

A frame is ``COBS(seq, msg, payload, crc16 little-endian) + 0x00``. The decoder
takes arbitrary chunks of bytes; a bad frame (wrong CRC, bad COBS, too short or
too long) is counted and dropped, and decoding restarts at the next 0x00, so one
corrupted byte costs at most one frame.
"""

from __future__ import annotations

from dataclasses import dataclass

from ballplate.link.protocol_table import CONST

MAX_FRAME = CONST["MAX_FRAME"]  # unencoded bytes: seq + msg + payload + crc


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, MSB first, no final xor (check 0x29B1)."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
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
    if len(body) + 2 > MAX_FRAME:
        raise ValueError(f"frame of {len(body) + 2} bytes exceeds {MAX_FRAME}")
    crc = crc16_ccitt_false(body)
    return cobs_encode(body + bytes([crc & 0xFF, crc >> 8])) + b"\x00"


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


class FrameDecoder:
    """Feed bytes, get whole frames; errors are counted, never raised."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[Frame]:
        frames: list[Frame] = []
        self.stats.bytes_in += len(data)
        start = 0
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

    def _finish(self) -> Frame | None:
        raw, overflow = bytes(self._buf), self._overflow
        self._buf.clear()
        self._overflow = False
        if overflow:
            self.stats.frame_errors += 1
            return None
        if not raw:
            return None  # back-to-back delimiters: idle line, not an error
        body = cobs_decode(raw)
        if body is None or len(body) < 4 or len(body) > MAX_FRAME:
            self.stats.frame_errors += 1
            return None
        crc = body[-2] | (body[-1] << 8)
        if crc16_ccitt_false(body[:-2]) != crc:
            self.stats.crc_errors += 1
            return None
        self.stats.frames += 1
        return Frame(body[0], body[1], body[2:-2])
