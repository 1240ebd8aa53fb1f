"""``ballplate sim-rig``: the virtual rig on a pty; kill the host mid-run and it holds."""

import math
import re
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ballplate.core.config import load_rig
from ballplate.geometry.camera import PinholeCamera, plate_to_pixel
from ballplate.link.devices import FirmwareActuator, FirmwareBlockSource
from ballplate.link.link import FirmwareLink
from ballplate.emulation.virtual_rig import VirtualRig, format_event
from ballplate.vision.locate import BallLocator

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

HOST = """
import sys, time
import numpy as np

from ballplate.geometry.camera import PinholeCamera, plate_to_pixel
from ballplate.core.config import load_rig
from ballplate.link.link import FirmwareLink
from ballplate.link.devices import FirmwareActuator
link = FirmwareLink(sys.argv[1]).open()
act = FirmwareActuator(link, load_rig()).open()
print("streaming", flush=True)
while True:
    act.send([h + 100 for h in act.home_steps])
    time.sleep(1 / 60)
"""


_PENDING: dict[int, bytes] = {}


def _lines_until(proc, pattern, timeout):
    """Read proc's stdout lines until one matches; returns (line, wall time it was read).

    Reads the pipe's file descriptor itself: a text stream's readline() would keep the next
    lines in its buffer where select() cannot see them.
    """
    import os

    fd = proc.stdout.fileno()
    end = time.monotonic() + timeout
    seen = []
    while time.monotonic() < end:
        buf = _PENDING.get(fd, b"")
        while b"\n" in buf:
            raw, buf = buf.split(b"\n", 1)
            _PENDING[fd] = buf
            line = raw.decode() + "\n"
            seen.append(line)
            if re.search(pattern, line):
                return line.strip(), time.monotonic()
        ready, _, _ = select.select([fd], [], [], 0.01)
        if ready:
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            _PENDING[fd] = _PENDING.get(fd, b"") + chunk
    raise AssertionError(f"no line matching {pattern!r} in {seen}")


def test_killed_host_makes_the_virtual_rig_hold_250ms_after_its_last_command(tmp_path):
    path = str(tmp_path / "ttyBP")
    rig = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", "--link", path,
                            "--duration", "20"], stdout=subprocess.PIPE)
    host = None
    try:
        _lines_until(rig, r"^pty ", 10)
        host = subprocess.Popen([sys.executable, "-c", HOST, path], stdout=subprocess.PIPE)
        _lines_until(rig, r"^\d+\.\d{3} RUNNING enabled$", 10)
        _lines_until(host, r"streaming", 10)
        time.sleep(0.5)
        host.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        host.wait()
        line, t_line = _lines_until(rig, r"HOLD", 5)
        assert re.fullmatch(r"\d+\.\d{3} HOLD watchdog", line)
        print(f"kill -> HOLD line: {(t_line - t_kill) * 1000:.1f} ms")
        # the watchdog fires 250 ms after the last command, which left the host one send period
        # (1/60 s plus the send, more when the host is descheduled) before the kill; the line is
        # printed at once. Measured 230-243 ms in eight runs on the shared, loaded machine, and once
        # 337 ms (the rig's process descheduled): 50 ms allowed below (a watchdog at 200 ms or less
        # fails), 150 ms above. The exact 250 ms, on the firmware's clock, is test_link_host's.
        assert 0.250 - 0.050 <= t_line - t_kill <= 0.250 + 0.150, t_line - t_kill
    finally:
        if host and host.poll() is None:
            host.kill()
        rig.send_signal(signal.SIGINT)
        rig.wait(timeout=10)


def test_virtual_rig_forwards_the_simulated_camera(tmp_path):
    import io

    out = io.StringIO()
    with VirtualRig(load_rig(), start_xy=(0.05, -0.03), path=str(tmp_path / "tty"), out=out) as vr:
        with FirmwareLink(vr.path) as link:
            act = FirmwareActuator(link, load_rig()).open()
            src = FirmwareBlockSource(link).open()
            locator = BallLocator()
            obs = []
            for _ in range(30):
                obs.append(locator.locate(src.read()))
                act.send(act.home_steps)
            # the plant follows the firmware's steps: level plate at home
            assert vr.last_positions == tuple(act.home_steps)
    seen = [o for o in obs if o.pixel is not None]
    assert len(seen) >= 25
    u, v = seen[-1].pixel
    # where the camera model puts the ball (lifted by its radius), at the level home pose
    rig = load_rig()
    expect = plate_to_pixel(PinholeCamera.nominal(rig), rig, np.array([[0.05, -0.03]]),
                            (rig.geometry.home_height, 0.0, 0.0), lift=rig.ball.radius)[0]
    assert abs(u - expect[0]) <= 2 and abs(v - expect[1]) <= 2
    assert "RUNNING enabled" in out.getvalue()


def test_event_format():
    assert format_event(12.3456, 3, 24) == "12.346 HOLD watchdog"


