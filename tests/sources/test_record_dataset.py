"""The dataset format: round trip, refusal of bad input, and crash safety under SIGKILL."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_in_process import run_main

from ballplate.core.errors import DatasetError
from ballplate.core.types import Block, Observation
from ballplate.sources.dataset_format import FORMAT_VERSION, DatasetReader, DatasetWriter

META = {"source": {"kind": "test"}, "fps": 60.0, "width_px": 32, "height_px": 24, "synthetic": True}


def _obs(i, with_frame=False):
    frame = np.full((24, 32, 3), i % 256, np.uint8) if with_frame else None
    pixel = None if i % 3 == 0 else (10.25 + i, 5.5)
    blocks = [] if pixel is None else [Block(1, pixel[0], pixel[1], 8, 8, index=1, age=i)]
    return Observation(t=i / 60, frame_index=i, pixel=pixel, blocks=blocks, frame=frame,
                       truth={"u_px": 10.0 + i, "v_px": 5.5, "visible": True})


def test_round_trip_with_frames_extra_columns_and_meta(tmp_path):
    path = tmp_path / "run"
    with DatasetWriter(path, META, save_frames="png") as w:
        for i in range(10):
            w.write_frame(_obs(i, True), tilt_cmd_deg=[0.5, -0.25], steps=np.array([1, 2, 3]))
    r = DatasetReader(path)
    assert r.complete and r.meta["frames"] == 10 and r.meta["format_version"] == FORMAT_VERSION
    assert r.meta["frames_dir"] == "frames" and r.fps == 60.0 and r.meta["synthetic"] is True
    rows = list(r)
    assert len(rows) == 10 and rows[4]["steps"] == [1, 2, 3] and rows[4]["tilt_cmd_deg"] == [0.5, -0.25]
    obs = list(r.observations())
    assert [o.frame_index for o in obs] == list(range(10))
    assert obs[0].pixel is None and obs[0].blocks == [] and rows[0]["detected"] == 0
    assert obs[4].pixel == (14.25, 5.5) and obs[4].blocks[0].age == 4
    assert obs[7].frame.shape == (24, 32, 3) and int(obs[7].frame[0, 0, 0]) == 7
    assert obs[2].truth["u_px"] == 12.0
    assert sorted(p.name for p in (path / "frames").iterdir()) == [f"{i:06d}.png" for i in range(10)]


def test_writer_refuses_bad_input(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(DatasetError, match="not empty"):
        DatasetWriter(tmp_path / "full", META)
    with pytest.raises(DatasetError, match="save_frames"):
        DatasetWriter(tmp_path / "a", META, save_frames="gif")
    with pytest.raises(DatasetError, match="meta"):
        DatasetWriter(tmp_path / "c", {"fps": float("nan")})
    assert not (tmp_path / "c").exists()  # nothing half made
    with DatasetWriter(tmp_path / "b", META) as w:
        with pytest.raises(DatasetError, match="reserved"):
            w.write_frame(_obs(1), t_s=3)
        with pytest.raises(DatasetError, match="cannot store"):
            w.write_frame(_obs(1), odd=object())
        with pytest.raises(DatasetError, match="cannot store"):
            w.write_frame(_obs(1), tilt=float("nan"))
        w.write_frame(_obs(1), tilt=1.0)
    assert len(DatasetReader(tmp_path / "b")) == 1
    with pytest.raises(DatasetError, match="closed"):
        w.write_frame(_obs(2))


def test_reader_refuses_what_is_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset"):
        DatasetReader(tmp_path / "missing")
    with pytest.raises(DatasetError, match="not a dataset"):
        DatasetReader(tmp_path)
    (tmp_path / "meta.json").write_text(json.dumps({"format": "ballplate-dataset", "format_version": 99}))
    with pytest.raises(DatasetError, match="version 99"):
        DatasetReader(tmp_path)
    (tmp_path / "meta.json").write_text("{broken")
    with pytest.raises(DatasetError, match="unreadable"):
        DatasetReader(tmp_path)


def test_partial_last_line_and_corrupt_line_are_skipped_and_counted(tmp_path):
    with DatasetWriter(tmp_path / "d", META) as w:
        for i in range(5):
            w.write_frame(_obs(i))
    rows_file = tmp_path / "d" / "frames.jsonl"
    lines = rows_file.read_bytes().splitlines(keepends=True)
    rows_file.write_bytes(lines[0] + b"{garbage\n" + b"".join(lines[1:]) + b'{"frame": 5, "t_')
    r = DatasetReader(tmp_path / "d")
    assert [row["frame"] for row in r] == [0, 1, 2, 3, 4]
    assert r.bad_lines == 2


CHILD = r"""
import sys, time
import numpy as np
from ballplate.core.types import Observation
from ballplate.sources.dataset_format import DatasetWriter
w = DatasetWriter(sys.argv[1], {"source": {"kind": "crash-test"}, "fps": 200.0}, save_frames="png")
frame = np.zeros((16, 16, 3), np.uint8)
i = 0
while True:
    frame[:] = i % 256
    w.write_frame(Observation(t=i / 200, frame_index=i, pixel=(1.0, 2.0), frame=frame), wall=time.time())
    print(i, time.time(), flush=True)
    i += 1
    time.sleep(0.005 if i < 150 else 0.4)  # fast, then slow (the idle timer: tests/sources/test_dataset_crash_safety.py)
