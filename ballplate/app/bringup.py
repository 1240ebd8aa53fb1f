"""``rig check``, ``rig jog``, ``rig level``: bringing a newly built rig up, on the firmware link.

``check`` asks the firmware who it is, configures the rig's limits (refused beyond the firmware's
caps), counts the Pixy2 blocks the firmware forwards, finds the ball, then jogs each motor a few
degrees up, down and back while the camera watches the ball: the ball's acceleration follows the
plate's tilt, so a motor that turns the wrong way, moves another motor's arm, or moves two or half
times as far as the rig file says, is named with its fix (which wire, or which config key).
``jog`` moves one motor and holds it (to see by eye which arm moves, and which way); ``level``
moves the plate by keys or by a given tilt until it is level and saves the tilt it needed into the
rig file's ``[plate] level_offset_roll_deg / level_offset_pitch_deg``. Finding level from the
ball's drift instead is ``ballplate identify``'s job.
"""

from __future__ import annotations

import cmath
import math
import os
import re
import select
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from ballplate.app.rig import resolve_rig
from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.core import config as rigconfig
from ballplate.core.config import G, RigConfig
from ballplate.core.errors import BallplateError, ConfigError, DeviceError
from ballplate.core.files import write_text_atomic
from ballplate.core.types import Block
from ballplate.geometry.kinematics import Kinematics, level_pose
from ballplate.link import protocol_table as T
from ballplate.link.devices import FirmwareActuator
from ballplate.link.link import FirmwareLink
from ballplate.vision.locate import select_ball

MOTORS = "ABC"
PIXY_OK = 1 << dict((n, b) for b, n, _ in T.STATUS_FLAGS)["PIXY_OK"]
# The paper's wiring (firmware/ballplate_fw): STEP/DIR pins per motor.
PINS = {"A": ("D9", "D8"), "B": ("D5", "D4"), "C": ("D3", "D2")}
COMMON_MICROSTEPS = (200, 400, 800, 1600, 3200, 6400, 12800)


@dataclass
class LinkOptions:
    """Where the rig is: the firmware's port and the rig it was built as."""

    port: str = ""
    rig: RigConfig | str | None = None
    baud: int = 115200
    identify_timeout_s: float = 8.0

    def _check_link(self) -> RigConfig:
        if not self.port:
            raise ConfigError("--port: the firmware's serial port is required")
        if self.baud <= 0:
            raise ConfigError(f"--baud: must be positive, got {self.baud}")
        if not self.identify_timeout_s > 0:
            raise ConfigError(f"--identify-timeout: must be positive, got {self.identify_timeout_s}")
        return resolve_rig(self.rig)


class _Session:
    """The link and the actuator for one bring-up command; levels and disables on the way out."""

    def __init__(self, opts: LinkOptions, rig: RigConfig, pixy: bool = True):
        self.rig = rig
        self.kin = Kinematics(rig)
        self.link = FirmwareLink(opts.port, baudrate=opts.baud, timeout=0.2,
                                 identify_timeout=opts.identify_timeout_s).open()
        try:
            self.act = FirmwareActuator(self.link, rig, pixy=pixy)
        except BaseException:
            self.link.close()
            raise
        self.home = np.array(self.act.home_steps, dtype=np.int64)

    def open(self) -> "_Session":
        try:
            self.act.open()
        except BaseException:
            self.close()
            raise
        return self

    def hold(self, steps, seconds: float, record: Callable[[], None] | None = None) -> None:
        """Stream ``steps`` for ``seconds`` (the watchdog stays fed), calling ``record`` as it goes."""
        end = time.monotonic() + seconds
        while True:
            self.act.send(steps)
            if record is not None:
                record()
            if time.monotonic() >= end:
                return
            time.sleep(0.02)

    def reach(self, steps, timeout: float = 5.0) -> dict:
        """Stream ``steps`` until the firmware reports them reached."""
        target = [int(v) for v in self.act.clamp(steps)]
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.act.send(target)
            s = self.link.status
            if s is not None and list(s["position"]) == target:
                return s
            time.sleep(0.02)
        raise DeviceError(f"{self.link.port}: the motors did not reach {target} within {timeout:.0f} s "
                          f"(at {self.link.status['position'] if self.link.status else '?'})")

    def pose_of(self, steps) -> tuple[float, float, float]:
        """(height m, roll rad, pitch rad) the kinematics puts at these step counts."""
        return self.kin.forward(self.kin.steps_to_angles(np.asarray(steps, float)))

    def close(self) -> None:
        try:
            if self.link.connected:
                self.act.shutdown()
        finally:
            self.act.close()
            self.link.close()


