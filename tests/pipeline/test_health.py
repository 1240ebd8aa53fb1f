"""The health stage of the one loop: impossible measurements dropped, a failing feed noticed.

Everything runs on the source's clock (scripted times here), so the decisions do not
depend on how busy the machine is.
"""

import math
import re

import numpy as np
import pytest

from ballplate.calibration.rig_file import load_rig
from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.control.registry import make_controller, make_estimator
from ballplate.core.errors import DeviceError, RigStoppedError
from ballplate.core.roles import Actuator
from ballplate.core.types import Block, Observation
from ballplate.geometry.camera import PinholeCamera, plate_to_pixel
from ballplate.pipeline.health import HealthLimits, HealthMonitor
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import RunResult, Stop, StopReason, exit_code
from ballplate.sources.base import Source
from ballplate.vision.locate import BallLocator

RIG = load_rig()
CENTRE = plate_to_pixel(PinholeCamera.nominal(RIG), RIG, np.array([[0.0, 0.0]]),
                        (RIG.geometry.home_height, 0.0, 0.0), lift=RIG.ball.radius)[0]


class Script(Source):
    """Frames at the given times; the ball at ``pixel(k)`` (None: not seen)."""

    def __init__(self, times, pixel=lambda k: tuple(CENTRE)):
        super().__init__()
        self.times = list(times)
        self.pixel = pixel
        self.k = 0

    def _next(self):
        if self.k >= len(self.times):
            return None
        k, self.k = self.k, self.k + 1
        p = self.pixel(k)
        blocks = [] if p is None else [Block(1, float(p[0]), float(p[1]), 12, 12)]
        return Observation(t=self.times[k], frame_index=k, pixel=None, blocks=blocks)


class Steps(Actuator):
    """An actuator that keeps what it was sent."""

    def __init__(self, fail_after=None):
        self.sent = []
        self.fail_after = fail_after

    def send(self, steps):
        if self.fail_after is not None and len(self.sent) >= self.fail_after:
            raise RigStoppedError("firmware entered HOLD (watchdog)")
        self.sent.append(np.asarray(steps))
        return np.asarray(steps)


def loop(source, actuator=None, mapper=None, health=None, controller="lqr-rg"):
    ctrl = make_controller(controller, RIG, RIG.control_period)
    return Pipeline(RIG, source, BallLocator(), mapper or choose_mapper(RIG, mapping="camera").mapper,
                    make_estimator(RIG, ctrl), ctrl, actuator or Steps(), mapping_size=(316, 208), health=health)


def at_60hz(seconds, start=0.0):
    return [start + k / 60 for k in range(int(seconds * 60))]


def test_a_healthy_feed_runs_its_course():
    res = loop(Script(at_60hz(4))).run(3.5)
    assert res.stop.reason is StopReason.DURATION and exit_code(res) == 0
    h = res.metrics["health"]
    assert h["rejected_outside_frame"] == h["rejected_off_plate"] == 0
    assert h["worst"]["frame_rate_hz"] >= 59 and h["worst"]["detection"] == 1.0


def test_a_pixel_outside_the_frame_is_no_measurement_and_a_ball_never_seen_is_lost():
    """The Pixy2 reporting (65535, 65535) on a 316x208 frame: the estimate used to go to 148 m."""
    act = Steps()
    lp = loop(Script(at_60hz(5), pixel=lambda k: (65535.0, 65535.0)), act)
    res = lp.run(5.0)
    assert res.stop.reason is StopReason.BALL_LOST and "not seen for 2.0 s" in res.stop.message
    assert res.metrics["health"]["rejected_outside_frame"] == len(res.records)
    assert not any(r.measured for r in res.records)
    assert res.records[-1].t_cmd == pytest.approx(2.0, abs=0.05)
    assert list(act.sent[-1]) == list(lp.safety.level_steps)  # levelled
    assert max(r.tilt.roll ** 2 + r.tilt.pitch ** 2 for r in res.records) == 0.0  # never tilted for it
    assert exit_code(res) == 1


