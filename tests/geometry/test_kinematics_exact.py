"""Kinematics against values computed here, independently of the module: the geometry by hand at
general and special poses, the Jacobian by finite differences of that hand IK, the exact edges of
the workspace and of the travel limits, the clamp's and max_tilt's bisections, forward's stopping
rules and messages, and inputs of other float types computed in double all the same.

Every Kinematics is built inside its test (mutmut switches mutants at call time: one built at
import would hide every mutant of the constructor)."""

import math
import re
import warnings

import numpy as np
import pytest

from ballplate.core.config import from_dict, load_rig
from ballplate.core.errors import ConfigError, WorkspaceError
from ballplate.geometry.kinematics import Kinematics, level_pose, rotation, rotation_batch, round_half_away

pytestmark = pytest.mark.exact

RIG = load_rig()
G = RIG.geometry
CRANK, ROD, OFFSET = G.crank_mm / 1000.0, G.rod_mm / 1000.0, G.height_offset_mm / 1000.0
HOME_H = G.home_height_mm / 1000.0
POSE = (0.041, 0.07, -0.11)  # a general pose well inside the workspace


@pytest.fixture
def kin():
    return Kinematics(RIG)


def rig_with(**stepper):
    return from_dict({"stepper": stepper})


# ------------------------------------------------------------ the geometry by hand
def hand_rotation(roll, pitch):
    """Ry(pitch) @ Rx(roll), the matrices written out and multiplied element by element."""
    ca, sa, cb, sb = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    rx = [[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]]
    ry = [[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]]
    return [[sum(ry[i][k] * rx[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def hand_plate_point(h, roll, pitch, p, offset=OFFSET):
    """T + R p for a point p of the plate frame."""
    r = hand_rotation(roll, pitch)
    t = (0.0, 0.0, h + offset)
    return [t[i] + sum(r[i][j] * p[j] for j in range(3)) for i in range(3)]


def hand_legs(h, roll, pitch):
    """Leg vectors A, B, C: joints at 0, 120, 240 deg on the plate and the base circles."""
    legs = []
    for deg in (0.0, 120.0, 240.0):
        a = math.radians(deg)
        p = (G.platform_radius_mm / 1000.0 * math.cos(a), G.platform_radius_mm / 1000.0 * math.sin(a), 0.0)
        b = (G.base_radius_mm / 1000.0 * math.cos(a), G.base_radius_mm / 1000.0 * math.sin(a), 0.0)
        top = hand_plate_point(h, roll, pitch, p)
        legs.append([top[i] - b[i] for i in range(3)])
    return legs


def hand_cos_arg(length):
    """Law of cosines for the crank (s) and rod (f) closing a leg of this length."""
    return (length * length + CRANK * CRANK - ROD * ROD) / (2.0 * CRANK * length)


def hand_angles(h, roll, pitch):
    """Motor angles from the vertical: asin of the law of cosines' cosine (90 deg - acos)."""
    return [math.asin(hand_cos_arg(math.sqrt(sum(c * c for c in leg)))) for leg in hand_legs(h, roll, pitch)]


def hand_steps(theta):
    """round((angleOrigin - theta deg) * 3200/360 * 5.18), halves away from zero."""
    st = RIG.stepper
    x = (G.motor_origin_deg - math.degrees(theta)) * st.microsteps_per_rev / 360.0 * st.gear_ratio
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def hand_jacobian(h, roll, pitch, step=1e-6):
    """d(angles)/d(h, roll, pitch) by central differences of the hand IK."""
    pose = (h, roll, pitch)
    jac = np.zeros((3, 3))
    for j in range(3):
        up, down = list(pose), list(pose)
        up[j] += step
        down[j] -= step
        jac[:, j] = (np.array(hand_angles(*up)) - np.array(hand_angles(*down))) / (2 * step)
    return jac


def level_rate():
    """d(angle)/d(height) of every leg at the level home pose, from the law of cosines."""
    length = HOME_H + OFFSET
    dc = (length * length - (CRANK * CRANK - ROD * ROD)) / (2 * CRANK * length * length)
    return dc / math.sqrt(1.0 - hand_cos_arg(length) ** 2)


def hand_inside_level(h):
    """A level plate this high: every leg closes (|cosine| < 1)."""
    return abs(hand_cos_arg(h + OFFSET)) < 1.0


def reported_residual(kin, target, guess, max_iter):
    """The residual forward reports when it gives up after max_iter iterations."""
    with pytest.raises(WorkspaceError) as err:
        kin.forward(target, guess=guess, max_iter=max_iter)
    m = re.fullmatch(r"forward kinematics did not converge \(residual (\S+) rad\)", str(err.value))
    assert m, str(err.value)
    return float(m.group(1))


# ------------------------------------------------------------------ inverse
def test_solution_is_the_geometry_by_hand(kin):
    sol = kin.solve(*POSE)
    legs = np.array(hand_legs(*POSE))
    assert np.allclose(sol.legs, legs, rtol=0, atol=1e-15)
    assert np.allclose(sol.leg_lengths, np.sqrt((legs * legs).sum(1)), rtol=0, atol=1e-15)
    assert np.allclose(sol.motor_angles, hand_angles(*POSE), rtol=0, atol=1e-12)
    assert sol.steps.tolist() == [hand_steps(t) for t in hand_angles(*POSE)]
    assert sol.steps.dtype == np.int64 and not sol.clamped and sol.scale == 1.0


def test_plate_points_of_given_points(kin):
    pts = [[0.0, 0.0, 0.0], [0.03, -0.02, 0.005], [-0.1, 0.07, 0.0]]
    got = kin.plate_points(*POSE, points=pts)
    assert np.allclose(got, [hand_plate_point(*POSE, p) for p in pts], rtol=0, atol=1e-15)
    # N poses at once: (N, M, 3)
    hs, rolls, pitches = [0.041, 0.03], [0.07, -0.2], [-0.11, 0.15]
    got = kin.plate_points(np.array(hs), np.array(rolls), np.array(pitches), points=pts)
    assert got.shape == (2, 3, 3)
    for n in range(2):
        assert np.allclose(got[n], [hand_plate_point(hs[n], rolls[n], pitches[n], p) for p in pts], rtol=0, atol=1e-15)
    # integer points: the plate centre sits at the commanded height plus the offset
    assert kin.plate_points(0.01, 0.0, 0.0, points=[[0, 0, 0]]).tolist() == [[0.0, 0.0, 0.01 + OFFSET]]


def test_other_float_types_are_computed_in_double(kin):
    """float32 and long double inputs give float64 results, the same as the float64 inputs."""
    r32 = np.array([0.1, -0.25, 0.3], np.float32)
    p32 = np.array([-0.3, 0.05, 0.2], np.float32)
    h32 = np.array([0.03775, 0.041, 0.03], np.float32)
    r64, p64, h64 = (x.astype(float) for x in (r32, p32, h32))
    rb = rotation_batch(r32, p32)
    assert rb.dtype == np.float64
    assert np.array_equal(rb, rotation_batch(r64, p64))
    assert np.allclose(rb, [rotation(float(a), float(b)) for a, b in zip(r64, p64)], rtol=0, atol=1e-15)
    pp = kin.plate_points(h32, r32, p32)
    assert pp.dtype == np.float64 and np.array_equal(pp, kin.plate_points(h64, r64, p64))
    pts = [[0.03, -0.02, 0.005], [-0.1, 0.07, 0.0]]
    for dtype in (np.float32, np.longdouble):
        got = kin.plate_points(*POSE, points=np.array(pts, dtype))
        assert got.dtype == np.float64
        assert np.array_equal(got, kin.plate_points(*POSE, points=np.array(pts, dtype).astype(float)))
    # 0.49999997 (float32) is below a half: 0 (in float32 arithmetic x + 0.5 would round up to 1)
    below_half = np.float32(0.49999997)
    assert float(below_half) < 0.5
    assert round_half_away(below_half) == 0.0
    assert round_half_away(np.array([-below_half, below_half, 2.5], np.float32)).tolist() == [0.0, 0.0, 3.0]
    # steps: in double, the angle as given
    steps = np.array([1234, -1484, 7], np.float32)
    per_rad = RIG.stepper.microsteps_per_rev / 360.0 * RIG.stepper.gear_ratio * 180.0 / math.pi
    ang = kin.steps_to_angles(steps)
    assert ang.dtype == np.float64
    assert np.allclose(ang, [math.radians(G.motor_origin_deg) - float(s) / per_rad for s in steps], rtol=0, atol=1e-15)
    # two float32 angles whose step value is within 2e-4 of a half (float32 arithmetic would cross it)
    a32 = np.array([1.239261507987976, 1.1930170059204102], np.float32)
    assert kin.angles_to_steps(a32).tolist() == [hand_steps(float(a)) for a in a32] == [-3373, -3251]


def test_steps_are_int64(kin):
    assert kin.solve(*POSE).steps.dtype == np.int64
    assert kin.angles_to_steps(np.array([0.1, 0.2])).dtype == np.int64
    assert kin.solve_batch([0.041, 0.03], 0.0, 0.0)["steps"].dtype == np.int64


def test_batch_keeps_the_input_shape(kin):
    h = np.array([[0.03, 0.035, 0.04], [0.045, 0.03775, 0.3]])  # the last one far out of reach
    out = kin.solve_batch(h, 0.05, np.array([-0.1, 0.0, 0.1]))
    assert out["leg_lengths"].shape == out["motor_angles"].shape == out["steps"].shape == (2, 3, 3)
    assert out["valid"].shape == (2, 3)
    assert out["valid"].tolist() == [[True, True, True], [True, True, False]]
    legs = np.array(hand_legs(0.045, 0.05, -0.1))
    assert np.allclose(out["leg_lengths"][1, 0], np.sqrt((legs * legs).sum(1)), rtol=0, atol=1e-15)
    assert np.allclose(out["motor_angles"][0, 2], hand_angles(0.04, 0.05, 0.1), rtol=0, atol=1e-12)
    assert out["steps"][1, 1].tolist() == [hand_steps(t) for t in hand_angles(0.03775, 0.05, 0.0)]
    assert np.isnan(out["motor_angles"][1, 2]).all() and out["steps"][1, 2].tolist() == [0, 0, 0]
    one = kin.solve_batch(*POSE)
    assert one["leg_lengths"].shape == one["motor_angles"].shape == one["steps"].shape == (3,)
    assert one["valid"].shape == () and bool(one["valid"])


# -------------------------------------------------- the edges of the workspace
H_STRETCH = 0.08231000000000001  # the plate this high, level: every leg exactly crank + rod long


def test_a_fully_stretched_leg_closes_at_90_deg():
    assert H_STRETCH + OFFSET == CRANK + ROD == 0.16 and hand_cos_arg(0.16) == 1.0
    k95 = Kinematics(rig_with(max_angle_deg=95.0))  # a travel that reaches 90 deg
    assert k95.solve(H_STRETCH, 0.0, 0.0).motor_angles.tolist() == [math.pi / 2] * 3
    out = k95.solve_batch([H_STRETCH, math.nextafter(H_STRETCH, 1.0)], 0.0, 0.0)
    assert out["valid"].tolist() == [True, False]
    assert out["motor_angles"][0].tolist() == [math.pi / 2] * 3
    # one float higher the legs cannot close: it is the workspace, not the travel
    with pytest.raises(WorkspaceError, match=r"leg A would need length 160\.00 mm, the crank and rod reach 40-160 mm$"):
        k95.solve(math.nextafter(H_STRETCH, 1.0), 0.0, 0.0)
    # the default travel stops at 80 deg: closed, but out of travel
    with pytest.raises(WorkspaceError) as err:
        Kinematics(RIG).solve(H_STRETCH, 0.0, 0.0)
    assert str(err.value) == ("pose height=82.31 mm roll=0.00 deg pitch=0.00 deg needs motor A at 90.00 deg, "
                              "outside its travel [-40.0, 80.0] deg")


def _degrees_exactly(a: float) -> float:
    """A float d with ``math.radians(d) == a``, searched ulp by ulp from ``math.degrees(a)``.

    One ulp of d maps to less than one ulp of a (d is 57x larger but at most 6 binades up), so such a
    d always lies within a few steps; ``math.degrees(a)`` itself need not be it.
    """
    d = math.degrees(a)
    for _ in range(64):
        r = math.radians(d)
        if r == a:
            return d
        d = math.nextafter(d, -math.inf if r > a else math.inf)
    raise AssertionError(f"no degree value maps to {a!r}")


def _first_degrees_past(a: float, d: float, direction: float) -> float:
    """The float nearest d, in ``direction``, whose radians lie strictly past a."""
    while math.radians(d) == a:
        d = math.nextafter(d, direction)
    return d


def test_travel_limits_are_inclusive(kin):
    """A motor exactly at a travel limit is inside it (scalar and batch alike); one ulp past it is not."""
    a = float(kin.home.motor_angles[0])
    assert kin.home.motor_angles.tolist() == [a] * 3  # the three legs alike at a level plate
    d = _degrees_exactly(a)  # a limit of d degrees is exactly the home angle
    for limits in ({"max_angle_deg": d}, {"min_angle_deg": d}):
        k = Kinematics(rig_with(**limits))  # the home pose passes the check at construction
        assert k.solve(HOME_H, 0.0, 0.0).motor_angles.tolist() == [a] * 3
        assert bool(k.solve_batch(HOME_H, 0.0, 0.0)["valid"])
    below = _first_degrees_past(a, d, -math.inf)
    assert math.radians(below) < a
    with pytest.raises(ConfigError):
        Kinematics(rig_with(max_angle_deg=below))
    above = _first_degrees_past(a, d, math.inf)
    assert math.radians(above) > a
    with pytest.raises(ConfigError):
        Kinematics(rig_with(min_angle_deg=above))


def test_unreachable_pose_message_names_the_leg_and_the_reach(kin):
    roll = math.radians(40.0)
    lengths = [math.sqrt(sum(c * c for c in leg)) for leg in hand_legs(HOME_H, roll, 0.0)]
    # roll about x: leg A (on the x axis) keeps its length, B rises past crank + rod, C sinks
    assert abs(hand_cos_arg(lengths[0])) < 1.0 and hand_cos_arg(lengths[1]) > 1.0
    with pytest.raises(WorkspaceError) as err:
        kin.solve(HOME_H, roll, 0.0)
    assert str(err.value) == (f"pose height=37.75 mm roll=40.00 deg pitch=0.00 deg is outside the workspace: "
                              f"leg B would need length {lengths[1] * 1000:.2f} mm, the crank and rod reach 40-160 mm")
    # a rig with a 100 mm crank on a 1000 mm rod (and a 1000 mm offset) reaches 900-1100 mm
    big = Kinematics(from_dict({"geometry": {"rod_mm": 1000.0, "crank_mm": 100.0, "height_offset_mm": 1000.0}}))
    with pytest.raises(WorkspaceError) as err:
        big.solve(0.2, 0.0, 0.0)
    assert str(err.value) == ("pose height=200.00 mm roll=0.00 deg pitch=0.00 deg is outside the workspace: "
                              "leg A would need length 1200.00 mm, the crank and rod reach 900-1100 mm")


def test_non_finite_pose_is_refused_by_name(kin):
    for pose, text in (((math.nan, 0.0, 0.0), "height=nan roll=0.0 pitch=0.0"),
                       ((0.04, math.inf, -0.5), "height=0.04 roll=inf pitch=-0.5")):
        with pytest.raises(WorkspaceError) as err:
            kin.solve(*pose)
        assert str(err.value) == f"pose must be finite, got {text}"


def test_a_home_pose_out_of_travel_is_a_config_error():
    with pytest.raises(ConfigError) as err:
        Kinematics(rig_with(max_angle_deg=20.0))  # home needs 30 deg
    assert str(err.value) == ("geometry.home_height_mm: pose height=37.75 mm roll=0.00 deg pitch=0.00 deg needs "
                              "motor A at 30.00 deg, outside its travel [-40.0, 20.0] deg")


@pytest.mark.parametrize("pose", [(0.04, 0.6, 0.3), (0.042, 0.3, 0.6), (HOME_H, -0.5, -0.4)])
def test_clamp_is_the_bisected_edge_along_the_direction(pose, kin):
    """50 halvings of [0, 1]: the scale is a multiple of 2^-50, reachable, and the next one is not."""
    h, roll, pitch = pose
    sol = kin.solve(h, roll, pitch, clamp=True)
    s = sol.scale
    assert sol.clamped and 0.0 < s < 1.0 and (s * 2.0 ** 50).is_integer()
    edge = kin.solve(h, roll * s, pitch * s)
    for name in ("legs", "leg_lengths", "motor_angles", "steps"):
        assert np.array_equal(getattr(sol, name), getattr(edge, name)), name
    nxt = s + 2.0 ** -50
    with pytest.raises(WorkspaceError):
        kin.solve(h, roll * nxt, pitch * nxt)


@pytest.mark.parametrize("height,direction", [(0.045, math.pi / 2), (0.03, 2.0), (None, -0.7)])
def test_max_tilt_is_the_last_reachable_float(height, direction, kin):
    t = kin.max_tilt(height, direction)
    h = HOME_H if height is None else height
    c, s = math.cos(direction), math.sin(direction)
    kin.solve(h, c * t, s * t)
    t_next = math.nextafter(t, 1.0)
    with pytest.raises(WorkspaceError):
        kin.solve(h, c * t_next, s * t_next)


# ----------------------------------------------------------------- jacobian
@pytest.mark.parametrize("pose", [POSE, (0.03, -0.2, 0.1), (HOME_H, 0.0, 0.0)])
def test_jacobian_is_the_derivative_of_the_hand_ik(pose, kin):
    jac = kin.jacobian(*pose)
    assert jac.shape == (3, 3)
    assert np.allclose(jac, hand_jacobian(*pose), rtol=1e-6, atol=1e-7)


def test_jacobian_at_integer_arguments(kin):
    assert np.array_equal(kin.jacobian(0, 0, 0), kin.jacobian(0.0, 0.0, 0.0))
    # a level plate: leg A's joint is on the roll axis, its angle does not move with roll
    assert kin.jacobian(0, 0, 0)[0, 1] == 0.0


def test_level_pose_takes_the_level_error_off():
    rig = from_dict({"plate": {"level_offset_roll_deg": 1.0, "level_offset_pitch_deg": -0.5}})
    assert level_pose(rig) == (0.03775, -math.radians(1.0), math.radians(0.5))


# ------------------------------------------------------------------ forward
def test_forward_from_an_integer_guess(kin):
    pose = (0.001, 0.02, -0.01)
    got = kin.forward(hand_angles(*pose), guess=(0, 0, 0))
    assert np.allclose(got, pose, rtol=0, atol=1e-9)


def test_forward_returns_an_exact_guess_as_it_is(kin):
    assert kin.forward(hand_angles(*POSE), guess=POSE, max_iter=0) == POSE


def test_forward_target_in_long_double(kin):
    target = hand_angles(*POSE)
    assert kin.forward(np.array(target, np.longdouble)) == kin.forward(target)


def test_forward_refuses_a_guess_at_the_workspace_edge(kin):
    """Within the finite-difference step of a fully stretched leg: the Jacobian cannot be formed."""
    guess = (H_STRETCH - 5e-8, 0.0, 0.0)
    target = hand_angles(HOME_H, 0.0, 0.0)
    text = "forward kinematics left the workspace; the motor angles do not correspond to a reachable pose"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and numpy's invalid-value warnings stay silenced
        for max_iter in (1, 50):
            with pytest.raises(WorkspaceError) as err:
                kin.forward(target, guess=guess, max_iter=max_iter)
            assert str(err.value) == text


def test_forward_reports_the_residual_it_stopped_at(kin):
    start = (0.035, 0.0, 0.05)
    want = max(abs(a - b) for a, b in zip(hand_angles(*start), hand_angles(*POSE)))
    assert 0.01 < want < 1.0
    with pytest.raises(WorkspaceError) as err:
        kin.forward(hand_angles(*POSE), guess=start, max_iter=0)
    assert str(err.value) == f"forward kinematics did not converge (residual {want:.2e} rad)"


def test_forward_residual_bound_is_strict(kin):
    """A residual of exactly 1e-10 rad is refused, one just below is accepted."""
    h0 = 0.00231000000000002  # a level plate with every leg sqrt(f^2 - s^2) = 80 mm long
    assert abs(hand_angles(h0, 0.0, 0.0)[0]) < 1e-15
    zero = (h0, 0.0, 0.0)
    assert kin.solve_batch(*zero)["motor_angles"].tolist() == [0.0] * 3
    assert reported_residual(kin, [-1e-10] * 3, zero, 0) == 1e-10
    just_below = math.nextafter(1e-10, 0.0)
    assert kin.forward([-just_below] * 3, guess=zero, max_iter=0) == zero


def test_forward_stops_only_on_a_step_shorter_than_tol(kin):
    """From (0, 0, 0) the first step is the first iterate itself, so its length is known exactly."""
    origin = (0.0, 0.0, 0.0)
    target = hand_angles(1e-7, 1e-7, -1e-7)
    x1 = kin.forward(target, guess=origin, max_iter=1)
    tol = max(abs(v) for v in x1)
    x2 = kin.forward(target, guess=origin, max_iter=2)
    assert x2 != x1  # the second step moves it
    assert kin.forward(target, guess=origin, tol=math.nextafter(tol, 1.0), max_iter=2) == x1
    assert kin.forward(target, guess=origin, tol=tol, max_iter=2) == x2


def test_forward_damped_steps_never_increase_the_residual(kin):
    """Far from any solution the full Newton step would raise the residual: it is halved instead."""
    target, guess = [0.402, -0.577, -0.145], (-0.0372, 0.938, -0.751)
    first = max(abs(a - b) for a, b in zip(hand_angles(*guess), target))
    full = np.array(guess) + np.linalg.solve(hand_jacobian(*guess), np.array(target) - hand_angles(*guess))
    assert max(abs(a - b) for a, b in zip(hand_angles(*full), target)) > 1.2 * first  # 0.89 rad against 0.69
    res = [reported_residual(kin, target, guess, n) for n in range(4)]
    assert res[0] == pytest.approx(first, rel=1e-2)
    assert all(b <= a for a, b in zip(res, res[1:])), res


@pytest.mark.parametrize("halvings", [30, 31])
def test_forward_halves_a_step_thirty_times_at_most(halvings, kin):
    """A target one (huge) linear height step from home: 0.033 m after `halvings` halvings is inside
    (0.066 m is not). After 30 halvings the step is taken as it is: with 31 needed it leaves the
    workspace, and the next iteration says so."""
    assert not hand_inside_level(HOME_H + 2 * 0.033) and hand_inside_level(HOME_H + 0.033)
    target = [hand_angles(HOME_H, 0.0, 0.0)[0] + level_rate() * 0.033 * 2.0 ** halvings] * 3
    with pytest.raises(WorkspaceError) as err:
        kin.forward(target, max_iter=2)
    if halvings == 30:
        assert str(err.value).startswith("forward kinematics did not converge")
    else:
        assert str(err.value) == ("forward kinematics left the workspace; the motor angles do not correspond "
                                  "to a reachable pose")


def test_forward_default_cap_is_fifty_iterations(kin):
    """tol = 0 never stops early: the default runs its 50 Newton iterations (one Jacobian each)."""
    calls = []
    residual_and_jacobian = kin._residual_and_jacobian

    def counted(*args, **kwargs):
        calls.append(args)
        return residual_and_jacobian(*args, **kwargs)

    kin._residual_and_jacobian = counted
    assert kin.forward(hand_angles(*POSE), guess=POSE, tol=0.0) == pytest.approx(POSE, abs=1e-14)
    assert len(calls) == 50
