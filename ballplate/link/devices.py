"""What the control loop plugs in for a live rig: the firmware as actuator and as block source.

``FirmwareActuator(link, rig).send(steps)`` streams step targets (latest wins) and
returns them as the firmware will apply them (clamped to the travel limits it was
given; the firmware clamps again). ``FirmwareBlockSource(link)`` turns the forwarded
Pixy2 blocks into :class:`~ballplate.core.types.Observation` objects.
"""

from __future__ import annotations

import time

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.core.errors import DeviceError
from ballplate.core.types import Block, Observation
from ballplate.geometry.kinematics import Kinematics, level_pose, travel_limits_steps
from ballplate.link import protocol_table as T
from ballplate.link.link import FirmwareLink
from ballplate.sources.base import Source

S = T.BY_STATE_NAME
FLAG_AT_TARGET = 1 << dict((n, b) for b, n, _ in T.STATUS_FLAGS)["AT_TARGET"]


class FirmwareActuator:
    """Step targets to the firmware; the Actuator of ``ballplate.pipeline.loop``.

    ``open()`` sends the limits, the home (level) targets and the telemetry settings,
    zeroes a freshly booted firmware at the home pose (the paper's rig has no endstops:
    power it up with the plate level), enables the motors and resumes from HOLD.
    After a reconnect the same happens again, except that a firmware found in BOOT
    (it was reset, the position is lost) is not zeroed: ``send`` then raises. A HOLD
    seen while connected (the loop stalled for 250 ms) also makes ``send`` raise; a
    HOLD from an outage is RESUMEd after the reconnect (``resume_after_reconnect``).
    """

    def __init__(self, link: FirmwareLink, rig: RigConfig, *, status_period_ms: int = 16,
                 pixy: bool = True, safe_speed_steps_s: float | None = None,
                 resume_after_reconnect: bool = True):
        self.link = link
        self.rig = rig
        self.low, self.high = travel_limits_steps(rig)
        home = Kinematics(rig).solve(*level_pose(rig))  # the level plate, its level error taken off
        self.home_steps = tuple(int(s) for s in home.steps)
        st = rig.stepper
        caps = T.CONST
        if st.max_speed_steps_s > caps["HARD_MAX_SPEED_STEPS_S"]:
            raise DeviceError(f"stepper.max_speed_steps_s {st.max_speed_steps_s:g} exceeds the "
                              f"firmware's cap {caps['HARD_MAX_SPEED_STEPS_S']}")
        if st.max_accel_steps_s2 > caps["HARD_MAX_ACCEL_STEPS_S2"]:
            raise DeviceError(f"stepper.max_accel_steps_s2 {st.max_accel_steps_s2:g} exceeds the "
                              f"firmware's cap {caps['HARD_MAX_ACCEL_STEPS_S2']}")
        self.max_speed = int(st.max_speed_steps_s)
        self.max_accel = int(st.max_accel_steps_s2)
        self.safe_speed = int(safe_speed_steps_s or min(1000, self.max_speed))
        self.status_period_ms = status_period_ms
        self.pixy = pixy
        self.resume_after_reconnect = resume_after_reconnect
        self.sent = 0
        self.dropped = 0
        self.failure: str | None = None
        self._held: bool | None = None
        link.on_reconnect.append(self._reconnected)
        link.on_event.append(self._event)

    # ------------------------------------------------------------ setup
    def _configure(self) -> None:
        link = self.link
        link.request("SET_TELEMETRY", status_period_ms=self.status_period_ms,
                     pixy_enable=1 if self.pixy else 0)
        if link.state in (S["ESTOP"], S["FAULT"]):
            raise DeviceError(f"firmware is in {link.state_name}: clear it (and check the rig) "
                              "before a run")
        link.request("SET_LIMITS", min_steps=[int(v) for v in self.low],
                     max_steps=[int(v) for v in self.high], max_speed_steps_s=self.max_speed,
                     max_accel_steps_s2=self.max_accel, safe_speed_steps_s=self.safe_speed)
        link.request("SET_HOME", home_steps=list(self.home_steps))

    def open(self) -> "FirmwareActuator":
        link = self.link
        self._configure()
        if link.state == S["BOOT"]:
            link.request("ZERO", steps=list(self.home_steps))
        link.request("ENABLE", on=1, ok_codes=(0, T.BY_CODE_NAME["IN_HOLD"]))
        if link.state == S["HOLD"] or link.identity and link.identity["state"] == S["HOLD"]:
            link.request("RESUME")
        self.failure = self._held = None
        return self

    def _reconnected(self, link: FirmwareLink) -> None:
        state = link.identity["state"] if link.identity else None
        if state == S["BOOT"]:
            self.failure = ("firmware was reset during the run (state BOOT): the motor "
                            "positions are lost; level the plate by hand and start again")
            return
        self._configure()
        if state == S["HOLD"] and self.resume_after_reconnect:
            link.request("RESUME")
            if self._held:
                self.failure = self._held = None  # the HOLD came from the outage itself
        elif state == S["IDLE"]:
            link.request("ENABLE", on=1)

    def _event(self, ev: dict) -> None:
        if ev["state"] in (S["ESTOP"], S["FAULT"]):
            self.failure = (f"firmware entered {T.STATE_NAMES[ev['state']]} "
                            f"({T.CODE_NAMES.get(ev['reason'], ev['reason'])})")
        elif ev["state"] == S["HOLD"]:
            # Seen while connected: the loop itself stalled. Stop the run (the plate is
            # being levelled); only an outage that a reconnect resumes clears this.
            self._held = True
            self.failure = ("firmware entered HOLD (watchdog): the host sent nothing for "
                            "250 ms; the plate was levelled")

    # ------------------------------------------------------------ the loop's side
    def clamp(self, steps) -> np.ndarray:
        return np.clip(np.rint(np.asarray(steps, dtype=float)).astype(np.int64), self.low, self.high)

    def send(self, steps) -> np.ndarray:
        """Stream new targets; returns them after the travel clamp the firmware applies too."""
        if self.failure:
            raise DeviceError(self.failure)
        out = self.clamp(steps)
        seq = self.link.send_nowait("SET_TARGETS", steps=out)  # pack() converts to int
        self.sent += 1
        if seq is None:
            self.dropped += 1
        return out

    def estop(self) -> None:
        """Stop stepping at once and de-energise (latched until CLEAR and a new ZERO)."""
        self.link.request("ESTOP")

    def level(self, timeout: float = 5.0) -> None:
        """Drive to the home (level) targets and wait until the firmware reports them reached."""
        self.link.request("HOME")
        home = list(self.home_steps)
        self.link.wait_status(lambda s: s["position"] == home and s["flags"] & FLAG_AT_TARGET,
                              timeout, keepalive_s=0.1)

    def shutdown(self, timeout: float = 5.0) -> None:
        """Ctrl-C path: level the plate, then de-energise the motors."""
        try:
            if self.link.state == S["RUNNING"]:
                self.level(timeout)
        finally:
            if self.link.connected:
                self.link.request("ENABLE", on=0)

    def close(self) -> None:
        for hooks, fn in ((self.link.on_reconnect, self._reconnected), (self.link.on_event, self._event)):
            if fn in hooks:
                hooks.remove(fn)


class FirmwareBlockSource(Source):
    """Pixy2 blocks forwarded by the firmware, as the loop's block source.

    ``read()`` waits for the next BLOCKS frame and returns its blocks as an
    Observation (the pipeline's locate stage picks the ball). Times are the host's
    receive times in seconds since ``open()``; the pipeline re-bases them to the
    run. A feed silent for ``stall_timeout`` raises DeviceError.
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
        self.t_open = time.perf_counter()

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
            msg = self.link.blocks.popleft()
        if self._last_fw_frame is not None:
            self.frames_lost += (msg["frame"] - self._last_fw_frame - 1) & 0xFFFF
        self._last_fw_frame = msg["frame"]
        blocks = [Block(it["signature"], float(it["x"]), float(it["y"]), float(it["width"]),
                        float(it["height"]), float(it["angle"]), it["index"], it["age"])
                  for it in msg["items"]]
        t = msg["host_t"] - self.t_open
        obs = Observation(t=t, frame_index=self.frame_index, pixel=None, blocks=blocks, received_t=t)
        self.frame_index += 1
        return obs

    @property
    def stats(self) -> dict:
        return {"frames": self.frame_index, "frames_lost": self.frames_lost}
