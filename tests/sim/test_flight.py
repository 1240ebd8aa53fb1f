"""The ball off the plate (ballplate.sim.flight) against closed forms: a drop rebounds to e^2 h, a
plate moving up returns e times the approach speed, a hop lasts 2 v / g, a plate accelerating down
faster than g drops the ball, a level plate never throws it, Garwin's tangential law and its
Coulomb cap, the number of bounces before it rolls, and no energy from nowhere on a still plate."""

import math
from dataclasses import replace

import numpy as np
import pytest
from cli_in_process import run_main

from ballplate.core.config import G, RigConfig, from_dict
from ballplate.core.errors import ConfigError
from ballplate.sim import Plant, SimRig, SimulationError
from ballplate.sim.ball import BallModel
from ballplate.sim.flight import REST_HOP_M, BallMotion, FlightModel, PlateFrame, plate_tuple
from ballplate.sim.plant import plant_from_dict

K, R, THICK = 0.4, 0.02, 0.003
PZ = R + THICK
DT = 1.0 / 120.0
RIM = 0.25


def motion(e=0.8, ex=0.0, mu=0.3, drag=0.0, k=K, rolling_resistance=0.0):
    return BallMotion(BallModel(G, k, R, THICK, rolling_resistance),
                      FlightModel(G, R, PZ, k, e, ex, mu, drag), RIM)


def plate(pose_of_t):
    """plate_at(t) for an analytic plate motion pose(t) = (h, roll, pitch, h', roll', pitch')."""
    def at(t):
        p = pose_of_t(t)
        return plate_tuple(p), p
    return at


STILL_LEVEL = plate(lambda t: (0.1, 0.0, 0.0, 0.0, 0.0, 0.0))


def run(m, ball, world, plate_at, t_end, t0=0.0, impacts=None, each=None, dt=DT):
    """Step the hybrid ball on a grid of dt from t0 to t_end (the last step partial)."""
    t, p0 = t0, plate_at(t0)
    lost = False
    while t_end - t > 1e-15:
        t1 = min(t + dt, t_end)
        p1 = plate_at(t1)
        ball, world, lost = m.advance(ball, world, t, t1, p0[0], p0[1], p1[0], p1[1], plate_at, impacts)
        if each is not None:
            each(t1, ball, world, p1[1])
        t, p0 = t1, p1
    return ball, world, lost


def dropped(m, plate_at, height, x=0.0, y=0.0, v=(0.0, 0.0, 0.0), spin=(0.0, 0.0, 0.0)):
    """A ball whose lowest point is ``height`` above the plate at t=0, moving at world ``v``."""
    pose = plate_at(0.0)[1]
    world = m.flight.from_rolling((x, y, 0.0, 0.0, 0.0), pose)
    world[0:3] += height * PlateFrame(pose).normal
    world[3:6] = v
    world[6:] = spin
    return world


def coords(m, world, pose):
    return m.flight.plate_coords(world, pose)


@pytest.mark.parametrize("e", [0.3, 0.8, 0.95])
@pytest.mark.parametrize("h", [0.02, 0.1, 0.3])
def test_a_drop_on_a_still_level_plate_rises_to_e2_h(e, h):
    m = motion(e=e)
    impacts = []
    t_hit = math.sqrt(2.0 * h / G)
    t_apex = t_hit * (1.0 + e)  # up at e v takes e v / g = e t_hit
    _, world, _ = run(m, None, dropped(m, STILL_LEVEL, h), STILL_LEVEL, t_apex, impacts=impacts)
    x, y, z, vx, vy, vz, _ = coords(m, world, STILL_LEVEL(t_apex)[1])
    assert z == pytest.approx(e * e * h, rel=1e-6)
    assert abs(vz) < 1e-6
    assert len(impacts) == 1
    # found at the crossing inside a step, not at a grid point
    assert impacts[0].t == pytest.approx(t_hit, rel=1e-9)
    assert impacts[0].approach == pytest.approx(math.sqrt(2.0 * G * h), rel=1e-9)


