"""The checks of ``rig check``, one line each: who the firmware is, its limits, the Pixy2's block rate,
the ball, and each motor jogged while the camera watches the ball.

Each check is a :class:`CheckItem` naming what was seen and, when it failed, the fix (which wire,
which config key); the jog's fit is :mod:`ballplate.calibration.motor_fit`. The job that runs them in
order on a firmware session is :func:`ballplate.app.bringup.check`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ballplate.calibration.motor_fit import MOTORS, JogRecorder, accel_per_step, fit_motor, judge_motor
from ballplate.core.config import RigConfig
from ballplate.link import protocol_table
from ballplate.link.session import RigSession

PIXY_OK = 1 << dict((n, b) for b, n, _ in protocol_table.STATUS_FLAGS)["PIXY_OK"]


@dataclass
class CheckItem:
    """One line of ``rig check``: what was checked, whether it passed, what was seen, the fix."""

    name: str
    ok: bool | None  # None: could not be checked (it depends on something that failed)
    seen: str
    fix: str = ""
    data: dict = field(default_factory=dict)

    def line(self) -> str:
        mark = {True: "ok  ", False: "FAIL", None: "skip"}[self.ok]
        out = f"{self.name:<9} {mark} {self.seen}"
        return out + (f"\n{'':<14} fix: {self.fix}" if self.fix else "")


@dataclass
class CheckReport:
    """What ``rig check`` found.

    Attributes
    ----------
    items : list of CheckItem
        In order: firmware, limits, pixy2, ball, motor A, motor B, motor C; each with ``ok``
        (True, False, or None when it could not be checked), what was seen, the fix, and figures.
    """

    items: list[CheckItem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(i.ok for i in self.items)

    @property
    def exit_code(self) -> int:
        return 0 if self.ok else 1

    def item(self, name: str) -> CheckItem:
        return next(i for i in self.items if i.name == name)


def firmware_item(session: RigSession) -> CheckItem:
    """Who answered IDENTIFY."""
    ident = session.identity
    board = dict(protocol_table.BOARDS).get(ident["board"], "?")
    return CheckItem("firmware", True, f"protocol v{ident['protocol_version']}, table "
                     f"0x{ident['table_hash']:08x}, board {board}, step tick {ident['tick_hz']} Hz, "
                     f"watchdog {ident['watchdog_ms']} ms, state {session.link.state_name}", data=dict(ident))


def limits_item(session: RigSession, rig: RigConfig) -> CheckItem:
    """The limits the firmware took (it refuses any beyond its caps)."""
    ident = session.identity
    st = rig.stepper
    low, high = session.actuator.low, session.actuator.high
    return CheckItem("limits", True, f"travel {low.min()}..{high.max()} steps, "
                     f"{st.max_speed_steps_s:g} steps/s, {st.max_accel_steps_s2:g} steps/s^2 "
                     f"(firmware caps {ident['hard_max_speed_steps_s']}, "
                     f"{ident['hard_max_accel_steps_s2']}); home {[int(v) for v in session.home_steps]}")


def pixy_item(session: RigSession, rig: RigConfig, opts, frames: int, rate: float) -> CheckItem:
    """Whether the firmware forwards the Pixy2's blocks at the camera's rate (``opts.pixy_seconds`` counted)."""
    fps = rig.camera.fps
    if rate >= 0.5 * fps:
        return CheckItem("pixy2", True, f"{rate:.1f} block frames/s (camera {fps:g} fps)", data={"rate": rate})
    status = session.link.status or {}
    pixy_ok = bool(status.get("flags", 0) & PIXY_OK)
    return CheckItem(
        "pixy2", False, f"{frames} block frames in {opts.pixy_seconds:g} s ({rate:.1f}/s, "
        f"expected {fps:g}/s); the firmware's PIXY_OK flag is {'set' if pixy_ok else 'clear'}",
        "wire the Pixy2 to the ICSP header with its 6-pin cable (pin 1 = MISO at the dot) and set "
        "PixyMon's Interface to \"Arduino ICSP SPI\"", {"rate": rate})


def ball_item(rec: JogRecorder, pixy_ok: bool, signature: int, mapping: str) -> CheckItem:
    """Whether the camera sees the ball, and where."""
    if not rec.ball:
        return CheckItem("ball", None if not pixy_ok else False, "not seen" if pixy_ok else "no camera, no ball",
                         "" if not pixy_ok else f"put the ball on the plate near the centre; teach its colour as "
                         f"signature {signature} in PixyMon")
    _, x, y = rec.ball[-1]
    seen = len(rec.ball) / max(rec.frames, 1)
    return CheckItem("ball", True, f"at ({x * 1000:.1f}, {y * 1000:.1f}) mm in {seen * 100:.0f}% of the frames "
                     f"({mapping})")


def check_motors(session: RigSession, rig: RigConfig, opts, mapper,
                  found: Callable[[CheckItem], CheckItem], report: CheckReport) -> None:
    """Jog each motor up, down and back while the camera watches the ball; judge what moved.

    ``opts`` gives ``jog_deg``, ``phase_s`` and ``signature`` (:class:`ballplate.app.bringup.CheckOptions`).
    """
    d = int(round(opts.jog_deg * rig.stepper.steps_per_deg))
    home = session.home_steps
    u = accel_per_step(rig, home, d)
    for i in range(len(MOTORS)):
        rec = JogRecorder(session.link, mapper, opts.signature)
        up = home.copy()
        up[i] -= d  # the motor angle rises as the step count falls
        down = home.copy()
        down[i] += d
        for target in (up, down, home):
            session.hold(target, opts.phase_s, rec)
        session.reach(home)
        session.hold(home, 0.15, rec)
        found(motor_item(rec, i, home, u, rig))
        if rec.ball and math.hypot(rec.ball[-1][1], rec.ball[-1][2]) > 0.8 * rig.geometry.plate_radius:
            for rest in MOTORS[i + 1:]:
                report.items.append(CheckItem(f"motor {rest}", None, "not checked: the ball reached the "
                                              "rim; put it back near the centre and check again"))
            return


def motor_item(rec: JogRecorder, i: int, home: np.ndarray, u: list[complex], rig: RigConfig) -> CheckItem:
    """The fitted motion of one jog, judged."""
    name = f"motor {MOTORS[i]}"
    c, rms, n = fit_motor(rec, i, home, u[i])
    if not np.isfinite(c) or n < 10:
        return CheckItem(name, None, f"the ball was seen in only {n} frames during the jog")
    verdict = judge_motor(c, u, i, rig)
    return CheckItem(name, verdict.ok, verdict.seen, verdict.fix, {**verdict.data, "rms_mm": rms * 1000, "samples": n})
