"""The dataset format field by field, in process and fast: every check's bounds and message, the exact
row a writer stores, when rows reach the OS (by count, by time, before an image, by the idle timer),
and what the reader makes of each row. The SIGKILL tests (tests/sources/test_record_dataset.py,
tests/sources/test_dataset_crash_safety.py) show the same on a killed process; these pin the rules themselves."""

import json
import math
import os
import time
from types import SimpleNamespace

import numpy as np
import pytest

import ballplate.sources.dataset_format as df
from ballplate.core.errors import DatasetError
from ballplate.core.types import Block, Observation, PoseCommand, TiltCommand
from ballplate.sources.dataset_format import DatasetReader, DatasetWriter, RowError, check_row

pytestmark = pytest.mark.exact

META = {"source": {"kind": "test"}, "fps": 60.0, "width_px": 32, "height_px": 24, "synthetic": True}
ROW = {"frame": 3, "t_s": 0.05, "detected": 1, "u_px": 10.0, "v_px": 5.0,
       "blocks": [{"sig": 1, "x": 10.0, "y": 5.0, "w": 4, "h": 4}]}


def row(**changes):
    r = dict(ROW, **changes)
    return {k: v for k, v in r.items() if v is not ...}


def reason(r, root=None):
    with pytest.raises(RowError) as e:
        check_row(r, root)
    return str(e.value)


def on_disk(path):
    """Rows the OS has (what a reader or a crash would see), not what sits in the writer's buffer."""
    return (path / "frames.jsonl").read_bytes().count(b"\n")


# ------------------------------------------------------------------ row checks
def test_a_good_row_is_returned_as_it_is():
    r = row()
    assert check_row(r) is r
    full = row(received_t_s=1.5, roll_deg=90, pitch_deg=-90, truth={"x_mm": 1}, image="frames/000003.png",
               blocks=[{"sig": 0xFFFF, "x": -1e6, "y": 1e6, "w": 0, "h": 1e6, "angle": -360, "index": 2**31 - 1,
                        "age": 0}, {"sig": 0, "x": 0, "y": 0, "w": 1, "h": 1, "angle": 360}])
    assert check_row(full) is full
    assert check_row(row(detected=0, u_px=None, v_px=None, blocks=None)) is not None
    for det in (0, 1, True, False):
        check_row(row(detected=det))
    check_row(row(detected=...))  # absent: 0
    check_row(row(frame=2**31 - 1, t_s=-1e9))
    check_row(row(frame=0, t_s=1e9, u_px=-1e6, v_px=1e6))
    check_row(row(frame=7.0))  # an integral float is an integer


def test_each_field_out_of_range_is_named_with_its_bounds():
    assert reason([1]) == "not a JSON object"
    assert reason(row(frame=...)) == "frame None is not an integer in [0, 2147483647]"
    assert reason(row(frame=-1)) == "frame -1 is not an integer in [0, 2147483647]"
    assert reason(row(frame=2**31)) == "frame 2147483648 is not an integer in [0, 2147483647]"
    assert reason(row(frame=True)) == "frame True is not an integer in [0, 2147483647]"
    assert reason(row(frame=1.5)) == "frame 1.5 is not an integer in [0, 2147483647]"
    assert reason(row(t_s=...)) == "t_s missing"
    assert reason(row(t_s=1e9 + 1)) == "t_s 1000000001.0 is not a finite number in [-1e+09, 1e+09]"
    assert reason(row(t_s=-1e9 - 1)) == "t_s -1000000001.0 is not a finite number in [-1e+09, 1e+09]"
    assert reason(row(t_s=True)) == "t_s True is not a finite number in [-1e+09, 1e+09]"
    assert reason(row(t_s="1")) == "t_s '1' is not a finite number in [-1e+09, 1e+09]"
    assert reason(row(t_s=math.inf)) == "t_s inf is not a finite number in [-1e+09, 1e+09]"
    assert reason(row(t_s=math.nan)) == "t_s nan is not a finite number in [-1e+09, 1e+09]"
    assert reason(row(detected=2)) == "detected 2 is not 0 or 1"
    assert reason(row(detected=1.0)) == "detected 1.0 is not 0 or 1"
    assert reason(row(detected=None)) == "detected None is not 0 or 1"
    assert reason(row(u_px=1e6 + 1)) == "u_px 1000001.0 is not a finite number in [-1e+06, 1e+06]"
    assert reason(row(v_px=-1e6 - 1)) == "v_px -1000001.0 is not a finite number in [-1e+06, 1e+06]"
    assert reason(row(received_t_s=1e9 + 0.5)) == ("received_t_s 1000000000.5 is not a finite number in "
                                                   "[-1e+09, 1e+09]")
    assert reason(row(received_t_s=-1e9 - 0.5)) == ("received_t_s -1000000000.5 is not a finite number in "
                                                    "[-1e+09, 1e+09]")
    check_row(row(received_t_s=1e9))
    check_row(row(received_t_s=-1e9))
    assert reason(row(roll_deg=90.5)) == "roll_deg 90.5 is not a finite number in [-90, 90]"
    assert reason(row(pitch_deg=-90.5)) == "pitch_deg -90.5 is not a finite number in [-90, 90]"
    assert reason(row(blocks={"sig": 1})) == "blocks {'sig': 1} is not a list"
    assert reason(row(truth=[1])) == "truth [1] is not an object"
    assert reason(row(image="")) == "image '' is not a file name"
    assert reason(row(image=5)) == "image 5 is not a file name"


