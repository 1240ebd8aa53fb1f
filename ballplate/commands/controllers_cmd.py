"""``ballplate controllers``: what is installed (built-ins and plugins), with each one's parameters."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("controllers", parents=[common],
                       help="list installed controllers and their parameters",
                       description="Built-in controllers and those other packages add through the "
                                   "'ballplate.controllers' entry-point group, each with its "
                                   "parameters (default, range, unit); set them with --param KEY=VALUE "
                                   "or a [controller.params] table. Below them, the estimator values "
                                   "each was tuned with: set them with --estimator-param KEY=VALUE "
                                   "or an [estimator] params table.")
    p.add_argument("name", nargs="?", default=None, help="show only this controller")
    p.add_argument("--json", action="store_true", help="print a JSON document")
    p.set_defaults(func=run)


def _sources() -> dict[str, str]:
    """Controller name -> where it comes from ('built-in' or the plugin's distribution)."""
    from importlib import metadata

    from ballplate.control.registry import ENTRY_POINT_GROUP, builtin_controllers

    out = {name: "built-in" for name in builtin_controllers()}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in out:
            dist = getattr(ep, "dist", None)
            out[ep.name] = f"plugin {dist.name} {dist.version}" if dist is not None else "plugin"
    return out


def run(args) -> int:
    import dataclasses
    import json
    import math

    from ballplate.control.estimator import ESTIMATOR_PARAMS
    from ballplate.control.registry import all_controllers, get_controller

    found = {args.name: get_controller(args.name)} if args.name else all_controllers()
    sources = _sources()

    def num(v: float):
        return None if math.isinf(v) else v

    declared = {p.name: p for p in ESTIMATOR_PARAMS}

    def tuned_estimator(cls) -> list:
        """The estimator's declared parameters at the values this controller was tuned with."""
        return [dataclasses.replace(declared[n], default=float(v)) for n, v in cls.estimator_params.items()
                if n in declared]

    if args.json:
        doc = [{"name": name, "source": sources.get(name, "plugin"), "description": cls.description,
                "params": [{"name": p.name, "default": p.default, "low": num(p.low), "high": num(p.high),
                            "unit": p.unit, "help": p.help} for p in cls.params],
                "estimator_params": [{"name": p.name, "value": p.default, "low": num(p.low), "high": num(p.high),
                                      "unit": p.unit, "help": p.help} for p in tuned_estimator(cls)]}
               for name, cls in sorted(found.items())]
        print(json.dumps(doc, indent=2))
        return 0
    for name, cls in sorted(found.items()):
        print(f"{name}  [{sources.get(name, 'plugin')}]")
        if cls.description:
            print(f"  {cls.description}")
        for p in cls.params:
            rng = f"[{p.low:g}, {p.high:g}]"
            unit = f" {p.unit}" if p.unit else ""
            print(f"    {p.name:<16} {p.default:<10g}{unit:<10} {rng:<16} {p.help}")
        estimator = tuned_estimator(cls)
        if estimator:
            print("  estimator values it was tuned with (set with --estimator-param or [estimator] params):")
        for p in estimator:
            rng = f"[{p.low:g}, {p.high:g}]"
            unit = f" {p.unit}" if p.unit else ""
            print(f"    {p.name:<20} {p.default:<10g}{unit:<10} {rng:<16} {p.help}")
        print()
    return 0
