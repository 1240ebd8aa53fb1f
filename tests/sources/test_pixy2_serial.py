"""The Pixy2 reader over real pyserial against the stand-in on a pseudo-terminal."""

import time

import pytest
from pixy2_standin import DEFAULT_VERSION, Pixy2Standin

from ballplate.core.errors import BallplateError, DeviceError, ProtocolError
from ballplate.core.types import Block
from ballplate.sources import pixy2_protocol
from ballplate.sources.pixy2_serial import Pixy2Serial

# short enough that the retry and timeout tests take seconds, long enough that a reply on a loaded
# machine is never taken for a lost one
FAST = dict(reply_timeout_s=0.4, handshake_s=1.0, frame_timeout_s=1.0)
BALL = Block(1, 158, 104, 12, 12, 0, 1, 9)


@pytest.fixture
def standin(request):
    opts = getattr(request, "param", {})
    s = Pixy2Standin(**opts).start()
    yield s
    s.stop()


def test_version_resolution_fps_and_lamp():
    with Pixy2Standin([[BALL]], resolution=(316, 208), fps_value=59) as s, Pixy2Serial(s.port, **FAST) as cam:
        assert cam.version == DEFAULT_VERSION
        assert cam.resolution == (316, 208)
        assert cam.get_fps() == 59
        cam.set_lamp(True, False)
        assert s.lamp == (1, 0)
        cam.set_lamp(False, True)
        assert s.lamp == (0, 1)
        assert [r.type for r in s.requests[:2]] == [pixy2_protocol.TYPE_REQUEST_VERSION, pixy2_protocol.TYPE_REQUEST_RESOLUTION]


def test_blocks_empty_frames_and_extra_blocks():
    frames = [[BALL], [], [Block(1, 10, 10, 4, 4), Block(3, 50, 60, 40, 40), BALL]]
    with Pixy2Standin(frames) as s, Pixy2Serial(s.port, **FAST) as cam:
        assert cam.get_blocks() == [BALL]
        assert cam.get_blocks() == []
        third = cam.get_blocks()
        assert len(third) == 3 and third[0].signature == 3  # largest first, all signatures
        assert cam.get_blocks(sigmap=pixy2_protocol.sigmap_for([1]), max_blocks=1) == [BALL]
        req = s.requests[-1]
        assert req.type == pixy2_protocol.TYPE_REQUEST_BLOCKS and req.payload == b"\x01\x01"


def test_busy_replies_are_waited_out_with_sleeps_not_spinning():
    with Pixy2Standin([[BALL]], busy_before_frame=4) as s, Pixy2Serial(s.port, busy_sleep_s=0.005, **FAST) as cam:
        t0 = time.monotonic()
        assert cam.get_blocks() == [BALL]
        took = time.monotonic() - t0
        assert cam.stats.busy_retries == 4 and s.busy_sent == 4
        assert took >= 4 * 0.005  # it slept between tries


def test_camera_frame_rate_paces_the_reads():
    with Pixy2Standin([[BALL]], camera_fps=50) as s, Pixy2Serial(s.port, **FAST) as cam:
        cam.get_blocks()
        t0 = time.monotonic()
        for _ in range(10):
            cam.get_blocks()
        rate = 10 / (time.monotonic() - t0)
        # one new frame each 20 ms: 10 intervals are 200 ms, give or take the first read's lateness
        # (up to a frame on a loaded machine); a frame served twice would run far faster
        assert 20 < rate < 10 / 0.180, rate
        assert s.frames_served == 11
        assert cam.stats.busy_retries > 0


def test_garbage_and_a_banner_before_replies_are_skipped():
    noise = lambda i: b"\x00garbage\xaf\xc1\x21\x0e" if i % 2 else b"\xff" * 3
    with Pixy2Standin([[BALL]], garbage_before=noise, banner=b"Pixy2 bridge ready\r\n") as s, \
            Pixy2Serial(s.port, **FAST) as cam:
        for _ in range(4):
            assert cam.get_blocks() == [BALL]
        st = cam.stats_dict()
        assert st["resyncs"] >= 4 and st["garbage_bytes"] > 20 and st["timeouts"] == 0


def test_bad_checksums_are_counted_and_the_request_retried():
    with Pixy2Standin([[BALL]], corrupt_replies={2, 4}) as s, Pixy2Serial(s.port, **FAST) as cam:
        assert cam.get_blocks() == [BALL]  # reply 2 is corrupted, reply 3 answers the retry
        assert cam.get_fps() == 61  # reply 4 corrupted, 5 fine
        st = cam.stats_dict()
        assert st["checksum_errors"] == 2 and st["timeouts"] == 0


def test_split_replies_are_reassembled():
    with Pixy2Standin([[BALL, Block(2, 1, 2, 3, 4)]], chunk=3) as s, Pixy2Serial(s.port, **FAST) as cam:
        assert len(cam.get_blocks()) == 2


