"""The start-up line: each phase's time from its marks, the whole from the process's own start."""

import time

from ballplate.core.startup_clock import StartupClock, cpu_s, process_age_s


def test_phases_are_the_times_between_marks_and_the_total_their_sum():
    clock = StartupClock()
    clock.mark("import")
    time.sleep(0.05)
    clock.mark("link")
    (_, first), (name, slept) = clock.phases
    assert name == "link" and 0.05 <= slept < 1.0
    assert abs(clock.total_s - (first + slept)) < 1e-9
    line = clock.line("running")
    assert line.startswith("start-up: import ") and ", link 0.0" in line and "running" in line


def test_the_process_is_older_than_this_test_and_has_spent_cpu():
    age = process_age_s()
    assert age is None or age > 0.0  # None off Linux
    busy_until = time.process_time() + 0.02
    while time.process_time() < busy_until:
        pass
    cpu = cpu_s()
    assert cpu is None or cpu >= 0.02
