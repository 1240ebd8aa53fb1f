"""The plate's heave as the steppers make it: one rest-to-rest move per position target.

Why a model of the drive and not of a wished-for profile: the firmware (and the simulator's
steppers) move each motor time-optimally to its latest target and stop there, at the one
acceleration limit ``a``. A target ``D`` away from rest is ``+a`` for ``tau / 2`` and ``-a``
for ``tau / 2``, ``tau = 2 sqrt(D / a)``, and a new target sent while the motor brakes towards
the old one, on the far side of it, leaves that braking as it was: the motor stops, then starts
the new move from rest. A bounce planned as such moves knows the plate's speed at the impact
from two numbers (the stroke and when it starts), where a profile sampled once a frame and
chased by the drive does not. The impact is planned on the stroke's braking half, where the
plate decelerates (by less than g) and an early or late ball is corrected, not driven further off
(docs/reference/bounce-feasibility.md, section 5).
"""

from __future__ import annotations

import math

from ballplate.core.config import G


def move_time(distance: float, accel: float) -> float:
    """Duration (s) of a rest-to-rest move of ``distance`` (m, either sign) at ``accel`` (m/s^2)."""
    if accel <= 0.0:
        return math.inf if distance else 0.0
    return 2.0 * math.sqrt(abs(distance) / accel)


def move_state(distance: float, accel: float, since: float) -> tuple[float, float]:
    """(offset m, speed m/s) ``since`` seconds into a rest-to-rest move of ``distance`` (m).

    The offset is from the move's start, signed as ``distance``; before the start it is 0 and
    after the end ``distance``, both at rest.
    """
    tau = move_time(distance, accel)
    if since <= 0.0 or distance == 0.0:
        return 0.0, 0.0
    if since >= tau:
        return distance, 0.0
    sign = 1.0 if distance > 0.0 else -1.0
    if since <= tau / 2.0:
        return sign * 0.5 * accel * since * since, sign * accel * since
    left = tau - since
    return sign * (abs(distance) - 0.5 * accel * left * left), sign * accel * left


def stroke_for(since: float, speed: float, accel: float) -> float:
    """The upward move (m) from rest whose braking half passes ``speed`` (m/s) ``since`` s after it starts.

    On the braking half the speed is ``a (tau - since)``; ``tau = since + speed / a`` and the
    stroke is ``a tau^2 / 4``. ``since >= speed / a`` keeps the instant on the braking half.
    """
    tau = since + speed / accel
    return 0.25 * accel * tau * tau


def impact_on_stroke(gap: float, w: float, wait: float, speed: float, accel: float) -> float | None:
    """Seconds from the stroke's start to the impact that meets the plate braking at ``speed``.

    The ball is ``gap`` (m) above the plate's rest height, moving at ``w`` (m/s, up positive, world);
    the plate rests there for ``wait`` s, then makes the stroke of :func:`stroke_for` for the
    impact instant. Under gravity the ball's height and the plate's (``rest + stroke - speed^2 /
    (2 a)`` at the instant) meet where a quadratic in the instant is zero: the later root, where
    the ball is falling. None when there is no such root at or after the stroke's start.
    """
    c = wait
    qa = -(0.5 * G + 0.25 * accel)
    qb = w - G * c - 0.5 * speed
    qc = gap + w * c - 0.5 * G * c * c + 0.25 * speed * speed / accel
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return None
    root = (-qb - math.sqrt(disc)) / (2.0 * qa)  # qa < 0: this is the larger root
    return root if root >= 0.0 else None
