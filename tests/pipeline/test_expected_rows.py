"""An expectation is not rewritten from a dataset that lost frames, unless asked to."""

import json

import pytest

from ballplate.core.errors import DatasetError
from ballplate.pipeline.expected_rows import EXPECTED_NAME, refuse_shrinking


def _dataset(tmp_path, frames: int, expected: int | None, declared: int | None = None):
    d = tmp_path / "ds"
    d.mkdir()
    meta = {"format": "ballplate-dataset", **({"frames": declared} if declared is not None else {})}
    (d / "meta.json").write_text(json.dumps(meta))
    (d / "frames.jsonl").write_text("".join(json.dumps({"frame": i}) + "\n" for i in range(frames)))
    if expected is not None:
        rows = [json.dumps({"header": {}})] + [json.dumps({"frame": i}) for i in range(expected)]
        (d / EXPECTED_NAME).write_text("\n".join(rows) + "\n")
    return d


def test_as_many_frames_or_more_is_fine(tmp_path):
    refuse_shrinking(_dataset(tmp_path, frames=12, expected=10, declared=12))


def test_no_expectation_yet_is_fine(tmp_path):
    refuse_shrinking(_dataset(tmp_path, frames=3, expected=None, declared=10))


def test_fewer_frames_than_the_expectation_is_refused(tmp_path):
    d = _dataset(tmp_path, frames=7, expected=10)
    with pytest.raises(DatasetError, match=r"now has 7 readable frames and .*expected.jsonl holds 10 \(truncated\?\)"):
        refuse_shrinking(d)


def test_fewer_frames_than_the_meta_declares_is_refused_by_the_meta(tmp_path):
    d = _dataset(tmp_path, frames=7, expected=7, declared=9)
    with pytest.raises(DatasetError, match="now has 7 readable frames and its meta.json says 9"):
        refuse_shrinking(d)
