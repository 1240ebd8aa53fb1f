"""The Pixy2 codec against byte vectors worked out by hand from the packet reference."""

import pytest

from ballplate.core.errors import ProtocolError
from ballplate.core.types import Block
from ballplate.sources import pixy2_protocol

H = bytes.fromhex


# ---------------------------------------------------------------- requests
@pytest.mark.parametrize("encoded, expected", [
    (pixy2_protocol.request_version(), "ae c1 0e 00"),
    (pixy2_protocol.request_resolution(), "ae c1 0c 01 00"),
    (pixy2_protocol.request_blocks(0x01, 1), "ae c1 20 02 01 01"),
    (pixy2_protocol.request_blocks(), "ae c1 20 02 ff ff"),
    (pixy2_protocol.request_lamp(True, False), "ae c1 16 02 01 00"),
    (pixy2_protocol.request_lamp(False, True), "ae c1 16 02 00 01"),
    (pixy2_protocol.request_fps(), "ae c1 18 00"),
])
def test_requests_match_the_reference_layout(encoded, expected):
    assert encoded == H(expected)


def test_sigmap_sets_one_bit_per_signature():
    assert pixy2_protocol.sigmap_for([1]) == 0x01
    assert pixy2_protocol.sigmap_for([1, 5]) == 0x11
    assert pixy2_protocol.sigmap_for([7]) == 0x40
    assert pixy2_protocol.sigmap_for(None) == 0xFF
    with pytest.raises(ProtocolError):
        pixy2_protocol.sigmap_for([8])
    with pytest.raises(ProtocolError):
        pixy2_protocol.request_blocks(0x100, 1)


# ----------------------------------------------------------------- replies
ONE_BLOCK = "af c1 21 0e c7 00  01 00 64 00 32 00 14 00 12 00 00 00 07 03"


def test_blocks_reply_vector():
    # sig 1, x 100, y 50, w 20, h 18, angle 0, index 7, age 3; checksum 1+100+50+20+18+7+3 = 199
    b = Block(1, 100, 50, 20, 18, 0, 7, 3)
    assert pixy2_protocol.encode_blocks_response([b]) == H(ONE_BLOCK)
    (pkt,) = pixy2_protocol.PacketDecoder().feed(H(ONE_BLOCK))
    assert pkt == pixy2_protocol.Packet(pixy2_protocol.TYPE_RESPONSE_BLOCKS, H(ONE_BLOCK)[6:], True)
    assert pixy2_protocol.parse_blocks(pkt) == [b]


def test_negative_angle_is_twos_complement():
    b = Block(10, 1, 2, 3, 4, -90, 0, 0)  # a colour code at -90 deg: 0xffa6
    raw = pixy2_protocol.encode_block(b)
    assert raw == H("0a 00 01 00 02 00 03 00 04 00 a6 ff 00 00")
    (pkt,) = pixy2_protocol.PacketDecoder().feed(pixy2_protocol.encode_blocks_response([b]))
    assert pixy2_protocol.parse_blocks(pkt)[0].angle == -90.0


def test_resolution_fps_error_and_version_vectors():
    res = H("af c1 0d 04 0d 01 3c 01 d0 00")  # 316 = 0x013c, 208 = 0xd0; sum 0x10d
    assert pixy2_protocol.encode_resolution_response(316, 208) == res
    fps = H("af c1 01 04 3c 00 3c 00 00 00")  # result 60
    assert pixy2_protocol.encode_result_response(60) == fps
    busy = H("af c1 03 01 fe 00 fe")  # error -2 (busy)
    assert pixy2_protocol.encode_error_response(pixy2_protocol.Pixy2Result.BUSY) == busy
    d = pixy2_protocol.PacketDecoder()
    r, f, e = d.feed(res + fps + busy)
    assert pixy2_protocol.parse_resolution(r) == (316, 208)
    assert pixy2_protocol.parse_result(f) == 60
    assert pixy2_protocol.parse_error(e) == pixy2_protocol.Pixy2Result.BUSY
    v = pixy2_protocol.Pixy2Version(0x2222, 3, 0, 14, "general")
    raw = pixy2_protocol.encode_version_response(v)
    assert raw[:4] == H("af c1 0f 10") and len(raw) == 6 + 16
    assert raw[6:] == H("22 22 03 00 0e 00") + b"general\x00\x00\x00"
    (pkt,) = pixy2_protocol.PacketDecoder().feed(raw)
    assert pixy2_protocol.parse_version(pkt) == v


