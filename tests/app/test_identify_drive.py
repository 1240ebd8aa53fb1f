"""``identify`` with the drive's reported motor positions: the camera's latency told apart from the drive's
delay and acceleration, where a replay through the rig file's steppers lumps them together."""

import json
import shutil

import numpy as np
import pytest

from ballplate.api import BalanceOptions, balance
from ballplate.app.identify import IdentifyOptions, identify
from ballplate.calibration.identification import (
    Recording,
    _usable_windows,
    fit_drive,
    identify_recording,
    read_recording,
)
from ballplate.calibration.rig_file import load_rig
from ballplate.evaluation.latency_truth import true_latency_frames
from ballplate.geometry.kinematics import Kinematics, level_pose
from ballplate.sim.plant import Plant

CONFIG_ACCEL = 30000.0  # the default rig file's stepper acceleration
# a drive at half the rig file's acceleration, 6 ms behind the host, a camera at 1.3 frames
PLANT = Plant(latency_frames=1.3, transport_delay_ms=6.0, max_accel_steps_s2=0.5 * CONFIG_ACCEL, name="slow drive")
TRUE_LATENCY_FRAMES = 1.3 + 6.0 / (1000.0 / 60.0)


# Half the recommended 30 s run: the drive fit replays its first 8 s anyway, and the ball-side fit's
# latency error on this plant is -0.21 frames at 15 s (-0.17 at 30 s), the plain replay's +0.79 (+0.70).
RECORDED_S = 15.0


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("drive") / "rec"
    balance(BalanceOptions(trajectory="wobble:60:5:4:0.7", duration_s=RECORDED_S, record=str(path), plant=PLANT, seed=11))
    return path


