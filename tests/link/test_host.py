"""The host link against the firmware's own core behind a pseudo-terminal (real pyserial)."""

import os
import threading
import time

import numpy as np
import pytest

from ballplate.core.config import load_rig
from ballplate.core.errors import DeviceError, ProtocolError, RigStoppedError
from ballplate.link import protocol_table
from ballplate.link.devices import FirmwareActuator, FirmwareBlockSource
from ballplate.link.framing import FrameDecoder, encode_frame
from ballplate.link.link import FirmwareLink
from ballplate.link.messages import pack
from ballplate.emulation.virtual_port import VirtualFirmware
from ballplate.vision.locate import BallLocator

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

S = protocol_table.BY_STATE_NAME


class Camera:
    """A 60 Hz frame feed for the firmware's Pixy2 emulator."""

    def __init__(self, blocks):
        self.blocks = blocks
        self.k = 0

    def __call__(self, t):
        k = int(t * 60)
        if k > self.k:
            self.k = k
            return t, self.blocks
        return None


@pytest.fixture
def vrig():
    events = []
    vf = VirtualFirmware(on_event=lambda t, s, r: events.append((t, s, r)),
                         pixy_frames=Camera([(1, 150, 100, 14, 13, 0, 2, 7)]))
    vf.events = events
    vf.start()
    yield vf
    vf.stop()


@pytest.fixture
def link(vrig):
    ln = FirmwareLink(vrig.path, timeout=0.1).open()
    yield ln
    ln.close()


@pytest.fixture
def rig():
    return load_rig()


def tilted(rig, roll_deg=0.0, pitch_deg=0.0):
    """Step targets of a tilted plate at home height (inside the firmware's envelope)."""
    import math

    from ballplate.geometry.kinematics import Kinematics

    sol = Kinematics(rig).solve(rig.geometry.home_height, math.radians(roll_deg), math.radians(pitch_deg))
    return [int(v) for v in sol.steps]


def test_identify_reports_our_protocol(link):
    assert link.identity["protocol_version"] == protocol_table.PROTOCOL_VERSION
    assert link.identity["table_hash"] == protocol_table.TABLE_HASH
    assert link.identity["watchdog_ms"] == 250
    assert link.state_name == "BOOT"
    assert link.ping() < 0.1


def _v1_frame(seq: int, msg: int, payload: bytes) -> bytes:
    """A frame as protocol v1 framed it: CRC-16/CCITT-FALSE instead of CRC-32."""
    from ballplate.link.framing import cobs_encode, crc16_ccitt_false

    body = bytes([seq, msg]) + payload
    return cobs_encode(body + crc16_ccitt_false(body).to_bytes(2, "little")) + b"\x00"


def _impostor(path_holder, version, table_hash, answer_every=1):
    """A pty peer answering IDENTIFY like a firmware of another protocol (v1: CRC-16 and its layout).

    With ``answer_every`` N it answers only every Nth IDENTIFY it reads, as a line that loses most exchanges."""
    master, slave = os.openpty()
    import tty
    tty.setraw(slave)
    path_holder.append(os.ttyname(slave))
    stop = threading.Event()

    def run():
        dec = FrameDecoder()
        seen = 0
        while not stop.is_set():
            try:
                data = os.read(master, 256)
            except OSError:
                return
            if version == 1:  # it cannot read our frames; it sends its telemetry, framed its way
                import struct

                os.write(master, _v1_frame(0, 0x86, struct.pack("<IBB", 0, 0, 20)))
                continue
            for f in dec.feed(data):
                if f.msg == protocol_table.BY_NAME["IDENTIFY"].id:
                    seen += 1
                    if seen % answer_every:
                        continue
                    mid, payload = pack("IDENTIFY_REPLY", req_seq=f.seq, protocol_version=version,
                                        table_hash=table_hash, tick_hz=20000, watchdog_ms=250,
                                        hard_max_speed_steps_s=8000,
                                        hard_max_accel_steps_s2=200000, board=1, state=0,
                                        envelope_hash=0, hard_max_tilt_cdeg=1200)
                    os.write(master, encode_frame(0, mid, payload))

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return master, slave, stop


def test_other_protocol_version_is_refused_with_what_to_flash():
    holder = []
    master, slave, stop = _impostor(holder, protocol_table.PROTOCOL_VERSION + 1, 0x12345678)
    try:
        with pytest.raises(ProtocolError) as exc:
            FirmwareLink(holder[0]).open()
        msg = str(exc.value)
        assert f"protocol v{protocol_table.PROTOCOL_VERSION + 1}" in msg and "flash firmware/ballplate_fw" in msg
        assert f"needs protocol v{protocol_table.PROTOCOL_VERSION}" in msg
    finally:
        stop.set()
        os.close(slave)
        os.close(master)


