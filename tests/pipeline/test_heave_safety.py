"""Heave in the loop: the pose command, the IK at the commanded height, and the safety stage's heave limits.

Closed forms, not the code's own output: a pure heave turns every motor by the same angle,
and that angle's height follows from the crank/rod triangle solved the other way round (the
leg length from the motor angle, then the height from the leg); the stroke and speed limits
clip to exactly their value.
"""

import math

import numpy as np
import pytest

from ballplate.control.base import clip_tilt
from ballplate.core.config import from_dict, load_rig
from ballplate.core.errors import ConfigError, WorkspaceError
from ballplate.core.types import PoseCommand, Reference, TiltCommand
from ballplate.geometry.kinematics import Kinematics
from ballplate.pipeline.loop import with_reference_height
from ballplate.pipeline.safety import Safety

DT = 1.0 / 60.0


def _height_from_motor_angle(rig, theta: float) -> float:
    """The plate height (m) that puts every motor at ``theta`` on a level plate, from the triangle.

    The crank s meets the leg line (base joint to plate joint, length L) at 90 deg - theta;
    the law of cosines f^2 = L^2 + s^2 - 2 s L cos(90 deg - theta) solved for L, then the
    vertical part of the leg (its horizontal part is b - p on a level plate) less the offset.
    """
    g = rig.geometry
    s, f = g.crank_mm / 1000.0, g.rod_mm / 1000.0
    a = math.pi / 2.0 - theta
    length = s * math.cos(a) + math.sqrt(f * f - (s * math.sin(a)) ** 2)
    horizontal = (g.base_radius_mm - g.platform_radius_mm) / 1000.0
    return math.sqrt(length * length - horizontal * horizontal) - g.height_offset_mm / 1000.0


@pytest.mark.parametrize("geometry", [{}, {"base_radius_mm": 140.0, "platform_radius_mm": 110.0}])
@pytest.mark.parametrize("heave_mm", [-15.0, -6.0, 0.0, 4.0, 15.0])
def test_a_pure_heave_turns_all_three_motors_alike_to_the_triangles_angle(geometry, heave_mm):
    rig = from_dict({"geometry": geometry})
    kin = Kinematics(rig)
    height = rig.geometry.home_height + heave_mm / 1000.0
    angles = kin.solve(height, 0.0, 0.0).motor_angles
    assert angles[0] == pytest.approx(angles[1], abs=1e-12) and angles[0] == pytest.approx(angles[2], abs=1e-12)
    assert _height_from_motor_angle(rig, float(angles[0])) == pytest.approx(height, abs=1e-9)


def test_raising_the_plate_turns_the_motors_up_and_the_step_targets_down():
    rig = load_rig()
    kin = Kinematics(rig)
    h0 = rig.geometry.home_height
    low, home, high = (kin.solve(h0 + d, 0.0, 0.0) for d in (-0.01, 0.0, 0.01))
    assert np.all(low.motor_angles < home.motor_angles) and np.all(home.motor_angles < high.motor_angles)
    assert np.all(high.steps < home.steps) and np.all(home.steps < low.steps)


# ---- the command ---------------------------------------------------------------------------------

def test_a_tilt_command_is_a_pose_command_at_the_home_height():
    cmd = TiltCommand(0.01, -0.02)
    assert isinstance(cmd, PoseCommand) and cmd.heave is None
    assert cmd.height(0.03775) == 0.03775
    assert PoseCommand(0.0, 0.0, 0.05).height(0.03775) == 0.05
    clipped = clip_tilt(PoseCommand(0.3, 0.4, 0.05), 0.1)
    assert (clipped.roll, clipped.pitch) == pytest.approx((0.06, 0.08), abs=1e-15) and clipped.heave == 0.05


def test_the_loop_gives_a_tilt_only_command_the_references_height_and_nothing_else():
    tilt = TiltCommand(0.01, 0.02)
    assert with_reference_height(tilt, Reference(0.0, 0.0)) is tilt
    assert with_reference_height(tilt, Reference(0.0, 0.0, heave=0.045)) == PoseCommand(0.01, 0.02, 0.045)
    own = PoseCommand(0.01, 0.02, 0.03)
    assert with_reference_height(own, Reference(heave=0.045)) is own
    assert with_reference_height(None, Reference(heave=0.045)) is None


# ---- the safety stage ----------------------------------------------------------------------------

def _safety(**loop):
    # a heave speed beyond any stepper's (to test the stroke alone) needs steppers to match
    stepper = {"max_speed_steps_s": 1e7} if loop.get("max_heave_speed_mm_s", 0.0) > 1000.0 else {}
    rig = from_dict({"loop": loop, "stepper": stepper})
    return rig, Kinematics(rig), Safety(rig, Kinematics(rig), DT)