@pytest.mark.parametrize("block,why", [
    (5, "blocks: 5 is not a block object"),
    ({"x": 1, "y": 1, "w": 1, "h": 1}, "blocks: sig None is not an integer in [0, 65535]"),
    ({"sig": 65536, "x": 1, "y": 1, "w": 1, "h": 1}, "blocks: sig 65536 is not an integer in [0, 65535]"),
    ({"sig": -1, "x": 1, "y": 1, "w": 1, "h": 1}, "blocks: sig -1 is not an integer in [0, 65535]"),
    ({"sig": 1, "x": 1e6 + 1, "y": 1, "w": 1, "h": 1}, "blocks: x 1000001.0 is not a finite number in [-1e+06, 1e+06]"),
    ({"sig": 1, "x": -1e6 - 1, "y": 1, "w": 1, "h": 1},
     "blocks: x -1000001.0 is not a finite number in [-1e+06, 1e+06]"),
    ({"sig": 1, "x": 1, "y": 1e6 + 1, "w": 1, "h": 1}, "blocks: y 1000001.0 is not a finite number in [-1e+06, 1e+06]"),
    ({"sig": 1, "x": 1, "y": -1e6 - 1, "w": 1, "h": 1},
     "blocks: y -1000001.0 is not a finite number in [-1e+06, 1e+06]"),
    ({"sig": 1, "x": 1, "y": 1, "w": -1, "h": 1}, "blocks: w -1 is not a finite number in [0, 1e+06]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1e6 + 1, "h": 1}, "blocks: w 1000001.0 is not a finite number in [0, 1e+06]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": -1}, "blocks: h -1 is not a finite number in [0, 1e+06]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1e6 + 1}, "blocks: h 1000001.0 is not a finite number in [0, 1e+06]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1, "angle": 361}, "blocks: a 361 is not a finite number in [-360, 360]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1, "angle": -361},
     "blocks: a -361 is not a finite number in [-360, 360]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1, "angle": None}, "blocks: a missing"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1, "index": -1}, "blocks: index -1 is not an integer in [0, 2147483647]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1, "index": 2**31},
     "blocks: index 2147483648 is not an integer in [0, 2147483647]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1, "age": -1}, "blocks: age -1 is not an integer in [0, 2147483647]"),
    ({"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1, "age": 2**31},
     "blocks: age 2147483648 is not an integer in [0, 2147483647]"),
])
def test_each_block_field_out_of_range(block, why):
    assert reason(row(blocks=[{"sig": 1, "x": 1, "y": 1, "w": 1, "h": 1}, block])) == why