"""


def test_killed_writer_keeps_everything_up_to_its_last_second(tmp_path):
    path = tmp_path / "crash"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True, env=env)
    reported = []
    deadline = time.time() + 30
    while time.time() < deadline:
        line = child.stdout.readline()
        if not line:
            break
        i, wall = line.split()
        reported.append((int(i), float(wall)))
        if len(reported) >= 155:  # into the slow phase
            break
    time.sleep(1.3)
    child.send_signal(signal.SIGKILL)
    killed_at = time.time()
    for line in child.stdout:
        i, wall = line.split()
        reported.append((int(i), float(wall)))
    child.wait()
    r = DatasetReader(path)
    assert not r.complete
    rows = list(r)
    must_have = [i for i, wall in reported if wall <= killed_at - 1.0]
    assert len(must_have) >= 150
    got = [row["frame"] for row in rows]
    assert got == list(range(len(got)))  # in order, nothing missing in the middle
    assert got[-1] >= must_have[-1]
    obs = list(r.observations())  # every row's image is there and decodes (the last may not be written yet)
    assert all(o.frame is not None and int(o.frame[0, 0, 0]) == o.frame_index % 256 for o in obs[:-1])
    on_disk = {p.name for p in (path / "frames").iterdir() if p.suffix == ".png"}
    assert on_disk <= {Path(row["image"]).name for row in rows}  # no image without its row


FAST = r"""
import sys
import numpy as np
from ballplate.core.types import Observation
from ballplate.sources.dataset_format import DatasetWriter
w = DatasetWriter(sys.argv[1], {"source": {"kind": "replay-speed"}, "fps": 60.0}, save_frames=sys.argv[2] or None)
frame = np.zeros((24, 32, 3), np.uint8)
i = 0
while True:  # a replay records far faster than real time
    frame[:] = i % 256
    w.write_frame(Observation(t=i / 60, frame_index=i, pixel=(1.0, 2.0), frame=frame))
    if i == 5:
        print("going", flush=True)
    i += 1
"""


@pytest.mark.parametrize("images", ["png", ""])
def test_a_recording_faster_than_real_time_killed_early_keeps_its_rows(tmp_path, images):
    """A replay recorded at hundreds of frames per second, killed within a second: rows are
    flushed by count as well as by time, and written before their images. Two kills, 0.3-0.75 s in (a seeded
    draw), each checked by the same rules; a writer killed while idle is test_dataset_crash_safety.py's."""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    rng = np.random.default_rng(11)
    for k in range(2):
        path = tmp_path / f"kill{k}"
        child = subprocess.Popen([sys.executable, "-c", FAST, str(path), images], stdout=subprocess.PIPE,
                                 text=True, env=env)
        assert child.stdout.readline().strip() == "going"
        time.sleep(float(rng.uniform(0.3, 0.75)))
        child.send_signal(signal.SIGKILL)
        child.wait()
        r = DatasetReader(path)
        rows = list(r)
        frames = [row["frame"] for row in rows]
        assert frames == list(range(len(frames)))
        if images:
            on_disk = sorted(p.name for p in (path / "frames").iterdir() if p.suffix == ".png")
            assert len(on_disk) > 5
            named = [Path(row["image"]).name for row in rows]
            assert set(on_disk) <= set(named)  # never an image without its row
            assert len(named) - len(on_disk) <= 1  # at most the last row's image is missing
        else:
            assert len(rows) > 30  # at most FLUSH_EVERY_FRAMES rows were still in the buffer
            assert r.bad_lines <= 1