def test_a_position_off_the_plate_is_no_measurement():
    class Far:
        def to_plate(self, u, v, pose=None):
            return 148.0, 3.0  # a calibration scaled by 1e6

    res = loop(Script(at_60hz(1)), mapper=Far()).run(1.0)
    assert res.metrics["health"]["rejected_off_plate"] == len(res.records)
    assert res.records[-1].est is None or math.hypot(res.records[-1].est.x, res.records[-1].est.y) < 0.3


def test_a_collapsing_frame_rate_ends_the_run_and_levels():
    times = at_60hz(3) + [3 + k / 20 for k in range(60)]  # 60 fps, then 20 fps (the limit: 24)
    act = Steps()
    lp = loop(Script(times), act)
    res = lp.run(10.0)
    assert res.stop.reason is StopReason.FEED_DEGRADED
    assert "frames/s" in res.stop.message and "below 24" in res.stop.message
    assert 3.4 < res.records[-1].t_cmd < 4.1
    assert list(act.sent[-1]) == list(lp.safety.level_steps)
    assert res.metrics["health"]["worst"]["frame_rate_hz"] < 24 and exit_code(res) == 1


def test_a_ball_seen_in_too_few_frames_ends_the_run():
    seen = lambda k: tuple(CENTRE) if k < 180 or k % 3 == 0 else None  # noqa: E731 - 33 % after 3 s
    res = loop(Script(at_60hz(8), pixel=seen)).run(8.0)
    assert res.stop.reason is StopReason.FEED_DEGRADED and "measured in" in res.stop.message


def test_a_lossy_serial_link_ends_the_run():
    state = {"sent": 0, "fw": 0, "recv": 0, "lost": 0, "k": 0}

    def probe():
        s = state
        s["k"] += 1
        s["sent"] += 2
        s["fw"] += 2 if s["k"] < 200 or s["k"] % 4 == 0 else 0  # three quarters lost from 3.3 s on
        s["recv"] += 2
        return {"sent": s["sent"], "fw_received": s["fw"], "sent_at_status": s["sent"], "received": s["recv"],
                "lost": s["lost"]}

    res = loop(Script(at_60hz(8)), health=HealthMonitor(RIG, (316, 208), link=probe)).run(8.0)
    assert res.stop.reason is StopReason.FEED_DEGRADED
    assert "serial link degraded" in res.stop.message and "to the firmware" in res.stop.message
    assert res.metrics["health"]["worst"]["link_loss_to_firmware"] > 0.6


def test_the_estimate_leaving_the_plate_is_a_lost_ball():
    class Rolling:  # the ball seen rolling off at 0.4 m/s
        def __init__(self):
            self.k = 0

        def to_plate(self, u, v, pose=None):
            self.k += 1
            return 0.05 + 0.4 * self.k / 60, 0.0

    res = loop(Script(at_60hz(3)), mapper=Rolling(), health=HealthMonitor(RIG, (316, 208),
               HealthLimits(plate_margin_mm=1000.0))).run(3.0)
    assert res.stop.reason is StopReason.BALL_LOST and "estimate left the plate" in res.stop.message
    assert res.metrics["ball_lost"] is True


def test_thresholds_are_the_documented_ones():
    lim = HealthLimits()
    assert (lim.min_frame_share, lim.min_detection, lim.max_link_loss, lim.lost_after_s) == (0.4, 0.5, 0.6, 2.0)
    doc = (__import__("pathlib").Path(__file__).resolve().parents[2] / "docs" / "reference" / "firmware.md").read_text()
    for text in ("below 40 % of the camera's rate", "measured in less than 50 % of the frames",
                 "more than 60 % of the frames", "not measured for 2 s"):
        assert text in doc, text


def test_the_rig_stopping_the_run_is_a_reason_not_a_traceback():
    res = loop(Script(at_60hz(3)), Steps(fail_after=30)).run(3.0)
    assert res.stop.reason is StopReason.RIG_STOPPED and "HOLD" in res.stop.message
    assert exit_code(res) == 1


