"""The one protocol table: generated header current, codec round trips, documentation complete."""

import importlib.util
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.core.errors import ProtocolError
from ballplate.link import protocol_table
from ballplate.link.framing import FrameDecoder, cobs_decode, cobs_encode, crc32, encode_frame
from ballplate.link.messages import pack, unpack

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("protocol_codegen", ROOT / "scripts" / "protocol_codegen.py")
codegen = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(codegen)
RANGES = {k: ((-(1 << (8 * s - 1)), (1 << (8 * s - 1)) - 1) if signed else (0, (1 << (8 * s)) - 1))
          for k, (s, signed, _) in protocol_table.FIELD_TYPES.items()}


def test_committed_header_is_the_generated_one():
    committed = (ROOT / "firmware" / "core" / "protocol_gen.h").read_text(encoding="ascii")
    assert committed == codegen.generate(), "run: python scripts/protocol_codegen.py"


def test_header_carries_version_and_hash():
    text = codegen.generate()
    assert f"PROTOCOL_VERSION = {protocol_table.PROTOCOL_VERSION};" in text
    assert f"TABLE_HASH = 0x{protocol_table.TABLE_HASH:08x}UL;" in text


def test_table_hash_changes_with_the_table(monkeypatch):
    import dataclasses
    import zlib

    before = protocol_table.canonical_text()
    assert zlib.crc32(before.encode("ascii")) == protocol_table.TABLE_HASH
    m = protocol_table.BY_NAME["SET_TARGETS"]
    retyped = dataclasses.replace(m, fields=(dataclasses.replace(m.fields[0], type="i16"),))
    changes = [("PROTOCOL_VERSION", protocol_table.PROTOCOL_VERSION + 1),
               ("MESSAGES", tuple(retyped if x is m else x for x in protocol_table.MESSAGES)),
               ("CODES", protocol_table.CODES[:-1]),
               ("CONSTANTS", tuple((k, v + 1) for k, v in protocol_table.CONSTANTS))]
    for name, value in changes:
        with monkeypatch.context() as mp:
            mp.setattr(protocol_table, name, value)
            assert protocol_table.canonical_text() != before, name
    assert protocol_table.canonical_text() == before


def test_crc_is_crc32_iso_hdlc():
    assert crc32(b"123456789") == 0xCBF43926
    assert crc32(b"") == 0
    assert crc32(bytes(range(256))) == 0x29058C73  # the firmware's unit test uses the same value


def test_a_frame_carries_its_crc32_little_endian():
    frame = encode_frame(7, 0x08, bytes(12))
    body = cobs_decode(frame[:-1])
    assert body[:2] == b"\x07\x08" and len(body) == 2 + 12 + 4
    assert int.from_bytes(body[-4:], "little") == crc32(body[:-4])


def test_a_flipped_bit_anywhere_in_a_frame_body_is_a_crc_error_not_a_frame():
    # every single-bit flip of seq, msg, payload or CRC, re-encoded so COBS and the length stay valid
    good = encode_frame(42, 0x08, bytes([1, 2, 3, 0, 250, 17, 0, 9]))
    body = cobs_decode(good[:-1])
    dec = FrameDecoder()
    assert [(f.seq, f.msg, f.payload) for f in dec.feed(good)] == [(42, 0x08, bytes([1, 2, 3, 0, 250, 17, 0, 9]))]
    for i in range(len(body)):
        for bit in range(8):
            bad = bytearray(body)
            bad[i] ^= 1 << bit
            assert dec.feed(cobs_encode(bytes(bad)) + b"\x00") == [], (i, bit)
    assert dec.stats.crc_errors == len(body) * 8
    assert dec.stats.frame_errors == 0 and dec.stats.frames == 1


