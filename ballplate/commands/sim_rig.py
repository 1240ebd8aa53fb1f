"""``ballplate sim-rig``: a virtual rig on a pseudo-terminal, running the firmware's own C++ core.

Point ``ballplate balance --live --port PATH`` (or any FirmwareLink) at the printed path.
"""

from __future__ import annotations

import math


def register(sub, common) -> None:
    p = sub.add_parser("sim-rig", parents=[common],
                       help="virtual rig: the firmware core + simulated plant and Pixy2 on a pty")
    p.add_argument("--link", default=None, metavar="PATH",
                   help="create the pty as this symlink (default: a temporary path, printed)")
    p.add_argument("--seed", type=int, default=0, help="plant and camera seed (default 0)")
    p.add_argument("--start-x-mm", type=float, default=100.0, help="ball start x (default 100)")
    p.add_argument("--start-y-mm", type=float, default=0.0, help="ball start y (default 0)")
    p.add_argument("--start-mm", default=None, metavar="X,Y[,Z]",
                   help="ball starts here at rest, in mm (instead of --start-x-mm/--start-y-mm); "
                        "Z: dropped from that height above the plate")
    p.add_argument("--place-on-run", action="store_true",
                   help="hold the ball at rest at its start (--start-mm's Z above the plate) while the firmware is "
                        "not RUNNING and let it go each time it starts RUNNING (a plate off level rolls it off before "
                        "a host connects, a dropped ball comes to rest; a run then starts as balance --sim's)")
    p.add_argument("--baud", type=int, default=115200, help="UART rate the board's bytes leave at")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after S seconds (default: run until Ctrl-C)")
    p.add_argument("--plant", metavar="FILE.toml|ideal|random:N",
                   help="how the simulated rig's physics differs from the rig config (a [plant] table; "
                        "the transport is the real link's)")
    p.add_argument("--mistake", action="append", default=[], metavar="SPEC",
                   help="simulate a builder's mistake (repeatable): reversed:M (motor M wired reversed), "
                        "swapped:M,M (two motors' cables swapped), microsteps:N (drivers set to N "
                        "microsteps/rev), no-pixy2 (Pixy2 not wired); M is A, B or C")
    p.add_argument("--metrics", metavar="FILE.json",
                   help="on exit (Ctrl-C, SIGTERM, --duration), write the latest run's metrics on the simulated "
                        "ball's truth (balance --sim's fields, \"source\": \"truth\")")
    p.set_defaults(func=run)


def run(args) -> int:
    from ballplate.calibration.rig_file import load_rig
    from ballplate.core.errors import ConfigError
    from ballplate.emulation.virtual_rig import Mistakes, VirtualRig
    from ballplate.link.portlock import PortLock

    if args.baud <= 0:
        raise ConfigError(f"--baud: must be positive, got {args.baud}")
    if not (math.isfinite(args.duration) and args.duration >= 0):
        raise ConfigError(f"--duration: must be a finite number of seconds >= 0, got {args.duration}")
    mistakes = Mistakes.parse(args.mistake)
    if args.metrics:
        from ballplate.core.files import check_writable

        check_writable(args.metrics, "--metrics")
    rig = load_rig(args.rig)
    start_xy, start_z = _start(args, rig)
    from ballplate.sim.plant import load_plant

    plant = load_plant(args.plant) if args.plant else None
    # the link is ours while we run: a second sim-rig on it is refused naming us (it would
    # replace our symlink and leave our clients talking to a different board)
    link_lock = PortLock(args.link, role="link", what="link") if args.link else None
    if link_lock is not None:
        link_lock.acquire()
    try:
        vr = VirtualRig(rig, seed=args.seed, start_xy=start_xy, start_z=start_z, plant=plant,
                        path=args.link, baud=args.baud, mistakes=mistakes, place_on_run=args.place_on_run)
        _serve(vr, args, mistakes)
    finally:
        if link_lock is not None:
            link_lock.release()
    return 0


