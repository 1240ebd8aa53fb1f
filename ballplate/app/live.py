"""``balance --live``: the same loop against the real rig (or ``ballplate sim-rig``).

Connects and identifies the firmware, opens the camera and the loggers, then
configures its limits and home, enables the motors, levels the plate and at
once runs (nothing slow may sit between enabling and the first target: the
firmware's 250 ms watchdog would hold the plate) the one
:class:`~ballplate.pipeline.loop.Pipeline` on blocks forwarded by the firmware
(or a Pixy2 on its own port, or an OpenCV camera with the tracker). Without a
calibration it refuses to start unless ``uncalibrated`` is set. Ctrl-C levels
the plate and de-energises the motors before the summary.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Callable

from ballplate.app.outputs import BalanceReport, balance_sinks, build_trajectory, close_rerun, finish_run, summary_lines
from ballplate.calibration.mapper_choice import require_calibration
from ballplate.control.registry import make_controller, make_estimator
from ballplate.core.config import RigConfig
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import RunResult, Stop, StopReason, exit_code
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


def run_live(rig: RigConfig, options, say: Callable[[str], None]):
    """The live half of :func:`ballplate.app.balance.balance` (options already validated)."""
    from ballplate.link import protocol_table as T
    from ballplate.link.devices import FirmwareActuator
    from ballplate.link.link import FirmwareLink

    choice = require_calibration(rig, options.calibration, options.uncalibrated, options.mapping)
    name = options.controller or rig.controller.name
    controller = make_controller(name, rig, rig.control_period, options.params)
    trajectory = build_trajectory(options.trajectory, rig)
    say(f"balance --live: {choice.description}")

    link = FirmwareLink(options.port, options.baud or DEFAULT_BAUD).open()
    use_fw_blocks = options.pixy2 is None and options.camera is None
    actuator = FirmwareActuator(link, rig, pixy=use_fw_blocks)
    camera_source = None
    recording = None
    status = StatusLine()
    result = None
    interrupted = False
    try:
        ident = link.identity or {}
        say(f"firmware: protocol {ident.get('protocol_version')}, board {ident.get('board')}, "
            f"state {link.state_name}")
        camera_source, locator = _camera_source(link, options, use_fw_blocks)
        meta = {"source": f"live {options.port}", "fps": rig.camera.fps, "width_px": rig.camera.width_px,
                "height_px": rig.camera.height_px, "synthetic": False, "rig": rig.to_dict(),
                "mapping": choice.to_meta(),
                "calibration": str(choice.calibration) if choice.calibration else None}
        sinks, recording = balance_sinks(options.rerun, options.record, rig, meta)
        latency = rig.camera.latency_frames * rig.camera.frame_period
        loop = Pipeline(rig, camera_source, locator, choice.mapper, make_estimator(rig, controller), controller,
                        actuator, trajectory, sinks, latency_s=latency, mapping_size=choice.image_size)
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
                            "firmware entered HOLD (its watchdog saw no command for 250 ms); plate levelled")
            return None

        result = loop.run(duration, meta=run_meta, status=status, stop=stop)
        interrupted = result.interrupted
    except KeyboardInterrupt:  # during setup or homing: the same safe stop below
        interrupted = True
    finally:
        status.done()
        try:
            if link.connected:
                say("stopping: levelling the plate and disabling the motors")
                actuator.shutdown()
        finally:
            if camera_source is not None:
                camera_source.close()
            actuator.close()
            link.close()
            close_rerun(options.rerun, recording)
    if interrupted:
        say("interrupted: plate levelled, motors disabled")
    if result is None:  # interrupted before the run began
        result = RunResult([], {}, Stop(StopReason.INTERRUPTED, "interrupted before the run began"))
        return BalanceReport(result, [], {}, exit_code(result.stop))
    lines = summary_lines(result, rig, name, where="on the rig")
    latency = loop_latency(result)
    if latency:
        lines.append(f"  loop latency, block received -> targets written: median {latency['median_ms']:.2f} ms, "
                     f"p99 {latency['p99_ms']:.2f} ms (frame period {rig.camera.frame_period * 1000:.1f} ms)")
    stats = link.stats.as_dict()
    lines.append("  link: " + ", ".join(f"{k} {v}" for k, v in stats.items()))
    metrics = {"controller": name, "rig": rig.name, "mode": "live", "stopped": result.stop.reason.value,
               "message": result.message, **result.metrics, "link": stats, "loop_latency": latency}
    return finish_run(options, result, lines, metrics)
