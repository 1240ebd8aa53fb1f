"""``rig level``'s plate tilt and keys, without a firmware: a session that records what it was sent.

The tilt it commands is read back through the forward kinematics (the plate the arms' angles put
there), so the check does not lean on the inverse solve the level code calls.
"""

import math

import numpy as np
import pytest

from ballplate.calibration.plate_level import IDLE, PlateTilt, level_by_keys
from ballplate.core import config as rigconfig
from ballplate.core.errors import ConfigError
from ballplate.geometry.kinematics import Kinematics


class _Actuator:
    def __init__(self):
        self.sent = []

    def clamp(self, steps):
        return np.asarray(steps, float)

    def send(self, steps):
        self.sent.append(np.asarray(steps, float))


class _Session:
    """What PlateTilt uses of a RigSession: reach a step target, and the actuator's clamp and send."""

    def __init__(self):
        self.actuator = _Actuator()
        self.reached = []

    def reach(self, steps):
        self.reached.append(np.asarray(steps, float))
        return {"position": self.reached[-1]}


def _plate_of(rig, steps):
    kin = Kinematics(rig)
    h, roll, pitch = kin.forward(kin.steps_to_angles(steps))
    return h, math.degrees(roll), math.degrees(pitch)


@pytest.fixture
def rig():
    return rigconfig.load_rig("default")


def test_keys_tilt_the_plate_by_their_step_and_the_offsets_are_its_opposite(rig):
    session, said = _Session(), []
    tilt = PlateTilt(session, rig, None, None, said.append)
    tilt.command()
    step = math.radians(0.5)
    assert level_by_keys(tilt, ["up", "up", "right", IDLE, "save"], step) is True
    _, roll, pitch = _plate_of(rig, session.reached[-1])
    # one step of roll, two of pitch; the forward solve reads the stepped plate back to a step's rounding
    assert roll == pytest.approx(0.5, abs=0.05) and pitch == pytest.approx(1.0, abs=0.05)
    assert tilt.offsets_deg() == pytest.approx((-0.5, -1.0))
    assert len(session.actuator.sent) == 1  # the idle key kept the target streaming
    assert said[-1].startswith("tilt: roll +0.50 deg, pitch +1.00 deg")


def test_a_given_tilt_is_commanded_at_once_and_quit_leaves_nothing_to_save(rig):
    session = _Session()
    tilt = PlateTilt(session, rig, -1.0, 2.0, lambda line: None)
    tilt.command()
    _, roll, pitch = _plate_of(rig, session.reached[-1])
    assert roll == pytest.approx(-1.0, abs=0.05) and pitch == pytest.approx(2.0, abs=0.05)
    assert level_by_keys(tilt, ["left", "quit"], math.radians(0.1)) is False
    assert level_by_keys(tilt, [], math.radians(0.1)) is False  # the keys ran out: not saved


def test_a_nudge_beyond_the_offset_range_is_refused_and_the_plate_stays(rig):
    session, said = _Session(), []
    limit = rigconfig.MAX_LEVEL_OFFSET_DEG
    tilt = PlateTilt(session, rig, limit - 0.05, 0.0, said.append)
    tilt.command()
    moves = len(session.reached)
    tilt.nudge(math.radians(0.1), 0.0)
    assert len(session.reached) == moves
    assert said[-1] == f"at the +-{limit:g} deg limit of a level offset"
    assert tilt.offsets_deg()[0] == pytest.approx(-(limit - 0.05))


def test_an_unknown_key_is_a_one_line_error(rig):
    tilt = PlateTilt(_Session(), rig, None, None, lambda line: None)
    tilt.command()
    with pytest.raises(ConfigError, match="unknown key 'x'"):
        level_by_keys(tilt, ["x"], 0.01)
