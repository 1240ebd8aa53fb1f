"""``balance --live``: the same loop against the real rig (or ``ballplate sim-rig``).

Connects and identifies the firmware, opens the camera and the loggers, then
configures its limits and home, enables the motors, levels the plate and at
once runs (nothing slow may sit between enabling and the first target: the
firmware's 250 ms watchdog would hold the plate) the one
:class:`~ballplate.pipeline.loop.Pipeline` on blocks forwarded by the firmware
(or a Pixy2 on its own port, or an OpenCV camera with the tracker). Without a
calibration it refuses to start unless ``uncalibrated`` is set. Ctrl-C levels
the plate and de-energises the motors before the summary, and so does a SIGTERM
(``kill``, ``timeout``, a service manager's stop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from ballplate.app.outputs import finish_run
from ballplate.calibration.calibfile import calibration_meta
from ballplate.calibration.mapper_choice import require_calibration
from ballplate.control.registry import make_controller, make_estimator
from ballplate.control.trajectories import reference_of
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, RigStoppedError
from ballplate.core.startup_clock import StartupClock
from ballplate.link.session import RigSession
from ballplate.pipeline.balance_loggers import balance_sinks
from ballplate.pipeline.live_camera import camera_source_for
from ballplate.pipeline.live_stops import sigterm_as_ctrl_c, stop_on_hold
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import RunResult, Stop, StopReason
from ballplate.pipeline.rerun_stream import close_rerun
from ballplate.pipeline.run_summary import summary_lines
from ballplate.pipeline.status_line import StatusLine, loop_latency

DEFAULT_BAUD = 115200


def run_live(rig: RigConfig, options, say: Callable[[str], None]):
    """:func:`_run_live`, with a SIGTERM taken as Ctrl-C."""
    clock = StartupClock()
    clock.mark("import")
    with sigterm_as_ctrl_c():
        return _run_live(rig, options, say, clock)


@dataclass
class _LiveRun:
    """What one live run has opened and found so far: every step reads and fills it."""

    session: RigSession
    choice: object
    controller: object
    name: str
    trajectory: object
    cal_meta: dict | None
    use_fw_blocks: bool
    status: StatusLine = field(default_factory=StatusLine)
    camera_source: object = None
    locator: object = None
    recording: object = None
    sinks: list = field(default_factory=list)
    loop: Pipeline | None = None
    result: RunResult | None = None
    error: BaseException | None = None  # the first error, the one reported
    interrupted: bool = False
    touched: bool = False  # the firmware is being configured: from here on the run can only fail, not be refused
    phase: str = "setup"
    clock: StartupClock = field(default_factory=StartupClock)  # start-up phases, for the start-up line


def _run_live(rig: RigConfig, options, say: Callable[[str], None], clock: StartupClock):
    """The live half of :func:`ballplate.app.balance.balance` (options already validated).

    Exit paths: anything wrong before the motors are touched (calibration, port,
    firmware identity, an output that cannot be opened) raises, exit code 2, and
    nothing is written. From configuring the firmware on, every path ends the
    loggers (a recording closed ``complete`` with why it ended), levels the plate and
    disables the motors, prints the summary and writes the metrics; the first error
    is the one reported, a failure while stopping is added to it, never put in its place.
    """
    from ballplate.pipeline.sinks import abort_all

    run = _connect(rig, options, say, clock)
    try:
        _open_outputs(run, rig, options, say)
        _build_loop(run, rig, options)
        run.clock.mark("loop")
        run.touched = True
        _home_and_run(run, rig, options, say)
    except KeyboardInterrupt:  # during setup or homing: the same safe stop below
        run.interrupted = True
    except BaseException as exc:
        if not run.touched:  # refused before the rig was touched: bad input, nothing written
            abort_all(run.sinks)
            _close_quietly(run, options)
            raise
        run.error = exc
    run.status.done()
    shutdown_error = _end_unstarted(run, _stop_rig(run, say))
    _close_quietly(run, options)
    if run.interrupted:
        say("interrupted: plate levelled, motors disabled" if shutdown_error is None
            else f"interrupted; stopping failed: {shutdown_error}")
    report = _report(options, rig, run.name, run.result, run.session.link, run.session.actuator, shutdown_error,
                     run.camera_source.stats if run.camera_source is not None else None)
    if run.error is not None and not isinstance(run.error, BallplateError):
        raise run.error  # a bug: the rig was stopped and everything written, now let it be seen
    return report


def _connect(rig: RigConfig, options, say: Callable[[str], None], clock: StartupClock) -> _LiveRun:
    """The calibration and trajectory checked, the firmware connected and identified, then the controller.

    The port is taken (locked, opened, the firmware identified) before the controller's design, the
    slow part of the start: a busy or missing port, or no firmware, is refused at once. Nothing moves
    until :func:`_home_and_run`, and the firmware waits in IDLE meanwhile (its watchdog guards RUNNING only).
    """
    choice = require_calibration(rig, options.calibration, options.uncalibrated, options.mapping)
    trajectory = reference_of(options.trajectory, rig)
    cal_meta = calibration_meta(choice.calibration)
    say(f"balance --live: {choice.description}")
    use_fw_blocks = options.pixy2 is None and options.camera is None
    session = RigSession(options.port, rig, baud=options.baud or DEFAULT_BAUD, pixy=use_fw_blocks)
    session.connect(enable=False)
    clock.mark("link")
    try:
        planned, params, _ = options.bounce_plan()  # --bounce: the bounce controller at its apex
        name = planned or rig.controller.name
        controller = make_controller(name, rig, rig.control_period, params)
        make_estimator(rig, controller, options.estimator_params)  # a bad estimator value fails before anything moves
        clock.mark("design")
        return _LiveRun(session, choice, controller, name, trajectory, cal_meta, use_fw_blocks, clock=clock)
    except BaseException:  # the port is given back on any failure, its lock with it
        session.close()
        raise


def _open_outputs(run: _LiveRun, rig: RigConfig, options, say: Callable[[str], None]) -> None:
    """The firmware named, the camera and the loggers opened; on any failure the loggers are discarded."""
    from ballplate.pipeline.sinks import abort_all

    link = run.session.link
    try:
        ident = run.session.identity
        say(f"firmware: protocol {ident.get('protocol_version')}, board {ident.get('board')}, "
            f"state {link.state_name}")
        run.camera_source, run.locator = camera_source_for(link, options, run.use_fw_blocks)
        meta = {"source": f"live {options.port}", "fps": rig.camera.fps, "width_px": rig.camera.width_px,
                "height_px": rig.camera.height_px, "synthetic": False, "rig": rig.to_dict(),
                "mapping": run.choice.to_meta(), "calibration": run.cal_meta}
        run.sinks, run.recording = balance_sinks(options.rerun, options.record, rig, meta)
        run.clock.mark("outputs")
    except BaseException:
        abort_all(run.sinks)  # nothing half-written: the run was refused before it began
        run.sinks = []
        raise


def _build_loop(run: _LiveRun, rig: RigConfig, options) -> None:
    """The one pipeline, on the firmware's actuator and the camera, with the link's health counters."""
    from ballplate.pipeline.health import HealthMonitor

    link = run.session.link
    latency = rig.camera.latency_frames * rig.camera.frame_period
    clock = (lambda: run.camera_source.device_t) if run.use_fw_blocks else None
    health = HealthMonitor(rig, run.choice.image_size, link=link.health_counters, clock=clock,
                           **({"limits": options.health} if options.health is not None else {}))
    run.loop = Pipeline(rig, run.camera_source, run.locator, run.choice.mapper,
                        _estimator(run, rig, options.estimator_params), run.controller, run.session.actuator,
                        run.trajectory, run.sinks, latency_s=latency, mapping_size=run.choice.image_size,
                        health=health)


def _estimator(run: _LiveRun, rig: RigConfig, params: dict | None = None):
    """The loop's filter; where the camera gives the ball's size and the mapping has a camera, the
    height is measured too (the locator's height stage) and the 3-D estimator carries it, as in
    ``balance --sim``. Its plane is the 2-D filter's, bit for bit; the sketch's linear map stays flat.
    No rest-frame size offset: whole-pixel block sizes have none to measure, as in the simulator."""
    from ballplate.control.estimator_3d import with_height
    from ballplate.vision.height import BallHeight

    estimator = make_estimator(rig, run.controller, params)
    mapper, source = run.choice.mapper, run.camera_source
    if hasattr(mapper, "to_plate_3d") and bool(getattr(source, "gives_size", False)):
        run.locator.height = BallHeight(mapper, source)
        estimator = with_height(estimator, rig)
    return estimator


def _home_and_run(run: _LiveRun, rig: RigConfig, options, say: Callable[[str], None]) -> None:
    """Configure and enable the firmware, level the plate, and at once run the loop."""
    session = run.session
    session.enable()
    say("homing: levelling the plate")
    session.level()
    run.clock.mark("homing")
    if run.use_fw_blocks:  # frames that queued up while homing are stale
        with session.link.blocks_cv:
            session.link.blocks.clear()
    say(run.clock.line("running"))
    duration = options.duration_s if options.duration_s else math.inf
    run_meta = {"mode": "live", "port": options.port, "rig": rig.name, "controller": run.name,
                "mapping": run.choice.description}
    run.phase = "run"
    run.result = run.loop.run(duration, meta=run_meta, status=run.status, stop=stop_on_hold(session.link),
                              keep_errors=True)
    run.interrupted = run.result.interrupted
    run.error = run.result.error


def _stop_rig(run: _LiveRun, say: Callable[[str], None]) -> str | None:
    """Level the plate and disable the motors; why that failed, or None."""
    if not run.session.may_be_moving:
        return None
    say("stopping: levelling the plate and disabling the motors")
    error = run.session.stop()
    if error is None:
        return None
    return "interrupted while stopping" if isinstance(error, KeyboardInterrupt) else str(error)


def _end_unstarted(run: _LiveRun, shutdown_error: str | None) -> str | None:
    """A run that never began gets its result, and its loggers are ended with why; the stop note, extended."""
    from ballplate.pipeline.sinks import end_all

    if run.result is not None:
        return shutdown_error
    if run.interrupted:
        stopped = Stop(StopReason.INTERRUPTED, "interrupted before the run began")
    else:
        # the firmware held (its watchdog on a bad line, an ESTOP) before the run could start: the rig stopped it
        reason = StopReason.RIG_STOPPED if isinstance(run.error, RigStoppedError) else StopReason.ERROR
        stopped = Stop(reason, f"{'setup' if run.phase == 'setup' else 'the run'} failed: {run.error}")
    run.result = RunResult(list(run.loop.records) if run.phase == "run" else [], {}, stopped, error=run.error)
    if run.phase == "setup":  # (a run that began has ended its loggers itself, whatever happened)
        for line in end_all(run.sinks, run.result):
            shutdown_error = f"{shutdown_error}; logging: {line}" if shutdown_error else f"logging: {line}"
    return shutdown_error


def _close_quietly(run: _LiveRun, options) -> None:
    """Close the devices and the Rerun stream; nothing here may hide the error being reported."""
    for close in (lambda: run.camera_source is not None and run.camera_source.close(), run.session.close,
                  lambda: close_rerun(options.rerun, run.recording)):
        try:
            close()
        except Exception:  # noqa: BLE001 - already stopping for another reason
            pass


def _report(options, rig, name, result: RunResult, link, actuator, shutdown_error: str | None,
            camera: dict | None = None):
    """The summary lines and the metrics file of a live run, whatever ended it."""
    from ballplate.pipeline.metrics import compute_metrics

    if not result.metrics:
        result.metrics = compute_metrics(result.records, ball_lost=result.stop.reason is StopReason.BALL_LOST)
    if shutdown_error is not None:
        note = f"stopping failed: {shutdown_error}"
        base = result.stop.message if not result.stop.completed else f"the run ended ({result.stop.reason.value})"
        result.stop = Stop(result.stop.reason if not result.stop.completed else StopReason.ERROR,
                           f"{base}; {note}")
    lines = summary_lines(result, rig, name, where="on the rig")
    latency = loop_latency(result)
    if latency:
        lines.append(f"  loop latency, block received -> targets written: median {latency['median_ms']:.2f} ms, "
                     f"p99 {latency['p99_ms']:.2f} ms (frame period {rig.camera.frame_period * 1000:.1f} ms)")
    stats = link.stats.as_dict()
    lines.append("  link: " + ", ".join(f"{k} {v}" for k, v in stats.items()))
    fw = link.status or {}
    act = actuator.counters if actuator is not None else {}
    if act:
        lines.append("  actuator: " + ", ".join(f"{k} {v}" for k, v in act.items())
                     + (f"; firmware refused {fw.get('refused', 0)}, capped {fw.get('capped', 0)}, "
                        f"crc errors {fw.get('crc_errors', 0)}, frame errors {fw.get('frame_errors', 0)}"
                        if fw else ""))
    # a live run knows the ball only by its estimate (sim-rig --metrics judges it on the simulated truth)
    metrics = {"controller": name, "rig": rig.name, "mode": "live", "source": "estimate",
               "stopped": result.stop.reason.value,
               "message": result.message, **result.metrics, "link": stats, "actuator": act,
               "firmware": {k: fw.get(k) for k in ("state", "rx_frames", "crc_errors", "frame_errors", "clamps",
                                                   "refused", "capped")} if fw else None,
               "camera": camera, "loop_latency": latency,
               "shutdown": "ok" if shutdown_error is None else shutdown_error}
    return finish_run(options, result, lines, metrics)
