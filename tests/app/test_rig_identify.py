"""``rig identify``: the wobble run on the rig, identified, saved into the rig file with its comments.

End to end against ``ballplate sim-rig --plant FILE`` (the firmware's own core on a pty, a plant whose
plate is off level by a known amount); the refusals without any rig at all.
"""

import os
import re
import signal
import subprocess
import sys
import tomllib

import pytest
from cli_in_process import run_main

from ballplate.app.rig_identify import RigIdentifyOptions, rig_identify
from ballplate.calibration.calibfile import CalibrationData, CameraSection
from ballplate.calibration.rig_file import backup_path
from ballplate.core.config import load_rig
from ballplate.core.errors import ConfigError
from ballplate.geometry.camera import PinholeCamera

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

RIG = """\
# the bench rig, built 2026-12-01
profile = "default"

[ball]
# a steel ball from the hardware store
diameter_mm = 40.0

[camera]  # the Pixy2 on its mast
fps = 60  # its own frame rate
"""

# the plate is off level by this much (deg); the ball, the camera and the drive as the rig file says
PLANT = """\
[plant]
roll_offset_deg = 0.30
pitch_offset_deg = -0.20
latency_jitter_ms = 0.5
"""


@pytest.mark.parametrize("kw, words", [
    ({"rig": None}, "--rig FILE"),
    ({"rig": "paper"}, "--rig FILE"),
    ({"duration_s": 5.0}, "--duration"),
    ({"duration_s": float("nan")}, "--duration"),
    ({"port": ""}, "--port"),
])
def test_bad_options_are_refused_before_anything_runs(tmp_path, kw, words):
    opts = RigIdentifyOptions(**{"port": "/dev/null", "rig": None, **kw})
    with pytest.raises(ConfigError, match=words):
        rig_identify(opts)


def test_a_levelled_file_needs_force_and_an_existing_out_too(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG + "\n[plate]\nlevel_offset_roll_deg = 0.1\n")
    with pytest.raises(ConfigError, match="already holds .plate. level offsets.*--force"):
        rig_identify(RigIdentifyOptions(port="/dev/null", rig=str(rig)))
    out = tmp_path / "out.toml"
    out.write_text("")
    with pytest.raises(ConfigError, match="exists; --force"):
        rig_identify(RigIdentifyOptions(port="/dev/null", rig=str(rig), out=str(out)))
    assert rig.read_text().endswith("level_offset_roll_deg = 0.1\n") and out.read_text() == ""


def test_a_missing_port_is_one_line_exit_2_and_the_file_untouched(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG)
    # through main() in this process: the next test runs rig identify as a process
    code, out, err = run_main(["rig", "identify", "--port", str(tmp_path / "nope"), "--rig", str(rig),
                                       "--uncalibrated", "--duration", "10"])
    assert code == 2, out + err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert rig.read_text() == RIG and not backup_path(rig).exists()


def _calibration(path):
    cam = PinholeCamera.nominal(load_rig())
    CalibrationData(board="nominal", source="test", camera=CameraSection(cam.width, cam.height, cam.K,
                                                                         cam.dist, 0.0)).write(path)
    return path


