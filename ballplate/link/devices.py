"""What the control loop plugs in for a live rig: the firmware as actuator and as block source.

``FirmwareActuator(link, rig).send(steps)`` streams step targets (latest wins) and
returns them as the firmware will apply them: clamped to the travel, kept when the
firmware's envelope would refuse them, the step from the previous targets capped
(:mod:`ballplate.link.envelope`, the same checks the firmware makes). Between the
loop's targets a keepalive keeps the firmware's watchdog fed, so a gap in the camera
feed is not a silent host; ``FirmwareBlockSource(link)`` turns the forwarded Pixy2
blocks into :class:`~ballplate.core.types.Observation` objects.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.core.errors import DeviceError, ProtocolError, RigStoppedError
from ballplate.core.roles import Actuator
from ballplate.core.types import Block, Observation
from ballplate.geometry.kinematics import Kinematics, level_pose, travel_limits_steps
from ballplate.link import protocol_table
from ballplate.link.envelope import HARD_MAX_TILT_DEG, Envelope
from ballplate.link.frame_clock import BoardFrameClock
from ballplate.link.link import FirmwareLink
from ballplate.sources.base import Source

STATE = protocol_table.BY_STATE_NAME
FLAG_AT_TARGET = 1 << dict((n, b) for b, n, _ in protocol_table.STATUS_FLAGS)["AT_TARGET"]
TARGET_CODES = (0, protocol_table.BY_CODE_NAME["CLAMPED"], protocol_table.BY_CODE_NAME["CAPPED"])

SETUP_DEADLINE_S = 5.0  # each setup command is retransmitted until answered or this has passed
KEEPALIVE_S = 0.03  # the keepalive sends a PING when nothing went to the firmware for this long
# (8 chances per 250 ms watchdog period: a line losing a third of the frames still keeps it fed)
LEVEL_AFTER_S = 0.5  # no targets from the loop for this long (a camera gap): level the plate
GIVE_UP_S = 3.0  # the loop silent this long: stop the keepalive, the firmware's watchdog holds


class FirmwareActuator(Actuator):
    """Step targets to the firmware; the Actuator of ``ballplate.pipeline.loop``.

    ``open()`` checks that the firmware was built for this rig's geometry (its
    envelope hash), sends the limits (with the loop's tilt limit), the home (level)
    targets and the telemetry settings, zeroes a freshly booted firmware at the home
    pose (the paper's rig has no endstops: power it up with the plate level), enables
    the motors, resumes from HOLD and starts the keepalive. Every setup command is
    retried until ``setup_deadline_s``. After a reconnect the same happens again,
    except that a firmware found in BOOT (it was reset, the position is lost) is not
    zeroed: ``send`` then raises :class:`RigStoppedError`. A HOLD seen while connected
    (the host fell silent for 250 ms) also makes ``send`` raise; a HOLD from an outage
    is RESUMEd after the reconnect (``resume_after_reconnect``).

    The keepalive (a thread) sends a PING whenever nothing was written for
    ``KEEPALIVE_S`` (30 ms), levels the plate (HOME) when the loop has sent no targets for
    ``LEVEL_AFTER_S``, and stops after ``GIVE_UP_S`` of silence from the loop, so a
    hung loop still ends in the firmware's watchdog HOLD.
    """

    def __init__(self, link: FirmwareLink, rig: RigConfig, *, status_period_ms: int = 16,
                 pixy: bool = True, safe_speed_steps_s: float | None = None,
                 resume_after_reconnect: bool = True, setup_deadline_s: float = SETUP_DEADLINE_S,
                 keepalive: bool = True):
        self.link = link
        self.rig = rig
        self.low, self.high = travel_limits_steps(rig)
        home = Kinematics(rig).solve(*level_pose(rig))  # the level plate, its level error taken off
        self.home_steps = tuple(int(s) for s in home.steps)
        self.envelope = Envelope.from_rig(rig)
        self.max_tilt_cdeg = int(round(rig.loop.max_tilt_deg * 100))
        if rig.loop.max_tilt_deg > HARD_MAX_TILT_DEG:
            raise DeviceError(f"loop.max_tilt_deg {rig.loop.max_tilt_deg:g} exceeds the firmware's hard "
                              f"tilt limit {HARD_MAX_TILT_DEG:g} deg")
        if not self.envelope.home_ok(self.home_steps):
            raise DeviceError(f"the home targets {list(self.home_steps)} are outside the firmware's envelope "
                              "(plate.level_offset_roll_deg/pitch_deg too large?)")
        st = rig.stepper
        caps = protocol_table.CONST
        if st.max_speed_steps_s > caps["HARD_MAX_SPEED_STEPS_S"]:
            raise DeviceError(f"stepper.max_speed_steps_s {st.max_speed_steps_s:g} exceeds the "
                              f"firmware's cap {caps['HARD_MAX_SPEED_STEPS_S']}")
        if st.max_accel_steps_s2 > caps["HARD_MAX_ACCEL_STEPS_S2"]:
            raise DeviceError(f"stepper.max_accel_steps_s2 {st.max_accel_steps_s2:g} exceeds the "
                              f"firmware's cap {caps['HARD_MAX_ACCEL_STEPS_S2']}")
        self.max_speed = int(st.max_speed_steps_s)
        self.max_accel = int(st.max_accel_steps_s2)
        if self.max_speed < 1 or self.max_accel < 1:
            raise DeviceError("stepper.max_speed_steps_s and max_accel_steps_s2 must be at least 1 for the firmware")
        self.safe_speed = int(safe_speed_steps_s or min(1000, self.max_speed))
        self.status_period_ms = status_period_ms
        self.pixy = pixy
        self.resume_after_reconnect = resume_after_reconnect
        self.setup_deadline_s = float(setup_deadline_s)
        self.sent = 0
        self.dropped = 0
        self.refused = 0  # targets the envelope would refuse: the previous ones were kept
        self.capped = 0
        self.keepalive_pings = 0
        self.keepalive_levels = 0
        self.failure: str | None = None
        self._held: bool | None = None
        self._last_target = np.asarray(self.home_steps, np.int64)
        self._keepalive_wanted = keepalive
        self._ka_thread: threading.Thread | None = None
        self._ka_stop = threading.Event()
        self._last_loop_send = time.monotonic()
        self._ka_levelled = False
        link.on_reconnect.append(self._reconnected)
        link.on_event.append(self._event)

    # ------------------------------------------------------------ setup
    def _request(self, name: str, **fields) -> dict:
        return self.link.request(name, deadline=self.setup_deadline_s, **fields)

    def check_identity(self) -> None:
        """Refuse a firmware built for another rig geometry (its envelope hash), before touching it."""
        ident = self.link.identity or {}
        fw_hash = ident.get("envelope_hash")
        if fw_hash is not None and fw_hash != self.envelope.hash:
            raise ProtocolError(
                f"{self.link.port}: the firmware's envelope was built for another rig geometry "
                f"(hash 0x{fw_hash:08x}, this rig's is 0x{self.envelope.hash:08x}): run "
                f"`python scripts/protocol_codegen.py --rig YOUR_RIG.toml` and flash firmware/ballplate_fw again")

    def _configure(self) -> None:
        link = self.link
        self._request("SET_TELEMETRY", status_period_ms=self.status_period_ms, pixy_enable=1 if self.pixy else 0)
        if link.state in (STATE["ESTOP"], STATE["FAULT"]):
            raise DeviceError(f"firmware is in {link.state_name}: clear it (and check the rig) "
                              "before a run")
        self._request("SET_LIMITS", min_steps=[int(v) for v in self.low],
                      max_steps=[int(v) for v in self.high], max_speed_steps_s=self.max_speed,
                      max_accel_steps_s2=self.max_accel, safe_speed_steps_s=self.safe_speed,
                      max_tilt_cdeg=self.max_tilt_cdeg)
        self._request("SET_HOME", home_steps=list(self.home_steps))

    def open(self) -> "FirmwareActuator":
        link = self.link
        self.check_identity()
        self._configure()
        if link.state == STATE["BOOT"]:
            self._request("ZERO", steps=list(self.home_steps))
        self._request("ENABLE", on=1, ok_codes=(0, protocol_table.BY_CODE_NAME["IN_HOLD"]))
        if link.state == STATE["HOLD"] or link.identity and link.identity["state"] == STATE["HOLD"]:
            self._request("RESUME")
        self.failure = self._held = None
        self._last_target = np.asarray(self.home_steps, np.int64)
        self._last_loop_send = time.monotonic()
        if self._keepalive_wanted and self._ka_thread is None:
            self._ka_stop.clear()
            self._ka_thread = threading.Thread(target=self._keepalive, name="firmware-keepalive", daemon=True)
            self._ka_thread.start()
        return self

    def _reconnected(self, link: FirmwareLink) -> None:
        state = link.identity["state"] if link.identity else None
        if state == STATE["BOOT"]:
            self.failure = ("firmware was reset during the run (state BOOT): the motor "
                            "positions are lost; level the plate by hand and start again")
            return
        self._configure()
        if state == STATE["HOLD"] and self.resume_after_reconnect:
            self._request("RESUME")
            self._last_target = np.asarray(self.home_steps, np.int64)
            if self._held:
                self.failure = self._held = None  # the HOLD came from the outage itself
        elif state == STATE["IDLE"]:
            self._request("ENABLE", on=1)

    def _event(self, ev: dict) -> None:
        if ev["state"] in (STATE["ESTOP"], STATE["FAULT"]):
            self.failure = (f"firmware entered {protocol_table.STATE_NAMES[ev['state']]} "
                            f"({protocol_table.CODE_NAMES.get(ev['reason'], ev['reason'])})")
        elif ev["state"] == STATE["HOLD"]:
            # Seen while connected: the host fell silent. Stop the run (the plate is
            # being levelled); only an outage that a reconnect resumes clears this.
            self._held = True
            self.failure = ("firmware entered HOLD (watchdog): it received nothing valid from the host "
                            "for 250 ms; the plate was levelled")

    # ------------------------------------------------------------ the keepalive
    def _keepalive(self) -> None:
        token = 0
        while not self._ka_stop.wait(0.02):
            link = self.link
            if not link.connected or link.state != STATE["RUNNING"]:
                continue
            now = time.monotonic()
            silent = now - self._last_loop_send
            if silent >= GIVE_UP_S:
                continue  # a hung loop: let the firmware's watchdog hold the plate
            if silent >= LEVEL_AFTER_S and not self._ka_levelled:
                if link.send_nowait("HOME") is not None:
                    self._ka_levelled = True
                    self.keepalive_levels += 1
                    self._last_target = np.asarray(self.home_steps, np.int64)
                continue
            if now - link.last_write >= KEEPALIVE_S:
                token = (token + 1) & 0xFFFFFFFF
                if link.send_nowait("PING", token=token) is not None:
                    self.keepalive_pings += 1

    def _stop_keepalive(self) -> None:
        self._ka_stop.set()
        if self._ka_thread is not None and self._ka_thread is not threading.current_thread():
            self._ka_thread.join(timeout=1.0)
        self._ka_thread = None

    # ------------------------------------------------------------ the loop's side
    def clamp(self, steps) -> np.ndarray:
        """What the firmware makes of ``steps``: travel clamp, envelope (keep the previous), step cap."""
        out = np.clip(np.rint(np.asarray(steps, dtype=float)).astype(np.int64), self.low, self.high)
        if not self.envelope.accepts(self.home_steps, out, self.max_tilt_cdeg):
            self.refused += 1
            return self._last_target.copy()
        capped, was_capped = self.envelope.cap(self._last_target, out, self.max_speed)
        if was_capped:
            if not self.envelope.accepts(self.home_steps, capped, self.max_tilt_cdeg):
                self.refused += 1
                return self._last_target.copy()
            self.capped += 1
        return capped

    def send(self, steps) -> np.ndarray:
        """Stream new targets; returns them as the firmware will apply them."""
        if self.failure:
            raise RigStoppedError(self.failure)
        out = self.clamp(steps)
        seq = self.link.send_nowait("SET_TARGETS", steps=out)  # pack() converts to int
        self.sent += 1
        self._last_loop_send = time.monotonic()
        self._ka_levelled = False
        if seq is None:
            self.dropped += 1
        else:
            self._last_target = out
        return out

    def positions(self, t_loop: float, t_host: float) -> tuple[float, tuple[int, int, int]] | None:
        """The motor positions of the firmware's latest STATUS, placed on the loop's clock by when it
        arrived. A constant error here (the STATUS's own time on the wire, the wait before the
        loop's step) makes the drive's delay look that much longer and the camera's latency that
        much shorter: the latency ``identify`` writes, their sum, is unchanged."""
        status = self.link.status
        if not status or "host_t" not in status:
            return None
        return t_loop + (status["host_t"] - t_host), tuple(int(p) for p in status["position"])

    def estop(self) -> None:
        """Stop stepping at once and de-energise (latched until CLEAR and a new ZERO)."""
        self.link.request("ESTOP", deadline=self.setup_deadline_s)

    def level(self, timeout: float = 5.0) -> None:
        """Drive to the home (level) targets and wait until the firmware reports them reached."""
        self._request("HOME")
        self._last_target = np.asarray(self.home_steps, np.int64)
        home = list(self.home_steps)
        self.link.wait_status(lambda s: s["position"] == home and s["flags"] & FLAG_AT_TARGET,
                              timeout, keepalive_s=KEEPALIVE_S)
        self._last_loop_send = time.monotonic()

    def shutdown(self, timeout: float = 5.0) -> None:
        """Level the plate, then de-energise the motors; the first failure is the one raised.

        The motors are disabled even when levelling fails; an error in disabling is
        added to the levelling error's message, never put in its place.
        """
        self._stop_keepalive()
        errors: list[str] = []
        try:
            if self.link.state == STATE["RUNNING"]:
                self.level(timeout)
        except DeviceError as exc:
            errors.append(str(exc))
        try:
            if self.link.connected:
                self._request("ENABLE", on=0)
        except DeviceError as exc:
            errors.append(f"disabling the motors: {exc}")
        if errors:
            raise DeviceError("; then ".join(errors))

    def close(self) -> None:
        self._stop_keepalive()
        for hooks, fn in ((self.link.on_reconnect, self._reconnected), (self.link.on_event, self._event)):
            if fn in hooks:
                hooks.remove(fn)

    @property
    def counters(self) -> dict:
        return {"sent": self.sent, "dropped": self.dropped, "refused": self.refused, "capped": self.capped,
                "keepalive_pings": self.keepalive_pings, "keepalive_levels": self.keepalive_levels}


def message_blocks(msg: dict) -> list[Block]:
    """The Pixy2 blocks of one forwarded BLOCKS message."""
    return [Block(it["signature"], float(it["x"]), float(it["y"]), float(it["width"]), float(it["height"]),
                  float(it["angle"]), it["index"], it["age"]) for it in msg["items"]]


class FirmwareBlockSource(Source):
    """Pixy2 blocks forwarded by the firmware, as the loop's block source.

    ``read()`` waits for the next BLOCKS frame and returns its blocks as an
    Observation (the pipeline's locate stage picks the ball). Latest wins: frames
    that queued up behind a stalled line or a busy host are skipped (counted in
    ``frames_skipped``), because a burst of stale frames stamped a few microseconds
    apart would make the estimator see an impossible velocity. Times are receive times
    in seconds since ``open()``, each read off the firmware's stamp plus the typical delay
    to the host (:mod:`ballplate.link.frame_clock`: the host's own receive time carries
    ms of jitter the capture time would inherit); the pipeline re-bases them to the
    run. ``device_t`` is the firmware's own time stamp of the latest frame (the
    health stage's clock). A feed silent for ``stall_timeout`` raises DeviceError.
    """

    kind = "firmware"
    host_clock = True

    def __init__(self, link: FirmwareLink, stall_timeout: float = 2.0):
        super().__init__()
        self.link = link
        self.stall_timeout = stall_timeout
        self.frame_index = 0
        self._last_fw_frame: int | None = None
        self.frames_lost = 0
        self.frames_skipped = 0  # delivered late, behind a newer frame: not used
        self.t_open = time.perf_counter()
        self.device_t = 0.0  # the firmware's time stamp of the last frame (s, unwrapped): the feed's clock
        self._fw_us: int | None = None
        self.clock = BoardFrameClock()

    def describe(self) -> dict:
        return {"kind": self.kind, "path": self.link.port}

    def _open(self) -> None:
        with self.link.blocks_cv:
            self.link.blocks.clear()
        self.t_open = time.perf_counter()

    def _next(self) -> Observation:
        cv = self.link.blocks_cv
        end = time.monotonic() + self.stall_timeout
        with cv:
            while not self.link.blocks:
                left = end - time.monotonic()
                if left <= 0:
                    raise DeviceError(f"{self.link.port}: no Pixy2 blocks from the firmware for "
                                      f"{self.stall_timeout:.1f} s (is the Pixy2 wired to SPI?)")
                cv.wait(min(left, 0.05))
            msg = self.link.blocks.pop()  # the newest; the older ones are stale
            skipped = len(self.link.blocks)
            self.frames_skipped += skipped
            self.link.blocks.clear()
        if self._last_fw_frame is not None:  # frames the firmware numbered that never arrived
            self.frames_lost += max(0, ((msg["frame"] - self._last_fw_frame - 1) & 0xFFFF) - skipped)
        self._last_fw_frame = msg["frame"]
        if self._fw_us is not None:
            self.device_t += ((msg["t_us"] - self._fw_us) & 0xFFFFFFFF) * 1e-6
        self._fw_us = msg["t_us"]
        blocks = message_blocks(msg)
        host_t = self.clock.arrival(self.device_t, msg["host_t"])  # on the host's clock, without its jitter
        t = host_t - self.t_open
        obs = Observation(t=t, frame_index=self.frame_index, pixel=None, blocks=blocks, received_t=t, host_t=host_t)
        self.frame_index += 1
        return obs

    @property
    def stats(self) -> dict:
        return {"frames": self.frame_index, "frames_lost": self.frames_lost, "frames_skipped": self.frames_skipped}
