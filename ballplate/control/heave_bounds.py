"""What the steppers let the plate do in heave, and what a bouncing ball asks of it.

Why: a bounce controller can only be asked for what the rig can move. This module turns a
:class:`RigConfig` into the plate's heave limits (stroke, speed, acceleration) and sets them
against the physical bounds of a bounce, so a mode the rig cannot reach is refused with the
bound and the limit that sets it instead of being tuned around.

Heave limits. A level plate at height h has all three motors at the same angle theta(h); the
inverse kinematics (``ballplate.geometry``) gives d(theta)/dh, so dh/dtheta = 1 / (d(theta)/dh)
and d2h/dtheta2 by differencing it. With the motor limited to w (rad/s) and a (rad/s^2) at the
output shaft (the step limits over steps per radian), the heave speed is at most |h'| w and the
heave acceleration at heave speed v is at least |h'| a - |h''| (v / h')^2 (the crank's
centripetal term). Over a band of heights the worst case (the smallest) is the limit.

The bound of a steady bounce. The ball leaves the plate at the impact height with speed u
upward and falls back to it after T = 2 u / g, at speed u (apex H = u^2 / (2 g) above the
impact). At the impact the plate moves up at V; restitution e acts on the relative speed:
v_after - V = e (u + V). A steady bounce needs v_after = u, so V = u (1 - e) / (1 + e).
The plate is periodic with period T and is moving at V at every impact, so over one period its
velocity must fall from V and come back to V with zero mean (it returns to the impact height).
With |plate acceleration| <= A, v(t) >= V - A min(t, T - t); integrating over the period,
0 = int v dt >= V T - A T^2 / 4, hence A >= 4 V / T = 2 g (1 - e) / (1 + e), whatever the
height (u cancels). The triangular velocity profile (+V down to -V at T/2 at slope -A, back up
to +V at T) meets the bound with equality, so it is the least, not merely a, sufficient
acceleration. Its heave stroke (peak to peak) is V T / 4 = H (1 - e) / (1 + e) and its peak
speed is V; the ball stays above the plate between impacts (its gap is u^2/(2 g) at T/2).

The bound is necessary, not sufficient: linearised around the steady bounce, the hop map has
determinant e and trace 1 + e + 2 (1 + e) a / g (a: the plate's acceleration at impact), stable
only for -g < a < 0. At the bound the impact sits on the triangle's kink and an error is not
corrected; with margin the impact settles on the decelerating half and the apex locks.

Two bounds that do depend on the height: a launch from rest (the ball lying on the plate)
needs the plate to move up at sqrt(2 g H) and then to accelerate downward faster than g (else
the contact force stays positive and the ball never leaves); a catch that matches the ball's
speed at contact needs the plate to move down at sqrt(2 g H).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.core.config import G, RigConfig
from ballplate.core.errors import ConfigError, WorkspaceError
from ballplate.geometry.fastkin import FastKinematics
from ballplate.geometry.kinematics import Kinematics

# A ping-pong ball: the ITTF's ball test drops it from 305 mm onto a steel block and asks a
# rebound of 240-260 mm, so e = sqrt(240/305) = 0.887 to sqrt(260/305) = 0.923. The low end is
# the worst case for the bound (the bound falls as e rises).
PING_PONG_RESTITUTION = math.sqrt(240.0 / 305.0)

# Heights either side of home over which the worst case is taken for a bounce: a steady bounce
# sweeps a few mm of heave (H (1 - e)/(1 + e) = 1.8 mm at H = 30 mm, e = 0.887, at the bound; 6.1 mm
# for the bounce profile's full-acceleration triangle) and a tilt of 3 deg moves a leg by 6.5 mm at
# the joints' radius of 125 mm.
BOUNCE_BAND = 0.010  # m

_BAND_SAMPLES = 201
_DIFF_STEP = 1e-6  # m, central difference of dh/dtheta for d2h/dtheta2
_STROKE_TOL = 1e-9  # m


def _check_restitution(e: float) -> float:
    if isinstance(e, bool) or not (isinstance(e, (int, float)) and math.isfinite(e) and 0.0 <= e <= 1.0):
        raise ConfigError(f"restitution: must be in [0, 1], got {e!r}")
    return float(e)


def _check_apex(apex: float) -> float:
    if isinstance(apex, bool) or not (isinstance(apex, (int, float)) and math.isfinite(apex) and apex > 0.0):
        raise ConfigError(f"apex height: must be a positive number of metres, got {apex!r}")
    return float(apex)


# --------------------------------------------------------------------- the bounce's bounds
def steady_bounce_min_accel(e: float, g: float = G) -> float:
    """Least peak plate acceleration (m/s^2) of a steady bounce: 2 g (1 - e) / (1 + e)."""
    e = _check_restitution(e)
    return 2.0 * g * (1.0 - e) / (1.0 + e)


def impact_speed(apex: float, g: float = G) -> float:
    """The ball's speed (m/s) at the impact height of a hop whose apex is ``apex`` above it."""
    return math.sqrt(2.0 * g * _check_apex(apex))


