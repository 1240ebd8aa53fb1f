"""``ballplate config show``: print the effective rig configuration as TOML."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("config", parents=[common], help="show the effective rig configuration")
    action = p.add_subparsers(dest="action", metavar="ACTION")
    show = action.add_parser("show", parents=[common], help="print the effective config as TOML")
    show.set_defaults(func=run_show)
    p.set_defaults(func=run_show)


def run_show(args) -> int:
    from ballplate.calibration.rig_file import load_rig

    rig = load_rig(args.rig)
    print(f"# effective rig config: {rig.name}")
    print(rig.to_toml())
    return 0
