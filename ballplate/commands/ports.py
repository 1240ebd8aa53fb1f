"""``ballplate ports``: the serial ports the firmware may be on (and, with --probe, which one is)."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("ports", parents=[common], help="list candidate serial ports for the firmware")
    p.add_argument("--all", action="store_true", help="include non-USB ports (ttyS*)")
    p.add_argument("--probe", action="store_true",
                   help="send IDENTIFY to each listed port and show what answers")
    p.add_argument("--json", action="store_true", help="print a JSON list")
    p.set_defaults(func=run)


def _probe(device: str) -> str:
    from ballplate.core.errors import BallplateError
    from ballplate.link import protocol_table
    from ballplate.link.session import RigSession

    try:
        with RigSession(device, identify_timeout_s=2.5, reconnect=False) as session:
            ident = session.identity
            board = dict(protocol_table.BOARDS).get(ident["board"], "?")
            return f"ballplate firmware v{ident['protocol_version']} ({board}, {session.link.state_name})"
    except BallplateError as exc:
        return f"no firmware: {exc}"


def run(args) -> int:
    import json

    from ballplate.link.ports import list_ports

    ports = list_ports(include_all=args.all)
    rows = []
    for p in ports:
        row = {"device": p.device, "description": p.description,
               "vid": None if p.vid is None else f"{p.vid:04x}",
               "pid": None if p.pid is None else f"{p.pid:04x}",
               "serial_number": p.serial_number, "likely": p.likely, "kind": p.kind}
        if args.probe:
            row["probe"] = _probe(p.device)
        rows.append(row)
    if args.json:
        print(json.dumps(rows))
        return 0
    if not rows:
        print("no candidate serial ports (plug the board in; --all shows every port)")
        return 0
    for r in rows:
        ids = f" [{r['vid']}:{r['pid']}]" if r["vid"] else ""
        mark = "*" if r["likely"] else " "
        line = f"{mark} {r['device']:<22} {r['description']}{ids}"
        if args.probe:
            line += f"  -> {r['probe']}"
        print(line)
    print("* = an Arduino or a common USB-serial bridge")
    return 0