@pytest.mark.parametrize("v", [0.05, 0.3, 1.0])
def test_on_a_plate_moving_up_the_rebound_relative_speed_is_e_times_the_approach(v):
    e, height, h0 = 0.7, 0.08, 0.1
    up = plate(lambda t: (h0 + v * t, 0.0, 0.0, v, 0.0, 0.0))
    m = motion(e=e)
    impacts = []
    # gap: height - v t - g t^2 / 2 = 0
    t_hit = (-v + math.sqrt(v * v + 2.0 * G * height)) / G
    approach = v + G * t_hit
    tau = 0.3 * e * approach / G  # still rising relative to the plate
    _, world, _ = run(m, None, dropped(m, up, height), up, t_hit + tau, impacts=impacts)
    assert len(impacts) == 1
    assert impacts[0].t == pytest.approx(t_hit, rel=1e-9)
    assert impacts[0].approach == pytest.approx(approach, rel=1e-9)
    assert impacts[0].rebound == pytest.approx(e * approach, rel=1e-9)
    _, _, z, _, _, vz, _ = coords(m, world, up(t_hit + tau)[1])
    assert vz == pytest.approx(e * approach - G * tau, rel=1e-6)
    assert z == pytest.approx(e * approach * tau - 0.5 * G * tau * tau, rel=1e-6)


@pytest.mark.parametrize("v", [0.2, 0.6, 1.5])
@pytest.mark.parametrize("tilt_deg", [0.0, 8.0])
def test_the_time_of_flight_is_2v_over_g_along_the_normal(v, tilt_deg):
    tilt = math.radians(tilt_deg)
    still = plate(lambda t: (0.1, tilt, 0.0, 0.0, 0.0, 0.0))
    m = motion(e=0.5)
    normal = np.array([0.0, -math.sin(tilt), math.cos(tilt)])  # Rx(tilt) z
    world = dropped(m, still, 0.0, x=0.03, y=0.02, v=tuple(v * normal))
    impacts = []
    g_normal = G * math.cos(tilt)
    run(m, None, world, still, 2.0 * v / g_normal + 0.5 * DT, impacts=impacts)
    assert impacts[0].t == pytest.approx(2.0 * v / g_normal, rel=1e-9)
    assert impacts[0].approach == pytest.approx(v, rel=1e-9)


def test_a_resting_ball_on_a_plate_accelerating_down_at_1_2_g_leaves_it():
    a = 1.2 * G
    falling = plate(lambda t: (0.1 - 0.5 * a * t * t, 0.0, 0.0, -a * t, 0.0, 0.0))
    m = motion()
    seen = []
    run(m, (0.05, -0.02, 0.0, 0.0, 0.0), None, falling, 0.1,
        each=lambda t, b, w, pose: seen.append((t, w, pose)))
    for t, world, pose in seen:
        assert world is not None  # in the air from the first step on
        _, _, z, _, _, vz, _ = coords(m, world, pose)
        assert z == pytest.approx(0.5 * (a - G) * t * t, rel=1e-6)  # the plate falls away at 0.2 g
        assert vz == pytest.approx((a - G) * t, rel=1e-6)


@pytest.mark.parametrize("peak_g, leaves", [(0.9, False), (1.1, True)])
def test_a_plate_heaving_leaves_the_ball_only_past_1_g(peak_g, leaves):
    w = 2.0 * math.pi * 5.0
    amp = peak_g * G / (w * w)
    heave = plate(lambda t: (0.1 + amp * math.sin(w * t), 0.0, 0.0, amp * w * math.cos(w * t), 0.0, 0.0))
    m = motion()
    flew = []
    run(m, (0.0, 0.0, 0.0, 0.0, 0.0), None, heave, 0.4, dt=1e-3,
        each=lambda t, b, world, pose: flew.append(world is not None))
    assert any(flew) is leaves


