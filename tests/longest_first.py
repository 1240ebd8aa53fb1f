"""The order the parallel suite hands out its files in: longest first, so no long file is started last.

xdist sends each worker a whole file at a time, by default in the order of their test counts, most first: a
file of a few long tests (a firmware build, a render of side-lit scenes) then goes out at the very end, and the
suite waits on it with the other worker idle. Longest-first (the classic rule for sharing jobs among
machines) leaves only short files for the end, where they even the workers out. The scheduler that uses this
order is ``worker_lanes.py``.

A file's length is its wall time on a light machine, kept in ``file_seconds.json`` beside this module and
written from a measured run by ``python tests/cpu_per_test.py --file-seconds run.jsonl``; a group of files
that runs on one worker, the sum of its files'. A file missing from the table (a new one, or one too short to
list) counts ``UNLISTED_S`` a test. The table only orders the files: a
stale one costs wall time, never a test.
"""

from __future__ import annotations

import json
import pathlib

TABLE = pathlib.Path(__file__).with_name("file_seconds.json")
UNLISTED_S = 0.05  # a test of a file too short to list: most of the suite's tests take a few ms to 0.1 s


def load_table(path: pathlib.Path = TABLE) -> dict[str, float]:
    """File (node id up to ``::``) to seconds; no table orders every file by its test count."""
    try:
        return {str(name): float(seconds) for name, seconds in json.loads(path.read_text()).items()}
    except FileNotFoundError:
        return {}


def unit_seconds(nodeids, table: dict[str, float]) -> float:
    """The expected wall time of a unit of work (a file, or a group of files): the table's seconds of each of its
    files, else ``UNLISTED_S`` for each of a file's tests."""
    files: dict[str, int] = {}
    for nodeid in nodeids:
        name = nodeid.split("::", 1)[0]
        files[name] = files.get(name, 0) + 1
    return sum(table.get(name, tests * UNLISTED_S) for name, tests in files.items())

