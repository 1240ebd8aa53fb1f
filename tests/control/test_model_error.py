"""The design rule: the rig file's sigmas -> the model error -> lqr-rg's governor margin."""

import cmath
import math
from dataclasses import replace

import numpy as np
import pytest

from ballplate.control.controllers.lqr import tilt_limits
from ballplate.control.model_error import (
    GAIN_BOUND,
    LATENCY_BOUND_FRAMES,
    LEVEL_BOUND_DEG,
    SIGMAS,
    bandwidth,
    drive_margin,
    margin_for,
    model_error,
    unknown_model_error,
)
from ballplate.control.registry import make_controller
from ballplate.core.config import RigConfig
from ballplate.evaluation.simulate import run_sim
from ballplate.sim.plant import PLANT_RANGES, Plant

DEFAULT = RigConfig()
ROBUST = 0.383  # lqr-rg's rg_margin


def identified(rig: RigConfig, level=0.005, latency=0.06, gain=0.002) -> RigConfig:
    """``rig`` with the sigmas `identify` writes for the default plant (measured: 0.005 deg, 0.06 frames, 0.2 %)."""
    return rig.replace(plate=replace(rig.plate, level_sigma_deg=level),
                       camera=replace(rig.camera, latency_sigma_frames=latency),
                       ball=replace(rig.ball, gain_sigma=gain))


def test_the_unknown_bounds_are_the_plant_ranges_of_a_real_build():
    # the level error of each axis, uniform in +-0.5 deg
    assert LEVEL_BOUND_DEG == max(abs(v) for v in PLANT_RANGES["roll_offset_deg"])
    assert LEVEL_BOUND_DEG == max(abs(v) for v in PLANT_RANGES["pitch_offset_deg"])
    # the total latency (camera frames + transport) against the file's 1.3 frames
    fps = DEFAULT.camera.fps
    lo = PLANT_RANGES["latency_frames"][0] + PLANT_RANGES["transport_delay_ms"][0] / 1000.0 * fps
    hi = PLANT_RANGES["latency_frames"][1] + PLANT_RANGES["transport_delay_ms"][1] / 1000.0 * fps
    assert LATENCY_BOUND_FRAMES == pytest.approx(max(hi - DEFAULT.camera.latency_frames,
                                                     DEFAULT.camera.latency_frames - lo), abs=0.005)
    # a thin shell's 3/5 against a solid ball's 5/7: 16 % less acceleration per tilt
    assert GAIN_BOUND == pytest.approx(0.16, abs=1e-12)


def test_the_model_error_in_closed_form():
    rig = identified(DEFAULT, level=0.02, latency=0.1, gain=0.01)
    w_c, tilt = 8.0, math.radians(10.0)
    err = model_error(rig, w_c, tilt)
    assert err.level == pytest.approx(math.sin(math.radians(2 * 0.02)) / math.sin(tilt), rel=1e-12)
    assert err.latency == pytest.approx(8.0 * 2 * 0.1 / 60.0, rel=1e-12)
    assert err.gain == pytest.approx(0.02, rel=1e-12)
    unknown = unknown_model_error(rig, w_c, tilt)
    assert unknown.total == pytest.approx(math.sin(math.radians(0.5)) / math.sin(tilt) + 8.0 * 0.84 / 60.0 + 0.16)
    # m0 = robust (1 + unknown): what an exact model may use; a known one gets m0 / (1 + error)
    assert margin_for(ROBUST, err, unknown) == pytest.approx(ROBUST * (1 + unknown.total) / (1 + err.total))
    assert SIGMAS == 2.0


def test_a_sigma_no_better_than_the_bound_keeps_the_robust_margin():
    w_c, tilt = 8.0, math.radians(10.0)
    sloppy = identified(DEFAULT, level=1.0, latency=2.0, gain=0.5)  # k sigma beyond every bound
    err = model_error(sloppy, w_c, tilt)
    assert err == unknown_model_error(sloppy, w_c, tilt)
    assert margin_for(ROBUST, err, unknown_model_error(sloppy, w_c, tilt)) == ROBUST


def test_the_margin_grows_as_each_sigma_shrinks():
    w_c, tilt = 8.0, math.radians(10.0)
    unknown = unknown_model_error(DEFAULT, w_c, tilt)
    last = ROBUST
    for scale in (1.0, 0.3, 0.1, 0.01):
        m = margin_for(ROBUST, model_error(identified(DEFAULT, 0.2 * scale, 0.4 * scale, 0.07 * scale), w_c, tilt),
                       unknown)
        assert m > last
        last = m
    assert last < ROBUST * (1 + unknown.total)  # never more than an exact model's m0


def test_bandwidth_is_the_fastest_pole_that_is_not_a_pure_delay():
    dt = 1 / 60
    poles = [cmath.exp(complex(-3.0, 4.0) * dt), cmath.exp(complex(-3.0, -4.0) * dt), cmath.exp(-0.5 * dt), 0.0]
    assert bandwidth(poles, dt) == pytest.approx(5.0, rel=1e-9)