# ------------------------------------------------------------------------------------------ check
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


@dataclass
class CheckOptions(LinkOptions):
    """Every setting of ``rig check``.

    Attributes
    ----------
    port, baud, identify_timeout_s : str, int, float
        The firmware's serial port (or sim-rig's pty), its rate, how long it may take to answer.
    rig : RigConfig or str, optional
        The rig as built (its kinematics, limits, camera and microsteps are what is checked against).
    jog_deg, phase_s : float
        Motor degrees each motor is jogged, and seconds per direction (up, down, back).
    pixy_seconds : float
        How long the Pixy2's block rate is counted.
    calibration : str, optional
        A pixel -> plate calibration file (default: the rig's nominal camera).
    signature : int
        The ball's Pixy2 colour signature.
    """

    jog_deg: float = 4.0
    phase_s: float = 0.4
    pixy_seconds: float = 1.5
    calibration: str | None = None
    signature: int = 1

    def validate(self) -> RigConfig:
        rig = self._check_link()
        if not 0.5 <= self.jog_deg <= 10:
            raise ConfigError(f"--jog-deg: must be in [0.5, 10] motor degrees, got {self.jog_deg}")
        if not 0.1 <= self.phase_s <= 2:
            raise ConfigError(f"--phase: must be in [0.1, 2] s, got {self.phase_s}")
        return rig


def _items_blocks(msg: dict) -> list[Block]:
    return [Block(it["signature"], float(it["x"]), float(it["y"]), float(it["width"]), float(it["height"]),
                  float(it["angle"]), it["index"], it["age"]) for it in msg["items"]]


class _Recorder:
    """The ball (plate metres, firmware time) and the step positions (firmware time) as they arrive."""

    def __init__(self, session: _Session, mapper, signature: int):
        self.s = session
        self.mapper = mapper
        self.signature = signature
        self.ball: list[tuple[float, float, float]] = []
        self.steps: list[tuple[float, tuple[int, int, int]]] = []
        self.frames = 0
        self._last_status_t = None
        with session.link.blocks_cv:
            session.link.blocks.clear()

    def __call__(self) -> None:
        link = self.s.link
        with link.blocks_cv:
            msgs = list(link.blocks)
            link.blocks.clear()
        for m in msgs:
            self.frames += 1
            ball = select_ball(_items_blocks(m), self.signature)
            if ball is not None:
                x, y = self.mapper.to_plate(ball.x, ball.y, None)
                self.ball.append((m["t_us"] * 1e-6, x, y))
        st = link.status
        if st is not None and st["t_us"] != self._last_status_t:
            self._last_status_t = st["t_us"]
            self.steps.append((st["t_us"] * 1e-6, tuple(st["position"])))


def _accel_per_step(session: _Session, d: int) -> list[complex]:
    """The ball's acceleration (m/s^2, x + iy) per step of each motor at home, from the kinematics."""
    gain = session.rig.ball.accel_gain * G
    out = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = d
        _, r1, p1 = session.pose_of(session.home + e)
        _, r0, p0 = session.pose_of(session.home - e)
        droll, dpitch = (r1 - r0) / (2 * d), (p1 - p0) / (2 * d)
        out.append(gain * complex(dpitch, -droll))  # +x under positive pitch, -y under positive roll
    return out