def test_result_reply_carries_negative_codes():
    (pkt,) = pixy2_protocol.PacketDecoder().feed(pixy2_protocol.encode_result_response(pixy2_protocol.Pixy2Result.BUTTON_OVERRIDE))
    assert pixy2_protocol.parse_result(pkt) == -5
    assert pixy2_protocol.result_name(-2) == "busy"
    assert "unknown" in pixy2_protocol.result_name(-99)


def test_empty_frame_is_an_empty_blocks_reply():
    raw = pixy2_protocol.encode_blocks_response([])
    assert raw == H("af c1 21 00 00 00")
    (pkt,) = pixy2_protocol.PacketDecoder().feed(raw)
    assert pixy2_protocol.parse_blocks(pkt) == []


def test_blocks_reply_respects_max_blocks_and_the_one_byte_length():
    many = [Block(1, i, i, 2, 2) for i in range(30)]
    assert len(pixy2_protocol.parse_blocks(pixy2_protocol.PacketDecoder().feed(pixy2_protocol.encode_blocks_response(many, 3))[0])) == 3
    full = pixy2_protocol.PacketDecoder().feed(pixy2_protocol.encode_blocks_response(many))[0]
    assert len(pixy2_protocol.parse_blocks(full)) == pixy2_protocol.MAX_BLOCKS_PER_PACKET == 18


def test_block_fields_out_of_range_are_rejected():
    with pytest.raises(ProtocolError, match="x"):
        pixy2_protocol.encode_block(Block(1, -3, 10, 5, 5))
    with pytest.raises(ProtocolError, match="index"):
        pixy2_protocol.encode_block(Block(1, 3, 10, 5, 5, 0, 300, 0))
    assert pixy2_protocol.encode_block(Block(1, 3.6, 10.4, 5, 5, 0, 0, 999))[-1] == 255  # age saturates
    with pytest.raises(ProtocolError, match="not a number"):
        pixy2_protocol.encode_block(Block(1, float("nan"), 10, 5, 5))
    assert pixy2_protocol.encode_block(Block(1, 2.5, 3.5, 5, 5))[2:6] == H("03 00 04 00")  # halves round up


def test_parsers_reject_wrong_types_and_sizes():
    with pytest.raises(ProtocolError, match="blocks"):
        pixy2_protocol.parse_blocks(pixy2_protocol.Packet(pixy2_protocol.TYPE_RESPONSE_RESULT, b"\0" * 4))
    with pytest.raises(ProtocolError, match="multiple"):
        pixy2_protocol.parse_blocks(pixy2_protocol.Packet(pixy2_protocol.TYPE_RESPONSE_BLOCKS, b"\0" * 15))
    with pytest.raises(ProtocolError):
        pixy2_protocol.parse_error(pixy2_protocol.Packet(pixy2_protocol.TYPE_RESPONSE_ERROR, b""))
    with pytest.raises(ProtocolError):
        pixy2_protocol.encode_packet(0x21, b"\0" * 256, checksum=True)


# ----------------------------------------------------------------- decoder
def test_byte_at_a_time_gives_the_same_packet():
    d = pixy2_protocol.PacketDecoder()
    out = []
    for byte in H(ONE_BLOCK):
        out += d.feed(bytes([byte]))
    assert len(out) == 1 and d.pending == 0
    assert d.stats.packets == 1 and d.stats.resyncs == 0 and d.stats.garbage_bytes == 0


