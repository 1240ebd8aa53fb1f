"""The lqr-rg controller: the governor's ratio test, re-anchoring, and what it buys over lqr."""

import math

import numpy as np
import pytest

from ballplate.evaluation.simulate import run_sim
from ballplate.control.controllers.lqr_rg import LQRGovernor
from ballplate.core.config import load_rig
from ballplate.core.types import BallState, Reference

RIG = load_rig("default")


def test_kappa_is_the_largest_admissible_fraction():
    a = np.array([0.0, 0.5, -0.2])
    d = np.array([1.0, 1.0, -2.0])
    lim = np.array([1.0, 1.0, 1.0])
    k = LQRGovernor._kappa(a, d, lim)
    assert k == pytest.approx(0.4)  # the third row binds: -0.2 - 2k = -1
    assert np.all(np.abs(a + k * d) <= lim + 1e-12)
    assert LQRGovernor._kappa(np.array([2.0]), np.array([1.0]), np.array([1.0])) == 0.0
    assert LQRGovernor._kappa(a, np.zeros(3), lim) == 1.0


def test_reanchor_finds_the_smallest_admissible_shift():
    a = np.array([3.0, -0.5])
    b = np.array([-1.0, 0.2])
    lim = np.array([1.0, 1.0])
    s = LQRGovernor._reanchor_shift(a, b, lim, span=10.0)
    assert s == pytest.approx(2.0, abs=1e-4)  # first shift with |3 - s| <= 1
    assert np.max(np.abs(a + s * b) / lim) <= 1.0 + 1e-4


def test_governed_reference_starts_on_the_ball_and_walks_home():
    c = LQRGovernor(RIG, RIG.control_period)
    c.update(0.0, BallState(0.1, 0.0, 0.0, 0.0), Reference())
    first = c.offset[0]
    assert 0.0 < first <= 0.1 + 1e-12
    # a ball held at rest there: the governor keeps moving the reference toward the target
    offsets = []
    for k in range(1, 120):
        c.update(k * c.dt, BallState(0.1, 0.0, 0.0, 0.0), Reference())
        offsets.append(c.offset[0])
    assert all(b <= a + 1e-12 for a, b in zip(offsets, offsets[1:]))
    assert offsets[-1] < 0.9 * first  # it really moved, not just stood still


def test_design_rows_predict_the_closed_loop():
    c = LQRGovernor(RIG, RIG.control_period)
    e = np.zeros(len(c.K))
    e[c.idx["p"]] = 0.01
    closed = c.A - c.B @ c.K[None, :]
    x = e.copy()
    predicted = c.rg_rows @ e
    for i in range(5):
        assert predicted[3 * i] == pytest.approx(x[c.idx["c"]])
        assert predicted[3 * i + 2] == pytest.approx(-(c.K @ x))
        x = closed @ x


def test_beats_lqr_on_the_100mm_step_on_the_default_rig():
    rg = run_sim(RIG, "lqr-rg", duration=3.0, seed=0).metrics
    lq = run_sim(RIG, "lqr", duration=3.0, seed=0).metrics
    assert rg["settling_time_s"] is not None and rg["settling_time_s"] <= 1.5
    assert rg["overshoot_pct"] < 5.0
    assert rg["settling_time_s"] < lq["settling_time_s"]
    assert rg["max_tilt_deg"] <= RIG.loop.max_tilt_deg + 1e-9


def test_push_is_recovered_and_the_ball_kept():
    dv = 0.3 / math.sqrt(2.0)
    res = run_sim(RIG, "lqr-rg", duration=5.0, start_xy=(0.0, 0.0), pushes=[(1.0, dv, dv)])
    assert not res.metrics["ball_lost"] and res.ok
    x, y = res.array("truth_x"), res.array("truth_y")
    t = np.array([r.t for r in res.records])
    assert np.max(np.hypot(x, y)) > 0.05  # the push really moved it
    assert np.all(np.hypot(x, y)[t > 3.2] < 0.002)


