#!/usr/bin/env python3
"""The firmware's own planner (its core, in virtual time) against the simulator's stepper model, on the same targets.

``sim-rig``'s motors are where the firmware's pulses put them; ``balance --sim`` plans each target with
:class:`ballplate.sim.steppers.StepperAxis`, the time-optimal move at the same speed and acceleration limits.
Two measurements, no wall time involved (the core is advanced 50 us at a time, its step interrupt's period):

- single moves from rest of 1-128 steps on motor A: when the firmware's count reaches the target, and when
  the model's whole-step position shows it (it rounds a profile that creeps to rest);
- a 20 s stream of 60 Hz targets of the wobble run's kind (two slow sines of tilt, plus per-frame noise of
  a controller's size and of ten times that): the shift of the firmware's counts that best matches the model
  (least squares over all three motors, ms: positive, the firmware trails) and what is left after it (steps).

    python benchmarks/bench_drive_planner.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ballplate.core.config import load_rig  # noqa: E402
from ballplate.emulation.corelib import CoreRig  # noqa: E402
from ballplate.geometry.kinematics import Kinematics  # noqa: E402
from ballplate.link.envelope import Envelope  # noqa: E402
from ballplate.link.framing import encode_frame  # noqa: E402
from ballplate.link.messages import pack  # noqa: E402
from ballplate.sim.steppers import StepperAxis  # noqa: E402

TICK_US = 50  # the firmware's step interrupt period
SHIFTS_MS = np.arange(-5.0, 5.0 + 1e-9, 0.1)


class Board:
    """The firmware core zeroed at the rig's home and RUNNING at the rig file's limits, as ``FirmwareActuator``
    sets it up."""

    def __init__(self, rig):
        env = Envelope.from_rig(rig)
        self.home = [int(v) for v in env.nominal_home]
        st = rig.stepper
        self.vmax, self.amax = int(st.max_speed_steps_s), int(st.max_accel_steps_s2)
        self.core, self._seq = CoreRig(), 0
        self.send("SET_TELEMETRY", status_period_ms=0, pixy_enable=0)
        self.send("SET_LIMITS", min_steps=list(env.low), max_steps=list(env.high), max_speed_steps_s=self.vmax,
                  max_accel_steps_s2=self.amax, safe_speed_steps_s=min(1000, self.vmax),
                  max_tilt_cdeg=int(round(rig.loop.max_tilt_deg * 100)))
        self.send("SET_HOME", home_steps=self.home)
        self.send("ZERO", steps=self.home)
        self.send("ENABLE", on=1)
        self.core.advance(5000)
        self.core.tx()

    def send(self, name: str, **fields) -> None:
        mid, payload = pack(name, **fields)
        self._seq += 1
        self.core.rx(encode_frame(self._seq, mid, payload))

    def model(self) -> list[StepperAxis]:
        return [StepperAxis(h, self.vmax, self.amax) for h in self.home]


def single_move(rig, d: int) -> tuple[float, float]:
    """(firmware reaches the target, model shows it) in ms after a move of ``d`` steps from rest is sent."""
    board = Board(rig)
    target = board.home[0] + d
    board.send("SET_TARGETS", steps=[target, *board.home[1:]])
    t_us = 0
    while board.core.positions()[0] != target and t_us < 1_000_000:
        board.core.advance(TICK_US)
        t_us += TICK_US
    board.core.close()
    axis = board.model()[0]
    axis.retarget(0.0, target)
    grid = np.arange(0.0, axis.finish_time + 1e-3, 1e-5)
    shown = next(t for t in grid if axis.steps_at(t) == target)
    return t_us / 1000.0, shown * 1000.0


def stream(rig, seconds: float, noise: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times s, firmware counts, model positions) every ms under 60 Hz targets: sines of 2 deg plus noise."""
    board, kin, rng = Board(rig), Kinematics(rig), np.random.default_rng(seed)
    axes = board.model()
    amp, period = math.radians(2.0), rig.camera.frame_period
    times, counts, model = [], [], []
    t_us, k = 0, 0
    while t_us < seconds * 1e6:
        t = t_us * 1e-6
        if t >= k * period:
            roll = amp * (math.sin(2 * math.pi * 0.7 * t) + noise * rng.standard_normal())
            pitch = amp * (math.cos(2 * math.pi * 0.5 * t) + noise * rng.standard_normal())
            steps = [int(v) for v in kin.solve(rig.geometry.home_height, roll, pitch).steps]
            board.send("SET_TARGETS", steps=steps)
            for axis, s in zip(axes, steps):
                axis.retarget(t, s)
            k += 1
        board.core.advance(TICK_US)
        t_us += TICK_US
        if t_us % 1000 == 0:
            times.append(t_us * 1e-6)
            counts.append(board.core.positions())
            model.append([a.state_at(t_us * 1e-6)[0] for a in axes])
    board.core.close()
    return np.array(times), np.array(counts, float), np.array(model)


def best_shift(times: np.ndarray, counts: np.ndarray, model: np.ndarray) -> tuple[float, float, float]:
    """(shift ms, RMS steps at it, RMS steps unshifted): the firmware's counts against the model at t - shift,
    after the first second."""
    keep = times > 1.0
    rms = [math.sqrt(np.mean((counts[keep] - np.stack([np.interp(times[keep] - s / 1000.0, times, model[:, i])
                                                       for i in range(3)], -1)) ** 2)) for s in SHIFTS_MS]
    i = int(np.argmin(rms))
    return float(SHIFTS_MS[i]), rms[i], rms[int(np.argmin(np.abs(SHIFTS_MS)))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args(argv)
    rig = load_rig()
    print(f"rig file's limits: {rig.stepper.max_speed_steps_s:g} steps/s, {rig.stepper.max_accel_steps_s2:g} steps/s^2")
    for d in (1, 2, 4, 8, 16, 32, 64, 128):
        fw, shown = single_move(rig, d)
        print(f"move of {d:3d} steps from rest: firmware at the target {fw:6.2f} ms, the model shows it {shown:6.2f} ms "
              f"({fw - shown:+.2f} ms)", flush=True)
    for noise in (0.02, 0.2):
        shift, rms, rms0 = best_shift(*stream(rig, args.seconds, noise))
        print(f"60 Hz targets, noise {noise:.2f} of the tilt: firmware trails the model by {shift:+.1f} ms, RMS "
              f"{rms:.2f} steps after the shift ({rms0:.2f} unshifted)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
