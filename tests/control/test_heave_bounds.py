"""Heave limits and the bounce's bounds against closed forms and an independent bounce simulation."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

from ballplate.control.heave_bounds import (
    BOUNCE_BAND, PING_PONG_RESTITUTION, bounce_feasibility, heave_curvature, heave_limits, heave_slope,
    heave_stroke, hop_period, impact_speed, motor_limits, steady_bounce_min_accel, steady_bounce_plate_speed,
    steady_bounce_stroke, torque_limited_heave_accel)
from ballplate.core.config import G, from_dict, load_rig
from ballplate.core.errors import ConfigError
from ballplate.geometry.fastkin import FastKinematics
from ballplate.geometry.kinematics import Kinematics
from ballplate.link.protocol_table import CONSTANTS
from ballplate.sim.steppers import StepperAxis


# ------------------------------------------------------------------ crank and rod, by hand
def _leg_length(theta, s, f):
    """Leg length L(theta) from f^2 = L^2 + s^2 - 2 s L sin(theta) (the sketch's angle convention)."""
    q = math.sqrt(f * f - (s * math.cos(theta)) ** 2)
    return s * math.sin(theta) + q


def _leg_derivatives(theta, s, f):
    """dL/dtheta and d2L/dtheta2 of :func:`_leg_length`, differentiated by hand."""
    q = math.sqrt(f * f - (s * math.cos(theta)) ** 2)
    sc = math.sin(theta) * math.cos(theta)
    d1 = s * math.cos(theta) + s * s * sc / q
    d2 = -s * math.sin(theta) + s * s * math.cos(2 * theta) / q - s ** 4 * sc * sc / q ** 3
    return d1, d2


def _height_derivatives(theta, s, f, radial):
    """dz/dtheta, d2z/dtheta2 of the leg's vertical extent z = sqrt(L^2 - radial^2)."""
    length = _leg_length(theta, s, f)
    d1, d2 = _leg_derivatives(theta, s, f)
    z = math.sqrt(length ** 2 - radial ** 2)
    z1 = length * d1 / z
    z2 = (d1 * d1 + length * d2) / z - (length * d1) ** 2 / z ** 3
    return z1, z2


RIGS = {
    "default": {},  # platform radius = base radius: the legs stand vertical
    "offset": {"geometry": {"platform_radius_mm": 100.0}},  # legs lean 25 mm inward
}


@pytest.mark.parametrize("name", list(RIGS))
def test_the_heave_slope_and_curvature_at_home_match_the_crank_and_rod(name):
    rig = from_dict(RIGS[name])
    kin = Kinematics(rig)
    fast = FastKinematics(kin)
    g = rig.geometry
    theta = float(kin.home.motor_angles[0])
    z1, z2 = _height_derivatives(theta, g.crank_mm / 1000, g.rod_mm / 1000,
                                 (g.base_radius_mm - g.platform_radius_mm) / 1000)
    assert heave_slope(fast, kin.home_height) == pytest.approx(z1, rel=1e-9)
    assert heave_curvature(fast, kin.home_height) == pytest.approx(z2, rel=1e-6)


def test_the_default_home_slope_is_70_mm_per_rad():
    # s cos 30 + s^2 sin 30 cos 30 / sqrt(f^2 - s^2 cos^2 30) with s = 60, f = 100 mm
    expected = 0.060 * math.cos(math.radians(30)) + 0.0036 * math.sin(math.radians(30)) * math.cos(
        math.radians(30)) / math.sqrt(0.01 - 0.0036 * 0.75)
    kin = Kinematics(load_rig())
    assert math.degrees(kin.home.motor_angles[0]) == pytest.approx(30.0, abs=1e-4)
    assert heave_slope(FastKinematics(kin), kin.home_height) == pytest.approx(expected, rel=1e-4)


def test_the_stroke_ends_at_the_travel_limits_of_a_vertical_leg():
    rig = load_rig()
    g, st = rig.geometry, rig.stepper
    s, f, offset = g.crank_mm / 1000, g.rod_mm / 1000, g.height_offset_mm / 1000
    low = _leg_length(math.radians(st.min_angle_deg), s, f) - offset
    high = _leg_length(math.radians(st.max_angle_deg), s, f) - offset
    lo, hi = heave_stroke(Kinematics(rig))
    assert lo == pytest.approx(low, abs=1e-8)
    assert hi == pytest.approx(high, abs=1e-8)


def test_the_stroke_ends_where_the_leg_straightens_when_the_travel_allows_more():
    # travel to 100 deg: the crank and rod are in line (L = f + s) at theta = 90 deg first
    rig = from_dict({"stepper": {"max_angle_deg": 100.0}})
    g = rig.geometry
    hi = heave_stroke(Kinematics(rig))[1]
    assert hi == pytest.approx((g.rod_mm + g.crank_mm - g.height_offset_mm) / 1000, abs=1e-7)


def test_the_speed_and_acceleration_limits_are_the_slope_times_the_motor_limits():
    rig = load_rig()
    kin = Kinematics(rig)
    home = kin.home_height
    limits = heave_limits(rig, band=(home, home))
    steps_per_rad = 3200 / (2 * math.pi) * 5.18
    theta = float(kin.home.motor_angles[0])
    z1, z2 = _height_derivatives(theta, 0.060, 0.100, 0.0)
    assert limits.max_speed == pytest.approx(z1 * 6000 / steps_per_rad, rel=1e-6)
    assert limits.max_accel == pytest.approx(z1 * 30000 / steps_per_rad, rel=1e-6)
    v = 0.1  # heave speed: the crank turns at v / z1 and its centripetal term z2 (v / z1)^2 is lost
    assert limits.accel_at(v) == pytest.approx(z1 * 30000 / steps_per_rad - abs(z2) * (v / z1) ** 2, rel=1e-5)


def test_the_worst_case_over_the_band_is_its_smallest_slope():
    rig = load_rig()
    kin = Kinematics(rig)
    fast = FastKinematics(kin)
    limits = heave_limits(rig)
    home = kin.home_height
    assert limits.band == pytest.approx((home - BOUNCE_BAND, home + BOUNCE_BAND))
    # dh/dtheta peaks near 30 mm (crank and rod square) and falls either side: the band's low end
    # (27.75 mm) is above the peak, so the smallest slope is at the top of the band
    w, _ = motor_limits(rig)
    assert limits.max_speed == pytest.approx(heave_slope(fast, home + BOUNCE_BAND) * w, rel=1e-4)
    assert limits.max_speed < heave_slope(fast, home) * w


# --------------------------------------------------------------------- the bounce's bounds
def test_the_bounce_bound_is_zero_for_an_elastic_ball_and_two_g_for_a_dead_one():
    assert steady_bounce_min_accel(1.0) == 0.0
    assert steady_bounce_min_accel(0.0) == pytest.approx(2 * G)
    assert steady_bounce_min_accel(1e-9) == pytest.approx(2 * G, rel=1e-8)
    assert steady_bounce_min_accel(0.5) == pytest.approx(2 * G / 3)


def test_the_bounce_bound_does_not_depend_on_the_height():
    e = 0.8
    for apex in (0.005, 0.03, 0.3):
        v = steady_bounce_plate_speed(e, apex)
        assert 4 * v / hop_period(apex) == pytest.approx(steady_bounce_min_accel(e), rel=1e-12)


def test_no_periodic_velocity_profile_beats_the_bound():
    """The least peak acceleration over ALL periodic plate velocities, as a linear program.

    Variables v_0..v_N (v_0 = v_N = V at the impacts) and A; |v_{k+1} - v_k| <= A dt; the mean
    velocity (trapezoidal) is zero so the plate returns to the impact height. Minimise A.
    """
    e, apex, n = PING_PONG_RESTITUTION, 0.03, 400
    period, speed = hop_period(apex), steady_bounce_plate_speed(e, apex)
    dt = period / n
    nv = n + 1
    cost = np.zeros(nv + 1)
    cost[-1] = 1.0
    rows, rhs = [], []
    for k in range(n):
        for sign in (1.0, -1.0):
            row = np.zeros(nv + 1)
            row[k + 1], row[k], row[-1] = sign, -sign, -dt
            rows.append(row)
            rhs.append(0.0)
    eq = np.zeros((3, nv + 1))
    eq[0, 0] = eq[1, n] = 1.0
    eq[2, :nv] = dt
    eq[2, 0] = eq[2, n] = dt / 2
    done = linprog(cost, A_ub=np.array(rows), b_ub=rhs, A_eq=eq, b_eq=[speed, speed, 0.0],
                   bounds=[(None, None)] * nv + [(0, None)], method="highs")
    assert done.status == 0
    assert done.x[-1] == pytest.approx(steady_bounce_min_accel(e), rel=1e-6)
    # and the optimum is the triangle: +V down to -V at T/2
    assert done.x[n // 2] == pytest.approx(-speed, rel=1e-6)


# An independent simulation of the bounce: a point ball in free flight, a plate on a triangular
# velocity profile, impacts located exactly (both paths are quadratic in time), restitution on
# the relative speed. benchmarks/bench_heave_bounds.py measures the bounce's lock with it.
def triangle_plate(t, speed, accel, period):
    """Plate position and velocity at t: +speed at t = 0 (mod period), slope -accel then +accel."""
    tau = t % period
    if tau <= period / 2:
        return speed * tau - accel * tau * tau / 2, speed - accel * tau
    tau -= period / 2
    x_half = speed * period / 2 - accel * period ** 2 / 8
    return x_half - speed * tau + accel * tau * tau / 2, -speed + accel * tau


def next_impact(t0, y0, v0, speed, accel, period):
    """First time after t0 the ball (at y0, v0 at t0) meets the plate; None if not within 10 periods."""
    k0 = k = math.floor(t0 / (period / 2) + 1e-12)
    while k < k0 + 20:
        ta, tb = k * period / 2, (k + 1) * period / 2
        if k % 2 == 0:  # the falling half: from the impact height at +speed
            xa, va, acc = 0.0, speed, -accel
        else:  # the rising half
            xa, va, acc = speed * period / 2 - accel * period ** 2 / 8, speed - accel * period / 2, accel
        d = t0 - ta
        # gap(s) = ball - plate with s = t - t0
        c0 = y0 - (xa + va * d + acc * d * d / 2)
        c1 = v0 - (va + acc * d)
        c2 = -G / 2 - acc / 2
        roots = np.roots([c2, c1, c0]) if abs(c2) > 1e-15 else np.array([-c0 / c1])
        lo = max(ta, t0) - t0
        slack = 1e-9 * period  # an impact on a piece's end belongs to it, not to the next piece
        hits = sorted(s.real for s in roots if abs(s.imag) < 1e-12 and lo + slack < s.real <= tb - t0 + slack)
        if hits:
            return t0 + hits[0]
        k += 1
    return None


REST_APEX = 1e-6  # m: a hop below this is a ball at rest on the plate


def simulate_bounce(e, apex, accel, hops, start_apex=None):
    """Apexes (above each impact) and impact times of up to ``hops`` hops on the triangle of slope ``accel``.

    The plate's period is the hop period of ``apex``; the ball first meets it at t = 0 falling from
    ``start_apex`` (default ``apex``: the steady state). Stops early when the ball comes to rest.
    """
    period = hop_period(apex)
    speed = accel * period / 4  # the triangle's peak speed for this slope and period
    t, y, v = 0.0, 0.0, -impact_speed(apex if start_apex is None else start_apex)
    apexes, impacts = [], []
    for _ in range(hops):
        _, vp = triangle_plate(t, speed, accel, period)
        v = vp + e * (vp - v)  # relative speed reversed and scaled by e
        apexes.append(v * v / (2 * G) if v > 0 else 0.0)
        impacts.append(t)
        t_next = next_impact(t, y, v, speed, accel, period) if apexes[-1] > REST_APEX else None
        if t_next is None:
            break
        y = y + v * (t_next - t) - G * (t_next - t) ** 2 / 2
        v = v - G * (t_next - t)
        t = t_next
    return np.array(apexes), np.array(impacts)


def test_a_triangular_profile_at_the_bound_holds_a_steady_bounce():
    e, apex = PING_PONG_RESTITUTION, 0.03
    apexes, impacts = simulate_bounce(e, apex, steady_bounce_min_accel(e), 20)
    assert np.max(np.abs(apexes - apex)) < 1e-9
    assert np.max(np.abs(np.diff(impacts) - hop_period(apex))) < 1e-9


@pytest.mark.parametrize("scale, direction", [(0.9, -1), (1.1, +1)])
def test_below_the_bound_the_bounce_dies_and_above_it_grows(scale, direction):
    e, apex = 0.8, 0.03
    apexes, _ = simulate_bounce(e, apex, scale * steady_bounce_min_accel(e), 3)
    assert direction * (apexes[1] - apex) > 1e-4  # a tenth of a mm off in one hop


def test_at_the_bound_a_ball_one_mm_off_its_apex_is_lost():
    # the bound leaves no acceleration to correct with: the hop decays and the ball comes to rest
    e, apex = PING_PONG_RESTITUTION, 0.03
    for start in (apex + 0.001, apex - 0.001):
        apexes, _ = simulate_bounce(e, apex, steady_bounce_min_accel(e), 200, start_apex=start)
        assert apexes[-1] < 0.001


def test_with_margin_an_open_loop_bounce_locks_to_its_apex():
    # 20 % over the bound the impact moves onto the plate's decelerating half, where the period-1
    # orbit is stable: the apex is pinned by the plate's period, T = 2 sqrt(2 H / g)
    e, apex = PING_PONG_RESTITUTION, 0.03
    for start in (apex + 0.001, apex - 0.001):
        apexes, impacts = simulate_bounce(e, apex, 1.2 * steady_bounce_min_accel(e), 200, start_apex=start)
        assert len(apexes) == 200
        assert abs(apexes[-1] - apex) < 1e-6
        assert impacts[-1] - impacts[-2] == pytest.approx(hop_period(apex), rel=1e-6)


@pytest.mark.parametrize("slope_g, locks", [(0.5, True), (1.3, False), (2.0, False)])
def test_the_open_loop_bounce_locks_only_while_the_plate_decelerates_by_less_than_g(slope_g, locks):
    # the linearised hop map (determinant e, trace 1 + e + 2 (1 + e) a / g) is stable for -g < a < 0
    e, apex = PING_PONG_RESTITUTION, 0.03
    apexes, _ = simulate_bounce(e, apex, slope_g * G, 300, start_apex=apex + 1e-5)
    locked = len(apexes) == 300 and abs(apexes[-1] - apex) < 1e-6
    assert locked == locks


def test_the_triangular_profile_sweeps_the_stroke_and_speed_it_claims():
    e, apex = 0.85, 0.04
    period = hop_period(apex)
    accel = steady_bounce_min_accel(e)
    xs = [triangle_plate(t, accel * period / 4, accel, period)[0] for t in np.linspace(0, period, 4001)]
    assert max(xs) - min(xs) == pytest.approx(steady_bounce_stroke(e, apex), rel=1e-6)
    assert accel * period / 4 == pytest.approx(steady_bounce_plate_speed(e, apex), rel=1e-12)


def test_per_frame_targets_give_the_firmware_planner_the_triangle():
    """Alternating top/bottom targets, each switched at a camera frame inside the braking quarter.

    A time-optimal rest-to-rest move of D steps at acceleration a is the triangle's half period:
    +a for tau/2, -a for tau/2, tau = 2 sqrt(D / a). Retargeting while it brakes toward the top
    changes nothing (it stops at the top and comes back at the same acceleration), so a switch
    anywhere in the braking quarter at 60 fps gives the same motion as a perfect one.
    """
    rig = load_rig("bounce")
    vmax, amax = rig.stepper.max_speed_steps_s, rig.stepper.max_accel_steps_s2
    period = hop_period(0.03)
    stroke = round(amax * period ** 2 / 16)  # steps, peak to peak
    tau = 2 * math.sqrt(stroke / amax)
    assert amax * tau / 2 < vmax  # no cruise: the move is a pure triangle
    frame = rig.camera.frame_period
    assert frame < tau / 2  # a frame always falls inside the braking quarter
    axis = StepperAxis(0, vmax, amax)
    axis.retarget(0.0, stroke)
    ends, start = (stroke, 0), 0.0
    for k in range(12):
        mid = start + tau / 2
        _, v, _ = axis.state_at(mid)
        assert abs(v) == pytest.approx(amax * tau / 2, rel=1e-9)  # the impact speed, every move
        switch = math.ceil(mid / frame) * frame  # the first frame once it brakes
        axis.retarget(switch, ends[(k + 1) % 2])
        p, v, _ = axis.state_at(start + tau)
        assert p == pytest.approx(ends[k % 2], abs=1e-6) and v == pytest.approx(0.0, abs=1e-6)
        start += tau
    assert start == pytest.approx(12 * tau)


# ---------------------------------------------------------------------- torque and verdicts
def test_the_torque_limited_acceleration_matches_the_force_balance():
    slope, n, eta, m = 0.07, 5.18, 0.8, 1.5
    hold = m * G * slope / (3 * eta * n)  # the torque that just holds the plate up
    assert torque_limited_heave_accel(slope, hold, n, eta, m, 0.0) == pytest.approx(0.0, abs=1e-12)
    # with no rotor inertia: a = 3 eta N tau / (m h') - g
    assert torque_limited_heave_accel(slope, 0.2, n, eta, m, 0.0) == pytest.approx(
        3 * eta * n * 0.2 / (m * slope) - G)
    # the rotor's inertia adds J N^2 / h'^2 to each leg's third of the mass
    j = 54e-7
    a = torque_limited_heave_accel(slope, 0.2, n, eta, m, j)
    assert (m / 3 + j * n * n / slope ** 2) * a == pytest.approx(eta * n * 0.2 / slope - m * G / 3)
    # downward gravity helps: the same torque gives 2 g more than upward (no rotor inertia)
    down = torque_limited_heave_accel(slope, 0.2, n, eta, m, 0.0, downward=True)
    assert down - torque_limited_heave_accel(slope, 0.2, n, eta, m, 0.0) == pytest.approx(2 * G)


def test_the_default_and_paper_rigs_fall_short_of_a_ping_pong_bounce():
    for name in ("default", "paper"):
        verdict = bounce_feasibility(load_rig(name), PING_PONG_RESTITUTION, 0.03)
        assert not verdict.reaches
        assert verdict.binding == "acceleration"
        assert verdict.accel_ratio < 1.0 < verdict.speed_ratio


def test_an_unreachable_bounce_names_the_bound_and_the_limit_in_one_line():
    verdict = bounce_feasibility(load_rig(), PING_PONG_RESTITUTION, 0.03)
    with pytest.raises(ConfigError) as exc:
        verdict.require()
    message = str(exc.value)
    assert "\n" not in message
    assert "1.174 m/s^2" in message and "stepper.max_accel_steps_s2" in message
    assert f"{verdict.accel_ratio:.2f} of the bound" in message
    bounce_feasibility(load_rig("bounce"), PING_PONG_RESTITUTION, 0.03).require()  # in reach: no error


def test_a_bounce_too_tall_for_the_band_is_refused_on_its_stroke():
    # a nearly elastic ball needs little acceleration and speed, but a 5 m hop at e = 0.99 sweeps
    # H (1 - e)/(1 + e) = 25 mm of heave, more than the 20 mm band
    verdict = bounce_feasibility(load_rig("bounce"), 0.99, 5.0)
    assert verdict.need_stroke == pytest.approx(5.0 * 0.01 / 1.99)
    assert verdict.binding == "stroke" and verdict.accel_ratio > 1 and verdict.speed_ratio > 1
    with pytest.raises(ConfigError, match="mm of heave stroke"):
        verdict.require()


def test_doubling_the_step_acceleration_doubles_the_ratio_at_low_speed():
    rig = load_rig()
    fast = from_dict({"stepper": {"max_accel_steps_s2": 60000.0}})
    assert heave_limits(fast).max_accel == pytest.approx(2 * heave_limits(rig).max_accel, rel=1e-12)


def test_the_bounce_profile_loads_and_reaches_the_bound_of_a_ping_pong_ball():
    rig = load_rig("bounce")
    assert rig.name == "bounce"
    assert rig.ball.hollow and rig.ball.diameter_mm == 40.0
    caps = dict(CONSTANTS)
    assert rig.stepper.max_speed_steps_s <= caps["HARD_MAX_SPEED_STEPS_S"]
    assert rig.stepper.max_accel_steps_s2 <= caps["HARD_MAX_ACCEL_STEPS_S2"]
    # e from the ITTF ball test (240-260 mm rebound from 305 mm): its low end, and the lowest e
    # the bounce benchmark draws (0.75)
    for e in (PING_PONG_RESTITUTION, 0.75):
        verdict = bounce_feasibility(rig, e, 0.03)
        assert verdict.reaches, (e, verdict.accel_ratio, verdict.speed_ratio, verdict.stroke_ratio)
    assert PING_PONG_RESTITUTION == pytest.approx(0.887, abs=5e-4)


@pytest.mark.parametrize("e", [-0.1, 1.2, float("nan"), "0.9"])
def test_a_restitution_outside_zero_one_is_a_config_error(e):
    with pytest.raises(ConfigError, match="restitution"):
        steady_bounce_min_accel(e)


@pytest.mark.parametrize("apex", [0.0, -0.01, float("inf")])
def test_a_non_positive_apex_is_a_config_error(apex):
    with pytest.raises(ConfigError, match="apex"):
        bounce_feasibility(load_rig(), 0.9, apex)


def test_a_band_outside_the_stroke_is_a_config_error():
    with pytest.raises(ConfigError, match="within the stroke"):
        heave_limits(load_rig(), band=(0.0, 0.2))


ROOT = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_heave_bounds", ROOT / "benchmarks" / "bench_heave_bounds.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_the_feasibility_doc_quotes_the_bench(capsys):
    """Every table row benchmarks/bench_heave_bounds.py prints is in docs/reference/bounce-feasibility.md."""
    bench = _bench()
    assert bench.main([]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and "---" not in line]
    doc = (ROOT / "docs" / "reference" / "bounce-feasibility.md").read_text(encoding="utf-8")
    assert len(rows) > 20
    assert [row for row in rows if row not in doc] == []


def test_the_bench_refuses_a_bad_apex_in_one_line(capsys):
    bench = _bench()
    assert bench.main(["--apex-mm", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "apex" in err[0]
