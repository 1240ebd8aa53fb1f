"""CPU seconds per test and per file: what the suite costs, not how long it waited on a busy machine.

Wall time on a shared machine is mostly the other processes; CPU time is the work a test asks for. Passed to
pytest as a plugin (``-p`` loads it before ``conftest.py`` puts ``tests/`` on ``sys.path``, hence ``PYTHONPATH``),
it appends one JSON line per test to ``$CPU_PER_TEST_OUT`` (default: ``cpu_per_test.jsonl`` in the temp folder):
the test process's own CPU (``time.process_time``, every thread) over the test's set-up, call and tear-down, the
CPU of the child processes reaped meanwhile (``RUSAGE_CHILDREN``: a command run with ``subprocess``, a pool's
workers when the pool closes, grandchildren their parents waited for), its wall time, which process ran it
when (the xdist worker, the start and end on the machine's clock), and whether it failed. A module fixture counts with the first test
that uses it, a session fixture's tear-down with the last test of the run.

    PYTHONPATH=tests python -m pytest -n 0 -p cpu_per_test tests/calibration
    python tests/cpu_per_test.py /tmp/cpu_per_test.jsonl      # ranked by CPU, then the files by their waits
    python tests/cpu_per_test.py --timeline /tmp/cpu_per_test.jsonl   # per worker: busy, idle at the end, last files
    python tests/cpu_per_test.py --file-seconds /tmp/cpu_per_test.jsonl > tests/file_seconds.json

The timeline says where a worker of a parallel run sat idle: the suite ends with its last worker, so a file
started late on one worker while the other has run dry is wall time no CPU cut elsewhere gives back.
``--file-seconds`` writes the table the parallel suite orders its files by, longest first (``longest_first.py``).

Lines are appended as each test ends, so a run cut short by a timeout keeps what it measured.
"""

from __future__ import annotations

import collections
import json
import os
import resource
import sys
import tempfile
import time

import pytest


def _children_cpu() -> float:
    """User + system seconds of every child process reaped so far."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


_FAILED: set[str] = set()  # the tests of this process whose set-up, call or tear-down failed


def pytest_runtest_logreport(report):
    if report.failed:
        _FAILED.add(report.nodeid)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    cpu, children, wall, start = time.process_time(), _children_cpu(), time.perf_counter(), time.time()
    yield
    row = {"id": item.nodeid, "cpu": time.process_time() - cpu, "child": _children_cpu() - children,
           "wall": time.perf_counter() - wall, "worker": os.environ.get("PYTEST_XDIST_WORKER", "main"),
           "start": start, "end": time.time(), "failed": item.nodeid in _FAILED}
    path = os.environ.get("CPU_PER_TEST_OUT") or os.path.join(tempfile.gettempdir(), "cpu_per_test.jsonl")
    with open(path, "a") as out:
        out.write(json.dumps(row) + "\n")


def _by_file(rows: list[dict]) -> dict:
    """Per file: [own CPU, child CPU, tests, wall]."""
    files: dict = collections.defaultdict(lambda: [0.0, 0.0, 0, 0.0])
    for row in rows:
        f = files[row["id"].split("::")[0]]
        f[0] += row["cpu"]
        f[1] += row["child"]
        f[2] += 1
        f[3] += row["wall"]
    return files


def ranked(rows: list[dict], top: int = 40) -> str:
    """The files, then the tests, by CPU (own + children), largest first, with the total; then the files by
    the wall time they spent waiting (wall less CPU: the real-time runs' clock, a timeout run out), which a
    worker more overlaps but less CPU does not shorten."""
    files = _by_file(rows)
    lines = [f"{len(rows)} tests: {sum(r['cpu'] for r in rows):.1f} CPU-s in the test process, "
             f"{sum(r['child'] for r in rows):.1f} in child processes", "  own  child  tests  file"]
    for name, (own, child, n, _) in sorted(files.items(), key=lambda kv: -(kv[1][0] + kv[1][1]))[:top]:
        lines.append(f"{own:5.1f} {child:6.1f} {n:6d}  {name}")
    lines.append("  own  child  test")
    for row in sorted(rows, key=lambda r: -(r["cpu"] + r["child"]))[:top]:
        lines.append(f"{row['cpu']:5.2f} {row['child']:6.2f}  {row['id']}")
    lines.append(" wall    cpu   wait  file")
    waits = {name: (wall, own + child, wall - own - child) for name, (own, child, _, wall) in files.items()}
    for name, (wall, cpu, wait) in sorted(waits.items(), key=lambda kv: -kv[1][2])[:top]:
        lines.append(f"{wall:5.1f} {cpu:6.1f} {wait:6.1f}  {name}")
    return "\n".join(lines)


def _file_spans(rows: list[dict]) -> list[tuple[str, float, float]]:
    """Each file's (name, first start, last end) on one worker, in the order they started."""
    spans: dict = {}
    for row in rows:
        name = row["id"].split("::")[0]
        first, last = spans.get(name, (row["start"], row["end"]))
        spans[name] = (min(first, row["start"]), max(last, row["end"]))
    return sorted(((name, a, b) for name, (a, b) in spans.items()), key=lambda span: span[1])


def timeline(rows: list[dict], last: int = 5) -> str:
    """Per worker, from the first test's start on any worker: the span it ran tests over, its busy time (the sum
    of its tests' walls), the time it sat idle after its last test while another still ran, and its ``last``
    files with their start and length (seconds from the first start). Rows without a clock
    (``start``) are left out."""
    timed = [row for row in rows if "start" in row]
    if not timed:
        return "no timed rows"
    origin, finish = min(r["start"] for r in timed), max(r["end"] for r in timed)
    lines = [f"{len(timed)} timed tests over {finish - origin:.1f} s", "worker   busy    end   idle  last files"]
    for worker in sorted({r["worker"] for r in timed}):
        mine = [r for r in timed if r["worker"] == worker]
        end = max(r["end"] for r in mine) - origin
        files = ", ".join(f"{name.split('/')[-1]} @{a - origin:.0f} +{b - a:.0f}"
                          for name, a, b in _file_spans(mine)[-last:])
        lines.append(f"{worker:6s} {sum(r['wall'] for r in mine):6.1f} {end:6.1f} {finish - origin - end:6.1f}  {files}")
    lines += [f"failed on {r['worker']} @{r['start'] - origin:.0f}: {r['id']}" for r in timed if r.get("failed")]
    return "\n".join(lines)


def file_seconds(rows: list[dict], floor_s: float = 1.0) -> str:
    """The files whose tests' walls sum to ``floor_s`` or more, as JSON (file to seconds, one decimal), longest
    first: the table ``longest_first.py`` orders the parallel suite by. Shorter files are left to its per-test
    guess."""
    walls = {name: wall for name, (_, _, _, wall) in _by_file(rows).items() if wall >= floor_s}
    ordered = sorted(walls.items(), key=lambda kv: -kv[1])
    return "{\n" + ",\n".join(f"  {json.dumps(name)}: {wall:.1f}" for name, wall in ordered) + "\n}"


REPORTS = {"--timeline": timeline, "--file-seconds": file_seconds}

if __name__ == "__main__":
    args = sys.argv[1:]
    report = REPORTS.get(args[0] if args else "", ranked)
    paths = args[1:] if report is not ranked else args
    measured = [json.loads(line) for path in paths for line in open(path) if line.strip()]
    print(report(measured))
