"""``bounce``: a steady bounce at a chosen apex, by the impact law, with a restitution it learns.

Why a planner and not a gain table: at an impact the ball's world speed leaves as
``v_out = e v_in + (1 + e) V`` (``v_in`` the falling speed, ``V`` the plate's upward speed, both
in the world frame), so the plate speed that gives the rebound to the asked apex is the closed
form :func:`plate_speed_for`. The plate reaches it on the least-acceleration profile of
docs/reference/bounce-feasibility.md: a triangle in velocity, ``+V`` at each impact, ``-V`` at
mid-hop, back at the home height at both (:func:`triangle_heave`); with the acceleration the rig has
beyond it, a trapezoid that holds ``+V`` around the impact (:func:`trapezoid_heave`), so an impact
a frame off the plan still meets the plate at speed. The restitution is not given:
each pair of hops timed by the estimator measures it (:func:`restitution_from_hops`), and the
running mean replaces the prior. A small bounded tilt at impact tips the rebound toward the
reference (:func:`steering_tilt`), set once a hop at its apex and held through the impact.

The planner's heave acceleration is ``max_plate_accel``, or less where the rig file says the drive
was measured to reach less (``[stepper] drive_accel_steps_s2``, which ``identify`` writes from the
drive's reported positions): a plan steeper than the drive meets the ball on time but slow and still
accelerating, and each hop is lower than the last (:func:`measured_drive`).
"""

from __future__ import annotations

import math
from dataclasses import replace

from ballplate.control.base import Controller, Param
from ballplate.control.controllers.lqr import LQR
from ballplate.control.heave_bounds import HeaveLimits, heave_limits
from ballplate.core.config import G, RigConfig
from ballplate.core.errors import ControllerError
from ballplate.core.types import BallState, PoseCommand, Reference


def plate_speed_for(v_in: float, v_out: float, e: float) -> float:
    """Upward plate speed (m/s) at impact that turns a fall at ``v_in`` into a rise at ``v_out``.

    Both are magnitudes in the world frame; from v_out = e v_in + (1 + e) V.
    """
    return (v_out - e * v_in) / (1.0 + e)


def rebound_speed(v_in: float, plate_speed: float, e: float) -> float:
    """The world rebound speed (m/s) of a ball falling at ``v_in`` onto a plate rising at ``plate_speed``."""
    return e * v_in + (1.0 + e) * plate_speed


def time_to_fall(gap: float, speed: float) -> float:
    """Time (s) until a ball ``gap`` above a height, moving up at ``speed``, falls to it under gravity."""
    if gap <= 0.0:
        return 0.0
    return (speed + math.sqrt(speed * speed + 2.0 * G * gap)) / G


def triangle_heave(since: float, until: float, v_last: float, v_next: float, home: float) -> tuple[float, float]:
    """(height m, speed m/s) of the least-acceleration plate profile between two impacts.

    ``since`` is the time from the last impact (which left at ``v_last``), ``until`` the time to
    the next one (to leave at ``v_next``). The first half follows the last impact's triangle, the
    second the next one's: at slope 4 V / T each is at ``home`` and at -V at mid-hop.
    """
    period = since + until
    if period <= 0.0:
        return home, v_next
    if until <= since:  # falling half: arrive at home moving up at v_next
        a = 4.0 * v_next / period
        return home - v_next * until + 0.5 * a * until * until, v_next - a * until
    a = 4.0 * v_last / period
    return home + v_last * since - 0.5 * a * since * since, v_last - a * since


def heave_hold(period: float, speed: float, accel: float) -> float:
    """How long (s) the trapezoid holds its peak speed either side of an impact: T / 4 - V / a, >= 0."""
    if accel <= 0.0:
        return 0.0
    return max(period / 4.0 - abs(speed) / accel, 0.0)


