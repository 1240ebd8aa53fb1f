"""Kalman filter for the ball's position and velocity on the plate.

Why model-based: the camera is noisy, drops frames, sometimes sees a false
blob, and what it reports is one frame old. Driving a constant-acceleration
model with the *commanded* tilt (``x_dd = k g sin(pitch)``,
``y_dd = -k g sin(roll) cos(pitch)``) lets the filter coast through dropouts,
reject outliers by a Mahalanobis gate, and hand the controller the state
predicted forward over the known latency instead of a stale one. What the
model leaves out (actuator lag, a mistimed or mis-scaled tilt) is covered by
the process noise. Rolling resistance can be modelled (``rolling_drag`` > 0):
it decelerates a rolling ball by the same ``mu k g`` all through a move, so
left to the process noise it reads as a level error that flips sign with the
direction of motion, and a ball that arrives short of the setpoint is held
there by a wrong bias. A plate that is not level (a few tenths of a degree is
normal) pushes the ball with a constant acceleration the tilt does not explain; with
``bias_accel`` > 0 the filter estimates it as a third state per axis (a slow
random walk), so a controller can cancel it at once instead of waiting for an
integrator to find it. How fast the bias is learnt is set by the process noise,
which must be large enough for the model's errors on a real rig (latency, gain)
to keep a resting ball steady: with ``bias_process_accel`` > 0 a second filter
of that lower noise learns the bias, and this one takes it as known.

Both axes share one model, one noise level and one measurement time, so their
3x3 covariances are identical: one covariance serves both, and the arithmetic
is done in plain floats (a few microseconds per frame).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Any

from ballplate.control.base import Estimator, Param
from ballplate.core.config import G, RigConfig
from ballplate.core.errors import ControllerError
from ballplate.core.types import BallState, TiltCommand


def ball_acceleration(rig: RigConfig, tilt: TiltCommand | None) -> tuple[float, float]:
    """Plate-frame ball acceleration (m/s^2) a held tilt produces, with R = Ry(pitch) Rx(roll)."""
    if tilt is None:
        return 0.0, 0.0
    k = rig.ball.accel_gain * G
    return k * math.sin(tilt.pitch), -k * math.sin(tilt.roll) * math.cos(tilt.pitch)


def default_meas_noise(rig: RigConfig) -> float:
    """Position noise (m, 1 sigma) of the camera: centroid noise plus rounding, through the lens."""
    cam = rig.camera
    metres_per_px = cam.height_mm / 1000.0 / cam.focal_px
    sigma_px = math.sqrt(cam.noise_px ** 2 + 1.0 / 12.0)
    return sigma_px * metres_per_px


ESTIMATOR_PARAMS: tuple[Param, ...] = (
    Param("meas_noise_mm", -1.0, "measurement noise, 1 sigma (-1: from the camera model)",
          low=-1.0, high=50.0, unit="mm"),
    Param("process_accel", 0.6, "unmodelled acceleration, 1 sigma over one control period",
          low=1e-4, high=50.0, unit="m/s^2"),
    Param("init_speed", 0.5, "velocity uncertainty at the first sighting, 1 sigma",
          low=1e-3, high=10.0, unit="m/s"),
    Param("gate", 13.8, "Mahalanobis gate on the 2-D innovation (chi2, 2 dof; 13.8 = 99.9%)",
          low=1.0, high=1e6),
    Param("max_rejects", 3, "consecutive gated-out sightings after which the filter re-locks on them",
          low=1, high=1000),
    Param("coast_limit_s", 0.5, "longest prediction without a sighting before the state is invalid",
          low=0.0, high=60.0, unit="s"),
    Param("bias_accel", 0.0, "drift of the unexplained-acceleration state, 1 sigma per sqrt(s) (0: no bias state)",
          low=0.0, high=10.0, unit="m/s^2"),
    Param("init_bias", 0.05, "unexplained acceleration at the start, 1 sigma (0.05: a plate ~0.4 deg off level)",
          low=0.0, high=10.0, unit="m/s^2"),
    Param("bias_process_accel", 0.0, "learn the bias in a second filter of this process noise (0: in this one); "
          "a filter that trusts its model more learns a level error sooner, one that trusts it less holds a "
          "resting ball steadier", low=0.0, high=50.0, unit="m/s^2"),
    Param("rolling_drag", 0.0, "rolling resistance in the model: a deceleration against the motion, as a multiple "
          "of the rig's [ball] rolling_resistance (0: left to the process noise)", low=0.0, high=5.0),
    Param("measured_level_drift", -1.0, "with a bias state and a measured level (`[plate] level_sigma_deg` > 0): "
          "the bias drifts at most this fast and starts from that uncertainty, since the safety stage cancels "
          "the measured level already (-1: the rig's measured level is ignored)",
          low=-1.0, high=10.0, unit="m/s^2"),
    Param("latency_extra_ms", 0.0, "predict this much beyond the camera's latency (an allowance for an unknown "
          "transport delay; not added to a latency given explicitly)", low=-50.0, high=100.0, unit="ms"),
)

# Below this speed a ball may sit in rolling resistance's static zone, where the resistance
# balances whatever drives it instead of opposing the motion: no drag is modelled there.
ROLLING_MIN_SPEED = 0.005  # m/s
# The drag's direction follows the velocity: the motion is integrated in sub-steps this long.
ROLLING_SUBSTEP = 0.004  # s


class KalmanEstimator(Estimator):
    """Ball position/velocity per axis, driven by the commanded tilt.

    ``update(t, meas, tilt)``: ``t`` is the capture time (s) of ``meas``, a
    plate-frame ``(x, y)`` in metres or None for a dropout; ``tilt`` is the
    last tilt the controller commanded (the one in force since then). The
    returned :class:`BallState` is the state at ``t + latency_s``, the moment
    the command computed from it takes effect. ``latency_s`` defaults to the
    camera's latency (``latency_frames`` frame periods); pass camera +
    transport + actuator dead time when known.
    """

    params = ESTIMATOR_PARAMS

    def __init__(self, rig: RigConfig, dt: float, latency_s: float | None = None, **values: Any):
        if not (dt > 0 and math.isfinite(dt)):
            raise ControllerError(f"estimator: control period must be positive, got {dt}")
        known = {p.name: p for p in self.params}
        for key in values:
            if key not in known:
                raise ControllerError(
                    f"estimator: unknown parameter '{key}' (known: {', '.join(known)})")
        self.p = {p.name: p.check(values.get(p.name, p.default)) for p in self.params}
        self.rig = rig
        self.dt = float(dt)
        self._apply_measured_level()
        if latency_s is None:
            latency_s = rig.camera.latency_s
            if self.p["latency_extra_ms"]:
                latency_s = max(0.0, latency_s + self.p["latency_extra_ms"] / 1000.0)
        if not (latency_s >= 0 and math.isfinite(latency_s)):
            raise ControllerError(f"estimator: latency must be >= 0 s, got {latency_s}")
        self.latency_s = float(latency_s)
        noise_mm = self.p["meas_noise_mm"]
        sigma = default_meas_noise(rig) if noise_mm < 0 else noise_mm / 1000.0
        self.r = max(sigma, 1e-5) ** 2
        # White-acceleration spectral density: process_accel is the 1-sigma per control period.
        self.q = self.p["process_accel"] ** 2 * self.dt
        self.qb = self.p["bias_accel"] ** 2  # random-walk density of the bias
        self.with_bias = self.qb > 0
        self.bias_filter = None
        if self.with_bias and self.p["bias_process_accel"] > 0:
            # the bias is learnt by a filter of its own noise; this one takes it as known
            inner = {**self.p, "process_accel": self.p["bias_process_accel"], "bias_process_accel": 0.0}
            self.bias_filter = KalmanEstimator(rig, dt, latency_s, **inner)
            self.with_bias = False
            self.qb = 0.0
        # deceleration (m/s^2) of a rolling ball: resistance mu times the normal force, through the inertia
        self.drag = self.p["rolling_drag"] * rig.ball.rolling_resistance * rig.ball.accel_gain * G
        self.reset()

    def _apply_measured_level(self) -> None:
        """A level the rig file measured is cancelled before the ball feels it: only what is left is learnt,
        from that measurement's uncertainty and at ``measured_level_drift``, not from the unmeasured prior."""
        sigma = self.rig.plate.level_sigma_deg
        drift = self.p["measured_level_drift"]
        if drift >= 0 and sigma > 0 and self.p["bias_accel"] > 0:
            self.p["bias_accel"] = min(self.p["bias_accel"], drift)
            self.p["init_bias"] = self.rig.ball.accel_gain * G * math.sin(math.radians(sigma))

    # -- state ---------------------------------------------------------------
    def reset(self) -> None:
        """Forget the ball: the next sighting re-initialises the filter."""
        self.initialized = False
        self.t = None  # time the filter state refers to (a capture time)
        self.px = self.py = self.vx = self.vy = 0.0
        self.bx = self.by = 0.0  # unexplained acceleration (the bias state)
        # upper triangle of the shared 3x3 covariance of (position, velocity, bias)
        self.P = [0.0] * 6  # pp, pv, pb, vv, vb, bb
        self.inputs: deque[tuple[float, float, float]] = deque()  # (t_start, ax, ay)
        self.last_seen = None
        self.rejects = 0  # consecutive gated-out sightings
        self.rejected: list[tuple[float, float, float]] = []  # their (t, x, y), for a re-lock
        self.total_rejects = 0
        self.last_d2 = 0.0
        self.last_event = "none"  # "init", "update", "reject", "relock", "coast", "lost"
        if self.bias_filter is not None:
            self.bias_filter.reset()

    # -- model ---------------------------------------------------------------
    def _accel_at(self, t: float) -> tuple[int, float, float]:
        """Index and acceleration of the input segment in force at time t."""
        idx = -1
        for i, (ts, _, _) in enumerate(self.inputs):
            if ts <= t:
                idx = i
            else:
                break
        if idx < 0:
            return -1, 0.0, 0.0
        _, ax, ay = self.inputs[idx]
        return idx, ax, ay

    def _propagate_mean(self, px, py, vx, vy, t0: float, t1: float):
        """Motion over the piecewise-constant input history plus the bias: exact constant acceleration,
        or in sub-steps with the rolling drag when that is modelled."""
        t = t0
        inputs = self.inputs
        n = len(inputs)
        bx, by = self.bx, self.by
        idx, ax, ay = self._accel_at(t0)
        ax, ay = ax + bx, ay + by
        while t < t1:
            nxt = inputs[idx + 1][0] if idx + 1 < n else math.inf
            seg_end = min(t1, nxt)
            if seg_end > t:
                px, py, vx, vy = self._roll(px, py, vx, vy, ax, ay, seg_end - t)
            t = seg_end
            if seg_end == nxt:
                idx += 1
                _, ax, ay = inputs[idx]
                ax, ay = ax + bx, ay + by
        return px, py, vx, vy

    def _roll(self, px, py, vx, vy, ax, ay, span: float):
        """Motion over ``span`` seconds under (ax, ay), plus the rolling drag against the velocity
        when it is modelled (then in sub-steps, since its direction follows the velocity)."""
        drag = self.drag
        n = max(1, math.ceil(span / ROLLING_SUBSTEP - 1e-9)) if drag > 0.0 else 1
        h = span / n
        for _ in range(n):
            dx = dy = 0.0
            if drag > 0.0 and (speed := math.hypot(vx, vy)) > ROLLING_MIN_SPEED:
                dx, dy = -drag * vx / speed, -drag * vy / speed
            px += vx * h + 0.5 * (ax + dx) * h * h
            py += vy * h + 0.5 * (ay + dy) * h * h
            vx += (ax + dx) * h
            vy += (ay + dy) * h
        return px, py, vx, vy

    def _propagate_cov(self, h: float) -> None:
        if h <= 0:
            return
        a, b, c, d, e, f = self.P
        g = 0.5 * h * h
        # F P F^T with F = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]] ...
        r00, r01, r02 = a + h * b + g * c, b + h * d + g * e, c + h * e + g * f
        r11, r12 = d + h * e, e + h * f
        a2, b2, c2 = r00 + h * r01 + g * r02, r01 + h * r02, r02
        d2, e2 = r11 + h * r12, r12
        # ... plus the continuous white-acceleration noise and the bias's random walk
        q, qb = self.q, self.qb
        h2, h3 = h * h, h * h * h
        a2 += q * h3 / 3.0 + qb * h3 * h2 / 20.0
        b2 += q * h2 / 2.0 + qb * h2 * h2 / 8.0
        c2 += qb * h3 / 6.0
        d2 += q * h + qb * h3 / 3.0
        e2 += qb * h2 / 2.0
        self.P = [a2, b2, c2, d2, e2, f + qb * h]

    def _prune_inputs(self) -> None:
        # Keep the segment in force at the filter time and everything after it.
        while len(self.inputs) > 1 and self.inputs[1][0] <= self.t:
            self.inputs.popleft()

    # -- public --------------------------------------------------------------
    def update(self, t: float, meas: tuple[float, float] | None, tilt: TiltCommand | None) -> BallState:
        if self.bias_filter is not None:
            self.bias_filter.update(t, meas, tilt)
            self.bx, self.by = self.bias_filter.bx, self.bias_filter.by
        t = float(t)
        if self.t is not None and t < self.t:
            t = self.t  # a clock that steps back: treat as simultaneous
        if self.t is not None:
            # The last command took effect one latency after the previous capture.
            start = self.t + self.latency_s
            if self.inputs and start < self.inputs[-1][0]:
                start = self.inputs[-1][0]
            ax, ay = ball_acceleration(self.rig, tilt)
            self.inputs.append((start, ax, ay))

        if meas is not None and not all(math.isfinite(float(v)) for v in meas):
            meas = None  # a NaN from upstream is a dropout, not a state

        if not self.initialized:
            if meas is None:
                self.t = t
                self._prune_inputs()
                self.last_event = "none"
                return BallState(0.0, 0.0, 0.0, 0.0, valid=False)
            self._init_at(t, meas)
            self.last_event = "init"
            return self._predicted_state()

        # Time update from the previous capture to this one.
        h = t - self.t
        self.px, self.py, self.vx, self.vy = self._propagate_mean(
            self.px, self.py, self.vx, self.vy, self.t, t)
        self._propagate_cov(h)
        self.t = t
        self._prune_inputs()

        if meas is None:
            if t - self.last_seen > self.p["coast_limit_s"]:
                self.last_event = "lost"
                s = self._predicted_state()
                return dataclasses.replace(s, valid=False)
            self.last_event = "coast"
            return self._predicted_state()

        mx, my = float(meas[0]), float(meas[1])
        a, b, c, d, e, f = self.P
        s_cov = a + self.r
        ix, iy = mx - self.px, my - self.py
        d2 = (ix * ix + iy * iy) / s_cov
        self.last_d2 = d2
        if d2 > self.p["gate"]:
            self.rejects += 1
            self.total_rejects += 1
            self.rejected.append((t, mx, my))
            if self.rejects >= self.p["max_rejects"]:
                # Consistently elsewhere: the ball really moved (a push, a hand). Re-lock on
                # the rejected sightings, velocity included, instead of starting from rest.
                self._relock(self.rejected)
                self.last_event = "relock"
                return self._predicted_state()
            self.last_event = "reject"
            coasting_too_long = t - self.last_seen > self.p["coast_limit_s"]
            s = self._predicted_state()
            return dataclasses.replace(s, valid=not coasting_too_long)

        k_p, k_v, k_b = a / s_cov, b / s_cov, c / s_cov
        self.px += k_p * ix
        self.py += k_p * iy
        self.vx += k_v * ix
        self.vy += k_v * iy
        self.bx += k_b * ix
        self.by += k_b * iy
        # P - K H P with H = [1, 0, 0]: row i loses K_i times row 0 (symmetric, scalar innovation)
        self.P = [a - k_p * a, b - k_p * b, c - k_p * c, d - k_v * b, e - k_v * c, f - k_b * c]
        self.rejects = 0
        self.rejected.clear()
        self.last_seen = t
        self.last_event = "update"
        return self._predicted_state()

    def _init_at(self, t: float, meas) -> None:
        self.px, self.py = float(meas[0]), float(meas[1])
        self.vx = self.vy = 0.0
        # the bias belongs to the plate, not the ball: a re-acquired ball keeps its estimate
        bb = self.P[5] if self.initialized else (self.p["init_bias"] ** 2 if self.with_bias else 0.0)
        self.P = [self.r, 0.0, 0.0, self.p["init_speed"] ** 2, 0.0, bb]
        self.t = t
        self.last_seen = t
        self.rejects = 0
        self.rejected = []
        self.initialized = True
        self._prune_inputs()

    def _relock(self, points: list[tuple[float, float, float]]) -> None:
        """Restart on a run of sightings: position and velocity from a least-squares line."""
        t_end, x_end, y_end = points[-1]
        ts = [p[0] for p in points]
        span = ts[-1] - ts[0]
        if len(points) < 2 or span <= 0:
            self._init_at(t_end, (x_end, y_end))
            return
        n = len(points)
        tm = sum(ts) / n
        xm = sum(p[1] for p in points) / n
        ym = sum(p[2] for p in points) / n
        stt = sum((ti - tm) ** 2 for ti in ts)
        vx = sum((p[0] - tm) * (p[1] - xm) for p in points) / stt
        vy = sum((p[0] - tm) * (p[2] - ym) for p in points) / stt
        self._init_at(t_end, (xm + vx * (t_end - tm), ym + vy * (t_end - tm)))
        self.vx, self.vy = vx, vy
        # variances of a fitted line's end point and slope
        var_v = self.r / stt
        var_p = self.r * (1.0 / n + (t_end - tm) ** 2 / stt)
        self.P = [var_p, var_v * (t_end - tm), 0.0, var_v + self.q * span, 0.0, self.P[5]]

    def _predicted_state(self) -> BallState:
        """The filter state carried forward over the latency with the commands in force."""
        px, py, vx, vy = self._propagate_mean(
            self.px, self.py, self.vx, self.vy, self.t, self.t + self.latency_s)
        return BallState(px, py, vx, vy, valid=True, ax_bias=self.bx, ay_bias=self.by)

    @property
    def position_std(self) -> float:
        """1-sigma position uncertainty per axis (m) at the filter time."""
        return math.sqrt(max(self.P[0], 0.0))

    def describe(self) -> dict:
        return {"latency_s": self.latency_s, "meas_noise_m": math.sqrt(self.r), **self.p}