def _fit_motor(rec: _Recorder, motor: int, home: np.ndarray, u: complex) -> tuple[complex, float, int]:
    """Fit z(t) = z0 + w0 t + c E(t), E the displacement the commanded steps would cause; (c, rms m, n)."""
    if len(rec.ball) < 10 or len(rec.steps) < 5:
        return complex("nan"), float("nan"), len(rec.ball)
    bt = np.array([b[0] for b in rec.ball])
    z = np.array([complex(b[1], b[2]) for b in rec.ball])
    st = np.array([s[0] for s in rec.steps])
    dp = np.array([s[1][motor] - home[motor] for s in rec.steps], float)
    t0 = bt[0]
    grid = np.arange(t0, bt[-1] + 1e-3, 1e-3)
    accel = u * np.interp(grid, st, dp)
    vel = np.concatenate([[0], np.cumsum((accel[1:] + accel[:-1]) * 0.5e-3)])
    disp = np.concatenate([[0], np.cumsum((vel[1:] + vel[:-1]) * 0.5e-3)])
    e = np.interp(bt, grid, disp.real) + 1j * np.interp(bt, grid, disp.imag)
    a = np.column_stack([np.ones_like(bt), bt - t0, e]).astype(complex)
    coef, *_ = np.linalg.lstsq(a, z, rcond=None)
    resid = z - a @ coef
    return coef[2], float(np.sqrt(np.mean(np.abs(resid) ** 2))), len(bt)


def _judge_motor(name: str, c: complex, u: list[complex], i: int, rig: RigConfig) -> CheckItem:
    """Which physical motor, which way and how far the jog of motor ``i`` moved, from the fitted gain."""
    best = None
    for j in range(3):
        for sign in (1, -1):
            ratio = sign * u[j] / u[i]
            err = abs(cmath.phase(c / ratio))
            if best is None or err < best[0]:
                best = (err, j, sign, abs(c) / abs(ratio))
    err, j, sign, gain = best
    data = {"moves_motor": MOTORS[j], "sign": sign, "gain": gain, "angle_error_deg": math.degrees(err)}
    if math.degrees(err) > 35:
        return CheckItem(name, False, f"the plate moved in no way one motor explains ({math.degrees(err):.0f} deg "
                         "off the nearest): check the linkage and that the ball rolls freely", data=data)
    step = rig.stepper.microsteps_per_rev
    if j != i:
        a, b = MOTORS[i], MOTORS[j]
        (sa, da), (sb, db) = PINS[a], PINS[b]
        fix = (f"motors {a} and {b} are swapped: swap the two motor cables at drivers {a} and {b} (or the "
               f"STEP/DIR wires, {a} = {sa}/{da} and {b} = {sb}/{db})")
        if sign < 0:
            fix += f"; motor {b} also turns backwards: swap the two wires of one of its coils"
        return CheckItem(name, False, f"jogging {a} moved motor {b}'s arm" + (" backwards" if sign < 0 else ""),
                         fix, data)
    if sign < 0:
        return CheckItem(name, False, f"motor {MOTORS[i]} turns the wrong way (gain {gain:.2f}, "
                         f"{math.degrees(err):.0f} deg off)",
                         f"motor {MOTORS[i]} is wired reversed: swap the two wires of one coil at its driver "
                         "(e.g. 1A and 1B), or turn its connector round", data)
    if abs(math.log2(gain)) > 0.5:  # nearer half or double than the rig file's own step size
        k = 2.0 ** round(math.log2(gain))
        drivers = min(COMMON_MICROSTEPS, key=lambda m: abs(m - step / k))
        return CheckItem(name, False, f"motor {MOTORS[i]} moves {gain:.2f}x as far as the rig file says",
                         f"its driver is set to about {drivers} microsteps/rev but stepper.microsteps_per_rev = "
                         f"{step}: set the driver's microstep pins (MS1-MS3) to {step}/rev, or "
                         f"stepper.microsteps_per_rev = {drivers} in the rig file", data)
    return CheckItem(name, True, f"moves its own arm the right way (gain {gain:.2f}, "
                     f"{math.degrees(err):.0f} deg off)", data=data)


