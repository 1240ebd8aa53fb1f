"""What ends a live run safely: a SIGTERM taken as Ctrl-C, and the firmware's watchdog holding the plate."""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Callable

from ballplate.pipeline.records import Stop, StopReason


@contextlib.contextmanager
def sigterm_as_ctrl_c():
    """A SIGTERM raises KeyboardInterrupt("SIGTERM"), so it takes Ctrl-C's path: plate levelled, motors
    disabled, loggers ended. Python's default would end the process with the plate where it was, and
    the firmware's watchdog would then hold it there, tilted, with the motors energised."""
    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def stop_on_hold(link) -> Callable:
    """The loop's stop test: the firmware's watchdog put it in HOLD."""
    from ballplate.link import protocol_table

    hold = protocol_table.BY_STATE_NAME["HOLD"]

    def stop(rec, obs):
        if link.state == hold:
            return Stop(StopReason.RIG_STOPPED,
                        "firmware entered HOLD (its watchdog saw nothing valid for 250 ms); plate levelled")
        return None

    return stop
