"""A fault-injecting relay on the serial line: corrupts, drops, duplicates and stalls bytes per direction.

It sits between the host and a firmware port (``ballplate sim-rig``'s pty, or a real
board): it opens a pseudo-terminal for the host (``path``, a symlink, like sim-rig's)
and the firmware's port with pyserial, and copies bytes both ways, applying to each
direction its own :class:`Faults`, from a seeded random stream (so a run can be
repeated). This is how the live loop is tested under a bad cable
(``tests/emulation/test_fault_relay.py``) and how the figures in docs/benchmarks/link.md were measured
(``benchmarks/bench_faults.py``)::

    python -m ballplate.emulation.fault_relay --upstream /tmp/rig --link /tmp/relay --corrupt-to-fw 0.05
    ballplate balance --live --port /tmp/relay --uncalibrated

A stall holds a direction's bytes for ``stall_s`` (every ``stall_every_s``, first at
``stall_first_s`` after the host's first byte) and then lets them go at once, as a USB
adapter that hiccups does.
"""

from __future__ import annotations

import argparse
import errno
import os
import random
import select
import sys
import tempfile
import threading
import time
import tty
from dataclasses import dataclass, field

from ballplate.core.errors import DeviceError
from ballplate.emulation.virtual_port import check_link_path


@dataclass
class Faults:
    """What happens to one direction's bytes. Rates are per byte."""

    corrupt: float = 0.0  # replaced by a random byte (delimiters too)
    drop: float = 0.0
    duplicate: float = 0.0
    stall_s: float = 0.0
    stall_every_s: float = 0.0  # 0: a single stall
    stall_first_s: float = 1.0  # after the host's first byte

    def check(self, name: str) -> None:
        for key in ("corrupt", "drop", "duplicate"):
            v = getattr(self, key)
            if not 0.0 <= v < 0.5:
                raise DeviceError(f"{name} {key}: a rate in [0, 0.5), got {v}")
        if self.corrupt + self.drop + self.duplicate >= 1.0:
            raise DeviceError(f"{name}: the rates add up to 1 or more")
        for key in ("stall_s", "stall_every_s", "stall_first_s"):
            v = getattr(self, key)
            if not (v >= 0 and v < 3600):
                raise DeviceError(f"{name} {key}: seconds in [0, 3600), got {v}")
        if self.stall_every_s and self.stall_every_s <= self.stall_s:
            raise DeviceError(f"{name}: stall_every_s must exceed stall_s")


@dataclass
class DirectionStats:
    bytes_in: int = 0
    bytes_out: int = 0
    corrupted: int = 0
    dropped: int = 0
    duplicated: int = 0
    stalls: int = 0


@dataclass
class _Direction:
    faults: Faults
    rng: random.Random
    stats: DirectionStats = field(default_factory=DirectionStats)
    held: bytearray = field(default_factory=bytearray)  # bytes waiting (stalled, or the reader was slow)
    stalled_until: float = 0.0
    next_stall: float = 0.0

    def apply(self, data: bytes) -> bytes:
        f, rng = self.faults, self.rng
        if not (f.corrupt or f.drop or f.duplicate):
            return data
        out = bytearray()
        for b in data:
            r = rng.random()
            if r < f.corrupt:
                z = rng.randrange(256)
                self.stats.corrupted += z != b
                out.append(z)
            elif r < f.corrupt + f.drop:
                self.stats.dropped += 1
            elif r < f.corrupt + f.drop + f.duplicate:
                self.stats.duplicated += 1
                out += bytes((b, b))
            else:
                out.append(b)
        return bytes(out)

    def stalled(self, now: float) -> bool:
        f = self.faults
        if not f.stall_s:
            return False
        if now < self.stalled_until:
            return True
        if self.next_stall and now >= self.next_stall:
            self.stats.stalls += 1
            self.stalled_until = now + f.stall_s
            self.next_stall = now + f.stall_every_s if f.stall_every_s else 0.0
            return True
        return False


