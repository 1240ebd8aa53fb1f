"""``ballplate balance``: the closed loop, on the simulated rig (default) or the live rig."""

from __future__ import annotations

import argparse
import math

from ..errors import BallplateError

DEMO_DURATION_S = 6.0
MAX_DURATION_S = 24 * 3600.0  # a day; leave --duration out on --live to run until Ctrl-C


def add_rerun_flags(p: argparse.ArgumentParser) -> None:
    """Rerun's usual script flags (as ``rr.script_add_args``), declared here so --help stays fast."""
    g = p.add_argument_group("Rerun")
    g.add_argument("--save", metavar="FILE.rrd", help="save the Rerun recording to this file")
    g.add_argument("--spawn", action="store_true", help="spawn a Rerun viewer and stream to it")
    g.add_argument("--connect", action="store_true", help="stream to a running Rerun viewer")
    g.add_argument("--url", help="with --connect: the viewer's URL")
    g.add_argument("--serve", action="store_true", help="host a web viewer")
    g.add_argument("--stdout", action="store_true", help="write the recording to standard output")
    g.add_argument("--headless", action="store_true", help="never open a GUI")


def parse_params(items: list[str] | None) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise BallplateError(f"--param {item!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


def parse_xy_mm(text: str, flag: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise BallplateError(f"{flag} {text!r}: expected X,Y in mm, e.g. 100,0") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise BallplateError(f"{flag} {text!r}: must be finite")
    return x / 1000.0, y / 1000.0


def parse_push(text: str) -> tuple[float, float, float]:
    """``T:VX,VY`` in s and m/s."""
    try:
        t, v = text.split(":")
        vx, vy = (float(a) for a in v.split(","))
        t = float(t)
    except ValueError:
        raise BallplateError(f"--push {text!r}: expected T_S:VX_M_S,VY_M_S, e.g. 3:0.3,0") from None
    if not (math.isfinite(t) and t >= 0):
        raise BallplateError(f"--push {text!r}: the time must be a finite number of seconds >= 0")
    if not (math.isfinite(vx) and math.isfinite(vy) and math.hypot(vx, vy) <= 5.0):
        raise BallplateError(f"--push {text!r}: the velocity must be finite and at most 5 m/s")
    return t, vx, vy


def register(sub, common) -> None:
    p = sub.add_parser("balance", parents=[common], help="balance the ball (simulated rig by default)",
                       description="Run the closed loop: camera -> mapping -> estimator -> controller "
                                   "-> safety -> kinematics -> steppers.")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--sim", action="store_true", help="the simulated rig (the default)")
    mode.add_argument("--live", action="store_true", help="the real rig through the firmware link")
    p.add_argument("--controller", help="controller name (default: the rig's [controller] name)")
    p.add_argument("--param", action="append", metavar="KEY=VALUE", help="controller parameter (repeatable)")
    p.add_argument("--trajectory", metavar="SPEC", help="reference, e.g. circle:80:4 (see README)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help=f"run length in s (default {DEMO_DURATION_S:g})")
    p.add_argument("--start-mm", default="100,0", metavar="X,Y", help="sim: ball starts here at rest")
    p.add_argument("--push", action="append", metavar="T:VX,VY", help="sim: kick the ball (m/s) at T s")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--randomize", action="store_true", help="sim: randomise the plant's parameters")
    p.add_argument("--sim-camera", choices=("pixy2", "opencv"), default="pixy2",
                   help="sim: the Pixy2 block model (default) or rendered frames through the OpenCV "
                        "tracker (the whole perception path; about 100 ms per frame)")
    p.add_argument("--mapping", choices=("camera", "paper-linear"), default="camera",
                   help="pixel->plate mapping without a calibration file (default: camera)")
    p.add_argument("--calibration", metavar="FILE", help="calibration file for the pixel->plate mapping")
    p.add_argument("--metrics", metavar="FILE.json", help="write the run metrics as JSON")
    p.add_argument("--record", metavar="DIR", help="record the run as a dataset")
    p.add_argument("--progress", action="store_true", help="show a progress bar")
    live = p.add_argument_group("live rig")
    live.add_argument("--port", help="firmware serial port (or the path sim-rig printed)")
    live.add_argument("--baud", type=int, default=115200)
    live.add_argument("--pixy2", metavar="PORT", help="read blocks from a Pixy2 on this port (or 'usb') instead")
    live.add_argument("--pixy2-baud", type=int, default=19200, help="the Pixy2 UART rate (its default: 19200)")
    live.add_argument("--camera", type=int, metavar="N", help="use OpenCV camera N with the tracker")
    live.add_argument("--uncalibrated", action="store_true",
                      help="allow running without a calibration (paper's linear mapping)")
    add_rerun_flags(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import runs
    from ..config import load_rig

    rig = load_rig(args.rig)
    if args.duration is not None and not (math.isfinite(args.duration) and 0 < args.duration <= MAX_DURATION_S):
        raise BallplateError(f"--duration {args.duration}: must be a positive number of seconds, "
                             f"at most {MAX_DURATION_S:g}")
    if args.live:
        return runs.run_live(rig, args)
    return runs.run_sim_command(rig, args)
