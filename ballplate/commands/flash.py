"""``ballplate flash``: build this version's firmware, flash it, and check the board answers as this build."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("flash", parents=[common],
                       help="flash the firmware onto a board (avrdude / arduino-cli) and check IDENTIFY",
                       description="Refuses a board that answers IDENTIFY with a newer protocol than this "
                                   "build; after flashing, checks the protocol version and table hash.")
    p.add_argument("--port", required=True, metavar="PATH", help="the board's serial port, e.g. /dev/ttyACM0")
    p.add_argument("--board", default="uno", choices=["uno", "mega", "r4"],
                   help="Uno R3 (default), Mega 2560, or UNO R4 Minima (through arduino-cli)")
    p.add_argument("--baud", type=int, default=115200, help="the firmware link's rate (IDENTIFY checks)")
    p.add_argument("--programmer", metavar="ID",
                   help="avrdude programmer (default: the board's bootloader; e.g. usbasp for ISP)")
    p.add_argument("--force", action="store_true", help="flash even over a firmware with a newer protocol")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    p.add_argument("--identify-timeout", type=float, default=8.0, metavar="S",
                   help="how long the board may take to answer IDENTIFY (default 8 s)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ballplate.app.flash import FlashOptions, flash

    report = flash(FlashOptions(port=args.port, board=args.board, baud=args.baud, programmer=args.programmer,
                                force=args.force, dry_run=args.dry_run,
                                identify_timeout_s=args.identify_timeout))
    for line in report.lines:
        print(line, flush=True)
    if report.exit_code:
        print(f"ballplate flash: {report.outcome.value}: {report.detail}", flush=True)
    return report.exit_code