def test_a_handshake_that_loses_nine_exchanges_in_ten_still_identifies():
    """One IDENTIFY resent every 50 ms: in 1.6 s about 30 copies go out, so a line that lets one in ten
    through identifies (with a try every 0.2 s, 8 copies, it did not)."""
    holder = []
    master, slave, stop = _impostor(holder, protocol_table.PROTOCOL_VERSION, protocol_table.TABLE_HASH,
                                    answer_every=10)
    try:
        ln = FirmwareLink(holder[0], identify_timeout=1.6).open()
        try:
            assert ln.identity["protocol_version"] == protocol_table.PROTOCOL_VERSION
            assert ln.stats.frames_out >= 10  # the tenth copy was the first answered
        finally:
            ln.close()
    finally:
        stop.set()
        os.close(slave)
        os.close(master)


def test_a_protocol_v1_firmware_is_named_as_such():
    holder = []
    master, slave, stop = _impostor(holder, 1, 0)
    try:
        with pytest.raises(ProtocolError) as exc:
            FirmwareLink(holder[0], identify_timeout=2.0).open()
        msg = str(exc.value)
        assert "protocol v1 (CRC-16 frames)" in msg and "flash firmware/ballplate_fw" in msg
    finally:
        stop.set()
        os.close(slave)
        os.close(master)


def test_a_silent_port_times_out_with_a_clear_message():
    master, slave = os.openpty()
    try:
        with pytest.raises(DeviceError, match="no answer to IDENTIFY"):
            FirmwareLink(os.ttyname(slave), identify_timeout=0.5).open()
    finally:
        os.close(slave)
        os.close(master)


def test_missing_port_is_a_device_error(tmp_path):
    with pytest.raises(DeviceError, match="cannot open"):
        FirmwareLink(str(tmp_path / "nope")).open()


def test_actuator_brings_up_and_moves(link, rig, vrig):
    act = FirmwareActuator(link, rig).open()
    assert link.state_name == "RUNNING"
    target = tilted(rig, 3.0, -4.0)
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline and list(vrig.core.positions()) != target:
        act.send(target)
        time.sleep(0.016)
    assert list(vrig.core.positions()) == target
    act.shutdown()
    assert list(vrig.core.positions()) == list(act.home_steps)
    assert link.state_name == "IDLE" and not vrig.core.drivers_enabled


def test_targets_outside_the_envelope_are_refused_on_both_sides(link, rig, vrig):
    act = FirmwareActuator(link, rig).open()
    good = tilted(rig, 4.0, 0.0)
    for _ in range(3):
        assert list(act.send(good)) == good
        time.sleep(0.02)
    assert list(act.send([10**6, -10**6, act.home_steps[2]])) == good  # the host keeps the last good targets
    assert act.refused == 1
    # the firmware refuses too, whatever the host sends
    before = vrig.core.refused
    link.send_nowait("SET_TARGETS", steps=[10**6, -10**6, 0])
    one_end = list(act.home_steps)
    one_end[0] = int(act.high[0])  # one axis at its travel end: 13-21 deg of tilt under protocol v1
    link.send_nowait("SET_TARGETS", steps=one_end)
    time.sleep(0.1)
    assert vrig.core.refused == before + 2
    assert list(vrig.core.targets()) == good
    assert link.stats.nacks >= 2
    s = link.wait_status(lambda st: st["refused"] >= before + 2, 1.0)
    assert s["state"] == S["RUNNING"]


def test_block_source_yields_observations(link, rig):
    FirmwareActuator(link, rig).open()
    src = FirmwareBlockSource(link).open()
    obs = [BallLocator().locate(src.read()) for _ in range(10)]
    assert all(o.pixel == (150.0, 100.0) for o in obs)
    assert obs[0].blocks[0].width == 14 and obs[0].blocks[0].age == 7
    assert [o.frame_index for o in obs] == list(range(10))
    dt = np.diff([o.t for o in obs])
    assert 0.005 < np.median(dt) < 0.03  # the 60 Hz feed


