"""``identify``'s restitution: closed-form bounces, the recorded bounce1 against its plant's truth, the
command; a recorded Pixy2 bounce against the simulator's restitution, and the drive figure the rig file
carries back to ``balance --bounce``."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cli_in_process import run_main

from ballplate.calibration.restitution import BounceTrack, ballistic_flights, restitution_from_track

ROOT = Path(__file__).resolve().parents[2]
BOUNCE1 = ROOT / "datasets" / "bounce1"
G = 9.81
HOME, RADIUS, FPS = 0.0377, 0.020, 60.0


def _track(ball_world, plate, duration: float, phase: float = 0.003) -> BounceTrack:
    """Samples at the camera's rate of a ball (world centre height) over a plate (its height), the
    drive's positions every 0.1 ms."""
    t = np.arange(phase, duration, 1.0 / FPS)
    fine = np.arange(0.0, duration, 1e-4)
    plate_t = np.array([plate(s) for s in t])
    return BounceTrack(t, np.array([ball_world(s) for s in t]) - plate_t, plate_t, fine,
                       np.array([plate(s) for s in fine]), RADIUS)


def steady_bounce(e: float, apex: float):
    """The least-acceleration steady bounce: impacts every T = 2u/g at the home height, the plate rising
    at V = u (1 - e)/(1 + e) at each, its speed a triangle V -> -V -> V (docs/reference/bounce-feasibility.md)."""
    u = math.sqrt(2 * G * apex)
    period, speed = 2 * u / G, u * (1 - e) / (1 + e)
    slope = 4 * speed / period

    def plate(t):
        s = t % period
        if s <= period / 2:
            return HOME + speed * s - 0.5 * slope * s * s
        r = period - s
        return HOME - speed * r + 0.5 * slope * r * r  # mirrored: at home moving up at V when r = 0

    def ball(t):
        s = t % period
        return HOME + RADIUS + u * s - 0.5 * G * s * s

    return ball, plate, speed


def still_plate_drop(e: float, h0: float):
    """A drop from h0 on a plate held at home: hop k rises to e^2k h0."""
    def ball(t):
        fall = math.sqrt(2 * h0 / G)
        if t < fall:
            return HOME + RADIUS + h0 - 0.5 * G * t * t
        start, v = fall, e * G * fall
        while t > start + 2 * v / G:
            start, v = start + 2 * v / G, e * v
            if v < 0.01:  # the hops' times sum to a finite time: after it the ball rests
                return HOME + RADIUS
        s = t - start
        return HOME + RADIUS + v * s - 0.5 * G * s * s

    return ball, (lambda t: HOME)


@pytest.mark.parametrize("e", [0.75, 0.87])
def test_a_steady_bounce_gives_its_restitution_once_the_plate_s_heave_speed_is_taken_out(e):
    """In a steady bounce the ball leaves as fast as it came (v_out = v_in): a still-plate reading
    would say 1. With the plate rising at V: e = (v_out - V) / (v_in + V). The plate's speed is read
    over +-dt of the drive's positions, across the turn of its acceleration a = 4 V / T at the impact:
    V low by up to a dt / 2, e high by (1 + e) / (v_in + V) times that."""
    from ballplate.calibration.restitution import PLATE_SPEED_DT

    apex = 0.030
    ball, plate, speed = steady_bounce(e, apex)
    est = restitution_from_track(_track(ball, plate, 3.0))
    assert est.impacts >= 15
    u = math.sqrt(2 * G * apex)
    accel = 4 * speed / (2 * u / G)
    bound = (1 + e) / (u + speed) * accel * PLATE_SPEED_DT / 2
    assert 0.0 <= est.value - e <= bound + 1e-4, (est.value - e, bound)
    assert est.naive == pytest.approx(1.0, abs=2e-3)


def test_impacts_timed_within_the_sequence_fit_s_floor_are_not_fitted_again(monkeypatch):
    """The hops' fitted sequence never claims less than SIGMA_FLOOR: where the impacts timed flight by
    flight are determined more closely, it cannot win, and is not run."""
    from ballplate.calibration import restitution
    from ballplate.calibration.hop_sequence import SIGMA_FLOOR

    ball, plate, _ = steady_bounce(0.87, 0.030)
    track = _track(ball, plate, 3.0)
    timed = restitution_from_track(track)
    assert timed.determined and timed.sigma <= SIGMA_FLOOR

    def not_run(*args, **kwargs):
        raise AssertionError("the sequence was fitted")

    monkeypatch.setattr(restitution, "fit_sequence", not_run)
    assert restitution.restitution_of_bounce(track) == timed


def test_a_drop_on_a_still_plate_gives_the_ratio_of_successive_impact_speeds():
    ball, plate = still_plate_drop(0.9, 0.080)
    est = restitution_from_track(_track(ball, plate, 1.3))
    assert est.impacts >= 3
    assert est.value == pytest.approx(0.9, abs=1e-6)  # exact arcs, a still plate: nothing to approximate
    assert est.naive == pytest.approx(est.value, abs=1e-9)  # the plate did not move


def test_a_resting_ball_whose_height_reads_a_step_high_is_no_flight():
    """A Pixy2 block a pixel too small reads the resting ball several mm up for a while; no arc of
    curvature -g fits a flat run, so nothing is taken for a flight."""
    t = np.arange(0.0, 2.0, 1.0 / FPS)
    z = np.where((t > 0.5) & (t < 0.8), RADIUS + 0.0072, RADIUS)
    track = BounceTrack(t, z, np.full_like(t, HOME), t, np.full_like(t, HOME), RADIUS)
    assert ballistic_flights(track) == []