def check(opts: CheckOptions, progress: Callable[[str], None] | None = None) -> CheckReport:
    """Check a rig from the firmware to the camera; every failure names its fix.

    Parameters
    ----------
    opts : CheckOptions
    progress : callable, optional
        Called with each result line as it is found.

    Returns
    -------
    CheckReport
        ``exit_code`` 0 when every check passed, else 1.

    Raises
    ------
    ConfigError, DeviceError, ProtocolError
        Bad options, no port, no firmware, or a firmware of another protocol (one line).
    """
    rig = opts.validate()
    say = progress or (lambda line: None)
    report = CheckReport()
    mapping = choose_mapper(rig, mapping=None if opts.calibration else "camera", calibration=opts.calibration,
                            search=False)
    session = _Session(opts, rig)
    try:
        ident = session.link.identity
        board = dict(T.BOARDS).get(ident["board"], "?")
        report.items.append(CheckItem("firmware", True, f"protocol v{ident['protocol_version']}, table "
                                      f"0x{ident['table_hash']:08x}, board {board}, step tick {ident['tick_hz']} Hz, "
                                      f"watchdog {ident['watchdog_ms']} ms, state {session.link.state_name}",
                                      data=dict(ident)))
        say(report.items[-1].line())
        session.open()
        st = rig.stepper
        low, high = session.act.low, session.act.high
        report.items.append(CheckItem("limits", True, f"travel {low.min()}..{high.max()} steps, "
                                      f"{st.max_speed_steps_s:g} steps/s, {st.max_accel_steps_s2:g} steps/s^2 "
                                      f"(firmware caps {ident['hard_max_speed_steps_s']}, "
                                      f"{ident['hard_max_accel_steps_s2']}); home {[int(v) for v in session.home]}"))
        say(report.items[-1].line())
        session.reach(session.home)
        rec = _Recorder(session, mapping.mapper, opts.signature)
        t0 = time.monotonic()
        session.hold(session.home, opts.pixy_seconds, rec)
        rate = rec.frames / (time.monotonic() - t0)
        fps = rig.camera.fps
        status = session.link.status or {}
        if rate < 0.5 * fps:
            pixy_ok = bool(status.get("flags", 0) & PIXY_OK)
            report.items.append(CheckItem(
                "pixy2", False, f"{rec.frames} block frames in {opts.pixy_seconds:g} s ({rate:.1f}/s, expected "
                f"{fps:g}/s); the firmware's PIXY_OK flag is {'set' if pixy_ok else 'clear'}",
                "wire the Pixy2 to the ICSP header with its 6-pin cable (pin 1 = MISO at the dot) and set "
                "PixyMon's Interface to \"Arduino ICSP SPI\"", {"rate": rate}))
        else:
            report.items.append(CheckItem("pixy2", True, f"{rate:.1f} block frames/s (camera {fps:g} fps)",
                                          data={"rate": rate}))
        say(report.items[-1].line())
        if not rec.ball:
            report.items.append(CheckItem("ball", None if not report.items[-1].ok else False,
                                          "not seen" if report.items[-1].ok else "no camera, no ball",
                                          "" if not report.items[-1].ok else
                                          f"put the ball on the plate near the centre; teach its colour as "
                                          f"signature {opts.signature} in PixyMon"))
        else:
            _, x, y = rec.ball[-1]
            seen = len(rec.ball) / max(rec.frames, 1)
            report.items.append(CheckItem("ball", True, f"at ({x * 1000:.1f}, {y * 1000:.1f}) mm in "
                                          f"{seen * 100:.0f}% of the frames ({mapping.description})"))
        say(report.items[-1].line())
        if not report.items[-1].ok:
            for m in MOTORS:
                report.items.append(CheckItem(f"motor {m}", None, "not checked: the camera must see the ball"))
            return report
        d = int(round(opts.jog_deg * st.steps_per_deg))
        u = _accel_per_step(session, d)
        radius = rig.geometry.plate_radius
        for i, name in enumerate(MOTORS):
            rec = _Recorder(session, mapping.mapper, opts.signature)
            up = session.home.copy()
            up[i] -= d  # the motor angle rises as the step count falls
            down = session.home.copy()
            down[i] += d
            for target, secs in ((up, opts.phase_s), (down, opts.phase_s), (session.home, opts.phase_s)):
                session.hold(target, secs, rec)
            session.reach(session.home)
            session.hold(session.home, 0.15, rec)
            c, rms, n = _fit_motor(rec, i, session.home, u[i])
            if not np.isfinite(c) or n < 10:
                item = CheckItem(f"motor {name}", None, f"the ball was seen in only {n} frames during the jog")
            else:
                item = _judge_motor(f"motor {name}", c, u, i, rig)
                item.data.update({"rms_mm": rms * 1000, "samples": n})
            report.items.append(item)
            say(item.line())
            if rec.ball and math.hypot(rec.ball[-1][1], rec.ball[-1][2]) > 0.8 * radius:
                for rest in MOTORS[i + 1:]:
                    report.items.append(CheckItem(f"motor {rest}", None, "not checked: the ball reached the "
                                                  "rim; put it back near the centre and check again"))
                break
        return report
    finally:
        session.close()


