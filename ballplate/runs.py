"""What ``balance`` does once its flags are parsed: set up sinks, run, print, write metrics.

Kept apart from the command module so that its imports (numpy, rerun) load
only when a run starts.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

from .config import RigConfig
from .errors import BallplateError


def check_writable(path: str | Path, flag: str) -> Path:
    """Fail before a run, not after it, when an output cannot be written where asked."""
    path = Path(path)
    if path.is_dir():
        raise BallplateError(f"{flag} {path}: is a directory; give a file name")
    parent = path.parent
    for p in [parent, *parent.parents]:
        if p.exists():
            if not p.is_dir():
                raise BallplateError(f"{flag} {path}: {p} is not a directory")
            if not os.access(p, os.W_OK):
                raise BallplateError(f"{flag} {path}: {p} is not writable")
            break
    return path


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) via a temp file beside ``path`` and a rename; a failure is one line."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise BallplateError(f"{path}: cannot write: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise BallplateError(f"{path}: cannot write: {exc.strerror}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=2) + "\n")


def rerun_wanted(args) -> bool:
    return bool(args.save or args.spawn or args.connect or args.serve or args.stdout or args.url)


def open_rerun(args, application_id: str = "ballplate", blueprint=None):
    """A recording stream for the Rerun flags, or None when none was given."""
    if not rerun_wanted(args):
        return None
    import argparse

    import rerun as rr

    if args.save:
        if Path(args.save).suffix != ".rrd":
            raise BallplateError(f"--save {args.save}: expected a .rrd file name")
        check_writable(args.save, "--save")
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)
    # a viewer opens only on --spawn (rr.script_setup would spawn one by default), never with --headless
    ns = argparse.Namespace(headless=args.headless or not args.spawn, connect=args.connect,
                            serve=args.serve, url=args.url, save=args.save, stdout=args.stdout)
    if blueprint is None:
        from .viz import balance_blueprint

        blueprint = balance_blueprint()
    return rr.script_setup(ns, application_id, default_blueprint=blueprint)


def close_rerun(args, recording) -> None:
    if recording is None:
        return
    import argparse

    import rerun as rr

    ns = argparse.Namespace(headless=True, connect=args.connect, serve=args.serve, url=args.url,
                            save=args.save, stdout=args.stdout)
    recording.flush()
    rr.script_teardown(ns)


def make_sinks(args, rig: RigConfig, source: str):
    """The loop's loggers for ``--save``/``--spawn``/... and ``--record``, each on its own thread."""
    from .loop import ThreadedSink

    sinks = []
    recording = open_rerun(args)
    if recording is not None:
        from .viz import RerunSink

        sinks.append(ThreadedSink(RerunSink(rig, recording)))
    if args.record:
        from .recording_sink import DatasetSink

        sinks.append(ThreadedSink(DatasetSink(args.record, rig, source=source)))
    return sinks, recording


def fmt(value, unit: str = "", digits: int = 2) -> str:
    if value is None:
        return "never"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value:.{digits}f}{unit}"


def summary_lines(result, rig: RigConfig, controller: str) -> list[str]:
    m = result.metrics
    moving = m.get("reference") == "moving"
    lines = [
        f"controller {controller} on rig '{rig.name}': {m['frames']} frames, {m['duration_s']:.2f} s simulated",
        f"  settling_time_s {fmt(m['settling_time_s']) if not moving else 'n/a'}   "
        f"overshoot_pct {fmt(m['overshoot_pct']) if not moving else 'n/a'}   "
        f"rms_error_mm {fmt(m['rms_error_mm'])}   max_tilt_deg {fmt(m['max_tilt_deg'])}   "
        f"ball_lost {fmt(m['ball_lost'])}",
        f"  detection_rate {fmt(m['detection_rate'] * 100 if m['detection_rate'] is not None else None, '%', 1)}"
        f"   initial_error_mm {fmt(m.get('initial_error_mm'), '', 1)}",
    ]
    if result.message:
        lines.append(f"  ended early: {result.message}")
    return lines


def build_trajectory(spec: str | None, rig: RigConfig):
    if spec is None:
        return None
    if not spec.strip():
        raise BallplateError("--trajectory: empty spec (see the README for circle:R_MM:PERIOD_S and the others)")
    from .control.trajectories import parse_trajectory

    return parse_trajectory(spec, rig)


def run_sim_command(rig: RigConfig, args) -> int:
    from .commands.balance import DEMO_DURATION_S, parse_params, parse_push, parse_xy_mm
    from .loop import run_sim

    params = parse_params(args.param)
    start = parse_xy_mm(args.start_mm, "--start-mm")
    if math.hypot(*start) >= rig.geometry.plate_radius:
        raise BallplateError(f"--start-mm {args.start_mm}: outside the plate (radius {rig.geometry.plate_radius_mm} mm)")
    pushes = [parse_push(p) for p in args.push or []]
    trajectory = build_trajectory(args.trajectory, rig)
    duration = args.duration if args.duration is not None else DEMO_DURATION_S
    if args.metrics:
        check_writable(args.metrics, "--metrics")
    if args.calibration:
        raise BallplateError("--calibration applies to --live and track; the simulated rig uses its own camera model")
    name = args.controller if args.controller is not None else rig.controller.name
    # fail on a bad controller or parameter before any file is opened
    from .control.registry import make_controller

    make_controller(name, rig, rig.control_period, params)

    sinks, recording = make_sinks(args, rig, "sim")
    try:
        result = run_sim(rig, name, params, duration=duration, start_xy=start, seed=args.seed,
                         trajectory=trajectory, pushes=pushes, mapping=args.mapping, sinks=sinks,
                         progress=args.progress, randomize=args.randomize, camera=args.sim_camera)
    finally:
        close_rerun(args, recording)
    for line in summary_lines(result, rig, name):
        print(line)
    if args.save:
        print(f"  rerun recording: {args.save}")
    if args.metrics:
        write_json_atomic(args.metrics, {"controller": name, "rig": rig.name, "seed": args.seed,
                                         "message": result.message, **result.metrics})
        print(f"  metrics: {args.metrics}")
    return 0 if result.ok else 1


def run_live(rig: RigConfig, args) -> int:
    from .live import run_live_command

    return run_live_command(rig, args)
