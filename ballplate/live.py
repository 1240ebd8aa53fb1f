"""``balance --live``: the same loop against the real rig (or ``ballplate sim-rig``).

Connects and identifies the firmware, opens the camera and the loggers, then
configures its limits and home, enables the motors, levels the plate and at once
runs (nothing slow may sit between enabling and the first target: the
firmware's 250 ms watchdog would hold the plate), and runs :class:`ballplate.loop.BalanceLoop` on blocks forwarded by
the firmware (or a Pixy2 on its own port, or an OpenCV camera with the
tracker). Without a calibration it refuses to start unless ``--uncalibrated``
is given. Ctrl-C levels the plate and de-energises the motors before exiting.
"""

from __future__ import annotations

import math
import sys
import time

from .config import RigConfig
from .errors import BallplateError, CalibrationError, DeviceError
from .observation import Observation, locate_ball


class RebasedSource:
    """Host-clock observations re-timed to the run: t = 0 at the first frame.

    ``latency`` (s) is subtracted from the receive time to give the capture
    time the estimator predicts forward from.
    """

    def __init__(self, inner, latency: float, tracker=None):
        self.inner = inner
        self.latency = latency
        self.tracker = tracker
        self.t0: float | None = None

    def read(self) -> Observation | None:
        obs = self.inner.read()
        if obs is None:
            return None
        obs = locate_ball(obs, self.tracker)
        received = obs.received_t if obs.received_t is not None else obs.t
        if self.t0 is None:
            self.t0 = received
        obs.received_t = received - self.t0
        obs.t = obs.received_t - self.latency
        return obs


def choose_mapper(rig: RigConfig, args):
    """The calibrated mapping, or the paper's linear one only when --uncalibrated says so."""
    from .calibration.calibfile import default_path, load_calibration
    from .calibration.mapping import PaperLinearMapper
    from .loop import make_mapper

    if args.calibration:
        return make_mapper(rig, calibration=load_calibration(args.calibration, rig)), \
            f"calibration {args.calibration}"
    path = default_path()
    if path.exists():
        return make_mapper(rig, calibration=load_calibration(path, rig)), f"calibration {path}"
    if args.uncalibrated:
        return PaperLinearMapper(rig), "UNCALIBRATED: the paper's linear pixel->mm mapping"
    raise CalibrationError(
        f"no calibration (looked for {path}): run `ballplate calibrate --board SPEC --images DIR` "
        "or `ballplate calibrate --points`, pass --calibration FILE, or --uncalibrated to use the "
        "paper's linear mapping")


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
        self.detected += rec.detected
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

    That is the loop's whole step: mapping, estimator, controller, safety, IK and the
    serial write of SET_TARGETS.
    """
    import numpy as np

    steps = np.array([r.step_s for r in result.records if r.updated]) if result else np.array([])
    if steps.size == 0:
        return None
    return {"median_ms": float(np.median(steps) * 1000.0), "p99_ms": float(np.percentile(steps, 99) * 1000.0),
            "frames": int(steps.size)}


def run_live_command(rig: RigConfig, args) -> int:
    from .commands.balance import parse_params
    from .control.registry import make_controller
    from .link.devices import FirmwareActuator, FirmwareBlockSource
    from .link import protocol_table as T
    from .link.link import FirmwareLink
    from .loop import BalanceLoop, make_estimator
    from .runs import build_trajectory, close_rerun, make_sinks, summary_lines, write_json_atomic

    if not args.port:
        raise DeviceError("--live needs --port PORT: the firmware's serial port (`ballplate ports` "
                          "lists them) or the path `ballplate sim-rig` printed")
    if args.push or args.randomize:
        raise BallplateError("--push and --randomize apply to --sim only")
    mapper, mapping_note = choose_mapper(rig, args)
    name = args.controller or rig.controller.name
    params = parse_params(args.param)
    controller = make_controller(name, rig, rig.control_period, params)
    trajectory = build_trajectory(args.trajectory, rig)
    print(f"balance --live: {mapping_note}")

    link = FirmwareLink(args.port, args.baud).open()
    use_fw_blocks = args.pixy2 is None and args.camera is None
    actuator = FirmwareActuator(link, rig, pixy=use_fw_blocks)
    camera_source = None
    recording = None
    status = StatusLine()
    result = None
    interrupted = False
    try:
        ident = link.identity or {}
        print(f"firmware: protocol {ident.get('protocol_version')}, board {ident.get('board')}, "
              f"state {link.state_name}")
        latency = rig.camera.latency_frames * rig.camera.frame_period
        tracker = None
        if use_fw_blocks:
            inner = FirmwareBlockSource(link).open()
        elif args.pixy2 is not None:
            from .vision.pixy2_source import make_pixy2_source

            inner = make_pixy2_source(args.pixy2, args.pixy2_baud, 1)
            inner.open()
        else:
            from .vision.signatures import parse_signature
            from .vision.sources import CameraSource
            from .vision.tracker import BallTracker

            inner = CameraSource(args.camera).open()
            tracker = BallTracker(parse_signature(None))
        camera_source = inner
        source = RebasedSource(inner, latency, tracker)
        sinks, recording = make_sinks(args, rig, "live")
        loop = BalanceLoop(rig, source, mapper, make_estimator(rig, controller), controller, actuator,
                           trajectory, sinks)
        actuator.open()
        print("homing: levelling the plate")
        actuator.level()
        if use_fw_blocks:  # frames that queued up while homing are stale
            with link.blocks_cv:
                link.blocks.clear()
        duration = args.duration if args.duration else math.inf
        meta = {"mode": "live", "port": args.port, "rig": rig.name, "controller": name,
                "mapping": mapping_note}
        hold = T.BY_STATE_NAME["HOLD"]

        def stop(rec, obs):
            if link.state == hold:
                return "firmware entered HOLD (its watchdog saw no command for 250 ms); plate levelled"
            return None

        result = loop.run(duration, meta=meta, status=status, stop=stop)
    except KeyboardInterrupt:  # during setup, homing or the run: the same safe stop below
        interrupted = True
    finally:
        status.done()
        try:
            if link.connected:
                print("stopping: levelling the plate and disabling the motors")
                actuator.shutdown()
        finally:
            if camera_source is not None:
                camera_source.close()
            actuator.close()
            link.close()
            close_rerun(args, recording)
    if interrupted:
        print("interrupted: plate levelled, motors disabled")
        return 130
    for line in summary_lines(result, rig, name):
        print(line.replace("simulated", "on the rig"))
    latency = loop_latency(result)
    if latency:
        print(f"  loop latency, block received -> targets written: median {latency['median_ms']:.2f} ms, "
              f"p99 {latency['p99_ms']:.2f} ms (frame period {rig.camera.frame_period * 1000:.1f} ms)")
    stats = link.stats.as_dict()
    print("  link: " + ", ".join(f"{k} {v}" for k, v in stats.items()))
    if args.metrics:
        write_json_atomic(args.metrics, {"controller": name, "rig": rig.name, "mode": "live",
                                         "message": result.message, **result.metrics, "link": stats,
                                         "loop_latency": latency})
        print(f"  metrics: {args.metrics}")
    return 0 if result.ok else 1
