"""Which motor a jog really moved, which way and how far, from the ball's answer to it.

The ball's acceleration follows the plate's tilt, so jogging one motor a few degrees and
watching the ball tells whether that motor's arm moved, the right way and as far as the rig
file says: :class:`JogRecorder` collects the ball (plate metres) and the step positions the
firmware reports, :func:`fit_motor` fits the ball's path to the displacement the commanded
steps would cause, and :func:`judge_motor` names the mistake (swapped cables, a reversed
coil, a driver set to other microsteps) with its fix. ``ballplate rig check`` uses it.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field

import numpy as np

from ballplate.core.config import G, RigConfig
from ballplate.geometry.kinematics import Kinematics
from ballplate.link.devices import message_blocks
from ballplate.vision.locate import select_ball

MOTORS = "ABC"
# The paper's wiring (firmware/ballplate_fw): STEP/DIR pins per motor.
PINS = {"A": ("D9", "D8"), "B": ("D5", "D4"), "C": ("D3", "D2")}
COMMON_MICROSTEPS = (200, 400, 800, 1600, 3200, 6400, 12800)
ODD_ANGLE_DEG = 35.0  # farther than this from every motor's direction: no one motor explains the motion


@dataclass
class MotorVerdict:
    """What a jog of one motor showed: ``ok``, what was seen, the fix, and the fitted figures."""

    ok: bool
    seen: str
    fix: str = ""
    data: dict = field(default_factory=dict)


class JogRecorder:
    """The ball (plate metres, firmware time) and the step positions (firmware time) as they arrive.

    Parameters
    ----------
    link : FirmwareLink
        Its forwarded blocks (``blocks``, ``blocks_cv``) and latest ``status`` are read.
    mapper
        Pixel -> plate mapping (``to_plate(u, v, size)``).
    signature : int
        The ball's Pixy2 colour signature.
    """

    def __init__(self, link, mapper, signature: int):
        self.link = link
        self.mapper = mapper
        self.signature = signature
        self.ball: list[tuple[float, float, float]] = []
        self.steps: list[tuple[float, tuple[int, int, int]]] = []
        self.frames = 0
        self._last_status_t = None
        with link.blocks_cv:
            link.blocks.clear()

    def __call__(self) -> None:
        link = self.link
        with link.blocks_cv:
            msgs = list(link.blocks)
            link.blocks.clear()
        for m in msgs:
            self.frames += 1
            ball = select_ball(message_blocks(m), self.signature)
            if ball is not None:
                x, y = self.mapper.to_plate(ball.x, ball.y, None)
                self.ball.append((m["t_us"] * 1e-6, x, y))
        st = link.status
        if st is not None and st["t_us"] != self._last_status_t:
            self._last_status_t = st["t_us"]
            self.steps.append((st["t_us"] * 1e-6, tuple(st["position"])))


def pose_at_steps(kin: Kinematics, steps) -> tuple[float, float, float]:
    """(height m, roll rad, pitch rad) the kinematics puts at these step counts."""
    return kin.forward(kin.steps_to_angles(np.asarray(steps, float)))


def accel_per_step(rig: RigConfig, home_steps, d: int) -> list[complex]:
    """The ball's acceleration (m/s^2, x + iy) per step of each motor at home, from the kinematics."""
    kin = Kinematics(rig)
    home = np.asarray(home_steps, float)
    gain = rig.ball.accel_gain * G
    out = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = d
        _, r1, p1 = pose_at_steps(kin, home + e)
        _, r0, p0 = pose_at_steps(kin, home - e)
        droll, dpitch = (r1 - r0) / (2 * d), (p1 - p0) / (2 * d)
        out.append(gain * complex(dpitch, -droll))  # +x under positive pitch, -y under positive roll
    return out