def test_a_tilt_only_command_reaches_the_motors_exactly_as_before_heave():
    rig, kin, safety = _safety()
    res = safety.check(TiltCommand(math.radians(3.0), math.radians(-2.0)))
    want = kin.solve(rig.geometry.home_height, math.radians(3.0), math.radians(-2.0)).steps
    assert list(res.steps) == list(want) and res.tilt.heave is None and not res.limited


def test_a_heave_inside_the_stroke_and_speed_is_commanded_as_asked():
    rig, kin, safety = _safety(max_heave_mm=10.0, max_heave_speed_mm_s=100.0)
    h = rig.geometry.home_height + 0.001  # 1 mm in one 16.7 ms frame: 60 mm/s
    res = safety.check(PoseCommand(0.0, 0.0, h))
    assert not res.limited and res.tilt.heave == h
    assert list(res.steps) == list(kin.solve(h, 0.0, 0.0).steps)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_heave_beyond_the_stroke_is_clipped_to_exactly_the_stroke(sign):
    rig, kin, safety = _safety(max_heave_mm=8.0, max_heave_speed_mm_s=100000.0)
    h0 = rig.geometry.home_height
    res = safety.check(PoseCommand(0.0, 0.0, h0 + sign * 0.030))
    assert res.limited
    assert res.tilt.heave == pytest.approx(h0 + sign * 0.008, abs=1e-15)
    assert list(res.steps) == list(kin.solve(h0 + sign * 0.008, 0.0, 0.0).steps)


def test_the_heave_speed_is_held_to_exactly_its_limit_per_frame_both_ways():
    rig, _, safety = _safety(max_heave_mm=10.0, max_heave_speed_mm_s=30.0)
    h0 = rig.geometry.home_height
    step = 0.030 * DT  # 0.5 mm per frame
    heights = [safety.check(PoseCommand(0.0, 0.0, h0 + 0.010)).tilt.height(h0) for _ in range(25)]
    assert heights[0] == pytest.approx(h0 + step, abs=1e-15)
    assert np.allclose(np.diff(heights[:20]), step, atol=1e-15, rtol=0)
    assert heights[-1] == pytest.approx(h0 + 0.010, abs=1e-15)  # 20 frames reach the 10 mm stroke, then it holds
    # a tilt-only command brings the plate back home at the same speed, not in one jump
    back = [safety.check(TiltCommand(0.0, 0.0)).tilt.height(h0) for _ in range(21)]
    assert back[0] == pytest.approx(h0 + 0.010 - step, abs=1e-15)
    assert back[-1] == h0 and safety.check(TiltCommand(0.0, 0.0)).tilt.heave is None


def test_a_raised_plate_with_a_tilt_out_of_reach_is_scaled_back_into_the_travel():
    """An 18 deg tilt the motors reach at home is past the travel at the top of a 15 mm stroke:
    the tilt shrinks to the largest reachable there (13.3 deg), its direction stays."""
    rig, kin, safety = _safety(max_heave_mm=15.0, max_heave_speed_mm_s=100000.0, max_tilt_deg=20.0,
                               max_tilt_rate_deg_s=100000.0)
    h0 = rig.geometry.home_height
    h = h0 + 0.015
    roll, pitch = math.radians(18.0) * math.cos(0.3), math.radians(18.0) * math.sin(0.3)
    kin.solve(h0, roll, pitch)  # the premise: reachable at home ...
    with pytest.raises(WorkspaceError):
        kin.solve(h, roll, pitch)  # ... not with the plate raised
    res = safety.check(PoseCommand(roll, pitch, h))
    assert res.limited and res.tilt.heave == h
    scale = res.tilt.roll / roll
    assert 0.0 < scale < 1.0 and res.tilt.pitch / pitch == pytest.approx(scale, rel=1e-12)
    assert math.degrees(math.hypot(res.tilt.roll, res.tilt.pitch)) == pytest.approx(
        math.degrees(kin.max_tilt(h, 0.3)), abs=1e-6)
    sol = kin.solve(h, res.tilt.roll, res.tilt.pitch)  # reachable, inside the travel: no clamp needed
    assert list(sol.steps) == list(res.steps)
    lo, hi = math.radians(rig.stepper.min_angle_deg), math.radians(rig.stepper.max_angle_deg)
    assert np.all((sol.motor_angles >= lo) & (sol.motor_angles <= hi))


@pytest.mark.parametrize("heave", [math.nan, math.inf, "5"])
def test_a_heave_that_is_not_a_finite_number_trips_the_fault_and_levels(heave):
    rig, kin, safety = _safety()
    res = safety.check(PoseCommand(0.0, 0.0, heave))
    assert res.fault and "invalid command" in res.fault
    assert list(res.steps) == list(kin.solve(rig.geometry.home_height, 0.0, 0.0).steps)


