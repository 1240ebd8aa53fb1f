"""Fuzzing the Pixy2 decoder: no byte stream raises, no corrupted packet is accepted."""

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ballplate.core.types import Block
from ballplate.sources import pixy2_protocol

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

blocks_st = st.builds(
    Block, st.integers(1, 7), st.integers(0, 315), st.integers(0, 207), st.integers(1, 316),
    st.integers(1, 208), st.integers(-180, 180), st.integers(0, 255), st.integers(0, 255))

reply_st = st.one_of(
    st.lists(blocks_st, max_size=4).map(pixy2_protocol.encode_blocks_response),
    st.tuples(st.integers(1, 400), st.integers(1, 300)).map(lambda wh: pixy2_protocol.encode_resolution_response(*wh)),
    st.integers(-2**31, 2**31 - 1).map(pixy2_protocol.encode_result_response),
    st.integers(-6, -1).map(pixy2_protocol.encode_error_response),
    st.builds(pixy2_protocol.Pixy2Version, st.integers(0, 0xFFFF), st.integers(0, 255), st.integers(0, 255),
              st.integers(0, 0xFFFF), st.sampled_from(["general", "x", ""])).map(pixy2_protocol.encode_version_response),
)

no_sync_garbage = st.binary(max_size=12).map(lambda b: b.replace(b"\xaf", b"\x00"))


def _decode_in_chunks(data: bytes, cuts: list[int]):
    d = pixy2_protocol.PacketDecoder()
    out, last = [], 0
    for c in sorted(set(min(c, len(data)) for c in cuts)) + [len(data)]:
        out += d.feed(data[last:c])
        last = c
    return d, out


def _shape_ok(pkt: pixy2_protocol.Packet) -> bool:
    parse = {pixy2_protocol.TYPE_RESPONSE_BLOCKS: pixy2_protocol.parse_blocks, pixy2_protocol.TYPE_RESPONSE_RESOLUTION: pixy2_protocol.parse_resolution,
             pixy2_protocol.TYPE_RESPONSE_VERSION: pixy2_protocol.parse_version, pixy2_protocol.TYPE_RESPONSE_RESULT: pixy2_protocol.parse_result,
             pixy2_protocol.TYPE_RESPONSE_ERROR: pixy2_protocol.parse_error}[pkt.type]
    parse(pkt)  # raises ProtocolError (failing the test) if the decoder let a bad shape through
    return True


@FUZZ
@given(st.binary(max_size=600), st.lists(st.integers(0, 600), max_size=8))
def test_random_bytes_never_raise_and_yield_only_real_packets(data, cuts):
    d, out = _decode_in_chunks(data, cuts)
    for pkt in out:
        assert _shape_ok(pkt)
        assert pixy2_protocol.encode_response(pkt.type, pkt.payload) in data  # present verbatim, checksum and all
    s = d.stats
    assert s.packets == len(out)
    assert s.garbage_bytes + d.pending + sum(6 + len(p.payload) for p in out) == len(data)


@FUZZ
@given(st.lists(st.tuples(no_sync_garbage, reply_st), min_size=1, max_size=6),
       st.lists(st.integers(0, 400), max_size=10))
def test_valid_replies_among_garbage_are_all_recovered_in_order(items, cuts):
    stream = b"".join(g + r for g, r in items)
    _, out = _decode_in_chunks(stream, cuts)
    assert [pixy2_protocol.encode_response(p.type, p.payload) for p in out] == [r for _, r in items]


@FUZZ
@given(st.lists(reply_st, min_size=1, max_size=5), st.data())
def test_a_corrupted_byte_loses_that_packet_only(replies, data):
    """A flipped sync, checksum or payload byte: that reply is dropped, the others survive.

    (The type and length bytes are not covered by the reference's checksum; the
    shape checks and the reader's request/reply matching guard those.)
    """
    victim = data.draw(st.integers(0, len(replies) - 1))
    raw = bytearray(replies[victim])
    positions = [0, 1, 4, 5] + list(range(6, len(raw)))
    pos = data.draw(st.sampled_from(positions))
    raw[pos] ^= data.draw(st.integers(1, 255))
    stream = b"".join(bytes(raw) if i == victim else r for i, r in enumerate(replies))
    cuts = data.draw(st.lists(st.integers(0, len(stream)), max_size=6))
    _, out = _decode_in_chunks(stream, cuts)
    got = [pixy2_protocol.encode_response(p.type, p.payload) for p in out]
    assert got == [r for i, r in enumerate(replies) if i != victim]


@FUZZ
@given(st.lists(reply_st, min_size=1, max_size=5),
       st.lists(st.tuples(st.integers(0, 10**6), st.sampled_from(["flip", "insert", "delete"]),
                          st.integers(0, 255)), min_size=1, max_size=8),
       st.lists(st.integers(0, 500), max_size=6))
def test_mutated_streams_never_raise_and_never_invent_packets(replies, mutations, cuts):
    b = bytearray(b"".join(replies))
    for where, kind, value in mutations:
        i = where % (len(b) + 1)
        if kind == "insert":
            b.insert(i, value)
        elif kind == "delete" and i < len(b):
            del b[i]
        elif i < len(b):
            b[i] ^= value or 1
    data = bytes(b)
    _, out = _decode_in_chunks(data, cuts)
    for pkt in out:
        assert _shape_ok(pkt)
        assert pixy2_protocol.encode_response(pkt.type, pkt.payload) in data
