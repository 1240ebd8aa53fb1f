"""The virtual rig behind ``ballplate sim-rig``: the firmware's own core, the simulated plant,
and a simulated Pixy2 whose blocks take the firmware's SPI forwarding path.

Every millisecond of wall time: the host's bytes go into the firmware core, the core
runs (step interrupt at 20 kHz, main loop), its step positions become the plant's
stepper targets, and when the simulated camera has a new frame its blocks are put on
the core's emulated SPI bus, read by the firmware's Pixy2 client and forwarded in BLOCKS.
State changes are reported as ``12.345 HOLD watchdog``, each followed by where the
ball is (``12.345 ball (1.2, -0.4) mm`` or ``12.345 ball lost``), so a run's outcome
can be read off the rig's own log.
"""

from __future__ import annotations

import math
import sys
from typing import Callable, TextIO

from ballplate.core.config import RigConfig
from ballplate.link import protocol_table as T
from ballplate.link.virtual_port import VirtualFirmware

BOOT = T.BY_STATE_NAME["BOOT"]


def format_event(t: float, state: int, reason: int) -> str:
    """``12.345 HOLD watchdog``: time (s, firmware clock), state, reason."""
    return f"{t:.3f} {T.STATE_NAMES.get(state, state)} {T.CODE_NAMES.get(reason, reason).lower()}"


class VirtualRig:
    def __init__(self, rig: RigConfig, seed: int = 0, start_xy=(0.10, 0.0),
                 path: str | None = None, baud: int = 115200, out: TextIO | None = None,
                 on_event: Callable[[float, int, int], None] | None = None):
        from ballplate.sim import SimPixy2, SimRig  # the plant is only needed here

        self.rig = rig
        self.sim = SimRig(rig, seed=seed, start_xy=start_xy)
        self.camera = SimPixy2(self.sim, seed=seed + 1)
        self.period = rig.camera.frame_period
        self.out = out if out is not None else sys.stdout
        self.extra_on_event = on_event
        self.frames = 0
        self.last_positions: tuple[int, int, int] | None = None
        self.vf = VirtualFirmware(path, baud=baud, on_step=self._on_step, on_event=self._on_event,
                                  pixy_frames=self._frame)
        self._last_k = 0

    @property
    def path(self) -> str:
        return self.vf.path

    def start(self) -> "VirtualRig":
        self.vf.start()
        return self

    def stop(self) -> None:
        self.vf.stop()

    def __enter__(self) -> "VirtualRig":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---------------------------------------------------------------- hooks (rig thread)
    def _on_step(self, t: float, positions: tuple[int, int, int]) -> None:
        sim = self.sim
        if t > sim.t:
            sim.advance_to(t)
        # The drivers follow the firmware's step counts once it knows where they are.
        if self.vf.core.state != BOOT and positions != self.last_positions:
            sim.set_step_targets(positions)
            self.last_positions = positions

    def _frame(self, t: float):
        k = int(math.floor(t / self.period + 1e-9))
        if k <= self._last_k:
            return None
        self._last_k = k
        obs = self.camera.read()
        self.frames += 1
        return [(b.signature, int(round(b.x)), int(round(b.y)), int(round(b.width)),
                 int(round(b.height)), int(round(b.angle)), b.index & 0xFF, min(b.age, 255))
                for b in obs.blocks]

    def _on_event(self, t: float, state: int, reason: int) -> None:
        s = self.sim.state
        ball = "lost" if s.lost else f"({s.x * 1000:.1f}, {s.y * 1000:.1f}) mm"
        print(format_event(t, state, reason), file=self.out, flush=True)
        print(f"{t:.3f} ball {ball}", file=self.out, flush=True)
        if self.extra_on_event is not None:
            self.extra_on_event(t, state, reason)