def test_image_paths_must_stay_inside_the_dataset(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    check_row(row(image="frames/000003.png"), root)
    check_row(row(image="frames/../frames/000003.png"), root)
    check_row(row(image="../ds/frames/x.png"), root)  # leaves and comes back: still inside
    assert reason(row(image="../other/x.png"), root) == "image '../other/x.png' is outside the dataset folder"
    inside = str(root / "frames" / "x.png")
    assert reason(row(image=inside), root) == f"image {inside!r} is outside the dataset folder"  # absolute
    check_row(row(image="../../anything.png"))  # no root: not checked
    check_row(row(image=None), root)


# ------------------------------------------------------------------ metadata checks
def _meta_dir(tmp_path, **changes):
    path = tmp_path / "d"
    with DatasetWriter(path, META):
        pass
    meta = json.loads((path / "meta.json").read_text())
    meta.update(changes)
    (path / "meta.json").write_text(json.dumps(meta))
    return path


@pytest.mark.parametrize("key,value,what", [
    ("fps", True, "expected a frame rate in (0, 100000] or null"),
    ("fps", 0, "expected a frame rate in (0, 100000] or null"),
    ("fps", 100001, "expected a frame rate in (0, 100000] or null"),
    ("fps", "inf", "expected a frame rate in (0, 100000] or null"),
    ("width_px", 0, "expected a positive integer or null"),
    ("width_px", 100001, "expected a positive integer or null"),
    ("height_px", True, "expected a positive integer or null"),
    ("height_px", 2.0, "expected a positive integer or null"),
    ("frames_dir", "images", "expected 'frames' or null"),
    ("complete", 1, "expected true or false"),
    ("synthetic", "no", "expected true or false"),
    ("frames", -1, "expected a row count"),
    ("frames", True, "expected a row count"),
    ("frames", 2.0, "expected a row count"),
    ("rig", 5, "expected an object, a string or null"),
    ("calibration", [1], "expected an object, a string or null"),
    ("mapping", 1.5, "expected an object, a string or null"),
    ("source", True, "expected an object, a string or null"),
])
def test_each_bad_meta_field_is_one_error_naming_it(tmp_path, key, value, what):
    path = _meta_dir(tmp_path, **{key: value})
    with pytest.raises(DatasetError) as e:
        DatasetReader(path)
    assert str(e.value) == f"{path / 'meta.json'}: {key} {value!r}: {what}"


def test_meta_at_the_edges_of_its_ranges_is_accepted(tmp_path):
    path = _meta_dir(tmp_path, fps=100000, width_px=100000, height_px=1, frames_dir="frames", complete=True,
                     synthetic=False, frames=0, rig="default", calibration={"path": "x"}, mapping=None, source="s")
    r = DatasetReader(path)
    assert r.fps == 100000.0 and isinstance(r.fps, float) and r.complete is True
    path2 = _meta_dir(tmp_path / "b", fps=None, width_px=None, frames_dir=None, complete=None, frames=None, rig=None)
    r2 = DatasetReader(path2)
    assert r2.fps is None and r2.complete is False
    assert DatasetReader(_meta_dir(tmp_path / "c", fps=0.5)).fps == 0.5
    assert DatasetReader(_meta_dir(tmp_path / "e", fps=30)).fps == 30.0


def test_reader_errors_are_one_line_each(tmp_path):
    with pytest.raises(DatasetError) as e:
        DatasetReader(tmp_path / "none")
    assert str(e.value) == f"{tmp_path / 'none'}: no such dataset"
    with pytest.raises(DatasetError) as e:
        DatasetReader(tmp_path)
    assert str(e.value) == f"{tmp_path}: not a dataset (no meta.json)"
    (tmp_path / "meta.json").mkdir()
    with pytest.raises(DatasetError, match="not a dataset"):  # a folder named meta.json is not a file
        DatasetReader(tmp_path)
    (tmp_path / "meta.json").rmdir()
    meta = tmp_path / "meta.json"
    for text in ("[1]", json.dumps({"format": "other"}), json.dumps({"format_version": 1})):
        meta.write_text(text)
        with pytest.raises(DatasetError) as e:
            DatasetReader(tmp_path)
        assert str(e.value) == f"{meta}: not a ballplate-dataset metadata file"
    meta.write_text(json.dumps({"format": "ballplate-dataset"}))
    with pytest.raises(DatasetError) as e:
        DatasetReader(tmp_path)
    assert str(e.value) == f"{meta}: format version None not supported (this build reads version 1)"
    meta.write_bytes(b"\xff\xfe{")
    with pytest.raises(DatasetError, match="unreadable metadata"):
        DatasetReader(tmp_path)
    meta.write_text("[" * 100000)
    with pytest.raises(DatasetError, match="unreadable metadata"):
        DatasetReader(tmp_path)
    meta.write_text(json.dumps({"format": "ballplate-dataset", "format_version": 1}))
    with pytest.raises(DatasetError) as e:
        DatasetReader(tmp_path)
    assert str(e.value) == f"{tmp_path}: no frames.jsonl"
    (tmp_path / "frames.jsonl").write_text("")
    r = DatasetReader(tmp_path)
    assert r.bad_lines == 0 and r.bad_reasons == [] and len(r) == 0 and r.line_count() == 0


# ------------------------------------------------------------------ the writer
def test_writer_meta_and_the_exact_row(tmp_path):
    path = tmp_path / "deep" / "run"  # parents are made
    w = DatasetWriter(path, dict(META, complete=True, frames_dir="x"), jpeg_quality=80.7)
    meta = json.loads((path / "meta.json").read_text())
    # the caller's meta as given, but the writer's word on completeness and the image folder
    assert meta["format"] == "ballplate-dataset" and meta["format_version"] == 1
    assert meta["complete"] is False and meta["frames_dir"] is None
    assert meta["source"] == {"kind": "test"} and meta["fps"] == 60.0 and meta["synthetic"] is True
    created = meta["created_utc"]
    assert len(created) == len("2024-01-01T00:00:00+00:00") and created.endswith("+00:00")
    assert not (path / "frames").exists()
    assert w.jpeg_quality == 80 and w.frames == 0 and w.save_frames is None
    w.write_frame(Observation(t=np.float32(0.5), frame_index=np.int64(7), pixel=(np.float64(1.5), 2),
                              blocks=[Block(3, 1.5, 2.0, 4.0, 5.0, 10.0, 2, 9)], truth={"u_px": 1.25},
                              received_t=3), roll_deg=np.float64(1.0), steps=np.array([1, 2]), tag=(1, 2))
    w.write_frame(Observation(t=1, frame_index=8, pixel=(math.nan, math.inf)))
    w.write_frame(Observation(t=2, frame_index=9, pixel=None, frame=np.zeros((2, 2, 3), np.uint8)))
    assert w.frames == 3
    w.close(ended="done", frames=99)
    lines = (path / "frames.jsonl").read_text().splitlines()
    assert lines[0] == ('{"frame":7,"t_s":0.5,"detected":1,"u_px":1.5,"v_px":2.0,"blocks":[{"sig":3,"x":1.5,'
                        '"y":2.0,"w":4.0,"h":5.0,"angle":10.0,"index":2,"age":9}],"received_t_s":3.0,'
                        '"truth":{"u_px":1.25},"roll_deg":1.0,"steps":[1,2],"tag":[1,2]}')
    assert lines[1] == '{"frame":8,"t_s":1.0,"detected":1,"u_px":null,"v_px":null,"blocks":[]}'
    assert lines[2] == '{"frame":9,"t_s":2.0,"detected":0,"u_px":null,"v_px":null,"blocks":[]}'  # no image kept
    meta = json.loads((path / "meta.json").read_text())
    assert meta["complete"] is True and meta["frames"] == 3 and meta["ended"] == "done"
    assert meta["created_utc"] == created
    w.close(ended="again")  # idempotent: nothing rewritten
    assert json.loads((path / "meta.json").read_text())["ended"] == "done"


def test_meta_may_hold_numpy_values_tuples_and_paths(tmp_path):
    path = tmp_path / "d"
    with DatasetWriter(path, dict(META, width_px=np.int64(32), offset=(1, 2), K=np.eye(2), where=tmp_path)):
        pass
    meta = DatasetReader(path).meta
    assert meta["width_px"] == 32 and meta["offset"] == [1, 2] and meta["K"] == [[1.0, 0.0], [0.0, 1.0]]
    assert meta["where"] == str(tmp_path)


def test_a_bad_meta_is_one_error_even_when_its_folder_cannot_be_removed(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "rmdir", refuse)  # the clean-up cannot remove the folder it made
    with pytest.raises(DatasetError, match="^meta: "):
        DatasetWriter(tmp_path / "new", {"x": math.nan}, save_frames="png")


def test_writer_refusals_are_exact(tmp_path):
    with pytest.raises(DatasetError) as e:
        DatasetWriter(tmp_path / "a", META, save_frames="bmp")
    assert str(e.value) == "save_frames: expected 'png', 'jpg' or None, got 'bmp'"
    assert not (tmp_path / "a").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(DatasetError) as e:
        DatasetWriter(tmp_path / "file", META)
    assert str(e.value) == f"{tmp_path / 'file'}: exists and is not a directory"
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("x")
    with pytest.raises(DatasetError) as e:
        DatasetWriter(tmp_path / "full", META)
    assert str(e.value) == f"{tmp_path / 'full'}: directory not empty; choose a new dataset directory"
    # a bad meta in an existing folder leaves the folder and its files
    with pytest.raises(DatasetError, match="^meta: "):
        DatasetWriter(tmp_path / "full", {"x": object()}, overwrite=True)
    assert (tmp_path / "full" / "keep.txt").exists()
    with pytest.raises(DatasetError, match="^meta: "):
        DatasetWriter(tmp_path / "new", {"x": math.inf})
    assert not (tmp_path / "new").exists()
    with pytest.raises(DatasetError) as e:
        DatasetWriter(tmp_path / "file" / "sub", META)  # below a file: no folder can be made
    assert str(e.value) == f"{tmp_path / 'file' / 'sub'}: cannot create: Not a directory"
    with DatasetWriter(tmp_path / "w", META) as w:
        with pytest.raises(DatasetError) as e:
            w.write_frame(Observation(t=0, frame_index=0, pixel=None), t_s=1, image="x", mine=2, blocks=[])
        assert str(e.value) == "extra column(s) blocks, image, t_s are reserved names"
        for name in ("frame", "detected", "u_px", "v_px", "truth", "received_t_s"):
            with pytest.raises(DatasetError, match="reserved"):
                w.write_frame(Observation(t=0, frame_index=0, pixel=None), **{name: 1})
        with pytest.raises(DatasetError) as e:
            w.write_frame(Observation(t=0, frame_index=4, pixel=None), x=math.nan)
        assert str(e.value).startswith("frame 4: cannot store row: ")
        assert w.frames == 0
    with pytest.raises(DatasetError) as e:
        w.write_frame(Observation(t=0, frame_index=0, pixel=None))
    assert str(e.value) == f"{tmp_path / 'w'}: writer is closed"
    assert (tmp_path / "w" / "frames.jsonl").read_text() == ""


def test_overwrite_replaces_rows_and_meta_and_keeps_the_rest(tmp_path):
    path = tmp_path / "d"
    with DatasetWriter(path, META, save_frames="png") as w:
        w.write_frame(Observation(t=0, frame_index=0, pixel=None, frame=np.zeros((4, 4, 3), np.uint8)))
    (path / "notes.txt").write_text("mine")
    with DatasetWriter(path, dict(META, fps=30.0), overwrite=True) as w:
        w.write_frame(Observation(t=0, frame_index=5, pixel=None))
    r = DatasetReader(path)
    assert [x["frame"] for x in r] == [5] and r.meta["fps"] == 30.0 and r.meta["frames"] == 1
    assert (path / "notes.txt").read_text() == "mine" and (path / "frames" / "000000.png").exists()
    with DatasetWriter(path, META, save_frames="png", overwrite=True) as w:  # its frames/ is there already
        w.write_frame(Observation(t=0, frame_index=1, pixel=None, frame=np.zeros((4, 4, 3), np.uint8)))
    assert sorted(p.name for p in (path / "frames").iterdir()) == ["000000.png", "000001.png"]
    assert [x["image"] for x in DatasetReader(path)] == ["frames/000001.png"]


@pytest.mark.parametrize("fmt", ["png", "jpg"])
def test_images_are_named_by_frame_index_and_decode(tmp_path, fmt):
    path = tmp_path / "d"
    img = np.zeros((8, 12, 3), np.uint8)
    img[:, 6:] = (40, 120, 200)
    with DatasetWriter(path, META, save_frames=fmt, jpeg_quality=100) as w:
        assert (path / "frames").is_dir()
        w.write_frame(Observation(t=0, frame_index=42, pixel=(1.0, 2.0), frame=img))
        w.write_frame(Observation(t=0, frame_index=43, pixel=(1.0, 2.0)))  # no image: no image column
    meta = json.loads((path / "meta.json").read_text())
    assert meta["frames_dir"] == "frames"
    r = DatasetReader(path)
    rows = list(r)
    assert rows[0]["image"] == f"frames/000042.{fmt}" and "image" not in rows[1]
    assert sorted(p.name for p in (path / "frames").iterdir()) == [f"000042.{fmt}"]
    back = r.row_to_observation(rows[0]).frame
    err = np.abs(back.astype(int) - img)
    if fmt == "png":
        assert back.shape == img.shape and int(err.max()) == 0
    else:  # lossy, chroma halved at the edge: a few levels on average
        assert back.shape == img.shape and float(err.mean()) < 4.0
    assert r.image_path(rows[0]) == path / f"frames/000042.{fmt}" and r.image_path(rows[1]) is None


def test_jpeg_quality_reaches_the_encoder(tmp_path):
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    sizes = []
    for q in (20, 95):
        with DatasetWriter(tmp_path / f"q{q}", META, save_frames="jpg", jpeg_quality=q) as w:
            w.write_frame(Observation(t=0, frame_index=0, pixel=None, frame=img))
        sizes.append((tmp_path / f"q{q}" / "frames" / "000000.jpg").stat().st_size)
    assert sizes[1] > 2 * sizes[0]


def test_the_default_jpeg_quality_is_92_and_png_takes_no_jpeg_option(tmp_path, capfd):
    rng = np.random.default_rng(4)
    img = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    data = {}
    for name, kw in (("default", {}), ("q92", {"jpeg_quality": 92}), ("q91", {"jpeg_quality": 91})):
        with DatasetWriter(tmp_path / name, META, save_frames="jpg", **kw) as w:
            w.write_frame(Observation(t=0, frame_index=0, pixel=None, frame=img))
        data[name] = (tmp_path / name / "frames" / "000000.jpg").read_bytes()
    assert data["default"] == data["q92"] != data["q91"]
    capfd.readouterr()
    with DatasetWriter(tmp_path / "png", META, save_frames="png") as w:
        w.write_frame(Observation(t=0, frame_index=0, pixel=None, frame=img))
    assert "ignored" not in capfd.readouterr().err  # OpenCV warns of an option its PNG encoder does not know


def test_an_image_the_encoder_refuses_is_one_error_and_no_row(tmp_path, monkeypatch):
    import cv2

    monkeypatch.setattr(cv2, "imencode", lambda ext, frame, params: (False, None))  # the encoder says no
    with DatasetWriter(tmp_path / "d", META, save_frames="png") as w:
        with pytest.raises(DatasetError) as e:
            w.write_frame(Observation(t=0, frame_index=6, pixel=None, frame=np.zeros((4, 4, 3), np.uint8)))
        assert w.frames == 0
    assert str(e.value) == "frame 6: cannot encode the image"
    assert (tmp_path / "d" / "frames.jsonl").read_text() == ""


# ------------------------------------------------------------------ when rows reach the OS
class Clock:
    def __init__(self, t=100.0):
        self.t = t

    def monotonic(self):
        return self.t


def test_rows_reach_the_os_every_n_rows(tmp_path, monkeypatch):
    monkeypatch.setattr(df, "time", Clock())  # time stands still: only the count flushes
    path = tmp_path / "d"
    w = DatasetWriter(path, META, flush_every_frames=3, flush_interval_s=1000.0)
    seen = []
    for i in range(7):
        w.write_frame(Observation(t=i, frame_index=i, pixel=None))
        seen.append(on_disk(path))
    assert seen == [0, 0, 3, 3, 3, 6, 6]
    w.close()
    assert on_disk(path) == 7


def test_the_default_is_every_30_rows_and_at_least_every_row(tmp_path, monkeypatch):
    monkeypatch.setattr(df, "time", Clock())
    w = DatasetWriter(tmp_path / "a", META, flush_interval_s=1000.0)
    seen = []
    for i in range(31):
        w.write_frame(Observation(t=i, frame_index=i, pixel=None))
        seen.append(on_disk(tmp_path / "a"))
    assert seen == [0] * 29 + [30, 30]
    w.close()
    for n in (0, -5, 1):  # fewer than one is one: every row
        w = DatasetWriter(tmp_path / f"n{n}", META, flush_every_frames=n, flush_interval_s=1000.0)
        w.write_frame(Observation(t=0, frame_index=0, pixel=None))
        assert on_disk(tmp_path / f"n{n}") == 1
        w.write_frame(Observation(t=1, frame_index=1, pixel=None))
        assert on_disk(tmp_path / f"n{n}") == 2
        w.close()


def test_rows_reach_the_os_once_the_interval_has_passed(tmp_path, monkeypatch):
    clock = Clock(100.0)
    monkeypatch.setattr(df, "time", clock)
    path = tmp_path / "d"
    w = DatasetWriter(path, META, flush_every_frames=1000, flush_interval_s=1000.0)  # the idle timer: 500 s away
    seen = []
    for t in (100.0, 1099.5, 1100.0, 1101.0, 2099.0, 2100.0):
        clock.t = t
        w.write_frame(Observation(t=t, frame_index=len(seen), pixel=None))
        seen.append(on_disk(path))
    assert seen == [0, 0, 3, 3, 3, 6]
    w.close()


def test_the_default_interval_is_one_second(tmp_path, monkeypatch):
    clock = Clock(100.0)
    monkeypatch.setattr(df, "time", clock)
    monkeypatch.setattr(DatasetWriter, "_flush_loop", lambda self: None)  # no idle timer: the writer alone
    path = tmp_path / "d"
    w = DatasetWriter(path, META)
    seen = []
    for t in (100.0, 100.999, 101.0):
        clock.t = t
        w.write_frame(Observation(t=t, frame_index=len(seen), pixel=None))
        seen.append(on_disk(path))
    assert seen == [0, 0, 3]
    w.close()


def test_rows_are_buffered_64_kib_at_a_time(tmp_path, monkeypatch):
    # between flushes the rows wait in a 64 KiB buffer: the OS sees them in few large writes
    monkeypatch.setattr(df, "time", Clock())
    path = tmp_path / "d"
    w = DatasetWriter(path, META, flush_every_frames=10**6, flush_interval_s=1000.0)
    written = 0
    i = 0
    while (path / "frames.jsonl").stat().st_size == 0:
        w.write_frame(Observation(t=0, frame_index=i, pixel=None), pad="x" * 200)
        written += len(json.dumps({"frame": i, "t_s": 0.0, "detected": 0, "u_px": None, "v_px": None,
                                   "blocks": [], "pad": "x" * 200}, separators=(",", ":"))) + 1
        i += 1
        assert written < 200_000
    assert 65_536 < written < 65_536 + 8_192 + 300  # the buffer, plus the text layer's 8 KiB chunk
    w.close()


def test_each_row_reaches_the_os_before_its_image(tmp_path, monkeypatch):
    monkeypatch.setattr(df, "time", Clock())
    path = tmp_path / "d"
    at_image = []
    real = df.write_bytes_atomic

    def spy(p, data, sync=True):
        at_image.append((p.name, on_disk(path), sync))
        return real(p, data, sync=sync)

    monkeypatch.setattr(df, "write_bytes_atomic", spy)
    frame = np.zeros((4, 4, 3), np.uint8)
    with DatasetWriter(path, META, save_frames="png", flush_every_frames=1000, flush_interval_s=1000.0) as w:
        w.write_frame(Observation(t=0, frame_index=0, pixel=None))  # no image: stays buffered
        w.write_frame(Observation(t=1, frame_index=1, pixel=None, frame=frame))
        w.write_frame(Observation(t=2, frame_index=2, pixel=None))
        assert on_disk(path) == 2
        w.write_frame(Observation(t=3, frame_index=3, pixel=None, frame=frame))
    # the image's row (and every row before it) is on disk when the image is written; images are not synced
    assert at_image == [("000001.png", 2, False), ("000003.png", 4, False)]


def test_the_idle_timer_flushes_a_writer_that_gets_no_more_rows(tmp_path):
    path = tmp_path / "d"
    w = DatasetWriter(path, META, flush_every_frames=1000, flush_interval_s=1.0)
    try:
        w.write_frame(Observation(t=0, frame_index=0, pixel=None))
        assert on_disk(path) == 0
        time.sleep(0.8)  # the timer wakes every half interval: it has flushed by now
        assert on_disk(path) == 1
    finally:
        w.close()
    assert on_disk(path) == 1 and not w._timer.is_alive()


def test_a_row_after_an_idle_spell_reaches_the_os_at_once(tmp_path):
    # the idle timer flushes only when there is something to flush, so after a quiet spell longer
    # than the interval the next row is due at once (not at the timer's next tick)
    path = tmp_path / "d"
    w = DatasetWriter(path, META, flush_every_frames=1000, flush_interval_s=0.6)  # the timer ticks every 0.3 s
    try:
        time.sleep(0.75)  # ticks at 0.3 and 0.6 s with nothing to flush
        w.write_frame(Observation(t=0, frame_index=0, pixel=None))
        assert on_disk(path) == 1
    finally:
        w.close()
    path = tmp_path / "e"
    w = DatasetWriter(path, META, flush_every_frames=1000, flush_interval_s=0.6)
    try:
        w.write_frame(Observation(t=0, frame_index=0, pixel=None))  # the tick at 0.3 s flushes it
        time.sleep(1.05)  # ticks at 0.6 and 0.9 s with nothing new
        w.write_frame(Observation(t=1, frame_index=1, pixel=None))  # 0.75 s after the last flush
        assert on_disk(path) == 2
    finally:
        w.close()


def test_the_flush_timer_is_a_named_daemon_thread(tmp_path):
    import threading

    before = set(threading.enumerate())
    w = DatasetWriter(tmp_path / "d", META)
    try:
        mine = [t for t in set(threading.enumerate()) - before]
        assert len(mine) == 1 and mine[0].name == "dataset-flush"
        assert mine[0].daemon  # an unclosed writer never holds the program open
    finally:
        w.close()
    assert not mine[0].is_alive()


def test_close_makes_rows_durable(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(os.readlink(f"/proc/self/fd/{fd}")), real(fd)))
    path = tmp_path / "d"
    w = DatasetWriter(path, META, flush_every_frames=1000, flush_interval_s=1000.0)
    w.write_frame(Observation(t=0, frame_index=0, pixel=None))
    synced.clear()
    w.close()
    assert str(path / "frames.jsonl") in synced and on_disk(path) == 1