def test_garbage_before_and_between_packets_is_skipped_and_counted():
    fps = pixy2_protocol.encode_result_response(61)
    d = pixy2_protocol.PacketDecoder()
    out = d.feed(b"hello\r\n" + fps + b"\x00\xff\xaf" + fps)
    assert [pixy2_protocol.parse_result(p) for p in out] == [61, 61]
    assert d.stats.resyncs == 2 and d.stats.garbage_bytes == 10


def test_bad_checksum_is_rejected_counted_and_the_next_packet_survives():
    bad = bytearray(H(ONE_BLOCK))
    bad[10] ^= 0x01  # x changes by one: the sum no longer matches
    d = pixy2_protocol.PacketDecoder()
    out = d.feed(bytes(bad) + pixy2_protocol.encode_result_response(7))
    assert [p.type for p in out] == [pixy2_protocol.TYPE_RESPONSE_RESULT]
    assert d.stats.checksum_errors == 1


def test_a_false_sync_does_not_hide_the_real_packet():
    # A stray "af c1" with a plausible header (blocks, length 14) that never completes
    # correctly, immediately followed by a real reply: the real one must be found.
    fake = H("af c1 21 0e 00 00")
    d = pixy2_protocol.PacketDecoder()
    real = pixy2_protocol.encode_blocks_response([Block(2, 10, 20, 30, 40)])
    out = d.feed(fake + real + pixy2_protocol.encode_result_response(1))
    assert out[0].type == pixy2_protocol.TYPE_RESPONSE_BLOCKS and pixy2_protocol.parse_blocks(out[0])[0].signature == 2
    assert d.stats.checksum_errors >= 1


def test_impossible_headers_are_rejected_at_once():
    d = pixy2_protocol.PacketDecoder()
    # unknown type 0x55, then a resolution reply claiming 9 bytes: both malformed, no waiting
    assert d.feed(H("af c1 55 02 00 00") + H("af c1 0d 09 00 00")) == []
    assert d.stats.malformed == 2 and d.pending == 0


def test_partial_packet_waits_then_completes():
    raw = pixy2_protocol.encode_resolution_response(316, 208)
    d = pixy2_protocol.PacketDecoder()
    assert d.feed(raw[:5]) == [] and d.pending == 5
    (pkt,) = d.feed(raw[5:])
    assert pixy2_protocol.parse_resolution(pkt) == (316, 208)


def test_reset_drops_a_partial_packet():
    raw = pixy2_protocol.encode_resolution_response(316, 208)
    d = pixy2_protocol.PacketDecoder()
    d.feed(raw[:7])
    d.reset()
    assert d.pending == 0 and d.feed(raw[7:]) == []


def test_host_side_ignores_unchecked_packets_camera_side_reads_requests():
    req = pixy2_protocol.request_blocks(1, 4)
    assert pixy2_protocol.PacketDecoder(replies=True).feed(req) == []
    (pkt,) = pixy2_protocol.PacketDecoder(replies=False).feed(b"\x00" + req + pixy2_protocol.request_version())[:1]
    assert pkt == pixy2_protocol.Packet(pixy2_protocol.TYPE_REQUEST_BLOCKS, b"\x01\x04", checked=False)


def test_abandoning_a_false_start_finds_the_reply_behind_it():
    # "af c1 21 0e" claims 14 payload bytes; only the shorter real reply follows.
    d = pixy2_protocol.PacketDecoder()
    real = pixy2_protocol.encode_resolution_response(316, 208)
    assert d.feed(H("af c1 21 0e") + real) == [] and d.pending == 14
    (pkt,) = d.abandon_partial()
    assert pixy2_protocol.parse_resolution(pkt) == (316, 208) and d.pending == 0
    assert d.abandon_partial() == []
