"""The Rerun recording of a balance run, read back with rerun-sdk's RRD reader: its time series are
the run's records (not just a file that verifies)."""

import math

import numpy as np
import pytest

from ballplate.evaluation.simulate import run_sim
from ballplate.core.config import load_rig
from ballplate.pipeline.rerun_sink import RerunSink


def read_series(path, entity: str) -> dict[int, float]:
    """frame -> value of a Scalars series (the last value logged at each frame)."""
    from rerun.chunk import RrdReader

    out: dict[int, float] = {}
    for chunk in RrdReader(path).stream().filter(content=entity).to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        frames = batch.column("frame").to_pylist()
        values = batch.column("Scalars:scalars").to_pylist()
        for f, v in zip(frames, values):
            out[int(f)] = float(v[0])
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    import rerun as rr

    rig = load_rig()
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    rec = rr.RecordingStream("ballplate-test", recording_id="series-readback")
    rec.save(str(path))
    # a start off both axes, so x and y differ and neither is ever 0
    res = run_sim(rig, "pid", duration=1.0, start_xy=(0.07, -0.04), seed=2, sinks=[RerunSink(rig, rec)])
    rec.flush()
    rec.disconnect()
    return res, path


@pytest.mark.parametrize("entity,column,scale", [
    ("/series/ball/x", "truth_x", 1000.0), ("/series/ball/y", "truth_y", 1000.0),
    ("/series/ref/x", "ref_x", 1000.0), ("/series/ref/y", "ref_y", 1000.0),
    ("/series/tilt/roll", "roll", 180.0 / math.pi), ("/series/tilt/pitch", "pitch", 180.0 / math.pi),
])
def test_each_series_is_the_run_records_column_frame_by_frame(run, entity, column, scale):
    res, path = run
    series = read_series(path, entity)
    frames = [r.frame for r in res.records]
    assert sorted(series) == frames  # one value per frame, none missing
    expect = res.array(column) * scale
    got = np.array([series[f] for f in frames])
    assert np.allclose(got, expect, atol=1e-9, rtol=0)


def test_the_error_series_is_ball_minus_reference(run):
    res, path = run
    ex, ey = read_series(path, "/series/error/x"), read_series(path, "/series/error/y")
    dist = read_series(path, "/series/error/distance")
    bx, by = res.array("truth_x"), res.array("truth_y")
    for k, r in enumerate(res.records):
        assert ex[r.frame] == pytest.approx((bx[k] - r.ref.x) * 1000.0, abs=1e-9)
        assert ey[r.frame] == pytest.approx((by[k] - r.ref.y) * 1000.0, abs=1e-9)
        assert dist[r.frame] == pytest.approx(math.hypot(ex[r.frame], ey[r.frame]), abs=1e-9)


def test_the_step_series_are_the_commanded_steps(run):
    res, path = run
    for leg, name in enumerate("ABC"):
        steps = read_series(path, f"/series/steps/{name}")
        assert [steps[r.frame] for r in res.records] == [float(r.steps[leg]) for r in res.records]


def test_a_dropped_ball_is_recorded_in_three_dimensions(tmp_path):
    """The height series is the simulator's ball (centre minus radius, mm) frame by frame; each impact is marked
    once, at the frame its count went up."""
    import rerun as rr

    rig = load_rig()
    path = tmp_path / "drop.rrd"
    rec = rr.RecordingStream("ballplate-test", recording_id="drop-readback")
    rec.save(str(path))
    res = run_sim(rig, "pid", duration=1.5, start_xy=(0.0, 0.0), start_z=0.08, seed=0, sinks=[RerunSink(rig, rec)])
    rec.flush()
    rec.disconnect()
    height = read_series(path, "/series/height/ball")
    frames = [r.frame for r in res.records]
    assert sorted(height) == frames
    truth = (res.array("truth_z") - rig.ball.radius) * 1000.0
    seen = ~np.isnan(truth)  # the truth carries z from the moment the ball left the plate
    got = np.array([height[f] for f in frames])
    assert seen.sum() > 30 and np.allclose(got[seen], truth[seen], atol=1e-9, rtol=0)
    assert got.max() > 60.0  # the drop from 80 mm is seen
    counts = [r.truth.get("impacts", 0) if r.truth else 0 for r in res.records]
    landed = {f for f, a, b in zip(frames[1:], counts, counts[1:]) if b > a} | ({frames[0]} if counts[0] else set())
    assert landed and set(read_series(path, "/series/height/impact")) == landed