def test_a_push_is_walked_home_with_more_of_the_limits():
    """The bench's push on a ball following the circle: re-anchored, the governed reference walked home at
    rg_margin (0.38 of each limit) took 3.42 s to bring the ball back within 2 mm; at rg_walk_margin 0.5, 1.42 s
    (noise seed 0; seeds 0-5 worst of the bench's four push cases 1.96-4.12 -> 1.68-1.81 s)."""
    from ballplate.evaluation.scenarios import CIRCLE_SPEC, PUSH_BAND_M, recover_time, truth_at_capture
    from ballplate.control.trajectories import parse_trajectory

    def recovery(params):
        traj = parse_trajectory(CIRCLE_SPEC, RIG)
        dv = (0.3 * math.cos(math.radians(120.0)), 0.3 * math.sin(math.radians(120.0)))
        res = run_sim(RIG, "lqr-rg", params=params, duration=10.0, start_xy=(0.08, 0.0), seed=0,
                      pushes=[(6.13, *dv)], trajectory=traj)
        assert not res.metrics["ball_lost"]
        t, x, y, rx, ry = truth_at_capture(res, traj)
        return recover_time(t, np.hypot(x - rx, y - ry), 6.13, PUSH_BAND_M)

    walked, plain = recovery({}), recovery({"rg_walk_margin": 0.0})
    assert walked is not None and plain is not None
    assert walked < 2.0 and walked < 0.7 * plain, (walked, plain)


def test_a_step_from_rest_is_not_taken_for_a_push():
    """Noise seed 0's step re-anchors at first sight (a resting ball, a noisy first velocity): it must walk
    home at rg_margin, exactly as without the push margin."""
    runs = [run_sim(RIG, "lqr-rg", params=p, duration=2.0, start_xy=(0.1, 0.0), seed=0)
            for p in ({}, {"rg_walk_margin": 0.0}, {"rg_walk_margin": 0.9, "rg_push_speed_mm_s": 0.0})]
    tilts = [[(r.tilt.roll, r.tilt.pitch) for r in res.records] for res in runs]
    assert tilts[0] == tilts[1]
    assert tilts[2] != tilts[0]  # the step does re-anchor: taken for a push, it would walk home faster


def test_bias_state_holds_the_ball_on_a_plate_that_is_not_level():
    """A plate 0.3-0.4 deg off level: the default's bias state cancels it; without it the ball sits off."""
    from ballplate.sim.plant import Plant

    def late_rms(estimator_params, plant, seed):
        res = run_sim(RIG, "lqr-rg", duration=6.0, start_xy=(0.1, 0.0), seed=seed, plant=plant,
                      estimator_params=estimator_params)
        d = [math.hypot(r.truth["x_now"], r.truth["y_now"]) for r in res.records if r.t > 3.0]
        return math.sqrt(np.mean(np.square(d))), res
    for seed, plant in ((0, Plant(roll_offset_deg=0.3, pitch_offset_deg=-0.25)),
                        (1, Plant(roll_offset_deg=-0.2, pitch_offset_deg=0.35))):
        off, _ = late_rms({"bias_accel": 0.0}, plant, seed)
        on, res = late_rms({}, plant, seed)
        assert on < 0.7 * off and on < 1.2e-3, (seed, off, on)
        assert res.records[-1].est.ax_bias != 0.0  # the estimate is on the state the loop logs


def test_the_holding_design_is_for_a_resting_reference_only():
    """Near a moving reference the stiff design tracks (the soft one lagged the circle: 1.68 mm RMS
    with it, 0.80 mm without, measured on the default plant)."""
    from ballplate.control.registry import make_controller

    ctrl = make_controller("lqr-rg", RIG, RIG.control_period)
    assert ctrl.p["hold_band_mm"] > 0 and ctrl.p["hold_on_moving_ref"] == 0
    near = BallState(x=0.081, y=0.0, vx=0.0, vy=0.12, valid=True)
    ctrl.update(0.0, near, Reference(x=0.08, y=0.0))
    assert ctrl.hold_distance == pytest.approx(0.001)
    ctrl.update(RIG.control_period, near, Reference(x=0.08, y=0.0, vx=0.0, vy=0.126))
    assert ctrl.hold_distance == math.inf
    both = make_controller("lqr-rg", RIG, RIG.control_period, {"hold_on_moving_ref": 1})
    both.update(0.0, near, Reference(x=0.08, y=0.0, vx=0.0, vy=0.126))
    assert both.hold_distance == pytest.approx(0.001)
