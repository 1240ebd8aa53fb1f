"""The host framing and message packing at their edges (found by mutation testing): the v1 CRC-16,
COBS blocks of 254 bytes, the largest frame, exact error counts, a bounded buffer, packing errors
that name the message."""

import pytest

from ballplate.core.errors import ProtocolError
from ballplate.link import protocol_table
from ballplate.link.framing import (CRC_BYTES, MAX_FRAME, FrameDecoder, cobs_decode, cobs_encode,
                                    crc16_ccitt_false, encode_frame)
from ballplate.link.messages import pack, unpack

pytestmark = pytest.mark.exact


def test_the_v1_crc_is_crc16_ccitt_false():
    assert crc16_ccitt_false(b"123456789") == 0x29B1  # the catalogue check value
    assert crc16_ccitt_false(b"") == 0xFFFF
    assert crc16_ccitt_false(bytes(range(256))) == 0x3FBD


@pytest.mark.parametrize("n", [253, 254, 255, 508, 509, 600])
def test_cobs_closes_a_block_after_254_non_zero_bytes(n):
    data = bytes(1 + i % 255 for i in range(n))
    enc = cobs_encode(data)
    assert 0 not in enc and len(enc) == n + 1 + n // 254
    assert enc[0] == (0xFF if n >= 254 else n + 1)
    assert cobs_decode(enc) == data
    with_zeros = data[:254] + b"\x00" + data[254:]
    assert cobs_decode(cobs_encode(with_zeros)) == with_zeros


def test_the_largest_frame_goes_through_and_one_byte_more_is_refused():
    payload = bytes(range(1, MAX_FRAME - 2 - CRC_BYTES + 1))
    frame = encode_frame(9, 0x08, payload)
    dec = FrameDecoder()
    assert [(f.seq, f.payload) for f in dec.feed(frame)] == [(9, payload)]
    with pytest.raises(ValueError, match=f"frame of {MAX_FRAME + 1} bytes exceeds {MAX_FRAME}"):
        encode_frame(9, 0x08, payload + b"\x01")


def test_counts_are_exact_bytes_frames_and_errors():
    dec = FrameDecoder()
    good = encode_frame(1, 0x08, b"abc")
    dec.feed(good + good)
    dec.feed(good[:3])
    dec.feed(good[3:])
    assert dec.stats.frames == 3 and dec.stats.bytes_in == 3 * len(good)
    dec.feed(b"\x05\x01\x00")  # decodes to too short a body
    dec.feed(b"\x01" * 500 + b"\x00")  # longer than any frame
    assert dec.stats.frame_errors == 2 and dec.stats.crc_errors == 0


def test_junk_without_a_delimiter_never_grows_the_buffer_past_a_frame():
    dec = FrameDecoder()
    dec.feed(b"\x07" * 10_000)
    assert len(dec._buf) <= MAX_FRAME + 2
    assert dec.feed(b"\x00" + encode_frame(3, 0x08, b"x"))[0].seq == 3
    assert dec.stats.frame_errors == 1


def _v1(seq, msg, payload):
    body = bytes([seq, msg]) + payload
    return cobs_encode(body + crc16_ccitt_false(body).to_bytes(2, "little")) + b"\x00"


def test_a_v1_frame_is_counted_as_such_and_only_a_v1_frame():
    dec = FrameDecoder()
    dec.feed(_v1(4, 0x81, bytes(10)) + _v1(5, 0x81, bytes(12)))
    assert dec.stats.crc_errors == 2 and dec.stats.v1_frames == 2
    bad = bytearray(cobs_decode(_v1(6, 0x81, bytes(10))[:-1]))
    bad[-1] ^= 0x40  # a corrupted v1 frame is no evidence of a v1 firmware
    dec.feed(cobs_encode(bytes(bad)) + b"\x00")
    assert dec.stats.crc_errors == 3 and dec.stats.v1_frames == 2


def test_a_tail_message_packs_without_items_and_refuses_too_many():
    blocks = protocol_table.BY_NAME["BLOCKS"]
    msg_id, payload = pack("BLOCKS", frame=3, t_us=7)
    assert msg_id == blocks.id and len(payload) == blocks.fixed_size
    assert unpack(msg_id, payload)[1] == {"frame": 3, "t_us": 7, "items": []}
    item = {f.name: 1 for f in blocks.tail}
    with pytest.raises(ProtocolError, match=f"BLOCKS: at most {blocks.tail_max} items, got {blocks.tail_max + 1}"):
        pack("BLOCKS", frame=3, t_us=7, items=[item] * (blocks.tail_max + 1))


def test_packing_errors_name_the_message_and_the_field():
    with pytest.raises(ProtocolError, match=r"^SET_TARGETS\.steps: expected 3 values, got 2$"):
        pack("SET_TARGETS", steps=[1, 2])
    blocks = protocol_table.BY_NAME["BLOCKS"]
    item = {f.name: 1 for f in blocks.tail[1:]}
    with pytest.raises(ProtocolError, match=rf"^BLOCKS: missing field '{blocks.tail[0].name}'$"):
        pack("BLOCKS", frame=3, t_us=7, items=[item])


def test_exactly_the_most_items_a_message_holds_pack_and_unpack():
    blocks = protocol_table.BY_NAME["BLOCKS"]
    items = [{f.name: i + 1 for f in blocks.tail} for i in range(blocks.tail_max)]
    msg_id, payload = pack("BLOCKS", frame=3, t_us=7, items=items)
    assert len(payload) == blocks.fixed_size + blocks.tail_max * blocks.tail_size
    assert unpack(msg_id, payload)[1]["items"] == items
