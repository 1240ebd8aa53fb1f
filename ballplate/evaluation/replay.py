"""Batch replay: a dataset through the whole pipeline with no hardware, one expected row per frame.

Tracker (for frame datasets) or the recorded blocks, mapping, estimator,
controller, safety, kinematics, and the step targets encoded exactly as the
firmware would receive them (SET_TARGETS frames of the link protocol); the rows
are :mod:`ballplate.pipeline.expected_rows`'s.
"""

from __future__ import annotations

from pathlib import Path

from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.calibration.rig_file import resolve_rig
from ballplate.control.estimator_3d import with_height
from ballplate.control.registry import make_controller, make_estimator
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, DatasetError
from ballplate.core.types import Observation
from ballplate.link.frame_actuator import FrameEncodingActuator
from ballplate.pipeline.expected_rows import (EXPECTED_NAME, TOLERANCES, TOLERANCES_3D, expected_row,
                                             read_expected_rows, vertical_columns)
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import FrameRecord
from ballplate.pipeline.sinks import Sink
from ballplate.sources.dataset import DatasetSource
from ballplate.vision.locate import BallLocator

DEFAULT_CONTROLLER = "pid"


class _Rows(Sink):
    """Collects one expectation row per frame, with the SET_TARGETS bytes sent on it."""

    def __init__(self, actuator: FrameEncodingActuator, vertical: bool = False):
        self.actuator = actuator
        self.vertical = vertical  # the dataset records the ball's height: rows get its columns
        self.rows: list[dict] = []

    def frame(self, rec: FrameRecord, obs: Observation) -> None:
        vertical = vertical_columns(rec, obs.z_mm) if self.vertical else None
        self.rows.append(expected_row(rec, self.actuator.last_frame if rec.updated else b"", vertical))


def _locator(source: DatasetSource) -> BallLocator:
    """The tracker for a dataset with frames (its recorded signature), else the recorded blocks."""
    if not source.has_frames:
        return BallLocator()
    from ballplate.vision.signatures import parse_signature
    from ballplate.vision.tracker import BallTracker

    sig = source.meta.get("signature")
    return BallLocator(BallTracker(parse_signature(sig if isinstance(sig, str) else None)))


def replay(path: str | Path, rig: RigConfig, controller: str = DEFAULT_CONTROLLER, params: dict | None = None,
           mapping: str = "camera", progress: bool = False) -> tuple[dict, list[dict]]:
    """Run a dataset through the whole pipeline.

    Parameters
    ----------
    path : str or Path
        A dataset directory.
    rig : RigConfig
        The rig the pipeline is built for.
    controller : str
        The controller that decides the commands (default ``pid``).
    params : dict, optional
        Its parameters.
    mapping : {"camera", "paper-linear"}
        The pixel -> plate mapping (no calibration is looked for: the result must
        not depend on the machine).
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    (dict, list of dict)
        The header and one row per frame (pixels, plate position, estimate, tilt,
        steps and the SET_TARGETS frame's bytes; and, for a dataset that records
        the ball's height, its z and mode columns: :func:`vertical_columns`).
    """
    path = Path(path)
    source = DatasetSource(path)
    vertical = source.has_vertical
    source.open()
    ctrl = make_controller(controller, rig, rig.control_period, params)
    actuator = FrameEncodingActuator(rig)
    rows = _Rows(actuator, vertical)
    choice = choose_mapper(rig, mapping=mapping)
    estimator = make_estimator(rig, ctrl)
    if vertical and getattr(ctrl, "task", "balance") != "balance":
        # a controller that is not a balancer (the bounce) acts on the ball's height: the recorded
        # heights go through the 3-D estimator, as they did in the run; a balancer's replay stays 2-D
        estimator = with_height(estimator, rig)
    loop = Pipeline(rig, source, _locator(source), choice.mapper, estimator, ctrl, actuator,
                    sinks=[rows], mapping_size=choice.image_size)
    try:
        result = loop.run(progress=progress)
    finally:
        source.close()
    if result.interrupted:  # the rows of part of a dataset are no replay of it: nothing is written from them
        raise KeyboardInterrupt(result.stop.message)
    header = {"dataset": path.name, "controller": controller, "params": ctrl.describe(), "rig": rig.name,
              "mapping": mapping, "frames": len(rows.rows),
              "tolerances": {**TOLERANCES, **TOLERANCES_3D} if vertical else TOLERANCES}
    return header, rows.rows


def replay_setup(path: Path, rig: RigConfig | None, controller: str | None) -> tuple[RigConfig, str]:
    """The rig and controller to replay ``path`` with: those given, else those its expectation was
    made with (a bounce recorded on the bounce rig replays through the bounce controller there),
    else the default rig and ``pid``."""
    header = {}
    target = path / EXPECTED_NAME
    if (rig is None or controller is None) and target.is_file():
        header = read_expected_rows(target)[0]
    if rig is None:
        name = header.get("rig", "default")
        try:
            rig = resolve_rig(name)
        except BallplateError as exc:
            raise DatasetError(f"{target}: made on the rig '{name}', which does not load ({exc}); give --rig") from None
    return rig, controller or header.get("controller", DEFAULT_CONTROLLER)
