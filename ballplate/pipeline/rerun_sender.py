"""The thread that sends a Rerun sink's batches, so the control loop never waits for the logger.

The loop hands over a batch a few times a second (one queue put, not one a
frame). A batch that finds the bounded queue full is dropped and its frames are
counted: a viewer or a disk that cannot keep up costs frames of the recording,
never time of the loop. With ``pace_s`` the thread also keeps out of the loop's
way in time: the loop calls :meth:`tick` after each frame, and the sender,
between the calls of a batch (:meth:`pause`), sends only within ``pace_s`` of the
last tick, so its Python (which holds the GIL) runs while the loop waits for its
next frame instead of when that frame arrives.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Callable


class BatchSender:
    """Runs ``send(batch)`` on its own thread for every batch :meth:`put` could queue."""

    IDLE_S = 0.1  # a loop that has not ticked for this long is not running frames: no pacing

    def __init__(self, send: Callable[[object], None], maxsize: int = 8, name: str = "rerun-send",
                 pace_s: float | None = None, clock: Callable[[], float] = time.monotonic):
        self._send = send
        self.pace_s = pace_s
        self._clock = clock
        self._ticked = threading.Event()
        self._last_tick = clock()
        self.q: queue.Queue = queue.Queue(maxsize)
        self.dropped_frames = 0  # frames of the batches that found the queue full
        self.error: BaseException | None = None
        self._closed = False
        self.thread = threading.Thread(target=self._work, name=name, daemon=True)
        self.thread.start()

    def put(self, batch, frames: int, wait: bool = False) -> bool:
        """Queue ``batch`` (of ``frames`` frames) without waiting; False (frames counted as dropped) when full.

        ``wait``: the run is over, the last batch may wait for room.
        """
        try:
            self.q.put(batch, block=wait)
            return True
        except queue.Full:
            self.dropped_frames += frames
            return False

    def tick(self) -> None:
        """The loop has finished a frame: the sender may work for ``pace_s`` from now."""
        self._last_tick = self._clock()
        self._ticked.set()

    def pause(self) -> None:
        """Between two calls of a batch: past ``pace_s`` since the last tick, wait for the next one.

        Not at all once the loop has not ticked for ``IDLE_S`` (it is not running frames: homing, a stalled
        link), :meth:`close` was called (the run is over), or another batch is waiting (a slow loop, whose
        frames leave too little room: the recording keeps up first), so pacing does not make it fall behind.
        """
        if self.pace_s is None or self._closed or not self.q.empty():
            return  # unpaced, or over, or behind by a batch: catching up comes before keeping out of the way
        since = self._clock() - self._last_tick
        if self.pace_s < since < self.IDLE_S:
            self._ticked.clear()
            self._ticked.wait(self.IDLE_S - since)

    def close(self) -> None:
        """Send what is queued, stop the thread and raise the first error a send raised."""
        if not self._closed:
            self._closed = True
            self.q.put(None)
            self.thread.join()
        if self.error is not None:
            raise self.error

    def _work(self) -> None:
        while True:
            batch = self.q.get()
            if batch is None:
                return
            if self.error is not None:
                continue
            try:
                self._send(batch)
            except BaseException as exc:  # raised by close(), never kills the loop
                self.error = exc
