"""Hold the interpreter lock as a long C call in code under test would, for the stall-watch tests.

Bytecode run with the switch interval past its end holds it for a set time on any machine.
"""

import sys
import threading
import time

from stall_watch import TICK_S


def hold_the_gil(seconds: float) -> float:
    """Hold the lock ``seconds``; the worst a thread of this process overslept its 5 ms sleeps meanwhile (s),
    which is what a watch inside the process would have read as a stall."""
    worst, done = [0.0], threading.Event()

    def tick():
        while not done.is_set():
            t = time.monotonic()
            time.sleep(TICK_S)
            worst[0] = max(worst[0], time.monotonic() - t - TICK_S)

    ticker = threading.Thread(target=tick)
    ticker.start()
    time.sleep(0.05)  # the ticker is sleeping when the hold begins
    before = sys.getswitchinterval()
    sys.setswitchinterval(10.0 * seconds + 1.0)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            pass
    finally:
        sys.setswitchinterval(before)
    done.set()
    ticker.join()
    return worst[0]
