"""``rig identify``: on the rig, record the wobble run, identify, and save the result into the rig file.

One command for what :mod:`ballplate.app.identify` does from a recording: it runs
``balance --live`` with the identification trajectory (recorded to a temporary dataset, or to
``record``), then the ``identify`` job on it (whatever that job writes comes along), and saves what
the run determined into the rig file keeping its comments and order (the old file kept as
``FILE.bak``), or into a new file with ``out``. What the run did not pin down is printed as such
and not written; a run that determined nothing, or that failed, leaves the file as it was.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ballplate.calibration.rig_file import already_identified, backup_path, changed_values, resolve_rig, save_rig_text
from ballplate.core import config as rigconfig
from ballplate.core.errors import BallplateError, ConfigError
from ballplate.core.files import check_folder_output, check_outputs_apart, check_writable
from ballplate.core.rigfile_edit import set_values

WOBBLE = "wobble:60:5:4:0.7"  # circle, period, oscillation amplitude, frequency: the identification run
MIN_DURATION_S = 10.0  # identification needs at least four 2 s windows of the run
MAX_DURATION_S = 600.0


@dataclass
class RigIdentifyOptions:
    """Every setting of ``rig identify``.

    Attributes
    ----------
    port : str
        The firmware's serial port (or sim-rig's pty).
    rig : str, optional
        The rig file: the run uses it and (without ``out``) the result is saved into it. A profile
        name needs ``out``.
    out : str, optional
        Save the result as this new file instead (the rig file's text, edited).
    force : bool
        Overwrite: ``out`` when it exists; in place, a file already identified or levelled.
    duration_s : float
        Length of the wobble run (at least 10 s). 60 s pins the latency to the 0.1 frame the rig file's
        sigma needs (a simulated run of a held-out plant: 0.06-0.10 frames; 30 s: 0.12-0.13).
    record : str, optional
        Keep the run as a dataset in this new directory (default: a temporary one, removed).
    calibration, uncalibrated, baud
        As for ``balance --live``.
    """

    port: str = ""
    rig: str | None = None
    out: str | None = None
    force: bool = False
    duration_s: float = 60.0
    record: str | None = None
    calibration: str | None = None
    uncalibrated: bool = False
    baud: int | None = None

    def validate(self) -> tuple[rigconfig.RigConfig, Path, str]:
        """The rig, the file the result goes into, and the text it is edited from."""
        if not self.port:
            raise ConfigError("--port: the firmware's serial port (or sim-rig's pty) is required")
        if not (math.isfinite(self.duration_s) and MIN_DURATION_S <= self.duration_s <= MAX_DURATION_S):
            raise ConfigError(f"--duration: must be in [{MIN_DURATION_S:g}, {MAX_DURATION_S:g}] s, "
                              f"got {self.duration_s:g}")
        if self.rig is not None and not isinstance(self.rig, (str, Path)):
            raise ConfigError("rig identify saves into a rig file: give its path (or a profile name with --out)")
        is_file = self.rig is not None and str(self.rig) not in rigconfig.PROFILES
        if not is_file and not self.out:
            raise ConfigError("--rig: rig identify saves into a rig file: pass --rig FILE, or --out FILE to "
                              "start one from the profile")
        rig = resolve_rig(self.rig)
        text = Path(self.rig).read_text(encoding="utf-8") if is_file else \
            f'profile = "{self.rig or "default"}"\n'
        if self.out:
            target = Path(self.out)
            check_writable(self.out, "--out")
            if target.exists() and not self.force:
                raise ConfigError(f"--out {self.out}: exists; --force to replace it")
        else:
            target = Path(self.rig)
            check_writable(str(target), "--rig")
            already = already_identified(text, rig)
            if already and not self.force:
                raise ConfigError(f"{target}: already holds {already}: --force to overwrite "
                                  f"(the old file is kept as {backup_path(target).name})")
        if self.record:
            check_folder_output(self.record, "--record")
        check_outputs_apart({"--calibration": self.calibration, "--rig": self.rig if is_file else None},
                            {"--out": self.out, "--record": self.record})
        return rig, target, text


@dataclass
class RigIdentifyReport:
    """Attributes
    ----------
    exit_code : int
        0 saved; 1 the run failed or determined nothing, 130 it was interrupted (the file unchanged).
    identification : Identification or None
        Each estimate with its uncertainty (None when the run failed).
    written : dict
        ``{table: {key: value}}`` saved into the file.
    path : Path
        The file saved into (or that would have been).
    lines : list of str
    """

    exit_code: int
    identification: object
    written: dict
    path: Path
    lines: list[str] = field(default_factory=list)


def rig_identify(opts: RigIdentifyOptions, say: Callable[[str], None] = lambda line: None) -> RigIdentifyReport:
    """Run the wobble run on the rig, identify it, and save what it determined into the rig file.

    Parameters
    ----------
    opts : RigIdentifyOptions
    say : callable, optional
        Receives the live run's setup lines as they happen.

    Returns
    -------
    RigIdentifyReport

    Raises
    ------
    BallplateError
        Bad options, a busy or missing port, a firmware that does not answer: before anything moves.
    """
    from ballplate.app.balance import BalanceOptions, balance

    rig, target, text = opts.validate()
    scratch = None if opts.record else tempfile.mkdtemp(prefix="ballplate-rig-identify-")
    record = opts.record or str(Path(scratch) / "run")
    try:
        say(f"rig identify: {opts.duration_s:g} s of --trajectory {WOBBLE} on {opts.port}")
        run = balance(BalanceOptions(rig=rig, mode="live", port=opts.port, baud=opts.baud, trajectory=WOBBLE,
                                     duration_s=opts.duration_s, record=record, calibration=opts.calibration,
                                     uncalibrated=opts.uncalibrated), say)
        lines = list(run.lines)
        if run.exit_code != 0:  # failed (1) or interrupted (130): nothing is identified from half a run
            lines.append(f"rig identify: the run did not complete ({run.result.message}); {target} is unchanged")
            return RigIdentifyReport(run.exit_code, None, {}, target, lines)
        return _identify_and_save(rig, target, text, record, scratch, opts.out is None, lines)
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


def _identify_and_save(rig, target: Path, text: str, record: str, scratch: str | None, in_place: bool,
                       lines: list[str]) -> RigIdentifyReport:
    """``identify`` on the recording (its own rig file written aside), then its changes put into ``text``."""
    from ballplate.app.identify import IdentifyOptions, identify

    aside = Path(scratch or tempfile.mkdtemp(prefix="ballplate-rig-identify-")) / "identified.toml"
    try:
        ident = identify(IdentifyOptions(dataset=record, out=str(aside), rig=rig, force=True))
        identified = tomllib.loads(aside.read_text(encoding="utf-8"))
    except BallplateError as exc:
        ident = _estimates_only(record, rig)  # what the run did say, printed even when nothing is written
        lines += ident.lines() if ident is not None else []
        lines.append(f"rig identify: {exc}; {target} is unchanged")
        return RigIdentifyReport(1, ident, {}, target, lines)
    finally:
        if scratch is None:
            shutil.rmtree(aside.parent, ignore_errors=True)
    lines += ident.lines()
    changes = changed_values(tomllib.loads(rig.to_toml()), identified)  # both as TOML reads them
    if not changes:
        lines.append(f"rig identify: the run changed nothing the file holds; {target} is unchanged")
        return RigIdentifyReport(0, ident, {}, target, lines)
    backup = save_rig_text(target, set_values(text, changes), text if in_place else None)
    if backup is not None:
        lines.append(f"  the old file: {backup}")
    written = ", ".join(f"[{t}] " + ", ".join(f"{k} = {v}" for k, v in keys.items()) for t, keys in changes.items())
    lines.append(f"saved into {target}: {written}")
    return RigIdentifyReport(0, ident, changes, target, lines)


def _estimates_only(record: str, rig):
    """The identification of ``record`` without writing anything (None when there is none to make)."""
    from ballplate.app.identify import IdentifyOptions, identify

    try:
        return identify(IdentifyOptions(dataset=record, rig=rig))
    except BallplateError:
        return None
