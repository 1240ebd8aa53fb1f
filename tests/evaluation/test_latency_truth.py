"""The latency a simulated recording truly has: the plate's lag behind a model of it, against a known
shift, and on the simulator against the plant's own transport delay and backlash."""

import numpy as np
import pytest

from ballplate.api import BalanceOptions, balance
from ballplate.evaluation.latency_truth import backlash_lag_frames, lag_behind, true_latency_frames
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