# ------------------------------------------------------------------------------------------- jog
@dataclass
class JogOptions(LinkOptions):
    """Every setting of ``rig jog``.

    Attributes
    ----------
    port, rig, baud, identify_timeout_s
        As for :class:`CheckOptions`.
    motor : {"A", "B", "C"}
        The motor to move.
    deg : float
        Motor degrees from the home pose (positive: its arm rises).
    hold_s : float
        Seconds to hold it there before the plate is levelled and the motors de-energised.
    """

    motor: str = "A"
    deg: float = 0.0
    hold_s: float = 2.0

    def validate(self) -> RigConfig:
        rig = self._check_link()
        if self.motor.upper() not in MOTORS or len(self.motor) != 1:
            raise ConfigError(f"--motor: expected A, B or C, got {self.motor!r}")
        if not (math.isfinite(self.deg) and abs(self.deg) <= 30):
            raise ConfigError(f"--deg: must be within +-30 motor degrees, got {self.deg}")
        if not (math.isfinite(self.hold_s) and 0 <= self.hold_s <= 600):
            raise ConfigError(f"--hold: must be in [0, 600] s, got {self.hold_s}")
        return rig


@dataclass
class JogReport:
    """Attributes
    ----------
    motor : str
    steps : list of int
        The three step counts reached.
    pose : (float, float, float)
        Height (m), roll and pitch (rad) by the kinematics.
    lines : list of str
    """

    motor: str
    steps: list[int]
    pose: tuple[float, float, float]
    lines: list[str] = field(default_factory=list)


def jog(opts: JogOptions) -> JogReport:
    """Move one motor from the home pose, hold it, then level the plate and disable the motors.

    Parameters
    ----------
    opts : JogOptions

    Returns
    -------
    JogReport
        The step counts reached and the pose the kinematics puts there.
    """
    rig = opts.validate()
    session = _Session(opts, rig, pixy=False)
    try:
        session.open()
        session.reach(session.home)
        i = MOTORS.index(opts.motor.upper())
        target = session.home.copy()
        target[i] -= int(round(opts.deg * rig.stepper.steps_per_deg))
        reached = [int(v) for v in session.reach(target)["position"]]
        h, r, p = session.pose_of(reached)
        report = JogReport(MOTORS[i], reached, (h, r, p))
        report.lines.append(f"motor {MOTORS[i]} at {reached[i]} steps ({opts.deg:+g} deg from home "
                            f"{int(session.home[i])}): plate height {h * 1000:.2f} mm, roll {math.degrees(r):+.2f} deg, "
                            f"pitch {math.degrees(p):+.2f} deg by the kinematics")
        session.hold(target, opts.hold_s)
        return report
    finally:
        session.close()


# ------------------------------------------------------------------------------------------ level
@dataclass
class LevelOptions(LinkOptions):
    """Every setting of ``rig level``: tilt the plate until it is level, save the tilt into the rig file.

    Attributes
    ----------
    port, baud, identify_timeout_s
        As for :class:`CheckOptions`.
    rig : str
        The rig file the offsets are saved into (a profile name is refused).
    roll_deg, pitch_deg : float, optional
        A tilt to command at once (added to the rig's current level pose) instead of keys.
    step_deg : float
        Tilt per key press.
    keys : iterable of str, optional
        ``up``/``down`` (pitch), ``right``/``left`` (roll), ``save``, ``quit``; default: the terminal.
    force : bool
        Overwrite offsets the rig file already has.
    hold_s : float
        With a given tilt: seconds to hold it before saving.
    """

    roll_deg: float | None = None
    pitch_deg: float | None = None
    step_deg: float = 0.1
    keys: Iterable[str] | None = None
    force: bool = False
    hold_s: float = 1.0

    def validate(self) -> tuple[RigConfig, Path]:
        rig = self._check_link()
        if not isinstance(self.rig, (str, Path)) or str(self.rig) in rigconfig.PROFILES:
            raise ConfigError("--rig: rig level saves the offsets into a rig file: pass --rig FILE "
                              "(`ballplate config show > my-rig.toml` starts one)")
        path = Path(self.rig)
        for key, v in (("--roll-deg", self.roll_deg), ("--pitch-deg", self.pitch_deg)):
            if v is not None and not (math.isfinite(v) and abs(v) <= rigconfig.MAX_LEVEL_OFFSET_DEG):
                raise ConfigError(f"{key}: must be within +-{rigconfig.MAX_LEVEL_OFFSET_DEG:g} deg, got {v}")
        if not 0.01 <= self.step_deg <= 1.0:
            raise ConfigError(f"--step-deg: must be in [0.01, 1], got {self.step_deg}")
        if (self.roll_deg is None) != (self.pitch_deg is None):
            raise ConfigError("--roll-deg and --pitch-deg go together")
        if self.roll_deg is not None and self.keys is not None:
            raise ConfigError("give the tilt (--roll-deg/--pitch-deg) or use the keys, not both")
        has = rig.plate.level_offset_roll_deg != 0 or rig.plate.level_offset_pitch_deg != 0
        if has and not self.force:
            raise ConfigError(f"{path}: already has [plate] level offsets ({rig.plate.level_offset_roll_deg:g}, "
                              f"{rig.plate.level_offset_pitch_deg:g}) deg: --force to overwrite them")
        return rig, path


