"""Fuzz of the host's frame decoder: >= 100,000 valid, mutated and random frames, and a noisy line.

Every valid frame must come through, no corrupted frame may be accepted as a
message (good CRC, known id, right length), and the decoder must resynchronise at the
next delimiter. On the noisy line 5 % of the bytes (delimiters included) are replaced
and 1 % dropped or doubled, so several bytes of a frame and whole frame boundaries are
hit. The firmware's decoder gets the same treatment in C++ (firmware/tests/test_fuzz.cpp,
run by tests/firmware/test_firmware_build.py; benchmarks/bench_frame_check.py at 100 M frames).
"""

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.link import protocol_table
from ballplate.link.framing import FrameDecoder, encode_frame
from ballplate.link.messages import unpack

MSGS = [m for m in protocol_table.MESSAGES]


def _valid(rng: random.Random):
    m = rng.choice(MSGS)
    n = m.fixed_size + (m.tail_size * rng.randint(0, m.tail_max) if m.tail else 0)
    payload = bytes(b if b & 3 else 0 for b in rng.randbytes(n))  # ~25 % zeros: COBS work
    seq = rng.randrange(256)
    return (seq, m.id, payload), encode_frame(seq, m.id, payload)


def _mutate(rng: random.Random, frame: bytes) -> bytes:
    f = bytearray(frame[:-1])
    kind = rng.randrange(4)
    if kind == 0:
        for _ in range(rng.randint(1, 3)):
            f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
    elif kind == 1:
        del f[rng.randrange(len(f))]
    elif kind == 2:
        f.insert(rng.randrange(len(f) + 1), rng.randrange(256))
    else:
        del f[rng.randrange(len(f)):]
    return bytes(f) + b"\x00"


def _accepted(frame) -> bool:
    return unpack(frame.msg, frame.payload) is not None


def test_fuzz_110k_frames_seeded():
    rng = random.Random(20261213)
    dec = FrameDecoder()
    legit = set()
    n_valid = n_mut = n_garbage = missed = false_accepts = 0
    for _ in range(110_000):
        r = rng.random()
        if r < 0.4:
            key, data = _valid(rng)
            legit.add(key)
            n_valid += 1
        elif r < 0.8:
            key0, orig = _valid(rng)
            legit.add(key0)  # a mutation that undoes itself is the original
            data = _mutate(rng, orig)
            key = None
            n_mut += 1
        else:
            data = rng.randbytes(rng.randrange(300)) + b"\x00"
            key = None
            n_garbage += 1
        frames = dec.feed(data)
        got = [(f.seq, f.msg, f.payload) for f in frames]
        if key is not None and key not in got:
            missed += 1
        for f, g in zip(frames, got):
            if g != key and _accepted(f) and g not in legit:
                false_accepts += 1
    assert n_valid + n_mut + n_garbage >= 100_000
    assert missed == 0
    assert false_accepts == 0
    assert dec.stats.crc_errors + dec.stats.frame_errors > n_mut // 2


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=400), st.integers(0, 255), st.sampled_from(MSGS))
def test_any_junk_then_a_frame_resynchronises(junk, seq, m):
    payload = bytes(range(m.fixed_size))
    dec = FrameDecoder()
    dec.feed(junk)
    frames = dec.feed(b"\x00" + encode_frame(seq, m.id, payload))
    assert frames and frames[-1].seq == seq and frames[-1].payload == payload


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=1, max_size=300))
def test_decoder_never_raises_on_junk_and_returns_only_frames_the_junk_holds(junk):
    dec = FrameDecoder()
    pieces = (junk + b"\x00").split(b"\x00")
    for f in dec.feed(junk + b"\x00"):
        # a frame out of junk is one a writer could have sent: its own encoding is in the junk,
        # between two delimiters (it passed COBS, the length check and the CRC)
        assert encode_frame(f.seq, f.msg, f.payload)[:-1] in pieces


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.binary(min_size=1, max_size=60).map(lambda b: ("junk", b)),
                          st.tuples(st.integers(0, 255), st.sampled_from(MSGS)).map(lambda t: ("frame", t))),
                max_size=12))
def test_frames_between_junk_come_out_exactly_and_in_order(parts):
    wire, sent = b"", []
    for kind, value in parts:
        if kind == "junk":
            wire += value + b"\x00"
        else:
            seq, m = value
            payload = bytes((seq + i) % 256 for i in range(m.fixed_size))
            wire += encode_frame(seq, m.id, payload)
            sent.append((seq, m.id, payload))
    got = [(f.seq, f.msg, f.payload) for f in FrameDecoder().feed(b"\x00" + wire)]
    # a junk piece may itself decode to a frame only with a CRC-32 match: vanishingly rare
    assert got == sent


def test_noisy_line_several_bytes_across_frames():
    rng = random.Random(5)
    dec = FrameDecoder()
    sent = []
    delivered = false_accepts = damaged = 0
    stream = bytearray()
    for i in range(60_000):
        key, data = _valid(rng)
        sent.append(key)
        out = bytearray()
        for b in data:
            r = rng.random()
            if r < 0.05:
                out.append(rng.randrange(256))
            elif r < 0.055:
                continue
            elif r < 0.06:
                out += bytes([b, b])
            else:
                out.append(b)
        damaged += out != data
        stream += out
        if len(stream) > 4096 or i == 59_999:
            recent = set(sent[-512:])
            for f in dec.feed(bytes(stream)):
                key = (f.seq, f.msg, f.payload)
                if key in recent:
                    delivered += 1
                elif _accepted(f):
                    false_accepts += 1
            stream.clear()
    assert damaged > 60_000 * 0.5
    assert delivered > (60_000 - damaged) * 0.9
    assert false_accepts == 0
