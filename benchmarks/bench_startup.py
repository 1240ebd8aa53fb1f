#!/usr/bin/env python3
"""Time to balance: ``balance --live`` started until the firmware is RUNNING, against ``sim-rig``.

Each repetition starts a fresh ``ballplate sim-rig`` on a pty, then ``ballplate balance --live
--uncalibrated --duration 1`` against it, and takes the wall time from launching the host to the
virtual rig printing ``RUNNING enabled`` (read off its stdout as it comes), and to the host's own
``start-up:`` line (its breakdown: import, design, link, outputs, homing). ``--tree DIR`` runs the
host from another checkout of ballplate (an older commit, for before/after on the same machine
and load); repetitions of the trees alternate, so a load that changes affects them alike.

    python benchmarks/bench_startup.py [--repeat 5] [--tree DIR ...]
"""

from __future__ import annotations

import argparse
import os
import re
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _wait_line(proc, pattern: str, timeout: float) -> str | None:
    """Read ``proc``'s stdout until a line matches (None on timeout or end)."""
    fd = proc.stdout.fileno()
    end = time.monotonic() + timeout
    buf = b""
    while time.monotonic() < end:
        ready, _, _ = select.select([fd], [], [], 0.005)
        if not ready:
            continue
        chunk = os.read(fd, 4096)
        if not chunk:
            return None
        buf += chunk
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            text = line.decode(errors="replace")
            if re.search(pattern, text):
                return text
    return None


def one(tree: Path, work: Path) -> tuple[float, str]:
    """(seconds from launching the host to the firmware's RUNNING, the host's start-up line or '')."""
    port = work / "tty"
    sim = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", "--link", str(port), "--duration", "120"],
                           stdout=subprocess.PIPE, cwd=ROOT)
    host = None
    try:
        if _wait_line(sim, r"^pty ", 60) is None:
            raise RuntimeError("sim-rig did not start")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        t0 = time.monotonic()
        host = subprocess.Popen([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port),
                                 "--uncalibrated", "--duration", "1"], stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, cwd=tree, env=env)
        if _wait_line(sim, r"RUNNING enabled", 60) is None:
            raise RuntimeError("the firmware never ran")
        to_running = time.monotonic() - t0
        line = _wait_line(host, r"^start-up:", 30) or ""
        host.wait(timeout=60)
        return to_running, line
    finally:
        for p in (host, sim):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--tree", action="append", default=[], metavar="DIR",
                    help="also time the host from this ballplate checkout (repeatable)")
    args = ap.parse_args(argv)
    trees = [ROOT] + [Path(t).resolve() for t in args.tree]
    times: dict[Path, list[float]] = {t: [] for t in trees}
    for k in range(args.repeat):
        for tree in trees:
            with tempfile.TemporaryDirectory() as tmp:
                seconds, line = one(tree, Path(tmp))
            times[tree].append(seconds)
            print(f"{k + 1}/{args.repeat} {tree}: RUNNING after {seconds:.2f} s  {line}", flush=True)
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for tree in trees:
        v = times[tree]
        print(f"{str(tree):>40}: median {statistics.median(v):.2f} s, min {min(v):.2f} s, max {max(v):.2f} s")
    if len(trees) > 1:
        base = statistics.median(times[trees[1]])
        print(f"this tree / {trees[1]}: {statistics.median(times[ROOT]) / base:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
