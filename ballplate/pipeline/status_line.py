"""What the operator sees of a live run while it runs, and the host loop's latency after it."""

from __future__ import annotations

import math
import sys
import time


class StatusLine:
    """A live one-line status on stderr, at most 8 times a second."""

    def __init__(self, stream=None):
        # the stderr of the moment it is made, not of the module's import (a caller may have replaced it since)
        self.stream = sys.stderr if stream is None else stream
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.last = 0.0
        self.frames = 0
        self.detected = 0

    def __call__(self, rec) -> None:
        self.frames += 1
        self.detected += rec.measured
        now = time.monotonic()
        if not self.enabled or now - self.last < 0.125:
            return
        self.last = now
        tilt = math.degrees(math.hypot(rec.tilt.roll, rec.tilt.pitch))
        self.stream.write(
            f"\r t {rec.t_cmd:7.2f} s  ball ({rec.est.x * 1000:7.1f}, {rec.est.y * 1000:7.1f}) mm  "
            f"ref ({rec.ref.x * 1000:6.1f}, {rec.ref.y * 1000:6.1f})  tilt {tilt:4.1f} deg  "
            f"seen {100.0 * self.detected / self.frames:5.1f}%  ")
        self.stream.flush()

    def done(self) -> None:
        if not self.enabled:
            return
        self.stream.write("\n")
        self.stream.flush()


def loop_latency(result) -> dict | None:
    """Host latency per frame, from taking the block off the link to writing the targets.

    That is the loop's whole step: locate, mapping, estimator, controller, safety,
    IK and the serial write of SET_TARGETS.
    """
    import numpy as np

    steps = np.array([r.step_s for r in result.records if r.updated]) if result else np.array([])
    if steps.size == 0:
        return None
    return {"median_ms": float(np.median(steps) * 1000.0), "p99_ms": float(np.percentile(steps, 99) * 1000.0),
            "frames": int(steps.size)}