# ------------------------------------------------------------------ the reader
def _dataset(tmp_path, lines, name="d"):
    path = tmp_path / name
    with DatasetWriter(path, META):
        pass
    (path / "frames.jsonl").write_bytes(b"".join(x if isinstance(x, bytes) else (json.dumps(x) + "\n").encode()
                                                 for x in lines))
    return path


def test_rows_line_count_and_the_first_five_reasons(tmp_path):
    bad = [row(frame=i, t_s="x") for i in range(7)]
    path = _dataset(tmp_path, [row(frame=0), b"{not json\n", b"\xff\xfe\n", *bad, row(frame=1), b"[" * 5000 + b"\n",
                               row(frame=2), b'{"frame": 3'])
    r = DatasetReader(path)
    assert [x["frame"] for x in r.rows()] == [0, 1, 2]
    assert r.bad_lines == 11
    assert r.bad_reasons == ["line 2: not JSON", "line 3: not JSON", "line 4: t_s 'x' is not a finite number in "
                             "[-1e+09, 1e+09]", "line 5: t_s 'x' is not a finite number in [-1e+09, 1e+09]",
                             "line 6: t_s 'x' is not a finite number in [-1e+09, 1e+09]"]
    assert len(r) == 3 and r.line_count() == 13  # the partial last line has no newline
    assert [x["frame"] for x in r] == [0, 1, 2] and r.bad_lines == 11  # a second pass counts afresh


