"""Fault injection on the serial line: `balance --live` -> fault relay -> `sim-rig`, all real processes.

The relay (``python -m ballplate.emulation.fault_relay``) corrupts, drops, duplicates and stalls
bytes per direction. What must hold whatever the line does: a run that loses the ball never
exits 0, a degraded line ends the run with a clear reason and a levelled, disabled plate,
no corrupted frame is ever acted on, setup survives a bad line, the metrics and the
recording are always written, and a camera gap on a good link is not a silent host.
The figures over corruption rates are measured by benchmarks/bench_faults.py.
"""

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ballplate.calibration.calibfile import CalibrationData, CameraSection
from ballplate.core.config import load_rig
from ballplate.geometry.camera import PinholeCamera

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


class Proc:
    """A child process whose stdout lines are read without select/readline buffering surprises."""

    def __init__(self, args):
        self.p = subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE, env=ENV)
        self.buf, self.lines = b"", []

    def until(self, pattern, timeout):
        end = time.monotonic() + timeout
        i = 0
        while time.monotonic() < end:
            for j in range(i, len(self.lines)):
                if re.search(pattern, self.lines[j]):
                    return j
            i = len(self.lines)
            ready, _, _ = select.select([self.p.stdout.fileno()], [], [], 0.05)
            if ready:
                chunk = os.read(self.p.stdout.fileno(), 4096)
                if not chunk and self.p.poll() is not None:
                    break
                self.buf += chunk
                while b"\n" in self.buf:
                    line, self.buf = self.buf.split(b"\n", 1)
                    self.lines.append(line.decode())
        raise AssertionError(f"no line matching {pattern!r}: {self.lines[-8:]}")

    def stop(self):
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()


@pytest.fixture
def calibration(tmp_path):
    cam = PinholeCamera.nominal(load_rig())
    path = tmp_path / "cal.toml"
    CalibrationData(board="nominal", source="test", camera=CameraSection(cam.width, cam.height, cam.K, cam.dist,
                                                                         0.0)).write(path)
    return path


def run_through_relay(tmp_path, calibration, relay_args, duration=6.0, seed=1):
    """sim-rig, the relay, then balance --live through it; returns (returncode, stdout+err, metrics, rig log)."""
    rig = Proc(["-m", "ballplate", "sim-rig", "--link", str(tmp_path / "rig"), "--seed", str(seed),
                "--duration", "120"])
    relay = None
    try:
        rig.until(r"^pty ", 30)
        relay = Proc(["-m", "ballplate.emulation.fault_relay", "--upstream", str(tmp_path / "rig"), "--link",
                      str(tmp_path / "relay"), "--seed", str(seed), *relay_args])
        relay.until(r"^pty ", 30)
        out = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(tmp_path / "relay"),
                              "--calibration", str(calibration), "--duration", str(duration), "--metrics",
                              str(tmp_path / "m.json"), "--record", str(tmp_path / "rec")],
                             capture_output=True, text=True, env=ENV, timeout=120)
        try:
            k = rig.until(r" IDLE disabled$", 10)
            rig.until(r" ball ", 5)
            ball = next(line for line in rig.lines[k:] if " ball " in line)
        except AssertionError:
            ball = "ball unknown"
    finally:
        if relay is not None:
            relay.stop()
        rig.stop()
    text = out.stdout + out.stderr
    if out.returncode == 2 and "no answer to IDENTIFY" in text:
        # a line too bad for the handshake in its 5 s: refused in one line before anything was written
        assert "Traceback" not in text and not (tmp_path / "m.json").exists() and not (tmp_path / "rec").exists(), text
        return out.returncode, text, None, "\n".join(rig.lines), ball
    metrics = json.loads((tmp_path / "m.json").read_text())
    return out.returncode, text, metrics, "\n".join(rig.lines), ball


def check_consistent(code, text, metrics, ball):
    """What must hold on any line: a lost ball never exits 0; a stop says why; nothing corrupt acted on."""
    assert "Traceback" not in text, text
    kept = re.search(r"ball \((-?[\d.]+), (-?[\d.]+)\) mm", ball) is not None
    if not kept:
        assert code == 1, (code, ball, text)
    if code == 1:
        assert metrics["stopped"] in ("ball lost", "feed degraded", "rig stopped", "error"), metrics["stopped"]
        assert re.search(r"ended early \(.+\): .+", text), text
    assert metrics["exit_code"] == code
    # the firmware acted on no corrupted frame: every target it refused would be one (a corrupted
    # SET_TARGETS that passed the check would almost surely leave the envelope)
    assert metrics["firmware"]["refused"] == 0
    return kept


