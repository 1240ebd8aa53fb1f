"""How long a command took to get going, phase by phase (``balance --live``: start to RUNNING).

The first phase, ``import``, runs from the process's own start (the kernel's record of it, on
Linux) to the first mark: the interpreter, our modules and numpy. Elsewhere it starts at the
clock's creation, and the line says so.
"""

from __future__ import annotations

import os
import time


def process_age_s() -> float | None:
    """Seconds since this process started, from ``/proc`` (None where there is none)."""
    try:
        with open("/proc/self/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        with open("/proc/uptime", "rb") as f:
            uptime = float(f.read().split()[0])
        ticks = os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None
    started = int(fields[19]) / ticks  # field 22 of stat: the start time after boot, in clock ticks
    return max(0.0, uptime - started)


class StartupClock:
    """Marks the end of each start-up phase; :meth:`line` says how long each one took."""

    def __init__(self):
        now = time.monotonic()
        age = process_age_s()
        self._from_process = age is not None
        self._t0 = now - (age or 0.0)
        self._last = self._t0
        self.phases: list[tuple[str, float]] = []

    def mark(self, phase: str) -> None:
        """``phase`` has just ended."""
        now = time.monotonic()
        self.phases.append((phase, now - self._last))
        self._last = now

    @property
    def total_s(self) -> float:
        return self._last - self._t0

    def line(self, what: str) -> str:
        """``start-up: import 0.41 s, ...; running 1.02 s after the command started (CPU 0.62 s)``.

        The CPU seconds (this process's, user and system) are what the start-up costs on an idle
        machine; on a busy one the wall seconds are mostly waiting for a core.
        """
        since = "the command started" if self._from_process else "the job started"
        parts = ", ".join(f"{name} {seconds:.2f} s" for name, seconds in self.phases)
        cpu = cpu_s()
        return (f"start-up: {parts}; {what} {self.total_s:.2f} s after {since}"
                + ("" if cpu is None else f" (CPU {cpu:.2f} s)"))


def cpu_s() -> float | None:
    """This process's CPU seconds so far, user and system (None where the OS does not say)."""
    try:
        import resource
    except ImportError:
        return None
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime
