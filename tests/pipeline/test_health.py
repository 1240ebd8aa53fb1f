"""The health stage of the one loop: impossible measurements dropped, a failing feed noticed.

Everything runs on the source's clock (scripted times here), so the decisions do not
depend on how busy the machine is.
"""

import math

import numpy as np
import pytest

from ballplate.app.rig import load_rig
from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.control.registry import make_controller, make_estimator
from ballplate.core.errors import DeviceError, RigStoppedError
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


class Steps:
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
