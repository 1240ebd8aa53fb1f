"""Heave geometry against the crank/rod triangle solved here: the leg a motor angle closes, the steps per
metre of heave, the stroke the loop may command and the fastest heave the steppers follow.

The triangle is placed in coordinates: the motor shaft at the origin, the leg along +z, the crank
of length s at 90 deg - theta from the leg, so its tip is s (cos theta, 0, sin theta); the rod of
length f joins that tip to the plate joint (0, 0, L). A level plate's leg is vertical when the base
and plate radii are equal, L = height + offset; otherwise L = hypot(b - p, height + offset).
The motor angle's rate with height, d(theta)/dh = d(asin u)/dL dL/dh with u the law of cosines'
cosine, is written out below; none of it calls the module.

Every Kinematics is built inside its test (mutmut switches mutants at call time)."""

import math
import warnings

import numpy as np
import pytest

from ballplate.core.config import from_dict, load_rig
from ballplate.geometry.kinematics import Kinematics, heave_range, heave_speed_limit

pytestmark = pytest.mark.exact

UM = 1e-6  # the slope's central differences stay this far inside the range


def _dims(rig):
    g = rig.geometry
    return (g.crank_mm / 1000.0, g.rod_mm / 1000.0, (g.base_radius_mm - g.platform_radius_mm) / 1000.0,
            g.height_offset_mm / 1000.0)


def rod_gap(theta, length, s, f):
    """|plate joint - crank tip| - f: zero when the rod closes the triangle."""
    tip = (s * math.cos(theta), 0.0, s * math.sin(theta))
    return math.dist((0.0, 0.0, length), tip) - f


def triangle_height(rig, theta):
    """The level plate's height (m) with every motor at ``theta``: the rod's circle about the crank tip
    met by the vertical through the plate joint (the upper crossing), then the leg's vertical part."""
    s, f, d, off = _dims(rig)
    tip_x, tip_z = s * math.cos(theta), s * math.sin(theta)
    length = tip_z + math.sqrt(f * f - tip_x * tip_x)
    return math.sqrt(length * length - d * d) - off


def level_slope(rig, h):
    """d(theta)/dh (rad/m) of a level plate at height h: u = (L^2 + s^2 - f^2) / (2 s L), theta = asin u."""
    s, f, d, off = _dims(rig)
    z = h + off
    length = math.hypot(d, z)
    u = (length * length + s * s - f * f) / (2.0 * s * length)
    du = (length * length - s * s + f * f) / (2.0 * s * length * length)
    return du / math.sqrt(1.0 - u * u) * z / length


def steps_per_rad(rig):
    st = rig.stepper
    return st.microsteps_per_rev / 360.0 * st.gear_ratio * 180.0 / math.pi


def hand_angles(rig, h, roll, pitch):
    """The three motor angles of a pose, legs at 0, 120, 240 deg, R = Ry(pitch) Rx(roll)."""
    g = rig.geometry
    s, f, _, off = _dims(rig)
    ca, sa, cb, sb = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    R = [[cb, sa * sb, sb * ca], [0.0, ca, -sa], [-sb, cb * sa, ca * cb]]
    out = []
    for deg in (0.0, 120.0, 240.0):
        a = math.radians(deg)
        p = (g.platform_radius_mm / 1000.0 * math.cos(a), g.platform_radius_mm / 1000.0 * math.sin(a), 0.0)
        b = (g.base_radius_mm / 1000.0 * math.cos(a), g.base_radius_mm / 1000.0 * math.sin(a), 0.0)
        top = [sum(R[i][j] * p[j] for j in range(3)) + (h + off if i == 2 else 0.0) for i in range(3)]
        length = math.dist(top, b)
        out.append(math.asin((length * length + s * s - f * f) / (2.0 * s * length)))
    return out


# ------------------------------------------------------------- the leg a motor angle closes
@pytest.mark.parametrize("geometry", [{}, {"rod_mm": 130.0, "crank_mm": 45.0}])
def test_the_leg_a_motor_angle_closes_is_the_triangles(geometry):
    rig = from_dict({"geometry": geometry})
    kin = Kinematics(rig)
    s, f, _, _ = _dims(rig)
    angles = np.radians([-80.0, -40.0, -7.5, 0.0, 25.0, 61.0, 80.0])
    legs = kin.leg_length_of_angle(angles)
    assert legs.shape == angles.shape and legs.dtype == np.float64
    for theta, length in zip(angles.tolist(), legs.tolist()):
        assert abs(rod_gap(theta, length, s, f)) < 1e-15
        assert length > s * math.sin(theta)  # the plate joint above the crank tip: the root solve uses