def without_drive(src, dst, keep_every=None):
    """A copy of a recording with the drive columns removed (from every row, or all but every n-th)."""
    shutil.copytree(src, dst)
    rows = [json.loads(line) for line in (dst / "frames.jsonl").read_text().splitlines()]
    for i, row in enumerate(rows):
        if keep_every is None or i % keep_every:
            row.pop("drive_t_s", None)
            row.pop("drive_steps", None)
    (dst / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return dst


def test_the_simulated_drive_reports_its_motor_positions_with_every_commanded_frame(recording):
    rows = [json.loads(line) for line in (recording / "frames.jsonl").read_text().splitlines()]
    commanded = [r for r in rows if "steps" in r]
    assert commanded and all(isinstance(r["drive_steps"], list) and len(r["drive_steps"]) == 3 for r in commanded)
    # the positions lag the targets: the drive is slow and 6 ms late, so somewhere they differ by many steps
    lag = max(max(abs(a - b) for a, b in zip(r["steps"], r["drive_steps"])) for r in commanded)
    assert lag >= 5
    assert all(r["drive_t_s"] == r["t_cmd_s"] for r in commanded)


def test_identify_tells_the_camera_from_the_drive_and_writes_the_lag_the_estimator_needs(recording, tmp_path):
    out = tmp_path / "identified.toml"
    ident = identify(IdentifyOptions(dataset=str(recording), out=str(out)))
    assert ident.latency_frames.determined
    # the latency is the one the estimator predicts over: the camera's plus the plate's true lag behind the rig
    # file's replay of the targets (the transport and the half-speed drive), on the simulator's own plate
    truth = true_latency_frames(recording, PLANT.latency_frames)
    assert truth > TRUE_LATENCY_FRAMES + 0.3  # the slow drive's lag on top of camera and transport
    assert ident.latency_frames.value == pytest.approx(truth, abs=0.1)
    assert ident.drive_delay_s.value == pytest.approx(0.006, abs=0.001)
    assert ident.drive_accel.determined
    assert ident.drive_accel.value == pytest.approx(0.5 * CONFIG_ACCEL, rel=0.05)
    assert any("drive's reported positions" in n for n in ident.notes)
    # the rig file keeps its steppers, and its latency takes the slow drive's lag on top (the estimator
    # models the plate as following the targets at the file's limits): more than the camera plus transport
    rig = load_rig(str(out))
    assert rig.stepper.max_accel_steps_s2 == CONFIG_ACCEL
    # ... and next to them what the drive reached: the plant's half of the file's acceleration
    assert rig.stepper.drive_accel_steps_s2 == pytest.approx(0.5 * CONFIG_ACCEL, rel=0.05)
    assert rig.camera.latency_frames == pytest.approx(ident.latency_frames.value, abs=0.005)  # printed as written
    assert any("written as latency" in n for n in ident.notes)


def test_a_latency_not_pinned_down_but_closer_than_the_files_is_written_without_a_sigma(recording, monkeypatch):
    """The camera's part undetermined (here: a sigma limit no fit meets) but its two sigmas well inside the
    0.84 frames an unidentified file may be off by: the file gets the fit's camera part plus the drive's
    delay and lag (the estimator's latency), and no sigma, so the margins still take it as unknown."""
    import ballplate.calibration.identification as identify_module

    monkeypatch.setattr(identify_module, "LATENCY_SIGMA_FRAMES", 0.0)
    rec = read_recording(recording)
    ident = identify_recording(rec, bootstrap=5)
    assert not ident.latency_frames.determined
    delay, _, _, as_filed = fit_drive(rec)
    lag = (as_filed - delay.value) / rec.rig.camera.frame_period
    assert lag > 0.5  # half the acceleration: frames of lag
    # the plant's own camera + transport, plus the lag its half-speed drive adds at the file's limits
    assert ident.rig.camera.latency_frames == pytest.approx(TRUE_LATENCY_FRAMES + lag, abs=0.3)
    assert ident.rig.camera.latency_frames > rec.rig.camera.latency_frames + lag  # the file's guess was low
    assert ident.rig.camera.latency_sigma_frames == rec.rig.camera.latency_sigma_frames < 0
    assert any("closer than the file's" in n for n in ident.notes)


def test_a_looser_latency_keeps_the_files_own_and_still_gets_the_slow_drives_lag(recording, monkeypatch):
    """A latency fit no closer than the file's guess (here: a bound of 0 frames, which no sigma is inside):
    the file keeps its own latency but adds what the drive's positions measured, its lag over its pure
    delay at the file's stepper limits (left out, the slowest drives of the identify benchmark settled up
    to 1.7x slower)."""
    import ballplate.calibration.identification as identify_module
    import ballplate.control.model_error as model_error_module

    monkeypatch.setattr(identify_module, "LATENCY_SIGMA_FRAMES", 0.0)
    monkeypatch.setattr(model_error_module, "LATENCY_BOUND_FRAMES", 0.0)
    rec = read_recording(recording)
    ident = identify_recording(rec, bootstrap=5)
    assert not ident.latency_frames.determined
    delay, _, _, as_filed = fit_drive(rec)
    period = rec.rig.camera.frame_period
    lag = (as_filed - delay.value) / period
    assert ident.rig.camera.latency_frames == pytest.approx(rec.rig.camera.latency_frames + lag, abs=0.006)
    assert any("latency is not determined" in n for n in ident.notes)
    assert not any("written as latency" in n or "closer than the file's" in n for n in ident.notes)
    # a drive as fast as the file's: nothing to add, the file's latency stays
    monkeypatch.setattr(identify_module, "fit_drive", lambda r: (delay, _accel_of(rec), 0.1, delay.value))
    assert identify_recording(rec, bootstrap=5).rig.camera.latency_frames == rec.rig.camera.latency_frames


def _accel_of(rec):
    from ballplate.calibration.identification import Estimate

    return Estimate(rec.rig.stepper.max_accel_steps_s2, 1.0, True)


def test_without_the_drives_positions_the_replay_takes_the_slow_drive_for_latency(recording, tmp_path):
    rec = read_recording(without_drive(recording, tmp_path / "plain"))
    assert rec.drive_t is None
    ident = identify_recording(rec, bootstrap=5)
    assert ident.drive_delay_s is None and ident.drive_accel is None
    assert ident.rig.stepper.drive_accel_steps_s2 == 0.0  # nothing measured, nothing written
    # the replay's plate moves at the rig file's acceleration, earlier than the real one: the fit's
    # latency grows by that lag (why the drive's positions are recorded)
    assert TRUE_LATENCY_FRAMES + 0.3 < ident.latency_frames.value < TRUE_LATENCY_FRAMES + 1.3  # +0.79 measured
    assert ident.rig.stepper.max_accel_steps_s2 == CONFIG_ACCEL


def test_drive_columns_on_too_few_rows_or_malformed_are_not_used(recording, tmp_path):
    # one row in three keeps them: under the 90 % the drive path needs
    assert read_recording(without_drive(recording, tmp_path / "sparse", keep_every=3)).drive_t is None
    bad = without_drive(recording, tmp_path / "bad")
    rows = [json.loads(line) for line in (bad / "frames.jsonl").read_text().splitlines()]
    for r in rows:
        if "steps" in r:
            r["drive_t_s"], r["drive_steps"] = r["t_cmd_s"], [True, 0, 0]  # a bool is not a step count
    (bad / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert read_recording(bad).drive_t is None
    full = read_recording(recording)
    assert full.drive_t is not None and full.drive_steps.shape == (full.drive_t.size, 3)


def test_a_drive_that_never_moves_cannot_tell_its_acceleration():
    rig = load_rig("default")
    home = [int(s) for s in Kinematics(rig).solve(*level_pose(rig)).steps]
    t = np.arange(0.0, 5.0, 1 / 60)
    still = np.tile(home, (t.size, 1))
    rec = Recording(t, np.zeros((t.size, 2)), t, still, rig, drive_t=t, drive_steps=still)
    delay, accel, rms, as_filed = fit_drive(rec)
    assert rms == 0.0 and not accel.determined
    assert "never reach the acceleration limit" in accel.why


def test_identify_counts_its_windows_and_frames_and_repeats_itself_from_its_seed(recording):
    rec = read_recording(recording)
    first = identify_recording(rec, bootstrap=4)
    windows, frames = _usable_windows(rec)
    assert first.windows == len(windows) >= 4
    assert first.frames == frames == int(np.isfinite(rec.xy).all(axis=1).sum())
    again = identify_recording(rec, bootstrap=4)
    for a, b in ((first.latency_frames, again.latency_frames), (first.gain, again.gain),
                 (first.level_roll_deg, again.level_roll_deg), (first.rolling, again.rolling)):
        assert (a.value, a.sigma) == (b.value, b.sigma)
