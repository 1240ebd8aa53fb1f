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

The fit that judges a jog is :mod:`ballplate.calibration.motor_fit`; the firmware session
(connect, configure, enable; level, disable, close) is :class:`ballplate.link.session.RigSession`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.calibration.motor_fit import MOTORS, JogRecorder, pose_at_steps
from ballplate.calibration.plate_level import PlateTilt, level_by_keys
from ballplate.calibration.rig_check import (CheckItem, CheckReport, ball_item, check_motors, firmware_item,
                                             limits_item, pixy_item)
from ballplate.calibration.rig_file import resolve_rig, save_level_offsets
from ballplate.core import config as rigconfig
from ballplate.core.config import RigConfig
from ballplate.core.errors import ConfigError
from ballplate.geometry.kinematics import Kinematics
from ballplate.link.session import RigSession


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

    def _session(self, rig: RigConfig, pixy: bool = True) -> RigSession:
        """The session (not yet connected) with the firmware these options name."""
        return RigSession(self.port, rig, baud=self.baud, timeout_s=0.2, identify_timeout_s=self.identify_timeout_s,
                          pixy=pixy)


# ------------------------------------------------------------------------------------------ check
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

    def found(item: CheckItem) -> CheckItem:
        report.items.append(item)
        say(item.line())
        return item

    with opts._session(rig).connect(enable=False, check_envelope=False) as session:
        found(firmware_item(session))
        session.enable()
        found(limits_item(session, rig))
        session.reach(session.home_steps)
        rec = JogRecorder(session.link, mapping.mapper, opts.signature)
        t0 = time.monotonic()
        session.hold(session.home_steps, opts.pixy_seconds, rec)
        pixy = found(pixy_item(session, rig, opts, rec.frames, rec.frames / (time.monotonic() - t0)))
        ball = found(ball_item(rec, pixy.ok, opts.signature, mapping.description))
        if not ball.ok:
            for m in MOTORS:
                report.items.append(CheckItem(f"motor {m}", None, "not checked: the camera must see the ball"))
            return report
        check_motors(session, rig, opts, mapping.mapper, found, report)
    return report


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
    kin = Kinematics(rig)
    with opts._session(rig, pixy=False) as session:
        home = session.home_steps
        session.reach(home)
        i = MOTORS.index(opts.motor.upper())
        target = home.copy()
        target[i] -= int(round(opts.deg * rig.stepper.steps_per_deg))
        reached = [int(v) for v in session.reach(target)["position"]]
        h, r, p = pose_at_steps(kin, reached)
        report = JogReport(MOTORS[i], reached, (h, r, p))
        report.lines.append(f"motor {MOTORS[i]} at {reached[i]} steps ({opts.deg:+g} deg from home "
                            f"{int(home[i])}): plate height {h * 1000:.2f} mm, roll {math.degrees(r):+.2f} deg, "
                            f"pitch {math.degrees(p):+.2f} deg by the kinematics")
        session.hold(target, opts.hold_s)
    return report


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
        ``up``/``down`` (pitch), ``right``/``left`` (roll), ``save``, ``quit``, and ``IDLE`` while
        nobody types (the target keeps streaming; :mod:`ballplate.calibration.plate_level`); required without a tilt. The command line passes
        the terminal's keys (``ballplate.commands._terminal``).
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
        if self.roll_deg is None and self.keys is None:
            raise ConfigError("rig level: give the tilt (--roll-deg/--pitch-deg) or the keys to level it by")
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
    with opts._session(rig, pixy=False) as session:
        tilt = PlateTilt(session, rig, opts.roll_deg, opts.pitch_deg, say)
        tilt.command()
        if opts.roll_deg is not None:
            session.hold(tilt.target, opts.hold_s)
            saved = True
        else:
            saved = level_by_keys(tilt, opts.keys, math.radians(opts.step_deg))
    roll_off, pitch_off = tilt.offsets_deg()
    return _save_offsets(path, saved, roll_off, pitch_off)


def _save_offsets(path: Path, saved: bool, roll_off: float, pitch_off: float) -> LevelReport:
    """Write the offsets into the rig file, when saved and when the file stays valid with them."""
    report = LevelReport(saved, roll_off, pitch_off, path)
    if not saved:
        report.lines.append(f"not saved: {path} is unchanged")
        return report
    save_level_offsets(path, roll_off, pitch_off)  # refused, nothing written, if the file would break
    report.lines.append(f"saved into {path}: [plate] level_offset_roll_deg = {roll_off:.3f}, "
                        f"level_offset_pitch_deg = {pitch_off:.3f}")
    report.lines.append("to find level from the ball's drift instead: ballplate identify")
    return report
