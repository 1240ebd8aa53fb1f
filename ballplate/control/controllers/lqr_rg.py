"""``lqr-rg``: a stiff LQR behind a reference governor.

Why: a linear controller must be soft enough that the largest setpoint change
it will see does not saturate the tilt, its rate or its acceleration (a
saturated integrator chain overshoots or limit-cycles), so the plain ``lqr``
is a compromise: slow on big steps, weak against pushes and rolling
resistance. A reference governor (Gilbert and Kolmanovsky) removes the
compromise: the LQR can be stiff because it never sees a big step. Each
period the governor moves the reference it hands the LQR from where it is
toward the real target by the largest fraction ``kappa`` in [0, 1] for which
the predicted unsaturated closed-loop response (over a horizon, from the
current state) keeps tilt, tilt rate and tilt acceleration inside the rig's
limits. The prediction is linear in ``kappa``, so finding it is a ratio test
over precomputed response rows: microseconds per frame.

The governor works on an offset added to the user's reference, so it serves
setpoints and moving patterns alike: on first sight of the ball the offset
puts the governed reference on the ball, and the governor walks it home.
When the state is already outside what the limits allow (a push, a pattern
that starts while the ball is at rest), the offset is re-anchored where the
predicted demand is least (a one-dimensional convex search), so the stiff
LQR is never asked for the impossible and never winds up. After a push (a
re-anchor with the ball slipping fast against the reference) the walk home
may use more of the limits than a setpoint change: getting back soon matters
more there than a step's freedom from overshoot on a slower rig.

How much of each limit a setpoint change may use follows what the rig file knows
about itself (:mod:`ballplate.control.model_error`): ``rg_margin`` is the margin of
an unidentified file, and a file whose level, latency and ball were identified to
small sigmas leaves less room for model error, never more than a drive the file
measured (``[stepper] drive_accel_steps_s2``) can give (docs/reference/robust-design.md).
"""

from __future__ import annotations

import math

import numpy as np

from ballplate.control.base import Param
from ballplate.control.controllers.lqr import LQR, LQR_ESTIMATOR, LQR_PARAMS
from ballplate.control.model_error import bandwidth, drive_margin, margin_for, model_error, unknown_model_error
from ballplate.core.types import BallState, Reference, TiltCommand

# Tuned to hold on real rigs, not only on the config's: `ballplate design --tune --controller lqr-rg
# --nominal --seeds 20 --plants 40 --spec-nominal-s 1.2 --budget 100 --jobs 2 --vary pos_mm,vel_mm_s,
# accel_frac,rg_margin,int_mm_s,stiction_ff,delay_s,hold_band_mm,hold_softness,bias_accel,init_bias,
# bias_band_mm` (started from bias_accel 0.03, init_bias 0.13, bias_band_mm 10, hold_band_mm 7,
# hold_softness 1.9, delay_s 0.05, stiction_ff 0.5): scored on noise seeds 0-19 of the default plant
# (worst against 1.2 s) and on random plants 1000-1039 (`TUNING_SEEDS`: median, p90 and worst against
# 1.5, 2.0 and 3.0 s). The benchmark's held-out plants (10000 up) were never run while tuning.
# What each part does: the bias state cancels a plate off level (within 8.6 mm of the reference, where
# a transient's model error cannot pass for one), the modelled 2-period actuator lag keeps latency and
# slow steppers from ringing, and the softer holding design near the reference stops camera noise from
# walking the ball out of the 2 mm band; it is for a ball held at rest only (the LQR's
# `hold_on_moving_ref` 0: a circle is tracked with the stiff design). `rolling_drag` 1: the estimator
# models the rig's rolling resistance, so the drag on a rolling ball is not learnt as a level error.
# `bias_process_accel` 0.4 with `bias_accel` 0.01: the level error is learnt by a second filter that trusts
# the model more than the estimator's own 0.6 m/s^2, which stays for a resting ball's sake.
# `rg_walk_margin` 0.5: after a push's re-anchor the governed reference is walked home at half of each
# limit instead of rg_margin's 0.38; a step is untouched (its re-anchors, a resting ball or a noisy first
# velocity, are slower than `rg_push_speed_mm_s` relative to the reference). The figures each of these
# gave when it was chosen are in CHANGELOG.md.
_OVERRIDES = {"pos_mm": 5.473, "vel_mm_s": 38.11, "accel_frac": 0.3395, "int_mm_s": 27.91,
              "stiction_ff": 1.02, "stiction_band_mm": 2.115, "delay_s": 0.02775, "hold_band_mm": 19.52,
              "hold_softness": 2.078, "bias_band_mm": 8.633}