@given(st.binary(max_size=400))
def test_cobs_round_trip(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


def _values(draw, fields):
    out = {}
    for f in fields:
        lo, hi = RANGES[f.type]
        ints = st.integers(lo, hi)
        out[f.name] = draw(ints) if f.count == 1 else draw(st.lists(ints, min_size=f.count,
                                                                    max_size=f.count))
    return out


@st.composite
def messages(draw):
    m = draw(st.sampled_from(protocol_table.MESSAGES))
    values = _values(draw, m.fields)
    if m.tail:
        n = draw(st.integers(0, m.tail_max))
        values["items"] = [_values(draw, m.tail) for _ in range(n)]
    return m, values


@settings(max_examples=300)
@given(messages(), st.integers(0, 255))
def test_every_message_round_trips_through_a_frame(mv, seq):
    m, values = mv
    msg_id, payload = pack(m.name, **dict(values))
    assert len(payload) <= m.max_size
    frames = FrameDecoder().feed(encode_frame(seq, msg_id, payload))
    assert len(frames) == 1 and frames[0].seq == seq
    got_m, got = unpack(frames[0].msg, frames[0].payload)
    assert got_m is m and got == values


def test_pack_rejects_bad_fields():
    with pytest.raises(ProtocolError, match="missing field"):
        pack("SET_TARGETS")
    with pytest.raises(ProtocolError, match="expected 3 values"):
        pack("SET_TARGETS", steps=[1, 2])
    with pytest.raises(ProtocolError, match="out of range"):
        pack("ENABLE", on=300)
    with pytest.raises(ProtocolError, match="unknown message"):
        pack("NOPE")


def test_unpack_refuses_wrong_lengths():
    msg_id, payload = pack("SET_TARGETS", steps=[1, 2, 3])
    assert unpack(msg_id, payload[:-1]) is None
    assert unpack(msg_id, payload + b"\x00") is None
    assert unpack(0x7F, b"") is None
    blocks_id = protocol_table.BY_NAME["BLOCKS"].id
    assert unpack(blocks_id, bytes(6 + 13)) is None
    assert unpack(blocks_id, bytes(6 + 14 * 9)) is None


def test_protocol_md_documents_every_message_state_and_code():
    doc = (ROOT / "firmware" / "PROTOCOL.md").read_text(encoding="utf-8")
    for m in protocol_table.MESSAGES:
        assert f"`{m.name}`" in doc, m.name
    for _, name, _ in protocol_table.STATES + protocol_table.CODES:
        assert f"`{name}`" in doc, name
    assert codegen.splice_markdown(doc) == doc, "run: python scripts/protocol_codegen.py"


def test_a_line_opened_between_frames_keeps_the_first_one():
    """The open falls between two frames more often than inside one: the first bytes then make a whole good
    frame, which a resync keeps (in one read or several), counting it as a frame."""
    first, second = encode_frame(1, 0x08, bytes(range(1, 13))), encode_frame(2, 0x08, bytes(12))
    for reads in ([first + second], [first[:4], first[4:] + second]):
        synced = FrameDecoder()
        synced.resync()
        frames = [f for chunk in reads for f in synced.feed(chunk)]
        assert [f.seq for f in frames] == [1, 2]
        assert synced.stats.frames == 2 and synced.stats.frame_errors == synced.stats.crc_errors == 0


@pytest.mark.parametrize("cut", [1, 3, 6, 9])
def test_a_line_opened_mid_frame_drops_the_tail_without_an_error_and_keeps_the_counts(cut):
    """Opening a port flushes its input, which can cut a frame the board was sending: after ``resync`` the
    bytes up to the next delimiter are that frame's tail, not a bad frame; a decoder that was not told
    counts it, and a resync keeps what was counted before."""
    first, second = encode_frame(1, 0x08, bytes(range(1, 13))), encode_frame(2, 0x08, bytes(12))
    stream = first[cut:] + second + second
    plain = FrameDecoder()
    assert len(plain.feed(stream)) == 2 and plain.stats.frame_errors + plain.stats.crc_errors == 1
    synced = FrameDecoder()
    synced.feed(b"\x01\x02\x00")  # a bad frame before: counted
    synced.resync()
    frames = synced.feed(stream[:2]) + synced.feed(stream[2:])  # the tail arrives in two reads
    assert [f.seq for f in frames] == [2, 2]
    assert synced.stats.frame_errors == 1 and synced.stats.crc_errors == 0 and synced.stats.frames == 2
