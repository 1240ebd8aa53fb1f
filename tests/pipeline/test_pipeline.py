"""The one loop on its own: stop reasons as fields, every sink ended, time bases, mapping poses."""

import math

import numpy as np
import pytest

from ballplate.calibration.rig_file import load_rig
from ballplate.control.registry import make_controller, make_estimator
from ballplate.core.errors import BallplateError, DeviceError
from ballplate.core.roles import Actuator
from ballplate.core.types import Block, Observation, TiltCommand
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import StopReason, exit_code
from ballplate.pipeline.sinks import Sink
from ballplate.sources.base import Source
from ballplate.vision.locate import BallLocator

RIG = load_rig()


class Listed(Source):
    """Observations from a list; ``fail`` (an exception) is raised instead of the n-th one."""

    def __init__(self, observations, fail=None, at=None, host_clock=False):
        super().__init__()
        self.items = list(observations)
        self.fail, self.at = fail, at
        self.host_clock = host_clock
        self.closed = False

    def _next(self):
        if self.at is not None and self.delivered == self.at:
            raise self.fail
        return self.items.pop(0) if self.items else None


def ball(k, t=None, u=158.0, v=104.0, **kw):
    return Observation(t=k / 60 if t is None else t, frame_index=k, pixel=None,
                       blocks=[Block(1, u, v, 10, 10)], **kw)


class Recorder(Sink):
    def __init__(self, fail_end=False):
        self.frames, self.ended, self.fail_end = 0, None, fail_end

    def frame(self, rec, obs):
        self.frames += 1

    def end(self, result):
        self.ended = result.stop.reason
        if self.fail_end:
            raise OSError("disk full")


class PoseSpy:
    """A mapper that remembers the pose it was asked to map at."""

    def __init__(self):
        self.poses = []

    def to_plate(self, u, v, pose=None):
        self.poses.append(pose)
        return (u - 158.0) * 1e-3, (v - 104.0) * 1e-3


def closed_loop(source, sinks=()):
    ctrl = make_controller("pid", RIG, RIG.control_period)

    class Null(Actuator):
        def send(self, steps):
            return np.asarray(steps)

    return Pipeline(RIG, source, BallLocator(), PoseSpy(), make_estimator(RIG, ctrl), ctrl, Null(), sinks=sinks)


def test_every_sink_is_ended_when_one_fails_and_the_failure_is_one_error():
    first, second = Recorder(fail_end=True), Recorder()
    loop = closed_loop(Listed([ball(k) for k in range(10)]), [first, second])
    with pytest.raises(BallplateError, match="logging failed: Recorder: disk full"):
        loop.run()
    assert second.ended is StopReason.SOURCE_ENDED and second.frames == 10


def test_a_device_that_fails_mid_run_still_ends_the_sinks_then_raises():
    sink = Recorder()
    loop = closed_loop(Listed([ball(k) for k in range(10)], DeviceError("cable pulled"), at=4), [sink])
    with pytest.raises(DeviceError, match="cable pulled"):
        loop.run()
    assert sink.ended is StopReason.ERROR and sink.frames == 4


def test_ctrl_c_is_a_result_with_its_reason_and_exit_code():
    sink = Recorder()
    result = closed_loop(Listed([ball(k) for k in range(10)], KeyboardInterrupt(), at=3), [sink]).run()
    assert result.stop.reason is StopReason.INTERRUPTED and result.interrupted
    assert exit_code(result.stop) == 130 and sink.ended is StopReason.INTERRUPTED
    assert result.metrics["frames"] == 3


def test_duration_and_a_stop_check_are_reasons_not_phrases():
    from ballplate.pipeline.records import Stop

    done = closed_loop(Listed([ball(k) for k in range(120)])).run(duration=0.5)
    assert done.stop.reason is StopReason.DURATION and done.message is None and exit_code(done.stop) == 0
    lost = closed_loop(Listed([ball(k) for k in range(120)])).run(
        stop=lambda rec, obs: Stop(StopReason.BALL_LOST, "gone") if rec.frame == 7 else None)
    assert lost.stop.reason is StopReason.BALL_LOST and lost.ball_lost and lost.metrics["ball_lost"]
    assert lost.message == "gone" and exit_code(lost.stop) == 1 and len(lost.records) == 8


def test_a_controller_needs_an_actuator():
    with pytest.raises(BallplateError, match="needs an actuator"):
        Pipeline(RIG, Listed([]), BallLocator(), controller=make_controller("pid", RIG, RIG.control_period))


