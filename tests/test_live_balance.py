"""``balance --live`` end to end against ``ballplate sim-rig`` (the firmware's own core on a pty)."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ballplate.calibration.calibfile import CalibrationData, CameraSection
from ballplate.core.config import load_rig
from ballplate.geometry.camera import PinholeCamera


def start_rig(path, duration=40):
    proc = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", "--link", str(path),
                             "--duration", str(duration)], stdout=subprocess.PIPE, text=True, bufsize=1)
    line = proc.stdout.readline()
    while line and not line.startswith("pty "):
        line = proc.stdout.readline()
    assert line.startswith("pty "), "sim-rig did not print its pty"
    return proc


def stop_rig(proc):
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out


@pytest.fixture
def nominal_calibration(tmp_path):
    """The virtual rig's camera is the rig's nominal one: calibrate it exactly."""
    cam = PinholeCamera.nominal(load_rig())
    path = tmp_path / "calibration.toml"
    CalibrationData(board="nominal", source="test", camera=CameraSection(cam.width, cam.height, cam.K,
                                                                         cam.dist, 0.0)).write(path)
    return path


def test_balance_live_against_sim_rig_settles(tmp_path, nominal_calibration):
    port = tmp_path / "ttyBP"
    rig = start_rig(port)
    try:
        metrics = tmp_path / "live.json"
        out = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port),
                              "--calibration", str(nominal_calibration), "--duration", "6",
                              "--metrics", str(metrics), "--save", str(tmp_path / "live.rrd"),
                              "--record", str(tmp_path / "rec")],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stdout + out.stderr
        m = json.loads(metrics.read_text())
        assert m["ball_lost"] is False and m["detection_rate"] > 0.95
        rows = [json.loads(x) for x in (tmp_path / "rec" / "frames.jsonl").read_text().splitlines()]
        late = np.array([(r["est_x_mm"], r["est_y_mm"]) for r in rows if r["t_s"] > 4.5])
        assert len(late) > 60 and np.hypot(*late.T).max() < 6.0  # settled: within 6 mm from 4.5 s on
        assert m["link"]["crc_errors"] == 0 and m["frames"] > 300  # ~60 Hz for 6 s
        assert 0 < m["loop_latency"]["median_ms"] < 16.7  # block -> targets well inside one frame
    finally:
        log = stop_rig(rig)
    # connected, zeroed, ran, and at the end was levelled and disabled
    assert re.search(r"RUNNING enabled", log) and re.search(r"IDLE disabled", log), log


def test_balance_live_refuses_without_calibration(tmp_path, monkeypatch):
    monkeypatch.setenv("BALLPLATE_CALIBRATION", str(tmp_path / "missing.toml"))
    out = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--live", "--port", "/dev/null"],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert "no calibration" in out.stderr and "calibrate" in out.stderr and "--uncalibrated" in out.stderr


def test_ctrl_c_levels_and_disables(tmp_path):
    port = tmp_path / "ttyBP"
    rig = start_rig(port)
    try:
        host = subprocess.Popen([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port),
                                 "--uncalibrated"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        # interrupt the run itself, not the start-up (the LQR design takes seconds on a busy machine)
        line = host.stdout.readline()
        while line and not line.startswith("homing:"):
            line = host.stdout.readline()
        assert line, "balance --live exited before homing"
        time.sleep(1.5)
        host.send_signal(signal.SIGINT)
        out, err = host.communicate(timeout=20)
        assert host.returncode == 130, out + err
        assert "plate levelled, motors disabled" in out
    finally:
        log = stop_rig(rig)
    assert "IDLE disabled" in log and "HOLD" not in log, log
