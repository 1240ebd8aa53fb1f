"""What the virtual rig's own ball did while the firmware ran: the truth a live run is judged on.

The host of a live run knows the ball only as its estimator has it; the virtual rig knows where
its simulated ball really was. :class:`BallTruth` keeps, for each camera frame while the
firmware is RUNNING, the ball (plate frame, m), the plate's real tilt (rad) and whether the
frame carried the ball's block; a stretch of RUNNING is one run, timed from its start.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class TruthRun:
    """One RUNNING stretch's samples (times in s from the stretch's start, on the firmware's clock)."""

    started_s: float
    t: list = field(default_factory=list)
    xy: list = field(default_factory=list)
    tilt: list = field(default_factory=list)
    seen: list = field(default_factory=list)
    lost: bool = False
    ended_s: float | None = None
    wall: list = field(default_factory=list)  # the host machine's monotonic clock at each sample (s)
    z: list = field(default_factory=list)  # the ball's lowest point above the plate (m): a bounce's hops
    impacts: list = field(default_factory=list)  # impacts on the plate so far

    @property
    def clock_ratio(self) -> float | None:
        """The rig's seconds per wall second over the run: 1 in real time, less when the virtual rig was
        starved of CPU (its clock stalls rather than jumps, and its plant with it)."""
        if len(self.t) < 2 or self.wall[-1] <= self.wall[0]:
            return None
        return (self.t[-1] - self.t[0]) / (self.wall[-1] - self.wall[0])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, xy, tilt, seen) as arrays."""
        return (np.array(self.t, float), np.array(self.xy, float).reshape(-1, 2), np.array(self.tilt, float),
                np.array(self.seen, bool))


class BallTruth:
    """The simulated ball sampled at each camera frame during each RUNNING stretch (thread-safe)."""

    def __init__(self):
        self.runs: list[TruthRun] = []
        self._current: TruthRun | None = None
        self._lock = threading.Lock()
        self.last_state: int | None = None  # the firmware's state at the last change, as given to on_state

    def on_state(self, t: float, running: bool, state: int | None = None) -> None:
        """The firmware's state changed at ``t`` (to ``state``): a RUNNING stretch begins or ends."""
        with self._lock:
            self.last_state = state
            if running and self._current is None:
                self._current = TruthRun(started_s=t)
                self.runs.append(self._current)
            elif not running and self._current is not None:
                self._current.ended_s = t
                self._current = None

    def sample(self, t: float, state, blocks) -> None:
        """One camera frame at ``t``: ``state`` the simulator's truth, ``blocks`` what the camera sent."""
        with self._lock:
            run = self._current
            if run is None:
                return
            run.t.append(t - run.started_s)
            run.wall.append(time.monotonic())
            run.xy.append((math.nan, math.nan) if state.lost else (state.x, state.y))
            run.tilt.append(math.hypot(state.roll, state.pitch))
            run.seen.append(bool(blocks) and not state.lost)
            run.lost = run.lost or bool(state.lost)
            run.z.append(float(getattr(state, "z", 0.0)))
            run.impacts.append(int(getattr(state, "impacts", 0)))

    @property
    def last_run(self) -> TruthRun | None:
        """The latest RUNNING stretch with samples (the one a metrics file describes), or None."""
        with self._lock:
            return next((r for r in reversed(self.runs) if r.t), None)
