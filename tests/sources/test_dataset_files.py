"""Datasets on disk: which folders are datasets, and their whole frames counted as they really are."""

import json

from ballplate.sources.dataset_files import complete_rows, datasets_under, declared_frames


def _dataset(root, name, meta, frames: bytes = b""):
    d = root / name
    d.mkdir()
    (d / "meta.json").write_text(meta if isinstance(meta, str) else json.dumps(meta))
    (d / "frames.jsonl").write_bytes(frames)
    return d


def test_only_ballplate_datasets_are_found_in_name_order(tmp_path):
    b = _dataset(tmp_path, "b", {"format": "ballplate-dataset"})
    a = _dataset(tmp_path, "a", {"format": "ballplate-dataset"})
    _dataset(tmp_path, "board", {"format": "board-images"})
    _dataset(tmp_path, "broken", "{not json")
    (tmp_path / "loose").mkdir()
    assert datasets_under(tmp_path) == [a, b]


def test_a_cut_off_or_corrupt_line_is_not_a_frame(tmp_path):
    rows = b'{"frame": 0}\n\n{"frame": 1}\n{"fra' + b"\n" + b'{"frame": 3}\n{"frame": 4'
    d = _dataset(tmp_path, "d", {"format": "ballplate-dataset", "frames": 5}, rows)
    assert complete_rows(d) == 3  # 0, 1 and 3; the half line in the middle and the cut-off last one are not
    assert declared_frames(d) == 5
    assert complete_rows(tmp_path / "nothing") == 0


def test_a_meta_without_a_whole_frame_count_declares_none(tmp_path):
    assert declared_frames(_dataset(tmp_path, "a", {"format": "ballplate-dataset"})) is None
    assert declared_frames(_dataset(tmp_path, "b", {"frames": "420"})) is None
    assert declared_frames(_dataset(tmp_path, "c", "[1, 2]")) is None  # not an object
    assert declared_frames(_dataset(tmp_path, "d", "{")) is None
