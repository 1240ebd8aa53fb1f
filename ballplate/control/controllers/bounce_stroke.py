"""``bounce-stroke``: the steady bounce planned as the drive moves, one stroke per hop, energy regulated per hop.

Why: the plate follows position targets as rest-to-rest moves (:mod:`ballplate.control.stroke`),
so a heave profile sampled once a frame reaches the impact at a speed the drive, not the planner,
decides. Here each hop is two targets. While the ball falls, the planner waits at the rest height
and sends the upward stroke at the last frame that can still meet the ball on the stroke's braking
half at the plate speed the impact law asks for (``V = (v_out - e v_in) / (1 + e)``, ``v_in`` the
ball's predicted fall speed); the stroke's length sets that speed, whatever frame it leaves on.
After the impact the rest height is sent again (the plate finishes braking, stops and comes back
down, which the drive does at once), with the steering tilt for the next landing. The energy is
regulated per hop: the asked rise comes from the asked apex plus an integral of the apexes seen,
so what the model does not know (the plant's acceleration and delay, the restitution's error)
is taken out over a few hops, and the restitution is measured at each impact from the rebound.
Other tasks (catch, balance) and a ball at rest are the ``bounce`` controller's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ballplate.control.base import Param
from ballplate.control.controllers.bounce import Bounce, plate_speed_for
from ballplate.control.stroke import impact_on_stroke, move_state, move_time, stroke_for
from ballplate.core.config import G
from ballplate.core.types import BallState, PoseCommand, Reference


@dataclass(frozen=True)
class StrokePlan:
    """One hop's upward stroke: when it starts, how far, and the impact it is for."""

    start: float  # s, when the drive starts it
    stroke: float  # m above the rest height
    impact: float  # s, the planned impact time
    speed: float  # m/s, the plate's upward speed at the impact
    v_in: float  # m/s, the ball's fall speed there (world)
    height: float  # m, the impact above the rest height


