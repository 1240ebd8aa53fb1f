"""The control benchmark: its bounds against closed forms, and the CLI end to end."""

import math

import pytest

from ballplate.control.bounds import min_push_excursion, plant_bound, time_optimal_tilt_only, time_optimal_with_actuator
from ballplate.evaluation.held_out import KNOWN_LEVEL_SIGMA_DEG, held_out, held_out_bounds, held_out_passes, known_rig
from ballplate.evaluation.scenarios import recover_time
from ballplate.cli import main
from ballplate.core.config import G, from_dict, load_rig

RIG = load_rig("default")


def test_tilt_only_bound_is_bang_bang():
    a = 5 / 7 * G * math.sin(math.radians(10))
    assert time_optimal_tilt_only(RIG, 0.1) == pytest.approx(2 * math.sqrt(0.1 / a))


def test_actuator_bound_is_slower_and_tends_to_bang_bang_with_fast_steppers():
    slow = time_optimal_with_actuator(load_rig("paper"), 0.1)
    mid = time_optimal_with_actuator(RIG, 0.1)
    fast_rig = from_dict({"stepper": {"max_speed_steps_s": 1e6, "max_accel_steps_s2": 1e9},
                          "loop": {"max_tilt_rate_deg_s": 1e5}})
    fast = time_optimal_with_actuator(fast_rig, 0.1)
    bang = time_optimal_tilt_only(RIG, 0.1)
    assert slow > mid > fast >= bang - 1e-9
    assert fast == pytest.approx(bang, abs=3 * fast_rig.control_period)


def test_push_bound_with_fast_steppers_is_the_braking_distance():
    fast_rig = from_dict({"stepper": {"max_speed_steps_s": 1e6, "max_accel_steps_s2": 1e9},
                          "loop": {"max_tilt_rate_deg_s": 1e5}})
    a = 5 / 7 * G * math.sin(math.radians(10))
    got = min_push_excursion(fast_rig, 0.3, coast_s=0.05)
    dt = fast_rig.control_period  # a command acts from the next period on
    assert got == pytest.approx(0.3 * (0.05 + dt) + 0.3 ** 2 / (2 * a), rel=0.02)
    assert min_push_excursion(load_rig("paper"), 0.3, 0.05) > got


def test_recover_time():
    import numpy as np

    t = np.arange(10.0)
    d = np.array([0, 0, 5, 4, 3, 1, 0.5, 0.2, 0.1, 0.1])
    assert recover_time(t, d, 2.0, 1.0) == pytest.approx(3.0)
    assert recover_time(t, np.full(10, 5.0), 2.0, 1.0) is None


def test_cli_bench_control_writes_markdown(tmp_path, capsys):
    out = tmp_path / "bench.md"
    # two held-out plants, not --quick's ten: the held-out rows are checked below on lqr
    assert main(["bench", "control", "--quick", "--rig", "default", "--controllers", "lqr-rg",
                 "--held-out-plants", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "step 100 mm: settling 2% (s), worst of the seeds" in printed and "time-optimal" in printed
    md = out.read_text()
    assert "| metric | lqr-rg |" in md
    row = next(line for line in md.splitlines() if line.startswith("| estimator + controller CPU per frame, p99"))
    p99_us = float(row.split("|")[2])
    # a figure the benchmark measured (387 us when the issue was filed), inside the frame period the
    # loop must keep; a tighter bound would be a timed assertion on a shared, noisy machine
    assert 0 < p99_us < 16_700


def test_cli_bench_unknown_controller_is_one_line(capsys):
    assert main(["bench", "control", "--controllers", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown controller 'nope'" in err and "\n" not in err


def test_held_out_section_runs_on_held_out_seeds_and_reports_percentiles(capsys):
    from ballplate.sim.plant import HELD_OUT_SEEDS, TUNING_SEEDS

    figures = held_out(RIG, "lqr", plants=3)
    assert figures["ho_plants"] == 3 and figures["ho_seeds"] == (HELD_OUT_SEEDS[0], HELD_OUT_SEEDS[2])
    assert figures["ho_seeds"][0] not in TUNING_SEEDS
    settles = [figures[k] for k in ("ho_settle_median_s", "ho_settle_p90_s", "ho_settle_worst_s")]
    finite = [v for v in settles if v is not None]
    assert finite == sorted(finite)  # median <= p90 <= worst
    assert figures["ho_lost"] >= 0 and figures["ho_overshoot_worst_pct"] >= figures["ho_overshoot_median_pct"]
    assert main(["bench", "control", "--quick", "--rig", "default", "--controllers", "lqr",
                 "--held-out-plants", "2"]) == 0
    printed = capsys.readouterr().out
    assert "held-out plants: settling, 90th percentile (s)" in printed and "seeds 10000-10001" in printed
    assert "held-out, level and ball known: targets met" in printed
    assert main(["bench", "control", "--held-out-plants", "-1"]) == 2


def test_a_plant_that_never_settles_counts_as_infinitely_slow():
    import numpy as np

    f = {"ho_lost": 0, "ho_settle_median_s": 1.0, "ho_settle_p90_s": 1.5, "ho_settle_worst_s": None}
    assert not held_out_passes(f)
    f["ho_settle_worst_s"] = 2.9
    assert held_out_passes(f)
    f["ho_lost"] = 1
    assert not held_out_passes(f)
    assert np.percentile([1.0, np.inf], 50, method="higher") == np.inf


def test_plant_bound_is_the_delay_plus_the_time_optimal_move_at_the_plants_own_limits():
    from ballplate.sim.plant import Plant

    nominal = time_optimal_with_actuator(RIG, 0.1)
    same = Plant(latency_frames=1.0, transport_delay_ms=5.0, latency_jitter_ms=0.0)
    assert plant_bound(RIG, same) == pytest.approx(nominal + RIG.camera.frame_period + 0.005)
    slow = Plant(latency_frames=1.0, transport_delay_ms=5.0, max_accel_steps_s2=RIG.stepper.max_accel_steps_s2 * 0.4)
    # 40 % of the acceleration: the tilt takes longer to build, the move is slower
    assert plant_bound(RIG, slow) > plant_bound(RIG, same) + 0.1
    bounds = held_out_bounds(RIG, 2)
    figures = held_out(RIG, "lqr", plants=2, bounds=bounds)
    assert figures["ho_bound_worst_s"] == pytest.approx(max(bounds))
    assert figures["ho_ratio_worst"] is None or figures["ho_ratio_worst"] >= 1.0


def test_the_known_rig_is_the_config_with_the_plants_level_and_ball_written_in():
    from ballplate.sim.plant import Plant

    plant = Plant(roll_offset_deg=0.3, pitch_offset_deg=-0.2, hollow=True, latency_frames=1.5)
    known = known_rig(RIG, plant)
    assert known.plate.level_offset_roll_deg == 0.3 and known.plate.level_offset_pitch_deg == -0.2
    assert known.plate.level_sigma_deg == KNOWN_LEVEL_SIGMA_DEG > 0
    assert known.ball.hollow is True and RIG.ball.hollow is False
    assert known.camera == RIG.camera and known.stepper == RIG.stepper  # only what identify measures
    assert known_rig(RIG, Plant()).ball == RIG.ball  # a plant that keeps the config's ball