# The estimator's side of the same tuning, by the estimator's names (the bias drift, its prior, the
# modelled rolling resistance and the bias's own filter).
_ESTIMATOR_OVERRIDES = {"bias_accel": 0.01, "init_bias": 0.08717, "rolling_drag": 1.0, "bias_process_accel": 0.4}


def _with_defaults(params, overrides):
    out = []
    for p in params:
        if p.name in overrides:
            p = Param(p.name, overrides[p.name], p.help, p.low, p.high, p.unit)
        out.append(p)
    return tuple(out)


class LQRGovernor(LQR):
    name = "lqr-rg"
    description = "stiff LQR + reference governor: setpoint changes admitted as fast as the limits allow"
    params = _with_defaults(LQR_PARAMS, _OVERRIDES) + (
        Param("rg_margin", 0.383, "fraction of each limit the governor's prediction may use on an unidentified "
              "rig (an identified one gets more: docs/reference/robust-design.md)", 0.05, 1.0),
        Param("rg_horizon_s", 2.5, "prediction horizon of the governor", 0.1, 20.0, "s"),
        Param("rg_recover_margin", 0.95, "fraction of each limit a re-anchored recovery (a push) may use",
              0.05, 1.0),
        Param("rg_reanchor", 4.0, "re-anchor when the predicted demand exceeds the limits this many times",
              1.0, 100.0),
        Param("rg_walk_margin", 0.5, "fraction of each limit the walk home after a push may use "
              "(0: rg_margin, as for a setpoint change)", 0.0, 1.0),
        Param("rg_push_speed_mm_s", 200.0, "a re-anchor with the ball this fast relative to the reference "
              "is a push (slower: a step or pattern started on a resting ball)", 0.0, 1e4, "mm/s"),
        Param("rg_step_margin", 0.0, "hold the governor's margin for a setpoint change at this fraction of each "
              "limit (0: the one the rig file's sigmas and drive give), to measure what the rule buys", 0.0, 1.0),
    )
    estimator_params = {**LQR_ESTIMATOR, **_ESTIMATOR_OVERRIDES}
    tunable = ("pos_mm", "vel_mm_s", "accel_frac", "int_mm_s", "rg_margin")

    def design(self) -> None:
        super().design()
        idx = self.idx
        n = len(self.K)
        closed = self.A - self.B @ self.K[None, :]
        steps = max(2, int(round(self.p["rg_horizon_s"] / self.dt)))
        rows = []
        sel_c = np.zeros(n)
        sel_c[idx["c"]] = 1.0
        sel_cd = np.zeros(n)
        sel_cd[idx["cd"]] = 1.0
        power = np.eye(n)
        for _ in range(steps):
            rows.append(sel_c @ power)
            rows.append(sel_cd @ power)
            rows.append(-self.K @ power)
            power = closed @ power
        self.rg_rows = np.array(rows)  # (3 H, n): outputs over the horizon per unit of each state
        self.rg_shift = -self.rg_rows[:, idx["p"]]  # effect of moving the reference by +1 m
        # the governor's margin follows how well the rig file knows its level, latency and ball
        w_c = bandwidth(np.linalg.eigvals(closed), self.dt)
        self.model_error = model_error(self.rig, w_c, self.tilt_max)
        unknown = unknown_model_error(self.rig, w_c, self.tilt_max)
        # ... and, where the file measured its drive, what that drive gives
        self.step_margin = drive_margin(margin_for(self.p["rg_margin"], self.model_error, unknown),
                                        self.p["rg_margin"], self.rig, unknown, self.p["accel_margin"])
        if self.p["rg_step_margin"] > 0:
            self.step_margin = self.p["rg_step_margin"]

    def reset(self) -> None:
        super().reset()
        self.offset: list[float] | None = None  # governed reference minus the real one (x, y), m
        self.last_kappa = 1.0
        self.reanchors = 0
        self.out_count = 0
        self.recovering = False  # walking home from a push's re-anchor (at rg_walk_margin)

    @staticmethod
    def _kappa(a: np.ndarray, d: np.ndarray, lim: np.ndarray) -> float:
        """Largest kappa in [0, 1] with |a + kappa d| <= lim row by row (0 if a row is out already)."""
        kappa = 1.0
        up = d > 1e-15
        if np.any(up):
            kappa = min(kappa, float(np.min((lim[up] - a[up]) / d[up])))
        down = d < -1e-15
        if np.any(down):
            kappa = min(kappa, float(np.min((lim[down] + a[down]) / -d[down])))
        return max(0.0, kappa)

    @staticmethod
    def _reanchor_shift(a: np.ndarray, b: np.ndarray, lim: np.ndarray, span: float) -> float:
        """The smallest shift s that brings max |a + s b| / lim down to 1 (or as low as it goes).

        The worst ratio is convex in s: golden-section search for its minimum,
        then bisection between 0 and that minimum for the first admissible shift.
        """
        def worst(s: float) -> float:
            return float(np.max(np.abs(a + s * b) / lim))

        lo, hi = -span, span
        g = 0.5 * (math.sqrt(5.0) - 1.0)
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        f1, f2 = worst(x1), worst(x2)
        for _ in range(30):
            if f1 < f2:
                hi, x2, f2 = x2, x1, f1
                x1 = hi - g * (hi - lo)
                f1 = worst(x1)
            else:
                lo, x1, f1 = x1, x2, f2
                x2 = lo + g * (hi - lo)
                f2 = worst(x2)
        best = 0.5 * (lo + hi)
        goal = max(1.0, worst(best))
        t_lo, t_hi = 0.0, 1.0  # worst(t * best) falls monotonically from t = 0 to 1
        for _ in range(20):
            mid = 0.5 * (t_lo + t_hi)
            if worst(mid * best) <= goal * (1.0 + 1e-6):
                t_hi = mid
            else:
                t_lo = mid
        return t_hi * best

    def reference_offset(self, state: BallState, ref: Reference, acc, jerk, snap) -> tuple[float, float]:
        pos = (state.x, state.y)
        vel = (state.vx, state.vy)
        rp = (ref.x, ref.y)
        rv = (ref.vx, ref.vy)
        if self.offset is None:
            # First sight: start the governed reference on the ball; it is then walked home.
            self.offset = [pos[0] - rp[0], pos[1] - rp[1]]
            self.recovering = False
        margin = self.step_margin
        if self.recovering and self.p["rg_walk_margin"] > 0:
            margin = self.p["rg_walk_margin"]

        # the reference's own motion uses part of each limit
        per_axis = []
        for i in range(2):
            spare = np.array([max(self.c_max - abs(acc[i]), 0.05 * self.c_max),
                              max(self.cd_max - abs(jerk[i]), 0.05 * self.cd_max),
                              max(self.w_max - abs(snap[i]), 0.05 * self.w_max)]) * margin
            lim = np.tile(spare, len(self.rg_rows) // 3)
            e = self.error_state(i, pos[i], vel[i], rp[i] + self.offset[i], rv[i], acc[i], jerk[i])
            a = self.rg_rows @ e
            per_axis.append((a, lim))
        # Inadmissible already (a push, a reference that started while the ball was at rest):
        # re-anchor the governed reference where the predicted demand is least, then walk it home.
        # A single noisy velocity estimate (right after the first sighting, say) is not
        # a push: only a demand that stays out for a few periods re-anchors.
        demand = [np.max(np.abs(a) / lim) for a, lim in per_axis]
        out = any(d > self.p["rg_reanchor"] for d in demand)
        self.out_count = self.out_count + 1 if out else 0
        shifted = False
        for i, (a, lim) in enumerate(per_axis):
            if self.out_count >= 3 and demand[i] > self.p["rg_reanchor"]:
                lim_r = lim * (self.p["rg_recover_margin"] / margin)
                s = self._reanchor_shift(a, self.rg_shift, lim_r, span=self.rig.geometry.plate_radius)
                self.offset[i] += s
                per_axis[i] = (a + s * self.rg_shift, lim)
                self.reanchors += 1
                shifted = True
        # Standard governor step: one kappa for both axes keeps a diagonal move on its line.
        kappa = 1.0
        for i, (a, lim) in enumerate(per_axis):
            move = -self.offset[i]
            if move != 0.0:
                kappa = min(kappa, self._kappa(a, self.rg_shift * move, lim))
        self.last_kappa = kappa
        for i in range(2):
            self.offset[i] *= (1.0 - kappa)
        # After a push the ball is far from where the user wants it: walk the governed reference home
        # with more of the limits than a setpoint change gets (rg_margin keeps a step from overshooting
        # on a rig slower than its config; a push recovery is about getting back at all, soon).
        if shifted and math.hypot(vel[0] - rv[0], vel[1] - rv[1]) * 1000.0 > self.p["rg_push_speed_mm_s"]:
            self.recovering = True
        elif self.recovering and math.hypot(*self.offset) < 1e-3:
            self.recovering = False
        return self.offset[0], self.offset[1]

    def describe(self) -> dict:
        return {**super().describe(), "step_margin": self.step_margin, "model_error": self.model_error.total}

    def update(self, t: float, state: BallState, ref: Reference) -> TiltCommand:
        if not state.valid:
            self.offset = None  # re-anchor on the ball when it is seen again
        return super().update(t, state, ref)


CONTROLLERS = [LQRGovernor]
