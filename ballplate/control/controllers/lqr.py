"""``lqr``: a discrete LQR on the ball-plate model at the loop's own sample time.

Why this model: the ball is a double integrator driven by the plate tilt, but
the tilt itself is a stepper-driven position that cannot jump: it has a rate
and an acceleration limit (the stepper profile divided by the steps per
radian of the worst leg) and it arrives about one to three control periods
after the target is sent. So each axis is modelled as

    ball:   p, v            p' = v, v' = a(t)        (a = k g sin(tilt))
    tilt:   c, c_dot        the commanded ball acceleration and its rate,
                            driven by w = d(c_dot)/dt (the tilt acceleration)
    delay:  a(t) = c(t - D) the actuator lag, as a chain of delayed commands
    (z):    optional integral of the position error (plate level error,
            rolling resistance)

discretised exactly at ``dt`` and solved as a discrete Riccati equation
(``control.riccati``: SciPy's solver, the same numbers as python-control's
``dlqr``, without its import on the run path).
Because the controller's output is an integrated tilt trajectory whose
acceleration and rate are clamped to the rig's limits, the steppers can follow
it, and the LQR's idea of the tilt (its own delayed commands) stays true. The
camera latency is removed before the controller by the estimator, which hands
over the state predicted to the moment the command takes effect.

Weights follow Bryson's rule: each parameter is the excursion of one state (or
of the input) that costs one unit: position and velocity in mm, the tilt, its
rate and its acceleration as fractions of the rig's limits, so one set of
defaults gives a design that respects the limits of whichever rig it runs on.
"""

from __future__ import annotations

import math

import numpy as np

from ballplate.control.base import Controller, Param, accel_to_tilt
from ballplate.core.config import G, RigConfig
from ballplate.core.errors import ControllerError
from ballplate.core.types import BallState, Reference, TiltCommand


def tilt_limits(rig: RigConfig) -> tuple[float, float, float]:
    """(max tilt rad, max tilt rate rad/s, max tilt acceleration rad/s^2) the rig can deliver.

    Rate and acceleration are the stepper's, divided by the steps one radian of
    tilt costs the worst leg in the worst direction (measured on the kinematics
    at the home pose); the rate is also capped by the loop's own limit.
    """
    from ballplate.geometry.kinematics import Kinematics

    kin = Kinematics(rig)
    h = rig.geometry.home_height
    home = np.asarray(kin.solve(h, 0.0, 0.0).steps, dtype=float)
    eps = math.radians(1.0)
    worst = 0.0
    for ang in np.linspace(0.0, math.pi, 7):
        steps = np.asarray(kin.solve(h, eps * math.sin(ang), eps * math.cos(ang)).steps, dtype=float)
        worst = max(worst, float(np.max(np.abs(steps - home))) / eps)
    if worst <= 0.0:  # a valid rig file can still be this coarse for its geometry
        raise ControllerError("lqr: a 1 deg tilt moves no leg by a step on this rig (the drive train is too "
                              "coarse for the joint radii): no tilt rate or acceleration limit can be derived")
    st = rig.stepper
    rate = min(st.max_speed_steps_s / worst, math.radians(rig.loop.max_tilt_rate_deg_s))
    return math.radians(rig.loop.max_tilt_deg), rate, st.max_accel_steps_s2 / worst


def actuator_delay(rig: RigConfig, dt: float) -> float:
    """Typical lag (s) between a tilt target and the plate reaching it while it moves smoothly.

    A stepper that re-plans to stop at each new target trails a moving target
    by about half a period plus a term that grows as its acceleration limit
    shrinks: the time to cover one period's worth of motion (at a third of the
    rate limit) at full acceleration, halved. Calibrated against the
    simulator's stepper model: 1 period at 30000 steps/s^2 and 60 Hz, 3 at
    3500 steps/s^2 and 50 Hz (the lag of a sinusoidal tilt command, measured).
    """
    _, rate, acc = tilt_limits(rig)
    typical = 0.3 * rate * dt  # rad moved in one period at a third of the rate limit
    return 0.5 * dt + 0.5 * math.sqrt(typical / acc)


