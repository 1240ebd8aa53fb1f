"""``identify``: what the rig really is, from any recorded run, as a rig file ``--rig`` takes.

The fit (level error, latency, ball gain, rolling resistance, the drive's delay
and acceleration) is :func:`ballplate.calibration.identification.identify_recording`,
the restitution of a recorded bounce :func:`ballplate.calibration.restitution.identify_restitution`;
this job reads the recording, runs them, and writes what the run determined into
the recorded rig's file.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from datetime import datetime, timezone
from pathlib import Path

from ballplate.calibration.rig_file import resolve_rig
from ballplate.calibration.identification import (
    RECOMMENDED_RUN,
    Identification,
    drive_note,
    fit_drive,
    identify_recording,
    read_recording,
    undetermined,
    with_drive_accel,
)
from ballplate.calibration.restitution import identify_restitution
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, DatasetError
from ballplate.core.files import check_writable, write_text_atomic

__all__ = ["RECOMMENDED_RUN", "Identification", "IdentifyOptions", "identify"]


@dataclass
class IdentifyOptions:
    """Settings of ``identify``.

    Attributes
    ----------
    dataset : str
        A recorded closed-loop run (``balance --record DIR``, simulated or live).
    out : str, optional
        Write the identified rig file here.
    rig : RigConfig or str, optional
        The rig to start from (default: the one the run was recorded with, from its metadata).
    force : bool
        Replace an existing ``out``.
    progress : bool
        Progress bars on stderr (the bootstrap; the whole fit takes about a second on a 30 s run).
    """

    dataset: str
    out: str | None = None
    rig: RigConfig | str | None = None
    force: bool = False
    progress: bool = False

    def validate(self) -> None:
        if self.out:
            check_writable(self.out, "--out")
            if Path(self.out).exists() and not self.force:
                raise BallplateError(f"--out {self.out}: exists; give --force to replace it")


def _with_restitution(exc: DatasetError, restitution) -> DatasetError:
    """The rolling fit's error, and why the restitution of the hops the heights show was not determined
    either (a bounce too short to roll on)."""
    told = restitution.why or f"{restitution.value:.3f} +- {restitution.sigma:.3f}, {restitution.reason}"
    return DatasetError(f"{exc}; and the restitution: {told}")


def _bounced_drive(rec, ident: Identification, drive) -> None:
    """The drive's delay and acceleration from its reported positions, for a bounce too short for the
    rolling fit: a bounce's strokes ask the drive for all it has, and ``balance --bounce`` plans its
    strokes with what the rig file's ``drive_accel_steps_s2`` says the drive reaches."""
    if drive is None:
        return
    delay, accel, rms, _ = drive
    ident.drive_delay_s, ident.drive_accel = delay, accel
    ident.notes.append(drive_note(rec.rig, delay, accel, rms))
    ident.rig = with_drive_accel(ident.rig, accel)


def identify(options: IdentifyOptions) -> Identification:
    """Identify the rig a recording was made on and (with ``out``) write it as a rig file.

    Parameters
    ----------
    options : IdentifyOptions

    Returns
    -------
    Identification
        Each estimate with its uncertainty; what the run cannot determine is said so and
        left as the recorded rig had it.

    Raises
    ------
    DatasetError
        Not a closed-loop recording, or too little of it.
    """
    options.validate()
    rig = None if options.rig is None else resolve_rig(options.rig)
    rec = read_recording(options.dataset, rig)
    # the drive's fit, once: the restitution replays the plate's heave with it, the rolling fit reports it
    drive = fit_drive(rec) if rec.drive_t is not None and len(rec.drive_t) >= 2 else None
    restitution = identify_restitution(options.dataset, rec.rig, rec, drive)
    bounced = restitution is not None and restitution.determined
    try:
        ident = identify_recording(rec, progress=options.progress, drive=drive)
    except DatasetError as exc:
        if not bounced:
            if restitution is None or not restitution.impacts:
                raise
            raise _with_restitution(exc, restitution) from exc
        ident = undetermined(rec, str(exc))  # too short to roll on, long enough to bounce
        _bounced_drive(rec, ident, drive)
    ident.restitution = restitution
    if bounced:
        ident.rig = ident.rig.replace(ball=replace(ident.rig.ball, restitution=round(restitution.value, 3)))
    determined = bounced or any(e.determined for e in (ident.level_roll_deg, ident.latency_frames, ident.gain))
    if determined:  # the stamp says where the file's identified values (and their sigmas) came from
        stamp = datetime.now(timezone.utc).replace(microsecond=0).isoformat()
        ident.rig = ident.rig.replace(identified=replace(ident.rig.identified, recording=str(options.dataset),
                                                         date=stamp))
    if options.out:
        if not determined:
            raise BallplateError(f"nothing could be determined from this run; no rig file written (record {RECOMMENDED_RUN})")
        text = (f"# identified by `ballplate identify {options.dataset}`\n"
                f"# from the rig '{rec.rig.name}' the run was recorded with\n" + ident.rig.to_toml() + "\n")
        write_text_atomic(options.out, text)
    return ident
