"""BallModel's terms one at a time (found by mutation testing): the frame terms and the normal force
against their vector definition, rolling resistance along any direction and under a lighter or
vanishing normal force, the static zone and its breakaway, and the friction the rolling needs."""

import math

import numpy as np
import pytest

from ballplate.core.config import G
from ballplate.sim.ball import BallModel, _accel

K, R, THICK, MU = 0.4, 0.02, 0.003, 0.05
LEVEL = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)  # ex, ey, ez, wx, wy, wz, hdot


def test_frame_terms_and_normal_force_are_their_vector_definition():
    rng = np.random.default_rng(4)
    pz = R + THICK
    for _ in range(50):
        x, y, vx, vy, sz = rng.normal(0, 0.1, 5)
        e = rng.normal(0, 1, 3)
        e /= np.linalg.norm(e)
        w, dw = rng.normal(0, 2, 3), rng.normal(0, 20, 3)
        grav = G + rng.normal(0, 1)
        ax, ay, bz, dsz, bx, by = _accel(x, y, vx, vy, sz, *e, *w, *dw, grav, K, R, pz)
        p, v = np.array([x, y, pz]), np.array([vx, vy, 0.0])
        B = grav * e + 2 * np.cross(w, v) + np.cross(dw, p) + np.cross(w, np.cross(w, p))
        assert np.allclose((bx, by, bz), B, atol=1e-12)
        assert (1 + K) * ax == pytest.approx(-B[0] - K * R * dw[1] + K * w[2] * vy + K * R * w[0] * sz, abs=1e-12)
        assert (1 + K) * ay == pytest.approx(-B[1] + K * R * dw[0] - K * w[2] * vx + K * R * w[1] * sz, abs=1e-12)
        assert dsz == pytest.approx(-dw[2] - (w[0] * vx + w[1] * vy) / R, abs=1e-12)


@pytest.mark.parametrize("v", [(0.0, 0.2), (0.0, -0.2), (0.12, -0.16)])
def test_rolling_resistance_decelerates_along_the_velocity_in_any_direction(v):
    model = BallModel(G, K, R, THICK, MU)
    h = 0.01
    x, y, vx, vy, _ = model.step((0.0, 0.0, *v, 0.0), LEVEL, LEVEL, h)
    decel = MU * G / (1 + K)
    speed = math.hypot(*v)
    u = (v[0] / speed, v[1] / speed)
    assert (vx, vy) == pytest.approx((v[0] - decel * h * u[0], v[1] - decel * h * u[1]), abs=1e-12)
    assert (x, y) == pytest.approx((v[0] * h - 0.5 * decel * h * h * u[0], v[1] * h - 0.5 * decel * h * h * u[1]),
                                   abs=1e-12)


@pytest.mark.parametrize("hddot", [-9.0, -12.0])
def test_the_resistance_follows_the_normal_force_and_vanishes_without_one(hddot):
    # the plate accelerating downward: the normal force per mass is g + h'' (0.81, or none at all)
    model = BallModel(G, K, R, THICK, MU)
    h = 0.01
    p0 = LEVEL
    p1 = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, hddot * h)
    _, _, vx, vy, _ = model.step((0.0, 0.0, 0.0, 0.2, 0.0), p0, p1, h)
    decel = MU * max(G + hddot, 0.0) / (1 + K)
    assert vx == 0.0 and vy == pytest.approx(0.2 - decel * h, abs=1e-12)


def test_a_stuck_ball_only_follows_the_plate_spin():
    model = BallModel(G, K, R, THICK, MU)
    h = 0.01
    p1 = (0.0, 0.0, 1.0, 0.0, 0.0, 0.5, 0.0)  # the plate spins up about its normal
    out = model.step((0.0, 0.0, 0.0, 0.0, 0.3), LEVEL, p1, h)  # at the centre: no Euler push
    assert out == (0.0, 0.0, 0.0, 0.0, pytest.approx(0.3 - 0.5, abs=1e-12))


def test_breakaway_from_rest_accelerates_by_the_excess_over_the_resistance_along_the_pull():
    model = BallModel(G, K, R, THICK, MU)
    h = 0.01
    tilt = math.radians(8.0)
    direction = math.radians(35.0)
    # e = R^T z for a plate tilted by `tilt` about the axis perpendicular to `direction`
    ex, ey = -math.sin(tilt) * math.cos(direction), -math.sin(tilt) * math.sin(direction)
    ez = math.cos(tilt)
    plate = (ex, ey, ez, 0.0, 0.0, 0.0, 0.0)
    _, _, vx, vy, _ = model.step((0.0, 0.0, 0.0, 0.0, 0.0), plate, plate, h)
    free = G * math.sin(tilt) / (1 + K)
    drag = MU * G * ez / (1 + K)
    assert free > drag
    assert math.hypot(vx, vy) == pytest.approx((free - drag) * h, rel=1e-9)
    assert math.atan2(vy, vx) == pytest.approx(direction, abs=1e-9)


@pytest.mark.parametrize("roll_deg", [3.0, -6.0])
def test_the_friction_the_rolling_needs_is_k_over_1_plus_k_tan_tilt(roll_deg):
    model = BallModel(G, K, R, THICK, 0.0)
    tilt = math.radians(roll_deg)
    plate = (0.0, math.sin(tilt), math.cos(tilt), 0.0, 0.0, 0.0, 0.0)  # a roll: the pull is along y
    model.step((0.0, 0.0, 0.0, 0.0, 0.0), plate, plate, 0.01)
    assert model.max_friction == pytest.approx(K / (1 + K) * math.tan(abs(tilt)), rel=1e-9)


def test_a_light_normal_force_still_gives_a_finite_friction_need():
    model = BallModel(G, K, R, THICK, 0.0)
    h = 0.01
    tilt = math.radians(3.0)
    p0 = (0.0, math.sin(tilt), math.cos(tilt), 0.0, 0.0, 0.0, 0.0)
    p1 = (0.0, math.sin(tilt), math.cos(tilt), 0.0, 0.0, 0.0, -9.0 * h)  # normal force 0.81 g-units
    model.step((0.0, 0.0, 0.0, 0.0, 0.0), p0, p1, h)
    assert model.max_friction == pytest.approx(K / (1 + K) * math.tan(tilt), rel=1e-9)


def test_without_a_normal_force_the_friction_need_is_infinite():
    model = BallModel(G, K, R, THICK, 0.0)
    h = 0.01
    p1 = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -12.0 * h)  # the plate falls faster than the ball
    model.step((0.0, 0.0, 0.1, 0.0, 0.0), LEVEL, p1, h)
    assert model.max_friction == math.inf