def test_a_device_error_can_be_returned_with_the_records():
    class Broken(Script):
        def _next(self):
            if self.k == 40:
                raise DeviceError("no Pixy2 blocks from the firmware for 2.0 s")
            return super()._next()

    lp = loop(Broken(at_60hz(3)))
    res = lp.run(3.0, keep_errors=True)
    assert res.stop.reason is StopReason.ERROR and isinstance(res.error, DeviceError)
    assert len(res.records) == 40 and res.metrics["frames"] == 40
    with pytest.raises(DeviceError):
        loop(Broken(at_60hz(3))).run(3.0)


@pytest.mark.parametrize("reason,code", [(StopReason.DURATION, 0), (StopReason.SOURCE_ENDED, 0),
                                         (StopReason.BALL_LOST, 1), (StopReason.FEED_DEGRADED, 1),
                                         (StopReason.FAULT, 1), (StopReason.RIG_STOPPED, 1),
                                         (StopReason.ERROR, 1), (StopReason.INTERRUPTED, 130)])
def test_one_exit_code_table(reason, code):
    assert exit_code(Stop(reason, "x")) == code
    assert exit_code(RunResult([], {}, Stop(reason, "x"))) == code
    if code == 0:  # a run that lasted its duration but whose ball left the plate failed
        assert exit_code(RunResult([], {"ball_lost": True}, Stop(reason))) == 1


def test_the_default_frame_is_the_rigs_width_by_its_height():
    """Without a frame size the gate takes the rig's camera: 316 px wide, 208 px high (a Pixy2 frame)."""
    health = HealthMonitor(RIG)
    assert (RIG.camera.width_px, RIG.camera.height_px) == (316, 208)
    assert health.in_frame(315.0, 100.0) and health.in_frame(100.0, 207.0)
    assert not health.in_frame(100.0, 300.0) and not health.in_frame(316.0, 100.0)
    assert health.summary()["frame_px"] == [316, 208]


def test_frames_lost_from_the_firmware_end_the_run_too():
    """The loss is judged both ways: telemetry gaps (frames the firmware sent that never arrived)."""
    state = {"sent": 0, "recv": 0, "lost": 0, "k": 0}

    def probe():
        s = state
        s["k"] += 1
        s["sent"] += 2
        if s["k"] < 200 or s["k"] % 4 == 0:  # three quarters of the firmware's frames lost from 3.3 s on
            s["recv"] += 2
        else:
            s["lost"] += 2
        return {"sent": s["sent"], "fw_received": s["sent"], "sent_at_status": s["sent"], "received": s["recv"],
                "lost": s["lost"]}

    res = loop(Script(at_60hz(8)), health=HealthMonitor(RIG, (316, 208), link=probe)).run(8.0)
    assert res.stop.reason is StopReason.FEED_DEGRADED
    assert "serial link degraded" in res.stop.message and "from the firmware" in res.stop.message
    assert res.metrics["health"]["worst"]["link_loss_from_firmware"] > 0.6
    assert res.metrics["health"]["worst"]["link_loss_to_firmware"] == 0.0


@pytest.mark.parametrize("u, v, inside", [
    (-0.5, -0.5, True), (315.5, 207.5, True), (158.0, 104.0, True),  # pixel centres at integers: edges half out
    (-0.5001, 100.0, False), (100.0, -0.5001, False), (315.5001, 100.0, False), (100.0, 207.5001, False),
    (math.nan, 100.0, False), (100.0, math.inf, False), (65535.0, 65535.0, False),
])
def test_the_frame_is_its_pixels_with_their_half_pixel_edges(u, v, inside):
    from ballplate.pipeline.health import in_frame

    assert in_frame(u, v, (316, 208)) is inside
    health = HealthMonitor(RIG, (316, 208))
    assert health.pixel_ok(u, v) is inside
    assert health.rejected_outside_frame == (0 if inside else 1)


def test_records_outside_the_frame_are_judged_not_seen_and_counted():
    from ballplate.pipeline.health import judged_records
    from ballplate.pipeline.records import FrameRecord

    def rec(k, u, v, seen=True):
        return FrameRecord(frame=k, t=k / 60, t_cmd=k / 60, seen=seen, measured=seen, u=u, v=v, x_meas=0.0,
                           y_meas=0.0, est=None, ref=None, tilt=None, steps=None)

    records = [rec(0, 10.0, 10.0), rec(1, 400.0, 10.0), rec(2, 10.0, 300.0), rec(3, math.nan, math.nan, seen=False)]
    judged, rejected = judged_records(records, (316, 208))
    assert rejected == 2
    assert [(r.seen, r.measured) for r in judged] == [(True, True), (False, False), (False, False), (False, False)]
    assert judged[0] is records[0] and judged[3] is records[3]  # the others untouched
    assert (judged[1].u, judged[1].frame) == (400.0, 1)  # judged, not erased


