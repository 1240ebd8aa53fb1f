"""The safety stage between the controller and the kinematics.

Whatever a controller returns, what reaches the actuator is finite, inside the
tilt limit, inside the tilt-rate limit and inside the kinematic workspace and
travel limits. A controller that raises or returns NaN trips a fault: the
plate is levelled and the loop ends the run with a clear message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.control.base import clip_tilt
from ballplate.core.config import RigConfig
from ballplate.core.types import TiltCommand
from ballplate.geometry.kinematics import Kinematics, level_pose


@dataclass
class SafetyResult:
    tilt: TiltCommand
    steps: np.ndarray
    limited: bool  # the command was changed by a limit
    fault: str | None = None


class Safety:
    def __init__(self, rig: RigConfig, kinematics: Kinematics, dt: float):
        self.kin = kinematics
        self.dt = dt
        self.max_tilt = math.radians(rig.loop.max_tilt_deg)
        self.max_rate = math.radians(rig.loop.max_tilt_rate_deg_s)
        self.height = rig.geometry.home_height
        # the plate's level error: commanding (tilt - offset) gives the plate the tilt asked for
        self.offset_roll, self.offset_pitch = rig.plate.level_offset
        self.last = TiltCommand(0.0, 0.0)
        self.level_steps = kinematics.solve(*level_pose(rig)).steps

    def level(self) -> SafetyResult:
        """The fault response: a level plate at home height."""
        self.last = TiltCommand(0.0, 0.0)
        return SafetyResult(self.last, self.level_steps.copy(), True)

    def check(self, cmd: TiltCommand | None) -> SafetyResult:
        if cmd is None or not (isinstance(cmd, TiltCommand) and math.isfinite(cmd.roll)
                               and math.isfinite(cmd.pitch)):
            res = self.level()
            res.fault = f"controller returned an invalid command {cmd!r}"
            return res
        clipped = clip_tilt(cmd, self.max_tilt)
        limited = clipped is not cmd
        roll, pitch = clipped.roll, clipped.pitch
        step = self.max_rate * self.dt
        dr, dp = roll - self.last.roll, pitch - self.last.pitch
        dmag = math.hypot(dr, dp)
        if dmag > step:
            roll, pitch = self.last.roll + dr * step / dmag, self.last.pitch + dp * step / dmag
            limited = True
        orr, op = self.offset_roll, self.offset_pitch
        sol = self.kin.solve(self.height, roll - orr, pitch - op, clamp=True)
        if sol.clamped:
            limited = True
            roll, pitch = (roll - orr) * sol.scale + orr, (pitch - op) * sol.scale + op
        self.last = TiltCommand(roll, pitch)
        return SafetyResult(self.last, sol.steps, limited)
