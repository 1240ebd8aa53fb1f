"""``pid``: a PID done properly, in SI units, per plate axis.

Acts on the estimator's state: the derivative is on the measurement (the
filtered velocity estimate, plus an optional first-order filter), with
setpoint weighting on P and D, back-calculation anti-windup, and output and
rate limits. The output is a desired ball acceleration, turned into a tilt by
the exact inverse of the rolling-ball model (:func:`accel_to_tilt`).
"""

from __future__ import annotations

import math

from ballplate.control.base import Controller, Param, accel_to_tilt, clip_tilt
from ballplate.core.types import BallState, Reference, TiltCommand


class PID(Controller):
    name = "pid"
    description = "PID on estimated state: D on measurement, setpoint weights, anti-windup, limits"
    params = (
        Param("kp", 7.0, "proportional gain, (m/s^2) per m", 0.0, 1e3),
        Param("ki", 2.0, "integral gain, (m/s^2) per m s", 0.0, 1e3),
        Param("kd", 4.0, "derivative gain, (m/s^2) per m/s", 0.0, 1e3),
        Param("b", 1.0, "setpoint weight on P", 0.0, 1.0),
        Param("c", 1.0, "setpoint weight on D (reference velocity)", 0.0, 1.0),
        Param("tau_d", 0.0, "extra derivative filter time constant, s", 0.0, 1.0),
        Param("max_tilt_deg", 0.0, "output limit, deg (0 = the rig's loop.max_tilt_deg)", 0.0, 40.0),
        Param("max_rate_deg_s", 0.0, "tilt rate limit, deg/s (0 = the rig's loop limit)", 0.0, 5000.0),
        Param("kaw", 1.0, "anti-windup back-calculation gain, 1/s per kd-normalised unit", 0.0, 100.0),
        Param("feedforward", 1.0, "reference acceleration feed-forward weight", 0.0, 1.0),
        Param("i_zone_mm", 10.0, "integrate only within this distance of the reference, mm (0 = always)",
              0.0, 1000.0),
    )

    def reset(self) -> None:
        self.integral = [0.0, 0.0]
        self.dfilt = [0.0, 0.0]
        self.last = TiltCommand(0.0, 0.0)

    def update(self, t: float, state: BallState, ref: Reference) -> TiltCommand:
        p, dt = self.p, self.dt
        if not state.valid:
            return self.last
        max_tilt = math.radians(p["max_tilt_deg"]) if p["max_tilt_deg"] > 0 else self.max_tilt
        rate = math.radians(p["max_rate_deg_s"] or self.rig.loop.max_tilt_rate_deg_s)
        accel = []
        pos = (state.x, state.y)
        vel = (state.vx, state.vy)
        rpos = (ref.x, ref.y)
        rvel = (ref.vx, ref.vy)
        racc = (ref.ax, ref.ay)
        for i in range(2):
            d_err = p["c"] * rvel[i] - vel[i]
            if p["tau_d"] > 0:
                alpha = dt / (p["tau_d"] + dt)
                self.dfilt[i] += alpha * (d_err - self.dfilt[i])
                d_err = self.dfilt[i]
            a = (p["kp"] * (p["b"] * rpos[i] - pos[i]) + p["ki"] * self.integral[i]
                 + p["kd"] * d_err + p["feedforward"] * racc[i])
            accel.append(a)
        cmd = accel_to_tilt(accel[0], accel[1], self.rig)
        limited = clip_tilt(cmd, max_tilt)
        # rate limit toward the new command
        step = rate * dt
        roll = self.last.roll + max(-step, min(step, limited.roll - self.last.roll))
        pitch = self.last.pitch + max(-step, min(step, limited.pitch - self.last.pitch))
        out = TiltCommand(roll, pitch)
        # back-calculation: bleed the integrator by what the limits removed
        kg = self.rig.ball.accel_gain * 9.81
        sat_err = ((math.sin(out.pitch) - math.sin(cmd.pitch)) * kg,
                   -(math.sin(out.roll) - math.sin(cmd.roll)) * kg)
        zone = p["i_zone_mm"] / 1000.0
        near = zone <= 0 or math.hypot(rpos[0] - pos[0], rpos[1] - pos[1]) < zone
        for i in range(2):
            e = rpos[i] - pos[i] if near else 0.0
            self.integral[i] += dt * (e + (p["kaw"] * sat_err[i] / p["ki"] if p["ki"] > 0 else 0.0))
        self.last = out
        return out


CONTROLLERS = [PID]