def test_a_position_is_on_the_plate_up_to_the_margin_beyond_its_rim():
    health = HealthMonitor(RIG, (316, 208))
    edge = RIG.geometry.plate_radius + HealthLimits().plate_margin_mm / 1000.0
    assert HealthLimits().plate_margin_mm == 10.0
    assert health.plate_ok(edge * 0.6, edge * 0.8 - 1e-9) and health.plate_ok(-edge + 1e-9, 0.0)
    assert not health.plate_ok(edge + 1e-6, 0.0) and not health.plate_ok(0.0, -edge - 1e-6)
    assert not health.plate_ok(math.nan, 0.0) and not health.plate_ok(0.0, math.inf)
    assert health.rejected_off_plate == 4 and health.rejected_outside_frame == 0
    s = health.summary()
    assert s["rejected_off_plate"] == 4 and s["limits"]["plate_margin_mm"] == 10.0


def _judge_link(counts, seconds=5.0, start=0.0, limits=HealthLimits()):
    """Feed the monitor 60 Hz frames from ``start`` with a measured ball and ``counts(k)`` as the link's
    counters at frame k; the first Stop (with its frame time) or None, and the worst shares seen."""
    from ballplate.pipeline.records import FrameRecord

    state = {"k": 0}
    health = HealthMonitor(RIG, (316, 208), limits=limits, link=lambda: counts(state["k"]))
    for k in range(int(seconds * 60)):
        state["k"] = k
        t = start + k / 60
        stop = health.check(FrameRecord(frame=k, t=t, t_cmd=t, seen=True, measured=True, u=158.0, v=104.0,
                                        x_meas=0.0, y_meas=0.0, est=None, ref=None, tilt=None, steps=None))
        if stop is not None:
            return stop, t, health.summary()["worst"]
    return None, None, health.summary()["worst"]