def hop_period(apex: float, g: float = G) -> float:
    """Time (s) between impacts of a steady bounce with apex ``apex``: 2 u / g."""
    return 2.0 * impact_speed(apex, g) / g


def steady_bounce_plate_speed(e: float, apex: float, g: float = G) -> float:
    """Upward plate speed (m/s) at each impact of a steady bounce: u (1 - e) / (1 + e)."""
    e = _check_restitution(e)
    return impact_speed(apex, g) * (1.0 - e) / (1.0 + e)


def steady_bounce_stroke(e: float, apex: float) -> float:
    """Peak-to-peak heave (m) of the least-acceleration (triangular) profile: H (1 - e) / (1 + e)."""
    e = _check_restitution(e)
    return _check_apex(apex) * (1.0 - e) / (1.0 + e)


# ------------------------------------------------------------------------- the rig's limits
def heave_slope(fast: FastKinematics, height: float) -> float:
    """dh/dtheta (m/rad) of a level plate at ``height``, from the IK's d(theta)/dh."""
    _, jac = fast.ik_jac(height, 0.0, 0.0)
    return 1.0 / jac[0]


def heave_curvature(fast: FastKinematics, height: float) -> float:
    """d2h/dtheta2 (m/rad^2) of a level plate at ``height``: d(h')/dh * h', by central differences."""
    up = heave_slope(fast, height + _DIFF_STEP)
    down = heave_slope(fast, height - _DIFF_STEP)
    return (up - down) / (2.0 * _DIFF_STEP) * heave_slope(fast, height)


def _level_reachable(kin: Kinematics, height: float) -> bool:
    try:
        kin.solve(height, 0.0, 0.0)
    except WorkspaceError:
        return False
    return True


def _stroke_edge(kin: Kinematics, direction: float) -> float:
    """The last reachable height of a level plate from home in ``direction`` (+1 up, -1 down)."""
    inside = kin.home_height
    reach = kin.rod + kin.crank + abs(kin.height_offset) + abs(kin.home_height)
    step = 0.001
    outside = None
    h = inside
    while abs(h - kin.home_height) <= reach + step:
        h = inside + direction * step
        if not _level_reachable(kin, h):
            outside = h
            break
        inside = h
    if outside is None:  # pragma: no cover - a leg always stops closing past crank + rod
        raise ConfigError("geometry: the level plate's heave stroke has no end")
    while abs(outside - inside) > _STROKE_TOL:
        mid = 0.5 * (inside + outside)
        if _level_reachable(kin, mid):
            inside = mid
        else:
            outside = mid
    return inside


def heave_stroke(kin: Kinematics) -> tuple[float, float]:
    """(lowest, highest) height (m) a level plate reaches from home within legs and travel limits."""
    return _stroke_edge(kin, -1.0), _stroke_edge(kin, +1.0)


@dataclass(frozen=True)
class HeaveLimits:
    """A rig's heave in one band of heights: stroke, and the worst-case speed and acceleration."""

    stroke: tuple[float, float]  # m, the level plate's reachable heights
    band: tuple[float, float]  # m, the heights the worst case is taken over
    motor_speed: float  # rad/s at the output shaft (max_speed_steps_s / steps per rad)
    motor_accel: float  # rad/s^2 at the output shaft
    slopes: tuple[float, ...]  # dh/dtheta (m/rad) at the band's sample heights
    curvatures: tuple[float, ...]  # d2h/dtheta2 (m/rad^2) at the same heights

    @property
    def max_speed(self) -> float:
        """Heave speed (m/s) reachable anywhere in the band: min |h'| w."""
        return min(abs(s) for s in self.slopes) * self.motor_speed

    @property
    def max_accel(self) -> float:
        """Heave acceleration (m/s^2) reachable anywhere in the band from rest: min |h'| a."""
        return self.accel_at(0.0)

    def accel_at(self, speed: float) -> float:
        """Heave acceleration (m/s^2) reachable anywhere in the band while moving at ``speed``.

        |h'| a - |h''| (v / h')^2 at each sample, the smallest; 0 where the crank's centripetal
        term uses up the whole motor acceleration.
        """
        worst = min(abs(s) * self.motor_accel - abs(c) * (speed / s) ** 2
                    for s, c in zip(self.slopes, self.curvatures))
        return max(worst, 0.0)


