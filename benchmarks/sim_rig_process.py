"""``ballplate sim-rig`` as a child process for the live benchmarks: started, stopped, and the calibration
of its camera (the rig's nominal one) that a host needs to run against it."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path


def start_sim_rig(*args: str) -> subprocess.Popen:
    """``ballplate sim-rig ARGS`` once it has printed its pty (it then accepts a host)."""
    proc = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", *args], stdout=subprocess.PIPE,
                            text=True, bufsize=1)
    line = proc.stdout.readline()
    while line and not line.startswith("pty "):
        line = proc.stdout.readline()
    if not line.startswith("pty "):
        proc.kill()
        proc.communicate()
        raise SystemExit("sim-rig did not print its pty")
    return proc


def stop_sim_rig(proc: subprocess.Popen, timeout: float = 20.0) -> None:
    """SIGTERM, which sim-rig handles as Ctrl-C (it writes its truth metrics on the way out), and which a child
    of a backgrounded shell still receives (it inherits SIGINT ignored); killed if it hangs."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


def nominal_calibration(path: Path) -> Path:
    """A calibration of the rig's nominal camera: the virtual rig's camera as the rig file has it."""
    from ballplate.calibration.calibfile import CalibrationData, CameraSection
    from ballplate.core.config import load_rig
    from ballplate.geometry.camera import PinholeCamera

    cam = PinholeCamera.nominal(load_rig())
    CalibrationData(board="nominal", source="bench", camera=CameraSection(cam.width, cam.height, cam.K, cam.dist,
                                                                          0.0)).write(path)
    return path
