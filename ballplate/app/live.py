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

import contextlib
import math
import signal
import sys
import threading
import time
from typing import Callable

from ballplate.app.outputs import balance_sinks, build_trajectory, close_rerun, finish_run, summary_lines
from ballplate.calibration.mapper_choice import require_calibration
from ballplate.control.registry import make_controller, make_estimator
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import RunResult, Stop, StopReason
from ballplate.vision.locate import BallLocator

DEFAULT_BAUD = 115200
DEFAULT_PIXY2_BAUD = 19200


class StatusLine:
    """A live one-line status on stderr, at most 8 times a second."""

    def __init__(self, stream=sys.stderr):
        self.stream = stream
        self.enabled = hasattr(stream, "isatty") and stream.isatty()
        self.last = 0.0
        self.frames = 0
        self.detected = 0

    def __call__(self, rec) -> None:
        self.frames += 1
        self.detected += rec.measured
        now = time.monotonic()
        if not self.enabled or now - self.last < 0.125:
            return
        self.last = now
        tilt = math.degrees(math.hypot(rec.tilt.roll, rec.tilt.pitch))
        self.stream.write(
            f"\r t {rec.t_cmd:7.2f} s  ball ({rec.est.x * 1000:7.1f}, {rec.est.y * 1000:7.1f}) mm  "
            f"ref ({rec.ref.x * 1000:6.1f}, {rec.ref.y * 1000:6.1f})  tilt {tilt:4.1f} deg  "
            f"seen {100.0 * self.detected / self.frames:5.1f}%  ")
        self.stream.flush()

    def done(self) -> None:
        if not self.enabled:
            return
        self.stream.write("\n")
        self.stream.flush()


def loop_latency(result) -> dict | None:
    """Host latency per frame, from taking the block off the link to writing the targets.

    That is the loop's whole step: locate, mapping, estimator, controller, safety,
    IK and the serial write of SET_TARGETS.
    """
    import numpy as np

    steps = np.array([r.step_s for r in result.records if r.updated]) if result else np.array([])
    if steps.size == 0:
        return None
    return {"median_ms": float(np.median(steps) * 1000.0), "p99_ms": float(np.percentile(steps, 99) * 1000.0),
            "frames": int(steps.size)}


def _camera_source(link, options, use_fw_blocks: bool):
    """Where the ball is seen, and the locator for it."""
    if use_fw_blocks:
        from ballplate.link.devices import FirmwareBlockSource

        return FirmwareBlockSource(link).open(), BallLocator()
    if options.pixy2 is not None:
        from ballplate.sources.open import make_pixy2_source

        return make_pixy2_source(options.pixy2, options.pixy2_baud or DEFAULT_PIXY2_BAUD, 1).open(), BallLocator()
    from ballplate.sources.video import CameraSource
    from ballplate.vision.signatures import parse_signature
    from ballplate.vision.tracker import BallTracker

    return CameraSource(options.camera).open(), BallLocator(BallTracker(parse_signature(None)))


def _calibration_meta(choice) -> dict | None:
    """The calibration in force, for the dataset's meta.json: its file and its content."""
    if choice.calibration is None:
        return None
    from ballplate.calibration.calibfile import read_calibration

    return {"path": str(choice.calibration), **read_calibration(choice.calibration).to_dict()}


@contextlib.contextmanager
def _sigterm_as_ctrl_c():
    """A SIGTERM raises KeyboardInterrupt("SIGTERM"), so it takes Ctrl-C's path: plate levelled, motors
    disabled, loggers ended. Python's default would end the process with the plate where it was, and
    the firmware's watchdog would then hold it there, tilted, with the motors energised."""
    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_live(rig: RigConfig, options, say: Callable[[str], None]):
    """:func:`_run_live`, with a SIGTERM taken as Ctrl-C."""
    with _sigterm_as_ctrl_c():
        return _run_live(rig, options, say)


