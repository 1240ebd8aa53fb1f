"""Stepper motors as time-optimal trapezoidal moves, solved in closed form.

Each motor follows its latest step target under a speed and an acceleration
limit, as the firmware's step generator does. The motion is planned
analytically from the motor's position and velocity at the moment a target
arrives (a retarget mid-move decelerates properly, and only overshoots when
the motor cannot stop in time), so evaluating the motor at any time costs a
few float operations and no integration error builds up. The shaft sits on
whole microsteps: :meth:`StepperAxis.steps_at` rounds the continuous profile.
"""

from __future__ import annotations

import math

from ballplate.control.stepper_motion import plan_move

__all__ = ["StepperAxis", "plan_move"]


class StepperAxis:
    """One motor: integer step target, continuous profile, whole-step shaft position."""

    __slots__ = ("vmax", "amax", "target", "_segs", "_rest_p", "_idx")

    def __init__(self, position: int, vmax: float, amax: float):
        self.vmax = float(vmax)
        self.amax = float(amax)
        self.target = int(position)
        self._rest_p = float(position)
        # (t_start, t_end, p_start, v_start, a), absolute times
        self._segs: list[tuple[float, float, float, float, float]] = []
        self._idx = 0

    def retarget(self, t: float, target: int, vmax: float | None = None,
                 amax: float | None = None) -> None:
        """New target (and optionally new limits) effective at time t.

        t must not go back before the last retarget. A lowered speed limit
        mid-move is reached by braking at the acceleration limit.
        """
        target = int(target)
        vmax = self.vmax if vmax is None else float(vmax)
        amax = self.amax if amax is None else float(amax)
        if target == self.target and vmax == self.vmax and amax == self.amax:
            return
        p, v, _ = self.state_at(t)
        self.vmax, self.amax = vmax, amax
        self.target = target
        segs = []
        ts, ps, vs = t, p, v
        for dur, a in plan_move(p, v, float(target), self.vmax, self.amax):
            segs.append((ts, ts + dur, ps, vs, a))
            ps += vs * dur + 0.5 * a * dur * dur
            vs += a * dur
            ts += dur
        self._segs = segs
        self._idx = 0
        self._rest_p = float(target)

    def state_at(self, t: float) -> tuple[float, float, float]:
        """(position steps, velocity steps/s, acceleration steps/s^2) at time t."""
        segs = self._segs
        if not segs:
            return self._rest_p, 0.0, 0.0
        i = self._idx
        if i < len(segs) and t < segs[i][0] or i >= len(segs) and t < segs[-1][1]:
            i = 0  # queried before the cached segment: rewind (rare)
        n = len(segs)
        while i < n and t >= segs[i][1]:
            i += 1
        self._idx = i
        if i >= n:
            return self._rest_p, 0.0, 0.0
        t0, _, p0, v0, a = segs[i]
        tau = t - t0
        if tau < 0.0:
            tau = 0.0
        return p0 + v0 * tau + 0.5 * a * tau * tau, v0 + a * tau, a

    def steps_at(self, t: float) -> int:
        """Whole microstep position at time t."""
        return int(math.floor(self.state_at(t)[0] + 0.5))

    @property
    def finish_time(self) -> float:
        """When the current move ends (0 if no move was ever planned)."""
        return self._segs[-1][1] if self._segs else 0.0
