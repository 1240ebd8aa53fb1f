"""compute_metrics on hand-made runs, every field exact: which truth it takes, the empty run,
the edges of the step/moving decision and of the settling band (found by mutation testing)."""

import math

import numpy as np
import pytest

from ballplate.core.types import BallState, Reference, TiltCommand
from ballplate.pipeline.metrics import MAX_STEPS, compute_metrics, settling_time
from ballplate.pipeline.records import FrameRecord

pytestmark = pytest.mark.exact


def rec(k, x, y=0.0, ref=(0.0, 0.0), truth=None, roll=0.0, pitch=0.0, measured=True, dt=0.1):
    return FrameRecord(frame=k, t=k * dt, t_cmd=k * dt, seen=measured, measured=measured, u=0.0, v=0.0,
                       x_meas=x, y_meas=y, est=BallState(x, y), ref=Reference(*ref),
                       tilt=TiltCommand(roll, pitch), steps=(0, 0, 0), truth=truth)


def test_an_empty_run_has_exactly_these_metrics():
    assert compute_metrics([]) == {"settling_time_s": None, "overshoot_pct": None, "rms_error_mm": None,
                                   "max_tilt_deg": None, "ball_lost": False, "frames": 0, "duration_s": 0.0,
                                   "detection_rate": None}
    assert compute_metrics([], ball_lost=True)["ball_lost"] is True


def test_every_field_of_a_fixed_setpoint_run():
    # from 30 mm to -10 mm (33.33...% overshoot) and back in; tilt 3-4-5 deg at its largest
    xs = [0.03, 0.01, -0.01, -0.0015, 0.0]
    recs = [rec(k, x, roll=math.radians(3.0) if k == 2 else 0.0, pitch=math.radians(4.0) if k == 2 else 0.0,
                measured=k != 1) for k, x in enumerate(xs)]
    m = compute_metrics(recs)
    assert m == {
        "settling_time_s": pytest.approx(0.3), "overshoot_pct": 33.3333,
        "rms_error_mm": pytest.approx(math.sqrt((30 ** 2 + 10 ** 2 + 10 ** 2 + 1.5 ** 2) / 5)),
        "max_tilt_deg": pytest.approx(math.degrees(math.hypot(math.radians(3.0), math.radians(4.0)))),
        "ball_lost": False, "frames": 5, "duration_s": pytest.approx(0.4), "detection_rate": 0.8,
        "initial_error_mm": pytest.approx(30.0), "reference": "fixed"}


@pytest.mark.parametrize("truth,expect_x", [
    ({"x_now": 0.05, "y_now": 0.0, "x": 0.07, "y": 0.0}, 0.05),  # the truth at the command time first
    ({"x": 0.07, "y": 0.0, "x_mm": 60.0, "y_mm": 0.0}, 0.07),  # then the simulator's truth in metres
    ({"x": 0.07, "y": None, "x_mm": 60.0, "y_mm": 0.0}, 0.06),  # then a rendered frame's, in mm
    ({"x_mm": 60.0, "y_mm": None}, 0.02),  # half a truth is none: the estimate
    ({"x": 0.07}, 0.02),
    ({"y": 0.07}, 0.02),
    ({"y_mm": 70.0}, 0.02),
])
def test_the_ball_position_is_the_first_complete_truth_else_the_estimate(truth, expect_x):
    m = compute_metrics([rec(0, 0.02, truth=truth), rec(1, 0.0)])
    assert m["initial_error_mm"] == pytest.approx(expect_x * 1000.0)


def test_a_truth_in_y_is_read_as_y():
    for truth in ({"x_now": 0.0, "y_now": 0.04}, {"x": 0.0, "y": 0.04}, {"x_mm": 0.0, "y_mm": 40.0}):
        m = compute_metrics([rec(0, 0.02, 0.03, truth=truth), rec(1, 0.0)])
        assert m["initial_error_mm"] == pytest.approx(40.0)


def test_ball_lost_when_told_or_when_a_position_is_not_finite():
    ok = [rec(0, 0.01), rec(1, 0.0)]
    assert compute_metrics(ok)["ball_lost"] is False
    assert compute_metrics(ok, ball_lost=True)["ball_lost"] is True
    assert compute_metrics([rec(0, 0.01), rec(1, 0.0, truth={"x": math.nan, "y": 0.0})])["ball_lost"] is True


