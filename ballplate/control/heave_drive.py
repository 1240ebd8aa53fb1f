"""The plate's heave as the drive makes it: the commanded heave, late and acceleration-limited.

Why: the plate is not where it was commanded. A heave command computed from the frame captured at
``t`` reaches the motors at ``t + latency`` (the rig file's camera latency is capture to the
command taking effect), and the motors then move to it on the step generator's time-optimal
trapezoid (:func:`~ballplate.control.stepper_motion.plan_move`) under the drive's speed and
acceleration. A ball estimated against the commanded plate meets it early, where the plate is not
yet. :class:`HeaveDrive` follows the commands through that model, with the figures the bounce
planner plans with (:func:`drive_heave_limits`), never the plant's truth. Heave is taken as one
axis: near home the three legs' motion is a common stroke scaled by the crank's slope.
"""

from __future__ import annotations

import math
from dataclasses import replace

from ballplate.control.heave_bounds import HeaveLimits, heave_limits
from ballplate.control.stepper_motion import plan_move
from ballplate.core.config import RigConfig
from ballplate.core.errors import ControllerError


def measured_drive(rig: RigConfig) -> HeaveLimits | None:
    """The heave the drive was measured to give: ``rig``'s limits at its ``drive_accel_steps_s2``
    (None: not measured, or not below the firmware's ``max_accel_steps_s2``)."""
    st = rig.stepper
    if not 0.0 < st.drive_accel_steps_s2 < st.max_accel_steps_s2:
        return None
    return heave_limits(rig.replace(stepper=replace(st, max_accel_steps_s2=st.drive_accel_steps_s2)))


def drive_heave_limits(rig: RigConfig) -> tuple[float, float]:
    """(speed m/s, acceleration m/s^2) of the plate's heave from rest: the measured drive's where
    the rig file has it (``[stepper] drive_accel_steps_s2``), else the firmware's limits."""
    limits = measured_drive(rig) or heave_limits(rig)
    return limits.max_speed, limits.max_accel


class HeaveDrive:
    """The plate's heave under a stream of heave targets, each taking effect ``delay`` after it was given.

    Parameters
    ----------
    home : float
        The heave (m) the plate rests at before the first target.
    speed, accel : float
        The drive's heave speed (m/s) and acceleration (m/s^2) limits.
    delay : float
        From the time a target is given to it taking effect at the motors (s).
    """

    def __init__(self, home: float, speed: float, accel: float, delay: float):
        for name, value in (("speed", speed), ("accel", accel)):
            if not (value > 0.0 and math.isfinite(value)):
                raise ControllerError(f"heave drive: {name} must be positive, got {value}")
        if not (delay >= 0.0 and math.isfinite(delay)):
            raise ControllerError(f"heave drive: delay must be >= 0 s, got {delay}")
        self.home, self.speed, self.accel, self.delay = float(home), float(speed), float(accel), float(delay)
        self.reset()

    def reset(self) -> None:
        """The plate at rest at home, no target given."""
        self.pending: list[tuple[float, float]] = []  # (effective time, height), in time order
        self.segments: list[tuple[float, float, float, float]] = []  # (start, height, rate, accel)
        self.start = (-math.inf, self.home, 0.0)  # the move in force: from (time, height, rate)
        self.target = self.home
        self.commanded = False

    def command(self, t: float, height: float) -> None:
        """The heave ``height`` (m) given at ``t``: the motors take it at ``t + delay``."""
        if not math.isfinite(height):
            raise ControllerError(f"heave drive: a heave target must be finite, got {height}")
        when = t + self.delay
        if self.pending and when < self.pending[-1][0]:
            when = self.pending[-1][0]  # a clock that stepped back: the target follows the last
        self.pending.append((when, float(height)))
        self.commanded = True

    def state_at(self, t: float) -> tuple[float, float]:
        """(height m, rate m/s) of the plate at ``t``, every target that took effect by then applied.

        ``t`` should not go back before an earlier query's targets took effect (the loop's times
        go forward); the move in force is evaluated at whatever ``t`` is asked.
        """
        while self.pending and self.pending[0][0] <= t:
            when, height = self.pending.pop(0)
            self._retarget(when, height)
        return self._evaluate(t)

    def _retarget(self, when: float, height: float) -> None:
        """A time-optimal move from the plate's state at ``when`` to rest at ``height``."""
        z, v = self._evaluate(when)
        self.segments = []
        ts = when
        for dur, a in plan_move(z, v, height, self.speed, self.accel):
            self.segments.append((ts, z, v, a))
            z += v * dur + 0.5 * a * dur * dur
            v += a * dur
            ts += dur
        self.start = (ts, height, 0.0)  # at rest on the target once the segments are done
        self.target = height

    def _evaluate(self, t: float) -> tuple[float, float]:
        """(height, rate) on the move in force at ``t``: its segment there, or at rest on its target after."""
        for i, (ts, z, v, a) in enumerate(self.segments):
            end = self.segments[i + 1][0] if i + 1 < len(self.segments) else self.start[0]
            if t < end:
                tau = max(t - ts, 0.0)
                return z + v * tau + 0.5 * a * tau * tau, v + a * tau
        return self.start[1], 0.0
