"""Ball-on-plate physics against closed forms and an independent inertial-frame solver."""

import dataclasses
import math

import numpy as np
import pytest

from ballplate.core.config import G, RigConfig
from ballplate.geometry.kinematics import Kinematics, rotation
from ballplate.sim import SimRig
from ballplate.sim.ball import BallModel


def rig_with(rolling_resistance=0.0, hollow=False, thickness_mm=0.0):
    rig = RigConfig()
    return rig.replace(
        ball=dataclasses.replace(rig.ball, rolling_resistance=rolling_resistance, hollow=hollow),
        geometry=dataclasses.replace(rig.geometry, plate_thickness_mm=thickness_mm))


def tilt_and_settle(sim, roll_deg, pitch_deg, t_settle=0.6):
    kin = Kinematics(sim.rig)
    steps = kin.solve(sim.rig.geometry.home_height, math.radians(roll_deg),
                      math.radians(pitch_deg)).steps
    sim.set_step_targets(tuple(int(s) for s in steps))
    sim.advance_to(t_settle)
    assert sim.state.steps == tuple(int(s) for s in steps)


@pytest.mark.parametrize("mu", [0.0, 0.002])
def test_level_plate_keeps_resting_ball_still(mu):
    sim = SimRig(rig_with(mu), start_xy=(0.05, -0.03))
    for i in range(1, 301):
        sim.advance_to(i / 60)
    s = sim.state
    # the quantised home pose is level to ~1e-20 rad; the ball must not creep
    assert abs(s.x - 0.05) < 1e-12 and abs(s.y + 0.03) < 1e-12
    assert abs(s.vx) < 1e-15 and abs(s.vy) < 1e-15 and not s.lost
    if mu > 0:  # the static zone holds it exactly
        assert s.vx == 0.0 and s.vy == 0.0


@pytest.mark.parametrize("hollow, gain", [(False, 5 / 7), (True, 3 / 5)])
@pytest.mark.parametrize("axis", ["pitch+", "pitch-", "roll+", "roll-"])
def test_fixed_tilt_acceleration(hollow, gain, axis):
    sim = SimRig(rig_with(0.0, hollow), start_xy=(0.0, 0.0))
    tilt = 2.5 if axis.endswith("+") else -2.5
    roll, pitch = (0.0, tilt) if axis.startswith("pitch") else (tilt, 0.0)
    tilt_and_settle(sim, roll, pitch)
    s0 = sim.state
    # downhill, from the mechanism's own geometry: which plate edge is lower?
    kin = Kinematics(sim.rig)
    edge = kin.plate_points(s0.height, s0.roll, s0.pitch, np.array([[0.1, 0, 0], [0, 0.1, 0]]))
    downhill = -np.sign(edge[:, 2] - (s0.height + kin.height_offset))
    sim.advance_to(1.1)
    s1 = sim.state
    ax = (s1.vx - s0.vx) / 0.5
    ay = (s1.vy - s0.vy) / 0.5
    expect_x = gain * G * math.sin(s0.pitch)
    expect_y = -gain * G * math.cos(s0.pitch) * math.sin(s0.roll)
    assert ax == pytest.approx(expect_x, rel=1e-9, abs=1e-12)
    assert ay == pytest.approx(expect_y, rel=1e-9, abs=1e-12)
    a_main = ax if axis.startswith("pitch") else ay
    d_main = downhill[0] if axis.startswith("pitch") else downhill[1]
    assert np.sign(a_main) == d_main
    # the pose is the step-quantised one, within 1e-4 rad of the request
    assert abs(a_main) == pytest.approx(gain * G * math.sin(math.radians(2.5)), rel=5e-3)
    # positions follow the same constant acceleration exactly
    assert s1.x - s0.x == pytest.approx(s0.vx * 0.5 + 0.5 * ax * 0.25, rel=1e-9, abs=1e-12)


def test_rolling_resistance_stops_ball_at_closed_form_distance():
    mu = 0.004
    sim = SimRig(rig_with(mu), start_xy=(-0.1, 0.0), start_v=(0.1, 0.0))
    decel = mu * G * 5 / 7
    t_stop = 0.1 / decel
    sim.advance_to(t_stop + 0.5)
    s = sim.state
    assert s.vx == 0.0 and s.vy == 0.0
    assert s.x - (-0.1) == pytest.approx(0.1 ** 2 / (2 * decel), rel=2e-3)
    sim.advance_to(t_stop + 2.0)
    assert sim.state.x == s.x  # stays stopped


def test_static_zone_holds_below_breakaway_tilt_only():
    mu = 0.002
    breakaway = math.degrees(math.asin(mu / math.sqrt(1 + mu * mu)))  # tan(tilt) = mu
    for tilt, moves in [(0.6 * breakaway, False), (3 * breakaway, True)]:
        sim = SimRig(rig_with(mu), start_xy=(0.0, 0.0))
        tilt_and_settle(sim, 0.0, tilt)
        x0 = sim.state.x
        sim.advance_to(2.0)
        assert (abs(sim.state.x - x0) > 1e-3) == moves


