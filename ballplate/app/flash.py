"""``flash``: put this version's firmware on a board, and check that it answers as this version.

Before anything is written the port is asked IDENTIFY: a board that answers with a newer protocol
than this build is refused (flashing would downgrade a firmware some newer ballplate put there),
and so is a board whose IDENTIFY says it is another kind than ``--board`` (or the emulator), unless
``force``. The port's lock (:mod:`ballplate.link.portlock`) is held from the first IDENTIFY to the
last, avrdude included, so no other ballplate command talks to the board while it is rewritten. An Uno R3 or a Mega 2560 is flashed through its bootloader with Debian's avrdude
(``make -C firmware upload``, the exact command is reported); the UNO R4 Minima with arduino-cli
(``arduino-cli compile`` + ``upload`` of the self-contained sketch copy ``make -C firmware bundle``
makes); the commands and how they ran are :mod:`ballplate.link.firmware_tools`. Afterwards the
board must answer IDENTIFY with this build's protocol version and table hash, from the expected
kind of board.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from ballplate.core.errors import BallplateError, ConfigError, DeviceError, ProtocolError
from ballplate.emulation.corelib import firmware_dir
from ballplate.link import protocol_table
from ballplate.link.firmware_tools import dry_run_lines, flash_commands, need_tools, run_tools
from ballplate.link.portlock import PortLock
from ballplate.link.session import RigSession, probe_identity

BOARDS = ("uno", "mega", "r4")
BOARD_IDS = {"uno": 1, "mega": 1, "r4": 2}  # IDENTIFY_REPLY.board (protocol_table.BOARDS)


class FlashOutcome(Enum):
    FLASHED = "flashed"  # written, and it answers as this build
    DRY_RUN = "dry run"  # the commands, not run
    FLASH_FAILED = "flash failed"  # the flashing tool failed
    CHECK_FAILED = "check failed"  # written, but IDENTIFY did not answer as this build


@dataclass
class FlashOptions:
    """Every setting of a ``flash`` run.

    Attributes
    ----------
    port : str
        The board's serial port (``/dev/ttyACM0``).
    board : {"uno", "mega", "r4"}
        Arduino Uno R3, Mega 2560, or UNO R4 Minima (the paper's board).
    baud : int
        The firmware link's rate, for the IDENTIFY checks.
    programmer : str, optional
        avrdude's programmer (default: the board's bootloader protocol, ``arduino`` or ``wiring``;
        e.g. ``usbasp`` for an ISP programmer). AVR boards only.
    force : bool
        Flash even over a firmware that speaks a newer protocol.
    dry_run : bool
        Only print the commands.
    identify_timeout_s : float
        How long the board may take to answer IDENTIFY, before and after (an Uno resets when the
        port is opened and sits in its bootloader for about a second).
    firmware : str, optional
        The firmware tree (default: this checkout's ``firmware/``).
    """

    port: str
    board: str = "uno"
    baud: int = 115200
    programmer: str | None = None
    force: bool = False
    dry_run: bool = False
    identify_timeout_s: float = 8.0
    firmware: str | None = None

    def validate(self) -> Path:
        if not self.port:
            raise ConfigError("--port: the board's serial port is required")
        if self.board not in BOARDS:
            raise ConfigError(f"--board: expected one of {', '.join(BOARDS)}, got {self.board!r}")
        if self.programmer is not None and self.board == "r4":
            raise ConfigError("--programmer: only for the AVR boards (uno, mega); the R4 is flashed by arduino-cli")
        if self.programmer is not None and not self.programmer.replace("_", "").isalnum():
            raise ConfigError(f"--programmer: not an avrdude programmer id: {self.programmer!r}")
        if self.baud <= 0:
            raise ConfigError(f"--baud: must be positive, got {self.baud}")
        if not self.identify_timeout_s > 0:
            raise ConfigError(f"--identify-timeout: must be positive, got {self.identify_timeout_s}")
        fw = Path(self.firmware) if self.firmware else firmware_dir()
        if not (fw / "Makefile").exists():
            raise ConfigError(f"no firmware sources at {fw}")
        if not self.dry_run and not os.path.exists(self.port):
            raise DeviceError(f"{self.port}: no such port (ballplate ports lists the candidates)")
        return fw


@dataclass
class FlashReport:
    """What ``flash`` did.

    Attributes
    ----------
    port, board : str
    outcome : FlashOutcome
        Flashed, dry run, flash failed (the tool failed) or check failed (IDENTIFY afterwards).
    before, after : dict or None
        IDENTIFY_REPLY fields before and after flashing (None: nothing answered).
    commands : list of list of str
        The commands, as run.
    detail : str
        Why, in one line.
    lines : list of str
        What the command line prints.
    """

    port: str
    board: str
    outcome: FlashOutcome
    before: dict | None = None  # IDENTIFY_REPLY fields before flashing (None: nothing answered)
    after: dict | None = None
    commands: list[list[str]] = field(default_factory=list)
    detail: str = ""
    lines: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        return 0 if self.outcome in (FlashOutcome.FLASHED, FlashOutcome.DRY_RUN) else 1


def _describe(ident: dict) -> str:
    board = dict(protocol_table.BOARDS).get(ident.get("board"), "?") if "board" in ident else "?"
    return f"protocol v{ident['protocol_version']}, table 0x{ident['table_hash']:08x}, board {board}"


def flash(opts: FlashOptions) -> FlashReport:
    """Flash this version's firmware onto ``opts.port`` and check it answers IDENTIFY as this build.

    Parameters
    ----------
    opts : FlashOptions

    Returns
    -------
    FlashReport
        ``exit_code`` 0 when flashed and identified as this build (or a dry run), else 1.

    Raises
    ------
    ConfigError, DeviceError
        A bad option, a missing port or tool.
    ProtocolError
        The board runs a newer protocol than this build, or says it is another kind of board than
        ``opts.board`` (and ``force`` is not set).
    PortInUseError
        Another process holds the port.
    """
    fw = opts.validate()
    report = FlashReport(port=opts.port, board=opts.board, outcome=FlashOutcome.DRY_RUN)
    report.commands = flash_commands(opts.board, opts.port, fw, opts.programmer)
    if opts.dry_run:
        report.lines += dry_run_lines(report.commands)
        return report
    need_tools(opts.board)
    with PortLock(opts.port):
        _identify_before(opts, report)
        if _run_tools(report):
            _identify_after(opts, report)
    report.lines.append(report.detail)
    return report


def _identify_before(opts: FlashOptions, report: FlashReport) -> None:
    """What the board runs now; a newer protocol, or another kind of board, is refused unless ``force``.

    A silent port (a blank board, another sketch) gives up after ``identify_timeout_s`` and is flashed.
    """
    report.before = probe_identity(opts.port, opts.baud, opts.identify_timeout_s)
    if report.before is None:
        report.lines.append(f"before: no ballplate firmware answered on {opts.port}")
        return
    report.lines.append(f"before: {_describe(report.before)}")
    if report.before["protocol_version"] > protocol_table.PROTOCOL_VERSION and not opts.force:
        raise ProtocolError(
            f"{opts.port} runs ballplate firmware protocol v{report.before['protocol_version']}, newer than "
            f"this build's v{protocol_table.PROTOCOL_VERSION}: update ballplate instead (or --force to downgrade the board)")
    board = report.before.get("board")
    if board is not None and board != BOARD_IDS[opts.board] and not opts.force:
        name = dict(protocol_table.BOARDS).get(board, f"board id {board}")
        hint = ("it is ballplate's emulator (sim-rig), not a board to flash" if name == "host"
                else "choose the --board it is (or --force)")
        raise ProtocolError(f"{opts.port} says it is {name}, not the {opts.board} this image is for: {hint}")


def _run_tools(report: FlashReport) -> bool:
    """Run the build and flash commands into the report; False (the report says why) when one fails."""
    run = run_tools(report.commands)
    report.lines += run.lines
    if not run.ok:
        report.outcome = FlashOutcome.FLASH_FAILED
        report.detail = run.detail
    return run.ok


def _identify_after(opts: FlashOptions, report: FlashReport) -> None:
    """The board must now answer IDENTIFY as this build, from the kind of board it was built for."""
    ours = f"protocol v{protocol_table.PROTOCOL_VERSION}, table 0x{protocol_table.TABLE_HASH:08x}"
    try:
        with RigSession(opts.port, baud=opts.baud, timeout_s=0.2, identify_timeout_s=opts.identify_timeout_s,
                        reconnect=False) as session:
            report.after = dict(session.identity)
    except ProtocolError:
        report.after = probe_identity(opts.port, opts.baud, opts.identify_timeout_s)
        seen = _describe(report.after) if report.after else "nothing"
        report.outcome = FlashOutcome.CHECK_FAILED
        report.detail = f"after flashing the board answers {seen}, not this build's {ours}"
    except BallplateError as exc:
        report.outcome = FlashOutcome.CHECK_FAILED
        report.detail = f"after flashing: {exc}"
    else:
        if report.after["board"] != BOARD_IDS[opts.board]:
            report.outcome = FlashOutcome.CHECK_FAILED
            report.detail = (f"after flashing the board says it is {dict(protocol_table.BOARDS).get(report.after['board'], '?')}, "
                             f"not the {opts.board} this was built for")
        else:
            report.outcome = FlashOutcome.FLASHED
            report.detail = f"after: {_describe(report.after)}: this build's firmware"
