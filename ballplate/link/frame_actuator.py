"""Batch mode's actuator: the exact bytes the firmware would receive, and nothing moved.

As Klipper's batch mode turns a print into the MCU's byte stream, this actuator
clamps step targets like every actuator and keeps the SET_TARGETS frame it
would have sent, so a replayed run can be compared byte for byte.
"""

from __future__ import annotations

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.core.roles import Actuator
from ballplate.geometry.kinematics import travel_limits_steps
from ballplate.link import framing, messages


class FrameEncodingActuator(Actuator):
    """Clamps like every actuator and keeps the bytes of the SET_TARGETS frame it would send."""

    def __init__(self, rig: RigConfig):
        self.low, self.high = travel_limits_steps(rig)
        self.seq = 0
        self.last_frame = b""

    def send(self, steps: np.ndarray) -> np.ndarray:
        steps = np.clip(np.asarray(steps, dtype=np.int64), self.low, self.high)
        msg, payload = messages.pack("SET_TARGETS", steps=[int(s) for s in steps])
        self.last_frame = framing.encode_frame(self.seq, msg, payload)
        self.seq = (self.seq + 1) & 0xFF
        return steps
