"""Bounce modes: the catch's and launch's plate speeds against the impact law, the take-off fit
against exact hops, bounce sequences parsed and run, a catch that ends at rest."""

import math
import sys
from pathlib import Path

import pytest

from ballplate.control.controllers.bounce import (
    Bounce, BounceCatch, catch_plate_speed, plate_speed_for, rebound_speed, settle_heave)
from ballplate.control.heave_bounds import launch_requirement, require_launch
from ballplate.control.registry import get_controller
from ballplate.control.trajectories import Sequence, parse_trajectory
from ballplate.control.vertical import VerticalEstimator, fit_takeoff
from ballplate.core.config import G, load_rig
from ballplate.core.errors import BallplateError, TrajectoryError
from ballplate.core.types import BallState, Reference

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))


def test_catch_speed_leaves_the_ball_still_in_the_world():
    for v_in, e in ((0.886, 0.8), (0.5, 0.6), (1.2, 0.9)):
        v = catch_plate_speed(v_in, e)
        assert v < 0.0
        assert rebound_speed(v_in, v, e) == pytest.approx(0.0, abs=1e-12)
        # the same as the bounce planner asked for no rise
        assert v == pytest.approx(plate_speed_for(v_in, 0.0, e), abs=1e-12)
        # relative to the plate the ball still leaves at e (v_in + V) = e v_in / (1 + e)
        assert e * (v_in + v) == pytest.approx(e * v_in / (1 + e), abs=1e-12)


def test_settle_heave_stops_the_plate_at_its_acceleration():
    home, v, a = 0.03775, -0.2, 3.7
    stop = abs(v) / a
    h, s = settle_heave(stop, v, home, a)
    assert s == pytest.approx(0.0, abs=1e-12)
    assert h == pytest.approx(home - v * v / (2 * a), abs=1e-12)  # v^2 / 2a below home
    assert settle_heave(2 * stop, v, home, a) == pytest.approx((h, 0.0), abs=1e-12)


def test_launch_needs_the_release_speed_and_more_than_g_down():
    speed, down = launch_requirement(0.04)
    assert speed == pytest.approx(math.sqrt(2 * G * 0.04), rel=1e-12)
    assert down == G
    # the bounce rig's heave speed is 0.23 of the 0.886 m/s (docs/reference/bounce-feasibility.md)
    with pytest.raises(BallplateError, match=r"0\.886 m/s.*stepper\.max_speed_steps_s.*0\.23 of the bound"):
        require_launch(load_rig("bounce"), 0.04)


def test_take_off_fit_recovers_an_exact_hop_under_a_coarse_camera():
    # a ball leaves a still plate (z = 0) at 0.02 s with 0.6 m/s; sightings every 1/60 s
    z0, t0, v0 = 0.0, 0.02, 0.6
    ts = [k / 60 for k in range(6)]
    samples = [(t, max(v0 * (t - t0) - 0.5 * G * (t - t0) ** 2, 0.0) if t > t0 else 0.0, z0, 0.0) for t in ts]
    fit = fit_takeoff(samples, r=0.0087 ** 2)
    assert fit is not None
    d = ts[-1] - t0
    assert fit.z == pytest.approx(v0 * d - 0.5 * G * d * d, abs=2e-3)
    assert fit.vz == pytest.approx(v0 - G * d, abs=0.05)
    assert fit.apex == pytest.approx(v0 * v0 / (2 * G), abs=2e-3)
    # a resting ball's sightings (whole-pixel jitter of 1.7 mm) are no hop
    rest = [(t, 0.0017 * (k % 2), 0.0, 0.0) for k, t in enumerate(ts)]
    assert fit_takeoff(rest, r=0.0087 ** 2) is None


def test_estimator_sees_a_hop_below_four_sigmas():
    """A 25 mm hop seen with 8.7 mm of height noise: no sighting is above the single-sighting
    test's 35 mm, the CUSUM and the fit take it off within the hop."""
    sigma = 0.0087
    est = VerticalEstimator(meas_noise=sigma, restitution=0.8)
    v0 = math.sqrt(2 * G * 0.025)
    hop = 2 * v0 / G
    flew = False
    for k in range(40):
        t = k / 60
        s = t - 0.1
        h = v0 * s - 0.5 * G * s * s if 0 < s < hop else 0.0
        vs = est.update(t, round(h / 0.008) * 0.008, 0.0, 0.0)  # 8 mm steps, as the Pixy2's heights
        flew |= vs.mode.value == "flight"
        if flew and s < hop:
            assert 0.0 <= vs.height <= 0.04
    assert flew


