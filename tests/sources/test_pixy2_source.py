"""Pixy2Source: Observations from the stand-in, the ball picked by the locate stage, empty frames, stats."""

import pytest
from pixy2_standin import Pixy2Standin

from ballplate.core.errors import DeviceError
from ballplate.core.types import Block, Observation
from ballplate.sources.pixy2 import Pixy2Source
from ballplate.vision.locate import BallLocator

FAST = dict(reply_timeout_s=0.05, handshake_s=0.3, frame_timeout_s=0.3)


def test_observations_pick_the_largest_ball_and_report_empty_frames():
    frames = [
        [Block(1, 100, 80, 10, 10), Block(1, 200, 90, 14, 14), Block(2, 50, 50, 60, 60)],
        [],
        [Block(2, 30, 30, 20, 20)],  # only another colour: no ball
    ]
    ticks = iter([1.0, 2.0, 3.0])
    with Pixy2Standin(frames) as s, Pixy2Source(s.port, clock=lambda: next(ticks), **FAST) as src:
        assert src.resolution == (316, 208) and src.frame_size == (316, 208)
        raw = [src.read() for _ in range(3)]
        assert all(o.pixel is None for o in raw)  # the source reports; the locate stage decides
        a, b, c = (BallLocator().locate(o) for o in raw)
    assert isinstance(a, Observation) and src.host_clock
    assert (a.t, a.frame_index, a.pixel, len(a.blocks)) == (1.0, 0, (200.0, 90.0), 3)
    assert (b.frame_index, b.pixel, b.blocks, b.detected) == (1, None, [], False)
    assert (c.frame_index, c.pixel, len(c.blocks)) == (2, None, 1)
    assert src.stats["frames"] == 3


def test_prediction_selects_the_nearest_ball():
    frame = [Block(1, 40, 40, 20, 20), Block(1, 250, 150, 8, 8)]
    locator = BallLocator()
    with Pixy2Standin([frame]) as s, Pixy2Source(s.port, **FAST) as src:
        assert locator.locate(src.read()).pixel == (40.0, 40.0)  # largest
        locator.set_prediction((240, 160))
        assert locator.locate(src.read()).pixel == (250.0, 150.0)  # nearest the prediction
        locator.set_prediction(None)
        assert locator.locate(src.read()).pixel == (40.0, 40.0)


def test_signature_choice_and_only_signature_sigmap():
    frame = [Block(3, 10, 10, 30, 30), Block(1, 20, 20, 5, 5)]
    with Pixy2Standin([frame]) as s, Pixy2Source(s.port, signature=3, only_signature=True, **FAST) as src:
        obs = BallLocator(signature=3).locate(src.read())
        assert obs.pixel == (10.0, 10.0) and [b.signature for b in obs.blocks] == [3]
        assert s.requests[-1].payload == bytes([0b100, 0xFF])
    with Pixy2Standin([frame]) as s, Pixy2Source(s.port, signature=None, **FAST) as src:
        assert BallLocator(signature=None).locate(src.read()).pixel == (10.0, 10.0)
        assert len(src.link.get_blocks()) == 2


def test_read_opens_lazily_and_close_is_idempotent():
    with Pixy2Standin([[Block(1, 5, 6, 7, 8)]]) as s:
        src = Pixy2Source(s.port, **FAST)
        assert not src.link.is_open
        assert BallLocator().locate(src.read()).pixel == (5.0, 6.0) and src.link.is_open
        src.close()
        src.close()
        assert not src.link.is_open


def test_bad_signature_is_rejected_before_any_port_is_touched():
    with pytest.raises(DeviceError, match="1..7"):
        Pixy2Source("/dev/ttyNO_SUCH_PIXY", signature=9)


def test_missing_port_through_the_source():
    with pytest.raises(DeviceError, match="does not exist"):
        with Pixy2Source("/dev/ttyNO_SUCH_PIXY", **FAST):
            pass


def test_factory_picks_serial_or_usb():
    from ballplate.sources.open import make_pixy2_source
    from ballplate.sources.pixy2_usb import Pixy2UsbSource

    assert isinstance(make_pixy2_source("/dev/ttyUSB7", 115200), Pixy2Source)
    assert make_pixy2_source("/dev/ttyUSB7", 115200).link.baud == 115200
    assert isinstance(make_pixy2_source("USB", signature=2), Pixy2UsbSource)