def test_a_ball_rolling_on_a_level_plate_never_leaves_it():
    sim = SimRig(RigConfig(), start_xy=(0.05, -0.03), start_v=(-0.15, 0.1), plant=Plant(latency_jitter_ms=0.0))
    for i in range(1, 361):
        sim.advance_to(i / 240.0)
        s = sim.state
        assert s.mode == "rolling" and s.z == 0.0 and s.vz == 0.0 and s.impacts == 0
    assert math.hypot(s.vx, s.vy) > 0.0  # it did roll


def test_the_rig_drops_a_ball_from_its_start_height():
    h, e = 0.06, 0.8
    sim = SimRig(RigConfig(), start_xy=(0.0, 0.0), start_z=h, plant=Plant(latency_jitter_ms=0.0))
    s = sim.state
    assert s.mode == "flight" and s.z == pytest.approx(h, abs=1e-12) and s.vz == 0.0
    t_hit = math.sqrt(2.0 * h / G)
    sim.advance_to(t_hit * (1.0 + e))
    first = sim.impacts[0]
    # the home plate is level to within the step quantisation: micrometres
    assert first.t == pytest.approx(t_hit, rel=1e-4)
    assert first.rebound == pytest.approx(e * first.approach, rel=1e-9)
    assert sim.state.z == pytest.approx(e * e * h, rel=1e-3)
    assert sim.state.impacts == 1


def test_a_ball_placed_in_the_air_later_falls_from_rest_then():
    """``place(x, y, z)`` at time t0 (an internal step's) is ``start_z`` at t0: the same fall, from rest, later."""
    h, e = 0.06, 0.8
    sim = SimRig(RigConfig(), start_xy=(0.01, 0.0), plant=Plant(latency_jitter_ms=0.0))
    t0 = 89 * sim.dt
    sim.advance_to(t0)
    sim.place(0.0, 0.0, h)
    s = sim.state
    assert s.mode == "flight" and s.z == pytest.approx(h, abs=1e-9) and s.vz == pytest.approx(0.0, abs=1e-9)
    assert (s.x, s.y) == pytest.approx((0.0, 0.0), abs=1e-9)
    t_hit = math.sqrt(2.0 * h / G)
    sim.advance_to(t0 + t_hit * (1.0 + e))
    first = sim.impacts[0]
    assert first.t - t0 == pytest.approx(t_hit, rel=1e-4)
    assert first.approach == pytest.approx(math.sqrt(2.0 * G * h), rel=1e-4)
    assert len(sim.impacts) == 1
    sim.place(0.01, -0.02)  # without a height: at rest on the plate, where it was put
    s = sim.state
    assert s.mode == "rolling" and s.z == 0.0 and (s.x, s.y) == pytest.approx((0.01, -0.02), abs=1e-9)


@pytest.mark.parametrize("z", [-0.001, 0.5, math.nan])
def test_placing_the_ball_off_the_workspace_is_an_error(z):
    sim = SimRig(RigConfig())
    with pytest.raises(SimulationError, match="off the workspace"):
        sim.place(0.0, 0.0, z)


@pytest.mark.parametrize("start_z", [-0.001, 0.5, math.nan])
def test_a_start_height_off_the_workspace_is_an_error(start_z):
    with pytest.raises(SimulationError, match="off the workspace"):
        SimRig(RigConfig(), start_z=start_z)


