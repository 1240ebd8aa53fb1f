"""The CPU ranking (tests/cpu_per_test.py) on rows made by hand: the sums, the order, the waits."""

from cpu_per_test import ranked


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
