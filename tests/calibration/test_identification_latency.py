"""The latency the identification fit finds on synthetic recordings made from a known latency: an ideal ball
driven by the plate the fit replays, measured as the loop maps it (at the pose it commanded, which the
lagging plate has not reached) and re-mapped by the fit at the plate's modelled pose."""

import dataclasses
import math

import numpy as np
import pytest

from ballplate.calibration.identification import (
    SOLID,
    Recording,
    _best,
    _BlockFit,
    _regressors,
    _windows,
    identify_recording,
    plate_tilt,
)
from ballplate.core.config import G, RigConfig
from ballplate.geometry.kinematics import Kinematics

PERIOD = 1.0 / 60.0
LATENCY_FRAMES = 1.37  # camera + transport + lag: no multiple of the fit's 2.5 ms grid
LEAD_S = 0.02  # the commanded pose runs this far ahead of the plate (transport and drive)
# d(x, y)/d(roll, pitch) of the rig's nominal camera at the plate's centre: a plate tilted more than the mapping
# assumes carries the ball's centre, a radius (20 mm) above its surface, the other way, x against pitch and y with roll
JACOBIAN = np.array([[0.0, -0.02], [0.02, 0.0]])


def _tilt(t):
    """The commanded roll and pitch (rad): sums of sinusoids at the wobble's rates, about 1 deg."""
    roll = 0.012 * np.sin(2 * math.pi * 0.96 * t + 0.4) + 0.008 * np.sin(2 * math.pi * 0.2 * t)
    pitch = 0.014 * np.sin(2 * math.pi * 0.7 * t) + 0.008 * np.cos(2 * math.pi * 0.2 * t + 1.0)
    return roll, pitch


def _double_integral(a, dt):
    v = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)])
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])


@pytest.fixture(scope="module")
def ideal():
    """20 s of commands at 60 Hz through the kinematics, and a solid ball x'' = G sin(pitch(t - L)),
    y'' = -G sin(roll(t - L)) cos(pitch(t - L)) on the plate the fit replays, integrated on a 0.5 ms grid
    and seen at every frame's arrival."""
    rig = RigConfig()
    kin = Kinematics(rig)
    t_cmd = np.arange(0.0, 20.0, PERIOD)
    roll_c, pitch_c = _tilt(t_cmd)
    steps = np.array([kin.solve(rig.geometry.home_height, r, p).steps for r, p in zip(roll_c, pitch_c)], np.int64)
    t_meas = t_cmd + PERIOD / 2.0  # frames arrive between commands
    rec = Recording(t_meas, np.zeros((t_meas.size, 2)), t_cmd, steps, rig)
    grid, roll, pitch = plate_tilt(rec)
    fine = np.arange(grid[0], grid[-1], 0.0005)
    lat = LATENCY_FRAMES * PERIOD
    r, p = np.interp(fine - lat, grid, roll), np.interp(fine - lat, grid, pitch)
    k = SOLID * G
    x = _double_integral(k * np.sin(p), 0.0005) + 0.01
    y = _double_integral(-k * np.sin(r) * np.cos(p), 0.0005) - 0.02
    rec.xy = np.column_stack([np.interp(t_meas, fine, x), np.interp(t_meas, fine, y)])
    return rec, (grid, roll, pitch)


def test_an_ideal_ball_gives_back_its_latency_to_two_hundredths_of_a_frame(ideal):
    rec, _ = ideal
    ident = identify_recording(rec, bootstrap=5)
    assert ident.latency_frames.value == pytest.approx(LATENCY_FRAMES, abs=0.02)
    assert ident.latency_frames.determined
    assert ident.gain.value == pytest.approx(SOLID * G, rel=1e-3)
    assert ident.rig.camera.latency_frames == pytest.approx(LATENCY_FRAMES, abs=0.02)


def _mapped_at_the_commanded_pose(rec, model):
    """The ideal ball as the loop measures it: mapped at a pose LEAD_S ahead of the plate at each capture,
    x_measured = x - J (pose_plate - pose_used)."""
    grid, roll, pitch = model
    at = rec.t_meas - LATENCY_FRAMES * PERIOD  # the plate the fit models at each capture
    plate = np.column_stack([np.interp(at, grid, roll), np.interp(at, grid, pitch)])
    used = np.column_stack([np.interp(at + LEAD_S, grid, roll), np.interp(at + LEAD_S, grid, pitch)])
    jac = np.repeat(JACOBIAN[None], rec.t_meas.size, axis=0)
    measured = rec.xy - np.einsum("nij,nj->ni", jac, plate - used)
    return dataclasses.replace(rec, xy=measured, pose_jacobian=jac, mapped_tilt=used)


def test_a_ball_mapped_at_the_commanded_pose_reads_short_unless_re_mapped(ideal):
    rec, model = ideal
    mapped = _mapped_at_the_commanded_pose(rec, model)
    plain = identify_recording(dataclasses.replace(mapped, pose_jacobian=None, mapped_tilt=None), bootstrap=5)
    # the pose error follows the tilt's rate: the plate reads as answering earlier than it does
    assert plain.latency_frames.value < LATENCY_FRAMES - 0.05
    remapped = identify_recording(mapped, bootstrap=5)
    assert remapped.latency_frames.value == pytest.approx(LATENCY_FRAMES, abs=0.02)


def test_the_re_mapping_puts_each_measurement_at_the_plate_of_its_capture(ideal):
    rec, model = ideal
    mapped = _mapped_at_the_commanded_pose(rec, model)
    parts = _regressors(mapped, *model)
    windows = _windows(mapped.t_meas, np.ones(mapped.t_meas.size, bool))
    fit = _BlockFit(parts, windows, (mapped.pose_jacobian, mapped.mapped_tilt))
    idx = np.concatenate(windows)
    # at the true latency the re-mapped measurements are the ball itself (to the interpolation of the grid)
    assert np.abs(fit._measured(LATENCY_FRAMES * PERIOD) - rec.xy[idx]).max() < 2e-6
    # without a derivative they are as recorded, at any latency
    bare = _BlockFit(parts, windows)
    assert np.array_equal(bare._measured(0.01), mapped.xy[idx])
    taus = np.arange(0.0, 0.05, 0.0025)
    assert _best(taus, fit.residuals(taus, np.arange(len(windows)))) == pytest.approx(LATENCY_FRAMES * PERIOD,
                                                                                         abs=0.02 * PERIOD)
