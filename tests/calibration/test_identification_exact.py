"""The identification fit's small parts against facts written out by hand: the report's lines to the
character, the latency's parabola vertex in closed form, the replay grid's span, and the replay's order
of commands sent at one instant (the later one is the target in force), the windows cut from the
measurements and the running integral they are fitted with."""

import math

import numpy as np
import pytest

from ballplate.calibration.identification import (
    GRID_S,
    Estimate,
    Identification,
    Recording,
    _best,
    _BlockFit,
    _cumulative,
    _design,
    _level_steps,
    _replay_at,
    _windows,
    plate_tilt,
)
from ballplate.core.config import RigConfig
from ballplate.geometry.kinematics import Kinematics


def _identification(**over) -> Identification:
    fields = dict(level_roll_deg=Estimate(0.1234, 0.0107, True), level_pitch_deg=Estimate(-0.5, 0.02, False, "flat"),
                  latency_frames=Estimate(2.346, 0.126, True), gain=Estimate(7.0123, 0.051, True), hollow=False,
                  rolling=Estimate(math.nan, math.nan, False, "too short"), rig=RigConfig(), windows=7, frames=1234,
                  notes=["a note", "another"])
    fields.update(over)
    return Identification(**fields)


def test_the_report_lines_to_the_character():
    assert _identification().lines() == [
        "identify: 1234 frames in 7 windows of 2 s",
        "  plate level error, roll  +0.123 +- 0.011 deg",
        "  plate level error, pitch -0.500 +- 0.020 deg   NOT DETERMINED: flat",
        "  latency (camera+transport) +2.35 +- 0.13 frames",
        "  ball gain k g            +7.01 +- 0.05 m/s^2   -> solid (5/7)",
        "  rolling resistance       NOT DETERMINED: too short",
        "  a note",
        "  another",
    ]


@pytest.mark.parametrize("hollow, kind", [(True, "hollow (3/5)"), (None, "n/a")])
def test_the_report_names_the_ball_kind_the_gain_points_to(hollow, kind):
    lines = _identification(hollow=hollow, notes=[], rolling=Estimate(-0.01234, 0.00056, True)).lines()
    assert lines[4] == f"  ball gain k g            +7.01 +- 0.05 m/s^2   -> {kind}"
    assert lines[5] == "  rolling resistance       -0.0123 +- 0.0006 m/s^2"
    assert len(lines) == 6


def test_the_report_ends_with_the_restitution_line_then_the_notes():
    class Restitution:
        def line(self):
            return "  restitution 0.80"

    lines = _identification(restitution=Restitution()).lines()
    assert lines[-3:] == ["  restitution 0.80", "  a note", "  another"]


def _parabola(grid, vertex, curvature=3.0, floor=1.0):
    return curvature * (np.asarray(grid) - vertex) ** 2 + floor


@pytest.mark.parametrize("vertex", [0.0137, 0.0218, 0.0301, 0.0431])
def test_the_best_latency_is_the_vertex_of_the_parabola_through_the_least_residual(vertex):
    grid = 0.01 * np.arange(6)  # the least residual at index 1, 2, 3 and 4 (the last but one)
    assert _best(grid, _parabola(grid, vertex)) == pytest.approx(vertex, abs=1e-12)


def test_the_best_latency_at_an_end_of_the_grid_is_that_end():
    grid = 0.01 * np.arange(5)
    assert _best(grid, _parabola(grid, -0.003)) == 0.0
    assert _best(grid, _parabola(grid, 0.047)) == pytest.approx(0.04, abs=0.0)


def _recording(t_meas, t_cmd, steps=None) -> Recording:
    rig = RigConfig()
    if steps is None:
        steps = np.repeat([_level_steps(Kinematics(rig))], len(t_cmd), axis=0)
    return Recording(np.asarray(t_meas, float), np.zeros((len(t_meas), 2)), np.asarray(t_cmd, float),
                     np.asarray(steps, np.int64), rig)


@pytest.mark.parametrize("t_meas, t_cmd", [
    ([1.0, 1.5, 2.0, 2.6], [1.3, 1.6, 2.2]),  # measured first and last
    ([1.4, 1.5, 2.0, 2.1], [1.0, 1.6, 2.2, 2.7]),  # commanded first and last
])
def test_the_plate_is_replayed_from_before_the_first_to_after_the_last_row(t_meas, t_cmd):
    grid, roll, pitch = plate_tilt(_recording(t_meas, t_cmd))
    first, last = min(t_meas[0], t_cmd[0]), max(t_meas[-1], t_cmd[-1])
    assert grid[0] == pytest.approx(first - 0.1, abs=1e-12)
    assert np.diff(grid) == pytest.approx(GRID_S, abs=1e-9)
    assert last + 0.05 - GRID_S <= grid[-1] < last + 0.05
    # level targets throughout: the plate never tilts
    assert np.abs(roll).max() < 1e-9 and np.abs(pitch).max() < 1e-9


