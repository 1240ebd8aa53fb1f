"""Real-time tests on a machine that stalls: a failure is rerun only when the whole machine was seen to stop.

The virtual rig (``sim-rig``), the fault relay and ``balance --live`` run in wall time, as the rig does.
Ordinary load does not hurt them (the scheduler wakes a sleeping process within a few ms even with every
core busy), but a shared CI machine sometimes stops every process for a few hundred ms (a VM descheduled, a
cgroup throttled): a 300 ms hole in the camera feed is a real fault for the host, and the run then fails
for a reason the code under test did not cause.

A test marked ``realtime`` runs with a watch: a small child process of the test process (one per pytest
process, started at its first real-time test) that sleeps 5 ms at a time and keeps its worst oversleep over
the attempt. Being another process, it keeps time while the test process itself is busy: code under test that
holds the interpreter lock for 300 ms, or a worker starved by its own threads, is the code's fault, not a
stall, and fails at once. A failure is rerun (up to ``ATTEMPTS`` in all, each with fresh fixtures) only when
the watch saw a stall of ``STALL_S`` or more during that attempt. Every rerun leaves a warning in the summary;
a test whose every attempt failed on a stalled machine is skipped with the stalls it saw, its premise (a
machine that keeps time) gone.

The watch is ``stall_watch.py``; ``WATCH`` is this process's.
"""

import pytest
from _pytest.runner import runtestprotocol

from stall_watch import StallWatch

ATTEMPTS = 3
STALL_S = 0.1  # an oversleep the scheduler never gives under plain CPU load (the watch measured 7 ms at load 9)
WATCH = StallWatch()  # this pytest process's watch, started at its first real-time test


def pytest_unconfigure(config):
    """The watch ends with its pytest process."""
    WATCH.close()


def _attempt(item, nextitem):
    WATCH.start()
    reports = runtestprotocol(item, nextitem=nextitem, log=False)
    return reports, WATCH.worst_s()


def _fresh(item):
    """Forget the failed attempt's function-scoped fixtures so the next one builds its own."""
    item._initrequest()
    for fixturedefs in item._fixtureinfo.name2fixturedefs.values():
        for fixturedef in fixturedefs:
            if fixturedef.scope == "function":
                fixturedef.cached_result = None


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    if item.get_closest_marker("realtime") is None:
        return None
    item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    stalls = []
    for attempt in range(1, ATTEMPTS + 1):
        reports, worst = _attempt(item, nextitem)
        failed = any(r.failed for r in reports)
        if not failed or worst < STALL_S:
            break
        stalls.append(worst)
        if attempt == ATTEMPTS:
            call = next(r for r in reports if r.failed)
            call.outcome, call.longrepr = "skipped", (str(item.path), item.location[1] or 0, (
                f"Skipped: the machine stalled in each of {ATTEMPTS} attempts (worst "
                f"{', '.join(f'{s * 1000:.0f}' for s in stalls)} ms): no premise for a real-time run"))
            reports = [r for r in reports if r.when != "call" or r is call]
            break
        item.warn(pytest.PytestWarning(f"attempt {attempt} failed while the machine stalled {worst * 1000:.0f} ms "
                                       f"(a hole no code under test made): run again"))
        _fresh(item)
    for report in reports:
        item.ihook.pytest_runtest_logreport(report=report)
    item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    return True