def test_a_given_setpoint_overrides_a_moving_reference():
    recs = [rec(k, x, ref=(0.01 * k, 0.0)) for k, x in enumerate([0.05, 0.03, 0.012, 0.01, 0.01])]
    m = compute_metrics(recs, setpoint=(0.01, 0.0))
    assert m["reference"] == "fixed" and m["initial_error_mm"] == pytest.approx(40.0)
    # the RMS is against the reference itself: 50, 20, 8, 20, 30 mm off it
    assert m["rms_error_mm"] == pytest.approx(math.sqrt((50 ** 2 + 20 ** 2 + 8 ** 2 + 20 ** 2 + 30 ** 2) / 5))
    assert m["settling_time_s"] == pytest.approx(0.2) and m["overshoot_pct"] == 0.0


def test_a_step_at_the_last_frame_measures_from_the_new_setpoint():
    recs = [rec(0, 0.0), rec(1, 0.0), rec(2, 0.0, ref=(0.03, 0.0))]
    m = compute_metrics(recs)
    assert m["reference"] == "step" and m["initial_error_mm"] == pytest.approx(30.0)
    assert m["step_at_s"] == pytest.approx(0.2)


def test_two_frames_with_different_references_are_a_step():
    m = compute_metrics([rec(0, 0.0), rec(1, 0.0, ref=(0.02, 0.0))])
    assert m["reference"] == "step"


def test_a_reference_change_of_one_nanometre_is_no_step():
    m = compute_metrics([rec(0, 0.02), rec(1, 0.0, ref=(1e-9, 0.0)), rec(2, 0.0, ref=(1e-9, 0.0))])
    assert m["reference"] == "fixed"


def test_up_to_max_steps_jumps_is_a_step_reference_one_more_is_moving():
    def run(jumps):
        refs = [0.01 * min(k, jumps) for k in range(jumps + 3)]
        return compute_metrics([rec(k, 0.0, ref=(r, 0.0)) for k, r in enumerate(refs)])

    assert run(MAX_STEPS)["reference"] == "step"
    assert run(MAX_STEPS + 1)["reference"] == "moving"


def test_under_a_moving_reference_settling_and_overshoot_are_null():
    recs = [rec(k, 0.0, ref=(0.01 * math.sin(k), 0.0)) for k in range(20)]
    m = compute_metrics(recs)
    assert m["reference"] == "moving" and m["settling_time_s"] is None and m["overshoot_pct"] is None
    assert "step_at_s" not in compute_metrics([rec(0, 0.01), rec(1, 0.0)])


def test_a_ball_already_on_the_setpoint_has_no_settling_time_and_no_overshoot():
    m = compute_metrics([rec(k, 0.0) for k in range(4)])
    assert m["initial_error_mm"] == 0.0 and m["settling_time_s"] is None and m["overshoot_pct"] == 0.0


def test_a_step_that_never_settles_has_no_settling_time():
    recs = [rec(0, 0.0), rec(1, 0.0, ref=(0.05, 0.0)), rec(2, 0.01, ref=(0.05, 0.0)), rec(3, 0.02, ref=(0.05, 0.0))]
    m = compute_metrics(recs)
    assert m["reference"] == "step" and m["settling_time_s"] is None


def test_settling_after_a_step_is_counted_from_the_step():
    # step at 1.0 s to 50 mm; in the band for good from 1.5 s: 0.5 s
    recs = [rec(k, 0.0 if k <= 10 else (0.03 if k < 15 else 0.05), ref=(0.0 if k < 10 else 0.05, 0.0))
            for k in range(25)]
    m = compute_metrics(recs)
    assert m["step_at_s"] == pytest.approx(1.0) and m["settling_time_s"] == pytest.approx(0.5)


def test_a_distance_exactly_on_the_band_edge_is_inside():
    t = np.arange(3) * 0.1
    assert settling_time(t, np.array([0.05, 0.002, 0.001]), 0.05) == pytest.approx(0.1)  # band 2 mm


def test_rms_after_the_end_of_the_run_is_none():
    assert compute_metrics([rec(0, 0.01), rec(1, 0.0)], rms_from_s=5.0)["rms_error_mm"] is None
