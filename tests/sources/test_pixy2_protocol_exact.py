"""The Pixy2 codec at its edges: exact bytes, range limits, error texts and decoder counters.

Every vector here is worked out by hand from the packet reference as the module's docstrings
give it: ``sync(2) type(1) length(1) [checksum(2)] payload``, little-endian; requests use sync
0xc1ae (bytes ``ae c1``) and no checksum, replies 0xc1af (``af c1``) and the 16-bit sum of the
payload. Everything is computed inside the test bodies (a value built at collection time would
be built before a mutant is switched on, and would hide it).
"""

import pytest

from ballplate.core.errors import ProtocolError
from ballplate.core.types import Block
from ballplate.sources import pixy2_protocol

pytestmark = pytest.mark.exact

H = bytes.fromhex


def _message(exc_info) -> str:
    return str(exc_info.value)


# ------------------------------------------------------------------ requests
def test_each_request_builder_gives_the_reference_bytes():
    assert pixy2_protocol.request_version() == H("ae c1 0e 00")  # getVersion: type 14, no payload
    assert pixy2_protocol.request_resolution() == H("ae c1 0c 01 00")  # getResolution: one reserved byte
    assert pixy2_protocol.request_fps() == H("ae c1 18 00")  # getFPS: type 24, no payload
    assert pixy2_protocol.request_blocks() == H("ae c1 20 02 ff ff")  # all signatures, as many as fit


@pytest.mark.parametrize("upper, lower, payload", [
    (False, False, "00 00"), (True, False, "01 00"), (False, True, "00 01"), (True, True, "01 01")])
def test_lamp_request_carries_one_byte_per_lamp(upper, lower, payload):
    assert pixy2_protocol.request_lamp(upper, lower) == H("ae c1 16 02 " + payload)


def test_blocks_request_takes_every_byte_value_and_names_the_bad_argument():
    assert pixy2_protocol.request_blocks(0, 0) == H("ae c1 20 02 00 00")
    assert pixy2_protocol.request_blocks(0xFF, 0xFF) == H("ae c1 20 02 ff ff")
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.request_blocks(-1, 1)
    assert _message(e) == "Pixy2 sigmap must be 0..255, got -1"
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.request_blocks(1, 256)
    assert _message(e) == "Pixy2 max blocks must be 0..255, got 256"


def test_a_bad_signature_is_named_in_the_error():
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.sigmap_for([3, 8])
    assert _message(e) == "Pixy2 signatures are 1..7, got 8"
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.sigmap_for([0])
    assert _message(e) == "Pixy2 signatures are 1..7, got 0"


# ----------------------------------------------------------- packet framing
def test_packet_defaults_are_an_empty_unchecked_request():
    assert pixy2_protocol.encode_packet(0x0E) == H("ae c1 0e 00")
    assert pixy2_protocol.encode_request(0x0E) == H("ae c1 0e 00")
    assert pixy2_protocol.encode_response(0x21) == H("af c1 21 00 00 00")  # checksum of nothing is 0


def test_packet_type_is_any_one_byte_value():
    assert pixy2_protocol.encode_packet(0x00) == H("ae c1 00 00")
    assert pixy2_protocol.encode_packet(0xFF, b"\x07") == H("ae c1 ff 01 07")
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.encode_packet(0x100)
    assert _message(e) == "Pixy2 packet type 256 does not fit in one byte"
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.encode_packet(-1)
    assert _message(e) == "Pixy2 packet type -1 does not fit in one byte"


def test_a_full_255_byte_payload_and_its_checksum_above_0x7fff():
    # 255 bytes of 0xff sum to 255 * 255 = 65025 = 0xfe01, sent low byte first
    raw = pixy2_protocol.encode_packet(0x21, b"\xff" * 255, checksum=True)
    assert raw[:6] == H("af c1 21 ff 01 fe") and raw[6:] == b"\xff" * 255
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.encode_packet(0x21, b"\x00" * 256)
    assert _message(e) == "Pixy2 payload of 256 bytes exceeds 255"


# ------------------------------------------------------------------- blocks
def test_an_all_zero_block_is_fourteen_zero_bytes():
    assert pixy2_protocol.encode_block(Block(0, 0, 0, 0, 0, 0, 0, 0)) == bytes(14)


def test_every_block_field_at_its_largest_value():
    raw = pixy2_protocol.encode_block(Block(0xFFFF, 0xFFFF, 0xFFFF, 0xFFFF, 0xFFFF, 32767, 255, 255))
    assert raw == H("ff ff ff ff ff ff ff ff ff ff ff 7f ff ff")
    assert pixy2_protocol.encode_block(Block(1, 0, 0, 0, 0, -32768))[10:12] == H("00 80")