def test_a_stroke_past_the_firmwares_is_a_config_error():
    with pytest.raises(ConfigError, match="loop.max_heave_mm"):
        from_dict({"loop": {"max_heave_mm": 16.0}})


def test_a_stroke_past_the_travel_is_shortened_to_the_triangles_height_at_the_travel_end():
    """Motors stopping at 40 deg cannot raise the level plate 15 mm (that needs 42.7 deg): the top of the
    stroke is the height at which all three reach 40 deg, from the crank/rod triangle; the bottom stays."""
    rig = from_dict({"loop": {"max_heave_mm": 15.0, "max_heave_speed_mm_s": 100000.0},
                     "stepper": {"max_angle_deg": 40.0, "max_speed_steps_s": 1e7}})
    kin = Kinematics(rig)
    safety = Safety(rig, kin, DT)  # a rig file that never heaves does not fail on the stroke
    top = _height_from_motor_angle(rig, math.radians(40.0))
    h0 = rig.geometry.home_height
    assert h0 + 0.010 < top < h0 + 0.015
    res = safety.check(PoseCommand(0.0, 0.0, h0 + 0.015))
    assert res.limited and res.tilt.heave == pytest.approx(top, abs=1.5e-6)
    assert safety.check(PoseCommand(0.0, 0.0, h0 - 0.020)).tilt.heave == pytest.approx(h0 - 0.015, abs=1e-15)


def test_a_heave_speed_past_the_steppers_is_held_to_what_they_follow():
    """6000 steps/s over the steepest steps per metre of a 15 mm stroke (at its top) is about 146 mm/s."""
    rig = from_dict({"loop": {"max_heave_mm": 15.0, "max_heave_speed_mm_s": 400.0}})
    kin = Kinematics(rig)
    safety = Safety(rig, kin, DT)
    h0 = rig.geometry.home_height
    fastest = 6000.0 / kin.heave_steps_per_m(h0 - 0.015, h0 + 0.015)
    assert 0.140 < fastest < 0.150
    first = safety.check(PoseCommand(0.0, 0.0, h0 + 0.015)).tilt.heave
    assert first == pytest.approx(h0 + fastest * DT, abs=1e-15)


def test_the_steps_per_metre_of_heave_are_the_triangles_steepest_slope():
    """Default rig (base and plate radii equal): a level plate's legs are vertical, L = height + offset, and
    d(theta)/dL = u' / sqrt(1 - u^2) with u = (L^2 + s^2 - f^2) / (2 s L), u' = (L^2 - s^2 + f^2) / (2 s L^2)."""
    rig = load_rig()
    kin = Kinematics(rig)
    g = rig.geometry
    s, f = g.crank_mm / 1000.0, g.rod_mm / 1000.0
    h0 = g.home_height
    legs = np.linspace(h0 - 0.015, h0 + 0.015, 2001) + g.height_offset_mm / 1000.0
    u = (legs ** 2 + s * s - f * f) / (2 * s * legs)
    du = (legs ** 2 - s * s + f * f) / (2 * s * legs ** 2)
    steepest = float(np.max(du / np.sqrt(1 - u * u))) * kin.steps_per_rad
    got = kin.heave_steps_per_m(h0 - 0.015, h0 + 0.015)
    assert got == pytest.approx(steepest, rel=1e-4)  # the steepest point is the stroke's top (sampled 1 um inside)


def test_a_heave_held_to_its_speed_is_reported_as_limited():
    rig, _, safety = _safety(max_heave_mm=10.0, max_heave_speed_mm_s=30.0)
    res = safety.check(PoseCommand(0.0, 0.0, rig.geometry.home_height + 0.010))
    assert res.limited and res.tilt.heave == pytest.approx(rig.geometry.home_height + 0.030 * DT, abs=1e-15)


@pytest.mark.parametrize("edge", ["low_height", "high_height"])
def test_a_heave_exactly_at_either_end_of_the_stroke_is_inside_it(edge):
    rig, _, safety = _safety(max_heave_mm=8.0, max_heave_speed_mm_s=100000.0)
    h = getattr(safety, edge)
    res = safety.check(PoseCommand(0.0, 0.0, h))
    assert not res.limited and res.tilt.heave == h


def test_after_a_fault_levels_the_plate_the_next_heave_starts_from_home_at_its_speed():
    rig, _, safety = _safety(max_heave_mm=10.0, max_heave_speed_mm_s=30.0)
    h0 = rig.geometry.home_height
    for _ in range(5):
        safety.check(PoseCommand(0.0, 0.0, h0 + 0.010))
    assert safety.check(None).fault  # an invalid command: the fault response levels the plate at home
    res = safety.check(PoseCommand(0.0, 0.0, h0 + 0.010))
    assert res.tilt.heave == pytest.approx(h0 + 0.030 * DT, abs=1e-15)
