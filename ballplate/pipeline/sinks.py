"""Where a run's frames go besides the controller: datasets, Rerun, CSV.

A sink receives ``start(meta)``, then ``frame(record, obs)`` for every frame,
then ``end(result)``. Slow sinks run on their own thread (:class:`ThreadedSink`)
so logging never stalls the control path; :func:`end_all` ends every sink
whatever any one of them does, so a failing logger never leaves another's file
half written.
"""

from __future__ import annotations

import queue
import threading
from typing import Iterable

from ballplate.core.errors import BallplateError
from ballplate.core.types import Observation
from ballplate.pipeline.records import FrameRecord, RunResult


class Sink:
    """Receives the run: ``start(meta)``, ``frame(record, obs)``, ``end(result)``.

    ``abort()`` is called instead of ``end`` when the run could not start (an
    output that cannot be opened): it removes what the sink began to write.
    """

    def start(self, meta: dict) -> None: ...

    def frame(self, record: FrameRecord, obs: Observation) -> None: ...

    def end(self, result: RunResult) -> None: ...

    def abort(self) -> None: ...

    @property
    def name(self) -> str:
        return type(self).__name__


class ThreadedSink(Sink):
    """Runs a slow sink on its own thread, off the control path.

    A sink that falls ``maxsize`` frames behind loses frames (counted in
    ``dropped`` and reported in the run's counters) rather than stalling the
    control loop. An error inside the sink is kept and raised by :meth:`end`.
    """

    def __init__(self, inner: Sink, maxsize: int = 10000):
        self.inner = inner
        self.q: queue.Queue = queue.Queue(maxsize)
        self.error: BaseException | None = None
        self.dropped = 0
        self.thread = threading.Thread(target=self._work, name=f"sink-{inner.name}", daemon=True)
        self.thread.start()

    @property
    def name(self) -> str:
        return self.inner.name

    def _work(self) -> None:
        while True:
            item = self.q.get()
            if item is None:
                return
            kind, args = item
            if self.error is not None:
                continue
            try:
                getattr(self.inner, kind)(*args)
            except BaseException as exc:  # reported at the end, never kills the loop
                self.error = exc

    def start(self, meta):
        self.q.put(("start", (meta,)))

    def frame(self, record, obs):
        try:
            self.q.put_nowait(("frame", (record, obs)))
        except queue.Full:
            self.dropped += 1

    def end(self, result):
        self.q.put(("end", (result,)))
        self.q.put(None)
        self.thread.join()
        if self.error is not None:
            raise self.error

    def abort(self):
        self.q.put(None)
        self.thread.join()
        self.inner.abort()


def end_all(sinks: Iterable[Sink], result: RunResult) -> list[str]:
    """End every sink; returns one line per sink that failed (none are skipped)."""
    errors = []
    for sink in sinks:
        try:
            sink.end(result)
        except Exception as exc:  # noqa: BLE001 - every sink gets its end, whatever one raises
            errors.append(f"{sink.name}: {exc}")
        if isinstance(sink, ThreadedSink) and sink.dropped:
            result.counters.setdefault("sink_frames_dropped", {})[sink.name] = sink.dropped
    return errors


def abort_all(sinks: Iterable[Sink]) -> None:
    """Remove what sinks began to write, for a run that never started."""
    for sink in sinks:
        try:
            sink.abort()
        except Exception:  # noqa: BLE001 - cleaning up after another error; keep going
            pass


def raise_sink_errors(errors: list[str]) -> None:
    if errors:
        raise BallplateError("logging failed: " + "; ".join(errors))
