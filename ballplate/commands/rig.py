"""``ballplate rig check|jog|level|identify``: bring a newly built rig up on the firmware link
(docs/guides/bring-up.md, docs/guides/identify.md)."""

from __future__ import annotations


def _link_flags(p) -> None:
    p.add_argument("--port", required=True, metavar="PATH", help="the firmware's serial port (or sim-rig's pty)")
    p.add_argument("--baud", type=int, default=115200)
    p.add_argument("--identify-timeout", type=float, default=8.0, metavar="S")


def register(sub, common) -> None:
    p = sub.add_parser("rig", help="bring a new rig up: check the wiring, jog a motor, level the plate")
    rsub = p.add_subparsers(dest="rig_command", metavar="SUBCOMMAND", parser_class=type(p))
    rsub.required = True

    c = rsub.add_parser("check", parents=[common], help="firmware, limits, Pixy2, ball, each motor's wiring")
    _link_flags(c)
    c.add_argument("--jog-deg", type=float, default=4.0, help="motor degrees each motor is jogged (default 4)")
    c.add_argument("--phase", type=float, default=0.4, metavar="S", help="seconds per jog direction (default 0.4)")
    c.add_argument("--calibration", metavar="FILE", help="pixel->plate calibration (default: the nominal camera)")
    c.add_argument("--json", action="store_true", help="print the results as JSON")
    c.set_defaults(func=run_check)

    j = rsub.add_parser("jog", parents=[common], help="move one motor from home and hold it")
    _link_flags(j)
    j.add_argument("--motor", required=True, choices=["A", "B", "C"])
    j.add_argument("--deg", type=float, required=True, help="motor degrees (positive: the arm rises)")
    j.add_argument("--hold", type=float, default=2.0, metavar="S", help="seconds to hold it (default 2)")
    j.set_defaults(func=run_jog)

    lv = rsub.add_parser("level", parents=[common],
                         help="tilt the plate until it is level, save the offsets into the rig file")
    _link_flags(lv)
    lv.add_argument("--roll-deg", type=float, help="the tilt to command (with --pitch-deg) instead of keys")
    lv.add_argument("--pitch-deg", type=float)
    lv.add_argument("--step-deg", type=float, default=0.1, help="tilt per key press (default 0.1 deg)")
    lv.add_argument("--force", action="store_true", help="overwrite level offsets the rig file already has")
    lv.set_defaults(func=run_level)

    ident = rsub.add_parser("identify", parents=[common],
                            help="run the wobble run, identify the rig, save the result into the rig file",
                            description="Run balance --live with --trajectory wobble:60:5:4:0.7, identify the rig "
                                        "from the recording, print each estimate with its uncertainty and save "
                                        "what the run determined into the rig file (--rig FILE; its comments "
                                        "kept, the old file kept as FILE.bak), or into --out FILE.")
    ident.add_argument("--port", required=True, metavar="PATH", help="the firmware's serial port (or sim-rig's pty)")
    ident.add_argument("--baud", type=int, default=None, help="the link's rate (default 115200)")
    ident.add_argument("--duration", type=float, default=60.0, metavar="S",
                       help="length of the wobble run (default 60, at least 10)")
    ident.add_argument("--out", metavar="FILE.toml", help="save into this new file instead of the rig file")
    ident.add_argument("--force", action="store_true",
                       help="overwrite an existing --out, or a rig file already levelled or identified")
    ident.add_argument("--record", metavar="DIR", help="keep the run as a dataset here (default: a temporary one)")
    ident.add_argument("--calibration", metavar="FILE", help="calibration file for the pixel->plate mapping")
    ident.add_argument("--uncalibrated", action="store_true",
                       help="allow running without a calibration (the rig's nominal camera)")
    ident.set_defaults(func=run_identify)


def run_check(args) -> int:
    import json

    from ballplate.app.bringup import CheckOptions, check
    from ballplate.core.files import jsonable

    report = check(CheckOptions(port=args.port, rig=args.rig, baud=args.baud, identify_timeout_s=args.identify_timeout,
                                jog_deg=args.jog_deg, phase_s=args.phase, calibration=args.calibration),
                   progress=None if args.json else (lambda line: print(line, flush=True)))
    if args.json:
        print(json.dumps([{"name": i.name, "ok": i.ok, "seen": i.seen, "fix": i.fix, **i.data}
                          for i in report.items], default=jsonable))
    else:
        failed = [i.name for i in report.items if i.ok is False]
        print("rig check: all passed" if report.ok else
              f"rig check: {len(failed)} failed ({', '.join(failed)})" if failed else
              "rig check: some checks could not run", flush=True)
    return report.exit_code


def run_jog(args) -> int:
    from ballplate.app.bringup import JogOptions, jog

    report = jog(JogOptions(port=args.port, rig=args.rig, baud=args.baud, identify_timeout_s=args.identify_timeout,
                            motor=args.motor, deg=args.deg, hold_s=args.hold))
    for line in report.lines:
        print(line)
    return 0


def run_level(args) -> int:
    import sys

    from ballplate.app.bringup import LevelOptions, level
    from ballplate.commands._terminal import terminal_keys

    keys = None
    if args.roll_deg is None and args.pitch_deg is None:
        keys = terminal_keys() if sys.stdin.isatty() else (word for line in sys.stdin for word in line.split())
    report = level(LevelOptions(port=args.port, rig=args.rig, baud=args.baud,
                                identify_timeout_s=args.identify_timeout, roll_deg=args.roll_deg,
                                pitch_deg=args.pitch_deg, step_deg=args.step_deg, keys=keys, force=args.force),
                   progress=lambda line: print(line, flush=True))
    for line in report.lines:
        print(line)
    return 0 if report.saved else 1


def run_identify(args) -> int:
    from ballplate.app.rig_identify import RigIdentifyOptions, rig_identify

    report = rig_identify(RigIdentifyOptions(port=args.port, rig=args.rig, out=args.out, force=args.force,
                                             duration_s=args.duration, record=args.record,
                                             calibration=args.calibration, uncalibrated=args.uncalibrated,
                                             baud=args.baud),
                          say=lambda line: print(line, flush=True))
    for line in report.lines:
        print(line)
    return report.exit_code
