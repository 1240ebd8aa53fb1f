"""``track``: the loop with no controller and no actuator, for offline tuning of perception.

A source (a dataset, an image folder, a video, a camera, a Pixy2) goes through
the same :class:`~ballplate.pipeline.loop.Pipeline` as ``balance``: the locate
stage (the OpenCV tracker on frames, or the blocks), the mapping at the plate's
recorded pose, optionally the Kalman estimator, and the sinks (CSV, Rerun,
dataset). The summary (detection rate, dropouts, jitter at rest, accuracy
against truth) is what two runs, or two tunings, are compared by.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ballplate.calibration.rig_file import resolve_rig
from ballplate.calibration.mapper_choice import MappingChoice
from ballplate.calibration.recorded_mapping import mapping_for_source
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, DatasetError
from ballplate.core.files import check_folder_output, check_outputs_apart, check_writable, write_json_atomic
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import RunResult, exit_code
from ballplate.pipeline.track_report import report_doubts, report_lines, track_summary
from ballplate.pipeline.track_sinks import track_sinks
from ballplate.pipeline.track_summary import TrackSummary
from ballplate.sources.base import stderr_warning
from ballplate.vision.locate import BallLocator

DEFAULT_PIXY2_BAUD = 19200


@dataclass
class TrackOptions:
    """Every setting of a ``track`` run.

    Attributes
    ----------
    rig : RigConfig or str, optional
        The rig (its camera is the nominal mapping; its home pose and ball radius).
    replay : str, optional
        A dataset directory, a folder of PNG/JPEG images or a video.
    camera : int, optional
        A live OpenCV camera.
    pixy2 : str, optional
        A Pixy2 on this serial port (``"usb"`` for the vendor binding); ``baud`` its rate.
    frames, duration_s : optional
        Stop after this many frames / seconds of source time.
    fps : float, optional
        The frame rate of an image folder, or to ask of a camera.
    realtime : bool
        Pace a replay at its recorded rate.
    signature : str, optional
        The ball's colour (``orange``, ``green`` ..., ``H,S,V:H,S,V`` or a file from ``teach``).
    tracker_params : dict
        Overrides of :class:`~ballplate.vision.tracker.TrackerParams` fields.
    calibration : str, optional
        A calibration file for the mapping.
    mapping : {"camera", "paper-linear", "none"}, optional
        Without a calibration: the rig's nominal camera (the default when no default
        calibration file exists), the sketch's linear map, or none.
    silhouette_correction : bool
        Map the sphere centre behind the blob centre (camera mappings).
    height : bool
        Measure the ball's height above the plate from its apparent size (the CSV's ``z_mm``);
        needs a camera mapping and a source that gives sizes (frames, or Pixy2 blocks).
    estimator : bool
        Run the Kalman filter ``balance`` uses (on the recorded tilts, no latency prediction).
    estimator_params : dict
        Its parameters.
    out : str, optional
        Per-frame CSV ``frame,t_s,detected,u_px,v_px,x_mm,y_mm`` (and ``z_mm`` with ``height``) and
        ``rejected`` (why the health stage refused the located pixel).
    save : str, optional
        A Rerun recording of frames, masks, blocks and the trajectory (``images`` False: without frames).
    record : str, optional
        Record what was tracked as a dataset (frames as ``record_frames``: jpg, png or none).
    summary_json : str, optional
        Write the summary figures as JSON.
    progress : bool
        A progress bar on stderr.
    """

    rig: RigConfig | str | None = None
    replay: str | None = None
    camera: int | None = None
    pixy2: str | None = None
    baud: int | None = None
    frames: int | None = None
    duration_s: float | None = None
    fps: float | None = None
    realtime: bool = False
    signature: str | None = None
    tracker_params: dict = field(default_factory=dict)
    calibration: str | None = None
    mapping: str | None = None
    silhouette_correction: bool = True
    height: bool = False
    estimator: bool = True
    estimator_params: dict = field(default_factory=dict)
    out: str | None = None
    save: str | None = None
    images: bool = True
    record: str | None = None
    record_frames: str = "jpg"
    summary_json: str | None = None
    progress: bool = True

    def validate(self) -> RigConfig:
        """Check every setting; returns the rig. Raises BallplateError."""
        rig = resolve_rig(self.rig)
        named = [n for n, v in (("--replay", self.replay), ("--camera", self.camera), ("--pixy2", self.pixy2))
                 if v is not None]
        if len(named) != 1:
            raise BallplateError("give exactly one source: --replay PATH, --camera N or --pixy2 PORT")
        if self.baud is not None and self.pixy2 is None:
            raise BallplateError("--baud applies to --pixy2 only")
        if self.frames is not None and self.frames < 0:
            raise DatasetError(f"--frames {self.frames}: must not be negative")
        if self.duration_s is not None and not self.duration_s >= 0:
            raise DatasetError(f"--duration {self.duration_s}: must not be negative")
        if self.fps is not None and not (self.fps > 0 and self.fps < 1e6):
            raise DatasetError(f"--fps {self.fps}: must be a positive rate")
        if self.mapping is not None and self.mapping not in ("camera", "paper-linear", "none"):
            raise BallplateError(f"--mapping {self.mapping}: expected camera, paper-linear or none")
        if self.record_frames not in ("jpg", "png", "none"):
            raise BallplateError(f"--record-frames {self.record_frames}: expected jpg, png or none")
        if self.estimator_params and (not self.estimator or self.mapping == "none"):
            raise BallplateError("--estimator-param needs a mapping (--calibration or --mapping) and no --no-estimator")
        for flag, path in (("--out", self.out), ("--save", self.save), ("--summary-json", self.summary_json)):
            if path:
                check_writable(path, flag)
        if self.record:
            check_folder_output(self.record, "--record")
        check_outputs_apart({"--replay": self.replay, "--signature": self.signature, "--calibration": self.calibration},
                            {"--out": self.out, "--save": self.save, "--summary-json": self.summary_json,
                             "--record": self.record})
        if not self.images and not self.save:
            raise BallplateError("--no-images applies to --save (the Rerun recording's frames and masks)")
        if self.save and Path(self.save).suffix != ".rrd":
            raise BallplateError(f"--save {self.save}: expected a .rrd file name")
        return rig


@dataclass
class TrackReport:
    """What a ``track`` run gives back.

    Attributes
    ----------
    summary : TrackSummary
        Detection rate, dropouts, jitter at rest, accuracy against truth.
    result : RunResult
        The pipeline's records and why it stopped.
    mapping : MappingChoice
        Which mapping was used.
    lines : list of str
        The summary as the command prints it.
    exit_code : int
        0 done (Ctrl-C on a live source included: the outputs hold every frame), 1 failed.
    """

    summary: TrackSummary
    result: RunResult
    mapping: MappingChoice
    lines: list[str]
    exit_code: int


def _source(options: TrackOptions, warn):
    from ballplate.sources.open import make_pixy2_source, open_source

    if options.pixy2 is not None:
        return make_pixy2_source(options.pixy2, options.baud or DEFAULT_PIXY2_BAUD, frames=options.frames,
                                 duration=options.duration_s)
    return open_source(replay=options.replay, camera=options.camera, frames=options.frames,
                       duration=options.duration_s, fps=options.fps, warn=warn)


def _estimator(options: TrackOptions, rig: RigConfig, choice: MappingChoice):
    """The loop's filter on the recorded tilts, at capture time (no prediction over a latency); None
    without a mapping or with ``estimator`` off."""
    if not (options.estimator and choice.mapper is not None):
        return None
    from ballplate.control.registry import make_estimator

    return make_estimator(rig, params=options.estimator_params, latency_s=0.0, dt=rig.camera.frame_period)


def _height(options: TrackOptions, choice: MappingChoice, source):
    """The height stage (None without ``height``): refused in one line, before any output is opened,
    for a mapping without a camera or a source without sizes. No rest-frame size offset here: a
    replay has no frames known to show the ball resting, so the detector's edge bias stays in."""
    if not options.height:
        return None
    from ballplate.vision.height import BallHeight

    return BallHeight(choice.mapper, source)