def test_a_partial_last_line_ends_the_rows(tmp_path):
    path = _dataset(tmp_path, [row(frame=0), b'{"frame": 1, "t_s": 0.1}'])
    r = DatasetReader(path)
    assert [x["frame"] for x in r] == [0]
    assert r.bad_reasons == ["line 2: partial last line (the writer stopped mid-line)"] and r.bad_lines == 1


def test_line_count_over_a_large_file(tmp_path):
    line = (json.dumps(row()) + "\n").encode()
    n = (1 << 21) // len(line) + 7  # more than two read chunks
    path = _dataset(tmp_path, [line] * n + [b'{"frame"'])
    assert DatasetReader(path).line_count() == n


def test_observations_from_rows(tmp_path):
    path = _dataset(tmp_path, [
        row(frame=0, t_s=0.25, received_t_s=0.5, roll_deg=90, pitch_deg=-45, truth={"x_mm": 3},
            blocks=[{"sig": 2, "x": 1, "y": 2, "w": 3, "h": 4}, {"sig": 7, "x": 5.5, "y": 6, "w": 7, "h": 8,
                                                                 "angle": -30, "index": 4, "age": 11}]),
        row(frame=1, t_s=0.3, detected=0),
        row(frame=2, t_s=0.35, u_px=None),
        row(frame=3, t_s=0.4, v_px=...),
        row(frame=4, t_s=0.45, roll_deg=3, blocks=None),
        row(frame=5, t_s=0.5, pitch_deg=3, detected=True, blocks=[]),
    ])
    obs = list(DatasetReader(path).observations())
    o = obs[0]
    assert o.t == 0.25 and o.frame_index == 0 and o.pixel == (10.0, 5.0) and o.received_t == 0.5
    assert isinstance(o.pixel[0], float) and isinstance(o.t, float) and isinstance(o.received_t, float)
    assert o.truth == {"x_mm": 3} and o.frame is None
    assert o.commanded == TiltCommand(math.pi / 2, -math.pi / 4)
    assert o.blocks == [Block(2, 1.0, 2.0, 3.0, 4.0, 0.0, 0, 0), Block(7, 5.5, 6.0, 7.0, 8.0, -30.0, 4, 11)]
    assert [x.pixel for x in obs] == [(10.0, 5.0), None, None, None, (10.0, 5.0), (10.0, 5.0)]
    assert [x.commanded for x in obs[1:]] == [None] * 5
    assert obs[1].received_t is None and obs[1].truth is None and obs[4].blocks == []


