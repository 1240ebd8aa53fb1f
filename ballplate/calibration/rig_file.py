"""The rig file: loaded and checked all the way down, and what a run measured saved back into it.

Every job loads its rig through :func:`load_rig` (the geometry reaches its home pose, the
``[estimator]`` table holds only declared parameters). ``rig level`` and ``rig identify`` save
what they measured with :func:`save_rig_text`: the file's text edited line by line
(:mod:`ballplate.core.rigfile_edit`, so the builder's comments and order stay), checked as a
loaded file would be, the old text kept as ``FILE.bak`` when asked, and written atomically, so a
value that would break the file is refused with nothing written.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from ballplate.core import config
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, ConfigError
from ballplate.core.files import write_text_atomic
from ballplate.core.rigfile_edit import set_level_offsets
from ballplate.geometry.kinematics import Kinematics


def load_rig(spec: str | Path | None = None) -> RigConfig:
    """Load a rig: ``"default"``, ``"paper"`` or a TOML file, and check it can reach its home pose.

    Parameters
    ----------
    spec : str or Path, optional
        A profile name or a rig file (default: ``"default"``).

    Returns
    -------
    RigConfig

    Raises
    ------
    ConfigError
        A malformed file, an unknown key, an impossible value or geometry (one line naming the key).
    """
    rig = config.load_rig(spec)
    Kinematics(rig)  # the home pose inside the workspace and the travel limits
    check_estimator_table(rig)
    return rig


def check_estimator_table(rig: RigConfig) -> None:
    """Refuse, in one line, an ``[estimator] params`` key the estimator does not declare or a value
    outside its range: when the file is loaded, not when a run first builds its estimator."""
    from ballplate.control.estimator import ESTIMATOR_PARAMS
    from ballplate.core.errors import ControllerError

    declared = {p.name: p for p in ESTIMATOR_PARAMS}
    for key, value in rig.estimator.params.items():
        if key not in declared:
            raise ConfigError(f"estimator.params: unknown parameter '{key}' (known: {', '.join(declared)})")
        try:
            declared[key].check(value)
        except ControllerError as exc:
            raise ConfigError(f"estimator.params: {exc}") from None


def resolve_rig(rig: RigConfig | str | Path | None) -> RigConfig:
    """A RigConfig as given, or loaded from a profile name or file."""
    if isinstance(rig, RigConfig):
        Kinematics(rig)
        check_estimator_table(rig)
        return rig
    return load_rig(rig)


def rig_from_text(text: str, path: str | Path) -> RigConfig:
    """The rig a rig file's (edited) text describes, checked as :func:`load_rig` checks a file.

    Raises
    ------
    ConfigError
        The text would not make a valid rig file (one line naming ``path`` and why).
    """
    try:
        data = tomllib.loads(text)
        base = config.load_rig(data.pop("profile", "default"))
        rig = config.from_dict(data, base=base)
        Kinematics(rig)
    except (BallplateError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: the new values would not make a valid rig file: {exc}") from None
    return rig


def backup_path(path: Path) -> Path:
    """Where the rig file's previous text is kept (``my-rig.toml.bak``)."""
    return path.with_name(path.name + ".bak")


def already_identified(text: str, rig: RigConfig) -> str:
    """What in the file says it was levelled or identified before ('' when nothing)."""
    plate = rig.plate
    if plate.level_offset_roll_deg != 0 or plate.level_offset_pitch_deg != 0:
        return (f"[plate] level offsets ({plate.level_offset_roll_deg:g}, {plate.level_offset_pitch_deg:g}) deg")
    if "identified" in tomllib.loads(text):
        return "an [identified] table"
    return ""


def changed_values(old: dict, new: dict, prefix: str = "") -> dict[str, dict]:
    """``{table: {key: value}}`` of every table key whose value ``new`` gives differently from ``old``
    (nested tables as ``a.b``; top-level keys such as the rig's name are not a table's and are left)."""
    out: dict[str, dict] = {}
    for table, section in new.items():
        if not isinstance(section, dict):
            continue
        name = f"{prefix}.{table}" if prefix else table
        before = old.get(table) if isinstance(old.get(table), dict) else {}
        keys = {k: v for k, v in section.items() if not isinstance(v, dict) and before.get(k) != v}
        if keys:
            out[name] = keys
        for sub, part in changed_values(before, {k: v for k, v in section.items() if isinstance(v, dict)},
                                        name).items():
            out[sub] = part
    return out


def save_rig_text(path: Path, text: str, old_text: str | None = None) -> Path | None:
    """Write ``text`` as the rig file ``path`` once it makes a valid rig; ``old_text`` is kept beside it.

    Returns
    -------
    Path or None
        Where ``old_text`` was kept (:func:`backup_path`), None when none was given.

    Raises
    ------
    ConfigError
        ``text`` would not make a valid rig file: nothing is written.
    """
    rig_from_text(text, path)
    backup = None
    if old_text is not None:
        backup = backup_path(path)
        write_text_atomic(backup, old_text)
    write_text_atomic(path, text)
    return backup


def save_level_offsets(path: Path, roll_deg: float, pitch_deg: float) -> None:
    """Save the plate's level offsets (deg) into the rig file's ``[plate]``, every other line kept."""
    save_rig_text(path, set_level_offsets(path.read_text(encoding="utf-8"), roll_deg, pitch_deg))
