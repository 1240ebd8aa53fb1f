"""The time-optimal move a stepper's generator makes to each target, in closed form.

Why in ``control``: the simulator's motors follow it (:mod:`ballplate.sim.steppers`), and the
estimator follows the plate through it (:mod:`ballplate.control.heave_drive`), so the motion law
is written once, below both. A move starts from any position and speed, never exceeds the speed
and acceleration limits, keeps the velocity continuous and ends at rest on the target.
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