def test_row_to_observation_checks_the_row_and_loads_its_image(tmp_path):
    path = tmp_path / "d"
    img = np.full((6, 6, 3), 77, np.uint8)
    with DatasetWriter(path, META, save_frames="png") as w:
        w.write_frame(Observation(t=0, frame_index=0, pixel=(1.0, 2.0), frame=img))
    r = DatasetReader(path)
    good = next(iter(r))
    assert int(r.row_to_observation(good).frame[0, 0, 0]) == 77
    assert r.row_to_observation(good, load_frames=False).frame is None
    assert [o.frame for o in r.observations(load_frames=False)] == [None]
    assert int(next(r.observations()).frame[0, 0, 0]) == 77
    missing = dict(good, image="frames/000009.png")
    assert r.row_to_observation(missing).frame is None  # a missing image: no frame, no error
    with pytest.raises(DatasetError) as e:
        r.row_to_observation(dict(good, image="../x.png"))
    assert str(e.value) == f"{path}: frame row: image '../x.png' is outside the dataset folder"
    with pytest.raises(DatasetError) as e:
        r.row_to_observation(dict(good, frame=-2))
    assert str(e.value) == f"{path}: frame row: frame -2 is not an integer in [0, 2147483647]"
    assert r.row_to_observation(dict(good, frame=4.0)).frame_index == 4


