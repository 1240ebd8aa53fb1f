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
from cli_in_process import run_main

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)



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
        # settled: within 4 mm of the centre from 4.5 s on (measured 2.3 mm on the idle machine; the
        # loop runs in real time against the virtual rig's threads, so the margin is 1.7x)
        assert len(late) > 45 and np.hypot(*late.T).max() < 4.0
        # the firmware's STATUS positions ride along (for `identify`), placed on the loop's clock by when they
        # arrived: in order, and within a few status periods (16 ms) of the frame's command either way (a
        # STATUS newer than the frame's blocks arrives while the loop is still on it). A starved loop picks a
        # few frames up late (ages to 85 ms at load 20 on 2 cores), so the bound is on the bulk, not the worst:
        # a status placed on the wrong clock is off by far more than that on every frame.
        commanded = [r for r in rows if "steps" in r]
        driven = [r for r in commanded if "drive_steps" in r]
        assert len(driven) >= 0.9 * len(commanded)
        drive_t = np.array([r["drive_t_s"] for r in driven])
        assert np.all(np.diff(drive_t) >= 0)
        ages = np.array([r["t_cmd_s"] for r in driven]) - drive_t
        assert np.median(np.abs(ages)) < 0.02 and np.percentile(np.abs(ages), 90) < 0.05, (ages.min(), ages.max())
        assert all(len(r["drive_steps"]) == 3 and all(isinstance(v, int) for v in r["drive_steps"]) for r in driven)
        # ~60 Hz for 6 s; the virtual rig's camera is a thread, and a loaded machine drops its frames (288 of 360
        # seen at load 12 on 2 cores): half the rate still shows the loop ran the whole run
        assert m["link"]["crc_errors"] == 0 and m["frames"] > 180
        # block -> targets inside one frame: a requirement, not a speed figure (measured median 0.65 ms;
        # how fast is the benchmark's to say, never a timed assertion on a shared machine)
        assert 0 < m["loop_latency"]["median_ms"] < 16.7
    finally:
        log = stop_rig(rig)
    # connected, zeroed, ran, and at the end was levelled and disabled
    assert re.search(r"RUNNING enabled", log) and re.search(r"IDLE disabled", log), log


def test_balance_live_refuses_without_calibration(tmp_path, monkeypatch):
    monkeypatch.setenv("BALLPLATE_CALIBRATION", str(tmp_path / "missing.toml"))
    code, _, err = run_main(["balance", "--live", "--port", "/dev/null"])  # in this process
    assert code == 2
    assert "no calibration" in err and "calibrate" in err and "--uncalibrated" in err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_levels_and_disables(tmp_path, sig):
    """Ctrl-C, and a SIGTERM (kill, timeout, a service manager), level the plate and disable the motors."""
    port = tmp_path / "ttyBP"
    rig = start_rig(port)
    try:
        host = subprocess.Popen([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port),
                                 "--uncalibrated", "--metrics", str(tmp_path / "m.json")], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        # interrupt the run itself, not the start-up (the LQR design takes seconds on a busy machine)
        line = host.stdout.readline()
        while line and not line.startswith("homing:"):
            line = host.stdout.readline()
        assert line, "balance --live exited before homing"
        time.sleep(1.5)
        host.send_signal(sig)
        out, err = host.communicate(timeout=20)
        assert host.returncode == 130, out + err
        assert "plate levelled, motors disabled" in out
        m = json.loads((tmp_path / "m.json").read_text())
        assert m["stopped"] == "interrupted"
        assert m["message"] == ("interrupted (SIGTERM)" if sig == signal.SIGTERM else "interrupted (Ctrl-C)")
    finally:
        log = stop_rig(rig)
    assert "IDLE disabled" in log and "HOLD" not in log, log


class _Camera:
    """A 60 Hz Pixy2 frame feed for an in-process virtual firmware: the ball still, near the centre."""

    def __init__(self):
        self.k = 0

    def __call__(self, t):
        k = int(t * 60)
        if k > self.k:
            self.k = k
            return t, [(1, 150, 104, 14, 14, 0, 1, 9)]
        return None