def fit_motor(rec: JogRecorder, motor: int, home: np.ndarray, u: complex) -> tuple[complex, float, int]:
    """Fit z(t) = z0 + w0 t + c E(t), E the displacement the commanded steps would cause; (c, rms m, n)."""
    if len(rec.ball) < 10 or len(rec.steps) < 5:
        return complex("nan"), float("nan"), len(rec.ball)
    bt = np.array([b[0] for b in rec.ball])
    z = np.array([complex(b[1], b[2]) for b in rec.ball])
    st = np.array([s[0] for s in rec.steps])
    dp = np.array([s[1][motor] - home[motor] for s in rec.steps], float)
    t0 = bt[0]
    grid = np.arange(t0, bt[-1] + 1e-3, 1e-3)
    accel = u * np.interp(grid, st, dp)
    vel = np.concatenate([[0], np.cumsum((accel[1:] + accel[:-1]) * 0.5e-3)])
    disp = np.concatenate([[0], np.cumsum((vel[1:] + vel[:-1]) * 0.5e-3)])
    e = np.interp(bt, grid, disp.real) + 1j * np.interp(bt, grid, disp.imag)
    a = np.column_stack([np.ones_like(bt), bt - t0, e]).astype(complex)
    coef, *_ = np.linalg.lstsq(a, z, rcond=None)
    resid = z - a @ coef
    return coef[2], float(np.sqrt(np.mean(np.abs(resid) ** 2))), len(bt)


def _nearest_motor(c: complex, u: list[complex], i: int) -> tuple[float, int, int, float]:
    """(angle error rad, motor j, sign, gain): the motor and direction whose motion ``c`` is closest to."""
    best = None
    for j in range(3):
        for sign in (1, -1):
            ratio = sign * u[j] / u[i]
            err = abs(cmath.phase(c / ratio))
            if best is None or err < best[0]:
                best = (err, j, sign, abs(c) / abs(ratio))
    return best


def judge_motor(c: complex, u: list[complex], i: int, rig: RigConfig) -> MotorVerdict:
    """Which physical motor, which way and how far the jog of motor ``i`` moved, from the fitted gain."""
    err, j, sign, gain = _nearest_motor(c, u, i)
    err_deg = math.degrees(err)
    data = {"moves_motor": MOTORS[j], "sign": sign, "gain": gain, "angle_error_deg": err_deg}
    if err_deg > ODD_ANGLE_DEG:
        return MotorVerdict(False, f"the plate moved in no way one motor explains ({err_deg:.0f} deg "
                            "off the nearest): check the linkage and that the ball rolls freely", data=data)
    if j != i:
        return _swapped(i, j, sign, data)
    if sign < 0:
        return MotorVerdict(False, f"motor {MOTORS[i]} turns the wrong way (gain {gain:.2f}, {err_deg:.0f} deg off)",
                            f"motor {MOTORS[i]} is wired reversed: swap the two wires of one coil at its driver "
                            "(e.g. 1A and 1B), or turn its connector round", data)
    if abs(math.log2(gain)) > 0.5:  # nearer half or double than the rig file's own step size
        return _wrong_microsteps(i, gain, rig.stepper.microsteps_per_rev, data)
    return MotorVerdict(True, f"moves its own arm the right way (gain {gain:.2f}, {err_deg:.0f} deg off)", data=data)


def _swapped(i: int, j: int, sign: int, data: dict) -> MotorVerdict:
    a, b = MOTORS[i], MOTORS[j]
    (sa, da), (sb, db) = PINS[a], PINS[b]
    fix = (f"motors {a} and {b} are swapped: swap the two motor cables at drivers {a} and {b} (or the "
           f"STEP/DIR wires, {a} = {sa}/{da} and {b} = {sb}/{db})")
    if sign < 0:
        fix += f"; motor {b} also turns backwards: swap the two wires of one of its coils"
    return MotorVerdict(False, f"jogging {a} moved motor {b}'s arm" + (" backwards" if sign < 0 else ""), fix, data)


def _wrong_microsteps(i: int, gain: float, step: int, data: dict) -> MotorVerdict:
    k = 2.0 ** round(math.log2(gain))
    drivers = min(COMMON_MICROSTEPS, key=lambda m: abs(m - step / k))
    return MotorVerdict(False, f"motor {MOTORS[i]} moves {gain:.2f}x as far as the rig file says",
                        f"its driver is set to about {drivers} microsteps/rev but stepper.microsteps_per_rev = "
                        f"{step}: set the driver's microstep pins (MS1-MS3) to {step}/rev, or "
                        f"stepper.microsteps_per_rev = {drivers} in the rig file", data)
