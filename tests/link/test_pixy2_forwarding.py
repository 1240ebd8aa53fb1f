"""The firmware's Pixy2 client (C++) against packets built by the perception side's
independent Python codec (ballplate.sources.pixy2_protocol): what the camera sends is what
the host gets in BLOCKS."""

from ballplate.core.types import Block
from ballplate.emulation.corelib import CoreRig
from ballplate.link.framing import FrameDecoder, encode_frame
from ballplate.link.messages import pack, unpack
from ballplate.sources import pixy2_protocol


def _run(core, ms):
    dec = FrameDecoder()
    out = []
    for _ in range(ms):
        core.advance(1000)
        for f in dec.feed(core.tx()):
            m, v = unpack(f.msg, f.payload)
            if m.name == "BLOCKS":
                out.append(v)
    return out


def _core():
    core = CoreRig()
    mid, payload = pack("SET_TELEMETRY", status_period_ms=0, pixy_enable=1)
    core.rx(encode_frame(1, mid, payload))
    _run(core, 2)
    return core


def test_blocks_encoded_by_the_python_codec_come_through_unchanged():
    blocks = [Block(1, 158, 104, 21, 20, 0, 3, 12), Block(2, 10, 200, 4, 5, -90, 7, 255),
              Block(1, 315, 0, 1, 1, 180, 255, 0)]
    core = _core()
    core.pixy_raw(pixy2_protocol.encode_blocks_response(blocks))
    got = _run(core, 10)
    assert len(got) == 1
    items = got[0]["items"]
    assert [(i["signature"], i["x"], i["y"], i["width"], i["height"], i["angle"], i["index"],
             i["age"]) for i in items] == [
        (b.signature, b.x, b.y, b.width, b.height, b.angle, b.index, b.age) for b in blocks]
    core.close()


def test_a_bad_checksum_is_not_forwarded():
    core = _core()
    packet = bytearray(pixy2_protocol.encode_blocks_response([Block(1, 100, 100, 10, 10)]))
    packet[4] ^= 0x01  # checksum low byte
    core.pixy_raw(bytes(packet))
    assert _run(core, 10) == []
    assert core.pixy_checksum_errors == 1
    core.pixy_raw(pixy2_protocol.encode_blocks_response([Block(1, 100, 100, 10, 10)]))
    assert len(_run(core, 10)) == 1
    core.close()


def test_a_result_reply_is_not_forwarded():
    core = _core()
    core.pixy_raw(pixy2_protocol.encode_result_response(-2))  # a result, not blocks
    assert _run(core, 10) == []
    core.close()
