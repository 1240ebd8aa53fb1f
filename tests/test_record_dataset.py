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
    time.sleep(0.005 if i < 150 else 0.4)  # fast, then slow: the idle timer must flush too
"""


def test_killed_writer_keeps_everything_up_to_its_last_second(tmp_path):
    path = tmp_path / "crash"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent.parent))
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
    obs = list(r.observations())  # every row's image is there and decodes
    assert all(o.frame is not None and int(o.frame[0, 0, 0]) == o.frame_index % 256 for o in obs)