def test_ball_past_rim_is_lost_and_stays_lost():
    rig = rig_with(0.0)
    sim = SimRig(rig, start_xy=(0.15, 0.0), start_v=(0.5, 0.0))
    sim.advance_to(0.5)
    s = sim.state
    assert s.lost
    assert 0 < math.hypot(s.x, s.y) - rig.geometry.plate_radius < 0.55 * sim.dt
    tilt_and_settle(sim, 0.0, -3.0, t_settle=1.5)  # tilting back does not bring it back
    assert sim.state.lost and sim.state.x == s.x


def test_push_adds_velocity():
    sim = SimRig(rig_with(0.0), start_xy=(0.0, 0.0))
    sim.advance_to(0.1)
    sim.push(0.1, -0.05)
    sim.advance_to(0.6)
    s = sim.state
    assert (s.vx, s.vy) == pytest.approx((0.1, -0.05), abs=1e-12)
    assert (s.x, s.y) == pytest.approx((0.05, -0.025), abs=1e-12)


def test_chunking_of_time_does_not_change_the_run():
    def run(chunks):
        sim = SimRig(rig_with(0.002), start_xy=(0.08, 0.02))
        kin = Kinematics(sim.rig)
        cmds = {0.0: (1.0, -2.0), 0.25: (-3.0, 1.0), 0.5: (0.5, 0.5)}
        for t in chunks:
            sim.advance_to(t)
            for tc, (r, p) in cmds.items():
                if abs(t - tc) < 1e-12:
                    sim.set_step_targets(tuple(int(v) for v in kin.solve(
                        kin.home_height, math.radians(r), math.radians(p)).steps))
        return sim.state

    coarse = run([0.0, 0.25, 0.5, 1.0])
    fine = run([0.0] + [i * 0.0125 for i in range(1, 81)])
    assert coarse == fine


def test_turntable_circle_at_two_sevenths_rate():
    """A ball on a plate spinning about its normal circles at k/(1+k) of the spin (inertial)."""
    omega, r = 3.0, 0.02
    model = BallModel(G, 0.4, r, 0.0, 0.0)
    plate = (0.0, 0.0, 1.0, 0.0, 0.0, omega, 0.0)
    ball = (0.05, 0.0, 0.0, 0.1, 0.0)  # plate-frame velocity
    dt = 1e-4
    t_end = 2.0
    for _ in range(int(round(t_end / dt))):
        ball = model.step(ball, plate, plate, dt)
    # inertial velocity rotates at rate (2/7) omega with constant magnitude
    x, y, vx, vy = ball[:4]
    c, s = math.cos(omega * t_end), math.sin(omega * t_end)
    v_in = (c * (vx - omega * y) - s * (vy + omega * x), s * (vx - omega * y) + c * (vy + omega * x))
    v0 = (0.0, 0.1 + omega * 0.05)
    ang = math.atan2(v_in[1], v_in[0]) - math.atan2(v0[1], v0[0])
    ang = (ang + math.pi) % (2 * math.pi) - math.pi
    expected = (2 / 7 * omega * t_end + math.pi) % (2 * math.pi) - math.pi
    assert ang == pytest.approx(expected, abs=1e-6)
    assert math.hypot(*v_in) == pytest.approx(math.hypot(*v0), rel=1e-6)


# ---------------------------------------------------------------- independent solver

def _plate_motion(t):
    """A vigorous prescribed plate motion: roll, pitch (rad), joint-plane height (m)."""
    roll = 0.06 * math.sin(2 * math.pi * 1.3 * t) + 0.02
    pitch = 0.05 * math.sin(2 * math.pi * 2.1 * t + 0.7)
    height = 0.1 + 0.01 * math.sin(2 * math.pi * 1.7 * t)
    return roll, pitch, height


def _omega_base(t, h=1e-5):
    """Plate angular velocity in the base frame from R(t) by central differences."""
    Rp = rotation(*_plate_motion(t + h)[:2])
    Rm = rotation(*_plate_motion(t - h)[:2])
    R = rotation(*_plate_motion(t)[:2])
    W = (Rp - Rm) / (2 * h) @ R.T
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def _inertial_rhs(t, y, k, r, pz):
    """Newton-Euler in the base frame with the rolling constraint, no rotating frame at all."""
    c, Om = y[:3], y[3:]
    roll, pitch, hgt = _plate_motion(t)
    R = rotation(roll, pitch)
    n = R[:, 2]
    O = np.array([0, 0, hgt])
    hh = 1e-4
    vO = np.array([0, 0, (_plate_motion(t + hh)[2] - _plate_motion(t - hh)[2]) / (2 * hh)])
    aO = np.array([0, 0, (_plate_motion(t + hh)[2] - 2 * hgt + _plate_motion(t - hh)[2]) / hh ** 2])
    w = _omega_base(t)
    dw = (_omega_base(t + hh) - _omega_base(t - hh)) / (2 * hh)
    cdot = vO + np.cross(w, c - O) + r * np.cross(Om - w, n)
    K = (aO + np.cross(dw, c - O) + np.cross(w, cdot - vO) - r * np.cross(dw, n)
         + r * np.cross(Om - w, np.cross(w, n)))
    # I Om' = -r n x m (K + r Om' x n + g z), I = k m r^2
    A = (k + 1) * r * r * np.eye(3) - r * r * np.outer(n, n)
    rhs = -r * np.cross(n, K + np.array([0, 0, G]))
    dOm = np.linalg.solve(A, rhs)
    return np.concatenate([cdot, dOm])


