"""``ballplate identify``: level error, latency and ball kind from a recorded run, as a rig file."""

import json

import pytest

from ballplate.api import BalanceOptions, balance
from ballplate.app.identify import RECOMMENDED_RUN, IdentifyOptions, identify
from ballplate.calibration.rig_file import load_rig
from ballplate.cli import main
from ballplate.core.errors import BallplateError, DatasetError
from ballplate.sim.plant import Plant

PLANT = Plant(roll_offset_deg=0.35, pitch_offset_deg=-0.25, latency_frames=1.4, transport_delay_ms=7.0,
              hollow=True, name="test")
TRUE_LATENCY_FRAMES = 1.4 + 7.0 / (1000.0 / 60.0)


# Half the recommended 30 s run: its seven windows of 2 s pin every estimate down as well (measured: level
# within 0.002 deg, gain within 0.1 %, latency within 0.1 frames, at 15 s as at 30 s) in half the time.
RECORDED_S = 15.0


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("id") / "rec"
    balance(BalanceOptions(trajectory="wobble:60:5:4:0.7", duration_s=RECORDED_S, record=str(path), plant=PLANT, seed=3))
    return path


def test_identify_finds_the_plant_and_writes_a_rig_file_that_loads(recording, tmp_path):
    out = tmp_path / "identified.toml"
    ident = identify(IdentifyOptions(dataset=str(recording), out=str(out)))
    assert ident.level_roll_deg.determined and ident.level_pitch_deg.determined
    assert ident.level_roll_deg.value == pytest.approx(0.35, abs=0.05)
    assert ident.level_pitch_deg.value == pytest.approx(-0.25, abs=0.05)
    assert ident.hollow is True and ident.gain.value == pytest.approx(0.6 * 9.81, rel=0.03)
    assert ident.latency_frames.value == pytest.approx(TRUE_LATENCY_FRAMES, abs=0.3)
    rig = load_rig(str(out))
    assert rig.ball.hollow is True
    assert rig.plate.level_offset_roll_deg == pytest.approx(ident.level_roll_deg.value, abs=1e-3)
    # the level's uncertainty goes with it (the larger axis's, rounded, never below the floor): the
    # controller's bias state then starts from it instead of learning the level from scratch
    sigma = max(ident.level_roll_deg.sigma, ident.level_pitch_deg.sigma)
    assert rig.plate.level_sigma_deg == pytest.approx(max(round(sigma, 3), 0.005), abs=1e-9)
    assert 0.005 <= rig.plate.level_sigma_deg <= 0.05
    if ident.latency_frames.determined:
        assert rig.camera.latency_frames == pytest.approx(ident.latency_frames.value, abs=0.01)
    with pytest.raises(BallplateError, match="exists; give --force"):
        identify(IdentifyOptions(dataset=str(recording), out=str(out)))


def test_the_sigmas_and_the_stamp_round_trip_through_the_written_file(recording, tmp_path):
    """What lqr-rg's margins follow: each determined value's sigma, and where the file came from."""
    from datetime import datetime

    out = tmp_path / "identified.toml"
    ident = identify(IdentifyOptions(dataset=str(recording), out=str(out)))
    rig = load_rig(str(out))
    assert ident.gain.determined
    assert rig.ball.gain_sigma == pytest.approx(max(round(ident.gain.sigma / ident.gain.value, 3), 0.001), abs=1e-12)
    assert 0.001 <= rig.ball.gain_sigma <= 0.03  # determined means within 3 % (solid and hollow are 16 % apart)
    if ident.latency_frames.determined:
        assert rig.camera.latency_sigma_frames == pytest.approx(max(round(ident.latency_frames.sigma, 2), 0.01),
                                                                abs=1e-12)
        assert 0.01 <= rig.camera.latency_sigma_frames <= 0.1
    else:
        assert rig.camera.latency_sigma_frames < 0  # not identified: the loader's "unknown"
    assert rig.identified.recording == str(recording) and rig.identified.known
    stamp = datetime.fromisoformat(rig.identified.date)
    assert stamp.tzinfo is not None and abs((datetime.now(stamp.tzinfo) - stamp).total_seconds()) < 600
    # the written file is the loader's: every section as the returned rig has it
    assert rig.to_dict() == {**ident.rig.to_dict(), "name": rig.name}


def test_an_unidentified_rig_file_says_so():
    rig = load_rig("default")
    assert rig.camera.latency_sigma_frames < 0 and rig.ball.gain_sigma < 0 and rig.plate.level_sigma_deg == 0
    assert not rig.identified.known and rig.identified.date == ""


def test_a_still_ball_says_so_and_names_the_run_to_record(tmp_path):
    still = tmp_path / "still"
    balance(BalanceOptions(start_mm=(0.0, 0.0), duration_s=12.0, record=str(still), seed=5))
    ident = identify(IdentifyOptions(dataset=str(still)))
    assert not ident.latency_frames.determined
    assert ident.rig.camera.latency_sigma_frames < 0  # what was not determined stays unknown
    text = "\n".join(ident.lines())
    assert "NOT DETERMINED" in text and "wobble" in RECOMMENDED_RUN


def test_identify_refuses_what_is_not_a_closed_loop_recording(tmp_path, capsys):
    assert main(["identify", str(tmp_path / "missing")]) == 2
    assert "no such dataset" in capsys.readouterr().err
    track_rec = tmp_path / "tracked"
    assert main(["track", "--replay", "datasets/run1", "--frames", "30", "--record", str(track_rec),
                 "--no-progress"]) == 0
    capsys.readouterr()
    with pytest.raises(DatasetError, match="no commands recorded"):
        identify(IdentifyOptions(dataset=str(track_rec)))


def _stderr_on_a_terminal(argv: list[str]) -> str:
    """What ``ballplate ARGV`` writes to stderr when stderr is a pseudo-terminal (stdout a pipe)."""
    import fcntl
    import os
    import pty
    import struct
    import subprocess
    import sys
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal 100 columns wide
    try:
        proc = subprocess.Popen([sys.executable, "-m", "ballplate", *argv], stdout=subprocess.PIPE,
                                stderr=slave, stdin=subprocess.DEVNULL)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # the child closed its end
                break
            if not data:
                break
            chunks.append(data)
        proc.communicate(timeout=120)
        assert proc.returncode == 0
    finally:
        os.close(master)
    return b"".join(chunks).decode("utf-8", "replace")


def test_identify_shows_its_progress_on_a_terminal_and_not_with_no_progress(recording):
    shown = _stderr_on_a_terminal(["identify", str(recording)])
    assert "identify: bootstrap" in shown and "%|" in shown
    assert _stderr_on_a_terminal(["identify", str(recording), "--no-progress"]).strip() == ""