def test_the_link_loss_is_the_share_lost_over_the_last_second_each_way():
    # every other frame to the firmware lost: 50 %, under the 60 % limit, all run long
    stop, _, worst = _judge_link(lambda k: {"sent": k, "fw_received": k // 2, "sent_at_status": k,
                                            "received": k, "lost": 0})
    assert stop is None and worst["link_loss_to_firmware"] == pytest.approx(0.5, abs=0.02)
    assert worst["link_loss_from_firmware"] == 0.0
    # two frames of three lost: 67 %, judged over the last second once 0.9 s of it has been watched after the grace
    stop, t, worst = _judge_link(lambda k: {"sent": k, "fw_received": k // 3, "sent_at_status": k,
                                            "received": k, "lost": 0})
    assert stop is not None and stop.reason is StopReason.FEED_DEGRADED
    lim = HealthLimits()
    assert t == pytest.approx(lim.grace_s + 0.9 * lim.window_s, abs=1.5 / 60)
    assert re.fullmatch(rf"serial link degraded: 6[5-8]% of the frames to the firmware lost over the last 0\.9 s, "
                        rf"above 60% at t={t:.2f} s; plate levelled", stop.message), stop.message
    # from the firmware: one frame lost for every arrived one is 50 %; three lost for one arrived is 75 %
    stop, _, worst = _judge_link(lambda k: {"sent": k, "fw_received": k, "sent_at_status": k,
                                            "received": k // 2, "lost": k // 2})
    assert stop is None and worst["link_loss_from_firmware"] == pytest.approx(0.5, abs=0.02)
    assert worst["link_loss_to_firmware"] == 0.0
    stop, t, _ = _judge_link(lambda k: {"sent": k, "fw_received": k, "sent_at_status": k,
                                        "received": k // 4, "lost": k - k // 4})
    assert re.fullmatch(rf"serial link degraded: 7[3-7]% of the frames from the firmware lost over the last 0\.9 s, "
                        rf"above 60% at t={t:.2f} s; plate levelled", stop.message), stop.message


def test_ten_frames_in_the_window_are_enough_to_judge_the_link_and_nine_are_not():
    # ten commands a second, none taken: all lost, judged
    stop, _, worst = _judge_link(lambda k: {"sent": k // 6, "fw_received": 0, "sent_at_status": k // 6,
                                            "received": k, "lost": 0})
    assert stop is not None and "100% of the frames to the firmware" in stop.message
    # eight or nine a second: too few to tell, the link is not judged that way
    stop, _, worst = _judge_link(lambda k: {"sent": k // 7, "fw_received": 0, "sent_at_status": k // 7,
                                            "received": k, "lost": 0})
    assert stop is None and worst["link_loss_to_firmware"] == 0.0
    stop, _, _ = _judge_link(lambda k: {"sent": k, "fw_received": k, "sent_at_status": k,
                                        "received": 0, "lost": k // 6})
    assert stop is not None and "100% of the frames from the firmware" in stop.message
    stop, _, worst = _judge_link(lambda k: {"sent": k, "fw_received": k, "sent_at_status": k,
                                            "received": 0, "lost": k // 7})
    assert stop is None and worst["link_loss_from_firmware"] == 0.0


@pytest.mark.parametrize("way", ["to", "from"])
def test_a_burst_of_exactly_ten_lost_frames_is_judged_and_nine_are_not(way):
    """Nothing sent or received but one burst at 4 s: ten frames, all lost, are enough to judge; nine are not."""
    def burst(n):
        def counts(k):
            b = n if k >= 240 else 0
            if way == "to":
                return {"sent": b, "fw_received": 0, "sent_at_status": b, "received": 0, "lost": 0}
            return {"sent": 0, "fw_received": 0, "sent_at_status": 0, "received": 0, "lost": b}
        return counts

    stop, t, worst = _judge_link(burst(10))
    assert stop is not None and f"100% of the frames {way} the firmware" in stop.message
    assert t == pytest.approx(4.0, abs=1 / 60)
    stop, _, worst = _judge_link(burst(9))
    assert stop is None and worst[f"link_loss_{way}_firmware"] == 0.0


def test_the_grace_runs_from_the_first_frame_whatever_the_clock_reads():
    """A source whose clock starts at 100 s: the link is first judged 2.5 s + 0.9 s after its first frame,
    and the worst share is kept to four decimals."""
    stop, t, worst = _judge_link(lambda k: {"sent": k, "fw_received": k // 3, "sent_at_status": k,
                                            "received": k, "lost": 0}, start=100.0)
    lim = HealthLimits()
    assert t == pytest.approx(100.0 + lim.grace_s + 0.9 * lim.window_s, abs=1.5 / 60)
    w = worst["link_loss_to_firmware"]
    assert 0.6 < w < 0.7 and w == round(w, 4) and w != round(w, 3)


def _measured(k, t, est=None, measured=True):
    from ballplate.pipeline.records import FrameRecord

    return FrameRecord(frame=k, t=t, t_cmd=t, seen=measured, measured=measured, u=158.0, v=104.0, x_meas=0.0,
                       y_meas=0.0, est=est, ref=None, tilt=None, steps=None)


def test_the_estimate_at_the_rim_is_on_the_plate_and_past_it_is_lost_with_where():
    from ballplate.core.types import BallState

    r = RIG.geometry.plate_radius
    health = HealthMonitor(RIG, (316, 208))
    assert health.check(_measured(0, 0.0, BallState(r, 0.0))) is None  # on the rim: still on the plate
    assert health.check(_measured(1, 0.1, BallState(math.nan, 5.0))) is None  # no estimate to judge
    stop = health.check(_measured(2, 0.2, BallState(-0.6 * r * 1.01, 0.8 * r * 1.01)))
    assert stop.reason is StopReason.BALL_LOST
    x, y = -0.6 * r * 1.01 * 1000, 0.8 * r * 1.01 * 1000
    assert stop.message == (f"ball lost: the estimate left the plate at ({x:.0f}, {y:.0f}) mm (plate radius "
                            f"{r * 1000:.0f} mm) at t=0.20 s; plate levelled")
    far = HealthMonitor(RIG, (316, 208)).check(_measured(0, 0.0, BallState(0.7, -0.9)))  # 148 m is possible too
    assert far.message.startswith("ball lost: the estimate left the plate at (700, -900) mm ")


def test_a_ball_not_seen_for_the_limit_is_lost_and_the_message_says_since_when():
    health = HealthMonitor(RIG, (316, 208))
    stop = None
    for k in range(200):
        stop = health.check(_measured(k, k / 50, measured=False))
        if stop:
            break
    assert stop.reason is StopReason.BALL_LOST and k == 101  # 2.02 s: more than the 2 s limit
    assert stop.message == "ball lost: not seen for 2.0 s (since the run began; the limit is 2 s); plate levelled"
    health = HealthMonitor(RIG, (316, 208))
    for k in range(50):
        assert health.check(_measured(k, k / 50)) is None
    for k in range(50, 300):
        stop = health.check(_measured(k, k / 50, measured=False))
        if stop:
            break
    assert k == 150 and stop.message == (  # 3.00 s: 2.02 s after the last sight at 0.98 s
        "ball lost: not seen for 2.0 s (since t=0.98 s; the limit is 2 s); plate levelled")


def test_the_windows_run_on_the_feeds_own_clock_when_it_has_one():
    """The run's time races ahead (a busy host replays frames late) but the feed's clock says 60 fps: healthy."""
    clock = {"t": 0.0}
    health = HealthMonitor(RIG, (316, 208), clock=lambda: clock["t"])
    for k in range(400):
        clock["t"] = k / 60
        assert health.check(_measured(k, k / 10)) is None  # by the run's time only 10 frames/s
    assert health.summary()["worst"]["frame_rate_hz"] >= 59


def test_the_frame_rate_is_frames_per_second_over_a_window_of_any_length_and_the_worst_is_kept():
    lim = HealthLimits(window_s=0.5)
    health = HealthMonitor(RIG, (316, 208), limits=lim)
    stop = None
    for k in range(600):
        t = k / 60 if k < 300 else 5.0 + (k - 300) / 20  # 60 fps for 5 s, then 20 fps
        stop = health.check(_measured(k, t))
        if stop:
            break
    assert stop.reason is StopReason.FEED_DEGRADED
    assert re.fullmatch(r"camera feed degraded: 2\d frames/s over the last 0\.5 s, below 24 \(40% of 60 fps\) "
                        r"at t=5\.\d\d s; plate levelled", stop.message), stop.message
    health = HealthMonitor(RIG, (316, 208))
    for k in range(480):  # the ball missed one frame in three from 3 s to 4 s, then always seen to 8 s
        assert health.check(_measured(k, k / 60, measured=not (180 <= k < 240 and k % 3 == 0))) is None
    assert 0.8 < health.summary()["worst"]["detection"] < 0.95  # the worst window, not the last (1.0)


def test_a_frame_size_given_is_the_one_judged_and_the_summary_names_its_parts():
    health = HealthMonitor(RIG, (640, 480))
    assert health.in_frame(600.0, 400.0) and not health.in_frame(640.0, 100.0)
    s = health.summary()
    assert set(s) == {"rejected_outside_frame", "frame_px", "rejected_off_plate", "worst", "limits"}
    assert s["frame_px"] == [640, 480]
    assert set(s["worst"]) == {"frame_rate_hz", "detection", "link_loss_to_firmware", "link_loss_from_firmware"}
    edge = RIG.geometry.plate_radius + 0.010
    assert health.plate_ok(edge, 0.0)  # exactly at the margin: still a measurement


def test_the_link_is_first_judged_once_nine_tenths_of_its_window_are_watched_for_any_window():
    lim = HealthLimits(window_s=0.5)
    stop, t, _ = _judge_link(lambda k: {"sent": k, "fw_received": k // 3, "sent_at_status": k,
                                        "received": k, "lost": 0}, limits=lim)
    assert t == pytest.approx(lim.grace_s + 0.9 * lim.window_s, abs=1.5 / 60)
