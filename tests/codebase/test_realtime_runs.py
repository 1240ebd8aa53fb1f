"""The real-time rerun rule (tests/realtime_runs.py): a failure is rerun only when the machine stalled.

Each case is a small suite run in a child pytest; a stall is made by holding the GIL in one C call (a sort
of a long list), which stops the watch's thread as a descheduled machine would.
"""

import re
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]

CONFTEST = f"""
import sys
sys.path.insert(0, {str(TESTS)!r})
import realtime_runs

def pytest_configure(config):
    config.pluginmanager.register(realtime_runs, "realtime-runs")
    config.addinivalue_line("markers", "realtime: test")
"""

BODY = """
import random
from pathlib import Path

import pytest

LONG = [random.random() for _ in range(1_500_000)]


def attempt(name):
    count = Path(name)
    n = int(count.read_text()) + 1 if count.exists() else 1
    count.write_text(str(n))
    return n


def stall():
    sorted(LONG)  # one C call holding the GIL for several hundred ms


@pytest.mark.realtime
def test_stalled_then_passes(tmp_path):
    assert not any(tmp_path.iterdir())  # every attempt has its own tmp_path
    (tmp_path / "x").write_text("")
    if attempt("a") == 1:
        stall()
        assert False, "failed during a stall"


@pytest.mark.realtime
def test_fails_on_a_running_machine():
    attempt("b")
    assert False, "a real failure"


def test_unmarked_is_not_rerun():
    attempt("c")
    stall()
    assert False


@pytest.mark.realtime
def test_always_stalled():
    attempt("d")
    stall()
    assert False
"""


def test_a_failure_is_rerun_only_when_the_machine_stalled(tmp_path):
    (tmp_path / "conftest.py").write_text(CONFTEST)
    (tmp_path / "test_cases.py").write_text(BODY)
    out = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:randomly", "-p", "no:cacheprovider", "-rA",
                          "-o", "addopts=", "test_cases.py"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    text = out.stdout + out.stderr
    counts = {name: int((tmp_path / name).read_text()) for name in "abcd"}
    assert counts == {"a": 2, "b": 1, "c": 1, "d": 3}, (counts, text)
    assert re.search(r"PASSED test_cases.py::test_stalled_then_passes", text), text
    assert re.search(r"FAILED test_cases.py::test_fails_on_a_running_machine", text), text
    assert re.search(r"FAILED test_cases.py::test_unmarked_is_not_rerun", text), text
    assert re.search(r"SKIPPED .*the machine stalled in each of 3 attempts \(worst \d+, \d+, \d+ ms\)", text), text
    assert re.search(r"attempt 1 failed while the machine stalled \d+ ms", text), text
    assert re.search(r"2 failed, 1 passed, 1 skipped", text), text
    assert out.returncode == 1