@pytest.mark.parametrize("kwargs, text", [
    ({"signature": 65536}, "Pixy2 block signature 65536 is outside 0..65535"),
    ({"x": 65536}, "Pixy2 block x 65536 is outside 0..65535"),
    ({"y": 65536}, "Pixy2 block y 65536 is outside 0..65535"),
    ({"width": 65536}, "Pixy2 block width 65536 is outside 0..65535"),
    ({"height": 65536}, "Pixy2 block height 65536 is outside 0..65535"),
    ({"width": -1}, "Pixy2 block width -1 is outside 0..65535"),
    ({"angle": 32768}, "Pixy2 block angle 32768 is outside -32768..32767"),
    ({"angle": -32769}, "Pixy2 block angle -32769 is outside -32768..32767"),
    ({"index": 256}, "Pixy2 block index 256 is outside 0..255"),
    ({"age": -1}, "Pixy2 block age -1 is outside 0..255"),
])
def test_a_block_field_just_out_of_range_is_a_protocol_error_that_names_it(kwargs, text):
    fields = {"signature": 1, "x": 10, "y": 20, "width": 3, "height": 4}
    fields.update(kwargs)
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.encode_block(Block(**fields))
    assert _message(e) == text


def test_a_non_finite_field_is_named_in_the_error():
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.encode_block(Block(1, 5, float("inf"), 3, 4))
    assert _message(e) == "Pixy2 block y is inf, not a number of pixels"


# ------------------------------------------------------------------ version
def test_version_firmware_type_is_cut_to_nine_characters_and_a_terminator():
    raw = pixy2_protocol.encode_version_response(pixy2_protocol.Pixy2Version(0x2222, 3, 0, 14, "abcdefghij"))
    assert raw[6:12] == H("22 22 03 00 0e 00")
    assert raw[12:] == b"abcdefghi\x00"
    assert len(raw) == 6 + 16


def test_version_firmware_type_outside_ascii_becomes_a_question_mark():
    raw = pixy2_protocol.encode_version_response(pixy2_protocol.Pixy2Version(1, 2, 3, 4, "g\u00e9n"))
    # sum: 1 + 2 + 3 + 4 + ord("g") 103 + ord("?") 63 + ord("n") 110 = 286 = 0x011e
    assert raw == H("af c1 0f 10 1e 01 01 00 02 03 04 00") + b"g?n" + bytes(7)


def test_version_reply_with_a_non_ascii_byte_still_parses():
    payload = H("01 00 02 03 04 00") + b"g\xe9n" + bytes(7)
    v = pixy2_protocol.parse_version(pixy2_protocol.Packet(pixy2_protocol.TYPE_RESPONSE_VERSION, payload))
    assert v == pixy2_protocol.Pixy2Version(1, 2, 3, 4, "g\ufffdn")


# ---------------------------------------------------------- parser messages
@pytest.mark.parametrize("parse, name, ptype", [
    (pixy2_protocol.parse_blocks, "blocks", 0x21), (pixy2_protocol.parse_version, "version", 0x0F),
    (pixy2_protocol.parse_resolution, "resolution", 0x0D), (pixy2_protocol.parse_result, "result", 0x01),
    (pixy2_protocol.parse_error, "error", 0x03)])
def test_a_parser_given_another_type_names_both(parse, name, ptype):
    wrong = 0x0D if ptype != 0x0D else 0x01
    with pytest.raises(ProtocolError) as e:
        parse(pixy2_protocol.Packet(wrong, b"\x00\x00\x00\x00"))
    assert _message(e) == f"expected a Pixy2 {name} reply (type 0x{ptype:02x}), got type 0x{wrong:02x}"


def test_parsers_report_the_wrong_size():
    cases = [(pixy2_protocol.parse_version, pixy2_protocol.TYPE_RESPONSE_VERSION, 15, "Pixy2 version reply of 15 bytes, expected 16"),
             (pixy2_protocol.parse_resolution, pixy2_protocol.TYPE_RESPONSE_RESOLUTION, 5,
              "Pixy2 resolution reply of 5 bytes, expected 4"),
             (pixy2_protocol.parse_result, pixy2_protocol.TYPE_RESPONSE_RESULT, 3, "Pixy2 result reply of 3 bytes, expected 4")]
    for parse, ptype, n, text in cases:
        with pytest.raises(ProtocolError) as e:
            parse(pixy2_protocol.Packet(ptype, bytes(n)))
        assert _message(e) == text
    with pytest.raises(ProtocolError) as e:
        pixy2_protocol.parse_error(pixy2_protocol.Packet(pixy2_protocol.TYPE_RESPONSE_ERROR, b""))
    assert _message(e) == "Pixy2 error reply without an error code"


