"""A Rerun logger that cannot keep up loses frames (counted, reported) and never holds the loop up;
and the column sink sends a few times a run, not once a frame."""

import threading

import numpy as np

from ballplate.pipeline.run_summary import summary_lines
from ballplate.core.config import load_rig
from ballplate.evaluation.simulate import run_sim
from ballplate.pipeline.rerun_sink import RerunSink
from ballplate.pipeline.sinks import Sink, ThreadedSink

from test_rerun_series import read_series

QUEUE = 8


class StuckRerunSink(RerunSink):
    """A Rerun sink whose every frame waits for ``release``: a viewer that stopped taking data."""

    def __init__(self, rig, recording, release: threading.Event):
        super().__init__(rig, recording)
        self.release = release
        self.received: list[int] = []
        self.handled = 0

    def frame(self, rec, obs):
        self.received.append(int(rec.frame))
        assert self.release.wait(60.0), "never released"
        super().frame(rec, obs)
        self.handled += 1


class Releaser(Sink):
    """Ended before the stuck sink: notes how far that sink had got when the loop was done, then frees it."""

    def __init__(self, stuck: StuckRerunSink, release: threading.Event):
        self.stuck, self.release = stuck, release
        self.handled_at_loop_end = None

    def end(self, result):
        self.handled_at_loop_end = self.stuck.handled
        self.release.set()


def test_a_stuck_logger_drops_frames_and_the_loop_runs_every_frame(tmp_path):
    import rerun as rr

    rig = load_rig()
    rec = rr.RecordingStream("ballplate-test", recording_id="stuck-logger")
    path = tmp_path / "stuck.rrd"
    rec.save(str(path))
    release = threading.Event()
    stuck = StuckRerunSink(rig, rec, release)
    threaded = ThreadedSink(stuck, maxsize=QUEUE)
    releaser = Releaser(stuck, release)
    res = run_sim(rig, "pid", duration=1.0, start_xy=(0.05, 0.02), seed=1, sinks=[releaser, threaded])
    rec.flush()
    rec.disconnect()
    n = len(res.records)
    assert res.stop.completed and n > 4 * QUEUE
    # the loop ran all its frames while the logger had not finished a single one
    assert releaser.handled_at_loop_end == 0
    # the logger took its first frame and a queue's worth (one more if it took the start item late);
    # every other frame was dropped, and the count says so
    received = len(stuck.received)
    assert QUEUE <= received <= QUEUE + 2
    assert threaded.dropped == n - received
    assert res.counters["sink_frames_dropped"] == {"StuckRerunSink": n - received}
    assert f"StuckRerunSink fell behind and skipped {n - received} frames" in "\n".join(
        summary_lines(res, rig, "pid"))
    # what it did receive is in the recording, exactly those frames
    series = read_series(path, "/series/ball/x")
    assert sorted(series) == sorted(stuck.received)
    truth = {r.frame: r.truth["x"] * 1000.0 for r in res.records}
    assert all(abs(series[f] - truth[f]) < 1e-9 for f in series)


def test_the_sink_sends_a_few_times_a_second_of_wall_time_not_every_frame(tmp_path):
    import rerun as rr

    rig = load_rig()
    rec = rr.RecordingStream("ballplate-test", recording_id="send-rate")
    rec.save(str(tmp_path / "rate.rrd"))
    ticks = iter(np.arange(0, 10**6) / 64.0)  # a clock that advances 1/64 s (exact) every time it is read
    sink = RerunSink(rig, rec, flush_s=0.25, clock=lambda: float(next(ticks)))
    res = run_sim(rig, "pid", duration=2.0, start_xy=(0.05, 0.02), seed=1, sinks=[sink])
    n = len(res.records)
    # one clock read a frame (1/64 s), a send when 0.25 s have passed since the last one: every 16 frames,
    # plus the last one at the end
    assert n > 64 and sink.batches == n // 16 + 1
    rec.flush()
    rec.disconnect()
    # sent in batches, still every frame's value
    steps = read_series(tmp_path / "rate.rrd", "/series/steps/B")
    assert [steps[r.frame] for r in res.records] == [float(r.steps[1]) for r in res.records]


class StuckSenderSink(RerunSink):
    """A Rerun sink whose sender thread waits for ``release`` before each batch: a disk or viewer that stalls."""

    def __init__(self, rig, recording, release: threading.Event, **kw):
        self.release = release
        self.sent = 0
        super().__init__(rig, recording, **kw)

    def _send_batch(self, batch):
        assert self.release.wait(60.0), "never released"
        super()._send_batch(batch)
        self.sent += 1


