"""The column helpers of the Rerun sink: the trail windows and the buffered frame rows."""

import numpy as np
import pytest

from ballplate.pipeline.rerun_columns import FrameRows, equal_strips, same_colour, strips_array, trailing_windows


def naive_trails(points: np.ndarray, length: int) -> list[np.ndarray]:
    """Frame k's trail as the old sink built it: the last ``length`` points up to k, one list a frame."""
    trail, out = [], []
    for p in points:
        trail.append(tuple(p))
        trail = trail[-length:]
        out.append(np.array(trail))
    return out


@pytest.mark.parametrize("length", [1, 2, 5, 240])
@pytest.mark.parametrize("batches", [[7], [1, 1, 1, 1, 1, 1, 1], [3, 4], [2, 0, 5]])
def test_trails_sent_in_batches_are_each_frames_last_points(length, batches):
    points = np.arange(14, dtype=float).reshape(7, 2) * np.array([1.0, -3.0])
    expect = naive_trails(points, length)
    tail, got, at = np.zeros((0, 2)), [], 0
    for size in batches:
        flat, offsets, tail = trailing_windows(tail, points[at:at + size], length)
        assert len(offsets) == size + 1 and offsets[0] == 0 and offsets[-1] == len(flat)
        got += [flat[offsets[k]:offsets[k + 1]] for k in range(size)]
        at += size
        assert len(tail) == min(at, length - 1)  # never more kept than the next trail needs
    assert len(got) == len(expect)
    for g, e in zip(got, expect):
        assert np.array_equal(g, e)


def test_strips_as_one_arrow_array_are_the_strips():
    import rerun as rr

    flat = np.array([[0, 0], [1, 2], [3, 4], [5, 6]], float)
    arr = strips_array(rr, flat, np.array([0, 1, 4]))
    assert arr.type == rr.components.LineStrip2D.arrow_type()
    assert arr.to_pylist() == [[[0.0, 0.0]], [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]]
    legs = np.arange(12, dtype=float).reshape(2, 2, 3)  # two strips of two 3D points
    arr3 = equal_strips(rr, legs)
    assert arr3.type == rr.components.LineStrip3D.arrow_type()
    assert arr3.to_pylist() == legs.tolist()


def test_frame_rows_come_back_as_named_columns_and_empty_the_buffer():
    rows = FrameRows(("frame", "x", "y"))
    assert rows.take() is None
    rows.add((3, 0.5, -1.0))
    rows.add((4, 0.25, 2.0))
    table = rows.take()
    assert len(table) == 2 and len(rows) == 0
    assert table["frame"].tolist() == [3, 4]
    assert table.xy("x", "y").tolist() == [[0.5, -1.0], [0.25, 2.0]]
    assert rows.take() is None


def test_on_a_real_rig_the_rig_view_closes_every_leg_from_the_steps_alone(tmp_path):
    """No simulator pose (a real rig): the pose comes from forward kinematics of the steps on the sender
    thread, and every logged leg is then rigid: crank tip to plate joint is the rod length, base to tip the
    crank length (the rig's geometry, not the sink's arithmetic)."""
    import dataclasses

    import rerun as rr
    from rerun.chunk import RrdReader

    from ballplate.core.config import load_rig
    from ballplate.evaluation.simulate import run_sim
    from ballplate.pipeline.rerun_sink import RerunSink

    rig = load_rig()
    res = run_sim(rig, "pid", duration=0.5, start_xy=(0.06, -0.03), seed=3)
    records = [dataclasses.replace(r, truth=None) for r in res.records]
    path = tmp_path / "real.rrd"
    rec = rr.RecordingStream("ballplate-test", recording_id="no-truth")
    rec.save(str(path))
    sink = RerunSink(rig, rec)
    sink.start({})
    for r in records:
        sink.frame(r, None)
    sink.end(res)
    rec.flush()
    rec.disconnect()
    g = rig.geometry
    frames = set()
    for chunk in RrdReader(str(path)).stream().filter(content="/rig/rods").to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        frames |= set(batch.column("frame").to_pylist())
        for legs in batch.column("LineStrips3D:strips").to_pylist():
            assert len(legs) == 3
            for tip, joint in legs:
                assert np.linalg.norm(np.subtract(joint, tip)) == pytest.approx(g.rod_mm, abs=0.05)
    assert frames == {r.frame for r in records}
    for chunk in RrdReader(str(path)).stream().filter(content="/rig/cranks").to_chunks():
        if not chunk.is_static:
            for legs in chunk.to_record_batch().column("LineStrips3D:strips").to_pylist():
                for base, tip in legs:
                    assert np.linalg.norm(np.subtract(tip, base)) == pytest.approx(g.crank_mm, abs=0.05)


@pytest.mark.parametrize("n", [0, 1, 1800])
def test_one_colour_a_row_is_the_column_the_sdk_makes_of_a_list_of_that_colour(n):
    import rerun as rr

    colour = (255, 140, 0)
    got = rr.components.ColorBatch(same_colour(colour, n)).as_arrow_array()
    assert got.equals(rr.components.ColorBatch([colour] * n).as_arrow_array())
    assert got.to_pylist() == [0xFF8C00FF] * n  # RGBA, opaque
