"""How the dataset writer puts bytes on disk: metadata and images replaced by rename (never
rewritten in place, synced where promised), and rows of a slow source reaching the OS while the
writer idles, checked on a writer killed with SIGKILL."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ballplate.core.types import Observation
from ballplate.sources.dataset_format import DatasetReader, DatasetWriter

META = {"source": {"kind": "test"}, "fps": 60.0, "width_px": 32, "height_px": 24, "synthetic": True}
ROOT = Path(__file__).resolve().parents[2]


def _obs(i):
    return Observation(t=i / 60, frame_index=i, pixel=(1.0 + i, 2.0), frame=np.full((24, 32, 3), i, np.uint8))


def test_meta_json_is_replaced_by_a_new_file_not_rewritten_in_place(tmp_path):
    # a reader that opened meta.json at the start keeps a whole, consistent file: the writer's
    # final metadata is a new file renamed over the old one
    path = tmp_path / "ds"
    w = DatasetWriter(path, META)
    os.link(path / "meta.json", tmp_path / "meta_at_open.json")
    w.write_frame(_obs(0))
    w.close()
    old = json.loads((tmp_path / "meta_at_open.json").read_text())
    new = json.loads((path / "meta.json").read_text())
    assert old["complete"] is False and "frames" not in old
    assert new["complete"] is True and new["frames"] == 1
    assert os.stat(path / "meta.json").st_ino != os.stat(tmp_path / "meta_at_open.json").st_ino


_EVENTS: list | None = None


def _audit(event, args):
    if _EVENTS is not None and event in ("open", "os.rename"):
        _EVENTS.append((event, args))


sys.addaudithook(_audit)


def test_images_and_meta_are_written_under_a_temp_name_synced_and_renamed(tmp_path, monkeypatch):
    global _EVENTS
    path = tmp_path / "ds"
    synced = []
    real_fsync = os.fsync

    def fsync(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    _EVENTS = []
    try:
        with DatasetWriter(path, META, save_frames="png") as w:
            for i in range(3):
                w.write_frame(_obs(i))
        events = list(_EVENTS)
    finally:
        _EVENTS = None
    finals = [path / "meta.json"] + [path / "frames" / f"{i:06d}.png" for i in range(3)]
    opened_for_write = []
    for event, args in events:
        if event == "open":
            p, mode, flags = args
            if isinstance(p, int):  # os.fdopen of a descriptor already opened by name
                continue
            writing = (mode is not None and any(c in str(mode) for c in "wax+")) or (
                mode is None and isinstance(flags, int) and flags & (os.O_WRONLY | os.O_RDWR))
            if writing:
                opened_for_write.append(Path(os.fsdecode(p)))
    renamed_to = {Path(os.fsdecode(args[1])): Path(os.fsdecode(args[0])) for event, args in events
                  if event == "os.rename"}
    for final in finals:
        assert final not in opened_for_write, f"{final.name} was opened for writing under its final name"
        assert final in renamed_to, f"{final.name} was not renamed into place"
        assert renamed_to[final].parent == final.parent and renamed_to[final] in opened_for_write
    # the metadata is synced before each rename (twice: at open and at close), and the row log at close
    meta_temps = [str(src) for dst, src in renamed_to.items() if dst.name == "meta.json"]
    assert meta_temps and all(t in synced for t in meta_temps)
    assert sum(1 for s in synced if Path(s).name.startswith(".meta.json.")) == 2
    assert str(path / "frames.jsonl") in synced
    for i in range(3):  # the images are whole
        assert DatasetReader(path).row_to_observation(list(DatasetReader(path))[i]).frame[0, 0, 0] == i


SLOW = r"""
import sys, time
from ballplate.core.types import Observation
from ballplate.sources.dataset_format import DatasetWriter
w = DatasetWriter(sys.argv[1], {"source": {"kind": "slow"}, "fps": 1.0}, flush_interval_s=0.3,
                  flush_every_frames=1000)
for i in range(7):
    w.write_frame(Observation(t=float(i), frame_index=i, pixel=(1.0, 2.0)))
print("written", flush=True)
time.sleep(600)  # a source that delivers nothing more: only the idle timer can flush
"""


def test_a_slow_source_killed_while_idle_keeps_every_row_the_idle_timer_flushed(tmp_path):
    path = tmp_path / "slow"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    child = subprocess.Popen([sys.executable, "-c", SLOW, str(path)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert child.stdout.readline().strip() == "written"
        time.sleep(1.0)  # over three flush intervals with no write at all
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    r = DatasetReader(path)
    assert not r.complete
    assert [row["frame"] for row in r] == list(range(7)) and r.bad_lines == 0
