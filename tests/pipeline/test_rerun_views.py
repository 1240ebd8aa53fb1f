"""What a balance recording shows: the Z-up rig, the error series with dropped views, the camera frames."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_recording_on_frames_has_the_camera_the_error_and_z_up(tmp_path):
    rrd = tmp_path / "b.rrd"
    run = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--duration", "0.3", "--sim-camera",
                          "opencv", "--save", str(rrd), "--no-progress"], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode in (0, 1), run.stderr
    done = subprocess.run(["rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    printed = subprocess.run(["rerun", "rrd", "print", str(rrd)], capture_output=True, text=True).stdout
    for needle in ("/camera/image", "/camera/ball", "/series/error/x", "/series/error/distance",
                   "ViewCoordinates"):
        assert needle in printed, needle


def test_stdout_recording_is_not_corrupted_by_the_summary(tmp_path):
    rrd = tmp_path / "s.rrd"
    with open(rrd, "wb") as out:
        run = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--duration", "0.5", "--stdout",
                              "--no-progress"], cwd=ROOT, stdout=out, stderr=subprocess.PIPE, text=False)
    assert run.returncode == 0, run.stderr
    assert b"settling_time_s" in run.stderr  # the summary went to stderr
    done = subprocess.run(["rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