def test_error_reply_longer_than_one_byte_reads_its_first_byte():
    assert pixy2_protocol.parse_error(pixy2_protocol.Packet(pixy2_protocol.TYPE_RESPONSE_ERROR, b"\xfe\x00")) == -2
    # the decoder accepts error replies of 1..4 bytes and no longer
    four = pixy2_protocol.encode_response(pixy2_protocol.TYPE_RESPONSE_ERROR, b"\xfb\x00\x00\x00")
    five = pixy2_protocol.encode_response(pixy2_protocol.TYPE_RESPONSE_ERROR, b"\xfb\x00\x00\x00\x00")
    d = pixy2_protocol.PacketDecoder()
    (pkt,) = d.feed(four)
    assert pixy2_protocol.parse_error(pkt) == -5
    assert d.feed(five) == [] and d.stats.malformed == 1


@pytest.mark.parametrize("code, name", [
    (0, "ok"), (-3, "checksum error"), (-5, "button override"), (-6, "prog changing"),
    (-99, "unknown code -99"), (7, "unknown code 7")])
def test_result_names(code, name):
    assert pixy2_protocol.result_name(code) == name


# ------------------------------------------------------------------ decoder
def test_stats_count_every_packet_and_every_checksum_error():
    bad = bytearray(pixy2_protocol.encode_result_response(5))
    bad[6] ^= 0x01
    d = pixy2_protocol.PacketDecoder()
    out = d.feed(pixy2_protocol.encode_result_response(1) + bytes(bad) + pixy2_protocol.encode_result_response(2)
                 + bytes(bad) + pixy2_protocol.encode_result_response(3))
    assert [pixy2_protocol.parse_result(p) for p in out] == [1, 2, 3]
    # each bad packet: its first byte dropped at the checksum, the other 9 while hunting
    assert d.stats.as_dict() == {"packets": 3, "checksum_errors": 2, "malformed": 0,
                                 "resyncs": 2, "garbage_bytes": 20}


def test_one_garbage_run_split_over_two_feeds_is_one_resync():
    d = pixy2_protocol.PacketDecoder()
    assert d.feed(b"ab") == [] and d.feed(b"cd") == []
    assert d.stats.resyncs == 1 and d.stats.garbage_bytes == 4 and d.pending == 0


def test_garbage_after_a_reset_is_a_new_resync():
    d = pixy2_protocol.PacketDecoder()
    d.feed(pixy2_protocol.encode_resolution_response(316, 208)[:5])
    assert d.stats.resyncs == 0 and d.pending == 5
    d.reset()
    assert d.stats.resyncs == 1 and d.stats.garbage_bytes == 5
    d.feed(b"xyz")
    assert d.stats.resyncs == 2 and d.stats.garbage_bytes == 8


def test_a_trailing_sync_low_byte_is_kept_alone():
    d = pixy2_protocol.PacketDecoder()
    assert d.feed(b"xy\xaf") == [] and d.pending == 1 and d.stats.garbage_bytes == 2
    d = pixy2_protocol.PacketDecoder()
    assert d.feed(b"\x00\xae") == [] and d.pending == 1
    # a lone kept byte given up: only that byte is dropped, nothing new is scanned
    assert d.abandon_partial() == []
    assert d.pending == 0 and d.stats.garbage_bytes == 2 and d.stats.resyncs == 1


def test_a_request_split_after_its_first_byte_is_found():
    d = pixy2_protocol.PacketDecoder(replies=False)
    assert d.feed(b"zz\xae") == [] and d.pending == 1
    assert d.feed(b"\xc1\x18\x00") == [pixy2_protocol.Packet(pixy2_protocol.TYPE_REQUEST_FPS, b"", checked=False)]


def test_camera_side_reads_a_bare_four_byte_request_at_once():
    d = pixy2_protocol.PacketDecoder(replies=False)
    assert d.feed(pixy2_protocol.request_version()) == [pixy2_protocol.Packet(pixy2_protocol.TYPE_REQUEST_VERSION, b"", checked=False)]
    assert d.pending == 0 and d.stats.garbage_bytes == 0


def test_camera_side_reads_checked_packets_and_keeps_the_order():
    checked = pixy2_protocol.encode_packet(pixy2_protocol.TYPE_REQUEST_VERSION, b"", checksum=True)
    assert checked == H("af c1 0e 00 00 00")
    d = pixy2_protocol.PacketDecoder(replies=False)
    assert d.feed(checked) == [pixy2_protocol.Packet(pixy2_protocol.TYPE_REQUEST_VERSION, b"", checked=True)]
    d = pixy2_protocol.PacketDecoder(replies=False)
    out = d.feed(checked + pixy2_protocol.request_fps())
    assert out == [pixy2_protocol.Packet(pixy2_protocol.TYPE_REQUEST_VERSION, b"", True),
                   pixy2_protocol.Packet(pixy2_protocol.TYPE_REQUEST_FPS, b"", False)]
    assert d.stats.garbage_bytes == 0


def test_a_four_byte_header_is_judged_as_soon_as_it_is_complete():
    d = pixy2_protocol.PacketDecoder()
    assert d.feed(H("af c1 55")) == [] and d.pending == 3 and d.stats.malformed == 0
    assert d.feed(H("02")) == [] and d.stats.malformed == 1 and d.pending == 0
