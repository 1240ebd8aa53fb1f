"""One rig per port: real processes over ``sim-rig``'s pseudo-terminal, and the lock file itself.

A second ``balance --live`` on a port in use is refused in one line naming the first (pid and
command); the first killed with SIGKILL frees the port for the next; a second ``sim-rig`` is refused a
link a live one serves, and SIGTERM removes the link; ``flash`` refuses a busy port and the emulator.
"""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import serial

from ballplate.link.portlock import PortInUseError, PortLock, lock_path, port_key

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

BUSY_S = 120  # a start-up or an exit that takes longer than this on a loaded machine is a hang


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    """Lock files in the test's own directory, for this process and every child it starts."""
    d = tmp_path / "locks"
    d.mkdir()
    monkeypatch.setenv("BALLPLATE_LOCK_DIR", str(d))
    return d


def ballplate(*args, timeout=BUSY_S):
    return subprocess.run([sys.executable, "-m", "ballplate", *args], capture_output=True, text=True,
                          timeout=timeout)


def start(*args, until):
    """A ballplate process, once it has printed a line starting with ``until``."""
    proc = subprocess.Popen([sys.executable, "-m", "ballplate", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, bufsize=1,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    seen = []
    line = proc.stdout.readline()
    while line and not line.startswith(until):
        seen.append(line)
        line = proc.stdout.readline()
    if not line:
        proc.wait(timeout=BUSY_S)
        pytest.fail(f"{args[0]} ended before printing {until!r}: {''.join(seen)}{proc.stderr.read()}")
    return proc


def end(proc, sig=signal.SIGINT):
    """Signal ``proc`` and wait for it; its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.communicate(timeout=BUSY_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
    return proc.returncode


def one_line_refusal(proc, holder):
    """The refusal is exit 2, one stderr line, naming the holder's pid and command, no traceback."""
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"in use by pid {holder.pid} (ballplate " in proc.stderr, proc.stderr
    return proc.stderr


def test_second_balance_live_is_refused_naming_the_first_and_sigkill_frees_the_port(tmp_path, lock_dir):
    link = tmp_path / "ttyBP"
    rig = start("sim-rig", "--link", str(link), "--duration", "300", until="pty ")
    first = None
    try:
        first = start("balance", "--live", "--port", str(link), "--uncalibrated", "--duration", "200",
                      "--metrics", str(tmp_path / "first.json"), until="homing:")
        second = ballplate("balance", "--live", "--port", str(link), "--uncalibrated", "--duration", "1",
                           "--metrics", str(tmp_path / "second.json"))
        err = one_line_refusal(second, first)
        assert "balance --live --port" in err and str(link) in err
        assert not (tmp_path / "second.json").exists()  # refused before anything was written
        # a program that does not know our lock file is kept out by the tty's own flock (exclusive=True)
        with pytest.raises(serial.SerialException):
            serial.Serial(str(link), 115200, timeout=0.1, exclusive=True)
        # the symlink and the pty it points to are one port: one lock
        assert os.path.exists(lock_path(os.path.realpath(link)))
        if shutil.which("avrdude") and shutil.which("avr-gcc") and shutil.which("make"):
            flashing = ballplate("flash", "--port", str(link))
            one_line_refusal(flashing, first)

        first.kill()  # SIGKILL: no clean-up runs, the lock file stays, but the kernel drops its flock
        first.wait(timeout=BUSY_S)
        assert os.path.exists(lock_path(link))
        third = ballplate("balance", "--live", "--port", str(link), "--uncalibrated", "--duration", "1",
                          "--metrics", str(tmp_path / "third.json"))
        assert third.returncode == 0, third.stdout + third.stderr
        assert "in use" not in third.stderr
        assert not os.path.exists(lock_path(link))  # a clean exit removes its lock file
    finally:
        if first is not None and first.poll() is None:
            first.kill()
            first.wait()
        end(rig)


def test_sim_rig_refuses_a_link_another_serves_and_sigterm_removes_its_link(tmp_path, lock_dir):
    link = tmp_path / "ttyBP"
    rig = start("sim-rig", "--link", str(link), "--duration", "300", until="pty ")
    try:
        pty = os.readlink(link)
        second = ballplate("sim-rig", "--link", str(link), "--duration", "5")
        err = one_line_refusal(second, rig)
        assert f"{link}: link in use by pid {rig.pid} (ballplate sim-rig --link {link}" in err
        assert os.readlink(link) == pty  # the first's link is untouched: its clients keep their board
        assert end(rig, signal.SIGTERM) == 0
        assert not os.path.lexists(link), "SIGTERM left the sim-rig's link behind"
        assert list(lock_dir.iterdir()) == []
        # the link is free again
        again = ballplate("sim-rig", "--link", str(link), "--duration", "0.5")
        assert again.returncode == 0, again.stdout + again.stderr
        assert not os.path.lexists(link)
    finally:
        end(rig)


def test_flash_refuses_the_emulator_and_runs_no_avrdude(tmp_path, lock_dir):
    """IDENTIFY says the port is ballplate's emulator (board 'host'): flash stops before avrdude."""
    if not (shutil.which("avrdude") and shutil.which("avr-gcc") and shutil.which("make")):
        pytest.skip("needs avrdude, avr-gcc and make")
    link = tmp_path / "ttyBP"
    rig = start("sim-rig", "--link", str(link), "--duration", "300", until="pty ")
    try:
        proc = ballplate("flash", "--port", str(link), "--identify-timeout", "10")
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
        assert "says it is host, not the uno" in proc.stderr and "sim-rig" in proc.stderr
        assert "avrdude" not in proc.stdout
        # the port's lock it took is given back (the sim-rig still holds its link's)
        assert [p.name for p in lock_dir.iterdir()] == [os.path.basename(lock_path(link, role="link"))]
    finally:
        log = end(rig)
    assert log == 0


def test_flash_gives_up_on_a_silent_port_within_its_timeout(lock_dir):
    """A port that never answers: the IDENTIFY probe returns within its timeout, not later."""
    from ballplate.link.session import probe_identity

    master, slave = os.openpty()
    try:
        import tty

        tty.setraw(slave)
        t0 = time.monotonic()
        assert probe_identity(os.ttyname(slave), 115200, 1.0) is None
        took = time.monotonic() - t0
        assert 1.0 <= took < 1.0 + 2.0, took  # the timeout, plus at most one read and one write
    finally:
        os.close(master)
        os.close(slave)


# ------------------------------------------------------------------ the lock file itself
HOLD = ("import sys, time; from ballplate.link.portlock import PortLock; "
        "PortLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(600)")


def test_lock_names_its_holder_and_a_killed_holder_frees_it(tmp_path, lock_dir):
    port = tmp_path / "port"
    port.touch()
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(port)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        with pytest.raises(PortInUseError, match=rf"in use by pid {holder.pid} \("):
            PortLock(port).acquire()
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=BUSY_S)
        with PortLock(port) as lock:
            assert open(lock.path).read().startswith(f"{os.getpid()} ")
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
    assert list(lock_dir.iterdir()) == []


def test_lock_is_reentrant_in_one_process_and_freed_by_the_last_release(tmp_path, lock_dir):
    port = tmp_path / "port"
    port.touch()
    outer = PortLock(port).acquire()
    inner = PortLock(port).acquire()  # flash holds it across probe_identity's own lock
    inner.release()
    assert os.path.exists(outer.path)
    probe = subprocess.run([sys.executable, "-c", HOLD, str(port)], capture_output=True, text=True, timeout=BUSY_S)
    assert probe.returncode == 1 and f"in use by pid {os.getpid()}" in probe.stderr
    outer.release()
    assert not os.path.exists(outer.path)


def test_a_port_and_a_symlink_to_it_share_one_lock_and_the_link_role_does_not(tmp_path, lock_dir):
    device = tmp_path / "ttyACM0"
    device.touch()
    alias = tmp_path / "by-id"
    alias.symlink_to(device)
    assert port_key(alias) == port_key(device)
    assert lock_path(alias, role="link") != lock_path(alias)
    with PortLock(device):
        other = subprocess.run([sys.executable, "-c", HOLD, str(alias)], capture_output=True, text=True,
                               timeout=BUSY_S)
        assert other.returncode == 1 and f"{alias}: port in use by pid {os.getpid()}" in other.stderr
        with PortLock(alias, role="link"):  # sim-rig's claim on its link is another lock
            pass
