"""Loading the rig a job runs on, checked all the way down (its geometry included)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ballplate.core import config
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, ConfigError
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
    from ballplate.core.errors import ConfigError, ControllerError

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