def track(options: TrackOptions, warn: Callable[[str], None] = stderr_warning) -> TrackReport:
    """Run ``track`` with ``options``.

    Parameters
    ----------
    options : TrackOptions
        The run's settings (validated here first).
    warn : callable, optional
        Receives one-line warnings (unreadable frames, a mapping for another frame size).

    Returns
    -------
    TrackReport
    """
    from ballplate.vision.ball_watch import BallWatch
    from ballplate.vision.tracker import tracker_from_options

    rig = options.validate()
    tracker = tracker_from_options(options.signature, **options.tracker_params)
    source = _source(options, warn)
    if options.fps is not None and source.kind == "dataset":
        raise BallplateError(f"--fps applies to an image folder, a video or a camera: the dataset "
                             f"{options.replay} records its own rate ({source.fps:g} fps)")
    rig, choice = mapping_for_source(options, rig, source, warn)
    estimator = _estimator(options, rig, choice)
    height = _height(options, choice, source)
    source.open()
    try:
        sinks = track_sinks(options, rig, source, tracker, choice)
        watch = BallWatch()
        locator = BallLocator(tracker, watch=watch, height=height)
        loop = Pipeline(rig, source, locator, choice.mapper, estimator, sinks=sinks,
                        mapping_size=choice.image_size, warn=warn)
        result = loop.run(meta={"mode": "track"}, progress=options.progress and options.camera is None,
                          realtime=options.realtime)
    finally:
        source.close()
    summary = track_summary(result, source, tracker, locator)
    lines = report_lines(options, result, source, tracker, choice, summary)
    report_doubts(watch, tracker, summary, warn)
    if options.summary_json:
        write_json_atomic(options.summary_json, summary.to_dict())
    code = exit_code(result.stop)  # 130 when interrupted: the outputs are whole up to then
    return TrackReport(summary, result, choice, lines, code)