def _start(args, rig) -> tuple[tuple[float, float], float]:
    """The ball's start (m): ``--start-mm X,Y[,Z]`` or the two per-axis flags; checked against the
    plate and the room below the camera here, so a bad start is one line before the pty exists."""
    from ballplate.core.errors import ConfigError

    if args.start_mm is None:
        start = (args.start_x_mm, args.start_y_mm)
    else:
        try:
            start = tuple(float(v) for v in args.start_mm.split(","))
        except ValueError:
            raise ConfigError(f"--start-mm {args.start_mm}: expected X,Y or X,Y,Z in mm") from None
        if len(start) not in (2, 3):
            raise ConfigError(f"--start-mm {args.start_mm}: expected X,Y or X,Y,Z in mm")
    x, y = start[:2]
    z = start[2] if len(start) == 3 else 0.0
    if not all(math.isfinite(v) for v in start):
        raise ConfigError(f"start {','.join(f'{v:g}' for v in start)} mm: must be finite")
    if math.hypot(x, y) >= rig.geometry.plate_radius_mm:
        raise ConfigError(f"start {x:g},{y:g} mm: outside the plate (radius {rig.geometry.plate_radius_mm:g} mm)")
    room = rig.camera.height_mm - rig.ball.diameter_mm
    if not 0.0 <= z < room:
        raise ConfigError(f"--start-mm {x:g},{y:g},{z:g}: the height is off the workspace "
                          f"(0 to {room:g} mm above the plate: the ball must stay below the camera)")
    return (x / 1000.0, y / 1000.0), z / 1000.0


def _serve(vr, args, mistakes) -> None:
    """Run the virtual rig until --duration or Ctrl-C/SIGTERM; its link removed on the way out, always."""
    import time

    from ballplate.link import protocol_table

    try:
        vr.start()
        vr.say(f"sim-rig: firmware core (protocol v{protocol_table.PROTOCOL_VERSION}, "
               f"table 0x{protocol_table.TABLE_HASH:08x}) on {vr.path}")
        if mistakes.any:
            vr.say(f"sim-rig: built with mistakes: {', '.join(args.mistake)}")
        vr.say(f"pty {vr.path}")
        t0 = time.monotonic()
        while not args.duration or time.monotonic() - t0 < args.duration:
            time.sleep(0.05)
            if vr.vf.error is not None:
                raise vr.vf.error
    except KeyboardInterrupt:  # Ctrl-C, and SIGTERM/SIGHUP (the CLI raises KeyboardInterrupt for them)
        pass
    finally:
        with _signals_held():  # a second Ctrl-C or a SIGTERM after it must not cut the stop and the metrics short
            vr.stop()
            if args.metrics:
                from ballplate.evaluation.sim_rig_truth import write_truth_metrics

                m = write_truth_metrics(args.metrics, vr, args.seed)
                settle = m.get("settling_time_s")
                print(f"sim-rig: truth metrics ({m['frames']} frames, settling "
                      f"{'never' if settle is None else f'{settle:.2f} s'}): {args.metrics}", flush=True)
    s = vr.sim.state
    print(f"sim-rig: stopped at {vr.vf.now():.3f} s; {vr.frames} camera frames; ball "
          f"{'lost' if s.lost else f'at ({s.x * 1000:.1f}, {s.y * 1000:.1f}) mm'}", flush=True)


class _signals_held:
    """Ctrl-C and SIGTERM/SIGHUP ignored inside (the main thread only; the stop takes well under a second)."""

    NAMES = ("SIGINT", "SIGTERM", "SIGHUP")

    def __enter__(self):
        import signal
        import threading

        self.saved = {}
        if threading.current_thread() is threading.main_thread():
            for name in self.NAMES:
                sig = getattr(signal, name, None)
                if sig is not None:
                    self.saved[sig] = signal.signal(sig, signal.SIG_IGN)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        for sig, handler in self.saved.items():
            signal.signal(sig, handler)