def test_a_slow_rebound_rolls_after_the_closed_form_number_of_bounces():
    e, h = 0.8, 0.1
    m = motion(e=e)
    impacts = []
    ball, world, _ = run(m, None, dropped(m, STILL_LEVEL, h), STILL_LEVEL, 3.0, impacts=impacts)
    v0, rest = math.sqrt(2.0 * G * h), math.sqrt(2.0 * G * REST_HOP_M)
    # the n-th rebound is e^n v0; the first below the rest speed is the last impact
    n = math.ceil(math.log(rest / v0) / math.log(e))
    assert len(impacts) == n
    assert [i.rolls for i in impacts] == [False] * (n - 1) + [True]
    assert world is None and ball == pytest.approx((0.0, 0.0, 0.0, 0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("ex", [0.0, 0.5, -0.3])
def test_garwin_reverses_the_contact_point_speed_and_keeps_the_angular_momentum_about_it(ex):
    e, vx, vn, spin_y = 0.6, 0.8, -1.2, 15.0
    f = FlightModel(G, R, PZ, K, e, ex, friction=100.0)
    pose = (0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
    world = np.array([0.0, 0.0, 0.1 + PZ, vx, 0.0, vn, 0.0, spin_y, 0.0])
    out, approach, rebound = f.impact(world, pose)
    slip = vx - R * spin_y  # contact point speed along x: v + w x (-r z)
    assert approach == pytest.approx(-vn) and rebound == pytest.approx(-e * vn)
    assert out[5] == pytest.approx(-e * vn, rel=1e-12)
    assert out[3] - R * out[7] == pytest.approx(-ex * slip, rel=1e-12)
    # L about the contact point: m r vx + I wy
    assert R * out[3] + K * R * R * out[7] == pytest.approx(R * vx + K * R * R * spin_y, rel=1e-12)


def test_without_enough_friction_the_ball_slides_through_the_impact():
    e, mu, vx, vn = 0.6, 0.05, 2.0, -1.0
    f = FlightModel(G, R, PZ, K, e, 0.0, friction=mu)
    world = np.array([0.0, 0.0, 0.1 + PZ, vx, 0.0, vn, 0.0, 0.0, 0.0])
    out, _, _ = f.impact(world, (0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    jn = (1.0 + e) * -vn
    assert out[3] == pytest.approx(vx - mu * jn, rel=1e-12)  # Coulomb: |J_t| = mu J_n
    assert out[7] == pytest.approx(mu * jn * R / (K * R * R), rel=1e-12)  # the friction spins it up


def test_a_grazing_ball_returns_to_rolling_at_five_sevenths_of_its_speed():
    # a solid ball skidding onto the plate without spin rolls on at v / (1 + k)
    m = motion(e=0.5, k=0.4, mu=100.0)
    impacts = []
    ball, world, _ = run(m, None, dropped(m, STILL_LEVEL, 0.0, v=(0.5, 0.0, -0.05)), STILL_LEVEL, 0.02,
                         impacts=impacts)
    assert world is None and impacts[0].rolls
    assert ball[2] == pytest.approx(0.5 / 1.4, rel=1e-9)


def test_drag_slows_a_hollow_ball_below_its_drag_free_apex():
    h, e = 0.3, 0.9
    c = 1.2 * 0.5 * math.pi * R * R / (2.0 * 0.0027)
    free, dragged = motion(e=e, k=2 / 3), motion(e=e, k=2 / 3, drag=c)
    apex = []
    for m in (free, dragged):
        top = [0.0]

        def keep(t, b, world, pose, m=m, top=top):
            if world is not None and t > 0.3:
                top[0] = max(top[0], coords(m, world, pose)[2])
        run(m, None, dropped(m, STILL_LEVEL, h), STILL_LEVEL, 0.7, each=keep, dt=1e-4)
        apex.append(top[0])
    assert apex[0] == pytest.approx(e * e * h, rel=1e-4)
    # the first fall alone: terminal speed sqrt(g / c), v^2 = (g / c)(1 - exp(-2 c h))
    v_hit = math.sqrt(G / c * (1.0 - math.exp(-2.0 * c * h)))
    assert apex[1] < (e * v_hit) ** 2 / (2.0 * G) < apex[0]


def test_energy_is_never_gained_without_plate_work():
    rng = np.random.default_rng(27)
    for trial in range(40):
        tilt = rng.uniform(-0.15, 0.15, 2)
        still = plate(lambda t, tilt=tilt: (0.1, tilt[0], tilt[1], 0.0, 0.0, 0.0))
        k = rng.choice([0.4, 2.0 / 3.0])
        m = motion(e=rng.uniform(0.0, 0.95), ex=rng.uniform(-1.0, 1.0), mu=rng.uniform(0.0, 1.0),
                   drag=rng.choice([0.0, 0.14]), k=k, rolling_resistance=rng.uniform(0.0, 0.01))
        world = dropped(m, still, rng.uniform(0.0, 0.2), x=rng.uniform(-0.05, 0.05), y=rng.uniform(-0.05, 0.05),
                        v=tuple(rng.normal(0.0, 0.3, 3)), spin=tuple(rng.normal(0.0, 30.0, 3)))
        energies = [m.flight.energy(world)]

        def record(t, ball, w, pose):
            energies.append(m.flight.energy(w if w is not None else m.flight.from_rolling(ball, pose)))
        impacts = []
        run(m, None, world, still, 0.6, impacts=impacts, each=record)
        rise = np.diff(energies)
        assert rise.max() <= 1e-9, (trial, rise.max())
    assert impacts  # (the last trial bounced)


def test_a_restitution_outside_0_1_is_a_one_line_config_error():
    for bad in (-0.1, 1.0, 1.5):
        with pytest.raises(ConfigError, match=r"ball\.restitution: must be in \[0, 1\)"):
            from_dict({"ball": {"restitution": bad}})
        with pytest.raises(ConfigError, match=r"plant\.restitution: must be in \[0, 1\)"):
            plant_from_dict({"restitution": bad})
    assert from_dict({"ball": {"restitution": 0.0}}).ball.restitution == 0.0
    assert Plant(restitution=0.5).restitution == 0.5


@pytest.mark.parametrize("flag, table, key", [("--rig", "ball", "ball.restitution"),
                                             ("--plant", "plant", "plant.restitution")])
def test_the_cli_rejects_a_bad_restitution_in_one_line(tmp_path, monkeypatch, flag, table, key):
    # through main() in this process: tests/cli/test_balance_sim.py runs balance --sim as a real process
    path = tmp_path / "bouncy.toml"
    path.write_text(f"[{table}]\nrestitution = 1.2\n")
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(["balance", "--sim", flag, str(path), "--duration", "0.1", "--metrics", "m.json"])
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bouncy.toml"]


def fast_rig(accel_steps_s2):
    rig = RigConfig()
    return rig.replace(stepper=replace(rig.stepper, max_speed_steps_s=200000.0, max_accel_steps_s2=accel_steps_s2))


def plate_drop(accel_steps_s2, seconds=0.02, sample=1e-3):
    """The rig's plate lowered as fast as the steppers allow, a ball resting at the centre."""
    sim = SimRig(fast_rig(accel_steps_s2), start_xy=(0.0, 0.0), start_v=(0.0, 0.0),
                 plant=Plant(latency_jitter_ms=0.0, transport_delay_ms=0.0))
    sim.set_step_targets([s + 2000 for s in sim.home_steps])  # more steps: the cranks lower the plate
    states = []
    for i in range(1, round(seconds / sample) + 1):
        sim.advance_to(i * sample)
        states.append(sim.state)
    return states


@pytest.mark.parametrize("g_factor, leaves", [(1.2, True), (0.8, False)])
def test_the_rigs_steppers_lowering_the_plate_faster_than_g_drop_the_ball(g_factor, leaves):
    # the plate's heave acceleration per step/s^2 at home, from a slow probe (the profile ramps
    # the speed linearly, so h' / t is the acceleration)
    probe = plate_drop(1e5, seconds=1e-3)[0]
    per_step = -probe.height_rate / probe.t / 1e5
    states = plate_drop(g_factor * G / per_step)
    a = -states[0].height_rate / states[0].t
    assert a == pytest.approx(g_factor * G, rel=1e-3)
    # the plate's height moves in whole steps (27 um): the ball rests on it until the first one
    # has gone, under 2 ms at 1.2 g
    later = [s for s in states if s.t > 2e-3]
    assert all(s.mode == "flight" for s in later) is leaves
    assert all(s.mode == "rolling" and s.z == 0.0 for s in states) is not leaves
    if leaves:  # the plate falls away from the ball at (1.2 - 1) g
        for s in states:
            assert s.z == pytest.approx(0.5 * (a - G) * s.t ** 2, abs=3e-5)
        assert states[-1].impacts == 0


@pytest.mark.parametrize("start, message", [("0,0,-2", "off the workspace"), ("0,0,5000", "off the workspace"),
                                            ("0,0,5,4", "expected X,Y or X,Y,Z")])
def test_balance_rejects_a_start_height_off_the_workspace_in_one_line(tmp_path, monkeypatch, start, message):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(["balance", "--sim", "--start-mm", start, "--duration", "0.1", "--metrics", "m.json"])
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_on_a_rolling_plate_the_rebound_is_e_times_the_approach_at_the_contact_point():
    # the plate turns about x at 1.5 rad/s: the surface under the ball moves at omega x (C - O)
    e, w, a0, y0 = 0.75, 1.5, -0.04, 0.12
    turning = plate(lambda t: (0.1, a0 + w * t, 0.0, 0.0, w, 0.0))
    m = motion(e=e, mu=100.0)
    impacts = []
    world = dropped(m, turning, 0.03, y=y0)
    run(m, None, world, turning, 0.1, impacts=impacts)
    hit = impacts[0]
    t = hit.t
    a = a0 + w * t
    normal = np.array([0.0, -math.sin(a), math.cos(a)])
    centre = world[:3] + np.array([0.0, 0.0, -0.5 * G * t * t])  # it fell straight down from rest
    contact = centre - R * normal
    origin = np.array([0.0, 0.0, 0.1])
    assert float(normal @ (centre - origin)) - PZ == pytest.approx(0.0, abs=1e-9)  # found at the crossing
    surface = np.cross([w, 0.0, 0.0], contact - origin)
    approach = -float((np.array([0.0, 0.0, -G * t]) - surface) @ normal)
    assert hit.approach == pytest.approx(approach, rel=1e-9)
    assert hit.rebound == pytest.approx(e * approach, rel=1e-12)
    assert hit.y == pytest.approx(float(np.array([0.0, math.cos(a), math.sin(a)]) @ (centre - origin)), rel=1e-9)


def test_the_rig_state_says_impact_for_one_internal_step_after_each_impact():
    sim = SimRig(RigConfig(), start_xy=(0.02, 0.01), start_z=0.04, plant=Plant(latency_jitter_ms=0.0))
    modes = []
    for i in range(1, 1501):
        sim.advance_to(i * 1e-3)
        modes.append((sim.t, sim.state.mode, sim.state.impacts))
    times = [imp.t for imp in sim.impacts]
    assert len(times) >= 5 and sim.impacts[-1].rolls
    for t, mode, count in modes:
        assert count == sum(ti <= t for ti in times)
        recent = any(0.0 <= t - ti < sim.dt for ti in times)
        if recent:
            assert mode == "impact"
        else:
            assert mode == ("rolling" if t > times[-1] else "flight")


def test_random_plants_draw_a_restitution_without_moving_the_other_draws():
    from ballplate.sim.plant import PLANT_RANGES, random_plant
    lo, hi = PLANT_RANGES["restitution"]
    drawn = [random_plant(s).restitution for s in range(40)]
    assert all(lo <= e <= hi for e in drawn) and len(set(drawn)) == 40
    # seed 0's first draws as the generator gives them (roll offset first, restitution 20th)
    u = np.random.default_rng([0, 0x91A27]).random(24)
    p = random_plant(0)
    assert p.roll_offset_deg == -0.5 + u[0] * 1.0
    assert p.restitution == lo + u[19] * (hi - lo)
    rig = SimRig(RigConfig(), seed=0, randomize=True)
    assert rig.params.restitution == p.restitution