def test_sequence_parses_its_segments_in_order():
    rig = load_rig("bounce")
    traj = parse_trajectory("seq:bounce:30:4+bounce-circle:30:50:8:8+catch:2:10,0+balance:2", rig)
    assert isinstance(traj, Sequence)
    assert [s.task for s in traj.segments] == ["bounce", "bounce", "catch", "balance"]
    r = traj.reference(1.0)
    assert (r.task, r.apex, r.x, r.y) == ("bounce", 0.03, 0.0, 0.0)
    r = traj.reference(4.0 + 2.0)  # a quarter of the circle's period into it
    assert r.task == "bounce" and r.x == pytest.approx(0.0, abs=1e-12) and r.y == pytest.approx(0.05)
    r = traj.reference(12.5)
    assert (r.task, r.apex, r.x) == ("catch", None, 0.01)
    assert traj.reference(100.0).task == "balance"  # the last segment lasts


@pytest.mark.parametrize("spec, match", [
    ("seq:launch:40", "launch from rest to 40 mm"),
    ("seq:bounce:30", "expected bounce:APEX_MM:D_S"),
    ("seq:bounce:30:4++catch:1", "none of them empty"),
    ("seq:hover:3", "unknown segment 'hover'"),
    ("seq:bounce:30:4:200,0", "reaches 200.0 mm"),
])
def test_bad_sequences_are_one_line_errors(spec, match):
    with pytest.raises(TrajectoryError, match=match):
        parse_trajectory(spec, load_rig("bounce"))


def test_a_bounce_the_default_rig_cannot_hold_is_refused_in_a_sequence():
    with pytest.raises(TrajectoryError, match="max_accel_steps_s2"):
        parse_trajectory("seq:bounce:30:4", load_rig("default"))


def test_cli_launch_is_refused_with_exit_2(capsys):
    from ballplate.cli import main

    code = main(["balance", "--sim", "--rig", "bounce", "--controller", "bounce", "--trajectory", "seq:launch:40",
                 "--duration", "1", "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "launch from rest to 40 mm" in err[0] and "0.23 of the bound" in err[0]


def test_catch_controller_balances_a_resting_ball_and_names_its_mode():
    assert get_controller("bounce-catch") is BounceCatch
    rig = load_rig("bounce")
    ctl = BounceCatch(rig, rig.control_period)
    # a ball resting off the centre is balanced toward it: the plate tilts, at the home height
    cmd = ctl.update(0.0, BallState(0.05, 0.0), Reference())
    assert cmd.heave == rig.geometry.home_height and (cmd.roll, cmd.pitch) != (0.0, 0.0)
    # the steady bounce controller cannot toss a resting ball (its plate is slower than g down), and a
    # ball that stopped bouncing is balanced as the catch balances it, not left to roll off the level
    # error: at +x the plate's normal leans toward -x (negative pitch), so gravity rolls it back
    bounce = Bounce(rig, rig.control_period).update(0.0, BallState(0.05, 0.0), Reference())
    assert bounce.heave == rig.geometry.home_height and bounce.pitch < 0.0
    assert (bounce.roll, bounce.pitch) == pytest.approx((cmd.roll, cmd.pitch), abs=1e-12)
    with pytest.raises(BallplateError, match="unknown task"):
        ctl.update(0.0, BallState(0.0, 0.0, z=0.02, vz=-0.3, mode="flight"), Reference(task="juggle"))


def test_catch_from_40_mm_is_at_rest_within_1_5_s():
    from bench_bounce import catch_run

    for seed in (0, 1):
        run = catch_run(load_rig("bounce"), 0.04, 2.0, seed, "pixy2")
        assert not run["lost"]
        assert run["catch_s"] <= 1.5


def test_sequence_runs_bounce_then_catch_then_balance():
    """Dropped from 30 mm: a bounce segment, then catch and balance; the ball ends resting near
    the centre, not lost."""
    from ballplate.evaluation.simulate import run_sim

    rig = load_rig("bounce")
    sims, tail = [], []
    traj = parse_trajectory("seq:bounce:30:1.5+catch:1.5+balance:1", rig)

    def status(rec):
        s = sims[0].state
        if rec.t_cmd > 3.0:
            tail.append((s.z, math.hypot(s.x, s.y)))

    result = run_sim(rig, "bounce", {}, duration=4.0, start_xy=(0.0, 0.0), seed=0, start_z=0.03,
                     camera="pixy2", trajectory=traj, on_sim=sims.append, status=status)
    assert result.stop is None or "lost" not in str(result.stop).lower()
    assert tail and max(z for z, _ in tail) <= 0.001
    assert max(r for _, r in tail) <= 0.03