class BounceStroke(Bounce):
    name = "bounce-stroke"
    task = "bounce"
    mode = "bounce"
    description = ("steady bounce to an apex, one rest-to-rest stroke per hop met on its braking half at the "
                   "impact law's plate speed, the apex regulated per hop, the restitution measured per impact")
    params = Bounce.params + (
        Param("stroke_accel", 2.8, "the drive's heave acceleration the strokes are planned with (the bounce "
              "rig gives 3.8 from rest, a plant down to 0.4 of it), m/s^2", 0.1, 100.0),
        Param("delay_s", 0.0055, "host command to the motors moving, s", 0.0, 0.1),
        Param("margin_s", 0.006, "how far into the stroke's braking half the impact is planned, s", 0.0, 0.05),
        Param("apex_gain", 0.4, "fraction of each hop's apex error added to the asked rise", 0.0, 1.0),
        Param("max_stroke_mm", 6.0, "the longest upward stroke, mm", 0.5, 20.0),
    )

    def reset(self) -> None:
        super().reset()
        home = self.rig.geometry.home_height
        self.move = (-math.inf, home, home)  # (start s, from m, to m) of the drive's last move, as planned
        self.plan: StrokePlan | None = None  # the stroke sent for the coming impact
        self.last: StrokePlan | None = None  # the one of the impact before
        self.down = self.move  # the move back to the rest height after it
        self.bias = 0.0  # the integral of the apex errors, m

    # ------------------------------------------------------------ the drive as planned
    def _plate(self, t: float) -> tuple[float, float]:
        """(height m, speed m/s) of the plate at ``t`` on its planned moves."""
        start, src, dst = self.move
        offset, speed = move_state(dst - src, self.p["stroke_accel"], t - start)
        return src + offset, speed

    def _move_end(self) -> float:
        start, src, dst = self.move
        return start + move_time(dst - src, self.p["stroke_accel"])

    def _send(self, t: float, target: float) -> None:
        """Plan the move the drive makes to ``target`` sent now: it starts once the last one has stopped."""
        start = max(t + self.p["delay_s"], self._move_end())
        self.move = (start, self.move[2], target)

    # ------------------------------------------------------------ the hop
    def _rise(self, apex: float, height: float) -> float:
        """World take-off speed (m/s) for the ball to peak ``apex`` (plus the integral) over the rest height,
        from an impact ``height`` above it."""
        return math.sqrt(2.0 * G * max(apex + self.bias - height, 0.0))

    def _plan(self, t: float, send: float, gap: float, w: float, apex: float) -> StrokePlan | None:
        """The stroke that meets the ball at the impact law's speed if sent at ``send``; None when none can.

        ``gap`` and ``w``: the ball over the rest height and its world speed at ``t``. The speed, the
        impact and the rise asked of it depend on each other: three fixed-point passes settle them.
        """
        a, e = self.p["stroke_accel"], self.restitution
        start = max(send + self.p["delay_s"], self._move_end())
        cap = math.sqrt(a * self.p["max_stroke_mm"] / 1000.0)
        speed = min(plate_speed_for(math.sqrt(2.0 * G * apex), math.sqrt(2.0 * G * apex), e), cap)
        for _ in range(3):
            since = impact_on_stroke(gap, w, start - t, speed, a)
            if since is None:
                return None
            height = stroke_for(since, speed, a) - speed * speed / (2.0 * a)
            v_in = -(w - G * (start - t + since))
            want = (self._rise(apex, height) - e * v_in) / (1.0 + e)
            speed = min(max(want, 0.0), cap)
        since = impact_on_stroke(gap, w, start - t, speed, a)
        if since is None:
            return None
        stroke = stroke_for(since, speed, a)
        return StrokePlan(start, stroke, start + since, speed, -(w - G * (start - t + since)),
                          stroke - speed * speed / (2.0 * a))

    def _ready(self, plan: StrokePlan | None, later: StrokePlan | None) -> bool:
        """Send the stroke now: a frame later it would meet the ball too early in its braking half,
        exceed the longest stroke, or find no impact at all."""
        if plan is None:
            return False
        a = self.p["stroke_accel"]
        if plan.stroke > self.p["max_stroke_mm"] / 1000.0 and later is not None:
            return False
        if later is None:
            return True
        return later.impact - later.start < later.speed / a + self.p["margin_s"]

    def update(self, t: float, state: BallState, ref: Reference) -> PoseCommand:
        task = ref.task or self.mode
        if not state.valid or task != "bounce" or state.mode == "rolling":
            cmd = super().update(t, state, ref)
            self.move, self.plan, self.last = (-math.inf, cmd.heave, cmd.heave), None, None
            return cmd
        apex = ref.apex if ref.apex is not None else self.p["apex_mm"] / 1000.0
        height, speed = self._plate(t)
        rest = self.move[2] if self.plan is None else self.move[1]
        gap, w = height + state.z - rest, state.vz + speed
        if self.plan is not None:
            # the ball falls when its stroke is sent: moving up after the stroke's start, it has bounced
            if w > 0.0 and t >= self.plan.start:
                self._landed(t, state, ref, apex)
            elif t > self.plan.impact + 0.1:  # no bounce where it was planned: nothing to time it by
                self.last = None
                self._landed(t, state, ref, apex)
        elif w < 0.0:
            plan = self._plan(t, t, gap, w, apex)
            if self._ready(plan, self._plan(t, t + self.dt, gap, w, apex)):
                self.plan = plan
                self._send(t, rest + plan.stroke)
        self.height, self.speed = self._plate(t + self.dt)
        return PoseCommand(self.tilt[0], self.tilt[1], self.move[2])

    def _landed(self, t: float, state: BallState, ref: Reference, apex: float) -> None:
        """After the impact: time the hop that ended, steer the next one, and send the rest height."""
        plan, e = self.plan, self.restitution
        if self.last is not None:
            self._learn(self.last, plan, apex)
        self.last = plan
        rise = e * plan.v_in + (1.0 + e) * plan.speed  # the impact law, for the landing's time
        until = max(2.0 * rise / G - (t - plan.impact), self.dt)
        self.tilt = self._steer(state, ref, until, max(rise, 1e-3), plan.v_in + plan.speed, e)
        self._send(t, self._rest_height(plan, rise))
        self.down = self.move
        self.plan = None

    def _rest_height(self, plan: StrokePlan, rise: float) -> float:
        """Where the plate goes back to after the impact: home, or as far towards it as it can go and
        stop before the next stroke must leave (the next impact ``2 rise / g`` on, met as this one).

        Why not always home: a stroke that left a frame early is longer, and the way back as long;
        with little acceleration to spare the two no longer fit in one hop. Stopping short lifts the
        rest height for a hop, and the next way back, with time to spare, takes it down again.
        """
        a, home = self.p["stroke_accel"], self.rig.geometry.home_height
        latest = plan.impact + 2.0 * rise / G - plan.speed / a - self.p["margin_s"]
        room = max(latest - self._move_end(), 0.0)
        top = self.move[2]
        return min(max(home, top - 0.25 * a * room * room), home + self.p["max_stroke_mm"] / 1000.0)

    def _learn(self, before: StrokePlan, after: StrokePlan, apex: float) -> None:
        """The hop from impact ``before`` to ``after``, timed: its take-off speed under gravity alone
        (``g T / 2 + dh / T``, whatever the camera's height resolution), hence the restitution at
        ``before`` and the apex over the plate at the hop's top, whose error the asked rise takes in."""
        hop = after.impact - before.impact
        if not 0.0 < hop < 1.0:
            return
        rise = 0.5 * G * hop + (after.height - before.height) / hop
        closing = before.v_in + before.speed
        if closing > 1e-6 and 0.3 <= (rise - before.speed) / closing <= 1.0:
            self.samples.append((rise - before.speed) / closing)
        start, src, dst = self.down
        plate = src + move_state(dst - src, self.p["stroke_accel"], before.impact + rise / G - start)[0]
        top = before.height + rise * rise / (2.0 * G) - (plate - dst)
        self.bias = max(-apex, min(apex, self.bias + self.p["apex_gain"] * (apex - top)))

    def describe(self) -> dict:
        return {**super().describe(), "apex_bias_mm": 1000.0 * self.bias}


CONTROLLERS = (BounceStroke,)