def trapezoid_heave(since: float, until: float, v_last: float, v_next: float, home: float,
                    accel: float) -> tuple[float, float]:
    """(height m, speed m/s) of the plate profile that holds ``+V`` around each impact.

    Why: the triangle reaches ``+V`` at one instant, so an impact a frame early or late meets the
    plate at ``V - 4 V dt / T``; with the acceleration the rig has beyond the triangle's ``4 V / T``
    the speed can be held at ``V`` for ``h = T / 4 - V / accel`` either side of the impact (and at
    ``-V`` either side of mid-hop), with the same zero mean and the plate at ``home`` at both
    impacts and at mid-hop. ``accel`` at or below ``4 V / T`` gives the triangle.
    """
    period = since + until
    if period <= 0.0:
        return home, v_next
    falling = until <= since
    v = v_next if falling else v_last
    lag = until if falling else since
    a = max(accel, 4.0 * abs(v) / period, 1e-12)
    hold = heave_hold(period, v, a)
    sign = 1.0 if v >= 0.0 else -1.0
    a *= sign
    if lag <= hold:
        offset, speed = -v * lag, v
    elif lag <= period / 2.0 - hold:
        r = lag - hold
        offset, speed = -v * hold - (v * r - 0.5 * a * r * r), v - a * r
    else:
        offset, speed = -v * hold + v * (lag - period / 2.0 + hold), -v
    return (home + offset, speed) if falling else (home - offset, speed)


def settle_heave(since: float, speed: float, home: float, accel: float) -> tuple[float, float]:
    """(height m, speed m/s) of a plate that met an impact at ``home`` moving at ``speed`` and then
    slows to rest at ``accel``: after a catch there is no next hop to plan for."""
    if accel <= 0.0 or speed == 0.0:
        return home + speed * since, speed
    stop = abs(speed) / accel
    a = -accel if speed > 0.0 else accel
    tau = min(since, stop)
    return home + speed * tau + 0.5 * a * tau * tau, speed + a * tau


def restitution_from_hops(t0: float, t1: float, t2: float, h0: float, h1: float, h2: float,
                          plate_speed: float) -> float | None:
    """The restitution at the impact at ``t1``, from the hops that end at it and start from it.

    Impacts at times t0 < t1 < t2 with the plate at heights h0, h1, h2 (m) and moving up at
    ``plate_speed`` at t1. The hop t0 -> t1 fixes the fall speed at t1: the ball leaves h0 and
    reaches h1 after T under gravity, so its speed at t1 is (h1 - h0) / T - g T / 2; the hop
    t1 -> t2 fixes the rise speed at t1, (h2 - h1) / T' + g T' / 2. None when not measurable.
    """
    before, after = t1 - t0, t2 - t1
    if before <= 0.0 or after <= 0.0:
        return None
    v_in = -((h1 - h0) / before - 0.5 * G * before)
    v_out = (h2 - h1) / after + 0.5 * G * after
    closing = v_in + plate_speed
    if closing <= 1e-6:
        return None
    return (v_out - plate_speed) / closing


def steering_tilt(dvx: float, dvy: float, closing: float, e: float, max_tilt: float) -> tuple[float, float]:
    """(roll, pitch) rad that adds (dvx, dvy) m/s of plate-frame velocity to the rebound, bounded.

    The impulse is along the plate's normal, (sin pitch, -sin roll cos pitch, .), and its size is
    (1 + e) times the closing speed: a tilt theta adds about (1 + e) closing theta sideways.
    """
    if closing <= 1e-6:
        return 0.0, 0.0
    gain = (1.0 + e) * closing
    pitch, roll = dvx / gain, -dvy / gain
    mag = math.hypot(roll, pitch)
    if mag > max_tilt:
        roll, pitch = roll * max_tilt / mag, pitch * max_tilt / mag
    return roll, pitch


def measured_drive(rig: RigConfig) -> HeaveLimits | None:
    """The heave the drive was measured to give: ``rig``'s limits at its ``drive_accel_steps_s2``
    (None: not measured, or not below the firmware's ``max_accel_steps_s2``)."""
    st = rig.stepper
    if not 0.0 < st.drive_accel_steps_s2 < st.max_accel_steps_s2:
        return None
    return heave_limits(rig.replace(stepper=replace(st, max_accel_steps_s2=st.drive_accel_steps_s2)))


TASKS = ("balance", "bounce", "catch")


def catch_plate_speed(v_in: float, e: float) -> float:
    """Plate speed (m/s, negative: down) at impact that leaves a ball falling at ``v_in`` still in
    the world (v_out = 0 in the impact law): ``-e v_in / (1 + e)``. The relative rebound is then
    ``e v_in / (1 + e)``, the least one impact can leave short of the matched catch (plate down at
    ``v_in``: no rebound at all), which a stepper rig cannot reach (docs/reference/bounce-feasibility.md)."""
    return -e * v_in / (1.0 + e)


