"""Datasets in 3D: the ball's height, vertical speed and mode, the measured z and the commanded heave.

Recorded where a run has them, read back into the observation, carried by batch
only for a dataset that has them (a flat dataset's rows and expectation do not move).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ballplate.core.config import G, load_rig
from ballplate.core.types import Block, Observation, PoseCommand, TiltCommand
from ballplate.pipeline.dataset_sink import DatasetSink
from ballplate.pipeline.expected_rows import row_differences
from ballplate.pipeline.records import FrameRecord
from ballplate.sources.dataset import DatasetSource
from ballplate.sources.dataset_format import DatasetReader, DatasetWriter

ROOT = Path(__file__).resolve().parents[2]
META = {"source": {"kind": "test"}, "fps": 60.0, "width_px": 32, "height_px": 24, "synthetic": True}
VERTICAL = {"z_mm": 61.25, "vz_mm_s": -350.5, "mode": "flight", "impacts": 2}


def _obs(i: int, truth: dict | None = None, z_mm: float | None = None) -> Observation:
    return Observation(t=i / 60, frame_index=i, pixel=(10.0 + i, 5.0), blocks=[Block(1, 10.0 + i, 5.0, 9, 9)],
                       truth=truth, z_mm=z_mm)


def test_vertical_fields_round_trip_and_old_rows_read_without_them(tmp_path):
    path = tmp_path / "drop"
    with DatasetWriter(path, META) as w:
        w.write_frame(_obs(0, {"x": 0.0, **VERTICAL}, z_mm=60.5), roll_deg=1.5, pitch_deg=-0.5, heave_mm=52.0)
        w.write_frame(_obs(1, {"x": 0.0}), roll_deg=0.0, pitch_deg=0.0)  # a flat row, as every old dataset's
    first, second = DatasetReader(path).observations()
    assert first.z_mm == 60.5 and first.truth["mode"] == "flight" and first.truth["impacts"] == 2
    assert first.commanded == PoseCommand(math.radians(1.5), math.radians(-0.5), 0.052)
    assert second.z_mm is None and second.commanded.heave is None  # home: the tilt-only command it was


@pytest.mark.parametrize("change, why", [
    ({"z_mm": "high"}, "z_mm"),
    ({"heave_mm": math.inf}, "heave_mm"),
    ({"truth": {**VERTICAL, "mode": "hovering"}}, "truth: mode 'hovering'"),
    ({"truth": {**VERTICAL, "vz_mm_s": None, "z_mm": True}}, "truth: z_mm"),
    ({"truth": {**VERTICAL, "impacts": -1}}, "truth: impacts"),
])
def test_a_malformed_vertical_field_skips_its_row_with_the_reason(tmp_path, change, why):
    path = tmp_path / "bad"
    with DatasetWriter(path, META) as w:
        w.write_frame(_obs(0))
    good = json.loads((path / "frames.jsonl").read_text())
    bad = {**good, "frame": 1, **change}
    with open(path / "frames.jsonl", "a") as fh:
        fh.write(json.dumps(bad).replace("Infinity", "1e999") + "\n")
    reader = DatasetReader(path)
    assert len(list(reader.rows())) == 1 and reader.bad_lines == 1
    assert why in reader.bad_reasons[0], reader.bad_reasons


def _record(est=None, tilt=None, truth=None) -> FrameRecord:
    return FrameRecord(frame=0, t=0.0, t_cmd=0.0, seen=True, measured=True, u=1.0, v=2.0, x_meas=0.0,
                       y_meas=0.0, est=est, ref=None, tilt=tilt, steps=(1, 2, 3), truth=truth)


def test_the_recording_sink_writes_the_measured_z_and_the_commanded_plate_height(tmp_path):
    rig = load_rig()
    sink = DatasetSink(str(tmp_path / "rec"), {**META, "rig": rig.to_dict()})
    sink.frame(_record(tilt=TiltCommand(0.01, 0.0)), _obs(0, z_mm=20.4))
    sink.frame(_record(tilt=PoseCommand(0.0, 0.0, 0.0425)), _obs(1))
    sink.writer.close()
    first, second = DatasetReader(tmp_path / "rec").rows()
    assert first["z_mm"] == 20.4 and first["heave_mm"] == rig.geometry.home_height_mm
    assert "z_mm" not in second and second["heave_mm"] == 42.5


def test_has_vertical_tells_a_drop_from_a_flat_run():
    assert DatasetSource(ROOT / "datasets" / "drop1").has_vertical
    assert not DatasetSource(ROOT / "datasets" / "run1").has_vertical


def _rows(**cols) -> list[dict]:
    return [{"frame": 0, "detected": 1, "u_px": 1.0, "steps": [1, 2, 3], **cols}]


def test_vertical_columns_are_compared_where_either_side_has_them():
    vertical = {"z_mm": 40.0, "truth_z_mm": 41.0, "truth_vz_mm_s": 0.0, "mode": "flight", "impacts": 1}
    assert row_differences(_rows(), _rows()) == []  # a flat expectation against flat rows
    assert any("column z_mm unexpected" in d for d in row_differences(_rows(), _rows(**vertical)))
    assert any("column mode missing" in d for d in row_differences(_rows(**vertical), _rows()))
    moved = row_differences(_rows(**vertical), _rows(**{**vertical, "mode": "impact", "truth_z_mm": 41.5}))
    assert any("mode expected 'flight', got 'impact'" in d for d in moved)
    assert any("truth_z_mm expected 41.0, got 41.5" in d for d in moved)
    assert row_differences(_rows(**vertical), _rows(**{**vertical, "z_mm": 40.005})) == []  # within 0.01 mm
    # the estimator gaining a height is new output, not a regression; losing or moving it is one
    with_est = {**vertical, "est_z_mm": 39.0, "est_vz_mm_s": 0.0, "est_mode": "flight"}
    assert row_differences(_rows(**vertical), _rows(**with_est)) == []
    assert any("column est_z_mm missing" in d for d in row_differences(_rows(**with_est), _rows(**vertical)))
    assert any("est_z_mm expected 39.0" in d
               for d in row_differences(_rows(**with_est), _rows(**{**with_est, "est_z_mm": 38.0})))


def test_a_dropped_ball_records_free_fall_truth_until_its_first_impact():
    """z(t) = h - g t^2 / 2 and vz = -g t of the centre until it lands at sqrt(2 h / g): exactly while
    the motors have not moved; within 0.05 mm / 1 mm/s once the controller's small corrections move
    the plate's surface under the ball (z is measured from the surface)."""
    meta = json.loads((ROOT / "datasets" / "drop1" / "meta.json").read_text())
    radius_mm, h_mm = meta["rig"]["ball"]["diameter_mm"] / 2.0, meta["run"]["start_mm"][2]
    landing_s = math.sqrt(2.0 * h_mm / 1000.0 / G)
    falling = [r for r in DatasetReader(ROOT / "datasets" / "drop1").rows() if r["received_t_s"] < landing_s]
    assert len(falling) == 7  # frames at 1/60 ... 7/60 s before the landing at 0.1277 s
    still = falling[0]["drive_steps"]
    exact = 0
    for row in falling:
        t, truth = row["received_t_s"], row["truth"]
        assert truth["mode"] == "flight" and truth["impacts"] == 0
        plate_still = row["drive_steps"] == still
        exact += plate_still
        z_tol, vz_tol = (1e-6, 1e-6) if plate_still else (0.05, 1.0)
        assert truth["z_mm"] == pytest.approx(radius_mm + h_mm - 0.5 * G * t * t * 1000.0, abs=z_tol)
        assert truth["vz_mm_s"] == pytest.approx(-G * t * 1000.0, abs=vz_tol)
    assert exact >= 2


