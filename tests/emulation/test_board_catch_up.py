"""The virtual board's clock follows the wall clock: a stall of its thread is caught up on, tick by tick.

The board's thread is driven here by hand (``_step`` with the wall time since the last pass), so a
stall is exact and nothing depends on this machine's scheduling.
"""

import os
import tty

import pytest

from ballplate.core.config import load_rig
from ballplate.emulation.virtual_port import MAX_CATCH_UP_S, VirtualFirmware, split_frames
from ballplate.emulation.virtual_rig import VirtualRig
from ballplate.link.framing import encode_frame
from ballplate.link.protocol_table import BY_NAME
from ballplate.sim.plant import random_plant

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)


def _board():
    ticks = []
    vf = VirtualFirmware(on_step=lambda t, positions: ticks.append(t))
    return vf, ticks


def test_a_normal_pass_advances_the_board_once_by_the_wall_time():
    vf, ticks = _board()
    try:
        vf._step(0.004, False)
        assert vf.core.time_us == 4000 and len(ticks) == 1
        assert vf.caught_up_s == 0.0 and vf.behind_s == 0.0
    finally:
        vf.core.close()


def test_the_board_keeps_the_wall_time_whatever_the_size_of_its_passes():
    """The core's clock runs in 50 us ticks; a pass's fraction of a tick is carried to the next pass, never
    rounded up: a thousand passes of 1030 us (a 1 ms select and its overhead) are 1.03 s of board time, to a
    tick, where rounding each up to 1050 us would run the rig 2 % fast."""
    vf, ticks = _board()
    try:
        for _ in range(1000):
            vf._step(0.00103, False)
        assert abs(vf.core.time_us - 1_030_000) < 50 and len(ticks) == 1000
        vf._step(0.000001, False)  # a 1 us pass: owed to the clock, never a whole tick of its own
        assert abs(vf.core.time_us - 1_030_001) < 50
    finally:
        vf.core.close()


def test_a_stall_is_caught_up_on_in_ticks_of_the_period():
    vf, ticks = _board()
    try:
        vf._step(0.080, False)  # the thread slept 80 ms: the board lived through all of them
        assert vf.core.time_us == 80_000
        assert len(ticks) == 80 and ticks[0] == pytest.approx(0.001) and ticks[-1] == pytest.approx(0.080)
        assert vf.caught_up_s == pytest.approx(0.080) and vf.behind_s == 0.0
    finally:
        vf.core.close()


def test_a_stall_longer_than_the_limit_leaves_the_board_behind_by_the_rest():
    vf, _ = _board()
    try:
        vf._step(MAX_CATCH_UP_S + 0.3, False)
        assert vf.core.time_us == round(MAX_CATCH_UP_S * 1e6)
        assert vf.behind_s == pytest.approx(0.3)
    finally:
        vf.core.close()


def _pty_board():
    vf = VirtualFirmware()
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    vf._master, vf._slave = master, slave
    fed = []
    rx = vf.core.rx
    vf.core.rx = lambda data: (fed.append((vf.core.time_us, data)), rx(data))
    return vf, slave, fed


def _ping(token):
    return encode_frame(token, BY_NAME["PING"].id, token.to_bytes(4, "little"))


def test_the_host_bytes_that_came_during_a_stall_are_read_before_the_catch_up():
    vf, slave, fed = _pty_board()
    try:
        os.write(slave, _ping(7))
        vf._step(0.050, False)  # select saw nothing before the stall; the bytes came during it
        assert vf.bytes_in == len(_ping(7)) and fed == [(0, _ping(7))]
    finally:
        vf._close_pty()
        vf.core.close()


def test_the_host_frames_of_a_stall_are_fed_spread_over_it():
    """Three frames sent during a 90 ms stall reach the firmware 0, 30 and 60 ms into its catch-up (a host
    sending at 33 Hz), not all at its start: a host that kept sending keeps the 250 ms watchdog quiet."""
    vf, slave, fed = _pty_board()
    try:
        os.write(slave, _ping(1) + _ping(2) + _ping(3))
        vf._step(0.090, False)
        assert [t for t, _ in fed] == [0, 30_000, 60_000]
        assert [data for _, data in fed] == [_ping(1), _ping(2), _ping(3)]
    finally:
        vf._close_pty()
        vf.core.close()


def test_the_host_round_trip_runs_from_a_blocks_leaving_to_the_next_set_targets_arriving():
    """The host's part of the loop on the board's clock: a SET_TARGETS whose last byte is read 4 ms after a
    BLOCKS left is 4 ms, however its bytes are cut; a second one answering no new BLOCKS is not timed. Bytes
    read in a pass came in during it: they are timed at its end, not at the board's time before it."""
    vf, slave, _ = _pty_board()
    try:
        targets = encode_frame(2, BY_NAME["SET_TARGETS"].id, bytes(12))
        vf._frame_t = 0.0
        vf._step(0.002, False)
        vf._note_frames(encode_frame(1, BY_NAME["BLOCKS"].id, b""))  # left at 2 ms
        os.write(slave, targets[:3])
        vf._step(0.003, True)  # read in the pass to 5 ms, not a frame yet
        os.write(slave, targets[3:] + targets)
        vf._step(0.001, True)  # its rest read in the pass to 6 ms, and a repeat
        assert list(vf.targets_round_trip_s) == [pytest.approx(0.004)]
    finally:
        vf._close_pty()
        vf.core.close()


def test_frames_are_cut_after_their_delimiters():
    assert split_frames(b"ab\x00c\x00de") == [b"ab\x00", b"c\x00", b"de"]
    assert split_frames(b"") == [] and split_frames(b"\x00") == [b"\x00"]


def _rig(tmp_path, name):
    return VirtualRig(load_rig(), seed=3, start_xy=(0.02, 0.01), path=str(tmp_path / name), plant=random_plant(10_003))


def test_a_stalled_board_is_where_a_board_that_never_stalled_is(tmp_path):
    """The plant and the camera live through a stall: after 100 ms of stall the ball, the time and the
    camera's frames are those of a board stepped every millisecond through the same wall time."""
    steady, stalled = _rig(tmp_path, "a"), _rig(tmp_path, "b")
    try:
        for _ in range(200):
            steady.vf._step(0.001, False)
        for _ in range(50):
            stalled.vf._step(0.001, False)
        stalled.vf._step(0.100, False)
        for _ in range(50):
            stalled.vf._step(0.001, False)
        assert stalled.vf.core.time_us == steady.vf.core.time_us == 200_000
        assert stalled.frames == steady.frames == 12  # 60 fps over 0.2 s
        a, b = steady.sim.state, stalled.sim.state
        assert (b.x, b.y, b.vx, b.vy) == (a.x, a.y, a.vx, a.vy)
        assert abs(a.x - 0.02) + abs(a.y - 0.01) > 1e-6  # the plate is off level: the ball did roll
    finally:
        steady.vf.core.close()
        stalled.vf.core.close()


def test_the_host_bytes_reach_the_firmware_at_the_end_of_the_pass_they_woke():
    """A PING read in a 3 ms pass (the select woke on it) is given to the firmware at the pass's end, 4 ms on
    the board's clock (1 ms of the pass before plus the 3 ms it lasted), when the bytes had come in."""
    vf, slave, fed = _pty_board()
    try:
        vf._step(0.001, False)
        os.write(slave, _ping(5))
        vf._step(0.003, True)
        assert fed == [(4000, _ping(5))]
    finally:
        vf._close_pty()
        vf.core.close()
