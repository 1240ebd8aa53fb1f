"""The virtual rig behind ``ballplate sim-rig``: the firmware's own core, the simulated plant,
and a simulated Pixy2 whose blocks take the firmware's SPI forwarding path.

Every millisecond of wall time: the host's bytes go into the firmware core, the core
runs (step interrupt at 20 kHz, main loop), its step counts are where the plant's motors are
(one microstep per pulse: the firmware plans the motion, at the limits the host set), and when
the simulated camera has a new frame its blocks are put on
the core's emulated SPI bus, read by the firmware's Pixy2 client and forwarded in BLOCKS.
State changes are reported as ``12.345 HOLD watchdog``, each followed by where the
ball is (``12.345 ball (1.2, -0.4) mm`` or ``12.345 ball lost``), so a run's outcome
can be read off the rig's own log; :attr:`VirtualRig.truth` keeps the ball at every frame
of each RUNNING stretch (:mod:`ballplate.emulation.ball_truth`).

:class:`Mistakes` makes it a rig built with a builder's mistakes, for ``ballplate rig check``:
a motor wired reversed, two motors' cables swapped, the drivers set to another microstep
setting than the rig file says, the Pixy2 not wired to the SPI header.
"""

from __future__ import annotations

import bisect
import collections
import importlib
import math
import sys
import threading
from dataclasses import dataclass
from typing import Callable, TextIO

from ballplate.core.config import RigConfig
from ballplate.core.errors import ConfigError
from ballplate.link import protocol_table
from ballplate.emulation.ball_truth import BallTruth
from ballplate.emulation.virtual_port import VirtualFirmware

BOOT = protocol_table.BY_STATE_NAME["BOOT"]
RUNNING = protocol_table.BY_STATE_NAME["RUNNING"]
MOTORS = "ABC"
RATE_WINDOW_S = 0.004  # s: the motors' speed from their last 4 ms of pulses (24 steps at full speed)
MISTAKE_SPECS = ("reversed:M", "swapped:M,M", "microsteps:N", "no-pixy2")
STEP_TIMES_KEPT = 256  # the passes remembered: more than a camera latency's worth (up to 0.25 s of 1 ms passes)


@dataclass(frozen=True)
class Mistakes:
    """How the simulated rig was built wrong (all motor indices 0, 1, 2 = A, B, C).

    ``reversed``: motors whose coils are wired the other way round (they turn backwards);
    ``swapped``: two motors whose cables went to each other's driver (firmware motor i moves
    physical motor j); ``driver_microsteps``: the microsteps per revolution the drivers are
    really set to; ``pixy2_unwired``: nothing on the SPI header (MISO reads 0).
    """

    reversed: tuple[int, ...] = ()
    swapped: tuple[int, int] | None = None
    driver_microsteps: int | None = None
    pixy2_unwired: bool = False

    @classmethod
    def parse(cls, specs) -> "Mistakes":
        """From ``--mistake`` values: ``reversed:B``, ``swapped:A,B``, ``microsteps:1600``, ``no-pixy2``."""
        rev: list[int] = []
        swapped = micro = None
        unwired = False

        def motor(name: str) -> int:
            if len(name) != 1 or name.upper() not in MOTORS:
                raise ConfigError(f"--mistake: motor {name!r}: expected A, B or C")
            return MOTORS.index(name.upper())

        for spec in specs or ():
            kind, _, arg = spec.partition(":")
            if kind == "reversed" and arg:
                rev.append(motor(arg))
            elif kind == "swapped" and arg.count(",") == 1:
                a, b = (motor(m) for m in arg.split(","))
                if a == b or swapped is not None:
                    raise ConfigError(f"--mistake {spec}: name two different motors, once")
                swapped = (a, b)
            elif kind == "microsteps" and arg.isdigit() and int(arg) > 0:
                micro = int(arg)
            elif kind == "no-pixy2" and not arg:
                unwired = True
            else:
                raise ConfigError(f"--mistake {spec!r}: expected one of {', '.join(MISTAKE_SPECS)}")
        return cls(tuple(sorted(set(rev))), swapped, micro, unwired)

    @property
    def any(self) -> bool:
        return bool(self.reversed or self.swapped or self.driver_microsteps or self.pixy2_unwired)

    def physical(self, positions, zero, config_microsteps: int) -> tuple[int, int, int]:
        """Where the physical motors are (in the rig file's steps) when the firmware counts ``positions``.

        ``zero`` is the firmware's count when it was zeroed, the moment the physical motors sat where
        the firmware was told they were.
        """
        source = [0, 1, 2]
        if self.swapped is not None:
            a, b = self.swapped
            source[a], source[b] = b, a
        scale = config_microsteps / self.driver_microsteps if self.driver_microsteps else 1.0
        out = []
        for j in range(3):
            i = source[j]
            delta = (positions[i] - zero[i]) * scale * (-1 if j in self.reversed else 1)
            out.append(int(zero[j] + round(delta)))
        return tuple(out)


