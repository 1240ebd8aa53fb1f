"""``ballplate sim-rig --start-mm X,Y,Z``: a ball dropped on the virtual rig's still, level plate
rises after its n-th impact to e^(2n) h (the closed form of a drop with restitution e), seen at the
camera's frames (the bad starts are rows of test_cli_bad_input)."""

import math
import subprocess
import sys
import time

import pytest

from ballplate.core.config import G, load_rig
from ballplate.emulation.virtual_rig import VirtualRig

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

H = 0.10  # drop height (m): the ball's lowest point above the plate


def _hops(samples):
    """Split frame samples (t, z, impacts) into hops by the impact count; each hop's samples."""
    hops: dict[int, list[tuple[float, float]]] = {}
    for t, z, n in samples:
        hops.setdefault(n, []).append((t, z))
    return hops


def test_a_drop_on_the_virtual_rig_rises_to_e2n_h(tmp_path):
    import io

    rig = load_rig()
    e = rig.ball.restitution
    samples = []
    vr = VirtualRig(rig, start_xy=(0.0, 0.0), start_z=H, path=str(tmp_path / "tty"), out=io.StringIO())
    read = vr.camera.read

    def read_and_note_truth():  # the truth at each camera frame, as the rig's Pixy2 sees it
        s = vr.sim.state
        samples.append((s.t, s.z, s.impacts))
        return read()

    vr.camera.read = read_and_note_truth
    with vr:
        end = time.monotonic() + 10.0
        while time.monotonic() < end and (not samples or samples[-1][0] < 1.0):
            time.sleep(0.05)
    assert samples and samples[-1][0] >= 1.0, "the virtual rig's clock did not reach 1 s"
    # no host: the motors hold home, the plate is still and level
    assert abs(vr.sim.state.roll) < 1e-9 and abs(vr.sim.state.pitch) < 1e-9
    hops = _hops(samples)
    t0, z0 = samples[0][0], samples[0][1]
    assert hops[0] and z0 <= H + 1e-9 and z0 >= H - 0.5 * G * t0 * t0 - 1e-9
    for n in (1, 2, 3):
        hop = hops.get(n)
        assert hop and len(hop) >= 3, f"no frames of hop {n}"
        apex = e ** (2 * n) * H
        seen = max(z for _, z in hop)
        # the frame nearest the apex is within half the largest frame gap of it: the ball is
        # at most g (gap/2)^2 / 2 below its apex there
        gap = max(b[0] - a[0] for a, b in zip(hop, hop[1:]))
        floor = 0.5 * G * (0.5 * gap) ** 2
        assert apex - floor - 1e-9 <= seen <= apex + 1e-9, (n, seen, apex, floor)
        # and the hop lasts 2 v / g with v = e^n sqrt(2 g h): its frames span no longer
        assert hop[-1][0] - hop[0][0] <= 2.0 * e ** n * math.sqrt(2.0 * H / G) + 1e-9


def test_sim_rig_start_mm_puts_the_dropped_ball_there():
    """The command's own path: the ball dropped at (30, -20) mm on the level plate lands and stays there."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "ballplate", "sim-rig", "--start-mm", "30,-20,40",
                          "--duration", "1.0"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert "ball at (30.0, -20.0) mm" in run.stdout.splitlines()[-1]


def test_a_rolling_rig_has_its_root_finder_before_a_first_landing_needs_it(tmp_path):
    """The plate's microsteps can lift a rolling ball off; its landing needs scipy's root finder, whose import
    (0.5 s) on the rig's thread would stall the board, its camera and its physics that long (the host then
    loses its frames). The rig imports it while the host connects: loaded before the firmware is even started."""
    script = ("import sys, threading\n"
              "from ballplate.core.config import load_rig\n"
              "from ballplate.emulation.virtual_rig import VirtualRig\n"
              f"VirtualRig(load_rig(), path={str(tmp_path / 'tty')!r})\n"
              "for th in threading.enumerate():\n"
              "    if th.name == 'root-finder-import':\n"
              "        th.join(30)\n"
              "print('scipy.optimize' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.split() == ["True"], out.stdout + out.stderr