class SenderReleaser(Sink):
    """Ended before the stuck sink: notes how many batches it had sent when the loop was done, then frees it."""

    def __init__(self, stuck: StuckSenderSink, release: threading.Event):
        self.stuck, self.release = stuck, release
        self.sent_at_loop_end = None

    def end(self, result):
        self.sent_at_loop_end = self.stuck.sent
        self.release.set()


def test_a_stuck_sender_drops_whole_batches_counted_and_the_loop_never_waits(tmp_path):
    import rerun as rr

    rig = load_rig()
    rec = rr.RecordingStream("ballplate-test", recording_id="stuck-sender")
    path = tmp_path / "stuck.rrd"
    rec.save(str(path))
    release = threading.Event()
    ticks = iter(np.arange(0, 10**6) / 64.0)  # 1/64 s a clock read: a batch every 16 frames
    stuck = StuckSenderSink(rig, rec, release, flush_s=0.25, clock=lambda: float(next(ticks)), queue_batches=2)
    releaser = SenderReleaser(stuck, release)
    res = run_sim(rig, "pid", duration=2.0, start_xy=(0.05, 0.02), seed=1, sinks=[releaser, stuck])
    rec.flush()
    rec.disconnect()
    n = len(res.records)
    handed = n // 16  # batches handed over during the loop
    assert res.stop.completed and handed >= 6
    assert releaser.sent_at_loop_end == 0  # the loop ran every frame while nothing could be sent
    # the sender holds one batch and the queue two (one fewer if it had not taken the first yet):
    # every later batch of 16 frames was dropped, and counted
    assert stuck.dropped in (16 * (handed - 3), 16 * (handed - 2))
    assert res.counters["sink_frames_dropped"] == {"StuckSenderSink": stuck.dropped}
    assert f"StuckSenderSink fell behind and skipped {stuck.dropped} frames" in "\n".join(
        summary_lines(res, rig, "pid"))
    # what was not dropped is in the recording, every value the run's
    series = read_series(path, "/series/ball/x")
    assert len(series) == n - stuck.dropped
    truth = {r.frame: r.truth["x"] * 1000.0 for r in res.records}
    assert all(abs(series[f] - truth[f]) < 1e-9 for f in series)


def test_the_sender_works_within_its_pace_of_a_frame_and_then_waits_for_the_next_frame():
    """Paced: after a tick the sender may go on for ``pace_s``; later it waits for the loop's next frame;
    a loop that has not ticked for IDLE_S, or a closed sender, never makes it wait."""
    import time

    from ballplate.pipeline.rerun_sender import BatchSender

    now = [0.0]
    sender = BatchSender(lambda batch: None, pace_s=0.004, clock=lambda: now[0])
    sender.tick()
    now[0] = 0.003  # inside the pace: no wait
    t0 = time.monotonic()
    sender.pause()
    assert time.monotonic() - t0 < 0.03
    now[0] = 0.010  # past it: wait for the next frame's tick
    threading.Timer(0.05, sender.tick).start()
    t0 = time.monotonic()
    sender.pause()
    assert time.monotonic() - t0 >= 0.045
    now[0] = 0.010 + 2 * BatchSender.IDLE_S  # the loop went quiet: no wait
    t0 = time.monotonic()
    sender.pause()
    assert time.monotonic() - t0 < 0.03
    sender.tick()
    now[0] += 0.010
    sender.close()  # the run is over: no wait
    t0 = time.monotonic()
    sender.pause()
    assert time.monotonic() - t0 < 0.03


def test_an_unpaced_sender_never_waits():
    import time

    from ballplate.pipeline.rerun_sender import BatchSender

    now = [0.0]
    sender = BatchSender(lambda batch: None, pace_s=None, clock=lambda: now[0])
    sender.tick()
    now[0] = 0.05
    t0 = time.monotonic()
    sender.pause()
    assert time.monotonic() - t0 < 0.03
    sender.close()


def test_a_sender_a_batch_behind_catches_up_unpaced():
    """A slow loop (a rendered camera: 100 ms a frame) leaves 4 ms of each frame to the sender; once a batch
    waits behind the one being sent, the sender stops pacing rather than fall behind and drop frames."""
    import time

    from ballplate.pipeline.rerun_sender import BatchSender

    now = [0.0]
    busy, free = threading.Event(), threading.Event()

    def send(batch):
        busy.set()
        assert free.wait(10.0)

    sender = BatchSender(send, pace_s=0.004, clock=lambda: now[0])
    sender.tick()
    assert sender.put("first", 1)
    assert busy.wait(10.0)  # the thread is inside the first batch
    assert sender.put("second", 1)  # and this one waits for it
    now[0] = 0.05  # past the pace, not idle: would wait, were the sender not behind
    t0 = time.monotonic()
    sender.pause()
    assert time.monotonic() - t0 < 0.03
    free.set()
    sender.close()
    assert sender.dropped_frames == 0