def test_five_percent_corruption_both_ways_starts_then_stops_with_the_reason(tmp_path, calibration):
    """Protocol v1: 4 of 4 startups failed at 5 %; a run that went on exited 0 with the ball lost.

    At 5 % both ways few IDENTIFY exchanges get through whole; the handshake resends every 50 ms for 5 s
    (0 of 90 opens refused, measured at load 2-3), and a start that still meets the limit is refused in one
    line: up to four starts, each in a folder of its own, until one gets through."""
    for attempt in range(4):
        work = tmp_path / f"start{attempt}"
        work.mkdir()
        code, text, m, log, ball = run_through_relay(work, calibration,
                                                     ["--corrupt-to-fw", "0.05", "--corrupt-from-fw", "0.05"],
                                                     seed=1 + attempt)
        if m is not None:
            break
    assert m is not None, "no start of four got through the handshake"
    tmp_path = work
    assert "homing: levelling the plate" in text, text  # setup got through
    check_consistent(code, text, m, ball)
    # the health stage ends it (feed degraded at 2.6-3.6 s, measured); on a loaded machine the
    # firmware's watchdog may hold first (its 250 ms without a valid frame): stopped all the same
    assert code == 1 and m["stopped"] in ("feed degraded", "ball lost", "rig stopped"), text
    assert m["link"]["crc_errors"] > 0 and m["link"]["retransmits"] > 0
    assert "RUNNING enabled" in log and "IDLE disabled" in log  # levelled and disabled at the end
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    assert meta["complete"] is True and meta["ended"] == m["stopped"]


def test_a_stalled_line_to_the_firmware_is_the_rig_stopping_the_run(tmp_path, calibration):
    """300 ms of nothing reaching the firmware: its watchdog holds. Exit 1, metrics written, recording closed."""
    code, text, m, log, ball = run_through_relay(tmp_path, calibration, ["--stall-to-fw", "0.3",
                                                                         "--stall-first-to-fw", "4"], duration=10)
    check_consistent(code, text, m, ball)
    assert code == 1 and m["stopped"] == "rig stopped" and "HOLD" in m["message"], text
    assert re.search(r"^\d+\.\d{3} HOLD watchdog$", log, re.M), log
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    assert meta["complete"] is True and meta["ended"] == "rig stopped" and meta["frames"] == m["frames"]


def test_a_camera_gap_on_a_good_link_is_not_a_silent_host(tmp_path, calibration):
    """Nothing from the firmware for 400 ms (no blocks): the keepalive keeps the watchdog fed."""
    code, text, m, log, ball = run_through_relay(tmp_path, calibration, ["--stall-from-fw", "0.4",
                                                                         "--stall-first-from-fw", "4"], duration=8)
    check_consistent(code, text, m, ball)
    assert "HOLD" not in log, log
    assert m["actuator"]["keepalive_pings"] >= 2
    assert code == 0 and m["stopped"] == "duration", text


def test_dropped_and_doubled_bytes_both_ways(tmp_path, calibration):
    code, text, m, log, ball = run_through_relay(tmp_path, calibration, ["--drop-to-fw", "0.01", "--duplicate-to-fw",
                                                                         "0.01", "--drop-from-fw", "0.01",
                                                                         "--duplicate-from-fw", "0.01"])
    kept = check_consistent(code, text, m, ball)
    assert m["link"]["frame_errors"] + m["link"]["crc_errors"] > 0
    assert kept or code == 1


def test_the_relay_refuses_bad_settings_in_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "ballplate.emulation.fault_relay", "--upstream", str(tmp_path / "none"),
                          "--corrupt-to-fw", "0.7"], capture_output=True, text=True, env=ENV)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "0.5" in out.stderr
    out = subprocess.run([sys.executable, "-m", "ballplate.emulation.fault_relay", "--upstream", str(tmp_path / "none")],
                         capture_output=True, text=True, env=ENV)
    assert out.returncode == 2 and "cannot open" in out.stderr and "Traceback" not in out.stderr
