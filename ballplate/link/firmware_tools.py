"""The tools that build and flash the firmware image: the commands, whether they are installed, how they ran.

An Uno R3 or a Mega 2560 is flashed through its bootloader with Debian's avrdude (``make -C
firmware upload``); the UNO R4 Minima with arduino-cli (``compile`` + ``upload`` of the
self-contained sketch copy ``make -C firmware bundle`` makes). What failed is said in the tool's
own words, one line; an upload whose bootloader missed its window after the reset is tried once
more, as anyone flashing an Arduino by hand would.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from ballplate.core.errors import DeviceError

R4_FQBN = "arduino:renesas_uno:minima"
TOOL_TIMEOUT_S = 600.0  # a build and upload that has not finished by then never will (a port that stopped answering)
# avrdude's words for a bootloader that did not answer in its window after the reset (nothing was written)
_NO_BOOTLOADER = ("not responding", "not in sync", "unable to open programmer")


def flash_commands(board: str, port: str, fw: Path, programmer: str | None = None) -> list[list[str]]:
    """The commands that build and flash the image for ``board`` ("uno", "mega", "r4"), as they will run."""
    if board == "r4":
        bundle = str(fw / "build" / "bundle" / "ballplate_fw")
        cli = shutil.which("arduino-cli") or "arduino-cli"
        return [["make", "-s", "-C", str(fw), "bundle"],
                [cli, "compile", "--fqbn", R4_FQBN, bundle],
                [cli, "upload", "-p", port, "--fqbn", R4_FQBN, bundle]]
    cmd = ["make", "-s", "-C", str(fw), "upload", f"PORT={port}", f"BOARD={board}"]
    if programmer:
        cmd.append(f"PROGRAMMER={programmer}")
    return [cmd]


def need_tools(board: str) -> None:
    """Refuse, in one line naming what to install, when a tool the board is flashed with is missing."""
    if board == "r4":
        if shutil.which("arduino-cli") is None:
            raise DeviceError("the UNO R4 is flashed with arduino-cli, which is not installed: install it, then "
                              "arduino-cli core install arduino:renesas_uno (make -C firmware r4 only compiles "
                              "here; docs/guides/firmware.md)")
        return
    missing = [t for t in ("make", "avrdude", "avr-gcc") if shutil.which(t) is None]
    if missing:
        raise DeviceError(f"flashing an AVR board needs {', '.join(missing)}: apt-get install avrdude gcc-avr "
                          "avr-libc arduino-mk arduino-core-avr (scripts/install.sh)")


def tool_error(out: str) -> str:
    """The line of a tool's output that says what went wrong (its first error, else its last line)."""
    lines = [ln.strip() for ln in out.splitlines() if ln.strip()]
    for ln in lines:
        if "error" in ln.lower() and "TIOCM" not in ln:
            return ln
    return lines[-1] if lines else "no output"


def dry_run_lines(commands: list[list[str]]) -> list[str]:
    """The commands as they would run (``make upload`` shown as the avrdude command it runs)."""
    lines = []
    for cmd in commands:
        if "upload" in cmd and cmd[0] == "make":
            shown = subprocess.run([*cmd[:4], "upload-command", *cmd[5:]], capture_output=True, text=True)
            lines.append(shown.stdout.strip() or " ".join(cmd))
        else:
            lines.append(" ".join(cmd))
    return lines


def run_tool(cmd: list[str]) -> subprocess.CompletedProcess:
    """One build or flash command; an upload whose bootloader never answered is run once more, a second later."""
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TOOL_TIMEOUT_S)
    if proc.returncode != 0 and "upload" in cmd and any(w in proc.stderr + proc.stdout for w in _NO_BOOTLOADER):
        time.sleep(1.0)
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TOOL_TIMEOUT_S)
    return proc


@dataclass
class ToolsRun:
    """How the build and flash commands went.

    Attributes
    ----------
    ok : bool
        Every command succeeded.
    lines : list of str
        Each command as run (avrdude's own command line where it printed one).
    detail : str
        Why it failed, in one line ('' when it did not).
    """

    ok: bool = True
    lines: list[str] = field(default_factory=list)
    detail: str = ""


def run_tools(commands: list[list[str]]) -> ToolsRun:
    """Run the build and flash commands in order, stopping at the first that fails or hangs."""
    run = ToolsRun()
    for cmd in commands:
        try:
            proc = run_tool(cmd)
        except subprocess.TimeoutExpired:
            run.lines.append(" ".join(cmd))
            return ToolsRun(False, run.lines, f"{Path(cmd[0]).name} gave no result within {TOOL_TIMEOUT_S:.0f} s: "
                                              "stopped it")
        shown = [ln for ln in proc.stdout.splitlines() if ln.startswith(("avrdude ", "/usr/bin/avrdude "))]
        run.lines += shown or [" ".join(cmd)]
        if proc.returncode != 0:
            err = tool_error(proc.stderr + proc.stdout)
            return ToolsRun(False, run.lines, err if err.startswith("avrdude") else f"{Path(cmd[0]).name} failed: {err}")
    return run