def test_watchdog_holds_when_the_host_falls_silent(link, rig, vrig):
    act = FirmwareActuator(link, rig, resume_after_reconnect=False, keepalive=False).open()
    for _ in range(5):
        time.sleep(0.016)
        act.send(tilted(rig, 6.0, 0.0))
    t_last = link.request("PING", token=1)["fw_time_us"] * 1e-6  # the last command it saw
    deadline = time.monotonic() + 2
    while time.monotonic() < deadline and link.state != S["HOLD"]:
        time.sleep(0.005)
    hold = [t for t, s, r in vrig.events if s == S["HOLD"] and r == protocol_table.BY_CODE_NAME["WATCHDOG"]]
    assert hold, vrig.events
    assert 0.250 <= hold[0] - t_last <= 0.252
    link.wait_status(lambda s: s["position"] == list(act.home_steps), 3.0)  # levelled
    with pytest.raises(DeviceError, match="HOLD"):
        act.send(act.home_steps)
    # a command the holding firmware refuses says the rig stopped itself (a setup that meets it is "rig stopped")
    with pytest.raises(RigStoppedError, match="refused HOME: IN_HOLD"):
        link.request("HOME")


def _flipped(frame: bytes, index: int = 2, bit: int = 4) -> bytes:
    """``frame`` with one bit of its body flipped, re-encoded: valid COBS and length, bad CRC."""
    from ballplate.link.framing import cobs_decode, cobs_encode

    body = bytearray(cobs_decode(frame[:-1]))
    body[index] ^= 1 << bit
    return cobs_encode(bytes(body)) + b"\x00"


def test_garbage_and_bit_flips_on_the_line_are_counted_and_never_acted_on(link, rig, vrig):
    act = FirmwareActuator(link, rig).open()
    rng = np.random.default_rng(3)
    vrig.inject(bytes(rng.integers(0, 256, 300, dtype=np.uint8)) + b"\x00")  # toward the host
    link._ser.write(bytes(rng.integers(1, 256, 200, dtype=np.uint8)) + b"\x00")  # toward the firmware
    time.sleep(0.1)
    assert link.ping() < 0.2
    host_before = link.stats.crc_errors, link.stats.frame_errors
    vrig.inject(_flipped(vrig.recent_frames[-1]))  # a good frame from the firmware, one bit flipped
    time.sleep(0.1)
    assert link.ping() < 0.2
    assert (link.stats.crc_errors, link.stats.frame_errors) == (host_before[0] + 1, host_before[1])
    act.send(act.home_steps)
    fw_before = link.wait_status(lambda s: s["target"] == list(act.home_steps), 1.0)
    link._ser.write(_flipped(encode_frame(77, protocol_table.BY_NAME["SET_TARGETS"].id, pack("SET_TARGETS", steps=[5, 5, 5])[1])))
    s = link.wait_status(lambda s: s["crc_errors"] > fw_before["crc_errors"], 1.0)
    assert s["crc_errors"] == fw_before["crc_errors"] + 1 and s["frame_errors"] == fw_before["frame_errors"]
    assert s["state"] == S["RUNNING"]
    assert s["target"] == list(act.home_steps)  # the flipped command was not acted on


def test_a_dropped_command_is_retransmitted(link, rig, vrig):
    FirmwareActuator(link, rig).open()
    before = link.stats.retransmits
    vrig.drop_host_frames = 1
    link.request("HOME")
    assert link.stats.retransmits == before + 1


def test_duplicated_frames_are_harmless(link, rig, vrig):
    FirmwareActuator(link, rig).open()
    # toward the firmware: the same HOME frame twice -> answered twice, executed once
    mid, payload = pack("HOME")
    frame = encode_frame(200, mid, payload)
    link._ser.write(frame + frame)
    time.sleep(0.1)
    # toward the host: replay a frame it has already seen
    n = link.stats.duplicates
    vrig.inject(vrig.recent_frames[-1] * 2)
    time.sleep(0.1)
    assert link.stats.duplicates >= n + 1
    assert link.ping() < 0.2


def test_a_reply_that_never_comes(link, vrig):
    vrig.mute = True
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match="no answer to PING after 3 tries"):
        link.request("PING", token=1)
    assert time.monotonic() - t0 < 1.0
    assert link.stats.timeouts >= 1 and link.stats.retransmits >= 2
    vrig.mute = False
    assert link.ping() < 0.2


