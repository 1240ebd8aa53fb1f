"""The parallel suite's lanes (tests/worker_lanes.py): the real-time group to the lane first, the longest file
left to anyone, the group elsewhere only when the lane is gone, the lane's raised priority, and the scheduler
built on it over a stand-in for xdist's."""

import collections

import worker_lanes
from worker_lanes import GROUP, LANE, LANE_NICE, group_of, make_scheduler, next_unit, nice_for, scope_of


def _queue(*units):
    return collections.OrderedDict((name, {f"{name}::t{k}": False for k in range(n)}) for name, n in units)


def test_a_tests_unit_is_its_group_else_its_file():
    assert scope_of("tests/a/test_x.py::test_y") == "tests/a/test_x.py"
    assert scope_of("tests/a/test_x.py::test_y[1-2]@realtime") == "realtime"
    assert scope_of("tests/a/test_x.py::test_y[me@host]") == "tests/a/test_x.py"  # an @ in the parameters
    assert scope_of("tests/a/test_x.py::Case::test_y") == "tests/a/test_x.py"


def test_real_time_tests_join_the_lanes_group_and_the_firmware_files_one_of_their_own():
    assert group_of("tests/link/test_host.py::t", realtime=True) == GROUP
    assert group_of("tests/firmware/test_flash.py::t", realtime=False) == "firmware"
    assert group_of("tests/firmware/test_firmware_build.py::t", realtime=False) == "firmware"
    assert group_of("tests/link/test_envelope.py::t", realtime=False) is None


def test_the_lane_takes_its_group_first_and_the_others_the_longest_file():
    queue = _queue(("tests/short.py", 3), (GROUP, 90), ("tests/long.py", 2), ("tests/many.py", 100))
    table = {"tests/long.py": 50.0}
    assert next_unit(LANE, queue, table) == GROUP
    assert next_unit("gw1", queue, table) == "tests/long.py"
    # without the table the guess goes by the count: many (100 tests) before short (3) and long (2)
    assert next_unit("gw2", queue, {}) == "tests/many.py"
    del queue[GROUP]
    assert next_unit(LANE, queue, table) == "tests/long.py"  # its group done, the lane computes too


def test_the_group_alone_waits_for_the_lane_unless_the_lane_is_gone():
    queue = _queue((GROUP, 5))
    assert next_unit("gw1", queue, {}) is None
    assert next_unit("gw1", queue, {}, lane_alive=False) == GROUP
    assert next_unit("gw1", _queue(), {}) is None


def _configure(monkeypatch, worker, loadgroup=True, refuse=False):
    """Run the plugin's configure hook as worker ``worker`` with ``os.nice`` recorded (or refused); its calls."""
    calls = []

    def nice(inc):
        if refuse:
            raise PermissionError("not allowed")
        calls.append(inc)
        return 0

    monkeypatch.setattr(worker_lanes.os, "nice", nice)
    monkeypatch.setattr(worker_lanes, "_raised", [0])
    if worker is None:
        monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    else:
        monkeypatch.setenv("PYTEST_XDIST_WORKER", worker)
    worker_lanes.pytest_configure(type("Config", (), {"option": type("Opt", (), {"loadgroup": loadgroup})()})())
    return calls


class _Item:
    def __init__(self, realtime):
        self.realtime = realtime

    def get_closest_marker(self, name):
        return object() if name == "realtime" and self.realtime else None


def test_only_the_lane_under_loadgroup_raises_its_priority_and_a_refusal_is_no_error(monkeypatch):
    assert _configure(monkeypatch, LANE) == [LANE_NICE] and LANE_NICE < 0
    assert _configure(monkeypatch, "gw1") == [] and _configure(monkeypatch, None) == []
    assert _configure(monkeypatch, LANE, loadgroup=False) == []
    assert _configure(monkeypatch, LANE, refuse=True) == [] and worker_lanes._raised == [0]
    assert nice_for("gw2") == 0


def test_the_lane_gives_its_priority_back_at_its_first_test_outside_the_group(monkeypatch):
    calls = _configure(monkeypatch, LANE)
    for realtime in (True, True, False, False):
        worker_lanes.pytest_runtest_setup(_Item(realtime))
    assert calls == [LANE_NICE, -LANE_NICE]  # raised once, lowered once, at the first computing test


class _Node:
    def __init__(self, name):
        self.gateway = type("Gateway", (), {"id": name})()
        self.shutting_down = False

    def shutdown(self):
        self.shutting_down = True


class _Base:
    """Stands in for xdist's scheduler: pops the first unit of its work queue for a node."""

    def __init__(self, queue, nodes):
        self.workqueue, self.sent = queue, []
        self.assigned_work = {node: {} for node in nodes}

    def _assign_work_unit(self, node):
        scope, tests = self.workqueue.popitem(last=False)
        self.sent.append((node.gateway.id, scope, len(tests)))


def test_the_scheduler_hands_out_by_the_rule_and_shuts_a_worker_down_when_only_the_group_is_left():
    lane, other = _Node(LANE), _Node("gw1")
    queue = _queue(("tests/short.py", 3), (GROUP, 90), ("tests/long.py", 2))
    scheduler = make_scheduler(_Base, {"tests/long.py": 50.0})(queue, [lane, other])
    assert scheduler._split_scope("tests/x.py::t@realtime") == GROUP
    scheduler._assign_work_unit(other)
    scheduler._assign_work_unit(other)
    assert scheduler.sent == [("gw1", "tests/long.py", 2), ("gw1", "tests/short.py", 3)]
    scheduler._assign_work_unit(other)  # the group is the lane's, which is running
    assert other.shutting_down and list(queue) == [GROUP]
    scheduler._assign_work_unit(lane)
    assert scheduler.sent[-1] == (LANE, GROUP, 90) and not queue


def test_a_group_of_files_goes_by_the_sum_of_its_files():
    queue = _queue(("tests/long.py", 2))
    queue["firmware"] = {"tests/firmware/a.py::t@firmware": False, "tests/firmware/b.py::t@firmware": False}
    table = {"tests/long.py": 50.0, "tests/firmware/a.py": 30.0, "tests/firmware/b.py": 30.0}
    assert next_unit("gw1", queue, table) == "firmware"  # 60 s against 50
    assert next_unit("gw1", queue, {**table, "tests/long.py": 70.0}) == "tests/long.py"