class FaultRelay:
    """Copies bytes between a pty for the host and the firmware's port, with faults.

    Parameters
    ----------
    upstream : str
        The firmware's port (a device or a pty path).
    path : str, optional
        Where to put the host's pty (a symlink; default: a temporary path).
    to_fw, from_fw : Faults
        Host -> firmware and firmware -> host.
    seed : int
        Seeds both directions' random streams.
    baud : int
        The upstream port's rate (a pty ignores it).
    """

    def __init__(self, upstream: str, path: str | None = None, to_fw: Faults | None = None,
                 from_fw: Faults | None = None, seed: int = 0, baud: int = 115200):
        self.to_fw_faults = to_fw or Faults()
        self.from_fw_faults = from_fw or Faults()
        self.to_fw_faults.check("to the firmware")
        self.from_fw_faults.check("from the firmware")
        if path is not None:
            check_link_path(path)
        self.upstream = upstream
        self.baud = baud
        self._tmpdir = None
        if path is None:
            self._tmpdir = tempfile.mkdtemp(prefix="ballplate-relay-")
            path = os.path.join(self._tmpdir, "ttyRelay")
        self.path = str(path)
        self.to_fw = _Direction(self.to_fw_faults, random.Random(f"{seed}:to_fw"))
        self.from_fw = _Direction(self.from_fw_faults, random.Random(f"{seed}:from_fw"))
        self._ser = None
        self._master = self._slave = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def start(self) -> "FaultRelay":
        import serial

        try:
            self._ser = serial.Serial(self.upstream, self.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"cannot open {self.upstream}: {exc}") from None
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        tmp = self.path + ".tmp"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.path)
        self._master, self._slave = master, slave
        self._armed = False  # stalls are timed from the host's first byte
        self._thread = threading.Thread(target=self._run, name="fault-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1
        if os.path.lexists(self.path) and os.path.islink(self.path):
            os.unlink(self.path)
        if self._ser is not None:
            self._ser.close()
        if self._tmpdir:
            try:
                os.rmdir(self._tmpdir)
            except OSError:
                pass

    def __enter__(self) -> "FaultRelay":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------ pumping
    def _run(self) -> None:
        try:
            up = self._ser.fileno()
            while not self._stop.is_set():
                ready, _, _ = select.select([self._master, up], [], [], 0.002)
                if self._master in ready:
                    self._take(self.to_fw, self._read_master())
                if up in ready:
                    self._take(self.from_fw, self._read_up())
                now = time.monotonic()
                self._flush(self.to_fw, now, self._write_up)
                self._flush(self.from_fw, now, self._write_master)
        except BaseException as exc:  # surfaced by the owner
            self.error = exc

    def _take(self, d: _Direction, data: bytes) -> None:
        if data and d is self.to_fw and not self._armed:
            self._armed = True
            now = time.monotonic()
            for x in (self.to_fw, self.from_fw):
                x.next_stall = now + x.faults.stall_first_s if x.faults.stall_s else 0.0
        if data:
            d.stats.bytes_in += len(data)
            d.held += d.apply(data)

    def _flush(self, d: _Direction, now: float, write) -> None:
        if not d.held or d.stalled(now):
            return
        n = write(bytes(d.held))
        d.stats.bytes_out += n
        del d.held[:n]

    def _read_master(self) -> bytes:
        try:
            return os.read(self._master, 4096)
        except OSError as exc:  # EIO: the host has the pty closed (between its reconnects)
            if exc.errno == errno.EAGAIN:
                return b""
            if exc.errno == errno.EIO:
                time.sleep(0.005)
                return b""
            raise

    def _write_master(self, data: bytes) -> int:
        try:
            return os.write(self._master, data)
        except OSError as exc:
            if exc.errno == errno.EAGAIN:
                return 0
            if exc.errno == errno.EIO:  # nobody listening: lost, as on a wire
                return len(data)
            raise

    def _read_up(self) -> bytes:
        try:
            return self._ser.read(4096)
        except Exception:  # the firmware's port vanished: a silent line
            time.sleep(0.01)
            return b""

    def _write_up(self, data: bytes) -> int:
        try:
            return self._ser.write(data) or 0
        except Exception:  # write timeout or a vanished port: the bytes are lost
            return len(data)

    def describe(self) -> str:
        parts = []
        for name, d in (("to firmware", self.to_fw), ("from firmware", self.from_fw)):
            s = d.stats
            parts.append(f"{name}: {s.bytes_in} bytes in, {s.bytes_out} out, {s.corrupted} corrupted, "
                         f"{s.dropped} dropped, {s.duplicated} doubled, {s.stalls} stalls")
        return "; ".join(parts)


def _faults(args, way: str) -> Faults:
    return Faults(corrupt=getattr(args, f"corrupt_{way}"), drop=getattr(args, f"drop_{way}"),
                  duplicate=getattr(args, f"duplicate_{way}"), stall_s=getattr(args, f"stall_{way}"),
                  stall_every_s=getattr(args, f"stall_every_{way}"), stall_first_s=getattr(args, f"stall_first_{way}"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ballplate.emulation.fault_relay", description=__doc__.splitlines()[0])
    ap.add_argument("--upstream", required=True, help="the firmware's port (sim-rig's pty path, /dev/ttyACM0)")
    ap.add_argument("--link", default=None, metavar="PATH", help="the host's pty symlink (default: temporary)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--baud", type=int, default=115200)
    ap.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (default: Ctrl-C)")
    for way, text in (("to_fw", "host -> firmware"), ("from_fw", "firmware -> host")):
        flag = way.replace("_", "-")
        g = ap.add_argument_group(text)
        g.add_argument(f"--corrupt-{flag}", type=float, default=0.0, metavar="P", help="byte corruption rate")
        g.add_argument(f"--drop-{flag}", type=float, default=0.0, metavar="P", help="byte drop rate")
        g.add_argument(f"--duplicate-{flag}", type=float, default=0.0, metavar="P", help="byte duplication rate")
        g.add_argument(f"--stall-{flag}", type=float, default=0.0, metavar="S", help="stall length (s)")
        g.add_argument(f"--stall-every-{flag}", type=float, default=0.0, metavar="S", help="stall period (0: once)")
        g.add_argument(f"--stall-first-{flag}", type=float, default=1.0, metavar="S", help="first stall at (s)")
    args = ap.parse_args(argv)
    try:
        if not (args.duration >= 0 and args.duration < 1e6):
            raise DeviceError(f"--duration {args.duration}: seconds >= 0")
        relay = FaultRelay(args.upstream, args.link, _faults(args, "to_fw"), _faults(args, "from_fw"),
                           seed=args.seed, baud=args.baud).start()
    except DeviceError as exc:
        print(f"fault_relay: error: {exc}", file=sys.stderr)
        return 2
    print(f"pty {relay.path}", flush=True)
    t0 = time.monotonic()
    try:
        while not args.duration or time.monotonic() - t0 < args.duration:
            time.sleep(0.05)
            if relay.error is not None:
                raise relay.error
    except KeyboardInterrupt:
        pass
    finally:
        relay.stop()
    print(f"fault_relay: {relay.describe()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