BAD_ROWS = [
    ('"t_s":"abc"', "t_s"), ('"t_s":null', "t_s"), ('"frame":"ten"', "frame"), ('"u_px":[1,2]', "u_px"),
    ('"blocks":5', "blocks"), ('"blocks":[{"sig":1,"y":2,"w":3,"h":4}]', "x"), ('"blocks":[{"sig":"a","x":1,'
    '"y":2,"w":3,"h":4}]', "sig"), ('"image":123', "image"), ('"frame":-3', "frame"), ('"t_s":1e999', "t_s"),
    ('"detected":"yes"', "detected"), ('"truth":[1]', "truth"), ('"roll_deg":"x","pitch_deg":1', "roll_deg"),
    ('"image":"/etc/passwd"', "outside the dataset folder"), ('"image":"../../secret.png"', "outside"),
]


def _row(i, extra=None):
    base = {"frame": i, "t_s": i / 60, "detected": 1, "u_px": 10.0, "v_px": 5.0,
            "blocks": [{"sig": 1, "x": 10.0, "y": 5.0, "w": 4, "h": 4}]}
    text = json.dumps(base)
    if extra:
        key = extra.split(":", 1)[0]
        body = {k: v for k, v in base.items() if f'"{k}"' != key}
        text = json.dumps(body)[:-1] + ", " + extra + "}"
    return text


@pytest.mark.parametrize("extra,why", BAD_ROWS)
def test_malformed_rows_are_skipped_with_their_reason(tmp_path, extra, why):
    path = tmp_path / "d"
    with DatasetWriter(path, META):
        pass
    lines = [_row(0), _row(1, extra), _row(2)]
    (path / "frames.jsonl").write_text("\n".join(lines) + "\n")
    r = DatasetReader(path)
    assert [row["frame"] for row in r.rows()] == [0, 2]
    assert r.bad_lines == 1 and why in r.bad_reasons[0] and r.bad_reasons[0].startswith("line 2")
    assert [o.frame_index for o in r.observations()] == [0, 2]


@pytest.mark.parametrize("key,value", [("fps", "fast"), ("fps", -1), ("width_px", 3.5), ("height_px", "x"),
                                       ("frames_dir", "/etc"), ("complete", "yes"), ("rig", 5)])
def test_malformed_meta_is_one_dataset_error(tmp_path, key, value):
    path = tmp_path / "d"
    with DatasetWriter(path, META):
        pass
    meta = json.loads((path / "meta.json").read_text())
    meta[key] = value
    (path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match=key):
        DatasetReader(path)


def test_track_and_batch_replay_malformed_rows_without_a_traceback(tmp_path, monkeypatch):
    """The rows of the issue, through the commands a user runs."""
    src = Path(__file__).resolve().parents[2] / "datasets" / "run1"
    path = tmp_path / "run1"
    import shutil

    shutil.copytree(src, path, ignore=shutil.ignore_patterns("frames"))
    meta = json.loads((path / "meta.json").read_text())
    meta["frames_dir"] = None
    (path / "meta.json").write_text(json.dumps(meta))
    lines = []
    for text in (path / "frames.jsonl").read_text().splitlines():  # the recorded blocks, not the images
        row = json.loads(text)
        row.pop("image", None)
        lines.append(json.dumps(row))
    for k, (extra, _) in enumerate(BAD_ROWS):
        row = json.loads(lines[10 + k])
        key = extra.split(":", 1)[0].strip('"')
        row.pop(key, None)
        lines[10 + k] = json.dumps(row)[:-1] + ", " + extra + "}"
    (path / "frames.jsonl").write_text("\n".join(lines) + "\n")
    monkeypatch.chdir(tmp_path)  # through main() in this process: both commands run as processes in other files
    for cmd in (["track", "--replay", str(path), "--out", str(tmp_path / "t.csv")], ["batch", str(path)]):
        code, _, err = run_main(cmd)
        assert "Traceback" not in err, err
        assert code in (0, 1), err
        assert f"{len(BAD_ROWS)} partial or malformed row(s) skipped" in err, err