def test_tracking_maps_at_the_recorded_tilt_and_has_no_reference():
    spy = PoseSpy()
    tilt = TiltCommand(math.radians(2.0), math.radians(-1.0))
    obs = [ball(0, commanded=tilt), ball(1)]
    result = Pipeline(RIG, Listed(obs), BallLocator(), spy, make_estimator(RIG)).run()
    h = RIG.geometry.home_height
    assert spy.poses == [(h, tilt.roll, tilt.pitch), (h, 0.0, 0.0)]
    assert result.metrics == {} and all(r.ref is None and r.steps is None for r in result.records)
    assert result.records[0].tilt == tilt and result.records[0].seen and result.records[0].measured


def test_closed_loop_maps_at_its_own_commanded_tilt():
    loop = closed_loop(Listed([ball(k, u=158 + 40) for k in range(30)]))
    loop.run()
    tilts = {r.tilt for r in loop.records[:-1]}
    assert len(tilts) > 1  # the controller moved the plate ...
    assert loop.mapper.poses[-1][1:] != (0.0, 0.0)  # ... and the mapping followed its own commands


def test_host_clock_sources_are_rebased_and_the_latency_taken_off():
    obs = [Observation(t=1000.0 + k / 60, frame_index=k, pixel=None, received_t=1000.0 + k / 60,
                       blocks=[Block(1, 158, 104, 9, 9)]) for k in range(5)]
    loop = Pipeline(RIG, Listed(obs, host_clock=True), BallLocator(), PoseSpy(), latency_s=0.02)
    recs = loop.run().records
    assert [round(r.t_cmd, 9) for r in recs] == [round(k / 60, 9) for k in range(5)]
    assert [round(r.t, 9) for r in recs] == [round(k / 60 - 0.02, 9) for k in range(5)]


def test_frames_of_another_size_than_the_mapping_are_refused_in_the_loop_and_left_unmapped_tracking():
    frame = np.zeros((100, 120, 3), np.uint8)
    warnings = []
    tracked = Pipeline(RIG, Listed([ball(0, frame=frame)]), BallLocator(), PoseSpy(), mapping_size=(316, 208),
                       warn=warnings.append).run()
    assert "frames are 120x100 but the mapping is for 316x208" in warnings[0]
    assert not tracked.records[0].measured and tracked.records[0].seen
    with pytest.raises(BallplateError, match="frames are 120x100"):
        loop = closed_loop(Listed([ball(0, frame=frame)]))
        loop.mapping_size = (316, 208)
        loop.run()


def test_the_plate_level_error_is_taken_off_every_command():
    from ballplate.core.config import from_dict
    from ballplate.geometry.kinematics import Kinematics
    from ballplate.pipeline.safety import Safety

    rig = from_dict({"plate": {"level_offset_roll_deg": 0.4, "level_offset_pitch_deg": -0.3}})
    kin = Kinematics(rig)
    safety = Safety(rig, kin, rig.control_period)
    h = rig.geometry.home_height
    assert safety.level_steps.tolist() == kin.solve(h, math.radians(-0.4), math.radians(0.3)).steps.tolist()
    res = safety.check(TiltCommand(math.radians(1.0), 0.0))
    assert res.tilt == TiltCommand(math.radians(1.0), 0.0)  # what the plate does, as asked
    assert res.steps.tolist() == kin.solve(h, math.radians(0.6), math.radians(0.3)).steps.tolist()
    with pytest.raises(Exception, match="plate.level_offset_roll_deg"):
        from_dict({"plate": {"level_offset_roll_deg": 9.0}})


def test_the_controller_gets_the_reference_of_the_moment_its_state_is_for():
    """The estimator predicts to capture + latency: a moving reference must be taken at that moment,
    not at the frame's arrival (the recorded reference stays the arrival's, for the metrics)."""
    from ballplate.control.trajectories import parse_trajectory
    from ballplate.core.types import Reference

    traj = parse_trajectory("circle:80:4", RIG)
    ctrl = make_controller("lqr", RIG, RIG.control_period)
    seen = []
    real_update = ctrl.update

    def spy(t, state, ref):
        seen.append((t, ref))
        return real_update(t, state, ref)

    ctrl.update = spy
    est = make_estimator(RIG, ctrl)

    class Null(Actuator):
        def send(self, steps):
            return np.asarray(steps)

    arrival = 1.0 / 60  # each frame arrives one frame after its capture
    frames = [ball(k, received_t=k / 60 + arrival) for k in range(12)]
    Pipeline(RIG, Listed(frames), BallLocator(), PoseSpy(), est, ctrl, Null(), trajectory=traj).run()
    assert seen and est.latency_s > arrival  # the default rig: 1.3 frames of latency
    for k, (t_cmd, ref) in enumerate(seen):
        aimed = traj.reference(t_cmd - arrival + est.latency_s)
        assert isinstance(ref, Reference)
        assert (ref.x, ref.y) == pytest.approx((aimed.x, aimed.y), abs=1e-12)
        late = traj.reference(t_cmd)
        assert math.hypot(ref.x - late.x, ref.y - late.y) > 0.4e-3  # 5 ms at 126 mm/s: it matters