@pytest.mark.parametrize("k, thickness", [(0.4, 0.0), (2 / 3, 0.006)])
def test_rotating_frame_terms_match_inertial_newton_euler(k, thickness):
    r = 0.02
    pz = r + thickness
    x0, y0, vx0, vy0 = 0.06, -0.04, 0.05, 0.08
    # initial inertial state: centre and angular velocity consistent with rolling
    roll, pitch, hgt = _plate_motion(0.0)
    R = rotation(roll, pitch)
    n = R[:, 2]
    O = np.array([0, 0, hgt])
    c = O + R @ np.array([x0, y0, pz])
    w = _omega_base(0.0)
    # plate-frame rolling velocity -> relative angular velocity (no spin about n)
    v_rel = R @ np.array([vx0, vy0, 0.0])
    Om = w + np.cross(n, v_rel) / r
    y = np.concatenate([c, Om])
    dt, t_end = 1e-3, 0.8
    t = 0.0
    for _ in range(int(round(t_end / dt))):  # RK4
        k1 = _inertial_rhs(t, y, k, r, pz)
        k2 = _inertial_rhs(t + dt / 2, y + dt / 2 * k1, k, r, pz)
        k3 = _inertial_rhs(t + dt / 2, y + dt / 2 * k2, k, r, pz)
        k4 = _inertial_rhs(t + dt, y + dt * k3, k, r, pz)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    roll, pitch, hgt = _plate_motion(t_end)
    R = rotation(roll, pitch)
    ref = R.T @ (y[:3] - np.array([0, 0, hgt]))
    assert ref[2] == pytest.approx(pz, abs=1e-7)  # the reference keeps the ball on the plate

    # the simulator's plate-frame model driven by the same motion
    model = BallModel(G, k, r, thickness, 0.0)

    def plate_tuple(tt):
        ro, pi_, _ = _plate_motion(tt)
        Rt = rotation(ro, pi_)
        wb = Rt.T @ _omega_base(tt)
        hd = (_plate_motion(tt + 1e-5)[2] - _plate_motion(tt - 1e-5)[2]) / 2e-5
        e = Rt.T @ np.array([0, 0, 1.0])
        return (e[0], e[1], e[2], wb[0], wb[1], wb[2], hd)

    ball = (x0, y0, vx0, vy0, 0.0)
    h = 1 / 960
    p0 = plate_tuple(0.0)
    for i in range(1, int(round(t_end / h)) + 1):
        p1 = plate_tuple(i * h)
        ball = model.step(ball, p0, p1, h)
        p0 = p1
    assert ball[0] == pytest.approx(ref[0], abs=2e-6)
    assert ball[1] == pytest.approx(ref[1], abs=2e-6)
    # and the terms the paper drops matter here: without them the answer is far off
    flat = BallModel(G, k, r, thickness, 0.0)
    ball_lin = (x0, y0, vx0, vy0, 0.0)
    p0 = plate_tuple(0.0)
    for i in range(1, int(round(t_end / h)) + 1):
        p1 = plate_tuple(i * h)
        p0s = p0[:3] + (0.0, 0.0, 0.0, 0.0)
        p1s = p1[:3] + (0.0, 0.0, 0.0, 0.0)
        ball_lin = flat.step(ball_lin, p0s, p1s, h)
        p0 = p1
    assert math.hypot(ball_lin[0] - ref[0], ball_lin[1] - ref[1]) > 5e-3


def test_friction_needed_for_rolling_on_a_fixed_tilt_is_k_over_1_plus_k_tan():
    """On a tilt the contact friction is k/(1+k) m g sin, against a normal force m g cos."""
    for hollow, k in [(False, 0.4), (True, 2 / 3)]:
        sim = SimRig(rig_with(0.0, hollow), start_xy=(0.0, 0.0))
        tilt_and_settle(sim, 0.0, 3.0)
        pitch = sim.state.pitch
        sim.advance_to(1.0)
        expected = k / (1 + k) * math.tan(pitch)
        # the settle phase moved the plate too; its angular accelerations needed more
        assert sim.max_friction_needed >= expected * (1 - 1e-9)
        model = BallModel(G, k, 0.02, 0.0, 0.0)
        e = (-math.sin(pitch), 0.0, math.cos(pitch), 0.0, 0.0, 0.0, 0.0)
        model.step((0.0, 0.0, 0.1, 0.0, 0.0), e, e, 0.01)
        assert model.max_friction == pytest.approx(expected, rel=1e-12)