def test_a_lost_reply_is_retried_and_counted():
    with Pixy2Standin([[BALL]], drop_replies={2}) as s, Pixy2Serial(s.port, **FAST) as cam:
        assert cam.get_blocks() == [BALL]
        assert cam.stats.timeouts == 1


def test_a_reply_that_never_comes_is_one_clear_device_error():
    with Pixy2Standin([[BALL]], drop_replies=set(range(2, 100))) as s, Pixy2Serial(s.port, **FAST) as cam:
        with pytest.raises(DeviceError, match=r"did not answer getBlocks \(3 tries") as e:
            cam.get_blocks()
        assert "\n" not in str(e.value) and cam.stats.timeouts == 3


def test_a_silent_device_fails_the_handshake():
    with Pixy2Standin(silent=True) as s:
        t0 = time.monotonic()
        with pytest.raises(DeviceError, match="no Pixy2 reply") as e:
            Pixy2Serial(s.port, **FAST).open()
        assert time.monotonic() - t0 < 1.5 and "\n" not in str(e.value)


def test_a_device_answering_garbage_only_is_one_protocol_error():
    with Pixy2Standin(garbage_only=True) as s:
        with pytest.raises(ProtocolError, match="does not answer like a Pixy2") as e:
            Pixy2Serial(s.port, **FAST).open()
        assert "\n" not in str(e.value)


def test_an_unknown_request_gets_the_error_reply_and_a_clear_error():
    with Pixy2Standin([[BALL]]) as s, Pixy2Serial(s.port, **FAST) as cam:
        with pytest.raises(ProtocolError, match="rejected setLED: error"):
            cam._command(pixy2_protocol.encode_request(pixy2_protocol.TYPE_REQUEST_LED, b"\x01\x02\x03"), pixy2_protocol.TYPE_RESPONSE_RESULT,
                         "setLED")
        assert cam.get_blocks() == [BALL]  # the link is still in step afterwards


def test_stays_busy_forever_is_a_device_error():
    with Pixy2Standin([[BALL]], busy_before_frame=10**6) as s, \
            Pixy2Serial(s.port, reply_timeout_s=0.05, handshake_s=0.3, frame_timeout_s=0.1) as cam:
        with pytest.raises(DeviceError, match="stayed busy"):
            cam.get_blocks()


def test_missing_port_is_one_line():
    with pytest.raises(DeviceError, match="does not exist") as e:
        Pixy2Serial("/dev/ttyNO_SUCH_PIXY", **FAST).open()
    assert "\n" not in str(e.value)


def test_busy_port_is_one_line():
    with Pixy2Standin([[BALL]]) as s, Pixy2Serial(s.port, **FAST):
        with pytest.raises(DeviceError, match="is busy"):
            Pixy2Serial(s.port, **FAST).open()


def test_a_port_that_is_not_a_tty_is_a_clear_error(tmp_path):
    f = tmp_path / "plain-file"
    f.write_bytes(b"")
    with pytest.raises(BallplateError, match="is not a serial port") as e:
        Pixy2Serial(str(f), **FAST).open()
    assert "\n" not in str(e.value)


def test_bad_parameters_are_rejected():
    with pytest.raises(DeviceError):
        Pixy2Serial("/dev/null", baud=0)
    with pytest.raises(DeviceError):
        Pixy2Serial("/dev/null", reply_timeout_s=0)


def test_a_late_reply_is_not_taken_for_the_next_one():
    # The first getBlocks reply arrives only after the reader has given up on it;
    # the reader must not hand that stale reply to the following getFPS.
    class Late(Pixy2Standin):
        def _reply(self, reply):
            if self.replies_sent == 2:
                time.sleep(0.25)
            super()._reply(reply)

    s = Late([[BALL]]).start()
    try:
        with Pixy2Serial(s.port, reply_timeout_s=0.05, handshake_s=0.3, retries=1) as cam:
            with pytest.raises(DeviceError):
                cam.get_blocks()
            time.sleep(0.35)
            assert cam.get_fps() == 61
            assert cam.stats.stale == 1
    finally:
        s.stop()


def test_uart_paced_standin_at_19200_baud():
    with Pixy2Standin([[BALL]], baud=19200) as s, Pixy2Serial(s.port, **FAST) as cam:
        t0 = time.monotonic()
        for _ in range(5):
            cam.get_blocks()
        per_frame = (time.monotonic() - t0) / 5
        assert per_frame >= 20 * 10 / 19200  # 20 reply bytes at 10 bits per byte


def test_only_corrupted_replies_say_so_in_the_error():
    with Pixy2Standin([[BALL]], corrupt_replies=set(range(2, 50))) as s, Pixy2Serial(s.port, **FAST) as cam:
        with pytest.raises(DeviceError, match="3 with a bad checksum"):
            cam.get_blocks()
        assert cam.stats_dict()["checksum_errors"] == 3 and cam.stats.timeouts == 0
