"""``ballplate rig check|jog|level`` against ``sim-rig`` built right and built with a builder's mistakes.

sim-rig runs the firmware's own core against the simulated plant and Pixy2; ``--mistake`` wires it
wrong the way a builder does (a motor reversed, two motors' cables swapped, the drivers at another
microstep setting, no Pixy2 on the SPI header). ``rig check`` must pass the right rig and name each
mistake with its fix; nothing here knows which mistake was made but the sim-rig process.
"""

import json
import os
import pty
import select
import signal
import subprocess
import sys
import time

import pytest
from cli_in_process import run_main

from ballplate.emulation.virtual_rig import Mistakes

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)


def ballplate(*args, timeout=120, **kw):
    return subprocess.run([sys.executable, "-m", "ballplate", *args], capture_output=True, text=True,
                          timeout=timeout, **kw)


class SimRig:
    def __init__(self, tmp_path, *mistakes, start=(60.0, 20.0)):
        self.path = str(tmp_path / "ttyRIG")
        args = [sys.executable, "-m", "ballplate", "sim-rig", "--link", self.path, "--start-x-mm", str(start[0]),
                "--start-y-mm", str(start[1])]
        for m in mistakes:
            args += ["--mistake", m]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for line in self.proc.stdout:
            if line.startswith("pty "):
                break

    def close(self):
        self.proc.terminate()
        self.proc.communicate(timeout=10)


