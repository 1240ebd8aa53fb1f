"""Kinematics against the paper's sketch, the IK/FK round trip, and the workspace."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from ballplate.core.config import G, load_rig
from ballplate.core.errors import WorkspaceError
from ballplate.geometry.kinematics import Kinematics, rotation, round_half_away, sketch_inputs_to_tilt

RIG = load_rig()


@pytest.fixture
def kin():
    """A Kinematics built inside each test (one built at import would be out of reach of the
    mutation runner's switch, so a mutant of its constructor would go unseen)."""
    return Kinematics(RIG)


def sketch_theta(leg, H, xe, ye, b=125.0, p=125.0, f=100.0, s=60.0):
    """Plant::theta of the paper's InverseKinematics.cpp, term by term (mm, degrees)."""
    coeff = 7.0 / (5.0 * G)
    hz = H + 77.69
    alpha = ye * coeff * math.pi / 180.0
    beta = xe * coeff * math.pi / 180.0
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    r3 = math.sqrt(3.0) / 2.0
    eff = [(p, 0.0), (-0.5 * p, r3 * p), (-0.5 * p, -r3 * p)]
    base = [(p, 0.0), (-0.5 * p, r3 * p), (-0.5 * p, -r3 * p)]  # the sketch uses p here too
    ex, ey = eff[leg]
    bx, by = base[leg]
    if leg == 0:
        nx = ex * cb - bx
        nz = hz - ex * sb
        length = math.sqrt(nx * nx + nz * nz)
    else:
        nx = ex * cb + ey * sb * sa - bx
        ny = ey * ca - by
        nz = hz - ex * sb + ey * cb * sa
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
    angle = math.pi / 2 - math.acos((length * length + s * s - f * f) / (2 * s * length))
    return angle * 180.0 / math.pi


def sketch_pos(theta_deg):
    """pos[i] = round((angleOrigin - theta) * angleToStep * gearRatio), Arduino round."""
    x = (-2.24 - theta_deg) * (3200.0 / 360.0) * 5.18
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


GRID = [(h, nx, ny) for h in (30.0, 37.75, 45.0)
        for nx in np.linspace(-80, 80, 9) for ny in np.linspace(-80, 80, 9)]


@pytest.mark.parametrize("hz,nx,ny", GRID)
def test_ik_reproduces_the_sketch(hz, nx, ny, kin):
    roll, pitch = sketch_inputs_to_tilt(nx, ny)
    sol = kin.solve(hz / 1000.0, roll, pitch)
    for leg in range(3):
        theta = sketch_theta(leg, hz, nx, ny)
        assert sol.motor_deg[leg] == pytest.approx(theta, abs=1e-9)
        assert int(sol.steps[leg]) == sketch_pos(theta)


def test_home_pose_matches_sketch_home(kin):
    sol = kin.solve(0.03775, 0.0, 0.0)
    assert list(sol.steps) == [sketch_pos(sketch_theta(i, 37.75, 0, 0)) for i in range(3)]
    assert np.allclose(sol.leg_lengths, 0.11544)


def test_rotation_is_ry_times_rx():
    a, b = 0.1, -0.2
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    assert np.allclose(rotation(a, b), ry @ rx)


def test_round_half_away_from_zero():
    assert list(round_half_away([0.5, 1.5, 2.5, -0.5, -2.5, 2.4999])) == [1, 2, 3, -1, -3, 2]


@settings(max_examples=200, deadline=None)
@given(h=st.floats(0.025, 0.05), roll=st.floats(-0.2, 0.2), pitch=st.floats(-0.2, 0.2))
def test_forward_inverse_round_trip(h, roll, pitch):
    kin = Kinematics(RIG)
    try:
        angles = kin.motor_angles(h, roll, pitch)
    except WorkspaceError:
        assume(False)
    h2, r2, p2 = kin.forward(angles)
    assert abs(h2 - h) < 1e-9 and abs(r2 - roll) < 1e-9 and abs(p2 - pitch) < 1e-9


def test_batch_matches_scalar_and_flags_invalid(kin):
    rng = np.random.default_rng(0)
    h = rng.uniform(0.03, 0.045, 200)
    r = rng.uniform(-0.3, 0.3, 200)
    p = rng.uniform(-0.3, 0.3, 200)
    r[0] = 1.0  # far outside the workspace
    out = kin.solve_batch(h, r, p)
    assert not out["valid"][0]
    assert out["steps"][0].tolist() == [0, 0, 0]
    assert not np.isnan(out["steps"]).any()
    outside = []
    for i in range(1, 200):
        try:
            sol = kin.solve(h[i], r[i], p[i])
        except WorkspaceError:
            outside.append(i)  # the scalar path refuses it: the batch flags it, with zero steps
            assert not out["valid"][i] and out["steps"][i].tolist() == [0, 0, 0]
            continue
        assert out["valid"][i]
        assert np.allclose(out["motor_angles"][i], sol.motor_angles, atol=1e-12)
        assert out["steps"][i].tolist() == sol.steps.tolist()
    # +-0.3 rad (17 deg) on each axis, up to 24 deg together, at 30-45 mm: past the workspace edge in
    # 11 of these 199 poses; the other 188 are compared value by value
    assert len(outside) == 11 and int(out["valid"].sum()) == 188


def test_outside_workspace_is_an_error_not_nan(kin):
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        kin.solve(0.03775, math.radians(40), 0.0)


def test_clamp_returns_a_reachable_flagged_pose(kin):
    sol = kin.solve(0.03775, math.radians(40), 0.0, clamp=True)
    assert sol.clamped
    assert np.all(np.isfinite(sol.motor_angles))
    # the tilt is scaled back along its direction to the edge of the workspace, not anywhere reachable
    assert 0.0 < sol.scale < 1.0
    edge = math.radians(40) * sol.scale
    assert np.allclose(sol.motor_angles, kin.solve(0.03775, edge, 0.0).motor_angles)
    with pytest.raises(WorkspaceError):
        kin.solve(0.03775, edge * 1.001, 0.0)


def test_max_tilt_is_reachable_and_boundary(kin):
    t = kin.max_tilt()
    kin.solve(RIG.geometry.home_height, t * 0.999, 0.0)
    with pytest.raises(WorkspaceError):
        kin.solve(RIG.geometry.home_height, t * 1.01, 0.0)
    assert math.degrees(t) > RIG.loop.max_tilt_deg  # the safety limit sits inside the workspace


def test_steps_angles_inverse(kin):
    steps = np.array([-1484, 0, 2500])
    assert np.array_equal(kin.angles_to_steps(kin.steps_to_angles(steps)), steps)


def test_travel_limits_are_the_steps_of_the_crank_angle_limits(kin):
    """Steps fall as the crank angle rises: the low limit is the largest angle, the high the smallest."""
    from ballplate.geometry.kinematics import travel_limits_steps

    lo, hi = travel_limits_steps(RIG)
    assert lo.shape == hi.shape == (3,) and np.all(lo < hi)
    step = abs(float(kin.steps_to_angles(np.ones(3))[0] - kin.steps_to_angles(np.zeros(3))[0]))
    assert np.all(np.abs(kin.steps_to_angles(lo) - math.radians(RIG.stepper.max_angle_deg)) <= step)
    assert np.all(np.abs(kin.steps_to_angles(hi) - math.radians(RIG.stepper.min_angle_deg)) <= step)
    home = np.asarray(kin.home.steps)
    assert np.all(lo <= home) and np.all(home <= hi)


def test_the_home_pose_is_the_configs_home_height_level(kin):
    sol = kin.solve(RIG.geometry.home_height_mm / 1000.0, 0.0, 0.0)
    assert list(kin.home.steps) == list(sol.steps)
    assert list(kin.home.steps) == [sketch_pos(sketch_theta(i, RIG.geometry.home_height_mm, 0, 0)) for i in range(3)]
