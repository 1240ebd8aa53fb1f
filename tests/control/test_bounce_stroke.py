"""The stroke planner: its plan against the impact law and the ball's arc, when it sends, and the closed loop."""

import math

import pytest

from ballplate.control.controllers.bounce_stroke import BounceStroke
from ballplate.control.registry import get_controller
from ballplate.control.stroke import move_state
from ballplate.core.config import G, load_rig
from ballplate.core.types import BallState, Reference
from ballplate.sim.steppers import StepperAxis

DT = 1.0 / 60.0


def make(**params) -> BounceStroke:
    rig = load_rig("bounce")
    return BounceStroke(rig, rig.control_period, **params)


def test_registered():
    assert get_controller("bounce-stroke") is BounceStroke


def test_the_plan_meets_the_falling_ball_at_the_impact_laws_plate_speed():
    ctrl = make()
    apex, e = 0.030, ctrl.restitution
    plan = ctrl._plan(0.0, 0.0, 0.03, 0.0, apex)  # a ball 30 mm up, at rest
    a = ctrl.p["stroke_accel"]
    # the ball's arc and the stroke meet at the planned impact, the plate braking at the planned speed
    t = plan.impact
    assert 0.03 - 0.5 * G * t * t == pytest.approx(plan.height, abs=1e-9)
    offset, speed = move_state(plan.stroke, a, t - plan.start)
    assert offset == pytest.approx(plan.height, abs=1e-9) and speed == pytest.approx(plan.speed, rel=1e-9)
    assert t - plan.start >= plan.speed / a  # on the braking half
    assert plan.v_in == pytest.approx(G * t, rel=1e-9)
    # the impact law: the rise to the apex over the rest height from the impact's height
    rise = e * plan.v_in + (1 + e) * plan.speed
    assert rise == pytest.approx(math.sqrt(2 * G * (apex - plan.height)), rel=1e-3)


def test_the_stroke_leaves_on_the_last_frame_that_meets_the_ball_braking():
    ctrl = make()
    home = ctrl.rig.geometry.home_height
    sent = None
    for k in range(12):
        t = k * DT
        state = BallState(0.0, 0.0, z=0.03 - 0.5 * G * t * t, vz=-G * t, mode="flight")
        cmd = ctrl.update(t, state, Reference())
        if cmd.heave != pytest.approx(home, abs=1e-12):
            sent = k
            break
    assert sent is not None
    a, margin = ctrl.p["stroke_accel"], ctrl.p["margin_s"]
    plan = ctrl.plan
    # sent now the impact is at least the margin into the braking half; a frame later it would not be
    assert plan.impact - plan.start >= plan.speed / a + margin
    assert plan.impact - (plan.start + DT) < plan.speed / a + margin
    # the drop from 30 mm lands after sqrt(2 h / g) (77 ms), a little earlier on the rising plate
    assert plan.impact < math.sqrt(2 * 0.03 / G)


def test_after_the_impact_the_rest_height_is_sent_with_the_steering_tilt():
    ctrl = make()
    home = ctrl.rig.geometry.home_height
    t = 0.0
    while ctrl.plan is None:
        t += DT
        ctrl.update(t, BallState(0.01, 0.0, z=0.03 - 0.5 * G * t * t, vz=-G * t, mode="flight"), Reference())
    cmd = ctrl.update(ctrl.plan.impact + 0.005, BallState(0.01, 0.0, vx=0.02, z=0.001, vz=0.7, mode="flight"),
                      Reference())
    assert ctrl.plan is None and cmd.heave == pytest.approx(home)
    assert cmd.pitch < 0.0  # the ball is at +x moving +x: the rebound is tipped back toward the centre


def bounce_on_a_stepper_drive(ctrl, e: float, duration: float, step: float = 1e-6, dt: float = 1e-4):
    """A ball dropped from 30 mm onto a plate driven by the simulator's stepper model (heave in ``step`` m
    per step, the planner's acceleration, its delay), the impact law exact: the apexes over the plate."""
    home = ctrl.rig.geometry.home_height
    axis = StepperAxis(round(home / step), 0.2 / step, ctrl.p["stroke_accel"] / step)
    z, vz, t, frame, pending, apexes, top = home + 0.03, 0.0, 0.0, DT, [], [], 0.0
    while t < duration:
        t += dt
        while pending and pending[0][0] <= t:
            axis.retarget(*pending.pop(0))
        p, v, _ = axis.state_at(t)
        plate, plate_v = p * step, v * step
        z, vz = z + vz * dt - 0.5 * G * dt * dt, vz - G * dt
        if z <= plate and vz < plate_v:  # restitution on the relative speed
            z, vz = plate, plate_v - e * (vz - plate_v)
            apexes.append(top)
            top = 0.0
        top = max(top, z - plate)
        if t >= frame:
            cmd = ctrl.update(frame, BallState(0.0, 0.0, z=z - plate, vz=vz - plate_v, mode="flight"), Reference())
            pending.append((frame + ctrl.p["delay_s"], round(cmd.heave / step)))
            frame += DT
    return apexes[1:]  # after the drop


@pytest.mark.parametrize("e", [0.78, 0.88])
def test_on_a_drive_that_moves_as_planned_the_apex_settles_on_the_asked_one(e):
    ctrl = make()
    apexes = bounce_on_a_stepper_drive(ctrl, e, 6.0)
    assert len(apexes) > 30
    late = apexes[len(apexes) // 2:]
    assert max(abs(a - 0.030) for a in late) < 0.5e-3
    assert ctrl.restitution == pytest.approx(e, abs=0.02)
