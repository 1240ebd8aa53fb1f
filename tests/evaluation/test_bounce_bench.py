"""The bounce benchmark: its figures against closed forms, its plants, its bounds, and its command's errors."""

import math
from dataclasses import replace

import pytest
from cli_in_process import run_main, same_as_a_process

from ballplate.control.heave_bounds import heave_limits
from ballplate.core.config import G, load_rig
from ballplate.evaluation.bounce_bench import (
    BOUNCE_RESTITUTION,
    BounceJob,
    Hop,
    Sample,
    bounce_plant,
    case_refusal,
    hop_figures,
    hops_of,
    identified_rig,
    max_steady_apex,
    plant_rig,
    run_job,
    time_to_rest,
)
from ballplate.sim.plant import HELD_OUT_SEEDS, TUNING_SEEDS, random_plant


def still_plate_bounce(h0: float, e: float, dt: float = 1e-4, until: float = 2.0) -> list[Sample]:
    """The closed-form bounce of a ball dropped from ``h0`` on a still plate, sampled every ``dt``:
    hop k has apex e^(2k) h0; it rests once a hop's apex would be under 0.1 mm."""
    samples, t, impacts, apex, start = [], 0.0, 0, h0, 0.0
    speed = math.sqrt(2 * G * h0)
    fall = math.sqrt(2 * h0 / G)  # the drop: from its apex
    end = start + fall
    rolling = False
    while t <= until:
        while not rolling and t > end:
            impacts += 1
            apex *= e * e
            if apex < 1e-4:
                rolling = True
                break
            start, speed = end, math.sqrt(2 * G * apex)
            end = start + 2 * speed / G
        if rolling:
            z = 0.0
        elif impacts == 0:
            z = h0 - 0.5 * G * t * t
        else:
            s = t - start
            z = speed * s - 0.5 * G * s * s
        samples.append(Sample(t, max(z, 0.0), 0.0, 0.0, impacts, False))
        t += dt
    return samples


def test_hops_are_the_flights_between_impacts_with_their_apexes():
    h0, e = 0.04, 0.8
    hops = hops_of(still_plate_bounce(h0, e))
    assert len(hops) > 5
    for k, hop in enumerate(hops[:6]):
        assert hop.apex == pytest.approx(h0 * e ** (2 * k), abs=1e-6)


def test_time_to_rest_is_the_last_moment_a_hop_is_above_1_mm():
    """Closed form: hops k = 0.. with apex H_k = e^2k h0 > 1 mm; the last one lands at t_n (the sum
    of the fall and the hop times) and was last above 1 mm sqrt(2 H/g) - sqrt(2 (H - r)/g) before."""
    h0, e, rest = 0.04, 0.8, 0.001
    samples = still_plate_bounce(h0, e)
    t_land, apex, k = math.sqrt(2 * h0 / G), h0, 0
    while apex * e * e > rest:
        apex *= e * e
        t_land += 2 * math.sqrt(2 * apex / G)
        k += 1
    expected = t_land - (math.sqrt(2 * apex / G) - math.sqrt(2 * (apex - rest) / G))
    assert time_to_rest(samples, 0.0, rest) == pytest.approx(expected, abs=2e-4)
    assert time_to_rest(samples, 0.5, rest) == pytest.approx(expected - 0.5, abs=2e-4)


def test_time_to_rest_is_none_for_a_ball_still_hopping_or_lost():
    samples = still_plate_bounce(0.04, 0.8, until=0.5)
    assert time_to_rest(samples, 0.0) is None
    lost = samples[:-1] + [Sample(samples[-1].t, 0.0, 0.3, 0.0, 0, True)]
    assert time_to_rest(lost, 0.0) is None


def test_hop_figures_skip_the_drop_and_measure_from_the_reference():
    apex = 0.030
    hops = [Hop(0.050, 0.1, 0.0, 0.0), Hop(0.030, 0.3, 0.003, 0.004), Hop(0.034, 0.5, -0.006, 0.008),
            Hop(0.025, 0.7, 0.0, 0.0)]
    fig = hop_figures(hops, apex, lambda t: (0.0, 0.0))
    assert fig["hops"] == 3
    assert fig["apex_rms_mm"] == pytest.approx(math.sqrt((0 + 16 + 25) / 3))
    assert fig["within"] == pytest.approx(1 / 3)  # of 30, 34 and 25 mm only 30 is within 27-33 mm
    assert fig["landing_rms_mm"] == pytest.approx(math.sqrt((25 + 100 + 0) / 3))
    moving = hop_figures(hops, apex, lambda t: (0.01 * t, 0.0))
    assert moving["landing_rms_mm"] == pytest.approx(
        math.sqrt(((3 - 3) ** 2 + 16 + (-6 - 5) ** 2 + 64 + 49) / 3))


