"""The CPU ranking and the workers' timeline (tests/cpu_per_test.py) on rows made by hand: the sums, the order,
the waits, the idle tails."""

import json

from cpu_per_test import file_seconds, ranked, timeline


def _row(test, cpu, child, wall):
    return {"id": test, "cpu": cpu, "child": child, "wall": wall}


def test_files_and_tests_rank_by_cpu_and_files_by_their_waits():
    rows = [_row("tests/a/test_x.py::one", 1.0, 0.5, 2.0), _row("tests/a/test_x.py::two", 0.5, 0.0, 0.5),
            _row("tests/b/test_y.py::slow", 0.2, 0.3, 9.5), _row("tests/c/test_z.py::busy", 3.0, 0.0, 3.0)]
    lines = ranked(rows).splitlines()
    assert lines[0] == "4 tests: 4.7 CPU-s in the test process, 0.8 in child processes"
    files = lines[2:5]  # by CPU: z 3.0, x 2.0 (1.5 + 0.5 over two tests), y 0.5
    assert [f.split()[-1] for f in files] == ["tests/c/test_z.py", "tests/a/test_x.py", "tests/b/test_y.py"]
    assert files[1].split()[:3] == ["1.5", "0.5", "2"]
    tests = lines[6:10]
    assert [t.split()[-1] for t in tests] == ["tests/c/test_z.py::busy", "tests/a/test_x.py::one",
                                              "tests/a/test_x.py::two", "tests/b/test_y.py::slow"]
    waits = lines[11:]  # wall less CPU: y 9.5 - 0.5 = 9.0, x 2.5 - 2.0 = 0.5, z 0
    assert [w.split() for w in waits] == [["9.5", "0.5", "9.0", "tests/b/test_y.py"],
                                          ["2.5", "2.0", "0.5", "tests/a/test_x.py"],
                                          ["3.0", "3.0", "0.0", "tests/c/test_z.py"]]


def test_top_keeps_the_largest():
    rows = [_row(f"tests/t/test_{k}.py::t", float(k), 0.0, float(k)) for k in range(5)]
    lines = ranked(rows, top=2).splitlines()
    assert [ln.split()[-1] for ln in lines[2:4]] == ["tests/t/test_4.py", "tests/t/test_3.py"]
    assert lines[4].split() == ["own", "child", "test"]


def _timed(test, worker, start, end):
    return {"id": test, "cpu": 0.0, "child": 0.0, "wall": end - start, "worker": worker, "start": start, "end": end}


def test_the_timeline_gives_each_workers_busy_time_its_idle_tail_and_its_last_files():
    # gw0 runs a 2 s file then a 30 s one from 1000 s; gw1 runs three 1 s tests of one file and stops at 1004 s
    rows = [_timed("tests/a/test_short.py::t", "gw0", 1000.0, 1002.0),
            _timed("tests/a/test_long.py::t", "gw0", 1002.0, 1032.0),
            _timed("tests/b/test_y.py::one", "gw1", 1001.0, 1002.0),
            _timed("tests/b/test_y.py::two", "gw1", 1002.0, 1003.0),
            _timed("tests/b/test_y.py::three", "gw1", 1003.0, 1004.0),
            {"id": "tests/c/test_old.py::t", "cpu": 1.0, "child": 0.0, "wall": 1.0}]  # no clock: left out
    lines = timeline(rows).splitlines()
    assert lines[0] == "5 timed tests over 32.0 s"
    # busy 32, ends at 32 s, no idle; files by start, seconds from the first start
    assert lines[2] == "gw0      32.0   32.0    0.0  test_short.py @0 +2, test_long.py @2 +30"
    # busy 3 over one file from 1 s to 4 s, idle for the 28 s gw0 still ran
    assert lines[3] == "gw1       3.0    4.0   28.0  test_y.py @1 +3"


def test_the_timeline_names_the_failed_tests_with_their_worker_and_start():
    rows = [_timed("tests/a/test_x.py::ok", "gw0", 100.0, 101.0),
            {**_timed("tests/a/test_x.py::bad", "gw1", 103.0, 104.0), "failed": True}]
    assert timeline(rows).splitlines()[-1] == "failed on gw1 @3: tests/a/test_x.py::bad"


def test_the_timeline_keeps_the_last_files_and_says_when_nothing_was_timed():
    rows = [_timed(f"tests/t/test_{k}.py::t", "main", float(k), k + 1.0) for k in range(4)]
    assert timeline(rows, last=2).splitlines()[2].endswith("test_2.py @2 +1, test_3.py @3 +1")
    assert timeline([{"id": "x::y", "cpu": 0.0, "child": 0.0, "wall": 1.0}]) == "no timed rows"


def test_the_file_seconds_table_lists_the_files_past_the_floor_longest_first():
    rows = [_row("tests/a/test_x.py::one", 0.0, 0.0, 0.75), _row("tests/a/test_x.py::two", 0.0, 0.0, 0.5),
            _row("tests/b/test_y.py::t", 0.0, 0.0, 9.5), _row("tests/c/test_z.py::t", 0.0, 0.0, 0.5)]
    # x sums to 1.25 s over its two tests, y 9.5 s; z's 0.5 s is under the 1 s floor
    assert json.loads(file_seconds(rows)) == {"tests/b/test_y.py": 9.5, "tests/a/test_x.py": 1.2}
    assert list(json.loads(file_seconds(rows))) == ["tests/b/test_y.py", "tests/a/test_x.py"]
    assert json.loads(file_seconds(rows, floor_s=0.4)) == {"tests/b/test_y.py": 9.5, "tests/a/test_x.py": 1.2,
                                                           "tests/c/test_z.py": 0.5}
