"""What crosses between the virtual board and the outside, timed as it happens.

The board's thread advances the firmware core by the wall time of each pass (about 1 ms, more on a busy
machine). The host's bytes, which woke the pass, reach the firmware when they came in: at the pass's end,
never before; a camera frame delivered inside a pass reaches the bus at its end, and the board's part of
the latency is timed from its delivery. The thread is driven here by hand (``_step`` with the wall time
since the last pass), so nothing depends on this machine's scheduling. When the host's bytes reach the
firmware is tested beside the other pty timings, in ``test_board_catch_up.py``.
"""

import math

import pytest

from ballplate.core.config import load_rig
from ballplate.emulation.virtual_rig import VirtualRig
from ballplate.sim.plant import random_plant

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

def test_the_boards_part_of_the_latency_runs_from_the_cameras_delivery_not_from_the_pass_end(tmp_path):
    """Passes of 5 ms: frame 2, delivered at 2/60 s = 33.33 ms, reaches the bus at 35 ms, the end of the pass
    it fell in; its BLOCKS is timed from 33.33 ms, so the 1.67 ms it waited counts in the board's part."""
    vr = VirtualRig(load_rig(), seed=3, start_xy=(0.0, 0.0), path=str(tmp_path / "tty"), plant=random_plant(10_003))
    handed = []
    pixy_frame = vr.vf.core.pixy_frame
    vr.vf.core.pixy_frame = lambda blocks: (handed.append(vr.vf.core.time_us), pixy_frame(blocks))
    try:
        for _ in range(8):
            vr.vf._step(0.005, False)
        assert handed == [20_000, 35_000]
        assert vr.vf._frame_t == pytest.approx(2 / 60)
    finally:
        vr.vf.core.close()


def test_the_plate_hold_at_each_exposure_is_the_time_since_the_last_pass_end(tmp_path):
    """Passes of 5 ms end at 5, 10, 15 ... ms, and the plate takes the firmware's counts there: a frame exposed
    at t_e saw the counts of the pass end before it, held t_e mod 5 ms (5 ms when it fell on a pass end)."""
    vr = VirtualRig(load_rig(), seed=3, start_xy=(0.0, 0.0), path=str(tmp_path / "tty"), plant=random_plant(10_003))
    exposed = []
    read = vr.camera.read
    vr.camera.read = lambda: (lambda obs: (exposed.append(obs.t), obs)[1])(read())
    try:
        for _ in range(40):
            vr.vf._step(0.005, False)
        held = [t - 0.005 * (math.ceil(t / 0.005 - 1e-9) - 1) for t in exposed if t > 0.005]
        assert len(held) >= 9 and list(vr.plate_hold_s) == pytest.approx(held, abs=1e-9)
        assert all(0.0 < h <= 0.005 for h in vr.plate_hold_s)
    finally:
        vr.vf.core.close()

