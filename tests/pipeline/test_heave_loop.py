"""A simulated balance run with a heaving reference: the whole loop carries the plate height.

The 2D controller returns tilt only; the loop gives its command the trajectory's height,
the safety stage keeps it inside the stroke and speed, the IK turns the commanded height
into steps, and the Rerun series of the plate height is the records' column. Checked
against the closed form of the reference (a sine) and the IK, not the code's own output.
"""

import math

import numpy as np
import pytest

from ballplate.evaluation.simulate import run_sim
from ballplate.control.trajectories import parse_trajectory
from ballplate.core.config import load_rig
from ballplate.geometry.kinematics import Kinematics
from ballplate.pipeline.rerun_sink import RerunSink

RIG = load_rig()
H0 = RIG.geometry.home_height
SPEC = "hold:0,0:heave=4,3,1"  # 1-7 mm above home, 18.8 mm/s at most: inside 10 mm and 100 mm/s


@pytest.fixture(scope="module")
def heaving(tmp_path_factory):
    import rerun as rr

    path = tmp_path_factory.mktemp("rrd") / "heave.rrd"
    rec = rr.RecordingStream("ballplate-test", recording_id="heave-series")
    rec.save(str(path))
    res = run_sim(RIG, "lqr", duration=3.0, start_xy=(0.03, 0.0), seed=4,
                  trajectory=parse_trajectory(SPEC, RIG), sinks=[RerunSink(RIG, rec)])
    rec.flush()
    rec.disconnect()
    return res, path


def _sine(t: float) -> float:
    return H0 + 0.004 + 0.003 * math.sin(2.0 * math.pi * t)


def test_the_reference_height_is_the_sine_at_the_command_time(heaving):
    res, _ = heaving
    for r in res.records[::7]:
        assert r.ref.heave == pytest.approx(_sine(r.t_cmd), abs=1e-12)


def test_the_commanded_height_is_the_sine_when_the_command_takes_effect(heaving):
    """The controller is handed the reference of the moment its state is predicted for (capture +
    the camera latency), and the plate height with it; the first 4 mm ramp at the speed limit."""
    res, _ = heaving
    latency = RIG.camera.latency_frames * RIG.camera.frame_period
    updates = [r for r in res.records if r.updated]
    step = RIG.loop.max_heave_speed_mm_s / 1000.0 * RIG.control_period
    assert updates[0].tilt.heave == pytest.approx(H0 + step, abs=1e-15)  # from home, at the speed limit
    late = [r for r in updates if r.t_cmd > 0.1]
    for r in late:
        assert r.tilt.heave == pytest.approx(_sine(max(r.t_cmd, r.t + latency)), abs=1e-12)
    heights = np.array([r.tilt.heave for r in late])
    assert heights.min() == pytest.approx(H0 + 0.001, abs=2e-4) and heights.max() == pytest.approx(H0 + 0.007, abs=2e-4)


def test_the_steps_are_the_ik_at_the_commanded_height(heaving):
    res, _ = heaving
    kin = Kinematics(RIG)
    for r in [r for r in res.records if r.updated][::9]:
        want = kin.solve(r.tilt.height(H0), r.tilt.roll, r.tilt.pitch).steps
        assert list(r.steps) == list(want)


def test_the_ball_stays_balanced_on_the_heaving_plate(heaving):
    res, _ = heaving
    t = res.array("t")
    dist = np.hypot(res.array("truth_x"), res.array("truth_y"))[t > 2.0]
    assert dist.size and dist.max() < 0.01, dist.max()


def test_the_rerun_height_series_is_the_commanded_height_in_mm(heaving):
    from test_rerun_series import read_series

    res, path = heaving
    series = read_series(path, "/series/heave/height")
    frames = [r.frame for r in res.records]
    assert sorted(series) == frames
    got = np.array([series[f] for f in frames])
    want = np.array([r.tilt.height(H0) * 1000.0 for r in res.records])
    assert np.allclose(got, want, atol=1e-9, rtol=0)