def test_bounce_plants_are_the_held_out_plants_with_a_ping_pong_restitution():
    lo, hi = BOUNCE_RESTITUTION
    seeds = list(HELD_OUT_SEEDS[:40])
    assert not set(seeds) & set(TUNING_SEEDS)
    draws = [bounce_plant(s) for s in seeds]
    assert all(lo <= p.restitution <= hi for p in draws)
    assert max(p.restitution for p in draws) - min(p.restitution for p in draws) > 0.5 * (hi - lo)
    base = random_plant(seeds[0])
    assert bounce_plant(seeds[0]).latency_frames == base.latency_frames
    assert bounce_plant(seeds[0]).accel_scale == base.accel_scale
    assert bounce_plant(seeds[0]).restitution == bounce_plant(seeds[0]).restitution


def test_the_highest_steady_apex_is_where_the_speed_bound_closes():
    """Where the plate's speed binds: V = sqrt(2 g H) (1 - e)/(1 + e) = v_max, so H = (v_max (1+e)/(1-e))^2 / 2g."""
    rig = load_rig("bounce")
    slow = rig.replace(stepper=replace(rig.stepper, max_speed_steps_s=600.0))
    e = 0.8
    limits = heave_limits(slow)
    expected = (limits.max_speed * (1 + e) / (1 - e)) ** 2 / (2 * G)
    assert max_steady_apex(slow, e, limits) == pytest.approx(expected, rel=1e-3)


def test_a_rig_whose_acceleration_falls_short_allows_no_steady_apex():
    rig = load_rig("default")  # 0.64 of the bound for a ping-pong ball
    assert max_steady_apex(rig, 0.887) == 0.0


def test_a_plant_s_steppers_scale_the_rig_s_limits():
    rig = load_rig("bounce")
    plant = bounce_plant(HELD_OUT_SEEDS[0])
    real = plant_rig(rig, plant)
    assert real.stepper.max_accel_steps_s2 == pytest.approx(rig.stepper.max_accel_steps_s2 * plant.accel_scale)
    assert real.stepper.max_speed_steps_s == pytest.approx(rig.stepper.max_speed_steps_s * plant.speed_scale)


def test_launch_is_refused_with_its_bound_where_the_heave_cannot_toss_a_resting_ball():
    rig = load_rig("bounce")
    why = case_refusal(rig, "bounce", "launch")
    # a resting ball leaves only when the plate slows faster than g: the bounce rig's heave is short of it
    assert why.startswith("out of reach:") and "of the bound" in why
    assert all(case_refusal(rig, "bounce", case) is None for case in ("steady", "circle", "catch"))
    assert case_refusal(rig, "lqr", "steady").startswith("not available")


def test_one_short_steady_run_bounces_on_a_held_out_plant():
    rig = load_rig("bounce")
    seed = HELD_OUT_SEEDS[0]
    fig = run_job(BounceJob(rig, "steady", seed, "pixy2", 3.0))
    assert fig["seed"] == seed and fig["restitution"] == bounce_plant(seed).restitution
    assert fig["hops"] >= 8  # a 30 mm hop lasts 0.156 s
    assert 0.0 < fig["apex_rms_mm"] < 30.0
    assert fig["accel_over_limit"] > 0 and fig["apex_over_max"] > 0


BAD_INPUT = [
    (["--plants", "0"], "--plants"),
    (["--camera", "webcam"], "--camera"),
    (["--rig", "default"], "cannot bounce"),
    (["--controller", "lqr"], "not a bounce controller"),
    (["--controller", "nosuch"], "unknown controller"),
]


@pytest.mark.parametrize("args, words", BAD_INPUT)
def test_bad_input_is_one_line_and_exit_2(args, words):
    """Through ``main()`` in this process; the first case also as ``python -m ballplate``."""
    code, out, err = run_main(["bench", "bounce", *args])
    assert code == 2, out + err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in err
    if args == BAD_INPUT[0][0]:
        same_as_a_process(["bench", "bounce", *args], code, err)


def test_the_table_says_why_a_case_did_not_run():
    from ballplate.evaluation.bounce_bench import bench_bounce
    from ballplate.evaluation.bounce_table import table

    result = bench_bounce(load_rig("bounce"), plants=1, quick=True, cases=("steady", "launch"))
    steady, launch = result.cases
    assert len(steady.runs) == 1 and not launch.available and launch.runs == []
    text = table(result, markdown=True)
    lost_row = next(line for line in text.splitlines() if line.startswith("| balls lost"))
    assert lost_row.split("|")[2].strip().endswith("of 1") and lost_row.split("|")[3].strip() == "not available"
    assert "out of reach" in text and "catch: the steady bounce" not in text


def test_a_job_survives_pickling_so_an_executor_can_run_it():
    import pickle

    job = BounceJob(load_rig("bounce"), "circle", HELD_OUT_SEEDS[3], "pixy2", 8.0)
    assert pickle.loads(pickle.dumps(job)) == job


def test_the_catch_case_puts_a_bouncing_ball_to_rest_on_a_held_out_plant():
    rig = load_rig("bounce")
    fig = run_job(BounceJob(rig, "catch", HELD_OUT_SEEDS[0], "pixy2", 6.0))
    # three seconds of a 40 mm bounce, then the catch: at rest (no hop over 1 mm) within the target's 1.5 s
    assert not fig["lost"] and fig["hops"] > 10
    assert fig["rest_s"] is not None and 0.0 < fig["rest_s"] <= 1.5