def test_a_solved_pose_closes_the_legs_it_was_solved_from():
    rig = load_rig()
    kin = Kinematics(rig)
    sol = kin.solve(0.043, 0.09, -0.05)
    assert np.max(np.abs(kin.leg_length_of_angle(sol.motor_angles) - sol.leg_lengths)) < 1e-15


def test_angles_of_other_types_are_computed_in_double():
    rig = load_rig()
    kin = Kinematics(rig)
    s, f, _, _ = _dims(rig)
    single = np.array([0.1, 0.7, -0.3], np.float32)
    got = kin.leg_length_of_angle(single)
    for theta, length in zip(single.astype(np.float64).tolist(), got.tolist()):
        assert abs(rod_gap(theta, length, s, f)) < 1e-15
    assert kin.leg_length_of_angle([0, 1]).tolist() == kin.leg_length_of_angle([0.0, 1.0]).tolist()
    assert float(kin.leg_length_of_angle(0)) == pytest.approx(math.sqrt(f * f - s * s), abs=1e-16)


def test_no_leg_closes_where_the_rod_is_shorter_than_the_cranks_reach_and_that_is_quiet():
    """Rod 60 mm, crank 70 mm: the rod cannot reach the leg line when s cos(theta) > f (|theta| < 31 deg)."""
    rig = from_dict({"geometry": {"rod_mm": 60.0, "crank_mm": 70.0}})
    kin = Kinematics(rig)
    s, f, _, _ = _dims(rig)
    angles = np.radians([0.0, 20.0, -30.0, 35.0, 70.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        legs = kin.leg_length_of_angle(angles)
    assert np.isnan(legs[:3]).all()
    for theta, length in zip(angles[3:].tolist(), legs[3:].tolist()):
        assert abs(rod_gap(theta, length, s, f)) < 1e-15


# ------------------------------------------------------------- steps per metre of heave
@pytest.mark.parametrize("geometry,heave", [
    ({}, (-0.015, 0.015)),  # the top of the stroke is the steepest
    ({"base_radius_mm": 140.0, "platform_radius_mm": 110.0}, (-0.012, 0.009)),
    ({}, (-0.0637, -0.0537)),  # near the bottom of the crank's reach: the low end is the steepest
])
def test_the_steps_per_metre_of_heave_are_the_steeper_ends_slope(geometry, heave):
    rig = from_dict({"geometry": geometry})
    kin = Kinematics(rig)
    low, high = (rig.geometry.home_height + d for d in heave)
    ends = [level_slope(rig, low + UM), level_slope(rig, high - UM)]
    # the slope has no maximum inside the range, so the steeper end is the steepest point
    inside = [level_slope(rig, h) for h in np.linspace(low + UM, high - UM, 2001).tolist()]
    assert max(inside) == max(ends)
    got = kin.heave_steps_per_m(low, high)
    assert got == pytest.approx(max(ends) * steps_per_rad(rig), rel=1e-8)
    assert kin.heave_steps_per_m(low, high, samples=2) == pytest.approx(got, rel=1e-12)


@pytest.mark.parametrize("width", [0.0, 3e-6])
def test_a_range_narrower_than_four_micrometres_is_its_middles_slope(width):
    rig = load_rig()
    kin = Kinematics(rig)
    low = rig.geometry.home_height + 0.005
    got = kin.heave_steps_per_m(low, low + width)
    assert got == pytest.approx(level_slope(rig, low + width / 2) * steps_per_rad(rig), rel=1e-8)


def test_exactly_four_micrometres_is_the_middle_and_four_and_a_half_the_ends():
    """Home at height 0 (the offset holding the whole leg), so -2 um and +2 um are exactly 4 um apart."""
    rig = from_dict({"geometry": {"home_height_mm": 0.0, "height_offset_mm": 115.44}})
    kin = Kinematics(rig)
    assert 2e-6 - (-2e-6) == 4 * UM
    assert kin.heave_steps_per_m(-2e-6, 2e-6) == pytest.approx(level_slope(rig, 0.0) * steps_per_rad(rig),
                                                                rel=1e-8)
    ends = max(level_slope(rig, -2.25e-6 + UM), level_slope(rig, 2.25e-6 - UM))
    assert kin.heave_steps_per_m(-2.25e-6, 2.25e-6) == pytest.approx(ends * steps_per_rad(rig), rel=1e-8)
    assert ends != pytest.approx(level_slope(rig, 0.0), rel=1e-7)  # the two cases can be told apart


# ------------------------------------------------------------- the stroke
@pytest.mark.parametrize("stroke_mm", [0.0, 4.0, 10.0])
def test_a_stroke_inside_the_workspace_is_the_stroke_itself(stroke_mm):
    rig = from_dict({"loop": {"max_heave_mm": stroke_mm}})
    h0, lo_deg, hi_deg = rig.geometry.home_height, rig.stepper.min_angle_deg, rig.stepper.max_angle_deg
    for h in (h0 - stroke_mm / 1000.0, h0 + stroke_mm / 1000.0):
        assert all(lo_deg < math.degrees(a) < hi_deg for a in hand_angles(rig, h, 0.0, 0.0))
    low, high = heave_range(rig, Kinematics(rig))
    assert low == pytest.approx(h0 - stroke_mm / 1000.0, abs=1e-15)
    assert high == pytest.approx(h0 + stroke_mm / 1000.0, abs=1e-15)


def test_the_top_stops_where_the_motors_reach_their_travel():
    """Motors stopping at 40 deg: the top is the triangle's height at 40 deg (11.9 mm above home), found
    to 1 um from below; the bottom of the 15 mm stroke is inside the travel and stays."""
    rig = from_dict({"loop": {"max_heave_mm": 15.0}, "stepper": {"max_angle_deg": 40.0}})
    h0, top = rig.geometry.home_height, triangle_height(rig, math.radians(40.0))
    assert h0 + 0.011 < top < h0 + 0.013
    low, high = heave_range(rig, Kinematics(rig))
    assert top - 1e-6 <= high <= top
    assert low == pytest.approx(h0 - 0.015, abs=1e-15)


def test_the_bottom_stops_where_the_motors_reach_their_travel():
    """Motors stopping at 20 deg below: the bottom is the triangle's height at 20 deg (12.3 mm under home)."""
    rig = from_dict({"loop": {"max_heave_mm": 15.0}, "stepper": {"min_angle_deg": 20.0}})
    h0, bottom = rig.geometry.home_height, triangle_height(rig, math.radians(20.0))
    assert h0 - 0.013 < bottom < h0 - 0.011
    low, high = heave_range(rig, Kinematics(rig))
    assert bottom <= low <= bottom + 1e-6
    assert high == pytest.approx(h0 + 0.015, abs=1e-15)


def test_a_plate_off_level_stops_where_its_highest_motor_reaches_the_travel():
    """Levelled by a 3 deg roll, one motor turns further than the level plate's: the top is lower than
    the triangle's 40 deg height, and is where that motor reaches 40 deg."""
    rig = from_dict({"loop": {"max_heave_mm": 15.0}, "stepper": {"max_angle_deg": 40.0},
                     "plate": {"level_offset_roll_deg": 3.0}})
    roll = -math.radians(3.0)
    _, high = heave_range(rig, Kinematics(rig))
    assert high < triangle_height(rig, math.radians(40.0)) - 1e-4
    assert max(hand_angles(rig, high, roll, 0.0)) <= math.radians(40.0)
    assert max(hand_angles(rig, high + 1e-6, roll, 0.0)) > math.radians(40.0)


# ------------------------------------------------------------- the fastest heave
def test_a_heave_speed_the_steppers_follow_is_the_one_asked():
    rig = load_rig()  # 100 mm/s over a 10 mm stroke; 6000 steps/s follow about 152 mm/s there
    h0 = rig.geometry.home_height
    follow = rig.stepper.max_speed_steps_s / (level_slope(rig, h0 + 0.01 - UM) * steps_per_rad(rig))
    assert 0.15 < follow < 0.155
    assert heave_speed_limit(rig, Kinematics(rig)) == pytest.approx(0.1, abs=1e-15)


def test_a_heave_speed_past_the_steppers_is_what_they_follow_at_the_steepest_point():
    rig = from_dict({"loop": {"max_heave_speed_mm_s": 400.0}, "stepper": {"max_speed_steps_s": 5000.0}})
    h0 = rig.geometry.home_height
    follow = 5000.0 / (level_slope(rig, h0 + 0.01 - UM) * steps_per_rad(rig))
    assert heave_speed_limit(rig, Kinematics(rig)) == pytest.approx(follow, rel=1e-8)


def test_no_stroke_keeps_the_speed_asked_however_slow_the_steppers():
    rig = from_dict({"loop": {"max_heave_mm": 0.0, "max_heave_speed_mm_s": 80.0},
                     "stepper": {"max_speed_steps_s": 10.0}})
    assert heave_speed_limit(rig, Kinematics(rig)) == pytest.approx(0.08, abs=1e-15)
