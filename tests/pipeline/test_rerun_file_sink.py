"""``--save`` through a writer process: the same recording as the in-process sink, no Rerun import in the run's
process, and a writer that dies or hangs is one line of error, no file, and never a loop that waits."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest

from ballplate.core.config import load_rig
from ballplate.core.errors import BallplateError
from ballplate.evaluation.simulate import run_sim
from ballplate.pipeline.records import RunResult, Stop, StopReason
from ballplate.pipeline.rerun_file_sink import RecordingWriterError, RerunFileSink
from ballplate.pipeline.rerun_writer import HEADER, WriterStreamError, read_message, write_message


def recording_rows(path: Path) -> dict:
    """(entity, static, frame) -> component -> value, for every row of every chunk of a recording
    (not the recording's own properties: its name and start time)."""
    from rerun.chunk import RrdReader

    out: dict = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if str(chunk.entity_path).startswith("/__"):
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        frames = batch.column("frame").to_pylist() if "frame" in batch.schema.names else [None] * batch.num_rows
        for k, f in enumerate(frames):
            row = out.setdefault((str(chunk.entity_path), chunk.is_static, f), {})
            for n in names:
                value = batch.column(n)[k].as_py()
                if value is not None:
                    row[n] = value
    return out


def _in_process_recording(path: Path):
    import rerun as rr

    from ballplate.pipeline.rerun_sink import RerunSink

    rec = rr.RecordingStream("ballplate-test", recording_id="in-process")
    rec.save(str(path))
    return rec, RerunSink(load_rig(), rec)


@pytest.mark.parametrize("camera, duration", [("pixy2", 1.5), ("opencv", 0.4)])
def test_the_writer_process_records_every_entity_and_value_the_in_process_sink_records(tmp_path, camera, duration):
    rig = load_rig()
    rec, inside = _in_process_recording(tmp_path / "inside.rrd")
    writer = RerunFileSink(rig, tmp_path / "writer.rrd")
    res = run_sim(rig, "pid", duration=duration, start_xy=(0.07, -0.04), seed=2, sinks=[inside, writer], camera=camera)
    rec.flush()
    rec.disconnect()
    assert res.stop.completed and writer.dropped == 0
    a, b = recording_rows(tmp_path / "inside.rrd"), recording_rows(tmp_path / "writer.rrd")
    assert a.keys() == b.keys()
    assert all(a[key] == b[key] for key in a), [key for key in a if a[key] != b[key]][:5]
    # the rows are the run's: every frame is in the ball's series, the camera's images when it ran on frames
    frames = {r.frame for r in res.records}
    assert {f for (entity, static, f) in b if entity == "/series/ball/x" and not static} == frames
    images = {f for (entity, static, f) in b if entity == "/camera/image" and not static}
    assert images == (frames if camera == "opencv" else set())
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    check = subprocess.run([rerun, "rrd", "verify", str(tmp_path / "writer.rrd")], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr
    from rerun_bindings import check_for_rrd_footer

    assert check_for_rrd_footer(str(tmp_path / "writer.rrd"))  # written to the end, not cut off at exit
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inside.rrd", "writer.rrd"]  # no temporary left


def test_a_writer_that_dies_is_one_line_of_error_and_no_file(tmp_path):
    def dying(tmp):
        return [sys.executable, "-c", "import sys; sys.stderr.write('disk on fire\\nno space left\\n'); sys.exit(3)"]

    path = tmp_path / "run.rrd"
    sink = RerunFileSink(load_rig(), path, command=dying)
    with pytest.raises(BallplateError) as info:  # the CLI's one line and exit 2
        run_sim(load_rig(), "pid", duration=1.0, start_xy=(0.05, 0.02), seed=1, sinks=[sink])
    message = str(info.value)
    assert "\n" not in message and "the recording writer failed (exit 3): no space left" in message
    assert list(tmp_path.iterdir()) == []


def _stuck(tmp):
    return [sys.executable, "-c", "import time; time.sleep(120)"]  # never reads: a writer that stopped


def test_a_stuck_writer_costs_frames_counted_never_the_loop_and_times_out_with_no_file(tmp_path):
    rig = load_rig()
    records = run_sim(rig, "pid", duration=2.0, start_xy=(0.05, 0.02), seed=1).records
    ticks = iter(np.arange(0, 10**6) / 64.0)  # 1/64 s a clock read: a batch every 16 frames
    path = tmp_path / "run.rrd"
    sink = RerunFileSink(rig, path, flush_s=0.25, clock=lambda: float(next(ticks)), queue_batches=2,
                         finish_timeout_s=3.0,
                         command=_stuck)
    sink.start({})
    image = np.full((480, 640, 3), 7, np.uint8)  # a camera frame: a pipe of 1 MiB holds about one
    slowest = 0.0
    for r in records:
        t0 = time.perf_counter()
        sink.frame(r, types.SimpleNamespace(frame=image, pixel=None))
        slowest = max(slowest, time.perf_counter() - t0)
    assert slowest < 1.0  # a loop that waited on the writer would wait for its 120 s
    result = RunResult(records, {}, Stop(StopReason.DURATION, "done"))
    t0 = time.monotonic()
    with pytest.raises(RecordingWriterError, match="did not finish within 3 s"):
        sink.end(result)
    assert time.monotonic() - t0 < 30
    handed = len(records) // 16
    # the sender holds one batch (waiting on the pipe) and the queue two (one fewer if the sender had not
    # taken the first yet): every later batch was dropped, and counted
    assert handed >= 6 and sink.dropped in (16 * (handed - 3), 16 * (handed - 2))
    assert result.counters["sink_frames_dropped"] == {"RerunFileSink": sink.dropped}
    assert list(tmp_path.iterdir()) == []


def test_a_run_that_never_began_leaves_no_file_and_no_writer(tmp_path):
    sink = RerunFileSink(load_rig(), tmp_path / "run.rrd")
    sink.abort()  # returns only once the writer has exited (it waits for it)
    assert list(tmp_path.iterdir()) == []


_PROBE = """
import json, sys
from ballplate.cli import main
code = main(json.loads(sys.argv[1]))
print(json.dumps({"code": code, "rerun": sorted(m for m in sys.modules if m.split(".")[0] == "rerun")}))
"""


def test_balance_sim_save_imports_no_rerun_in_the_run_process_and_the_file_verifies(tmp_path):
    path = tmp_path / "run.rrd"
    argv = ["balance", "--sim", "--duration", "1", "--no-progress", "--save", str(path)]
    out = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(argv)], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    probe = json.loads(out.stdout.splitlines()[-1])
    assert probe == {"code": 0, "rerun": []}
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    check = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr


def test_messages_read_back_as_written_and_a_cut_stream_is_an_error(tmp_path):
    import io

    stream = io.BytesIO()
    table = np.arange(12.0).reshape(3, 4)
    n = write_message(stream, "batch", {"table": table})
    assert len(stream.getvalue()) == HEADER.size + n
    write_message(stream, "end", "done")
    stream.seek(0)
    kind, payload = read_message(stream)
    assert kind == "batch" and np.array_equal(payload["table"], table)
    assert read_message(stream) == ("end", "done")
    assert read_message(stream) is None  # a clean end between messages
    with pytest.raises(WriterStreamError, match="short of a message"):
        read_message(io.BytesIO(stream.getvalue()[:HEADER.size + 5]))


def test_the_writer_given_no_end_removes_its_file_and_says_why_in_one_line(tmp_path):
    import io

    path = tmp_path / "run.rrd"
    stream = io.BytesIO()
    write_message(stream, "open", {"rig": load_rig(), "application_id": "ballplate-test"})
    write_message(stream, "start", {})
    out = subprocess.run([sys.executable, "-m", "ballplate.pipeline.rerun_writer", str(path)],
                         input=stream.getvalue(), capture_output=True, timeout=120)
    assert out.returncode == 1
    assert out.stderr.decode().strip() == ("WriterStreamError: the run's process closed the stream "
                                           "before the run ended")
    assert not path.exists()


def test_an_interrupt_while_the_writer_finishes_leaves_no_file_and_no_writer(tmp_path):
    import os
    import signal
    import threading

    sink = RerunFileSink(load_rig(), tmp_path / "run.rrd", command=_stuck)
    sink.start({})
    threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()  # a second Ctrl-C during the end
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        sink.end(RunResult([], {}, Stop(StopReason.INTERRUPTED, "Ctrl-C")))
    # the writer killed at the interrupt, not left to sleep out its 120 s nor to the 60 s finish timeout
    assert time.monotonic() - t0 < 10
    assert list(tmp_path.iterdir()) == []


def test_a_batch_the_writer_cannot_log_is_its_one_line_error_and_no_file(tmp_path):
    import io

    path = tmp_path / "run.rrd"
    stream = io.BytesIO()
    write_message(stream, "open", {"rig": load_rig(), "application_id": "ballplate-test"})
    write_message(stream, "start", {})
    write_message(stream, "batch", ("not a table", []))
    write_message(stream, "end", "")
    out = subprocess.run([sys.executable, "-m", "ballplate.pipeline.rerun_writer", str(path)],
                         input=stream.getvalue(), capture_output=True, timeout=120)
    assert out.returncode == 1
    lines = out.stderr.decode().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("TypeError")
    assert not path.exists()
