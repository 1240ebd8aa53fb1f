"""``ballplate balance``: the closed loop, on the simulated rig (default) or the live rig."""

from __future__ import annotations

import argparse
import math

from ballplate.app.balance import BalanceOptions
from ballplate.core.errors import BallplateError
from ballplate.core.settings import add_flags, declared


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


def parse_params(items: list[str] | None, flag: str = "--param") -> dict:
    """``KEY=VALUE`` items as a dict (values stay strings; the controller checks them)."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise BallplateError(f"{flag} {item!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


def parse_start_mm(text: str) -> tuple[float, ...]:
    """``X,Y`` on the plate or ``X,Y,Z`` with Z the height above it, in mm."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in (2, 3):
        raise BallplateError(f"--start-mm {text!r}: expected X,Y or X,Y,Z in mm, e.g. 100,0 or 0,0,80")
    if not all(math.isfinite(v) for v in values):
        raise BallplateError(f"--start-mm {text!r}: must be finite")
    return values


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
                                   "-> safety -> kinematics -> steppers. A flag of the other mode is an error.")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--sim", action="store_true", help="the simulated rig (the default)")
    mode.add_argument("--live", action="store_true", help="the real rig through the firmware link")
    add_flags(p, BalanceOptions, groups={"sim": "simulated rig (--sim)", "live": "live rig (--live)"})
    p.add_argument("--no-progress", action="store_true", help="no progress bar, even on a terminal")
    add_rerun_flags(p)
    p.set_defaults(func=run)


def _progress(args) -> bool:
    import sys

    if args.progress and args.no_progress:
        raise BallplateError("--progress and --no-progress: choose one")
    return args.progress or (not args.no_progress and sys.stderr.isatty())


# the options whose flag text the command line parses (a flag not given arrives as None)
PARSE = {"params": parse_params,
         "estimator_params": lambda items: parse_params(items, "--estimator-param"),
         "start_mm": lambda text: None if text is None else parse_start_mm(text),
         "pushes": lambda items: [parse_push(p) for p in items or []]}


def options_from(args) -> BalanceOptions:
    """The flags as :class:`ballplate.app.balance.BalanceOptions` (unset flags stay None)."""
    from ballplate.pipeline.rerun_stream import RerunOptions

    values = {}
    for f, s in declared(BalanceOptions):
        if s.flag is None:
            continue
        raw = getattr(args, f.name)
        values[f.name] = PARSE[f.name](raw) if f.name in PARSE else raw
    values["progress"] = _progress(args)
    return BalanceOptions(
        rig=args.rig, mode="live" if args.live else "sim", **values,
        rerun=RerunOptions(save=args.save, spawn=args.spawn, connect=args.connect, url=args.url,
                           serve=args.serve, stdout=args.stdout, headless=args.headless))


def run(args) -> int:
    from ballplate.app.balance import balance

    import sys

    # with --stdout the recording is standard output: the text goes to stderr
    out = sys.stderr if args.stdout else sys.stdout
    report = balance(options_from(args), say=lambda text: print(text, file=out))
    for line in report.lines:
        print(line, file=out)
    return report.exit_code