def _close_the_loop_through_the_firmware(tmp_path):
    """One 7 s closed-loop run against ``ballplate sim-rig`` in its own process: the run's result,
    the rig's last ``ball`` line and the link's counters."""
    from ballplate.calibration.mapper_choice import choose_mapper
    from ballplate.control.registry import make_controller, make_estimator
    from ballplate.pipeline.health import HealthMonitor
    from ballplate.pipeline.loop import Pipeline
    from ballplate.vision.locate import BallLocator

    rig = load_rig()
    # design the controller before the motors are enabled: an LQR design takes longer
    # than the firmware's 250 ms watchdog
    ctrl = make_controller(rig.controller.name, rig, rig.control_period, None)
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = str(tmp_path / "tty")
    proc = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", "--link", path, "--duration", "60",
                             "--start-x-mm", "80", "--start-y-mm", "30"], stdout=subprocess.PIPE)
    try:
        _lines_until(proc, r"^pty ", 20)
        with FirmwareLink(path) as link:
            act = FirmwareActuator(link, rig).open()
            src = FirmwareBlockSource(link).open()
            # the health stage runs on the firmware's clock, as balance --live does: a rig process
            # starved by a loaded machine slows its clock with its frames and is not a failing feed
            health = HealthMonitor(rig, (316, 208), link=link.health_counters, clock=lambda: src.device_t)
            loop = Pipeline(rig, src, BallLocator(), choose_mapper(rig, mapping="camera").mapper,
                            make_estimator(rig, ctrl, None), ctrl, act, health=health)
            res = loop.run(7.0, meta={})
            act.shutdown()
            stats = link.stats.as_dict()
        _lines_until(proc, r"IDLE disabled", 10)
        ball, _ = _lines_until(proc, r" ball ", 5)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10)
    return res, ball, stats


def test_the_balance_loop_closes_through_the_firmware(tmp_path):
    """The one Pipeline with FirmwareActuator + FirmwareBlockSource against the virtual rig in its
    own process (``ballplate sim-rig``: its clock does not depend on this test's scheduling): the
    ball is brought to the centre, by the rig's own truth, and no corrupt frame is taken."""
    res, ball, stats = _close_the_loop_through_the_firmware(tmp_path / "first")
    if res.message is not None and "HOLD (watchdog)" in res.message:
        # Nothing valid reached the firmware for 250 ms and it levelled the plate, as it must: on this
        # shared 2-core machine that happened once in about 25 CI runs (December 21), the loop otherwise
        # closing. The watchdog's own timing is test_link_host's; here a second run tells a starved
        # machine from a loop that does not close, which fails both.
        res, ball, stats = _close_the_loop_through_the_firmware(tmp_path / "second")
    assert res.message is None, res.message
    m = re.search(r"ball \((-?[\d.]+), (-?[\d.]+)\) mm", ball)
    assert m, ball  # not "ball lost"
    x, y = float(m.group(1)), float(m.group(2))
    assert math.hypot(x, y) < 15.0, (x, y)  # by the rig's truth, after 7 s
    assert res.metrics["frames"] > 100
    assert stats["crc_errors"] == stats["frame_errors"] == 0  # a pty corrupts nothing: no frame was rejected


def test_sim_rig_bad_flags_are_one_line_errors(capsys, tmp_path):
    from ballplate.cli import main

    assert main(["sim-rig", "--baud", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "ballplate sim-rig: error: --baud: must be positive, got 0"
    victim = tmp_path / "file"
    victim.write_text("x")
    assert main(["sim-rig", "--link", str(victim), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a symlink" in err[0]


def _move_through_the_firmware(tmp_path, plant=None):
    """Tilt the plate 4 degrees through the firmware's core; every rig step: (firmware counts, plant state, dt)."""
    from ballplate.geometry.kinematics import Kinematics

    rig = load_rig()
    vr = VirtualRig(rig, path=str(tmp_path / "tty"), out=open("/dev/null", "w"), plant=plant)
    samples = []
    inner = vr.vf.on_step

    def record(t, positions):
        inner(t, positions)
        if vr.vf.core.state != 0:  # past BOOT
            samples.append((t, tuple(positions), vr.sim.state))

    vr.vf.on_step = record
    with vr:
        with FirmwareLink(vr.path) as link:
            act = FirmwareActuator(link, rig).open()
            target = [int(v) for v in Kinematics(rig).solve(rig.geometry.home_height, math.radians(4.0), 0.0).steps]
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline and tuple(vr.vf.core.positions()) != tuple(target):
                act.send(target)
                time.sleep(0.016)
            time.sleep(0.1)
            act.shutdown()
    return vr, samples


def test_the_plant_moves_on_the_firmware_pulses_without_planning_them_again(tmp_path):
    """The drivers turn the motors one microstep per pulse: the plant's shafts are the firmware's counts at
    every step of the rig (a second trapezoidal planner chasing the counts trailed them by up to a quarter
    of a 100-step move), and the plate's roll rate is the pulses' rate: it integrates to the roll it made."""
    vr, samples = _move_through_the_firmware(tmp_path)
    moving = [s for s in samples if s[2].steps != samples[0][2].steps]
    assert len(moving) > 20, len(moving)
    assert all(state.steps == counts for _, counts, state in samples)
    t = np.array([s[0] for s in samples])
    roll = np.array([s[2].roll for s in samples])
    rate = np.array([s[2].roll_rate for s in samples])
    k = int(np.argmax(np.abs(roll - roll[0])))  # the end of the tilt (the shutdown levels it after)
    turned = roll[k] - roll[0]
    assert abs(turned) > math.radians(3.5)
    integral = np.sum(0.5 * (rate[1:k + 1] + rate[:k]) * np.diff(t[:k + 1]))
    assert abs(integral - turned) < 0.05 * abs(turned), (integral, turned)


def test_a_plant_with_a_slower_drive_still_moves_on_the_pulses(tmp_path):
    """sim-rig's drive is the firmware's: a plant's own stepper limits are the offline simulator's."""
    from ballplate.sim.plant import Plant

    vr, samples = _move_through_the_firmware(tmp_path, plant=Plant(max_accel_steps_s2=0.5 * load_rig().stepper.max_accel_steps_s2))
    assert len(samples) > 20 and all(state.steps == counts for _, counts, state in samples)
