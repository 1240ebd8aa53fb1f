"""The virtual rig: three steppers, the 3-RPS mechanism and the ball, on one clock.

Physics advances on a fixed grid of internal steps (``dt``, a whole fraction
of the camera frame period) so a run does not depend on how the caller
chunks time: :meth:`SimRig.advance_to` integrates the grid steps up to ``t``
and :attr:`SimRig.state` between grid points is a partial step from the last
one, never committed. Step targets take effect at the exact time they are
set (the stepper profiles are closed-form), a push is applied at the last
grid point. Everything in the per-step path is plain floats.

The ball rolls (:mod:`ballplate.sim.ball`) while the plate pushes on it; when the
plate would have to pull it, it flies and bounces (:mod:`ballplate.sim.flight`,
numpy, only then), so a ball that never leaves the plate takes the same path,
bit for bit, as before flight existed.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, WorkspaceError
from ballplate.geometry.fastkin import FastKinematics
from ballplate.geometry.kinematics import Kinematics
from ballplate.sim.ball import BallModel
from ballplate.sim.flight import FLIGHT, IMPACT, ROLLING, BallMotion, FlightModel, Impact, PlateFrame
from ballplate.sim.params import SimParams
from ballplate.sim.plant import Plant, random_plant
from ballplate.sim.pulsed_axis import PulsedAxis
from ballplate.sim.steppers import StepperAxis

DEFAULT_MAX_DT = 1.0 / 120.0  # s; accuracy vs dt is measured in benchmarks/bench_sim.py
_EPS_T = 1e-9  # s; times closer than this to a grid point are on it


class SimulationError(BallplateError):
    """A request the simulated rig cannot honour (time going back, bad targets, ...)."""


@dataclass(frozen=True)
class SimState:
    """Ground truth at one instant: ball in the plate frame (m, m/s), plate pose (m, rad).

    In flight ``x, y, vx, vy`` are the ball centre's plate-frame coordinates and their
    rates relative to the plate, and ``z, vz`` its height above the surface and its rate.
    """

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
    height_rate: float = 0.0
    z: float = 0.0  # the ball's lowest point above the plate's surface, along its normal (m; 0 rolling)
    vz: float = 0.0  # the rate of z (m/s)
    mode: str = ROLLING  # rolling, flight, or impact (an impact in the last internal step)
    impacts: int = 0  # impacts so far

    @property
    def pose(self) -> tuple[float, float, float]:
        return self.height, self.roll, self.pitch



def _drop_height(rig: RigConfig, z, what: str) -> float:
    """A drop height (m) checked against the workspace: at or above the plate, the ball below the camera."""
    z = float(z)
    room = rig.camera.height_mm / 1000.0 - rig.ball.diameter_mm / 1000.0
    if not (math.isfinite(z) and 0.0 <= z < room):
        raise SimulationError(f"{what} {z * 1000:g} mm is off the workspace "
                              f"(0 to {room * 1000:g} mm: the ball must stay below the camera)")
    return z

class SimRig:
    """The plant for ``balance --sim``: set step targets, advance time, read the truth."""

    def __init__(self, rig: RigConfig, seed: int = 0, start_xy=(0.10, 0.0), start_v=(0.0, 0.0),
                 randomize: bool = False, dt: float | None = None, plant: Plant | None = None,
                 start_z: float = 0.0):
        """``plant``: how the simulated rig differs from ``rig`` (default: :class:`Plant()`);
        ``randomize`` draws one from the seed instead (:func:`random_plant`); ``start_z`` (m):
        the ball starts that high above the plate, in flight."""
        if randomize and plant is not None:
            raise SimulationError("give a plant or randomize, not both")
        self.rig = rig
        self.seed = seed
        self.plant = random_plant(seed) if randomize else (plant or Plant())
        self.params = SimParams.from_plant(rig, self.plant)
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
        z0 = _drop_height(rig, start_z, "start height")
        if math.hypot(x0, y0) >= rig.geometry.plate_radius:
            raise SimulationError(
                f"start ({x0 * 1000:.1f}, {y0 * 1000:.1f}) mm is off the plate "
                f"(radius {rig.geometry.plate_radius_mm:.1f} mm)")

        p = self.params
        self._ball_model = BallModel(p.g, p.inertia_factor, p.ball_radius,
                                     rig.geometry.plate_thickness_mm / 1000.0, p.rolling_resistance)
        self._flight = FlightModel(p.g, p.ball_radius, self._ball_model.pz, p.inertia_factor, p.restitution,
                                   p.tangential_restitution, p.impact_friction, p.drag_per_m)
        self._motion = BallMotion(self._ball_model, self._flight, rig.geometry.plate_radius)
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
        # while a step is integrated: the output shafts at its start (the end's are committed first)
        self._out_base: list | None = None
        self._roll_offset = p.roll_offset
        self._pitch_offset = p.pitch_offset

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
        self._world = self._dropped(z0)  # the ball's world state while it is off the plate (ballplate.sim.flight)
        self._impacts: list[Impact] = []
        self._held_ball_height: float | None = None  # a lift the cameras are told to see (a test's fixture)
        self._preview = self._state = None
        self._events: list = []  # (time, sequence, callback) heap, see at()
        self._event_seq = 0

    # ------------------------------------------------------------ commands
    def set_step_targets(self, steps, max_speed=None, max_accel=None) -> tuple[int, int, int]:
        """New step targets for legs A, B, C at ``self.t``; returns them after the travel clamp.

        ``max_speed`` (steps/s) and ``max_accel`` (steps/s^2), a number or one per
        leg, set the move's own limits, as the paper's sketch does per move; they
        are capped at the rig's limits, and a value <= 0 keeps the axis's current one.
        """
        targets = self._in_travel(steps)
        speeds = self._limits(max_speed, "max_speed", self.params.max_speed_steps_s)
        accels = self._limits(max_accel, "max_accel", self.params.max_accel_steps_s2)
        if isinstance(self._axes[0], PulsedAxis):  # the pulses stopped (all three axes alike): plan from there
            self._axes = [StepperAxis(a.target, self.params.max_speed_steps_s, self.params.max_accel_steps_s2)
                          for a in self._axes]
        for i, (axis, target) in enumerate(zip(self._axes, targets)):
            # position and speed at self.t are unchanged by a retarget
            axis.retarget(self.t, target, speeds[i] or axis.vmax, accels[i] or axis.amax)
        return tuple(targets)

    def drive_steps(self, steps, rates) -> tuple[int, int, int]:
        """The motors at ``steps`` now, turning at ``rates`` (steps/s): moved by another planner's pulses.

        For a rig whose firmware plans the moves itself (the virtual rig runs the firmware's core):
        the shafts are where its step counts are, with none of this simulator's planning or lag.
        Returns the positions after the travel clamp.
        """
        positions = self._in_travel(steps)
        rates = [float(r) for r in rates]
        if len(rates) != 3 or not all(math.isfinite(r) for r in rates):
            raise SimulationError(f"step rates must be 3 finite numbers, got {rates!r}")
        self._axes = [PulsedAxis(p, r) for p, r in zip(positions, rates)]
        if self.t - self._n * self.dt < _EPS_T:  # on a grid point: the next step starts from the plate moved
            self._plate, self._pose = self._plate_at(self.t, commit=True)
        self._preview = self._state = None  # the plate is somewhere else now, not only from now on
        return tuple(positions)

    def _in_travel(self, steps) -> list[int]:
        """Three whole step counts, clamped to the motors' travel."""
        lo, hi = self.step_limits
        return [min(max(v, lo), hi) for v in self._ints(steps)]

    @staticmethod
    def _ints(steps) -> list[int]:
        try:
            vals = [v for v in steps]
        except TypeError:
            raise SimulationError(f"step targets must be 3 integers, got {steps!r}") from None
        if len(vals) != 3:
            raise SimulationError(f"step targets must be 3 integers, got {len(vals)} values")
        out = []
        for v in vals:
            try:
                iv = int(v)
            except (TypeError, ValueError, OverflowError):
                raise SimulationError(f"step target {v!r} is not an integer") from None
            if iv != v:
                raise SimulationError(f"step target {v!r} is not an integer")
            out.append(iv)
        return out

    @staticmethod
    def _limits(value, name: str, cap: float) -> list:
        """Per-axis limits capped at ``cap``; None where the axis keeps its own."""
        if value is None:
            return [None, None, None]
        vals = list(value) if isinstance(value, (list, tuple)) else [value] * 3
        if len(vals) != 3:
            raise SimulationError(f"{name} must be a number or 3 numbers, got {value!r}")
        out = []
        for v in vals:
            try:
                f = float(v)
            except (TypeError, ValueError):
                raise SimulationError(f"{name} {v!r} is not a number") from None
            if not math.isfinite(f):
                raise SimulationError(f"{name} must be finite, got {v!r}")
            out.append(min(f, cap) if f > 0.0 else None)
        return out

    def moves_done_at(self) -> float:
        """When every motor will have reached its target (s; ``self.t`` if all are there).

        For emulating a blocking move, as the paper's sketch does: ``advance_to`` this.
        """
        return max([self.t] + [a.finish_time for a in self._axes])

    def push(self, dvx: float, dvy: float) -> None:
        """Disturbance: add (dvx, dvy) m/s to the ball's velocity (at the last grid point)."""
        if not (math.isfinite(dvx) and math.isfinite(dvy)):
            raise SimulationError("push must be finite")
        if self._lost:
            return
        x, y, vx, vy, sz = self._ball
        self._ball = (x, y, vx + dvx, vy + dvy, sz)
        if self._world is not None:
            self._world = self._flight.push(self._world, self._pose, dvx, dvy)
        self._preview = self._state = None

    def place(self, x: float, y: float, z: float = 0.0) -> None:
        """Put the ball down at rest at (x, y) m on the plate, rolling, as a hand does (a lost ball too);
        ``z`` (m) > 0: let it go from that height above the plate instead (a drop)."""
        if not (math.isfinite(x) and math.isfinite(y)) or math.hypot(x, y) >= self.rig.geometry.plate_radius:
            raise SimulationError(f"place ({x * 1000:.1f}, {y * 1000:.1f}) mm: off the plate")
        z = _drop_height(self.rig, z, "place height")
        self._ball = (float(x), float(y), 0.0, 0.0, 0.0)
        self._world = self._dropped(z)
        self._lost = False
        self._preview = self._state = None

    def _dropped(self, z: float):
        """The world state of the rolling ball lifted ``z`` (m) along the plate's normal, at rest; None at 0."""
        if z <= 0.0:
            return None
        world = self._flight.from_rolling(self._ball, self._pose)
        world[0:3] += z * PlateFrame(self._pose).normal
        return world

    def advance_to(self, t: float) -> None:
        """Integrate the physics up to time t (s, >= self.t), firing scheduled callbacks."""
        if not t >= self.t - _EPS_T:
            raise SimulationError(f"cannot go back in time from {self.t:.6f} s to {t:.6f} s")
        events = self._events
        while events and events[0][0] <= t:
            te, _, callback = heapq.heappop(events)
            if te > self.t:
                self._integrate_to(te)
            callback(self)
        if t > self.t:
            self._integrate_to(t)

    def at(self, t: float, callback) -> None:
        """Call ``callback(sim)`` when the simulation reaches time t (now if t is past).

        This is how a sensor samples the world at its exposure times whoever
        drives the clock (camera reads, control ticks or both).
        """
        if t <= self.t:
            callback(self)
            return
        self._event_seq += 1
        heapq.heappush(self._events, (t, self._event_seq, callback))

    def _integrate_to(self, t: float) -> None:
        dt = self.dt
        n_end = int(math.floor((t + _EPS_T) / dt))
        model = self._ball_model
        step = model.step
        advance = self._motion.advance
        plate_at = self._plate_between
        rim2 = self.rig.geometry.plate_radius ** 2
        n = self._n
        plate0 = self._plate
        pose = self._pose
        ball = self._ball
        world = self._world
        lost = self._lost
        try:
            while n < n_end:
                self._out_base = self._out  # a contact inside the step finds the shafts from here
                plate1, pose1 = self._plate_at((n + 1) * dt, commit=True)
                if not lost:
                    if world is None:
                        friction = model.max_friction
                        rolled = step(ball, plate0, plate1, dt)
                        if model.normal >= 0.0:
                            ball = rolled
                        else:  # the plate would have to pull the ball: it leaves
                            model.max_friction = friction
                            ball, world, lost = advance(ball, None, n * dt, (n + 1) * dt, plate0, pose,
                                                        plate1, pose1, plate_at, self._impacts)
                    else:
                        ball, world, lost = advance(ball, world, n * dt, (n + 1) * dt, plate0, pose,
                                                    plate1, pose1, plate_at, self._impacts)
                    if world is None and ball[0] * ball[0] + ball[1] * ball[1] > rim2:
                        lost = True
                n += 1
                plate0, pose = plate1, pose1
        except WorkspaceError as exc:
            t = max(self.t, n * dt)  # keep the last good step, and say when it failed
            raise WorkspaceError(f"at t={(n + 1) * dt:.4f} s: {exc}") from None
        finally:
            self._out_base = None
            self._n = n
            self._plate = plate0
            self._pose = pose
            self._ball = ball
            self._world = None if lost else world
            self._lost = lost
            self.t = float(t)
            self._preview = self._state = None

    # --------------------------------------------------------------- truth
    @property
    def lost(self) -> bool:
        return self.state.lost

    @property
    def state(self) -> SimState:
        if self._state is None:
            ball, pose, lost, world, recent = self._now()
            x, y, vx, vy, _ = ball
            height, roll, pitch, hdot, rdot, pdot, steps = pose
            z = vz = 0.0
            if world is not None:
                _, _, z, _, _, vz, _ = self._flight.plate_coords(world, pose)
            last = recent[-1].t if recent else (self._impacts[-1].t if self._impacts else -math.inf)
            mode = IMPACT if self.t - last < self.dt else (ROLLING if world is None else FLIGHT)
            self._state = SimState(
                t=self.t, x=x, y=y, vx=vx, vy=vy, height=height, roll=roll, pitch=pitch,
                roll_rate=rdot, pitch_rate=pdot, steps=steps, lost=lost, height_rate=hdot,
                z=z, vz=vz, mode=mode, impacts=len(self._impacts) + len(recent))
        return self._state

    @property
    def impacts(self) -> list[Impact]:
        """Every impact so far (up to the last internal step), in time order."""
        return list(self._impacts)

    @property
    def max_friction_needed(self) -> float:
        """Largest friction coefficient pure rolling has needed so far (the ball would slip
        on a real plate if this exceeded the ball/plate static friction, ~0.3 or more)."""
        return self._ball_model.max_friction

    @property
    def targets(self) -> tuple[int, int, int]:
        """The step targets in force (after the travel clamp)."""
        return tuple(a.target for a in self._axes)

    @property
    def ball_height(self) -> float:
        """The ball's lowest point above the plate's surface now (m; 0 while it rolls): the height
        the simulated cameras image the ball at (``sim.pixy2.ball_height_of``). Assigning it holds
        the imaged ball at that lift whatever the flight model says (a camera test's fixture)."""
        if self._held_ball_height is not None:
            return self._held_ball_height
        _, pose, _, world, _ = self._now()
        if world is None:
            return 0.0
        return float(self._flight.plate_coords(world, pose)[2])

    @ball_height.setter
    def ball_height(self, lift: float) -> None:
        self._held_ball_height = float(lift)

    def truth(self) -> tuple:
        """(t, x, y, height, roll, pitch, lost) now: what a sensor needs, without a SimState."""
        ball, pose, lost, _, _ = self._now()
        return self.t, ball[0], ball[1], pose[0], pose[1], pose[2], lost

    def _now(self):
        """(ball, pose, lost, world, impacts in the partial step) at self.t: the grid state, or a
        partial step from it (cached)."""
        if self._preview is not None:
            return self._preview
        h = self.t - self._n * self.dt
        recent: list[Impact] = []
        world = self._world
        if h < _EPS_T:
            ball, pose, lost = self._ball, self._pose, self._lost
        else:
            plate1, pose = self._plate_at(self.t, commit=False)
            ball, lost = self._ball, self._lost
            if not lost:
                model = self._ball_model
                t0 = self._n * self.dt
                if world is None:
                    friction = model.max_friction
                    rolled = model.step(ball, self._plate, plate1, h)
                    if model.normal >= 0.0:
                        ball = rolled
                    else:
                        model.max_friction = friction
                        ball, world, lost = self._motion.advance(ball, None, t0, self.t, self._plate, self._pose,
                                                                 plate1, pose, self._plate_between, recent)
                else:
                    ball, world, lost = self._motion.advance(ball, world, t0, self.t, self._plate, self._pose,
                                                             plate1, pose, self._plate_between, recent)
                if world is None and not lost:
                    lost = ball[0] ** 2 + ball[1] ** 2 > self.rig.geometry.plate_radius ** 2
                if lost:
                    ball, world = self._ball, None
        if lost:
            ball = (ball[0], ball[1], 0.0, 0.0, ball[4])
        self._preview = (ball, pose, lost, world, recent)
        return self._preview

    def _plate_between(self, t: float):
        """The plate at a time inside the current step, without committing anything."""
        return self._plate_at(t, commit=False)

    # --------------------------------------------------------------- plate
    def _plate_at(self, t: float, commit: bool):
        """Plate tuple for the ball model, and (h, roll, pitch, h', roll', pitch', steps) at t."""
        spr = self._spr
        origin = self._origin
        a0, a1, a2 = self._axes
        p0, v0, _ = a0.state_at(t)
        p1, v1, _ = a1.state_at(t)
        p2, v2, _ = a2.state_at(t)
        floor = math.floor
        steps = (floor(p0 + 0.5), floor(p1 + 0.5), floor(p2 + 0.5))
        if self._has_backlash:
            # inside a step being integrated the shafts are followed from the step's start: the
            # committed ones are already the step's end, which a contact before it has not reached
            out = list(self._out if commit or self._out_base is None else self._out_base)
            vel = [v0, v1, v2]
            for i in range(3):
                half = self._backlash[i]
                if steps[i] > out[i] + half:
                    out[i] = steps[i] - half
                elif steps[i] < out[i] - half:
                    out[i] = steps[i] + half
                else:
                    vel[i] = 0.0  # inside the dead band: the output shaft does not follow
            if commit:
                self._out = out
            s0, s1, s2 = out
            v0, v1, v2 = vel
        else:
            s0, s1, s2 = steps
        angles = (origin - s0 / spr, origin - s1 / spr, origin - s2 / spr)
        if angles == self._fk_angles:
            q, m = self._fk_q, self._fk_inv
        else:
            q, m = self._fk.forward(angles, self._fk_q, self._fk_angles, self._fk_inv)
            if commit:
                self._fk_angles, self._fk_q, self._fk_inv = angles, q, m
        h, a, b = q
        if v0 == 0.0 and v1 == 0.0 and v2 == 0.0:
            hd = ad = bd = 0.0
        else:
            # motor angle rates are -v / spr
            r0, r1, r2 = -v0 / spr, -v1 / spr, -v2 / spr
            hd = m[0] * r0 + m[1] * r1 + m[2] * r2
            ad = m[3] * r0 + m[4] * r1 + m[5] * r2
            bd = m[6] * r0 + m[7] * r1 + m[8] * r2
        a += self._roll_offset
        b += self._pitch_offset
        ca, sa = math.cos(a), math.sin(a)
        cb, sb = math.cos(b), math.sin(b)
        return (-sb, cb * sa, ca * cb, ad, bd * ca, -bd * sa, hd), (h, a, b, hd, ad, bd, steps)
