"""A watch on the whole machine, in a process of its own: how long it stopped during a real-time attempt.

A process of its own keeps time while the test process is busy with itself (code under test holding the
interpreter lock for 300 ms, a worker starved by its own threads), so that is never read as a stopped
machine and a real bug is never rerun away; it oversleeps only when the machine stopped every process (a VM
descheduled, a cgroup throttled).

Run as a script, it reads one-byte commands on its stdin: ``s`` starts timing 5 ms waits from zero (and says
``watching``), ``w`` writes the worst oversleep since then (seconds, one line) and leaves it idle (blocked on
its stdin, no CPU) until the next ``s``; the end of its stdin (the test process gone) ends it. Standard
library only, started with ``python -S``: a few ms to start, once per test process.
"""

import os
import select
import subprocess
import sys
import time

TICK_S = 0.005


def watch(fd_in: int, out) -> None:
    """The child's loop: while watching, wake every 5 ms (or on a command) and keep the worst gap between
    two wake-ups less the 5 ms; while idle, block on ``fd_in``."""
    worst, watching, last = 0.0, False, 0.0
    while True:
        ready, _, _ = select.select([fd_in], [], [], TICK_S if watching else None)
        now = time.monotonic()
        if watching:  # a wait cut short by a command reads negative: no oversleep
            worst = max(worst, now - last - TICK_S)
        last = now
        if not ready:
            continue
        command = os.read(fd_in, 1)
        if not command:
            return
        if command == b"s":
            worst, watching, last = 0.0, True, time.monotonic()  # taken before the answer: a stop
            out.write("watching\n")  # once it is read falls inside the next gap
            out.flush()
        elif command == b"w":
            out.write(f"{worst!r}\n")
            out.flush()
            watching = False


class StallWatch:
    """The test process's end of the watch: ``start()`` before an attempt, ``worst_s()`` after it."""

    def __init__(self):
        self._child: subprocess.Popen | None = None

    @property
    def pid(self) -> int:
        """The watch's process id (started if it was not): a test stops it to make a stall."""
        return self._running().pid

    def _running(self) -> subprocess.Popen:
        if self._child is None:
            # a session of its own: a Ctrl-C or a kill sent to the test process's group leaves it alone
            self._child = subprocess.Popen([sys.executable, "-S", "-u", __file__], stdin=subprocess.PIPE,
                                           stdout=subprocess.PIPE, text=True, start_new_session=True)
        return self._child

    def _ask(self, command: str) -> str:
        """Send one command, read the one line it answers ("" from a watch that died)."""
        child = self._running()
        try:
            child.stdin.write(command)
            child.stdin.flush()
            return child.stdout.readline()
        except OSError:
            return ""

    def start(self) -> None:
        """Time the machine from now: back once the watch is timing (a dead one is started again)."""
        if not self._ask("s"):
            self.close()
            self._ask("s")

    def worst_s(self) -> float:
        """The worst oversleep since ``start()``; a watch that died meanwhile counts as no stall seen."""
        line = self._ask("w")
        return float(line) if line.strip() else 0.0

    def close(self) -> None:
        """End the child (the end of its stdin) and wait for it."""
        if self._child is not None:
            child, self._child = self._child, None
            try:
                child.stdin.close()
            except OSError:
                pass
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:  # a watch left stopped
                child.kill()
                child.wait()
            child.stdout.close()


if __name__ == "__main__":
    watch(sys.stdin.fileno(), sys.stdout)