def motor_limits(rig: RigConfig) -> tuple[float, float]:
    """The stepper limits as output-shaft rates: (rad/s, rad/s^2)."""
    steps_per_rad = rig.stepper.steps_per_deg * 180.0 / math.pi
    return rig.stepper.max_speed_steps_s / steps_per_rad, rig.stepper.max_accel_steps_s2 / steps_per_rad


def heave_limits(rig: RigConfig, band: tuple[float, float] | None = None) -> HeaveLimits:
    """The heave limits of ``rig`` over ``band`` (m; default home +- :data:`BOUNCE_BAND`, within the stroke)."""
    kin = Kinematics(rig)
    fast = FastKinematics(kin)
    lo, hi = heave_stroke(kin)
    if band is None:
        band = (max(lo, kin.home_height - BOUNCE_BAND), min(hi, kin.home_height + BOUNCE_BAND))
    b_lo, b_hi = float(band[0]), float(band[1])
    if not (math.isfinite(b_lo) and math.isfinite(b_hi) and lo <= b_lo <= b_hi <= hi):
        raise ConfigError(f"heave band {b_lo * 1000:.2f}-{b_hi * 1000:.2f} mm: must lie within the stroke "
                          f"{lo * 1000:.2f}-{hi * 1000:.2f} mm")
    # the curvature's differences reach _DIFF_STEP beyond the samples: keep them inside the stroke
    heights = np.linspace(max(b_lo, lo + 2 * _DIFF_STEP), min(b_hi, hi - 2 * _DIFF_STEP), _BAND_SAMPLES)
    w, a = motor_limits(rig)
    return HeaveLimits(
        stroke=(lo, hi), band=(b_lo, b_hi), motor_speed=w, motor_accel=a,
        slopes=tuple(heave_slope(fast, float(h)) for h in heights),
        curvatures=tuple(heave_curvature(fast, float(h)) for h in heights))


def torque_limited_heave_accel(slope: float, motor_torque: float, gear_ratio: float, efficiency: float,
                               moving_mass: float, rotor_inertia: float, g: float = G,
                               downward: bool = False) -> float:
    """Heave acceleration (m/s^2, upward; ``downward``: downward) a motor's torque gives a level plate.

    Each of the three legs carries a third of the moving mass m; virtual work turns the output
    torque eta N tau into a vertical force eta N tau / h' at crank slope h', and the rotor's inertia
    J appears at the plate as J N^2 / h'^2: a = (eta N tau / h' -+ m g / 3) / (m / 3 + J N^2 / h'^2),
    gravity against the motor upward and with it downward. Negative upward: the motor cannot hold
    the plate up.
    """
    for name, value in (("slope", slope), ("motor_torque", motor_torque), ("gear_ratio", gear_ratio),
                        ("efficiency", efficiency), ("moving_mass", moving_mass)):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{name}: must be a positive number, got {value!r}")
    if not (math.isfinite(rotor_inertia) and rotor_inertia >= 0):
        raise ConfigError(f"rotor_inertia: must be >= 0, got {rotor_inertia!r}")
    h = abs(slope)
    force = efficiency * gear_ratio * motor_torque / h
    weight = moving_mass * g / 3.0
    return (force + (weight if downward else -weight)) / (moving_mass / 3.0 + rotor_inertia * gear_ratio ** 2 / h ** 2)