@dataclass
class LevelReport:
    """Attributes
    ----------
    saved : bool
    roll_offset_deg, pitch_offset_deg : float
        The plate's level error as saved (``[plate] level_offset_*``).
    path : Path
        The rig file.
    lines : list of str
    """

    saved: bool
    roll_offset_deg: float
    pitch_offset_deg: float
    path: Path
    lines: list[str] = field(default_factory=list)


def set_level_offsets(text: str, roll_deg: float, pitch_deg: float) -> str:
    """The rig file's text with ``[plate]`` level offsets set (the rest of the file, comments too, kept)."""
    values = {"level_offset_roll_deg": f"{roll_deg:.3f}", "level_offset_pitch_deg": f"{pitch_deg:.3f}"}
    lines = text.splitlines()
    start = next((k for k, ln in enumerate(lines) if re.match(r"\s*\[plate\]\s*(#.*)?$", ln)), None)
    if start is None:
        body = [f"{k} = {v}" for k, v in values.items()]
        return text.rstrip("\n") + ("\n\n" if text.strip() else "") + "[plate]\n" + "\n".join(body) + "\n"
    end = next((k for k in range(start + 1, len(lines)) if re.match(r"\s*\[", lines[k])), len(lines))
    for key, v in values.items():
        hit = next((k for k in range(start + 1, end) if re.match(rf"\s*{key}\s*=", lines[k])), None)
        if hit is None:
            lines.insert(start + 1, f"{key} = {v}")
            end += 1
        else:
            lines[hit] = f"{key} = {v}"
    return "\n".join(lines) + "\n"


IDLE = "idle"
"""What the key readers yield when no key came for ``KEY_POLL_S``: the caller feeds the watchdog."""
KEY_POLL_S = 0.05


def terminal_keys(stream=None) -> Iterator[str]:
    """Arrow keys (or i/k/j/l), Enter and q from a terminal in raw mode; words from a pipe.

    Never blocks longer than ``KEY_POLL_S``: while nobody types it yields ``IDLE``, so the caller
    can keep streaming its target (the firmware holds after 250 ms without a valid frame).
    """
    stream = stream or sys.stdin
    fd = stream.fileno()
    if not stream.isatty():
        yield from _pipe_words(fd)
        return
    import termios
    import tty

    saved = termios.tcgetattr(fd)
    arrows = {"A": "up", "B": "down", "C": "right", "D": "left"}
    letters = {"i": "up", "k": "down", "l": "right", "j": "left", "\r": "save", "\n": "save", "s": "save",
               "q": "quit", "\x03": "quit", "\x1b": "quit"}
    try:
        tty.setcbreak(fd)
        while True:
            if not select.select([fd], [], [], KEY_POLL_S)[0]:
                yield IDLE
                continue
            ch = os.read(fd, 1).decode(errors="replace")
            if not ch:
                yield "quit"
                return
            if ch == "\x1b":  # an escape sequence, or Esc alone
                if select.select([fd], [], [], 0.05)[0]:
                    seq = os.read(fd, 2).decode(errors="replace")
                    if len(seq) == 2 and seq[0] == "[" and seq[1] in arrows:
                        yield arrows[seq[1]]
                        continue
                yield "quit"
                return
            if ch in letters:
                yield letters[ch]
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def _pipe_words(fd: int) -> Iterator[str]:
    """Whitespace-separated words from a pipe as they arrive, ``IDLE`` while it is quiet."""
    pending = b""
    while True:
        if not select.select([fd], [], [], KEY_POLL_S)[0]:
            yield IDLE
            continue
        chunk = os.read(fd, 4096)
        if not chunk:
            yield from pending.decode(errors="replace").split()
            return
        pending += chunk
        words = pending.split()
        # a word the chunk cut in two waits for the rest
        pending = words.pop() if words and not pending[-1:].isspace() else b""
        for w in words:
            yield w.decode(errors="replace")


