"""The actuator's interface, below every part that implements it.

The simulator (``sim``), the firmware link (``link``) and batch replay all drive
the loop's last stage; the interface sits in ``core`` so each can declare that it
is one without importing the loop above them. Its optional capability (a drive
that reports its motors' positions) is declared here with its default, so the loop
reads it as an attribute instead of probing for it.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Actuator(Protocol):
    """Where step targets go; returns what it actually commanded after its limits."""

    def send(self, steps: np.ndarray) -> np.ndarray:
        """Command ``steps`` (3 ints) and return them after the actuator's own clamp."""

    def positions(self, t_loop: float, t_host: float) -> tuple[float, tuple[int, int, int]] | None:
        """The motor positions the drive last reported and the loop time they refer to.

        ``t_loop`` and ``t_host`` are one instant on the loop's clock and on
        ``time.perf_counter()``, for a drive that time-stamps its reports on the host's
        (the observation's arrival where its source knows it, else the start of the
        loop's step). None: this drive reports nothing (the default); the frame records
        no drive positions.
        """
        return None
