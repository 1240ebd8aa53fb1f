"""What a balance recording shows: the Z-up rig, the error series with dropped views, the camera frames."""

import subprocess

from ballplate.cli import main


def test_recording_on_frames_has_the_camera_the_error_and_z_up(tmp_path, capsys):
    rrd = tmp_path / "b.rrd"
    assert main(["balance", "--duration", "0.3", "--sim-camera", "opencv", "--save", str(rrd),
                 "--no-progress"]) in (0, 1)
    done = subprocess.run(["rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    printed = subprocess.run(["rerun", "rrd", "print", str(rrd)], capture_output=True, text=True).stdout
    for needle in ("/camera/image", "/camera/ball", "/series/error/x", "/series/error/distance",
                   "ViewCoordinates"):
        assert needle in printed, needle
