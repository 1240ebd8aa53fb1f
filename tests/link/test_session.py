"""RigSession against the firmware's own core behind a pseudo-terminal: the order that keeps the plate safe."""

import dataclasses
import math

import pytest

from ballplate.core.config import load_rig
from ballplate.core.errors import DeviceError, ProtocolError
from ballplate.emulation.virtual_port import VirtualFirmware
from ballplate.geometry.kinematics import Kinematics, level_pose
from ballplate.link import protocol_table
from ballplate.link.session import RigSession, probe_identity

S = protocol_table.BY_STATE_NAME


@pytest.fixture
def vrig():
    vf = VirtualFirmware()
    vf.start()
    yield vf
    vf.stop()


@pytest.fixture
def rig():
    return load_rig()


def _tilted(rig, roll_deg, pitch_deg):
    """Step targets of a tilted plate at home height, inside the firmware's envelope."""
    sol = Kinematics(rig).solve(rig.geometry.home_height, math.radians(roll_deg), math.radians(pitch_deg))
    return [int(v) for v in sol.steps]


def _level_steps(rig):
    """Where the kinematics puts the level plate: the pose a session must leave the rig in."""
    return [int(v) for v in Kinematics(rig).solve(*level_pose(rig)).steps]


def test_a_session_enables_on_entry_and_levels_and_disables_on_exit(vrig, rig):
    with RigSession(vrig.path, rig, timeout_s=0.1) as session:
        assert session.link.state_name == "RUNNING" and vrig.core.drivers_enabled
        target = _tilted(rig, 3.0, -2.0)
        session.reach(target)
        assert list(vrig.core.positions()) == target
    assert not vrig.core.drivers_enabled and vrig.core.state == S["IDLE"]
    assert list(vrig.core.positions()) == _level_steps(rig)
    assert not session.link.connected


@pytest.mark.parametrize("error", [RuntimeError("a bug in the body"), KeyboardInterrupt()])
def test_the_motors_are_levelled_and_disabled_even_when_the_body_raises(vrig, rig, error):
    with pytest.raises(type(error)):
        with RigSession(vrig.path, rig, timeout_s=0.1) as session:
            session.reach(_tilted(rig, -4.0, 1.0))
            raise error
    assert not vrig.core.drivers_enabled and vrig.core.state == S["IDLE"]
    assert list(vrig.core.positions()) == _level_steps(rig)
    assert not session.link.connected


def test_the_bodys_error_is_kept_when_stopping_fails_too(vrig, rig):
    def failing_shutdown(*args, **kwargs):
        raise DeviceError("stopping failed")

    with pytest.raises(RuntimeError, match="the first error"):
        with RigSession(vrig.path, rig, timeout_s=0.1) as session:
            session.actuator.shutdown = failing_shutdown
            raise RuntimeError("the first error")
    assert not session.link.connected  # the port is closed whatever failed before


def test_a_failed_stop_is_raised_when_the_body_succeeded(vrig, rig):
    def failing_shutdown(*args, **kwargs):
        raise DeviceError("stopping failed")

    with pytest.raises(DeviceError, match="stopping failed"):
        with RigSession(vrig.path, rig, timeout_s=0.1) as session:
            session.actuator.shutdown = failing_shutdown
    assert not session.link.connected


def test_a_firmware_built_for_another_geometry_is_refused_before_anything_moves(vrig, rig):
    other = rig.replace(geometry=dataclasses.replace(rig.geometry, crank_mm=62.0))
    session = RigSession(vrig.path, other, timeout_s=0.1)
    with pytest.raises(ProtocolError, match="envelope was built for another rig geometry"):
        session.connect()
    assert vrig.core.state == S["BOOT"] and not vrig.core.drivers_enabled
    assert not session.link.connected  # what connect opened it closed again


def test_without_the_envelope_check_the_firmware_is_named_first_and_enable_refuses(vrig, rig):
    other = rig.replace(geometry=dataclasses.replace(rig.geometry, crank_mm=62.0))
    with pytest.raises(ProtocolError, match="envelope was built for another rig geometry"):
        with RigSession(vrig.path, other, timeout_s=0.1).connect(enable=False, check_envelope=False) as session:
            assert session.identity["protocol_version"] == protocol_table.PROTOCOL_VERSION
            session.enable()
    assert vrig.core.state == S["BOOT"] and not vrig.core.drivers_enabled
    assert not session.link.connected


def test_a_session_without_a_rig_only_identifies(vrig):
    with RigSession(vrig.path, reconnect=False) as session:
        assert session.identity["table_hash"] == protocol_table.TABLE_HASH
        assert not session.may_be_moving
        with pytest.raises(DeviceError, match="no rig to move"):
            session.reach([0, 0, 0])
    assert vrig.core.state == S["BOOT"] and not session.link.connected


def test_probe_identity_reads_the_version_and_hash(vrig):
    reply = probe_identity(vrig.path, timeout_s=2.0)
    assert reply["protocol_version"] == protocol_table.PROTOCOL_VERSION and reply["table_hash"] == protocol_table.TABLE_HASH
    assert reply["watchdog_ms"] == 250  # this version's layout: the other fields are read too


def test_probe_identity_of_a_missing_port_is_a_device_error(tmp_path):
    with pytest.raises(DeviceError, match="cannot open"):
        probe_identity(str(tmp_path / "nope"))
