"""The parallel suite's file order (tests/longest_first.py): longest first by the table, a guess for the rest."""

import json

import pytest
from longest_first import UNLISTED_S, load_table, unit_seconds


def test_listed_files_take_the_tables_seconds_and_the_rest_a_guess_a_test():
    table = {"tests/a.py": 30.0}
    assert unit_seconds(["tests/a.py::one", "tests/a.py::two[x]"], table) == 30.0
    assert unit_seconds([f"tests/b.py::t{k}" for k in range(200)], table) == pytest.approx(200 * UNLISTED_S)


def test_a_group_of_files_is_the_sum_of_its_files():
    # a group's node ids carry xdist's "@group": the file is still what comes before the first "::"
    group = ["tests/f/a.py::t@fw", "tests/f/a.py::u[1]@fw", "tests/f/b.py::t@fw", "tests/f/c.py::t@fw"]
    assert unit_seconds(group, {"tests/f/a.py": 40.0, "tests/f/b.py": 20.0}) == pytest.approx(60.0 + UNLISTED_S)


def test_a_missing_table_is_an_empty_one_and_a_table_reads_back(tmp_path):
    assert load_table(tmp_path / "none.json") == {}
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"tests/a.py": 3}))
    assert load_table(path) == {"tests/a.py": 3.0}