def _live_options(port, cal, tmp_path, **kw):
    from ballplate.app.balance import BalanceOptions

    return BalanceOptions(mode="live", port=str(port), calibration=str(cal), metrics=str(tmp_path / "m.json"),
                          record=str(tmp_path / "rec"), **kw)


def test_a_setup_failure_is_the_error_reported_and_everything_is_written(tmp_path, nominal_calibration,
                                                                         monkeypatch):
    """SET_HOME times out, then stopping fails too: the SET_HOME failure is the one reported (it used to
    be replaced by "no answer to ENABLE"), the stop failure is added, and the summary, the metrics and
    a closed recording are there."""
    from ballplate.app.balance import balance
    from ballplate.core.errors import DeviceError
    from ballplate.link import devices
    from ballplate.emulation.virtual_port import VirtualFirmware

    real_request = devices.FirmwareActuator._request

    def request(self, name, **fields):
        if name == "SET_HOME":
            vf.mute = True  # from here on nothing comes back: stopping fails as well
            # within 0.5 s, not the 5 s default: which failure is reported is the point here, how long a
            # command is retried is tests/link/test_host.py's (setup gives up at its deadline)
            self.setup_deadline_s = 0.5
            raise DeviceError(f"{self.link.port}: no answer to SET_HOME within 2.0 s (40 tries)")
        return real_request(self, name, **fields)

    monkeypatch.setattr(devices.FirmwareActuator, "_request", request)
    with VirtualFirmware(pixy_frames=_Camera()) as vf:
        report = balance(_live_options(vf.path, nominal_calibration, tmp_path, duration_s=2.0))
    assert report.exit_code == 1
    text = "\n".join(report.lines)
    assert "setup failed" in text and text.index("no answer to SET_HOME") < text.index("stopping failed")
    assert "no answer to ENABLE" in text.split("stopping failed", 1)[1]
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["stopped"] == "error" and "SET_HOME" in m["message"] and m["exit_code"] == 1
    assert m["frames"] == 0 and "ENABLE" in m["shutdown"]
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    assert meta["complete"] is True and meta["ended"] == "error" and meta["frames"] == 0


def test_a_failure_between_connecting_and_the_run_gives_the_port_back(tmp_path, nominal_calibration, monkeypatch):
    """The port is taken before the controller and the run's state are made: a failure making them (here the
    status line, as when it met a closed stderr) closes the link, and another process can take the port."""
    from ballplate.app import live
    from ballplate.app.balance import balance
    from ballplate.emulation.virtual_port import VirtualFirmware

    def broken(*args, **kwargs):
        raise ValueError("I/O operation on closed file")

    monkeypatch.setattr(live, "_LiveRun", broken)
    take = "import sys; from ballplate.link.portlock import PortLock; PortLock(sys.argv[1]).acquire()"
    with VirtualFirmware(pixy_frames=_Camera()) as vf:
        with pytest.raises(ValueError, match="closed file"):
            balance(_live_options(vf.path, nominal_calibration, tmp_path, duration_s=1.0))
        other = subprocess.run([sys.executable, "-c", take, vf.path], capture_output=True, text=True, timeout=60)
    assert other.returncode == 0, other.stderr