def format_event(t: float, state: int, reason: int) -> str:
    """``12.345 HOLD watchdog``: time (s, firmware clock), state, reason."""
    return f"{t:.3f} {protocol_table.STATE_NAMES.get(state, state)} {protocol_table.CODE_NAMES.get(reason, reason).lower()}"


class VirtualRig:
    def __init__(self, rig: RigConfig, seed: int = 0, start_xy=(0.10, 0.0),
                 path: str | None = None, baud: int = 115200, out: TextIO | None = None,
                 on_event: Callable[[float, int, int], None] | None = None,
                 mistakes: Mistakes | None = None, plant=None, start_z: float = 0.0, place_on_run: bool = False):
        """``mistakes``: how it was built wrong; ``plant``: how its physics differs from ``rig``
        (a :class:`ballplate.sim.plant.Plant`; its transport delay is the real link's here, and its drive
        the firmware's: the motors are where the firmware's pulses put them);
        ``start_z`` (m): the ball is dropped from that height above the plate; ``place_on_run``:
        the ball is held at rest at ``start_xy`` (``start_z`` above the plate, when given) while the firmware
        is not RUNNING and let go each time it starts RUNNING (a plate off level would otherwise roll it off
        before anyone connects, a dropped ball would have come to rest, and a run starts as ``balance --sim``
        does: the camera's frames exposed before RUNNING, which reach the host after it, see the ball where
        the run starts it, not where it had rolled to)."""
        from ballplate.sim import SimPixy2, SimRig  # the plant is only needed here

        # The flight solver imports its root finder (0.5 s) at the ball's first landing: inside the rig's thread
        # that import would stall the board's clock and its camera. A dropped ball lands at once: imported now.
        # A rolling ball lands too (the plate's microsteps can lift it off): imported while the host connects.
        if start_z > 0.0:
            import scipy.optimize  # noqa: F401
        else:
            threading.Thread(target=importlib.import_module, args=("scipy.optimize",), name="root-finder-import",
                             daemon=True).start()

        self.rig = rig
        self.start_xy = tuple(start_xy)
        self.place_on_run = place_on_run
        self.start_z = float(start_z)
        self.mistakes = mistakes or Mistakes()
        self.sim = SimRig(rig, seed=seed, start_xy=start_xy, plant=plant, start_z=start_z)
        self.camera = SimPixy2(self.sim, seed=seed + 1)
        self.period = rig.camera.frame_period
        self.out = out if out is not None else sys.stdout
        self._say_lock = threading.Lock()  # the firmware's event thread and the command share the output
        self.extra_on_event = on_event
        self.frames = 0
        self.truth = BallTruth()  # the simulated ball during each RUNNING stretch (``sim-rig --metrics``)
        self.last_positions: tuple[int, int, int] | None = None
        self._zero: tuple[int, int, int] | None = None
        self._recent: collections.deque = collections.deque()  # (t, physical counts) over the rate window
        self._last_drive: tuple | None = None  # the counts and rates the plant was last driven with
        self._step_times: collections.deque = collections.deque(maxlen=STEP_TIMES_KEPT)  # the passes' ends (s)
        # each frame's exposure less the pass end whose counts the plate then stood at: the plate holds a count
        # until the next pass, behind the pulses by this much (s; the plant's part of the live loop's latency)
        self.plate_hold_s: collections.deque = collections.deque(maxlen=4096)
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
        self._step_times.append(t)
        # held where the run will start it, while the firmware is not RUNNING as its events have told (the truth's
        # run ends only at the event, later in this tick: a frame of the tick must not see the ball put back)
        if self.place_on_run and self.truth.last_state != RUNNING:
            sim.place(*self.start_xy, self.start_z)
        if self.vf.core.state == BOOT:
            self._zero = self.last_positions = None
            self._recent.clear()
            self._last_drive = None
            return
        # The drivers turn the motors one microstep per pulse: the plant's shafts are the firmware's counts.
        physical = self._physical(positions)
        drive = (physical, self._rates(t, physical))
        if drive != self._last_drive:  # a motor at rest stays put without a new axis every millisecond
            sim.drive_steps(*drive)
            self._last_drive = drive
        self.last_positions = positions

    def _physical(self, positions: tuple[int, int, int]) -> tuple[int, int, int]:
        """Where the drivers put the motors for the firmware's counts (a builder's mistakes included)."""
        if self._zero is None:
            self._zero = tuple(positions)
        if self.mistakes.any:
            return self.mistakes.physical(positions, self._zero, self.rig.stepper.microsteps_per_rev)
        return positions

    def _rates(self, t: float, physical: tuple[int, int, int]) -> list[float]:
        """The pulses' rate per motor (steps/s) over the last ``RATE_WINDOW_S``: whole steps over 1 ms are too coarse."""
        recent = self._recent
        recent.append((t, physical))
        while len(recent) > 2 and recent[1][0] <= t - RATE_WINDOW_S:
            recent.popleft()
        t0, p0 = recent[0]
        if t <= t0:
            return [0.0, 0.0, 0.0]
        return [(b - a) / (t - t0) for a, b in zip(p0, physical)]

    def _frame(self, t: float):
        k = int(math.floor(t / self.period + 1e-9))
        if k <= self._last_k:
            return None
        self._last_k = k
        if self.mistakes.pixy2_unwired:  # no camera on the bus: every byte the firmware reads is 0
            self.vf.core.pixy_raw(bytes(64))
            return None
        obs = self.camera.read()
        self.frames += 1
        self._note_plate_hold(obs.t)
        self.truth.sample(t, self.sim.state, obs.blocks)
        blocks = [(b.signature, int(round(b.x)), int(round(b.y)), int(round(b.width)),
                   int(round(b.height)), int(round(b.angle)), b.index & 0xFF, min(b.age, 255))
                  for b in obs.blocks]
        return k * self.period, blocks  # frame k is delivered at k / fps

    def _note_plate_hold(self, exposed: float) -> None:
        """How long the plate had held its count at a frame's exposure: from the last pass end before it (the
        plant is driven with the counts at each pass's end, and a capture inside the next pass sees them)."""
        times = self._step_times
        i = bisect.bisect_left(times, exposed) - 1
        if i >= 0:
            self.plate_hold_s.append(exposed - times[i])

    def say(self, line: str) -> None:
        """Write one whole line to the rig's output: a line of the event thread never lands inside another's."""
        with self._say_lock:
            self.out.write(line + "\n")
            self.out.flush()

    def _on_event(self, t: float, state: int, reason: int) -> None:
        self.truth.on_state(t, state == RUNNING, state)
        s = self.sim.state
        ball = "lost" if s.lost else f"({s.x * 1000:.1f}, {s.y * 1000:.1f}) mm"
        self.say(format_event(t, state, reason))
        self.say(f"{t:.3f} ball {ball}")
        if self.extra_on_event is not None:
            self.extra_on_event(t, state, reason)