def axis_model(dt: float, delay_steps: int, integral: bool) -> tuple[np.ndarray, np.ndarray, dict]:
    """Discrete per-axis model (A, B) and the index of each state.

    States: p, v, buffer of ``delay_steps - 1`` past commands (oldest first),
    c, c_dot, and z when ``integral``. The ball during step k feels the oldest
    buffered command (or c itself when the delay is one step).
    """
    if delay_steps < 1:
        raise ControllerError("lqr: the model delay must be at least one control period")
    nb = delay_steps - 1
    idx = {"p": 0, "v": 1}
    for j in range(nb):
        idx[f"b{j}"] = 2 + j
    idx["c"] = 2 + nb
    idx["cd"] = 3 + nb
    n = 4 + nb
    if integral:
        idx["z"] = n
        n += 1
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    applied = idx["b0"] if nb > 0 else idx["c"]
    A[0, 0] = 1.0
    A[0, 1] = dt
    A[0, applied] += 0.5 * dt * dt
    A[1, 1] = 1.0
    A[1, applied] += dt
    for j in range(nb):
        src = idx[f"b{j + 1}"] if j + 1 < nb else idx["c"]
        A[idx[f"b{j}"], src] = 1.0
    A[idx["c"], idx["c"]] = 1.0
    A[idx["c"], idx["cd"]] = dt
    B[idx["c"], 0] = 0.5 * dt * dt
    A[idx["cd"], idx["cd"]] = 1.0
    B[idx["cd"], 0] = dt
    if integral:
        A[idx["z"], idx["z"]] = 1.0
        A[idx["z"], 0] = dt
    return A, B, idx


LQR_PARAMS = (
    Param("pos_mm", 9.15, "Bryson weight: position error that costs one unit", 0.01, 1e4, "mm"),
    Param("vel_mm_s", 50.6, "Bryson weight: velocity error", 0.1, 1e5, "mm/s"),
    Param("tilt_frac", 0.733, "Bryson weight: tilt, as a fraction of the tilt limit", 0.01, 10.0),
    Param("rate_frac", 1.0, "Bryson weight: tilt rate, as a fraction of the rig's rate limit", 0.001, 100.0),
    Param("accel_frac", 0.159, "Bryson weight: tilt acceleration (the input), fraction of the stepper's",
          0.001, 100.0),
    Param("int_mm_s", 100.0, "Bryson weight: integral of position error (0 = no integral)", 0.0, 1e5, "mm s"),
    Param("int_band_mm", 15.0, "integrate only while the position error is inside this band", 0.0, 1e4, "mm"),
    Param("delay_s", -1.0, "actuator lag modelled as delay (-1: from the stepper profile)", -1.0, 1.0, "s"),
    Param("accel_margin", 0.9, "fraction of the stepper's tilt acceleration the output may use", 0.05, 1.0),
    Param("rate_margin", 0.9, "fraction of the tilt rate limit the output may use", 0.05, 1.0),
    Param("feedforward", 1.0, "weight of the reference velocity/acceleration feed-forward", 0.0, 1.0),
    Param("rolling_ff", 1.0, "feed-forward of the rig's rolling resistance along the reference motion",
          0.0, 3.0),
    Param("stiction_ff", 0.0, "holding: rolling-resistance breakaway toward the setpoint "
          "(full beyond stiction_band_mm, proportional inside)", 0.0, 3.0),
    Param("stiction_band_mm", 2.0, "error below which the breakaway term fades out", 0.1, 100.0, "mm"),
    Param("stiction_speed_mm_s", 0.0, "apply the breakaway only below this ball speed (0: always)",
          0.0, 1e4, "mm/s"),
    Param("hold_band_mm", 0.0, "near the reference, blend to a softer holding design (full inside half this "
          "band, none outside it; 0: off): a stiff regulator amplifies camera noise into wander", 0.0, 1e3, "mm"),
    Param("hold_softness", 2.0, "the holding design's position and velocity weights, as multiples of the "
          "stiff design's", 1.0, 100.0),
    Param("bias_band_mm", 0.0, "cancel the estimated bias only within this distance of the reference "
          "(0: everywhere); a fast transient's model error must not be cancelled as a level error", 0.0, 1e4, "mm"),
    Param("hold_on_moving_ref", 0.0, "1: the holding design also near a moving reference; 0: only near a "
          "resting one (a moving reference is tracked with the stiff design)", 0.0, 1.0),
)