def _reap(pid, timeout):
    """The child's exit status, killing it first if it has not exited within ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return status
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    return os.waitpid(pid, 0)[1]


@pytest.fixture
def simrig(tmp_path):
    rigs = []

    def start(*mistakes, **kw):
        r = SimRig(tmp_path, *mistakes, **kw)
        rigs.append(r)
        return r.path

    yield start
    for r in rigs:
        r.close()


def check(port, *extra):
    proc = ballplate("rig", "check", "--port", port, "--json", *extra)
    assert proc.returncode in (0, 1), proc.stderr
    return proc.returncode, {i["name"]: i for i in json.loads(proc.stdout)}


def test_rig_check_passes_a_rig_built_right(simrig):
    rc, items = check(simrig())
    assert rc == 0, items
    assert all(i["ok"] for i in items.values())
    assert set(items) == {"firmware", "limits", "pixy2", "ball", "motor A", "motor B", "motor C"}
    assert items["pixy2"]["rate"] > 45
    for m in "ABC":
        assert items[f"motor {m}"]["moves_motor"] == m and 0.75 < items[f"motor {m}"]["gain"] < 1.35


@pytest.mark.parametrize("mistake,failed,words", [
    ("reversed:B", {"motor B": "motor B is wired reversed: swap the two wires of one coil"}, None),
    ("swapped:A,C", {"motor A": "motors A and C are swapped", "motor C": "motors C and A are swapped"}, None),
    # drivers at 6400 move half as far (the smaller motion to see); a driver at half the rig's microsteps (twice as
    # far) is named the same way, tests/calibration/test_motor_fit.py (factors 2, 1/2 and 4)
    ("microsteps:6400", {m: "stepper.microsteps_per_rev = 6400" for m in ("motor A", "motor B", "motor C")}, None),
])
def test_rig_check_names_each_mistake_and_its_fix(simrig, mistake, failed, words):
    rc, items = check(simrig(mistake))
    assert rc == 1
    for name, item in items.items():
        if name in failed:
            assert item["ok"] is False and failed[name] in item["fix"], (name, item)
        else:
            assert item["ok"] is True, (name, item)


def test_rig_check_without_a_pixy2_names_the_cable_and_skips_the_motors(simrig):
    rc, items = check(simrig("no-pixy2"))
    assert rc == 1
    assert items["pixy2"]["ok"] is False and "ICSP" in items["pixy2"]["fix"] and items["pixy2"]["rate"] < 5
    assert "PIXY_OK flag is clear" in items["pixy2"]["seen"]
    assert all(items[f"motor {m}"]["ok"] is None for m in "ABC")


def test_mistake_specs_are_checked():
    assert Mistakes.parse(["reversed:b", "swapped:A,C", "microsteps:1600", "no-pixy2"]) == \
        Mistakes((1,), (0, 2), 1600, True)
    # the physical motors: A's STEP/DIR move C, C's move A (reversed: B backwards); twice as far
    m = Mistakes((1,), (0, 2), 1600)
    assert m.physical((10, 20, 30), (0, 0, 0), 3200) == (60, -40, 20)
    # refused before a rig starts, through main() in this process (the fixture above runs sim-rig as a process)
    for bad in ("reversed:D", "swapped:A,A", "microsteps:x", "wrong"):
        code, _, err = run_main(["sim-rig", "--mistake", bad, "--duration", "0.1"])
        assert code == 2 and "--mistake" in err and err.count("\n") == 1


def test_rig_jog_moves_one_motor_and_reports_the_pose(simrig):
    port = simrig()
    proc = ballplate("rig", "jog", "--port", port, "--motor", "B", "--deg", "5", "--hold", "0.3")
    assert proc.returncode == 0, proc.stderr
    line = proc.stdout.strip()
    assert line.startswith("motor B at ") and "(+5 deg from home" in line, line
    # raising B (at 120 deg) tilts the plate: both roll and pitch change
    roll = float(line.split("roll ")[1].split(" deg")[0])
    assert abs(roll) > 0.3


def test_rig_level_by_keys_saves_offsets_and_force_guards_them(simrig, tmp_path):
    port = simrig()
    rig = tmp_path / "my-rig.toml"
    rig.write_text('# my rig\nprofile = "default"\n\n[ball]\ndiameter_mm = 40.0  # solid\n')
    # piped keys: two steps of pitch up, one of roll left, then save
    proc = ballplate("rig", "level", "--port", port, "--rig", str(rig), input="up up left save\n")
    assert proc.returncode == 0, proc.stderr
    text = rig.read_text()
    assert "# my rig" in text and "diameter_mm = 40.0  # solid" in text
    assert "level_offset_roll_deg = 0.100" in text and "level_offset_pitch_deg = -0.200" in text
    from ballplate.core.config import load_rig

    assert load_rig(str(rig)).plate.level_offset == pytest.approx((0.1 * 3.14159265 / 180, -0.2 * 3.14159265 / 180))
    # the file has offsets now: a second run needs --force, and then starts from them
    # the refusals through main() in this process (the runs around them are processes)
    code, _, err = run_main(["rig", "level", "--port", port, "--rig", str(rig), "--roll-deg", "0.5", "--pitch-deg", "0"])
    assert code == 2 and "--force" in err and err.count("\n") == 1
    forced = ballplate("rig", "level", "--port", port, "--rig", str(rig), "--roll-deg", "0.5", "--pitch-deg", "0",
                       "--force")
    assert forced.returncode == 0, forced.stderr
    assert "level_offset_roll_deg = -0.400" in rig.read_text()  # commanded: -0.1 (the old offset) + 0.5
    quit_ = ballplate("rig", "level", "--port", port, "--rig", str(rig), "--force", input="down quit\n")
    assert quit_.returncode == 1 and "not saved" in quit_.stdout
    assert "level_offset_roll_deg = -0.400" in rig.read_text()
    code, _, err = run_main(["rig", "level", "--port", port, "--rig", "paper", "--roll-deg", "0", "--pitch-deg", "0"])
    assert code == 2 and "rig file" in err


def test_rig_level_arrow_keys_on_a_terminal(simrig, tmp_path):
    """The interactive path: arrow-key escape sequences on a real pseudo-terminal, Enter saves."""
    port = simrig()
    rig = tmp_path / "r.toml"
    rig.write_text('profile = "default"\n')
    pid, fd = pty.fork()
    if pid == 0:  # the child: ballplate on the terminal
        os.execv(sys.executable, [sys.executable, "-m", "ballplate", "rig", "level", "--port", port, "--rig", str(rig)])
    out = b""
    try:
        def read_until(word, timeout=30):
            nonlocal out
            end = time.monotonic() + timeout
            while word not in out and time.monotonic() < end:
                if not select.select([fd], [], [], 0.1)[0]:
                    continue
                try:
                    out += os.read(fd, 4096)
                except OSError:
                    break
            return word in out

        assert read_until(b"Enter saves"), out
        time.sleep(1.0)  # a user thinking: the watchdog (250 ms) must stay fed meanwhile
        os.write(fd, b"\x1b[C")  # right arrow: roll +0.1
        assert read_until(b"roll +0.10 deg"), out
        os.write(fd, b"\x1b[A")  # up arrow: pitch +0.1
        assert read_until(b"pitch +0.10 deg"), out
        os.write(fd, b"\r")
        assert read_until(b"saved into"), out
    finally:
        status = _reap(pid, timeout=30)
    assert os.waitstatus_to_exitcode(status) == 0, out
    assert "level_offset_roll_deg = -0.100" in rig.read_text() and "level_offset_pitch_deg = -0.100" in rig.read_text()


def test_rig_check_names_the_firmware_before_refusing_another_geometrys_envelope(simrig, tmp_path):
    port = simrig()
    rig = tmp_path / "longer-cranks.toml"
    rig.write_text('profile = "default"\n\n[geometry]\ncrank_mm = 62.0\n')
    proc = ballplate("rig", "check", "--port", port, "--rig", str(rig))
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stdout.startswith("firmware  ok   protocol v"), proc.stdout  # who answered, then the refusal
    assert "limits" not in proc.stdout
    assert "envelope was built for another rig geometry" in proc.stderr and proc.stderr.count("\n") == 1


def test_rig_level_from_python_needs_the_tilt_or_the_keys(tmp_path):
    # the terminal reader belongs to the command line; a Python caller passes its keys (or a tilt)
    from ballplate.app.bringup import LevelOptions, level
    from ballplate.core.errors import ConfigError

    rig = tmp_path / "my-rig.toml"
    rig.write_text('profile = "default"\n')
    with pytest.raises(ConfigError, match="give the tilt .* or the keys"):
        level(LevelOptions(port=str(tmp_path / "no-such-port"), rig=str(rig)))
    assert rig.read_text() == 'profile = "default"\n'
