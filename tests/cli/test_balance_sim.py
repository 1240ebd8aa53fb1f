"""``balance --sim`` end to end: the loop, the metrics, the recording, the failure paths."""

import json
import math
import shutil
import subprocess
import sys

import pytest
from cli_in_process import run_main, same_as_a_process

from ballplate.evaluation.simulate import run_sim
from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.control.base import Controller
from ballplate.control.registry import make_estimator
from ballplate.core.config import load_rig
from ballplate.core.types import TiltCommand
from ballplate.pipeline.loop import Pipeline
from ballplate.sim.actuator import SimActuator
from ballplate.sim.source import SimulatedSource
from ballplate.vision.locate import BallLocator


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "ballplate", *args], capture_output=True, text=True, **kw)


def test_balance_sim_writes_verified_recording_and_metrics(tmp_path):
    rrd, metrics = tmp_path / "run.rrd", tmp_path / "m.json"
    out = cli("balance", "--sim", "--duration", "3", "--save", str(rrd), "--metrics", str(metrics))
    assert out.returncode == 0, out.stderr
    data = json.loads(metrics.read_text())
    for key in ("settling_time_s", "overshoot_pct", "rms_error_mm", "max_tilt_deg", "ball_lost"):
        assert key in data
    assert data["ball_lost"] is False
    assert "settling_time_s" in out.stdout
    rerun = shutil.which("rerun")
    assert rerun, "the rerun CLI ships with rerun-sdk"
    verify = subprocess.run([rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr + verify.stdout


def test_default_pid_settles_a_100mm_step():
    res = run_sim(load_rig(), "pid", duration=4.0, start_xy=(0.1, 0.0), seed=3)
    m = res.metrics
    assert not m["ball_lost"]
    assert m["settling_time_s"] is not None and m["settling_time_s"] < 3.0
    assert m["max_tilt_deg"] <= load_rig().loop.max_tilt_deg + 1e-6


def test_same_seed_same_run():
    a = run_sim(load_rig(), "pid", duration=1.0, seed=5).array("truth_x")
    b = run_sim(load_rig(), "pid", duration=1.0, seed=5).array("truth_x")
    assert (a == b).all()


BAD_INPUT = [
    (["--controller", "nope"], "unknown controller 'nope'"),
    (["--controller", "pid", "--param", "kp=abc"], "parameter kp"),
    (["--param", "zeta=1"], "unknown parameter 'zeta'"),
    (["--controller", "pid", "--param", "kp=-5"], "out of range"),
    (["--start-mm", "900,0"], "outside the plate"),
    (["--start-mm", "ten"], "--start-mm"),
    (["--duration", "-1"], "--duration"),
]


@pytest.mark.parametrize("args,needle", BAD_INPUT)
def test_bad_input_is_one_line_exit_2(tmp_path, args, needle):
    """Through ``main()`` in this process; the first case also as ``python -m ballplate``."""
    metrics = tmp_path / "m.json"
    argv = ["balance", "--sim", "--metrics", str(metrics), *args]
    code, out, err = run_main(argv)
    assert code == 2, out + err
    assert needle in err and err.count("\n") == 1
    assert not metrics.exists()
    if args == BAD_INPUT[0][0]:
        same_as_a_process(argv, code, err)


class Exploding(Controller):
    name = "exploding"

    def update(self, t, state, ref):
        if t > 0.5:
            raise RuntimeError("boom")
        return TiltCommand(0.0, 0.0)


class NaNController(Controller):
    name = "nan"

    def update(self, t, state, ref):
        return TiltCommand(math.nan, 0.0) if t > 0.5 else TiltCommand(0.0, 0.0)


@pytest.mark.parametrize("cls,needle", [(Exploding, "raised RuntimeError: boom"), (NaNController, "invalid command")])
def test_failing_controller_levels_the_plate_and_ends_the_run(cls, needle):
    from ballplate.sim import SimPixy2, SimRig

    rig = load_rig()
    sim = SimRig(rig, seed=0, start_xy=(0.05, 0.0))
    ctrl = cls(rig, rig.control_period)
    loop = Pipeline(rig, SimulatedSource(sim, SimPixy2(sim, seed=1)), BallLocator(), choose_mapper(rig, mapping="camera").mapper,
                    make_estimator(rig, ctrl), ctrl, SimActuator(rig, sim))
    res = loop.run(3.0)
    assert not res.ok and needle in res.message and "levelled" in res.message
    assert res.records[-1].t_cmd < 0.6
    sim.advance_to(sim.t + 1.0)  # the motors reach the level targets the fault sent
    assert list(sim.state.steps) == loop.safety.level_steps.tolist()


def test_balance_sim_through_rendered_frames_and_the_opencv_tracker(tmp_path):
    metrics = tmp_path / "m.json"
    out = cli("balance", "--sim", "--sim-camera", "opencv", "--duration", "0.25", "--metrics", str(metrics))
    assert out.returncode == 0, out.stderr
    m = json.loads(metrics.read_text())
    assert m["detection_rate"] == 1.0 and not m["ball_lost"] and m["frames"] == 15


def test_settling_and_overshoot_are_null_under_a_moving_reference():
    from ballplate.control.trajectories import parse_trajectory

    rig = load_rig()
    res = run_sim(rig, None, duration=2.0, start_xy=(0.08, 0.0), trajectory=parse_trajectory("circle:80:4", rig))
    m = res.metrics
    assert m["reference"] == "moving" and m["settling_time_s"] is None and m["overshoot_pct"] is None
    assert m["rms_error_mm"] is not None


def test_a_sink_that_falls_behind_drops_frames_instead_of_stalling_the_loop():
    import threading
    import time

    from ballplate.pipeline.records import RunResult, Stop, StopReason
    from ballplate.pipeline.sinks import Sink, ThreadedSink, end_all

    release = threading.Event()

    class Stuck(Sink):
        def __init__(self):
            self.frames = 0

        def start(self, meta):
            release.wait(10)  # blocks its thread until the loop is done

        def frame(self, record, obs):
            self.frames += 1

        def end(self, result):
            pass

    inner = Stuck()
    sink = ThreadedSink(inner, maxsize=5)
    sink.start({})
    t0 = time.monotonic()
    for k in range(50):
        sink.frame(k, None)
    assert time.monotonic() - t0 < 1.0  # the control side never waited on the stuck sink
    release.set()
    result = RunResult([], {}, Stop(StopReason.DURATION))
    assert end_all([sink], result) == []
    assert sink.dropped == 50 - inner.frames and inner.frames <= 5 and sink.dropped >= 44
    assert result.counters["sink_frames_dropped"] == {"Stuck": sink.dropped}