def test_reader_fps_and_complete_from_meta():
    r = SimpleNamespace(meta={})
    fps, complete = DatasetReader.fps.fget, DatasetReader.complete.fget
    for meta, want in (({"fps": 60}, 60.0), ({"fps": 0}, None), ({"fps": -3.0}, None), ({"fps": "60"}, None),
                       ({}, None), ({"fps": 12.5}, 12.5)):
        r.meta = meta
        assert fps(r) == want
    for meta, want in (({"complete": True}, True), ({"complete": False}, False), ({}, False)):
        r.meta = meta
        assert complete(r) is want


LOCALE_CHILD = r"""
import sys
from ballplate.sources.dataset_format import DatasetReader
r = DatasetReader(sys.argv[1])
print(ascii(r.meta["notes"]), len(r))
"""


def test_meta_in_utf8_reads_the_same_under_an_ascii_locale(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    path = _dataset(tmp_path, [row()])
    meta = json.loads((path / "meta.json").read_text())
    meta["notes"] = "caf\u00e9, 20 \u00b0C"
    (path / "meta.json").write_text(json.dumps(meta, ensure_ascii=False), encoding="utf-8")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]), LC_ALL="C", LANG="C",
               PYTHONCOERCECLOCALE="0", PYTHONUTF8="0")
    out = subprocess.run([sys.executable, "-c", LOCALE_CHILD, str(path)], capture_output=True, text=True, env=env,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["'caf\\xe9,", "20", "\\xb0C'", "1"]
    assert DatasetReader(path).meta["notes"] == "caf\u00e9, 20 \u00b0C"  # as here, whatever this locale is


# ------------------------------------------------------------------ the vertical fields
def test_the_vertical_row_fields_are_heights_within_100_m():
    """``z_mm`` (a measured height) and ``heave_mm`` (a commanded plate height): finite numbers of mm, +-1e5."""
    for z, heave in ((1e5, -1e5), (-1e5, 1e5), (0, 52.0), (61.25, None), (None, 42)):
        check_row(row(z_mm=z, heave_mm=heave))
    for key in ("z_mm", "heave_mm"):
        assert reason(row(**{key: 1e5 + 1})) == f"{key} 100001.0 is not a finite number in [-100000, 100000]"
        assert reason(row(**{key: -1e5 - 1})) == f"{key} -100001.0 is not a finite number in [-100000, 100000]"
        assert reason(row(**{key: "52"})) == f"{key} '52' is not a finite number in [-100000, 100000]"
        assert reason(row(**{key: math.nan})) == f"{key} nan is not a finite number in [-100000, 100000]"
        assert reason(row(**{key: True})) == f"{key} True is not a finite number in [-100000, 100000]"


def test_the_truths_vertical_state_is_checked_field_by_field():
    """A drop's truth: ``z_mm`` within 100 m, ``vz_mm_s`` within 1 km/s, ``mode`` one of the three, ``impacts`` a count."""
    for mode in ("rolling", "flight", "impact"):
        check_row(row(truth={"z_mm": 1e5, "vz_mm_s": -1e6, "mode": mode, "impacts": 0}))
    check_row(row(truth={"z_mm": -1e5, "vz_mm_s": 1e6, "mode": None, "impacts": 2**31 - 1}))
    check_row(row(truth={"x_mm": 1.0, "y_mm": 2.0}))  # a flat run's truth has none of the four
    check_row(row(truth={"z_mm": 61.25, "vz_mm_s": -350.5, "impacts": 2.0}))  # an integral float is a count
    bad = {
        "z_mm": [(1e5 + 1, "z_mm 100001.0 is not a finite number in [-100000, 100000]"),
                 (-1e5 - 1, "z_mm -100001.0 is not a finite number in [-100000, 100000]"),
                 (True, "z_mm True is not a finite number in [-100000, 100000]")],
        "vz_mm_s": [(1e6 + 1, "vz_mm_s 1000001.0 is not a finite number in [-1e+06, 1e+06]"),
                    (-1e6 - 1, "vz_mm_s -1000001.0 is not a finite number in [-1e+06, 1e+06]"),
                    ("fast", "vz_mm_s 'fast' is not a finite number in [-1e+06, 1e+06]")],
        "impacts": [(-1, "impacts -1 is not an integer in [0, 2147483647]"),
                    (2**31, "impacts 2147483648 is not an integer in [0, 2147483647]"),
                    (None, "impacts None is not an integer in [0, 2147483647]"),  # present but null: not a count
                    (1.5, "impacts 1.5 is not an integer in [0, 2147483647]"),
                    (True, "impacts True is not an integer in [0, 2147483647]")],
        "mode": [("hovering", "mode 'hovering' is not one of rolling, flight, impact"),
                 ("", "mode '' is not one of rolling, flight, impact"),
                 (1, "mode 1 is not one of rolling, flight, impact")],
    }
    good = {"z_mm": 61.25, "vz_mm_s": -350.5, "mode": "flight", "impacts": 2}
    for key, cases in bad.items():
        for value, why in cases:
            assert reason(row(truth={**good, key: value})) == f"truth: {why}"


def test_the_writer_stores_a_measured_height_to_a_tenth_of_a_micrometre(tmp_path):
    path = tmp_path / "d"
    with DatasetWriter(path, META) as w:
        w.write_frame(Observation(t=0, frame_index=0, pixel=(1.0, 2.0), z_mm=np.float64(61.123456789)),
                      heave_mm=52.0)
        w.write_frame(Observation(t=1, frame_index=1, pixel=(1.0, 2.0), z_mm=1 / 3))
        for i, z in enumerate((None, math.nan, math.inf), 2):  # no height measured: no column
            w.write_frame(Observation(t=i, frame_index=i, pixel=(1.0, 2.0), z_mm=z))
        with pytest.raises(DatasetError, match="reserved"):
            w.write_frame(Observation(t=9, frame_index=9, pixel=None), z_mm=1.0)  # the observation's own field
    lines = (path / "frames.jsonl").read_text().splitlines()
    assert lines[0] == ('{"frame":0,"t_s":0.0,"detected":1,"u_px":1.0,"v_px":2.0,"blocks":[],"z_mm":61.1235,'
                        '"heave_mm":52.0}')
    assert json.loads(lines[1])["z_mm"] == 0.3333
    assert ["z_mm" in json.loads(x) for x in lines[2:]] == [False, False, False]


def test_a_replay_reads_the_commanded_heave_in_metres_and_the_height_with_its_pixel(tmp_path):
    path = _dataset(tmp_path, [
        row(frame=0, roll_deg=1.5, pitch_deg=-0.5, heave_mm=52.0, z_mm=60.5),
        row(frame=1, roll_deg=0, pitch_deg=0, z_mm=40),  # no heave: home
        row(frame=2, detected=0, u_px=None, v_px=None, z_mm=60.5),  # a height without a pixel is no measurement
        row(frame=3, heave_mm=80.0),  # a heave without its tilt is no command
        row(frame=4, roll_deg=0, pitch_deg=0, heave_mm=-12),
    ])
    obs = list(DatasetReader(path).observations())
    assert obs[0].commanded == PoseCommand(math.radians(1.5), math.radians(-0.5), 0.052)
    assert obs[0].z_mm == 60.5 and isinstance(obs[0].z_mm, float)
    assert obs[1].commanded == PoseCommand(0.0, 0.0, None) and obs[1].z_mm == 40.0
    assert isinstance(obs[1].z_mm, float)
    assert obs[2].pixel is None and obs[2].z_mm is None
    assert obs[3].commanded is None and obs[3].z_mm is None
    assert obs[4].commanded.heave == -0.012 and isinstance(obs[4].commanded.heave, float)


def test_a_row_timed_before_the_previous_one_is_skipped_and_the_rows_after_it_are_read(tmp_path):
    path = _dataset(tmp_path, [row(frame=0, t_s=-1e9), row(frame=1, t_s=0.2), row(frame=2, t_s=0.1),
                               row(frame=3, t_s=0.2), row(frame=4, t_s=0.3), row(frame=5, t_s=0.25)])
    r = DatasetReader(path)
    assert [x["frame"] for x in r.rows()] == [0, 1, 3, 4]  # the same time twice is not backwards
    assert r.bad_lines == 2
    assert r.bad_reasons == ["line 3: time runs backwards: t_s 0.1 after 0.2",
                             "line 6: time runs backwards: t_s 0.25 after 0.3"]


def test_meta_is_read_as_utf8_in_a_process_whose_locale_is_ascii(tmp_path):
    """The in-process twin of the child-process test: text opened without an encoding takes the locale's,
    which under LC_CTYPE=C is ASCII and cannot decode a UTF-8 ``meta.json``."""
    import locale
    import sys

    if sys.flags.utf8_mode:
        pytest.skip("UTF-8 mode: the locale's encoding is never used")
    path = _dataset(tmp_path, [row()])
    meta = json.loads((path / "meta.json").read_text())
    meta["notes"] = "caf\u00e9, 20 \u00b0C"
    (path / "meta.json").write_text(json.dumps(meta, ensure_ascii=False), encoding="utf-8")
    before = locale.setlocale(locale.LC_CTYPE)
    try:
        locale.setlocale(locale.LC_CTYPE, "C")
        with pytest.raises(UnicodeDecodeError):  # what reading with the locale's encoding does here
            (path / "meta.json").read_text()
        assert DatasetReader(path).meta["notes"] == "caf\u00e9, 20 \u00b0C"
    finally:
        locale.setlocale(locale.LC_CTYPE, before)


def test_the_idle_timer_wakes_every_half_interval(tmp_path, monkeypatch):
    """An idle row waits at most half the interval for the timer, which wakes twice an interval, no more."""
    import threading

    class Stop:  # the timer's stop event: records each wait, and says stop on the fourth
        def __init__(self):
            self.waits, self.stopped = [], False

        def wait(self, timeout):
            self.waits.append(timeout)
            return self.stopped or len(self.waits) > 3

        def set(self):
            self.stopped = True

    monkeypatch.setattr(df, "threading", SimpleNamespace(Event=Stop, Lock=threading.Lock, Thread=threading.Thread))
    w = DatasetWriter(tmp_path / "d", META, flush_interval_s=0.8)
    w._timer.join(timeout=10)
    assert w._stop.waits == [0.4, 0.4, 0.4, 0.4]
    w.close()