def level(opts: LevelOptions, progress: Callable[[str], None] | None = None) -> LevelReport:
    """Tilt the plate until it is level (keys or a given tilt) and save the offsets into the rig file.

    Parameters
    ----------
    opts : LevelOptions
    progress : callable, optional
        Called with the commanded tilt after each move.

    Returns
    -------
    LevelReport
        Whether it was saved, and the offsets (deg) written into ``[plate]``.
    """
    rig, path = opts.validate()
    say = progress or (lambda line: None)
    session = _Session(opts, rig, pixy=False)
    height, roll0, pitch0 = level_pose(rig)
    droll = math.radians(opts.roll_deg or 0.0)
    dpitch = math.radians(opts.pitch_deg or 0.0)
    step = math.radians(opts.step_deg)
    saved = False
    try:
        session.open()

        def command() -> list:
            """Move to the current tilt; the clamped target it now streams."""
            sol = session.kin.solve(height, roll0 + droll, pitch0 + dpitch)
            session.reach(sol.steps)
            say(f"tilt: roll {math.degrees(roll0 + droll):+.2f} deg, pitch {math.degrees(pitch0 + dpitch):+.2f} deg "
                "(arrows move it; Enter saves; q quits)")
            return session.act.clamp(sol.steps)

        target = command()
        if opts.roll_deg is not None:
            session.hold(target, opts.hold_s)
            saved = True
        else:
            moves = {"up": (0, step), "down": (0, -step), "right": (step, 0), "left": (-step, 0)}
            keys = iter(opts.keys if opts.keys is not None else terminal_keys())
            for key in keys:
                if key == IDLE:  # nobody typed: keep the target streaming
                    session.act.send(target)
                elif key in moves:
                    r, p = moves[key]
                    if abs(math.degrees(roll0 + droll + r)) > rigconfig.MAX_LEVEL_OFFSET_DEG or \
                            abs(math.degrees(pitch0 + dpitch + p)) > rigconfig.MAX_LEVEL_OFFSET_DEG:
                        say(f"at the +-{rigconfig.MAX_LEVEL_OFFSET_DEG:g} deg limit of a level offset")
                        continue
                    droll, dpitch = droll + r, dpitch + p
                    target = command()
                elif key == "save":
                    saved = True
                    break
                elif key == "quit":
                    break
                else:
                    raise ConfigError(f"rig level: unknown key {key!r} (up, down, left, right, save, quit)")
    finally:
        session.close()
    # The plate is level at this commanded tilt, so its error is the opposite (config.PlateConfig).
    roll_off, pitch_off = -math.degrees(roll0 + droll), -math.degrees(pitch0 + dpitch)
    report = LevelReport(saved, roll_off, pitch_off, path)
    if not saved:
        report.lines.append(f"not saved: {path} is unchanged")
        return report
    text = set_level_offsets(path.read_text(encoding="utf-8"), roll_off, pitch_off)
    try:
        rigconfig.from_dict({k: v for k, v in tomllib.loads(text).items() if k != "profile"},
                            base=rigconfig.load_rig(tomllib.loads(text).get("profile", "default")))
    except (BallplateError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: the new offsets would not make a valid rig file: {exc}") from None
    write_text_atomic(path, text)
    report.lines.append(f"saved into {path}: [plate] level_offset_roll_deg = {roll_off:.3f}, "
                        f"level_offset_pitch_deg = {pitch_off:.3f}")
    report.lines.append("to find level from the ball's drift instead: ballplate identify")
    return report