def test_a_ball_that_never_leaves_the_plate_keeps_the_flat_truth_keys():
    from ballplate.sim.pixy2 import SimPixy2
    from ballplate.sim.rig import SimRig
    from ballplate.sim.source import SimulatedSource

    rig = load_rig()
    flat = SimulatedSource(sim := SimRig(rig, start_xy=(0.05, 0.0)), SimPixy2(sim)).open()
    assert all(not {"z_mm", "mode"} & set(flat.read().truth) for _ in range(30))
    drop = SimulatedSource(sim := SimRig(rig, start_xy=(0.0, 0.0), start_z=0.03), SimPixy2(sim)).open()
    truths = [drop.read().truth for _ in range(60)]
    assert all({"z_mm", "vz_mm_s", "mode", "impacts"} <= set(t) for t in truths)
    assert truths[0]["mode"] == "flight" and truths[-1]["impacts"] > 0


def test_a_simulated_drop_gives_its_run_the_vertical_truth_columns():
    """The run's truth_z starts at the drop height plus the radius less g t^2 / 2 and ends at the radius."""
    from ballplate.evaluation.simulate import run_sim

    rig = load_rig()
    result = run_sim(rig, "pid", duration=2.0, start_xy=(0.0, 0.0), start_z=0.05)
    z, t = result.array("truth_z"), result.array("t")
    assert z[0] == pytest.approx(0.05 + rig.ball.radius - 0.5 * G * t[0] ** 2, abs=1e-7)
    assert z[-1] == pytest.approx(rig.ball.radius, abs=1e-12)
    flat = run_sim(rig, "pid", duration=0.5, start_xy=(0.05, 0.0))
    assert np.isnan(flat.array("truth_z")).all()
