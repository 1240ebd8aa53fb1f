"""The parallel suite's workers: the wall-time runs on one of them, the lane, and the longest files first.

The real-time files (``sim-rig``, the fault relay, ``balance --live``: the ``realtime`` mark) spend most of their
wall time waiting on the rig's clock. On one worker, the lane, they never wait beside each other with every
core idle, while the other workers compute; the lane computes too once they are done. What such a run must
not wait for is a core: a 300 ms hole in its camera feed is a fault. So the lane raises its own priority (``LANE_NICE``, where
the system allows it: root, or a ``RLIMIT_NICE`` that permits it), inherited by the processes it starts
(``sim-rig``, the host): mostly asleep, they take little, but take it when they wake; it gives it back at its
first test outside the group. The computing workers keep
the default priority: a lower one would give their share to every other user's load, and with it their own
wall-time tests (the flash through simavr, the Pixy2's serial replies).

With ``-n auto`` and ``--dist loadgroup`` (``pyproject.toml``) the suite starts one worker a core, the first of
them the lane, ``LANE`` (``gw0``); ``-n 3`` on two cores adds a worker beside the lane (not the default: see the
testing guide). Each real-time test carries ``xdist_group(GROUP)``, so xdist hands them out as one
unit; the scheduler gives that unit to the lane first, and every other worker (the lane too, once its unit is
done) the longest file left (``longest_first.py``); the files of a folder in ``TOGETHER`` go as one unit too.
Other files stay whole on one worker (a file's module fixtures, a fitted calibration or a rendered clip, are
built once). The lane's unit goes to another worker only when it is all that is left and the lane is gone.
"""

from __future__ import annotations

import os

import pytest
from longest_first import load_table, unit_seconds

LANE = "gw0"
GROUP = "realtime"
# folders whose files run one after another on one worker: the firmware files share one build (a lock), which
# two workers starting them together would wait on
TOGETHER = {"firmware": "tests/firmware/"}
LANE_NICE = -5  # three times a default process's share: the lane's processes wake onto a core before the others


def _ours(config) -> bool:
    return config.getoption("dist", None) == "loadgroup"


def group_of(nodeid: str, realtime: bool) -> str | None:
    """The group a test joins: the lane's for a real-time test, a folder's of ``TOGETHER``, else none (its file)."""
    if realtime:
        return GROUP
    return next((name for name, folder in TOGETHER.items() if nodeid.startswith(folder)), None)


def pytest_collection_modifyitems(config, items):
    """Each test joins its group (read by xdist only under ``--dist loadgroup``)."""
    for item in items:
        group = group_of(item.nodeid, item.get_closest_marker("realtime") is not None)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


def nice_for(worker: str | None) -> int:
    """The niceness a pytest process adds to itself: the lane's raised, every other process's as it is."""
    return LANE_NICE if worker == LANE else 0


_raised = [0]  # what the lane added to its niceness and still holds (0: nothing)


def pytest_configure(config):
    """The lane raises its own priority, and with it every process it starts, where the system allows it."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if getattr(config.option, "loadgroup", False) and nice_for(worker):
        try:
            os.nice(nice_for(worker))
            _raised[0] = nice_for(worker)
        except PermissionError:  # not root, no RLIMIT_NICE for it: the lane runs at the default priority
            pass


def pytest_runtest_setup(item):
    """The lane's first test outside its group (the group goes first and whole) gives the raised priority back:
    it computes then, beside the other workers, at their priority."""
    if _raised[0] and item.get_closest_marker("realtime") is None:
        os.nice(-_raised[0])  # lowering a priority is always allowed
        _raised[0] = 0


def scope_of(nodeid: str) -> str:
    """A test's unit of work: its group when xdist appended one (``id@group``), else its file."""
    if nodeid.rfind("@") > nodeid.rfind("]"):  # an ``@`` inside the parameters is not a group
        return nodeid.rsplit("@", 1)[-1]
    return nodeid.split("::", 1)[0]


def next_unit(worker: str, queue: dict, table: dict[str, float], lane_alive: bool = True) -> str | None:
    """The unit ``worker`` takes from ``queue`` (unit to its tests): the lane its group first, anyone the longest
    file left; the group goes elsewhere only when it is all that is left and the lane is gone; ``None``: nothing."""
    if worker == LANE and GROUP in queue:
        return GROUP
    units = [name for name in queue if name != GROUP]
    if units:
        return max(units, key=lambda name: unit_seconds(queue[name], table))  # the first of equals
    return GROUP if GROUP in queue and not lane_alive else None


def make_scheduler(base: type, table: dict[str, float]) -> type:
    """A subclass of xdist's group scheduler ``base`` that splits by ``scope_of`` and hands out by ``next_unit``."""

    class LanesAndLongestFirst(base):
        def _split_scope(self, nodeid):
            return scope_of(nodeid)

        def _assign_work_unit(self, node):
            alive = any(n.gateway.id == LANE and not n.shutting_down for n in self.assigned_work)
            scope = next_unit(node.gateway.id, self.workqueue, table, alive)
            if scope is None:  # only the lane's group is left, and the lane is running: this worker is done
                node.shutdown()
                return
            self.workqueue.move_to_end(scope, last=False)
            super()._assign_work_unit(node)

    return LanesAndLongestFirst


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """Under ``--dist loadgroup``, the lanes; any other mode is xdist's own."""
    if not _ours(config):
        return None
    from xdist.scheduler import LoadGroupScheduling

    return make_scheduler(LoadGroupScheduling, load_table())(config, log)