def test_rig_identify_against_sim_rig_finds_the_plant_level_and_saves_it_keeping_the_comments(tmp_path):
    """A 12 s run (six 2 s windows) finds the plate's level within 0.003 deg of the plant's (the bound is 0.05);
    the latency's accuracy over the default 60 s run is ``benchmarks/bench_rig_identify.py``'s."""
    plant = tmp_path / "plant.toml"
    plant.write_text(PLANT)
    port = tmp_path / "ttyBP"
    sim = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", "--link", str(port), "--plant", str(plant),
                            "--start-mm", "0,0", "--place-on-run", "--duration", "120"], stdout=subprocess.PIPE, text=True, bufsize=1)
    try:
        line = sim.stdout.readline()
        while line and not line.startswith("pty "):
            line = sim.stdout.readline()
        assert line.startswith("pty ")
        rig = tmp_path / "bench-rig.toml"
        rig.write_text(RIG)
        out = subprocess.run([sys.executable, "-m", "ballplate", "rig", "identify", "--port", str(port),
                              "--rig", str(rig), "--calibration", str(_calibration(tmp_path / "cal.toml")),
                              "--duration", "12", "--record", str(tmp_path / "run")],
                             capture_output=True, text=True, timeout=200,
                             env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
    frames = re.search(r"(\d+) frames, ([\d.]+) s on the rig", out.stdout)
    if frames and int(frames.group(1)) < 0.85 * 60 * float(frames.group(2)):
        # the virtual rig runs its firmware and plant in wall time: starved of CPU its clock falls behind
        # (its drive then reads slower and its ball lighter than the plant is), and the fit's premise is gone
        pytest.skip(f"the machine is too loaded for a real-time virtual rig: {frames.group(1)} camera frames in "
                    f"{frames.group(2)} s (60 a second expected)")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "plate level error, roll" in out.stdout and "saved into" in out.stdout
    print(out.stdout)
    text = rig.read_text()
    # every line the builder wrote is still there, in order, and the old file is the backup
    new_lines = iter(text.splitlines())
    assert all(any(ln == n for n in new_lines) for ln in RIG.splitlines()), text  # a subsequence
    assert backup_path(rig).read_text() == RIG
    data = tomllib.loads(text)
    # the plant's plate is 0.30 / -0.20 deg off level: found within the 0.05 deg
    assert abs(data["plate"]["level_offset_roll_deg"] - 0.30) < 0.05, out.stdout
    assert abs(data["plate"]["level_offset_pitch_deg"] + 0.20) < 0.05, out.stdout
    assert data["ball"]["diameter_mm"] == 40.0 and data["camera"]["fps"] == 60
    load_rig(str(rig))  # and it is a valid rig file
    assert (tmp_path / "run" / "meta.json").exists()  # --record kept the run
    # a second run in place is refused without --force: the file is now levelled
    again = subprocess.run([sys.executable, "-m", "ballplate", "rig", "identify", "--port", str(port),
                            "--rig", str(rig), "--uncalibrated"], capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "--force" in again.stderr


def test_a_run_that_determines_nothing_prints_why_and_leaves_the_file(tmp_path):
    """A ball held still at the centre tilts the plate too little to tell anything: exit 1, the estimates
    printed with NOT DETERMINED, the file and its neighbours as they were."""
    from ballplate.api import BalanceOptions, balance
    from ballplate.app.rig_identify import _identify_and_save

    record = tmp_path / "still"
    balance(BalanceOptions(start_mm=(0.0, 0.0), duration_s=10.0, record=str(record)))
    rig = tmp_path / "rig.toml"
    rig.write_text(RIG)
    report = _identify_and_save(load_rig(str(rig)), rig, RIG, str(record), None, True, [])
    text = "\n".join(report.lines)
    assert report.exit_code == 1 and "NOT DETERMINED" in text and "unchanged" in text
    assert rig.read_text() == RIG and not backup_path(rig).exists()


def test_from_a_profile_with_out_the_new_file_is_the_profile_and_what_was_determined(tmp_path):
    """A simulated wobble run of a plate 0.30 / -0.20 deg off level, identified and saved with --out from
    the default profile: a new file naming the profile and holding the level found (no backup: nothing
    was overwritten)."""
    from ballplate.api import BalanceOptions, balance
    from ballplate.app.rig_identify import _identify_and_save

    plant = tmp_path / "plant.toml"
    plant.write_text(PLANT)
    record = tmp_path / "wobble"
    balance(BalanceOptions(trajectory="wobble:60:5:4:0.7", duration_s=20.0, start_mm=(0.0, 0.0), plant=str(plant),
                           record=str(record)))
    out = tmp_path / "new-rig.toml"
    rig, target, text = RigIdentifyOptions(port="/dev/null", rig="default", out=str(out)).validate()
    report = _identify_and_save(rig, target, text, str(record), None, False, [])
    assert report.exit_code == 0, report.lines
    saved = out.read_text()
    assert saved.startswith('profile = "default"\n') and not backup_path(out).exists()
    plate = tomllib.loads(saved)["plate"]
    assert abs(plate["level_offset_roll_deg"] - 0.30) < 0.05 and abs(plate["level_offset_pitch_deg"] + 0.20) < 0.05
    assert report.written["plate"]["level_offset_roll_deg"] == plate["level_offset_roll_deg"]
    load_rig(str(out))