def test_local_processes_give_the_same_rows_as_this_process():
    from ballplate.evaluation.bounce_bench import bench_bounce
    from ballplate.evaluation.executor import SweepExecutor

    rig = load_rig("bounce")
    here = bench_bounce(rig, plants=2, quick=True, cases=("catch",))
    with SweepExecutor(2) as pool:
        there = bench_bounce(rig, plants=2, quick=True, cases=("catch",), executor=pool)
    assert len(here.cases[0].runs) == 2 and here.cases[0].runs == there.cases[0].runs


def test_a_bounce_that_decayed_to_a_balanced_ball_is_counted_apart_from_the_lost():
    from ballplate.evaluation.bounce_bench import BounceBench, CaseResult
    from ballplate.evaluation.bounce_table import table

    base = {"restitution": 0.8, "hops": 10, "apex_rms_mm": 1.0, "within": 1.0, "landing_rms_mm": 1.0,
            "accel_over_limit": 0.5, "apex_over_max": 0.2, "feasible": True}
    runs = [{**base, "seed": 1, "lost": False, "decayed_s": 4.0},   # bounced 4 s, then balanced
            {**base, "seed": 2, "lost": False, "decayed_s": None},  # still bouncing at the end
            {**base, "seed": 3, "lost": False, "decayed_s": 10.0},
            {**base, "seed": 4, "lost": True, "decayed_s": None}]
    bench = BounceBench(load_rig("bounce"), "pixy2", 4, (1, 4), True, [CaseResult("steady", runs)])
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip() for line in table(bench).splitlines()
            if line.startswith("| ") and not line.startswith("| figure")}
    assert rows["balls lost"] == "1 of 4"
    assert rows["bounce decayed to rest and the ball balanced (not lost, not bouncing at the end)"] == "2 of 4"
    # the median of 4 s and 10 s, and the shorter
    assert rows["bouncing time before it decayed, last hop over 1 mm (s), median / shortest"] == "7.0 / 4.0"


def test_follow_lag_finds_a_pure_delay_of_a_held_command():
    import numpy as np

    from ballplate.evaluation.bounce_bench import follow_lag

    # a command held between 60 Hz frames, and a plate that is exactly that command 23 ms later
    frame = 1.0 / 60.0
    t = np.arange(0.0, 2.0, 0.001)
    held = lambda ts: 0.003 * np.sin(2 * np.pi * 6.4 * np.floor(ts / frame) * frame)  # noqa: E731
    assert follow_lag(t, held(t), held(t - 0.023)) == pytest.approx(0.023, abs=0.0006)
    assert follow_lag(t, held(t), held(t)) == pytest.approx(0.0, abs=0.0006)
    assert follow_lag(t, np.full_like(t, 0.03775), held(t)) is None  # a command that never moved
    assert follow_lag(t, held(t), held(t - 0.023), longest=0.01) is None  # no lag within the range fits


def test_a_plant_s_drive_is_identified_from_its_positions_and_written_into_the_rig_file():
    rig = load_rig("bounce")
    seed = HELD_OUT_SEEDS[3]  # a weak drive: 0.41 of the file's acceleration
    plant = bounce_plant(seed)
    got = identified_rig(rig, plant, seed)
    # within the fit's grid step (2 % of the file's acceleration) of what the plant's steppers give
    assert abs(got.stepper.drive_accel_steps_s2 - plant.max_accel(rig)) <= 0.02 * rig.stepper.max_accel_steps_s2
    assert got.replace(stepper=rig.stepper) == rig  # nothing else written


def test_a_plant_under_the_bound_is_out_of_reach_not_a_failure_of_the_planner():
    from ballplate.evaluation.bounce_bench import BounceBench, CaseResult
    from ballplate.evaluation.bounce_table import table

    base = {"restitution": 0.8, "hops": 10, "apex_rms_mm": 1.0, "within": 1.0, "landing_rms_mm": 1.0,
            "accel_over_limit": 0.5, "apex_over_max": 0.2, "lost": False, "drive_accel": 3.0,
            "identified_accel": 2.9, "bound_accel": 2.18}
    runs = [{**base, "seed": 1, "decayed_s": None, "feasible": True, "drive_over_bound": 1.3},
            {**base, "seed": 2, "decayed_s": 0.9, "feasible": False, "drive_over_bound": 0.95},
            {**base, "seed": 3, "decayed_s": 2.0, "feasible": True, "drive_over_bound": 1.1}]
    text = table(BounceBench(load_rig("bounce"), "pixy2", 3, (1, 3), True, [CaseResult("steady", runs)]))
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip() for line in text.splitlines()
            if line.startswith("| ") and line.count("|") == 3}
    assert rows["still bouncing at the run's end, of the plants the physics admits"] == "1 of 2"
    assert rows["the plant's heave acceleration over the bound 2 g (1 - e) / (1 + e), median / lowest"] == "1.10 / 0.95"
    plant2 = next(line for line in text.splitlines() if line.startswith("| 2 |"))
    assert "out of reach" in plant2 and "decayed after 0.9 s" in plant2 and "0.95" in plant2
