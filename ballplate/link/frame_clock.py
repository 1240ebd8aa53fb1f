"""When a forwarded camera frame arrived, read off the board's clock instead of the host's.

The host stamps each BLOCKS frame when its reader thread gets it: that time carries the pty or USB
serial, the reader's wake-up and a busy machine's scheduling, several ms that change from frame to
frame. The board stamps the same frame when it read it from the Pixy2, on a clock nothing on the host
delays. The loop takes a frame's capture as its arrival less the camera's latency, so every ms of
jitter in the arrival is a ms of error in when the ball was where it was seen: at 150 mm/s a frame
received 5 ms late reads the ball 0.75 mm behind, and the filter's velocity jumps with it.

:class:`BoardFrameClock` places each frame at its board stamp plus the typical delay from board to
host, the median of (host arrival - board stamp) over the last :data:`WINDOW_S` of frames: the
frames keep the board's even spacing, and on average arrive when the host received them, which is
the time base the rig file's identified latency was measured on. A window, not the whole run, so
the two clocks may drift apart (a board's resonator is off by up to a few tenths of a percent).
"""

from __future__ import annotations

import collections
import statistics

WINDOW_S = 2.0  # s of board time the typical delay is taken over (120 frames at 60 fps)


class BoardFrameClock:
    """Frame arrivals on the host's clock, at the board's stamps plus the typical delay (s)."""

    def __init__(self, window_s: float = WINDOW_S):
        if not window_s > 0.0:
            raise ValueError(f"window_s must be positive, got {window_s}")
        self.window_s = float(window_s)
        self._lags: collections.deque = collections.deque()  # (board stamp, host arrival - board stamp)

    def arrival(self, board_s: float, host_s: float) -> float:
        """The host time (s) the frame stamped ``board_s`` on the board is taken to have arrived at,
        given it was received at ``host_s``."""
        lags = self._lags
        lags.append((board_s, host_s - board_s))
        while lags[0][0] < board_s - self.window_s:
            lags.popleft()
        return board_s + statistics.median(lag for _, lag in lags)