def _run_live(rig: RigConfig, options, say: Callable[[str], None]):
    """The live half of :func:`ballplate.app.balance.balance` (options already validated).

    Exit paths: anything wrong before the motors are touched (calibration, port,
    firmware identity, an output that cannot be opened) raises, exit code 2, and
    nothing is written. From configuring the firmware on, every path ends the
    loggers (a recording closed ``complete`` with why it ended), levels the plate and
    disables the motors, prints the summary and writes the metrics; the first error
    is the one reported, a failure while stopping is added to it, never put in its place.
    """
    from ballplate.link import protocol_table as T
    from ballplate.link.devices import FirmwareActuator
    from ballplate.link.link import FirmwareLink
    from ballplate.pipeline.health import HealthMonitor
    from ballplate.pipeline.sinks import abort_all, end_all

    choice = require_calibration(rig, options.calibration, options.uncalibrated, options.mapping)
    name = options.controller or rig.controller.name
    controller = make_controller(name, rig, rig.control_period, options.params)
    trajectory = build_trajectory(options.trajectory, rig)
    cal_meta = _calibration_meta(choice)
    say(f"balance --live: {choice.description}")

    link = FirmwareLink(options.port, options.baud or DEFAULT_BAUD).open()
    use_fw_blocks = options.pixy2 is None and options.camera is None
    actuator = None
    camera_source = None
    recording = None
    sinks: list = []
    status = StatusLine()
    result: RunResult | None = None
    error: BaseException | None = None  # the first error, the one reported
    interrupted = False
    touched = False  # the firmware is being configured: from here on the run can only fail, not be refused
    phase = "setup"
    try:
        try:
            actuator = FirmwareActuator(link, rig, pixy=use_fw_blocks)
            actuator.check_identity()
            ident = link.identity or {}
            say(f"firmware: protocol {ident.get('protocol_version')}, board {ident.get('board')}, "
                f"state {link.state_name}")
            camera_source, locator = _camera_source(link, options, use_fw_blocks)
            meta = {"source": f"live {options.port}", "fps": rig.camera.fps, "width_px": rig.camera.width_px,
                    "height_px": rig.camera.height_px, "synthetic": False, "rig": rig.to_dict(),
                    "mapping": choice.to_meta(), "calibration": cal_meta}
            sinks, recording = balance_sinks(options.rerun, options.record, rig, meta)
        except BaseException:
            abort_all(sinks)  # nothing half-written: the run was refused before it began
            sinks = []
            raise
        latency = rig.camera.latency_frames * rig.camera.frame_period
        clock = (lambda: camera_source.device_t) if use_fw_blocks else None
        health = HealthMonitor(rig, choice.image_size, link=link.health_counters, clock=clock,
                               **({"limits": options.health} if options.health is not None else {}))
        loop = Pipeline(rig, camera_source, locator, choice.mapper, make_estimator(rig, controller), controller,
                        actuator, trajectory, sinks, latency_s=latency, mapping_size=choice.image_size,
                        health=health)
        touched = True
        actuator.open()
        say("homing: levelling the plate")
        actuator.level()
        if use_fw_blocks:  # frames that queued up while homing are stale
            with link.blocks_cv:
                link.blocks.clear()
        duration = options.duration_s if options.duration_s else math.inf
        run_meta = {"mode": "live", "port": options.port, "rig": rig.name, "controller": name,
                    "mapping": choice.description}
        hold = T.BY_STATE_NAME["HOLD"]

        def stop(rec, obs):
            if link.state == hold:
                return Stop(StopReason.RIG_STOPPED,
                            "firmware entered HOLD (its watchdog saw nothing valid for 250 ms); plate levelled")
            return None

        phase = "run"
        result = loop.run(duration, meta=run_meta, status=status, stop=stop, keep_errors=True)
        interrupted = result.interrupted
        error = result.error
    except KeyboardInterrupt:  # during setup or homing: the same safe stop below
        interrupted = True
    except BaseException as exc:
        if not touched:  # refused before the rig was touched: bad input, nothing written
            abort_all(sinks)
            _close_quietly(camera_source, actuator, link, options, recording)
            raise
        error = exc
    status.done()
    # stop the rig: level the plate, disable the motors; a failure here is added, never replaces
    shutdown_error = None
    try:
        if actuator is not None and link.connected:
            say("stopping: levelling the plate and disabling the motors")
            actuator.shutdown()
    except Exception as exc:  # noqa: BLE001 - reported beside the first error
        shutdown_error = str(exc)
    except KeyboardInterrupt:
        shutdown_error = "interrupted while stopping"
    if result is None:  # the run never began: end the loggers with why
        if interrupted:
            stopped = Stop(StopReason.INTERRUPTED, "interrupted before the run began")
        else:
            stopped = Stop(StopReason.ERROR, f"{'setup' if phase == 'setup' else 'the run'} failed: {error}")
        result = RunResult(list(loop.records) if phase == "run" else [], {}, stopped, error=error)
        if phase == "setup":  # (a run that began has ended its loggers itself, whatever happened)
            for line in end_all(sinks, result):
                shutdown_error = f"{shutdown_error}; logging: {line}" if shutdown_error else f"logging: {line}"
    _close_quietly(camera_source, actuator, link, options, recording)
    if interrupted:
        say("interrupted: plate levelled, motors disabled" if shutdown_error is None
            else f"interrupted; stopping failed: {shutdown_error}")
    camera = camera_source.stats if camera_source is not None and hasattr(camera_source, "stats") else None
    report = _report(options, rig, name, result, link, actuator, shutdown_error, camera)
    if error is not None and not isinstance(error, BallplateError):
        raise error  # a bug: the rig was stopped and everything written, now let it be seen
    return report


def _close_quietly(camera_source, actuator, link, options, recording) -> None:
    """Close the devices and the Rerun stream; nothing here may hide the error being reported."""
    for close in (lambda: camera_source is not None and camera_source.close(),
                  lambda: actuator is not None and actuator.close(), link.close,
                  lambda: close_rerun(options.rerun, recording)):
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
    metrics = {"controller": name, "rig": rig.name, "mode": "live", "stopped": result.stop.reason.value,
               "message": result.message, **result.metrics, "link": stats, "actuator": act,
               "firmware": {k: fw.get(k) for k in ("state", "rx_frames", "crc_errors", "frame_errors", "clamps",
                                                   "refused", "capped")} if fw else None,
               "camera": camera, "loop_latency": latency,
               "shutdown": "ok" if shutdown_error is None else shutdown_error}
    return finish_run(options, result, lines, metrics)