def test_an_unidentified_rig_keeps_todays_governor_exactly():
    ctrl = make_controller("lqr-rg", DEFAULT, DEFAULT.control_period, None)
    assert ctrl.step_margin == ctrl.p["rg_margin"] == ROBUST
    # a measured level alone (what `bench control`'s known rig has) moves it a little, within the rule
    level_only = DEFAULT.replace(plate=replace(DEFAULT.plate, level_sigma_deg=0.01))
    assert ROBUST < make_controller("lqr-rg", level_only, DEFAULT.control_period, None).step_margin < 0.40


def test_the_identified_rigs_margin_and_the_loop_bandwidth():
    rig = identified(DEFAULT)
    ctrl = make_controller("lqr-rg", rig, rig.control_period, None)
    closed = ctrl.A - ctrl.B @ ctrl.K[None, :]
    w_c = max(abs(cmath.log(z)) for z in np.linalg.eigvals(closed) if abs(z) > 1e-9) / ctrl.dt
    assert 5.0 < w_c < 12.0  # the stiff LQR's closed loop: a few rad/s, well below the 60 fps Nyquist
    tilt = tilt_limits(rig)[0]
    assert ctrl.step_margin == pytest.approx(margin_for(ROBUST, model_error(rig, w_c, tilt),
                                                        unknown_model_error(rig, w_c, tilt)), rel=1e-9)
    assert 0.45 < ctrl.step_margin < 0.52  # identified: most of an exact model's m0 = 0.383 x 1.32


def with_drive(rig: RigConfig, share: float) -> RigConfig:
    """``rig`` with a drive measured at ``share`` of its file's acceleration."""
    return rig.replace(stepper=replace(rig.stepper, drive_accel_steps_s2=share * rig.stepper.max_accel_steps_s2))


def test_a_measured_drive_holds_the_margin_to_what_it_gives_with_the_unidentified_headroom():
    unknown = unknown_model_error(DEFAULT, 7.9, math.radians(10.0))
    e_unknown = unknown.total
    bold = 0.497  # the identified default plant's margin
    # no drive in the file, measured or not: the margin passes through exactly
    assert drive_margin(bold, ROBUST, DEFAULT, unknown, 0.9) == bold
    assert drive_margin(ROBUST, ROBUST, DEFAULT, unknown, 0.9) == ROBUST
    # a 0.46x drive: the prediction's share of the tilt acceleration, times the unidentified rig's headroom,
    # is exactly what the drive gives
    m = drive_margin(bold, ROBUST, with_drive(DEFAULT, 0.46), unknown, 0.9)
    assert ROBUST < m < bold
    assert m * 0.9 * (1.0 + e_unknown) == pytest.approx(0.46, rel=1e-12)
    # a drive that gives what the bold margin asks (0.497 x 0.9 x 1.32 = 0.59 of the file's) changes nothing
    assert drive_margin(bold, ROBUST, with_drive(DEFAULT, 0.60), unknown, 0.9) == bold
    assert drive_margin(bold, ROBUST, with_drive(DEFAULT, 1.02), unknown, 0.9) == bold  # never above the firmware's
    # the slowest drive of a real build (0.4x) keeps the unidentified margin, never less
    assert PLANT_RANGES["accel_scale"][0] == 0.4
    assert drive_margin(bold, ROBUST, with_drive(DEFAULT, 0.40), unknown, 0.9) == ROBUST


def test_lqr_rg_takes_the_drive_into_its_step_margin_and_nothing_else():
    rig = identified(DEFAULT)
    free = make_controller("lqr-rg", rig, rig.control_period, None)
    slow = make_controller("lqr-rg", with_drive(rig, 0.46), rig.control_period, None)
    assert ROBUST < slow.step_margin < free.step_margin
    assert np.array_equal(slow.K, free.K) and slow.w_max == free.w_max  # the LQR itself is the file's
    # the default rig with its drive measured as fast as the file says: today's governor
    assert make_controller("lqr-rg", with_drive(DEFAULT, 1.0), DEFAULT.control_period, None).step_margin == ROBUST


def test_an_identified_nominal_rig_steps_faster_than_the_unidentified_one():
    plant = Plant()
    worst = {}
    for label, rig in (("unidentified", DEFAULT), ("identified", identified(DEFAULT))):
        settles, overs = [], []
        for seed in range(3):
            m = run_sim(rig, None, duration=4.0, start_xy=(0.1, 0.0), seed=seed, plant=plant).metrics
            assert not m["ball_lost"] and m["settling_time_s"] is not None
            settles.append(m["settling_time_s"])
            overs.append(m["overshoot_pct"] or 0.0)
        worst[label] = max(settles)
        assert max(overs) <= 5.0
    assert worst["identified"] < worst["unidentified"] - 0.1
