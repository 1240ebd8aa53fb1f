"""The machine-stall watch (tests/stall_watch.py) sees a stop of the whole machine, not a busy test process.

A stall is made by stopping the watch's process with SIGSTOP for 250 ms, as a descheduled VM stops every
process; a busy test process holds the interpreter lock for 300 ms (tests/gil_hold.py).
"""

import os
import signal
import time

from gil_hold import hold_the_gil
from stall_watch import StallWatch

import realtime_runs


def test_a_stopped_machine_is_a_stall_and_a_busy_test_process_is_not():
    watch = StallWatch()
    try:
        watch.start()
        time.sleep(0.1)
        quiet = watch.worst_s()
        watch.start()
        held = hold_the_gil(0.3)
        busy = watch.worst_s()
        watch.start()
        os.kill(watch.pid, signal.SIGSTOP)
        time.sleep(0.25)
        os.kill(watch.pid, signal.SIGCONT)
        stopped = watch.worst_s()
    finally:
        watch.close()
    assert quiet < realtime_runs.STALL_S
    # a thread of this process waited the whole hold: an in-process watch would have read a stall
    assert held > realtime_runs.STALL_S, held
    assert busy < realtime_runs.STALL_S, (busy, held)
    assert 0.24 < stopped < 0.25 + 0.1, stopped  # the 250 ms stop less a tick, plus what waking took


def test_each_start_times_from_zero_and_a_closed_or_dead_watch_starts_again():
    watch = StallWatch()
    try:
        watch.start()
        os.kill(watch.pid, signal.SIGSTOP)
        time.sleep(0.2)
        os.kill(watch.pid, signal.SIGCONT)
        assert watch.worst_s() > 0.15
        first = watch.pid
        watch.start()
        time.sleep(0.05)
        assert watch.worst_s() < realtime_runs.STALL_S  # the stop before this start does not count
        watch.close()
        watch.start()  # a new child
        second = watch.pid
        assert second != first
        assert watch.worst_s() < realtime_runs.STALL_S
        os.kill(second, signal.SIGKILL)
        os.waitpid(second, 0)
        assert watch.worst_s() == 0.0  # a dead watch saw no stall
        watch.start()  # and is started again
        assert watch.pid != second
        assert watch.worst_s() < realtime_runs.STALL_S
    finally:
        watch.close()


def test_the_watch_ends_with_the_end_of_its_stdin_and_idles_between_attempts():
    watch = StallWatch()
    watch.start()
    watch.worst_s()
    pid = watch.pid
    cpu_before = _cpu_ticks(pid)
    time.sleep(0.3)  # idle: blocked on its stdin
    cpu_idle = _cpu_ticks(pid) - cpu_before
    child = watch._child
    watch.close()
    assert child.returncode == 0
    assert cpu_idle <= 1, cpu_idle  # at most one clock tick (10 ms) in 300 ms


def _cpu_ticks(pid: int) -> int:
    """User + system clock ticks of a process, from /proc."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])