def test_the_rig_stopping_the_run_exits_1_with_the_metrics_and_a_closed_recording(tmp_path, nominal_calibration):
    """The line to the firmware goes quiet for a moment: its watchdog holds the plate. The run ends
    with RIG_STOPPED (exit 1; it used to exit 0 on one path and 2 on another), summary, metrics and a
    recording closed complete=true with the reason (it used to stay complete=false)."""
    import threading

    from ballplate.app.balance import balance
    from ballplate.emulation.virtual_port import VirtualFirmware

    with VirtualFirmware(pixy_frames=_Camera()) as vf:
        def cut():
            deadline = time.monotonic() + 30
            while vf.core.state != 2 and time.monotonic() < deadline:  # RUNNING
                time.sleep(0.01)
            time.sleep(1.5)
            vf.drop_host_frames = 22  # about 0.35 s of the host's frames lost on the way

        threading.Thread(target=cut, daemon=True).start()
        report = balance(_live_options(vf.path, nominal_calibration, tmp_path, duration_s=20.0))
    assert report.exit_code == 1
    assert report.result.stop.reason.value == "rig stopped" and "HOLD" in report.result.stop.message
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["stopped"] == "rig stopped" and m["frames"] > 30 and m["shutdown"] == "ok"
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    assert meta["complete"] is True and meta["ended"] == "rig stopped" and meta["frames"] == m["frames"]
    assert meta["calibration"]["path"] == str(nominal_calibration)  # the calibration in force, and its content
    assert meta["calibration"]["camera"]["width"] == 316


def test_a_full_run_whose_stopping_fails_still_prints_and_writes_everything(tmp_path, nominal_calibration,
                                                                           monkeypatch):
    """It used to print no summary and write no metrics: now the run's own result is kept, the stop
    failure added to it, and the exit code is 1 (the plate may not be level)."""
    from ballplate.app.balance import balance
    from ballplate.core.errors import DeviceError
    from ballplate.link import devices
    from ballplate.emulation.virtual_port import VirtualFirmware

    real_shutdown = devices.FirmwareActuator.shutdown

    def shutdown(self, timeout=5.0):
        real_shutdown(self, timeout)  # the rig is stopped for real, then the failure is reported
        raise DeviceError(f"{self.link.port}: no answer to ENABLE within 2.0 s (40 tries)")

    monkeypatch.setattr(devices.FirmwareActuator, "shutdown", shutdown)
    with VirtualFirmware(pixy_frames=_Camera()) as vf:
        report = balance(_live_options(vf.path, nominal_calibration, tmp_path, duration_s=2.0))
    assert report.exit_code == 1
    text = "\n".join(report.lines)
    assert "frames, 2.0" in text and "stopping failed" in text and "no answer to ENABLE" in text
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["frames"] > 30 and m["stopped"] == "error" and "ENABLE" in m["shutdown"] and m["exit_code"] == 1
    assert m["duration_s"] >= 1.9 and "the run ended (duration)" in m["message"]
    meta = json.loads((tmp_path / "rec" / "meta.json").read_text())
    assert meta["complete"] is True and meta["frames"] == m["frames"]


@pytest.mark.parametrize("busy", [False, True], ids=["missing", "busy"])
def test_a_missing_or_busy_port_is_refused_before_the_controller_is_designed(tmp_path, monkeypatch, busy):
    """The port is taken first: a refusal costs no design (the slow part of the start-up)."""
    from ballplate.app import live
    from ballplate.app.balance import BalanceOptions, balance
    from ballplate.core.errors import BallplateError
    from ballplate.emulation.virtual_port import VirtualFirmware

    monkeypatch.setattr(live, "make_controller", lambda *a, **k: pytest.fail("designed before the port was taken"))
    with VirtualFirmware(pixy_frames=_Camera()) as vf:
        port = vf.path if busy else str(tmp_path / "no-such-port")
        if busy:  # another process's lock: this one's is re-entrant, so take it in a child
            holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom ballplate.link.portlock import "
                                       "PortLock\nPortLock(sys.argv[1]).acquire()\nprint('held', flush=True)\n"
                                       "time.sleep(60)", port], stdout=subprocess.PIPE, text=True)
            assert holder.stdout.readline().strip() == "held"
        try:
            with pytest.raises(BallplateError, match="in use by" if busy else "cannot open"):
                balance(BalanceOptions(mode="live", port=port, uncalibrated=True, duration_s=1.0))
        finally:
            if busy:
                holder.kill()
                holder.wait()
