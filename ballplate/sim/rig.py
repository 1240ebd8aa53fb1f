"""The virtual rig: three steppers, the 3-RPS mechanism and the ball, on one clock.

Physics advances on a fixed grid of internal steps (``dt``, a whole fraction
of the camera frame period) so a run does not depend on how the caller
chunks time: :meth:`SimRig.advance_to` integrates the grid steps up to ``t``
and :attr:`SimRig.state` between grid points is a partial step from the last
one, never committed. Step targets take effect at the exact time they are
set (the stepper profiles are closed-form), a push is applied at the last
grid point. Everything in the per-step path is plain floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config import RigConfig
from ..errors import BallplateError
from ..kinematics import Kinematics
from .ball import BallModel
from .fastkin import FastKinematics
from .params import SimParams
from .steppers import StepperAxis

DEFAULT_MAX_DT = 1.0 / 240.0  # s; accuracy vs dt is measured in benchmarks/bench_sim.py
_EPS_T = 1e-9  # s; times closer than this to a grid point are on it


class SimulationError(BallplateError):
    """A request the simulated rig cannot honour (time going back, bad targets, ...)."""


@dataclass(frozen=True)
class SimState:
    """Ground truth at one instant: ball in the plate frame (m, m/s), plate pose (m, rad)."""

    t: float
    x: float
    y: float
    vx: float
    vy: float
    height: float
    roll: float
    pitch: float
    roll_rate: float
    pitch_rate: float
    steps: tuple  # actual motor positions (whole microsteps), legs A, B, C
    lost: bool
    targets: tuple = ()  # step targets in force (after the travel clamp)
    height_rate: float = 0.0

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.height, self.roll, self.pitch


class SimRig:
    """The plant for ``balance --sim``: set step targets, advance time, read the truth."""

    def __init__(self, rig: RigConfig, seed: int = 0, start_xy=(0.10, 0.0), start_v=(0.0, 0.0),
                 randomize: bool = False, dt: float | None = None):
        self.rig = rig
        self.seed = seed
        self.params = SimParams.randomized(rig, seed) if randomize else SimParams.nominal(rig)
        self.kin = Kinematics(rig)
        self._fk = FastKinematics(self.kin)
        period = rig.camera.frame_period
        if dt is None:
            dt = period / math.ceil(period / DEFAULT_MAX_DT - 1e-9)
        if not (isinstance(dt, (int, float)) and 0.0 < dt <= 0.05):
            raise SimulationError(f"internal step dt must be in (0, 0.05] s, got {dt!r}")
        self.dt = float(dt)
        x0, y0 = (float(v) for v in start_xy)
        vx0, vy0 = (float(v) for v in start_v)
        if not all(math.isfinite(v) for v in (x0, y0, vx0, vy0)):
            raise SimulationError("start position and velocity must be finite")
        if math.hypot(x0, y0) >= rig.geometry.plate_radius:
            raise SimulationError(
                f"start ({x0 * 1000:.1f}, {y0 * 1000:.1f}) mm is off the plate "
                f"(radius {rig.geometry.plate_radius_mm:.1f} mm)")

        p = self.params
        self._ball_model = BallModel(p.g, p.inertia_factor, p.ball_radius,
                                     rig.geometry.plate_thickness_mm / 1000.0, p.rolling_resistance)
        home = self.kin.solve(rig.geometry.home_height, 0.0, 0.0)
        self.home_steps = tuple(int(s) for s in home.steps)
        lim = [int(s) for s in self.kin.angles_to_steps([self.kin.min_angle, self.kin.max_angle])]
        self.step_limits = (min(lim), max(lim))
        self._axes = [StepperAxis(s, p.max_speed_steps_s, p.max_accel_steps_s2)
                      for s in self.home_steps]
        self._origin = self.kin.motor_origin
        self._spr = self.kin.steps_per_rad
        self._backlash = tuple(0.5 * b for b in p.backlash_steps)
        self._has_backlash = any(b > 0.0 for b in self._backlash)
        self._out = [float(s) for s in self.home_steps]  # output shaft positions, steps

        # warm-start cache of the forward kinematics
        angles = tuple(self._origin - s / self._spr for s in self.home_steps)
        (q, inv) = self._fk.forward(angles, (rig.geometry.home_height, 0.0, 0.0))
        self._fk_angles = angles
        self._fk_q = q
        self._fk_inv = inv

        self._n = 0  # grid index of the committed state
        self.t = 0.0
        self._lost = False
        self._ball = (x0, y0, vx0, vy0, 0.0)
        self._plate, self._pose = self._plate_at(0.0, commit=True)
        self._preview = None

    # ------------------------------------------------------------ commands
    def set_step_targets(self, steps) -> tuple[int, int, int]:
        """New step targets for legs A, B, C at ``self.t``; returns them after the travel clamp."""
        try:
            vals = [v for v in steps]
        except TypeError:
            raise SimulationError(f"step targets must be 3 integers, got {steps!r}") from None
        if len(vals) != 3:
            raise SimulationError(f"step targets must be 3 integers, got {len(vals)} values")
        out = []
        lo, hi = self.step_limits
        for v in vals:
            try:
                iv = int(v)
            except (TypeError, ValueError, OverflowError):
                raise SimulationError(f"step target {v!r} is not an integer") from None
            if iv != v:
                raise SimulationError(f"step target {v!r} is not an integer")
            out.append(min(max(iv, lo), hi))
        for axis, target in zip(self._axes, out):
            axis.retarget(self.t, target)
        self._preview = None
        return tuple(out)

    def push(self, dvx: float, dvy: float) -> None:
        """Disturbance: add (dvx, dvy) m/s to the ball's velocity (at the last grid point)."""
        if not (math.isfinite(dvx) and math.isfinite(dvy)):
            raise SimulationError("push must be finite")
        if self._lost:
            return
        x, y, vx, vy, sz = self._ball
        self._ball = (x, y, vx + dvx, vy + dvy, sz)
        self._preview = None

    def advance_to(self, t: float) -> None:
        """Integrate the physics up to time t (s, >= self.t)."""
        if not t >= self.t - _EPS_T:
            raise SimulationError(f"cannot go back in time from {self.t:.6f} s to {t:.6f} s")
        if t <= self.t:
            return
        dt = self.dt
        n_end = int(math.floor((t + _EPS_T) / dt))
        step = self._ball_model.step
        rim2 = self.rig.geometry.plate_radius ** 2
        n = self._n
        plate0 = self._plate
        pose = self._pose
        ball = self._ball
        lost = self._lost
        while n < n_end:
            n += 1
            plate1, pose = self._plate_at(n * dt, commit=True)
            if not lost:
                ball = step(ball, plate0, plate1, dt)
                if ball[0] * ball[0] + ball[1] * ball[1] > rim2:
                    lost = True
            plate0 = plate1
        self._n = n
        self._plate = plate0
        self._pose = pose
        self._ball = ball
        self._lost = lost
        self.t = float(t)
        self._preview = None

    # --------------------------------------------------------------- truth
    @property
    def lost(self) -> bool:
        return self.state.lost

    @property
    def state(self) -> SimState:
        if self._preview is not None:
            return self._preview
        t_grid = self._n * self.dt
        h = self.t - t_grid
        if h < _EPS_T:
            ball, pose, lost = self._ball, self._pose, self._lost
        else:
            plate1, pose = self._plate_at(self.t, commit=False)
            ball, lost = self._ball, self._lost
            if not lost:
                ball = self._ball_model.step(ball, self._plate, plate1, h)
                lost = ball[0] ** 2 + ball[1] ** 2 > self.rig.geometry.plate_radius ** 2
                if lost:
                    ball = self._ball
        x, y, vx, vy, _ = ball
        if lost:
            vx = vy = 0.0
        height, roll, pitch, hdot, rdot, pdot = pose
        self._preview = SimState(
            t=self.t, x=x, y=y, vx=vx, vy=vy, height=height, roll=roll, pitch=pitch,
            roll_rate=rdot, pitch_rate=pdot,
            steps=tuple(a.steps_at(self.t) for a in self._axes), lost=lost,
            targets=tuple(a.target for a in self._axes), height_rate=hdot)
        return self._preview

    # --------------------------------------------------------------- plate
    def _plate_at(self, t: float, commit: bool):
        """Plate tuple for the ball model and (h, roll, pitch, h', roll', pitch') at time t."""
        spr = self._spr
        origin = self._origin
        angles = []
        rates = []
        out = self._out
        new_out = []
        for i, axis in enumerate(self._axes):
            p, v, _ = axis.state_at(t)
            shaft = math.floor(p + 0.5)
            if self._has_backlash:
                half = self._backlash[i]
                o = out[i]
                if shaft > o + half:
                    o = shaft - half
                elif shaft < o - half:
                    o = shaft + half
                else:
                    v = 0.0  # inside the dead band: the output shaft does not follow
                new_out.append(o)
                shaft = o
            angles.append(origin - shaft / spr)
            rates.append(-v / spr)
        if commit and self._has_backlash:
            self._out = new_out
        angles = tuple(angles)
        if angles == self._fk_angles:
            q, inv = self._fk_q, self._fk_inv
        else:
            q, inv = self._fk.forward(angles, self._fk_q, self._fk_angles, self._fk_inv)
            if commit:
                self._fk_angles, self._fk_q, self._fk_inv = angles, q, inv
        h, a, b = q
        if rates[0] == 0.0 and rates[1] == 0.0 and rates[2] == 0.0:
            hd = ad = bd = 0.0
        else:
            hd, ad, bd = self._fk.rates(inv, rates)
        a += self.params.roll_offset
        b += self.params.pitch_offset
        ca, sa = math.cos(a), math.sin(a)
        cb, sb = math.cos(b), math.sin(b)
        plate = (-sb, cb * sa, ca * cb, ad, bd * ca, -bd * sa, hd)
        return plate, (h, a, b, hd, ad, bd)