def test_bounce1_gives_its_plant_s_restitution_within_its_uncertainty():
    """datasets/bounce1 was recorded on a plant with restitution 0.87 (its metadata), the controller
    told 0.8; the heights are the OpenCV sim camera's, a few mm good."""
    from ballplate.calibration.identification import read_recording
    from ballplate.calibration.restitution import identify_restitution

    truth = json.loads((BOUNCE1 / "meta.json").read_text())["plant_restitution"]
    rig = read_recording(BOUNCE1).rig
    est = identify_restitution(BOUNCE1, rig)
    assert est.determined and est.impacts >= 20
    assert 0.0 < est.sigma < 0.02
    assert abs(est.value - truth) <= max(3 * est.sigma, 0.005)
    assert abs(est.naive - truth) > 0.1  # without the heave correction it would be far off


def test_identify_prints_and_writes_the_restitution(tmp_path):
    out = tmp_path / "rig.toml"
    # through main() in this process: tests/app/test_identify.py runs identify as a process
    code, printed, err = run_main(["identify", str(BOUNCE1), "--out", str(out)])
    assert code == 0, printed + err
    line = next(s for s in printed.splitlines() if s.strip().startswith("restitution"))
    value = float(line.split()[1])
    assert abs(value - 0.87) < 0.02 and "timed impacts" in line
    assert f"restitution = {value:.3f}" in out.read_text()


def _record_bounce(tmp_path, name: str, plant: str, seconds: float, rig: str = "bounce", seed: int = 0) -> Path:
    """A Pixy2 bounce at 30 mm recorded in the simulator on the plant ``plant`` (a [plant] table's body)."""
    plant_file = tmp_path / f"{name}.plant.toml"
    plant_file.write_text("[plant]\n" + plant)
    out = tmp_path / name
    code, printed, err = run_main(["balance", "--sim", "--rig", rig, "--bounce", "30", "--duration", str(seconds),
                                   "--plant", str(plant_file), "--seed", str(seed), "--record", str(out)])
    assert code == 0, printed + err
    return out


def test_the_first_bounce_a_user_records_gives_its_plant_s_restitution(tmp_path):
    """The nominal plant (restitution 0.8) with the Pixy2: the bounce decays within about seven impacts,
    too short and coarse a hop for an arc per flight; the hops fitted as one sequence give 0.8."""
    from ballplate.calibration.identification import read_recording
    from ballplate.calibration.restitution import identify_restitution

    path = _record_bounce(tmp_path, "first", "restitution = 0.8\n", 3.0)
    rec = read_recording(path)
    est = identify_restitution(path, rec.rig, rec)
    assert est.determined, est.line()
    assert "hops fitted as one sequence" in est.line()
    assert abs(est.value - 0.8) <= 0.02, est.line()


def test_identify_s_rig_file_carries_the_drive_figure_balance_bounce_plans_with(tmp_path):
    """A plant whose steppers reach 0.8 of the firmware's acceleration: the bounce's recording is too short
    for the rolling fit, yet the rig file identify writes holds the drive's acceleration (and the
    restitution), and `balance --bounce` on that file plans its strokes at the heave that acceleration gives."""
    import tomllib

    from ballplate.calibration.rig_file import resolve_rig
    from ballplate.control.heave_bounds import heave_limits

    path = _record_bounce(tmp_path, "slow", "restitution = 0.85\nmax_accel_steps_s2 = 120000\n", 4.0)
    rig_file = tmp_path / "identified.toml"
    code, printed, err = run_main(["identify", str(path), "--out", str(rig_file)])
    assert code == 0, printed + err
    written = tomllib.loads(rig_file.read_text())
    assert abs(written["stepper"]["drive_accel_steps_s2"] - 120000) <= 0.05 * 120000
    assert written["stepper"]["max_accel_steps_s2"] == 150000  # the firmware's limit is kept
    assert abs(written["ball"]["restitution"] - 0.85) <= 0.03
    again = _record_bounce(tmp_path, "again", "restitution = 0.85\nmax_accel_steps_s2 = 120000\n", 1.0,
                           rig=str(rig_file))
    planned = json.loads((again / "meta.json").read_text())["run"]["params"]["drive_heave_accel"]
    rig = resolve_rig(str(rig_file))
    slow = rig.replace(stepper=replace(rig.stepper, max_accel_steps_s2=written["stepper"]["drive_accel_steps_s2"]))
    assert planned == pytest.approx(heave_limits(slow).max_accel, rel=1e-9)
    assert planned < heave_limits(rig).max_accel  # the firmware's limit would have planned faster strokes


def test_a_bounce_too_short_for_both_fits_is_one_line_naming_both_reasons(tmp_path):
    """Plant 0.75, seed 1: the bounce dies after two hops, and 3 s hold too little rolling: exit 2 with
    one line that says why the rolling fit and why the restitution are not determined, no rig file."""
    path = _record_bounce(tmp_path, "short", "restitution = 0.75\n", 3.0, seed=1)
    out = tmp_path / "rig.toml"
    code, printed, err = run_main(["identify", str(path), "--out", str(out)])
    assert code == 2 and not out.exists()
    line = err.strip()
    assert "\n" not in line and "Traceback" not in err
    assert "too little data" in line and "the restitution: only 2 hops rise above the heights' noise" in line