def test_of_commands_sent_at_one_instant_the_last_recorded_is_in_force():
    """Rows arrive out of time order (the replay sorts them); of two sent at one instant, the one
    recorded later is the target the motors go to."""
    rig = RigConfig()
    home = _level_steps(Kinematics(rig))
    instants = np.random.default_rng(3).permutation(300) * 0.02
    t_cmd = np.repeat(instants, 2)  # every instant twice: first a decoy, then the target
    offsets = np.array([(7 if i % 2 == 0 else 3) * (1 + (i // 2) % 5) for i in range(len(t_cmd))])
    steps = np.asarray(home)[None, :] + offsets[:, None]
    rec = _recording([0.0], t_cmd, steps)
    # at 1000x the rig's acceleration each move (at most 35 steps) ends long before the next command
    order = np.argsort(instants)
    times = instants[order] + 0.019
    pos = _replay_at(rec, times, home, rig.stepper.max_accel_steps_s2 * 1000.0)
    assert np.array_equal(np.round(pos), steps[1::2][order])


def test_the_running_integral_starts_at_zero_and_is_exact_for_a_straight_line():
    dt = 0.25
    t = dt * np.arange(9)
    y, want = 2.0 * t + 3.0, t * t + 3.0 * t
    for _ in range(3):  # memory just freed, full of other numbers, is what a new array may be given
        junk = np.full(9, 7.5)
        del junk
        assert _cumulative(y, dt) == pytest.approx(want, abs=1e-12)


def test_the_windows_are_runs_of_good_measurements_cut_every_two_seconds():
    t = np.arange(320) / 64.0  # 2 s is exactly 128 samples
    ok = np.ones(320, bool)
    ok[200:203] = ok[215:220] = ok[231:240] = False  # runs of 12 (kept) and 11 (too short) between
    windows = _windows(t, ok)
    expected = [np.arange(0, 128), np.arange(128, 200), np.arange(203, 215), np.arange(240, 320)]
    assert len(windows) == len(expected)
    for got, want in zip(windows, expected):
        assert np.array_equal(got, want)


# A ball that obeys the fit's equation: along x, x'' = G ux(t - L) + Gp + f sx(t) + c ax''(t - L), along y
# the same with uy, Gr, sy and ay; every input a sinusoid a sin(w s + p), whose double integral is
# -a sin(w s + p) / w^2 (the constants and the lines of integration are each window's own x0 and v0).
TRUTH = dict(G=6.9, Gp=0.021, Gr=-0.034, f=0.047, c=0.0123, L=0.0437)
WAVES = dict(ux=(0.02, 1.3, 0.0), uy=(0.015, 0.7, 0.4), sx=(1.0, 2.1, 1.0), sy=(1.0, 1.7, -0.3),
             ax=(0.011, 0.9, 0.2), ay=(0.012, 1.1, 1.5))


def _wave(name, s, integrals=0):
    a, w, p = WAVES[name]
    return a * np.sin(w * s + p) * (-1.0 / (w * w)) ** (integrals // 2)


def _ball_that_obeys_the_equation():
    grid = np.arange(0.0, 30.0, GRID_S)
    t = np.arange(1.0, 28.0, 1.0 / 60.0)
    L = TRUTH["L"]
    x = (TRUTH["G"] * _wave("ux", t - L, 2) + 0.5 * TRUTH["Gp"] * t * t + TRUTH["f"] * _wave("sx", t, 2)
         + TRUTH["c"] * _wave("ax", t - L) + 0.3 - 0.02 * t)
    y = (TRUTH["G"] * _wave("uy", t - L, 2) + 0.5 * TRUTH["Gr"] * t * t + TRUTH["f"] * _wave("sy", t, 2)
         + TRUTH["c"] * _wave("ay", t - L) - 0.1 + 0.01 * t)
    parts = (grid, _wave("ux", grid), _wave("uy", grid), _wave("sx", grid), _wave("sy", grid), t,
             np.column_stack([x, y]), _wave("ax", grid), _wave("ay", grid))
    return parts, _windows(t, np.ones(t.size, bool))


def test_the_block_fit_recovers_the_equation_of_a_ball_that_obeys_it():
    parts, windows = _ball_that_obeys_the_equation()
    assert len(windows) == 14
    fit = _BlockFit(parts, windows)
    truth = [TRUTH[k] for k in ("G", "Gp", "Gr", "f", "c")]
    sol, res = fit.fit(TRUTH["L"], np.arange(len(windows)))
    assert sol == pytest.approx(truth, rel=5e-5)
    assert res < 1e-12  # the integration on a 2 ms grid is all that is left
    # the same on a draw of windows with repeats, and the fitted latency where the residual is least
    sol, _ = fit.fit(TRUTH["L"], [3, 3, 0, 7, 13, 13, 13, 5])
    assert sol == pytest.approx(truth, rel=2e-4)
    taus = TRUTH["L"] + 0.01 * np.arange(-3, 4)
    res = fit.residuals(taus, np.arange(len(windows)))
    assert int(np.argmin(res)) == 3 and res[0] > 100 * res[3] and res[-1] > 100 * res[3]


def test_the_stacked_system_recovers_the_same_equation():
    parts, windows = _ball_that_obeys_the_equation()
    A, b = _design(TRUTH["L"], *parts, windows)
    n_w = len(windows)
    assert A.shape == (2 * sum(w.size for w in windows), 4 * n_w + 5)
    sol = np.linalg.lstsq(A, b, rcond=None)[0]
    assert sol[4 * n_w:] == pytest.approx([TRUTH[k] for k in ("G", "Gp", "Gr", "f", "c")], rel=5e-5)
    r = A @ sol - b
    assert r @ r < 1e-12
