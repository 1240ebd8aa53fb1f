"""The latency a simulated recording truly has: the plate's lag behind a model of it, against a known
shift, and on the simulator against the plant's own transport delay and backlash."""

import numpy as np
import pytest

from ballplate.api import BalanceOptions, balance
from ballplate.evaluation.latency_truth import backlash_lag_frames, lag_behind, live_latency_frames, true_latency_frames
from ballplate.link.frame_clock import BoardFrameClock
from ballplate.sim.plant import Plant

PERIOD = 1.0 / 60.0


@pytest.mark.parametrize("shift", [0.0, 0.0083, -0.0042, 0.0371])
def test_the_lag_is_the_shift_that_lays_the_model_onto_the_true_tilt(shift):
    grid = np.arange(-1.0, 12.0, 0.002)
    model_roll = 0.01 * np.sin(2 * np.pi * 0.96 * grid) + 0.004 * np.sin(2 * np.pi * 2.3 * grid + 1.0)
    model_pitch = 0.012 * np.sin(2 * np.pi * 0.7 * grid + 0.3)
    t = np.arange(0.0, 10.0, PERIOD) + 0.003
    # the plate as the model has it, ``shift`` later, with its level error on top
    roll = np.interp(t - shift, grid, model_roll) + 0.004
    pitch = np.interp(t - shift, grid, model_pitch) - 0.003
    assert lag_behind(t, roll, pitch, grid, model_roll, model_pitch) == pytest.approx(shift, abs=1e-4)


def _recorded(tmp_path, name, **plant):
    path = tmp_path / name
    balance(BalanceOptions(trajectory="wobble:60:5:4:0.7", duration_s=10.0, record=str(path), seed=4,
                           plant=Plant(latency_frames=1.3, latency_jitter_ms=0.0, name=name, **plant)))
    return path


def test_on_the_simulator_the_truth_is_the_camera_plus_the_plates_own_lag(tmp_path):
    """Steppers as the rig file's: the plate is its replay, the plant's 8 ms transport later (0.48 frames),
    and the motors it follows have no play; 8 steps of backlash add a lag the motors' positions do not show."""
    tight = _recorded(tmp_path, "tight", transport_delay_ms=8.0)
    assert true_latency_frames(tight, 1.3) == pytest.approx(1.3 + 0.008 / PERIOD, abs=0.03)
    # the motors' positions are reported once a frame and joined by straight lines: 0.03 frames measured
    assert backlash_lag_frames(tight) == pytest.approx(0.0, abs=0.05)
    loose = _recorded(tmp_path, "loose", transport_delay_ms=8.0, backlash_steps=8.0)
    assert backlash_lag_frames(loose) > 0.15
    assert true_latency_frames(loose, 1.3) > 1.3 + 0.008 / PERIOD + 0.15


def _commands_and_plate(seed: int, camera_s: float, n: int = 3600):
    """A 60 Hz loop on a link with a long-tailed delay (2 ms plus an exponential of 8 ms mean, its mean
    2.5 ms above its median), the host answering its frames in order: each frame's board stamp, each
    command's trip to the board, and the plate's true tilt in every frame at its exposure (the plate
    going from command to command as each arrives)."""
    rng = np.random.default_rng(seed)
    board = np.arange(n) * PERIOD
    arrives = np.maximum.accumulate(board + 0.002 + rng.exponential(0.008, n))
    commands = np.stack([0.01 * np.sin(2 * np.pi * 0.96 * board) + 0.004 * np.sin(2 * np.pi * 2.3 * board + 1.0),
                         0.012 * np.sin(2 * np.pi * 0.7 * board + 0.3)], axis=1)
    plate = [np.interp(board - camera_s, arrives, commands[:, i], left=0.0) for i in (0, 1)]
    return board, arrives - board, commands, plate


def test_board_timed_frames_lag_by_the_links_mean_delay_not_the_clocks_median():
    """Frames and their commands stamped on the frame clock: the clock's typical delay drops out, and the
    latency from a command's stamp to the plate seen is the camera's plus the link's mean delay."""
    camera_s = 1.5 * PERIOD
    for seed in (0, 1):
        board, trip, commands, (roll, pitch) = _commands_and_plate(seed, camera_s)
        clock = BoardFrameClock()
        stamps = np.array([clock.arrival(b, b + d) for b, d in zip(board, trip)])
        grid = np.arange(-1.0, stamps[-1] + 0.5, 0.0005)
        model = [np.interp(grid, stamps, commands[:, i], left=0.0) for i in (0, 1)]
        lag = lag_behind(stamps, roll, pitch, grid, *model)
        assert np.mean(trip) - np.median(trip) > 2e-3
        assert lag == pytest.approx(camera_s + np.mean(trip), abs=0.5e-3)
        assert lag - (camera_s + np.median(trip)) > 1.5e-3
        # the live truth's sum, given the link's mean, is that lag in frames
        truth = live_latency_frames(camera_s / PERIOD, 0.0, np.mean(trip) * 1e3, 0.0, 1.0 / PERIOD)
        assert lag / PERIOD == pytest.approx(truth, abs=0.5e-3 / PERIOD)


def test_a_plate_that_holds_each_count_until_the_next_pass_adds_its_mean_hold():
    """The emulated plate takes the commands at the ends of the board's 5 ms passes: a frame exposed at t_e
    shows the plate as the commands that had arrived by the pass end before t_e, so the latency a fit reads
    grows by the mean hold, and the live truth with that hold is the fitted lag."""
    camera_s, pass_s = 1.5 * PERIOD, 0.005
    board, trip, commands, _ = _commands_and_plate(0, camera_s)
    exposed = board - camera_s
    held_at = np.floor(exposed / pass_s) * pass_s
    roll, pitch = (np.interp(held_at, board + trip, commands[:, i], left=0.0) for i in (0, 1))
    hold = np.mean(exposed - held_at)
    assert hold > 1e-3
    clock = BoardFrameClock()
    stamps = np.array([clock.arrival(b, b + d) for b, d in zip(board, trip)])
    grid = np.arange(-1.0, stamps[-1] + 0.5, 0.0005)
    model = [np.interp(grid, stamps, commands[:, i], left=0.0) for i in (0, 1)]
    lag = lag_behind(stamps, roll, pitch, grid, *model)
    assert lag == pytest.approx(camera_s + np.mean(trip) + hold, abs=0.5e-3)
    truth = live_latency_frames(camera_s / PERIOD, 0.0, np.mean(trip) * 1e3, 0.0, 1.0 / PERIOD, hold_ms=hold * 1e3)
    assert lag / PERIOD == pytest.approx(truth, abs=0.5e-3 / PERIOD)
