"""The real-time rerun rule (tests/realtime_runs.py): a failure is rerun only when the machine stalled.

Each case is a small suite run in a child pytest. A machine stall is made as a descheduled VM makes one: a
helper process stops the test process and its watch with SIGSTOP for 300 ms and lets them go on. A busy test
process (400 ms of holding the interpreter lock, as a long C call in code under test might) is not a
stall: that failure is reported at once.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import realtime_runs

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
import os
import subprocess
import sys
import time
from pathlib import Path

import gil_hold
import pytest

import realtime_runs

STOPPER = (
    "import os, signal, sys, time\\n"
    "pids = [int(p) for p in sys.argv[1:]]\\n"
    "for p in pids: os.kill(p, signal.SIGSTOP)\\n"
    "time.sleep(0.3)\\n"
    "for p in pids: os.kill(p, signal.SIGCONT)\\n")


def attempt(name):
    count = Path(name)
    n = int(count.read_text()) + 1 if count.exists() else 1
    count.write_text(str(n))
    return n


def stall():
    # the machine stops 300 ms: this process and its watch, stopped by a process that goes on
    pids = [os.getpid(), realtime_runs.WATCH.pid]
    subprocess.run([sys.executable, "-S", "-c", STOPPER, *map(str, pids)], check=True)


def hold_the_gil():
    Path("held").write_text(repr(gil_hold.hold_the_gil(0.4)))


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


@pytest.mark.realtime
def test_a_busy_test_process_is_not_a_stall():
    attempt("e")
    hold_the_gil()
    assert False, "the code under test held the interpreter"
"""


def test_a_failure_is_rerun_only_when_the_machine_stalled(tmp_path):
    (tmp_path / "conftest.py").write_text(CONFTEST)
    (tmp_path / "test_cases.py").write_text(BODY)
    env = {k: v for k, v in os.environ.items() if k != "PYTEST_ADDOPTS"}  # not the outer run's options
    out = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:randomly", "-p", "no:cacheprovider", "-rA",
                          "-o", "addopts=", "test_cases.py"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300, env=env)
    text = out.stdout + out.stderr
    counts = {name: int((tmp_path / name).read_text()) for name in "abcde"}
    assert counts == {"a": 2, "b": 1, "c": 1, "d": 3, "e": 1}, (counts, text)
    # a thread in the test process waited the whole hold: an in-process watch would have read a stall
    assert float((tmp_path / "held").read_text()) > 2 * realtime_runs.STALL_S
    assert re.search(r"PASSED test_cases.py::test_stalled_then_passes", text), text
    assert re.search(r"FAILED test_cases.py::test_fails_on_a_running_machine", text), text
    assert re.search(r"FAILED test_cases.py::test_unmarked_is_not_rerun", text), text
    assert re.search(r"FAILED test_cases.py::test_a_busy_test_process_is_not_a_stall", text), text
    assert re.search(r"SKIPPED .*the machine stalled in each of 3 attempts \(worst \d+, \d+, \d+ ms\)", text), text
    assert re.search(r"attempt 1 failed while the machine stalled \d+ ms", text), text
    assert re.search(r"3 failed, 1 passed, 1 skipped", text), text
    assert out.returncode == 1