def test_port_vanishes_and_returns_without_losing_the_loop(link, rig, vrig):
    act = FirmwareActuator(link, rig).open()
    target = tilted(rig, -2.0, 3.0)
    errors = []
    stop = threading.Event()

    def loop():
        while not stop.is_set():
            try:
                act.send(target)
            except Exception as exc:  # the loop must not see one
                errors.append(exc)
            time.sleep(0.016)

    th = threading.Thread(target=loop)
    th.start()
    time.sleep(0.2)
    vrig.vanish()
    time.sleep(0.5)  # long enough for the watchdog: the firmware levels and holds
    vrig.reappear()
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline and list(vrig.core.positions()) != target:
        time.sleep(0.02)
    stop.set()
    th.join()
    assert not errors
    assert link.stats.reconnects == 1
    assert act.dropped > 0
    assert any(s == S["HOLD"] for _, s, _ in vrig.events)
    assert list(vrig.core.positions()) == target  # resumed and following again


def test_a_camera_gap_does_not_trip_the_watchdog(link, rig, vrig, monkeypatch):
    """The host falls silent for camera frames, not for the link: the keepalive feeds the watchdog,
    levels the plate after 0.5 s without targets, and stops after GIVE_UP_S (a hung loop: HOLD)."""
    import ballplate.link.devices as D

    monkeypatch.setattr(D, "GIVE_UP_S", 1.2)
    act = FirmwareActuator(link, rig).open()
    tilt = tilted(rig, 5.0, 0.0)
    for _ in range(15):
        act.send(tilt)
        time.sleep(1 / 60)
    time.sleep(0.4)  # a 400 ms camera gap: the watchdog would have fired at 250 ms
    assert link.state_name == "RUNNING" and act.keepalive_pings >= 2
    assert list(vrig.core.targets()) == tilt  # not levelled yet
    time.sleep(0.3)  # past 0.5 s: levelled, still running
    assert link.state_name == "RUNNING" and act.keepalive_levels == 1
    assert list(vrig.core.targets()) == list(act.home_steps)
    assert not any(s == S["HOLD"] for _, s, _ in vrig.events)
    act.send(tilt)  # the loop is back: targets again, the keepalive re-arms
    assert act._ka_levelled is False
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline and link.state != S["HOLD"]:
        time.sleep(0.01)
    silent = time.monotonic() - act._last_loop_send
    assert link.state == S["HOLD"], "a loop silent past GIVE_UP_S must end in the watchdog's HOLD"
    assert 1.2 + 0.2 < silent < 1.2 + 0.8
    act.close()


def test_setup_retries_until_its_deadline(link, rig, vrig):
    """Protocol v1's 3 tries of 50 ms failed at 5 % corruption; setup now keeps trying for 2 s."""
    vrig.drop_host_frames = 8  # eight frames in a row lost on the way to the firmware
    act = FirmwareActuator(link, rig).open()
    assert link.state_name == "RUNNING" and link.stats.retransmits >= 8
    act.shutdown()


def test_setup_gives_up_at_its_deadline_naming_the_command(link, rig, vrig):
    vrig.mute = True
    act = FirmwareActuator(link, rig, setup_deadline_s=0.3)
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match=r"no answer to SET_TELEMETRY within 0\.3 s \(\d+ tries\)"):
        act.open()
    assert time.monotonic() - t0 < 1.0


def test_shutdown_reports_the_first_failure_and_adds_the_next(link, rig, vrig):
    act = FirmwareActuator(link, rig, setup_deadline_s=0.3).open()
    vrig.mute = True  # the firmware hears but its answers are lost
    with pytest.raises(DeviceError) as exc:
        act.shutdown()
    msg = str(exc.value)
    assert msg.index("no answer to HOME") < msg.index("then disabling the motors: ") < msg.index("ENABLE")
    vrig.mute = False


def test_a_firmware_built_for_another_rig_is_refused_before_it_is_touched(link, vrig):
    other = load_rig().replace(geometry=__import__("dataclasses").replace(load_rig().geometry, crank_mm=62.0))
    act = FirmwareActuator(link, other)
    with pytest.raises(ProtocolError, match="envelope was built for another rig geometry"):
        act.open()
    assert link.state_name == "BOOT" and vrig.core.state == S["BOOT"]
    assert not vrig.core.drivers_enabled


def test_a_tilt_limit_beyond_the_firmwares_is_refused(link):
    import dataclasses

    rig = load_rig()
    steep = rig.replace(loop=dataclasses.replace(rig.loop, max_tilt_deg=20.0))
    with pytest.raises(DeviceError, match="exceeds the firmware's hard tilt limit 12"):
        FirmwareActuator(link, steep)