class Bounce(Controller):
    name = "bounce"
    task = "bounce"
    mode = "bounce"  # what it does when the reference names no task
    description = "steady bounce to an apex: impact-law heave planner, learnt restitution, tilt steering"
    params = (
        Param("apex_mm", 30.0, "asked apex above the plate, mm", 1.0, 500.0),
        Param("restitution_prior", 0.8, "restitution assumed until hops have measured it", 0.05, 0.99),
        Param("steer_gain", 0.5, "fraction of the landing error corrected per hop", 0.0, 1.0),
        Param("max_steer_deg", 3.0, "tilt bound of the steering, deg", 0.0, 10.0),
        Param("max_plate_speed", 0.2, "heave speed bound of the planner, m/s", 0.0, 5.0),
        Param("max_plate_accel", 3.7, "heave acceleration of the planner (the bounce rig gives 3.75 from rest): "
              "what it has beyond the triangle's 4 V / T holds the plate's speed around the impact, m/s^2",
              0.0, 100.0),
        Param("lead_s", 0.03, "how far ahead of the state the heave target is taken: the motor stops at "
              "each target and the plate trails the command by about two periods at 60 Hz, s", 0.0, 0.2),
        Param("late_s", 0.015, "how far past the middle of the held speed the impact is planned, where an "
              "apex error shrinks hop by hop (0: in the middle), s", 0.0, 0.1),
    )

    def reset(self) -> None:
        # a ball at rest is balanced (the tilt-only LQR): after a catch, or in a sequence's balance
        self.balancer = LQR(self.rig, self.dt)
        self.drive = measured_drive(self.rig)
        # the heave acceleration the planner asks: its own, or the measured drive's from rest where that
        # is less (at the impact speeds the crank's centripetal term takes a small share of it, within the fit's step)
        self.accel = self.p["max_plate_accel"] if self.drive is None else min(self.p["max_plate_accel"],
                                                                               self.drive.max_accel)
        self.home = self.rig.geometry.home_height
        self.impacts: list[tuple[float, float, float]] = []  # (t, plate height, plate speed) at each impact
        self.samples: list[float] = []
        self.falling = False
        self.v_last = 0.0
        self.height = self.home
        self.speed = 0.0
        self.tilt = (0.0, 0.0)

    @property
    def restitution(self) -> float:
        """The running mean of the measured restitutions; the prior until one is measured."""
        if not self.samples:
            return self.p["restitution_prior"]
        return sum(self.samples) / len(self.samples)

    def _record_impact(self, t: float, height: float, speed: float) -> None:
        self.impacts.append((t, height, speed))
        if len(self.impacts) >= 3:
            (t0, h0, _), (t1, h1, v1), (t2, h2, _) = self.impacts[-3:]
            e = restitution_from_hops(t0, t1, t2, h0, h1, h2, v1)
            if e is not None and 0.3 <= e <= 1.0:
                self.samples.append(e)
        self.impacts = self.impacts[-3:]

    def _rise_speed(self, apex: float) -> float:
        """World take-off speed (m/s) for ``apex`` above the plate. Planned ``late_s`` after its
        middle, the impact meets the plate ``V late_s`` above home and the apex sees it as far
        below: the hop itself is ``2 V late_s`` shorter (``V`` the steady plate speed)."""
        e = self.restitution
        u = math.sqrt(2.0 * G * apex)
        shift = 2.0 * min(plate_speed_for(u, u, e), self.p["max_plate_speed"]) * self.p["late_s"]
        return math.sqrt(2.0 * G * max(apex - shift, 0.0))

    def update(self, t: float, state: BallState, ref: Reference) -> PoseCommand:
        if not state.valid:
            return PoseCommand(0.0, 0.0, self.home)
        e = self.restitution
        task = ref.task or self.mode
        if task not in TASKS:
            raise ControllerError(f"controller {self.name}: unknown task {task!r} (known: {', '.join(TASKS)})")
        if state.mode == "rolling":
            # a ball on the plate is balanced, in a bounce too: a plate slower than g down cannot toss
            # a resting ball again, and one left level rolls off the plate's level error
            self.height, self.speed, self.tilt, self.falling = self.home, 0.0, (0.0, 0.0), False
            cmd = self.balancer.update(t, state, ref)
            return PoseCommand(cmd.roll, cmd.pitch, self.home)
        self.balancer.reset()
        apex = (ref.apex if ref.apex is not None else self.p["apex_mm"] / 1000.0) if task == "bounce" else 0.0
        v_out = self._rise_speed(apex) if apex > 0.0 else 0.0
        # the ball in the world: its height over the home height and its world vertical speed
        gap = self.height + state.z - self.home
        w = state.vz + self.speed
        # the ballistic arc through the home height: it crossed it at speed u, (u - w) / g ago
        u = math.sqrt(w * w + 2.0 * G * max(gap, 0.0))
        since, until = (u - w) / G, (u + w) / G
        v_in = u if until > 0.0 else max(-w, 0.0)
        want = plate_speed_for(v_in, v_out, e) if v_out > 0.0 else catch_plate_speed(v_in, e)
        # the triangle's slope 4 V / T must stay inside the heave acceleration the drive gives
        vmax = min(self.p["max_plate_speed"], self.accel * (since + until) / 4.0)
        v_next = max(-vmax, min(vmax, want))
        if w <= 0.0:
            self.v_last = v_next  # the speed the coming impact is met with, for the half after it
        elif self.falling and (not self.impacts or t - since - self.impacts[-1][0] > 0.5 * (since + until)):
            # the ball turned upward: an impact, at the time the arc back-projects to (not the frame's),
            # with the plate on its plan (home height, rising at the speed planned for it); a turn
            # less than half a hop after the last is the estimate's noise, not a landing
            if task == "bounce":
                self._record_impact(t - since, self.home, self.v_last)
        was_falling, self.falling = self.falling, w <= 0.0
        height, speed = self._heave(since, until, v_next, v_out)
        # steer: land the next hop at the reference. The tilt is set once a hop, at its apex, and
        # held through the impact: a tilt that follows the estimate's frame-to-frame noise takes
        # the legs' speed from the heave stroke when the impact needs it
        if w <= 0.0 and not was_falling:
            self.tilt = self._steer(state, ref, until, max(v_out, u), v_in + v_next, e)
        self.height, self.speed = height, speed
        return PoseCommand(self.tilt[0], self.tilt[1], height)

    def _heave(self, since: float, until: float, v_next: float, v_out: float) -> tuple[float, float]:
        """(height m, speed m/s) of the plate one lead ahead on its profile between impacts, its
        slopes at the planner's acceleration or the triangle's where that is less.

        The motor moves to each target and stops there: aim one command period ahead. The impact
        is planned at the end of the hold, not in its middle: a ball that arrives early (from a
        lower hop) still meets the plate at V, one that arrives late (from higher) meets it already
        slowing, so an apex error shrinks hop by hop instead of growing (an early ball meeting a
        plate still accelerating would rise lower still).
        """
        accel = self.accel
        lead = self.p["lead_s"] + self.p["late_s"]
        if until >= lead:
            return trapezoid_heave(since + lead, until - lead, self.v_last, v_next, self.home, accel)
        if v_out > 0.0:
            after = lead - until
            return trapezoid_heave(after, max(2.0 * v_out / G - after, 0.0), v_next, v_next, self.home, accel)
        return settle_heave(lead - until, v_next, self.home, accel)

    def _steer(self, state: BallState, ref: Reference, until: float, rise: float, closing: float,
               e: float) -> tuple[float, float]:
        """(roll, pitch) that lands the next hop at the reference: where the ball and the reference
        will be at the landing; the next hop (rising at ``rise``) moves with the reference (its
        speed fed forward) and takes back a part of the error."""
        hop = max(2.0 * rise / G, self.dt)
        x_land, y_land = state.x + state.vx * until, state.y + state.vy * until
        rx, ry = ref.x + ref.vx * until, ref.y + ref.vy * until
        k = self.p["steer_gain"]
        dvx = k * (rx - x_land) / hop + ref.vx - state.vx
        dvy = k * (ry - y_land) / hop + ref.vy - state.vy
        return steering_tilt(dvx, dvy, closing, e, math.radians(self.p["max_steer_deg"]))

    def describe(self) -> dict:
        out = {**super().describe(), "restitution_learnt": self.restitution}
        if self.drive is not None:
            out["drive_heave_accel"] = self.drive.max_accel
        return out


class BounceCatch(Bounce):
    name = "bounce-catch"
    mode = "catch"
    description = ("catch a bouncing ball and balance it: each impact met with the plate moving down "
                   "(the impact law with no rebound), then the LQR on the plate")


CONTROLLERS = (Bounce, BounceCatch)