# ------------------------------------------------------------------------------- the verdict
@dataclass(frozen=True)
class BounceFeasibility:
    """A steady bounce at one apex and restitution against one rig's heave limits.

    Every ratio is the rig's figure over the bound: >= 1 reaches it.
    """

    restitution: float
    apex: float  # m
    need_accel: float  # m/s^2, 2 g (1 - e)/(1 + e)
    need_speed: float  # m/s, the plate's speed at impact
    need_stroke: float  # m, peak to peak
    limits: HeaveLimits

    @property
    def accel_ratio(self) -> float:
        # the acceleration is needed while the plate moves at up to need_speed
        return self.limits.accel_at(self.need_speed) / self.need_accel if self.need_accel > 0 else math.inf

    @property
    def speed_ratio(self) -> float:
        return self.limits.max_speed / self.need_speed if self.need_speed > 0 else math.inf

    @property
    def stroke_ratio(self) -> float:
        band = self.limits.band[1] - self.limits.band[0]
        return band / self.need_stroke if self.need_stroke > 0 else math.inf

    @property
    def reaches(self) -> bool:
        return min(self.accel_ratio, self.speed_ratio, self.stroke_ratio) >= 1.0

    @property
    def binding(self) -> str:
        """The limit that is furthest from its bound (the one to raise first)."""
        ratios = {"acceleration": self.accel_ratio, "speed": self.speed_ratio, "stroke": self.stroke_ratio}
        return min(ratios, key=ratios.get)

    def require(self) -> None:
        """Raise a one-line :class:`ConfigError` naming the bound and the limit that sets it, if out of reach."""
        if self.reaches:
            return
        lim = self.limits
        figures = {
            "acceleration": (f"{self.need_accel:.3f} m/s^2 of heave acceleration",
                             f"{lim.accel_at(self.need_speed):.3f} at the impact speed", "stepper.max_accel_steps_s2",
                             self.accel_ratio),
            "speed": (f"{self.need_speed:.4f} m/s of heave speed", f"{lim.max_speed:.4f}",
                      "stepper.max_speed_steps_s", self.speed_ratio),
            "stroke": (f"{self.need_stroke * 1000:.2f} mm of heave stroke",
                       f"{(lim.band[1] - lim.band[0]) * 1000:.2f} mm", "the heave band within the travel "
                       "limits stepper.min_angle_deg/max_angle_deg", self.stroke_ratio),
        }
        need, have, key, ratio = figures[self.binding]
        raise ConfigError(f"a steady bounce to {self.apex * 1000:g} mm with restitution {self.restitution:.3f} "
                          f"needs {need}; the rig gives {have} ({key}): {ratio:.2f} of the bound")


def bounce_feasibility(rig: RigConfig, restitution: float, apex: float,
                       limits: HeaveLimits | None = None) -> BounceFeasibility:
    """Whether ``rig`` can hold a steady bounce of apex ``apex`` (m) for a ball of ``restitution``."""
    e = _check_restitution(restitution)
    apex = _check_apex(apex)
    return BounceFeasibility(
        restitution=e, apex=apex, need_accel=steady_bounce_min_accel(e),
        need_speed=steady_bounce_plate_speed(e, apex), need_stroke=steady_bounce_stroke(e, apex),
        limits=limits if limits is not None else heave_limits(rig))


def launch_requirement(apex: float, g: float = G) -> tuple[float, float]:
    """(speed m/s, downward acceleration m/s^2) a launch from rest to ``apex`` needs of the plate.

    The ball lying on the plate flies from the plate's speed at release, so the plate must move up
    at sqrt(2 g H); it is released only when the plate then slows faster than gravity (the contact
    force would turn negative), so more than g downward at that speed.
    """
    return impact_speed(_check_apex(apex), g), g


def require_launch(rig: RigConfig, apex: float, limits: HeaveLimits | None = None) -> None:
    """A one-line :class:`ConfigError` naming the bound and the limit, when ``rig`` cannot toss a
    resting ball to ``apex`` (m) in one throw."""
    speed, down = launch_requirement(apex)
    lim = limits if limits is not None else heave_limits(rig)
    if lim.max_speed < speed:
        raise ConfigError(f"a launch from rest to {apex * 1000:g} mm needs the plate moving up at {speed:.3f} m/s; "
                          f"stepper.max_speed_steps_s {rig.stepper.max_speed_steps_s:g} gives {lim.max_speed:.3f} "
                          f"m/s of heave: {lim.max_speed / speed:.2f} of the bound")
    have = lim.accel_at(speed)
    if have <= down:
        raise ConfigError(f"a launch from rest to {apex * 1000:g} mm needs the plate to slow faster than g "
                          f"({down:.2f} m/s^2) at {speed:.3f} m/s, else the ball never leaves it; "
                          f"stepper.max_accel_steps_s2 {rig.stepper.max_accel_steps_s2:g} gives {have:.2f} m/s^2 "
                          f"of heave: {have / down:.2f} of the bound")
