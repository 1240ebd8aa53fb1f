"""Frame arrivals read off the board's stamps: the host's receive jitter does not reach the frame times."""

import threading

import numpy as np
import pytest

from ballplate.link.devices import FirmwareBlockSource
from ballplate.link.frame_clock import BoardFrameClock

PERIOD = 1.0 / 60.0
DELAY = 0.003  # s: the board to the host, the fixed part


def _jittered(n: int, seed: int = 1, drift: float = 0.0):
    """Board stamps of a 60 Hz feed and host arrivals: a fixed delay plus 0-8 ms of receive jitter
    (uniform: its median 4 ms), the host's clock running ``drift`` fast."""
    rng = np.random.default_rng(seed)
    board = np.arange(n) * PERIOD
    jitter = rng.uniform(0.0, 0.008, n)
    host = 100.0 + board * (1.0 + drift) + DELAY + jitter
    return board, host


def test_the_arrivals_keep_the_boards_spacing_and_the_typical_delay():
    board, host = _jittered(600)
    clock = BoardFrameClock()
    arrival = np.array([clock.arrival(b, h) for b, h in zip(board, host)])
    late = arrival[120:]  # a full window behind them
    # the host's own receive times wander 2.3 ms (8 ms / sqrt(12)) about the feed's even spacing
    assert np.std(host - board) > 2e-3
    assert np.std(late - board[120:]) < 0.5e-3
    # on average where the host received them: the median delay, 3 + 4 ms
    assert np.median(late - board[120:] - 100.0) == pytest.approx(DELAY + 0.004, abs=0.6e-3)


def test_a_frame_received_late_is_placed_at_its_stamp():
    board, host = _jittered(300)
    host[200] += 0.040  # a 40 ms stall of the host's reader
    clock = BoardFrameClock()
    arrival = [clock.arrival(b, h) for b, h in zip(board, host)]
    assert arrival[200] - arrival[199] == pytest.approx(PERIOD, abs=1e-3)


def test_a_drifting_board_clock_is_followed():
    board, host = _jittered(3600, drift=0.003)  # the host's clock 0.3 % fast: 180 ms apart after a minute
    clock = BoardFrameClock()
    arrival = np.array([clock.arrival(b, h) for b, h in zip(board, host)])
    expected = 100.0 + board * 1.003 + DELAY + 0.004
    # the window's median trails the drift by half a window (3 ms over 2 s) at most
    assert np.max(np.abs(arrival[120:] - expected[120:])) < 4.5e-3


def test_the_window_must_be_positive():
    with pytest.raises(ValueError, match="window_s"):
        BoardFrameClock(0.0)


class _Link:
    """The link's side a block source reads: BLOCKS messages as the reader thread leaves them."""

    port = "fake"

    def __init__(self):
        self.blocks_cv = threading.Condition()
        self.blocks = []


def test_the_block_sources_frame_times_follow_the_boards_stamps():
    board, host = _jittered(240, seed=3)
    link = _Link()
    src = FirmwareBlockSource(link).open()
    times = []
    for k, (b, h) in enumerate(zip(board, host)):
        link.blocks.append({"frame": k + 1, "t_us": int(round(b * 1e6)), "host_t": h, "items": []})
        times.append(src.read().t)
    spacing = np.diff(times[120:])
    # the host's receive times would put 1.5-14.5 ms between frames; the board's stamps 16.7 ms
    assert np.max(np.abs(spacing - PERIOD)) < 1e-3
