"""A replay's clock never runs backwards: a row timed before the previous one is skipped and reported, not replayed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from ballplate.sources.dataset_format import DatasetReader

DROP1 = Path(__file__).resolve().parents[2] / "datasets" / "drop1"


def test_rows_timed_before_their_predecessor_are_skipped_with_why(tmp_path):
    ds = tmp_path / "ds"
    ds.mkdir()
    shutil.copy(DROP1 / "meta.json", ds / "meta.json")
    rows = [json.loads(line) for line in (DROP1 / "frames.jsonl").read_text().splitlines()]
    rows[50]["t_s"], rows[51]["t_s"] = rows[51]["t_s"], rows[50]["t_s"]  # two frames swapped
    rows[100]["t_s"] = rows[10]["t_s"]  # one far in the past
    (ds / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    reader = DatasetReader(ds)
    times = [r["t_s"] for r in reader.rows()]
    assert len(times) == len(rows) - 2
    assert all(b >= a for a, b in zip(times, times[1:]))
    assert reader.bad_lines == 2 and all("time runs backwards" in why for why in reader.bad_reasons)
    assert reader.bad_reasons[0].startswith("line 52:") and reader.bad_reasons[1].startswith("line 101:")


def test_the_committed_datasets_run_forwards():
    for name in ("run1", "drop1"):
        reader = DatasetReader(DROP1.parent / name)
        assert sum(1 for _ in reader.rows()) > 0 and reader.bad_lines == 0
