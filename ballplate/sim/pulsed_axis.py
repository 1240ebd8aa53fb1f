"""A motor moved by another planner's step pulses: where the pulses put it, at their rate.

On a real rig the drivers turn each motor one microstep per pulse the firmware sends, so the
shaft is wherever the firmware's planner has counted it. When the firmware's own core runs the
planner (the virtual rig behind ``sim-rig``), re-planning its step counts as targets for the
simulator's :class:`ballplate.sim.steppers.StepperAxis` would plan every move twice and make the
plate trail the firmware by tens of milliseconds; a :class:`PulsedAxis` takes the counts as they
are. It has the stepper axis's read side (:meth:`state_at`, :meth:`steps_at`, ``target``,
``finish_time``) so the simulator reads either the same way.
"""

from __future__ import annotations


class PulsedAxis:
    """A shaft at ``position`` steps turning at ``rate`` steps/s (the pulses' recent rate)."""

    __slots__ = ("target", "_p", "_v")

    def __init__(self, position: int, rate: float = 0.0):
        self.target = int(position)
        self._p = float(self.target)
        self._v = float(rate)

    def state_at(self, t: float) -> tuple[float, float, float]:
        """(position steps, velocity steps/s, 0): the shaft stays on its last pulse until the next."""
        return self._p, self._v, 0.0

    def steps_at(self, t: float) -> int:
        return self.target

    @property
    def finish_time(self) -> float:
        """Nothing of its own left to do: its moves are the other planner's."""
        return 0.0