# The Kalman filter this design was tuned with, by the estimator's names: a bias state off (bias_accel 0;
# with one, a measured level slows its drift to 0.001), no modelled rolling resistance, the camera's
# latency only.
LQR_ESTIMATOR = {"process_accel": 0.6, "bias_accel": 0.0, "init_bias": 0.05, "measured_level_drift": 0.001,
                 "rolling_drag": 0.0, "bias_process_accel": 0.0, "latency_extra_ms": 0.0}
# What these values were called as controller parameters (`--param`), accepted with a warning.
ESTIMATOR_ALIASES = {"bias_drift": "bias_accel", "rolling_model": "rolling_drag", "init_bias": "init_bias",
                     "measured_level_drift": "measured_level_drift", "process_accel": "process_accel",
                     "bias_process_accel": "bias_process_accel", "latency_extra_ms": "latency_extra_ms"}


class LQR(Controller):
    """Per-axis discrete LQR with the tilt dynamics and actuator delay in the model."""

    name = "lqr"
    description = "discrete LQR on ball + tilt-rate/accel + actuator delay model (discrete Riccati)"
    params = LQR_PARAMS
    estimator_params = LQR_ESTIMATOR
    estimator_aliases = ESTIMATOR_ALIASES
    tunable = ("pos_mm", "vel_mm_s", "accel_frac", "int_mm_s", "tilt_frac")

    def __init__(self, rig: RigConfig, dt: float, **values):
        self._designed = False
        super().__init__(rig, dt, **values)
        self.design()
        self._designed = True
        self.reset()

    # -- design --------------------------------------------------------------
    def design(self) -> None:
        from ballplate.control.riccati import discrete_lqr

        p = self.p
        dt = self.dt
        self.kg = self.rig.ball.accel_gain * G
        self.tilt_max, rate, acc = tilt_limits(self.rig)
        self.c_max = self.kg * math.sin(self.tilt_max)
        self.cd_max = self.kg * rate * p["rate_margin"]
        self.w_max = self.kg * acc * p["accel_margin"]
        delay = actuator_delay(self.rig, dt) if p["delay_s"] < 0 else p["delay_s"]
        self.delay_s = delay
        self.delay_steps = max(1, int(round(delay / dt)))
        self.integral = p["int_mm_s"] > 0
        A, B, idx = axis_model(dt, self.delay_steps, self.integral)
        self.idx = idx
        q = np.zeros(A.shape[0])
        q[idx["p"]] = 1.0 / (p["pos_mm"] / 1000.0) ** 2
        q[idx["v"]] = 1.0 / (p["vel_mm_s"] / 1000.0) ** 2
        q[idx["c"]] = 1.0 / (p["tilt_frac"] * self.c_max) ** 2
        q[idx["cd"]] = 1.0 / (p["rate_frac"] * self.kg * rate) ** 2
        if self.integral:
            q[idx["z"]] = 1.0 / (p["int_mm_s"] / 1000.0) ** 2
        r = np.array([[1.0 / (p["accel_frac"] * self.kg * acc) ** 2]])
        try:
            K, _, poles = discrete_lqr(A, B, np.diag(q), r)
            self.K_hold = None
            if p["hold_band_mm"] > 0:
                soft = q.copy()
                soft[idx["p"]] /= p["hold_softness"] ** 2
                soft[idx["v"]] /= p["hold_softness"] ** 2
                if self.integral:
                    soft[idx["z"]] /= p["hold_softness"] ** 2
                K_hold, _, _ = discrete_lqr(A, B, np.diag(soft), r)
                self.K_hold = np.asarray(K_hold, dtype=float).ravel()
        except Exception as exc:  # a weight set with no stabilising solution
            raise ControllerError(f"lqr: design failed for these weights: {exc}") from None
        self.K = np.asarray(K, dtype=float).ravel()
        self.poles = np.asarray(poles)
        self.A, self.B = A, B

    # -- run -----------------------------------------------------------------
    def reset(self) -> None:
        if not getattr(self, "_designed", False):
            return
        n = len(self.K)
        self.x_int = [np.zeros(n), np.zeros(n)]  # per axis: internal states (buffer, c, cd, z)
        self.ref_hist: list[tuple[float, float, float]] = []  # the last three (t, ax, ay)
        self.t_prev: float | None = None

    def _reference_derivatives(self, t: float, ref: Reference) -> tuple[float, float, float, float]:
        """Jerk and snap of the reference, by backward differences of its acceleration.

        The tilt chain needs them as feed-forward: a circle's acceleration
        vector rotates, and without its second derivative the LQR would have
        to produce the tilt acceleration from a standing error.
        """
        h = self.ref_hist
        h.append((t, ref.ax, ref.ay))
        if len(h) > 3:
            del h[0]
        if len(h) < 3:
            return 0.0, 0.0, 0.0, 0.0
        (t2, a2x, a2y), (t1, a1x, a1y), (t0, a0x, a0y) = h
        h1, h2 = t0 - t1, t1 - t2
        if h1 <= 0 or h2 <= 0:
            return 0.0, 0.0, 0.0, 0.0
        # second-order backward differences on an uneven grid (the loop may skip frames)
        d1x, d1y = (a0x - a1x) / h1, (a0y - a1y) / h1
        d2x, d2y = (a1x - a2x) / h2, (a1y - a2y) / h2
        sx = 2.0 * (d1x - d2x) / (h1 + h2)
        sy = 2.0 * (d1y - d2y) / (h1 + h2)
        jx = d1x + 0.5 * h1 * sx
        jy = d1y + 0.5 * h1 * sy
        if abs(jx) > self.cd_max or abs(jy) > self.cd_max or abs(sx) > self.w_max or abs(sy) > self.w_max:
            return 0.0, 0.0, 0.0, 0.0  # a jump in the reference, not a smooth pattern
        return jx, jy, sx, sy

    def error_state(self, i: int, pos: float, vel: float, r_p: float, r_v: float, r_a: float,
                    r_j: float) -> np.ndarray:
        """The LQR's state relative to the reference's own chain (constant-jerk extrapolation)."""
        idx = self.idx
        dt = self.dt
        nb = self.delay_steps - 1
        ff = self.p["feedforward"]
        e = self.x_int[i].copy()
        e[idx["p"]] = pos - r_p
        e[idx["v"]] = vel - ff * r_v
        for j in range(nb):
            e[idx[f"b{j}"]] -= ff * (r_a + j * dt * r_j)
        e[idx["c"]] -= ff * (r_a + nb * dt * r_j)
        e[idx["cd"]] -= ff * r_j
        return e

    def _axis(self, i: int, pos: float, vel: float, r_p: float, r_v: float, r_a: float,
              r_j: float, r_s: float, h: float) -> float:
        """One axis: update the internal chain over h seconds, return the new commanded acceleration."""
        idx = self.idx
        x = self.x_int[i]
        nb = self.delay_steps - 1
        ff = self.p["feedforward"]
        e = self.error_state(i, pos, vel, r_p, r_v, r_a, r_j)
        K = self.K
        if self.K_hold is not None:
            band = self.p["hold_band_mm"] / 1000.0
            blend = min(1.0, max(0.0, 2.0 * (1.0 - self.hold_distance / band)))  # 1 inside band/2, 0 outside
            K = self.K + blend * (self.K_hold - self.K)
        w = ff * r_s - float(K @ e)
        w = max(-self.w_max, min(self.w_max, w))
        c, cd = x[idx["c"]], x[idx["cd"]]
        cd_new = max(-self.cd_max, min(self.cd_max, cd + h * w))
        c_new = c + 0.5 * h * (cd + cd_new)
        if abs(c_new) > self.c_max:
            c_new = math.copysign(self.c_max, c_new)
            cd_new = 0.0
        # shift the delay buffer: the command sent last period joins it
        if nb > 0:
            x[idx["b0"]:idx["b0"] + nb - 1] = x[idx["b0"] + 1:idx["b0"] + nb]
            x[idx[f"b{nb - 1}"]] = c
        saturated = abs(c_new) >= self.c_max or abs(w) >= self.w_max
        near = abs(pos - r_p) <= self.p["int_band_mm"] / 1000.0
        if self.integral and near and not (saturated and (pos - r_p) * w < 0):
            zmax = self.c_max / max(abs(self.K[idx["z"]]), 1e-9) * 1e3
            x[idx["z"]] = max(-zmax, min(zmax, x[idx["z"]] + h * (pos - r_p)))
        x[idx["c"]] = c_new
        x[idx["cd"]] = cd_new
        return c_new

    def prepare(self, t: float, ref: Reference) -> tuple:
        """Step length since the last call and the reference's feed-forward terms per axis."""
        h = self.dt if self.t_prev is None else min(max(t - self.t_prev, 0.25 * self.dt), 4.0 * self.dt)
        self.t_prev = t
        jx, jy, sx, sy = self._reference_derivatives(t, ref)
        # Rolling resistance decelerates a moving ball by mu g k: push along the planned motion.
        speed = math.hypot(ref.vx, ref.vy)
        rax, ray = ref.ax, ref.ay
        if speed > 1e-3 and self.p["rolling_ff"] > 0:
            drag = self.p["rolling_ff"] * self.rig.ball.rolling_resistance * self.kg
            rax += drag * ref.vx / speed
            ray += drag * ref.vy / speed
        return h, (rax, ray), (jx, jy), (sx, sy)

    def reference_offset(self, state: BallState, ref: Reference, acc, jerk, snap) -> tuple[float, float]:
        """Shift of the position reference before the LQR sees it (none here; the governor's hook)."""
        return 0.0, 0.0

    def update(self, t: float, state: BallState, ref: Reference) -> TiltCommand:
        h, acc, jerk, snap = self.prepare(t, ref)
        # distance to the real reference (not a governed one): the holding design is for a ball at rest there
        moving = math.hypot(ref.vx, ref.vy) >= 1e-3
        self.hold_distance = math.hypot(state.x - ref.x, state.y - ref.y) if state.valid and \
            not (moving and self.p["hold_on_moving_ref"] <= 0) else math.inf
        if state.valid:
            px, py, vx, vy = state.x, state.y, state.vx, state.vy
            ox, oy = self.reference_offset(state, ref, acc, jerk, snap)
        else:  # no ball: hold as if it sat on the reference, which brings the plate level
            px, py, vx, vy = ref.x, ref.y, ref.vx, ref.vy
            ox = oy = 0.0
        if state.valid and self.p["stiction_ff"] > 0 and math.hypot(ref.vx, ref.vy) < 1e-3:
            # A ball held near a setpoint stops inside rolling resistance's static zone a
            # couple of mm short; the integrator would take seconds to break it free.
            ex, ey = px - (ref.x + ox), py - (ref.y + oy)
            dist = math.hypot(ex, ey)
            gate = self.p["stiction_speed_mm_s"] / 1000.0
            slow = 1.0 if gate <= 0 else max(0.0, 1.0 - math.hypot(vx, vy) / gate)
            if dist > 1e-6 and slow > 0.0:
                drag = self.p["stiction_ff"] * self.rig.ball.rolling_resistance * self.kg * slow
                scale = drag / max(dist, self.p["stiction_band_mm"] / 1000.0)
                acc = (acc[0] - scale * ex, acc[1] - scale * ey)
        band = self.p["bias_band_mm"] / 1000.0
        if state.valid and (band <= 0 or math.hypot(px - ref.x, py - ref.y) <= band):
            # the plate pushes the ball by the estimated bias: ask the tilt for the rest
            acc = (acc[0] - state.ax_bias, acc[1] - state.ay_bias)
        ax = self._axis(0, px, vx, ref.x + ox, ref.vx, acc[0], jerk[0], snap[0], h)
        ay = self._axis(1, py, vy, ref.y + oy, ref.vy, acc[1], jerk[1], snap[1], h)
        return accel_to_tilt(ax, ay, self.rig, self.max_tilt)

    def describe(self) -> dict:
        return {"name": self.name, **self.p, "estimator": self.estimator_options(), "delay_steps": self.delay_steps,
                "gain": [float(k) for k in self.K]}


CONTROLLERS = [LQR]
