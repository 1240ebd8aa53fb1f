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


def plan_move(p0: float, v0: float, target: float, vmax: float, amax: float
              ) -> list[tuple[float, float]]:
    """Segments ``(duration s, acceleration steps/s^2)`` that bring (p0, v0) to rest at target.

    Time-optimal under |v| <= vmax and |a| <= amax with a continuous velocity:
    turn around first if moving away, brake and come back if too fast to stop
    before the target, otherwise accelerate, cruise if vmax is reached, brake.
    """
    d = target - p0
    s = 1.0 if d >= 0.0 else -1.0  # work in a frame where the target is ahead
    dist = s * d
    w = s * v0  # may exceed vmax if the limit was just lowered: then brake down to it
    segs: list[tuple[float, float]] = []
    if w < 0.0:  # moving away: stop, then a move from rest
        segs.append((-w / amax, amax))
        dist += w * w / (2.0 * amax)
        w = 0.0
    elif w * w / (2.0 * amax) > dist:  # cannot stop in time: brake past it, come back
        segs.append((w / amax, -amax))
        back = w * w / (2.0 * amax) - dist
        segs.extend((t, -a) for t, a in _from_rest(back, vmax, amax))
        return [(t, s * a) for t, a in segs if t > 0.0]
    segs.extend(_forward(dist, w, vmax, amax))
    return [(t, s * a) for t, a in segs if t > 0.0]


def _from_rest(dist: float, vmax: float, amax: float) -> list[tuple[float, float]]:
    return _forward(dist, 0.0, vmax, amax)


def _forward(dist: float, w: float, vmax: float, amax: float) -> list[tuple[float, float]]:
    """From speed w >= 0 toward a target ``dist`` ahead that w can stop short of."""
    if dist <= 0.0 and w <= 0.0:
        return []
    if w > vmax:  # over a lowered limit: brake to it, cruise, brake to rest
        cruise = max(dist - w * w / (2.0 * amax), 0.0) / vmax
        return [((w - vmax) / amax, -amax), (cruise, 0.0), (vmax / amax, -amax)]
    peak_sq = amax * dist + 0.5 * w * w
    peak = math.sqrt(max(peak_sq, 0.0))
    if peak <= vmax:
        return [(max(peak - w, 0.0) / amax, amax), (peak / amax, -amax)]
    accel_dist = (vmax * vmax - w * w) / (2.0 * amax)
    brake_dist = vmax * vmax / (2.0 * amax)
    cruise = max(dist - accel_dist - brake_dist, 0.0) / vmax
    return [((vmax - w) / amax, amax), (cruise, 0.0), (vmax / amax, -amax)]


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
