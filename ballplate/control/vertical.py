"""The ball's height and vertical speed: resting on the plate, or in flight between impacts.

Why a mode switch rather than one linear filter: on the plate the ball's height is not a free
state (it is the plate's surface under the ball), in the air it follows gravity alone, and an
impact reverses its speed in an instant. A filter that knows which of the three holds can take a
camera whose height is coarse (one pixel of a Pixy2 block's width is about 15 mm of height) and
still follow a hop: between impacts the ballistic model carries the estimate, and each landing
measures the hop that ended from the two impact times alone (on a still plate the take-off speed
is ``g T / 2`` and the apex ``g T^2 / 8``), which is also what the restitution is learnt from.

Heights are world-vertical (base frame z, m). The plate's surface under the ball and its vertical
speed there come from the commanded pose (the loop knows them; ``plate_z``, ``plate_vz``), so the
filter never needs to see the plate. As in the 2-D filter, the state handed out is the one at
``t + latency_s``, when a command computed from it takes effect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from ballplate.control.hop_fit import fit_impact
from ballplate.core.config import G
from ballplate.core.errors import ControllerError


REFERENCE_HOP_S = 0.2  # a hop this long counts as much as the prior (prior_weight 1)


class BallMode(str, Enum):
    """Where the ball is: on the plate, in the air, or landing in this frame."""

    ROLLING = "rolling"
    FLIGHT = "flight"
    IMPACT = "impact"


@dataclass(frozen=True)
class VerticalState:
    """The vertical channel at one instant.

    ``height`` is the ball's bottom above the plate's surface under it (0 on the plate), ``vz``
    its vertical speed in the world frame, ``apex`` the highest point of the current hop above
    the plate's height at its take-off (0 on the plate), ``restitution`` the estimate learnt from
    the hops so far (the prior until the first hop is complete).
    """

    height: float
    vz: float
    mode: BallMode
    apex: float = 0.0
    restitution: float = 0.0
    impacts: int = 0
    valid: bool = True


@dataclass(frozen=True)
class Impact:
    """One landing: when, where the plate was, and the speeds relative to the plate."""

    t: float
    plate_z: float
    plate_vz: float
    approach: float  # ball speed relative to the plate just before, m/s (negative: closing)
    rebound: float  # relative speed just after, m/s (positive: leaving; 0: it stayed)


def first_contact(gap: float, closing: float, span: float) -> float | None:
    """The first time in (0, span] at which ``gap + closing t - g t^2 / 2`` reaches zero.

    ``gap`` is the ball's height over the plate and ``closing`` their relative vertical speed at
    the start; the plate moves at constant speed over the span (the pose is commanded at the
    frame rate). Exact for a ball under gravity alone, so a landing is found where it happens
    inside a frame, not as a penetration at the frame's end.
    """
    if gap <= 0.0:
        return 0.0 if closing <= 0.0 else None
    # g/2 t^2 - closing t - gap = 0: the positive root (gap > 0 makes exactly one positive)
    disc = closing * closing + 2.0 * G * gap
    t = (closing + math.sqrt(disc)) / G
    return t if t <= span else None


REBOUND_SIGMA = 0.05  # the rebound speed's uncertainty at an impact, a fraction of the approach
TAKEOFF_WINDOW = 10  # resting sightings the take-off fit looks back over (1/6 s at 60 fps)
TAKEOFF_STEPS = 4  # take-off times tried between two sightings
TAKEOFF_LR = 9.0  # the fit must explain this many noise variances more than the resting ball does
REFIT_SPAN_S = 0.03  # an impact is re-timed within this of where the filter put it (first refit)
RETIME_SPAN_S = 0.01  # and within this of its last re-timing after that
PLATE_SPEED_SIGMA = 0.1  # the commanded plate's speed at an impact against the drive's (m/s, 1 sigma)
OFFSET_PRIOR_IMPACTS = 2.0  # the sightings' learnt offset starts at 0, worth this many impacts' fits


@dataclass(frozen=True)
class TakeoffFit:
    """A hop fitted to the sightings of a ball thought to be resting: its state at the last one."""

    z: float  # world height of the ball's bottom at the last sighting, m
    vz: float  # world vertical speed there, m/s
    z_var: float
    speed_sigma: float
    takeoff_z: float  # the plate's height where it left
    apex: float  # the hop's highest point over ``takeoff_z``, m


def _ballistic_speed(samples, tau: float, z0: float) -> tuple[float, float, float] | None:
    """(speed, residual, sum d^2) of a flight leaving ``z0`` at ``tau``, least squares over the
    sightings after it (the ones before are the resting ball's, residual ``height^2``)."""
    sdd = sdz = 0.0
    rest = 0.0
    after = []
    for t, h, pz, _ in samples:
        if t <= tau:
            rest += h * h
        else:
            d = t - tau
            after.append((d, pz + h))
            sdd += d * d
            sdz += d * (pz + h - z0 + 0.5 * G * d * d)
    if len(after) < 2 or sdd <= 0.0:
        return None
    v = sdz / sdd
    res = rest + sum((z - (z0 + v * d - 0.5 * G * d * d)) ** 2 for d, z in after)
    return v, res, sdd


def _free_flight(samples) -> tuple[float, float, float, float, float, float] | None:
    """A flight through every sighting (the ball was in the air before the window: a drop), as
    (speed, residual, sum d^2, time, height, plate height) at the first sighting, by least squares;
    None when the parabola passes under the plate at a sighting (the ball left inside the window)."""
    t_first = samples[0][0]
    # z = a + b d - g d^2 / 2 with d = t - t_first: linear least squares in (a, b)
    n = len(samples)
    ds = [t - t_first for t, _, _, _ in samples]
    ys = [pz + h + 0.5 * G * d * d for d, (_, h, pz, _) in zip(ds, samples)]
    sd, sdd, sy, sdy = sum(ds), sum(d * d for d in ds), sum(ys), sum(d * y for d, y in zip(ds, ys))
    det = n * sdd - sd * sd
    if det <= 0.0:
        return None
    b = (n * sdy - sd * sy) / det
    a = (sy - b * sd) / n
    res = 0.0
    for d, (_, h, pz, _) in zip(ds, samples):
        z = a + b * d - 0.5 * G * d * d
        if z < pz:
            return None
        res += (pz + h - z) ** 2
    # the speed's variance is r / (sdd - sd^2 / n): carried as that "sum d^2"
    return b, res, sdd - sd * sd / n, t_first, a, samples[0][2]


def fit_takeoff(samples, r: float) -> TakeoffFit | None:
    """The ballistic hop that best explains the sightings ``(t, height, plate z, plate vz)``.

    Why a fit and not a threshold: a coarse camera's single sighting of a 30 mm hop is within
    four sigmas of the plate, but the hop's parabola over a few frames is not. Every take-off time
    between two sightings is tried (the ball rests before it, then flies from the plate's height
    there with a speed solved by least squares); the best one is kept when it explains the
    sightings better than the resting ball by ``TAKEOFF_LR`` variances (a likelihood-ratio test
    with Gaussian noise of variance ``r``). None when no hop does.
    """
    if len(samples) < 2:
        return None
    resting = sum(h * h for _, h, _, _ in samples)
    best = None
    for j in range(1, len(samples)):
        t_a, _, pz_a, pv_a = samples[j - 1]
        t_b, _, pz_b, pv_b = samples[j]
        for k in range(TAKEOFF_STEPS):
            frac = k / TAKEOFF_STEPS
            tau = t_a + frac * (t_b - t_a)
            z0 = pz_a + frac * (pz_b - pz_a)
            plate_v = pv_a + frac * (pv_b - pv_a)
            got = _ballistic_speed(samples, tau, z0)
            if got is None:
                continue
            v, res, sdd = got
            if v <= min(plate_v, 0.0):  # falling in the world and toward the plate: no take-off
                continue
            if best is None or res < best[1]:
                best = (v, res, sdd, tau, z0, z0)
    free = _free_flight(samples)
    if free is not None and (best is None or free[1] < best[1]):
        best = free
    if best is None:
        return None
    v, res, sdd, tau, z0, base = best
    if resting - res < TAKEOFF_LR * r:
        return None
    d = samples[-1][0] - tau
    z = z0 + v * d - 0.5 * G * d * d
    vz = v - G * d
    if z < samples[-1][2]:
        return None  # the fitted hop has already ended: nothing in the air to follow
    top = z + max(vz, 0.0) ** 2 / (2.0 * G)
    return TakeoffFit(z=z, vz=vz, z_var=r * max(d * d / sdd, 0.1), speed_sigma=math.sqrt(r / sdd) + 0.05,
                      takeoff_z=base, apex=top - base)


class VerticalEstimator:
    """A two-mode Kalman filter of the ball's height, with impacts and a learnt restitution.

    Parameters
    ----------
    meas_noise : float
        The height measurement's noise, 1 sigma (m): from the camera's size resolution.
    latency_s : float
        How far ahead of each capture time the state is handed out.
    restitution : float
        The prior coefficient of restitution, used until hops have measured it.
    rest_speed : float
        A rebound slower than this (m/s, relative to the plate) ends the bouncing: the ball
        rolls again (about 1 mm of hop at 0.14 m/s), so there is no endless micro-bouncing.
    process_accel : float
        Unmodelled vertical acceleration (air drag, spin), 1 sigma (m/s^2).
    leave_sigmas : float
        A resting ball is taken to have left the plate when two sightings in a row put it this
        many noise sigmas above it (and at least ``min_leave_height``).
    cusum_drift, cusum_sigmas : float
        The take-off test for a coarse camera: a one-sided CUSUM of the resting ball's heights
        less ``cusum_drift`` sigmas, crossing ``cusum_sigmas`` sigmas, starts a ballistic fit of
        the sightings (:func:`fit_takeoff`); a hop that rises less than ``leave_sigmas`` sigmas
        over several frames is seen by it where no single sighting stands out.
    hop_fit : bool
        Re-time each impact from the sightings on both sides of it and learn the sightings' height
        offset (:meth:`_refit`); off, the filter lands the ball where it predicted the impact.
    """

    def __init__(self, meas_noise: float, latency_s: float = 0.0, restitution: float = 0.8,
                 rest_speed: float = 0.14, process_accel: float = 1.0, leave_sigmas: float = 4.0,
                 min_leave_height: float = 0.004, prior_weight: float = 1.0, cusum_drift: float = 0.5,
                 cusum_sigmas: float = 3.0, hop_fit: bool = False):
        if not (meas_noise > 0 and math.isfinite(meas_noise)):
            raise ControllerError(f"vertical estimator: measurement noise must be positive, got {meas_noise}")
        if not (0.0 <= restitution < 1.0):
            raise ControllerError(f"vertical estimator: restitution {restitution} outside [0, 1)")
        if not (latency_s >= 0 and math.isfinite(latency_s)):
            raise ControllerError(f"vertical estimator: latency must be >= 0 s, got {latency_s}")
        self.r = meas_noise ** 2
        self.latency_s = float(latency_s)
        self.prior_restitution = float(restitution)
        self.rest_speed = float(rest_speed)
        self.q = process_accel ** 2
        self.leave_height = max(leave_sigmas * meas_noise, min_leave_height)
        self.prior_weight = float(prior_weight)
        self.min_leave_height = float(min_leave_height)
        self.cusum_drift = max(cusum_drift * meas_noise, 0.5 * min_leave_height)
        self.cusum_limit = max(cusum_sigmas * meas_noise, min_leave_height)
        self.hop_fit = bool(hop_fit)
        self.reset()

    def reset(self) -> None:
        """Forget the ball: the next sighting starts the filter again."""
        self.t: float | None = None
        self.mode = BallMode.ROLLING
        self.z = self.vz = 0.0
        self.pzz = self.pzv = self.pvv = 0.0
        self.plate_z = self.plate_vz = 0.0
        self.above = 0  # consecutive sightings above the leave height while resting
        self.cusum = 0.0  # the take-off test's statistic while resting (m)
        self.t_now: float | None = None  # the sighting's time, for the take-off test's window
        self.resting_seen: list[tuple[float, float, float, float]] = []  # (t, height, plate z, plate vz)
        self.last_height: float | None = None
        self.impacts: list[Impact] = []
        self.hop_restitutions: list[tuple[float, float]] = []  # (restitution, weight) of each timed hop
        self.takeoff_z = 0.0
        self.landed_this_frame = False
        self.t_span = 0.0  # the last update's time step
        self.flight_seen: list[tuple[float, float, float, float]] = []  # (t, ball z, plate z, plate vz) in the air
        self.learnt_at_landing = False  # the last landing added a hop's restitution (re-learnt when re-timed)
        self.retimed = False  # the last impact has been re-timed from its sightings
        self.offset_sum = 0.0  # the sum of each re-timed impact's last fitted sighting offset (m)
        self.offset_count = 0  # how many impacts it sums
        self.last_offset: float | None = None  # the current impact's, until the next landing

    # -- what was learnt -------------------------------------------------------
    @property
    def height_bias(self) -> float:
        """How high the sightings read the ball (m), learnt from where each impact's two parabolas meet
        over the plate (a camera whose size reads a pixel fraction large sees everything mm higher),
        shrunk toward 0 until a few impacts agree; taken off every sighting while the impact fit runs."""
        return self.offset_sum / (self.offset_count + OFFSET_PRIOR_IMPACTS)

    @property
    def restitution(self) -> float:
        """The prior, pulled toward the hops' own measurements as they come."""
        if not self.hop_restitutions:
            return self.prior_restitution
        total = self.prior_weight * self.prior_restitution + sum(w * e for e, w in self.hop_restitutions)
        return total / (self.prior_weight + sum(w for _, w in self.hop_restitutions))

    # -- the filter ------------------------------------------------------------
    def update(self, t: float, height: float | None, plate_z: float, plate_vz: float,
               plate_az: float | None = None) -> VerticalState:
        """Take the height seen at capture time ``t`` (m above the plate, or None) and the plate.

        A height below the plate (a coarse size's error) is taken as 0 by the filter and as it is
        by the impact fit, whose least squares a clipped error would bias upward near the plate.
        ``plate_z``/``plate_vz`` are the plate surface's height and vertical speed under the ball
        at ``t``; ``plate_az`` its vertical acceleration when the caller knows it (a plate that
        drops faster than gravity leaves the ball behind at once).
        """
        self.landed_this_frame = False
        raw = height  # the impact fit takes the sighting as it is; the filter never below the plate
        if height is not None:
            if self.hop_fit:
                height -= self.height_bias
            height = max(height, 0.0)
        if self.t is None:
            self._start(t, height, plate_z, plate_vz)
        else:
            if t < self.t:
                raise ControllerError(f"vertical estimator: time went back from {self.t} to {t}")
            self._predict_to(t, plate_z, plate_vz)
            self.t_now = t
            if self.mode is BallMode.ROLLING:
                self._watch_takeoff(height, plate_z, plate_vz, plate_az)
            elif height is not None:
                self._correct(plate_z + height, plate_z)
                self._refit(t, plate_z + raw, plate_z, plate_vz)
        self.t, self.plate_z, self.plate_vz = t, plate_z, plate_vz
        self.last_height = height
        return self._handed_out()

    def _start(self, t, height, plate_z, plate_vz) -> None:
        self.t = t
        if height is not None and height > self.leave_height:
            self._take_off(plate_z + height, plate_vz, speed_sigma=1.0)
        else:
            self._rest(plate_z, plate_vz)
            self.t_now = t
            self._watch_takeoff(height, plate_z, plate_vz, None)

    def _rest(self, plate_z: float, plate_vz: float) -> None:
        self.mode = BallMode.ROLLING
        self.z, self.vz = plate_z, plate_vz
        self.pzz = self.pzv = self.pvv = 0.0
        self.above = 0
        self.cusum = 0.0
        self.resting_seen = []
        self.flight_seen = []

    def _take_off(self, z: float, vz: float, speed_sigma: float) -> None:
        self.mode = BallMode.FLIGHT
        self.z, self.vz = z, vz
        self.pzz, self.pzv, self.pvv = self.r, 0.0, speed_sigma ** 2
        self.takeoff_z = self.plate_z
        self.above = 0
        self.cusum = 0.0
        self.resting_seen = []
        self.flight_seen = []

    def _watch_takeoff(self, height, plate_z, plate_vz, plate_az) -> None:
        """A resting ball leaves when the plate falls away faster than gravity, or when seen above it."""
        if plate_az is not None and plate_az < -G:
            self.takeoff_z = plate_z
            self._take_off(plate_z, plate_vz, speed_sigma=0.05)
            return
        if height is not None and height > self.leave_height:
            self.above += 1
            if self.above >= 2:
                dt = max(self.t_span, 1e-6)
                rise = (height - (self.last_height or 0.0)) / dt
                self._take_off(plate_z + height, plate_vz + rise, speed_sigma=max(abs(rise), 0.5))
                return
        else:
            self.above = 0
        self.z, self.vz = plate_z, plate_vz
        if height is None:
            return
        self.resting_seen.append((self.t_now, height, plate_z, plate_vz))
        self.resting_seen = self.resting_seen[-TAKEOFF_WINDOW:]
        self.cusum = max(0.0, self.cusum + height - self.cusum_drift)
        if self.cusum > self.cusum_limit and len(self.resting_seen) >= 2:
            fit = fit_takeoff(self.resting_seen, self.r)
            # a fit that rises less than min_leave_height is the noise, not a hop
            if fit is not None and fit.apex > self.min_leave_height:
                self._take_off(fit.z, fit.vz, speed_sigma=fit.speed_sigma)
                self.pzz = fit.z_var
                self.takeoff_z = fit.takeoff_z
            else:
                self.cusum = 0.0

    def _predict_to(self, t: float, plate_z: float, plate_vz: float) -> None:
        """Ballistic motion from the filter's time to t, landing (and bouncing) where the plate is met."""
        span = t - self.t
        self.t_span = span
        if self.mode is BallMode.ROLLING:
            self.z, self.vz = plate_z, plate_vz
            return
        t0 = self.t
        # the plate moves in a straight line between its two samples
        p_speed = (plate_z - self.plate_z) / span if span > 0 else plate_vz
        pz0 = self.plate_z
        left = span
        while left > 0.0 and self.mode is BallMode.FLIGHT:
            hit = first_contact(self.z - pz0, self.vz - p_speed, left)
            if hit is None:
                self._ballistic(left)
                return
            self._ballistic(hit)
            pz0 += p_speed * hit
            left -= hit
            t0 += hit
            self._land(t0, pz0, p_speed)
        if self.mode is BallMode.ROLLING:
            self.z, self.vz = plate_z, plate_vz

    def _ballistic(self, dt: float) -> None:
        """Mean and covariance over dt under gravity, with white-acceleration process noise."""
        self.z += self.vz * dt - 0.5 * G * dt * dt
        self.vz -= G * dt
        q = self.q
        pzz, pzv, pvv = self.pzz, self.pzv, self.pvv
        self.pzz = pzz + 2 * dt * pzv + dt * dt * pvv + q * dt ** 3 / 3
        self.pzv = pzv + dt * pvv + q * dt * dt / 2
        self.pvv = pvv + q * dt

    def _land(self, t: float, plate_z: float, plate_vz: float) -> None:
        """An impact: the relative speed reverses, scaled by the restitution learnt so far."""
        approach = self.vz - plate_vz
        self.learnt_at_landing = self._learn_from_hop(t, plate_z, plate_vz)
        if self.retimed and self.last_offset is not None:
            self.offset_sum += self.last_offset
            self.offset_count += 1
        self.retimed, self.last_offset = False, None
        rebound = -self.restitution * approach
        self.landed_this_frame = True
        if rebound < self.rest_speed:
            self.impacts.append(Impact(t, plate_z, plate_vz, approach, 0.0))
            self.flight_seen = []
            self.mode = BallMode.ROLLING
            self.z, self.vz = plate_z, plate_vz
            self.pzz = self.pzv = self.pvv = 0.0
            return
        self.impacts.append(Impact(t, plate_z, plate_vz, approach, rebound))
        self.z, self.vz = plate_z, plate_vz + rebound
        # the rebound is as uncertain as the restitution; the height at contact is known
        self.pzz, self.pzv = self.r * 0.01, 0.0
        self.pvv += (REBOUND_SIGMA * approach) ** 2
        self.takeoff_z = plate_z

    def _learn_from_hop(self, t: float, plate_z: float, plate_vz: float) -> bool:
        """The hop that ends now, timed from its take-off impact, measures that take-off's restitution.

        Under gravity alone a ball leaving height z1 at world speed v0 meets height z2 after T with
        ``v0 = g T / 2 + (z2 - z1) / T``: the times give the speed, whatever the camera's resolution.
        The approach of that take-off comes from the hop before it when that one was timed too.
        """
        if not self.impacts or self.impacts[-1].rebound <= 0.0:
            return False
        last = self.impacts[-1]
        hop = t - last.t
        if hop <= 0.0:
            return False
        takeoff = G * hop / 2.0 + (plate_z - last.plate_z) / hop - last.plate_vz
        approach_then = last.approach
        if len(self.impacts) >= 2 and self.impacts[-2].rebound > 0.0:
            before = self.impacts[-2]
            hop0 = last.t - before.t
            if hop0 > 0.0:
                v0 = G * hop0 / 2.0 + (last.plate_z - before.plate_z) / hop0
                approach_then = v0 - G * hop0 - last.plate_vz
        if approach_then < -1e-6:
            e = -takeoff / approach_then
            if 0.0 <= e < 1.0:
                # a timing error dT moves e by e dT / T: a hop counts by its duration squared
                self.hop_restitutions.append((e, (hop / REFERENCE_HOP_S) ** 2))
                return True
        return False

    def _refit(self, t: float, z_seen: float, plate_z: float, plate_vz: float) -> None:
        """Re-time the last impact from the sightings of the hops on both sides of it (:func:`fit_impact`),
        and carry the hop in the air from there: its speed, the impact's record and the restitution
        that hop's timing taught.

        Why: the filter lands the ball where it predicted the impact, which a coarse camera's rate
        puts tens of ms off; every sighting after it says when the ball really left the plate.
        """
        if not self.hop_fit:
            return
        self.flight_seen.append((t, z_seen, plate_z, plate_vz))
        if not self.impacts or self.impacts[-1].rebound <= 0.0:
            return
        start = self.impacts[-2].t if len(self.impacts) >= 2 else -math.inf
        self.flight_seen = [s for s in self.flight_seen if s[0] > start]
        last = self.impacts[-1]
        span = RETIME_SPAN_S if self.retimed else REFIT_SPAN_S
        bias = self.height_bias
        seen = [(ts, z - bias, pz, pv) for ts, z, pz, pv in self.flight_seen]
        fit = fit_impact(seen, last.t, span, self.restitution, self.r, REBOUND_SIGMA,
                         plate_sigma=PLATE_SPEED_SIGMA)
        if fit is None or fit.v_out - fit.plate_vz < self.rest_speed:
            return
        if self.learnt_at_landing:
            self.hop_restitutions.pop()
        self.impacts.pop()
        self.learnt_at_landing = self._learn_from_hop(fit.t, fit.plate_z, fit.plate_vz)
        self.impacts.append(Impact(fit.t, fit.plate_z, fit.plate_vz, fit.v_in - fit.plate_vz,
                                   fit.v_out - fit.plate_vz))
        self.retimed, self.last_offset = True, bias + fit.offset
        d = t - fit.t
        var = fit.v_out_var
        self.z = max(fit.plate_z + fit.v_out * d - 0.5 * G * d * d, plate_z)
        self.vz = fit.v_out - G * d
        self.pzz, self.pzv, self.pvv = d * d * var + 0.01 * self.r, d * var, var
        self.takeoff_z = fit.plate_z

    def _correct(self, z_measured: float, plate_z: float) -> None:
        """The Kalman update on a height sighting (world z); the ball is never below the plate."""
        s = self.pzz + self.r
        innovation = z_measured - self.z
        kz, kv = self.pzz / s, self.pzv / s
        self.z += kz * innovation
        self.vz += kv * innovation
        pzz, pzv, pvv = self.pzz, self.pzv, self.pvv
        self.pzz = (1 - kz) * pzz
        self.pzv = (1 - kz) * pzv
        self.pvv = pvv - kv * pzv
        self.z = max(self.z, plate_z)

    def _handed_out(self) -> VerticalState:
        """The state at t + latency, predicted over the plate held at its present speed."""
        z, vz, mode = self.z, self.vz, self.mode
        pz, pv = self.plate_z, self.plate_vz
        lat = self.latency_s
        if mode is BallMode.FLIGHT and lat > 0.0:
            hit = first_contact(z - pz, vz - pv, lat)
            if hit is None:
                z, vz = z + vz * lat - 0.5 * G * lat * lat, vz - G * lat
            else:
                approach = vz - G * hit - pv
                rebound = -self.restitution * approach
                rest = lat - hit
                zc = pz + pv * hit
                if rebound < self.rest_speed:
                    z, vz, mode = pz + pv * lat, pv, BallMode.ROLLING
                else:
                    v1 = pv + rebound
                    z, vz = zc + v1 * rest - 0.5 * G * rest * rest, v1 - G * rest
            pz = pz + pv * lat
        elif mode is BallMode.ROLLING:
            z, vz, pz = pz + pv * lat, pv, pz + pv * lat
        height = max(z - pz, 0.0) if mode is BallMode.FLIGHT else 0.0
        apex = 0.0
        if mode is BallMode.FLIGHT:
            top = z + max(vz, 0.0) ** 2 / (2.0 * G)
            apex = max(top - self.takeoff_z, 0.0)
        shown = BallMode.IMPACT if self.landed_this_frame else mode
        return VerticalState(height=height, vz=vz, mode=shown, apex=apex, restitution=self.restitution,
                             impacts=len(self.impacts))
