"""``sim-rig --place-on-run``: the ball waits at its start, at rest, until the firmware runs.

The camera's last frames before RUNNING reach the host after it (its latency, the firmware's poll, the
link): held until then, the ball those frames show is where the run starts it, not wherever an unlevelled
plate rolled it while the host connected. Board time is stepped here by hand, 1 ms a tick, with no host: the firmware stays in BOOT.
"""

import io
import math

import numpy as np

from ballplate.core.config import G, load_rig
from ballplate.emulation.virtual_rig import VirtualRig
from ballplate.sim.plant import Plant

START = (0.1, 0.0)  # m
OFF_LEVEL_DEG = 1.0  # roll and pitch: the plate 1.41 deg off level


def _idle_second(place_on_run: bool):
    """One second of board time without a host: the ball at its end, and the camera's frames."""
    vr = VirtualRig(load_rig(), start_xy=START, out=io.StringIO(), place_on_run=place_on_run,
                    plant=Plant(roll_offset_deg=OFF_LEVEL_DEG, pitch_offset_deg=OFF_LEVEL_DEG))
    frames = []
    read = vr.camera.read

    def read_and_keep():
        frames.append(read())
        return frames[-1]

    vr.camera.read = read_and_keep
    for _ in range(1000):
        vr.vf._tick(1000)
    return vr.sim.state, frames


def test_without_it_the_ball_rolls_down_the_unlevelled_plate():
    state, _ = _idle_second(False)
    # a rolling ball on the slope: (5/7) g sin(tilt) t^2 / 2 = 86 mm in 1 s, less its rolling resistance
    slope = math.radians(math.hypot(OFF_LEVEL_DEG, OFF_LEVEL_DEG))
    rolled = math.hypot(state.x - START[0], state.y - START[1])
    assert 0.5 * 0.5 * (5 / 7) * G * math.sin(slope) < rolled <= 0.5 * (5 / 7) * G * math.sin(slope)


def test_with_it_the_ball_is_held_at_its_start_and_every_frame_sees_it_there():
    state, frames = _idle_second(True)
    assert (state.x, state.y) == START
    assert len(frames) == 60  # a second of the 60 Hz camera
    seen = np.array([(b.x, b.y) for f in frames for b in f.blocks[:1]], float)
    # the Pixy2's noise (0.4 px RMS) moves a still ball's whole-pixel block by 2 px at most; the rolling ball
    # of the test above leaves by 50 px (1.6 mm a pixel)
    assert len(seen) >= 50 and np.max(np.abs(seen - np.median(seen, axis=0))) <= 2


def test_the_run_that_ends_keeps_the_ball_where_it_was_in_the_truth():
    """The firmware leaves RUNNING inside a board tick and its event comes at the tick's end, after that tick's
    camera frame: the ball is held again only from the event on, so the run's last truth sample is the ball
    where it rolled to, not back at its start."""
    from types import SimpleNamespace

    from ballplate.emulation.virtual_rig import RUNNING
    from ballplate.link import protocol_table

    idle = protocol_table.BY_STATE_NAME["IDLE"]
    vr = VirtualRig(load_rig(), start_xy=START, out=io.StringIO(), place_on_run=True,
                    plant=Plant(roll_offset_deg=OFF_LEVEL_DEG, pitch_offset_deg=OFF_LEVEL_DEG))
    vr.vf.core = SimpleNamespace(state=RUNNING)  # the board stepped by hand: its state as the hooks read it
    home = (0, 0, 0)
    vr._on_event(0.0, RUNNING, 0)
    for k in range(1, 501):  # half a second of RUNNING on the unlevelled plate: the ball rolls
        vr._on_step(k * 0.001, home)
        vr._frame(k * 0.001)
    vr.vf.core.state = idle  # the tick in which it stops: the step hook and the frame before the event
    t = 0.5 + 1.0 / 60.0
    vr._on_step(t, home)
    vr._frame(t)
    vr._on_event(t, idle, 0)
    run = vr.truth.last_run
    x, y = run.xy[-1]
    assert run.t[-1] > 0.5 and math.hypot(x - START[0], y - START[1]) > 0.005  # rolled 21 mm by then
