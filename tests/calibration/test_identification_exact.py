"""The identification fit's small parts against facts written out by hand: the report's lines to the
character, the latency's parabola vertex in closed form, the replay grid's span, and the replay's order
of commands sent at one instant (the later one is the target in force), the windows cut from the
measurements and the running integral they are fitted with."""

import json
import math

import numpy as np
import pytest

from ballplate.calibration.identification import (
    GRID_S,
    Estimate,
    Identification,
    Recording,
    _ball_kind,
    _best,
    _BlockFit,
    _bootstrap,
    _cumulative,
    _design,
    _drive_fit,
    drive_plate_tilt,
    eliminate_blocks,
    fit_drive,
    _identified_rig,
    _level_estimates,
    _regressors,
    _usable_windows,
    _level_steps,
    _replay_at,
    _windows,
    plate_tilt,
    read_recording,
)
from ballplate.core.config import G, RigConfig
from ballplate.core.errors import DatasetError
from ballplate.geometry.kinematics import Kinematics
from ballplate.sim.steppers import StepperAxis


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
        "  latency, command to ball +2.35 +- 0.13 frames",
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


def _assert_level_from_before_to_after(grid, roll, pitch, t_meas, t_other):
    """The replay's grid runs from 0.1 s before the first row to 0.05 s after the last, the plate level throughout."""
    first, last = min(t_meas[0], t_other[0]), max(t_meas[-1], t_other[-1])
    assert grid[0] == pytest.approx(first - 0.1, abs=1e-12)
    assert np.diff(grid) == pytest.approx(GRID_S, abs=1e-9)
    assert last + 0.05 - GRID_S <= grid[-1] < last + 0.05
    assert np.abs(roll).max() < 1e-9 and np.abs(pitch).max() < 1e-9


@pytest.mark.parametrize("t_meas, t_cmd", [
    ([1.0, 1.5, 2.0, 2.6], [1.3, 1.6, 2.2]),  # measured first and last
    ([1.4, 1.5, 2.0, 2.1], [1.0, 1.6, 2.2, 2.7]),  # commanded first and last
])
def test_the_plate_is_replayed_from_before_the_first_to_after_the_last_row(t_meas, t_cmd):
    grid, roll, pitch = plate_tilt(_recording(t_meas, t_cmd))
    _assert_level_from_before_to_after(grid, roll, pitch, t_meas, t_cmd)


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


def test_a_window_ends_where_the_frames_stopped_arriving():
    """A 0.3 s hole in the frames (a stalled host: the ball's path through it is not recorded) ends the
    window before it; a late frame within three frame intervals does not."""
    t = np.arange(320) / 64.0
    t[100:] += 0.3  # no frame for 0.3 s before frame 100
    t[150:] += 2.5 / 64.0  # frame 150 comes 3.5 intervals after 149: a gap too
    t[200:] += 1.5 / 64.0  # frame 200 2.5 intervals after 199: late, not a gap
    windows = _windows(t, np.ones(320, bool))
    assert [(int(w[0]), int(w[-1])) for w in windows] == [(0, 99), (100, 149), (150, 276), (277, 319)]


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


def test_a_bootstrap_of_the_ball_that_obeys_the_equation_draws_the_truth_every_time():
    parts, windows = _ball_that_obeys_the_equation()
    period = 1.0 / 60.0
    draws = _bootstrap(_BlockFit(parts, windows), len(windows), TRUTH["L"] + 0.004, period, 3, 5, False)
    assert draws.shape == (3, 6)
    assert draws[:, 0] == pytest.approx(TRUTH["L"], abs=2e-4)  # re-fitted within a frame of the start
    for row in draws[:, 1:]:
        assert row == pytest.approx([TRUTH[k] for k in ("G", "Gp", "Gr", "f", "c")], rel=2e-3)


def test_the_level_error_is_the_fitted_offsets_over_the_gain_in_degrees():
    g, gp, gr = 7.0, 0.07, -0.035
    draws = np.array([[0.0, 7.0, 0.07, -0.035, 0, 0], [0.0, 7.0, 0.0707, -0.0357, 0, 0],
                      [0.0, 7.0, 0.0693, -0.0343, 0, 0]])
    roll, pitch = _level_estimates([g, gp, gr], draws, True)
    assert pitch.value == pytest.approx(math.degrees(0.01), rel=1e-12)
    assert roll.value == pytest.approx(math.degrees(0.005), rel=1e-12)  # uy = -sin(roll): the minus
    assert pitch.sigma == pytest.approx(math.degrees(1e-4), rel=1e-9)  # the draws' ratios 0.01 +- 1e-4
    assert roll.sigma == pytest.approx(math.degrees(1e-4), rel=1e-9)
    assert pitch.determined and roll.determined and pitch.why == roll.why == "the level error is not pinned down"
    roll, pitch = _level_estimates([g, gp, gr], draws, False)
    assert not roll.determined and not pitch.determined
    wide = draws.copy()
    wide[:, 2] = [0.07, 0.08, 0.06]  # pitch ratios 0.01 +- 0.00143: 0.082 deg, more than 0.05
    roll, pitch = _level_estimates([g, gp, gr], wide, True)
    assert roll.determined and not pitch.determined
    wide[:, 3] = [-0.035, -0.045, -0.025]
    roll, pitch = _level_estimates([g, gp, gr], wide, True)
    assert not roll.determined
    roll, pitch = _level_estimates([0.0, gp, gr], draws, True)
    assert math.isnan(roll.value) and math.isnan(pitch.value)
    roll, pitch = _level_estimates([0.5, 0.005, -0.0025], draws, True)  # any positive gain divides
    assert pitch.value == pytest.approx(math.degrees(0.01), rel=1e-12)
    assert roll.value == pytest.approx(math.degrees(0.005), rel=1e-12)


@pytest.mark.parametrize("spread_deg, determined", [(0.0499, True), (0.0501, False)])
def test_the_level_error_is_pinned_down_below_a_spread_of_five_hundredths_of_a_degree(spread_deg, determined):
    d = math.radians(spread_deg)  # three draws at m - d, m, m + d: a sample deviation of d
    draws = np.array([[0.0, 1.0, 0.01 - d, 0.01 - d, 0, 0], [0.0, 1.0, 0.01, 0.01, 0, 0],
                      [0.0, 1.0, 0.01 + d, 0.01 + d, 0, 0]])
    roll, pitch = _level_estimates([1.0, 0.01, 0.01], draws, True)
    assert pitch.sigma == pytest.approx(spread_deg, rel=1e-9) and roll.sigma == pytest.approx(spread_deg, rel=1e-9)
    assert pitch.determined is determined and roll.determined is determined


@pytest.mark.parametrize("k, hollow, warned", [(5 / 7, False, False), (3 / 5, True, False), (0.66, False, False),
                                                (0.65, True, False), (0.5, True, True), (0.8, False, True)])
def test_the_ball_kind_is_the_nearer_of_five_sevenths_and_three_fifths(k, hollow, warned):
    notes = []
    assert _ball_kind(Estimate(k * G, 0.01, True), notes) is hollow
    assert bool(notes) == warned
    if warned:
        assert notes == [f"the ball's gain k = {k:.3f} is neither 5/7 nor 3/5: check the mapping's scale "
                         "(a camera height error shows here) before trusting the ball kind"]


def test_an_undetermined_gain_names_no_ball_kind():
    notes = []
    assert _ball_kind(Estimate(0.5 * G, 0.01, False), notes) is None and notes == []


def test_the_rig_file_gets_what_was_determined_rounded_with_its_floors():
    ident = _identification(level_roll_deg=Estimate(0.12345, 0.0021, True),
                            level_pitch_deg=Estimate(-0.23456, 0.0032, True),
                            latency_frames=Estimate(2.345678, 0.004, True), gain=Estimate(4.2, 0.00042, True),
                            hollow=True, notes=[])
    rig = _identified_rig(RigConfig(), ident, 0.0, fitted=True)
    assert rig.plate.level_offset_roll_deg == 0.123 and rig.plate.level_offset_pitch_deg == -0.235
    assert rig.plate.level_sigma_deg == 0.005  # 0.003 is below the floor
    assert rig.camera.latency_frames == 2.35 and rig.camera.latency_sigma_frames == 0.01  # 0.00 -> the floor
    assert rig.ball.hollow is True and rig.ball.gain_sigma == 0.001  # 0.0001 -> the floor
    assert ident.notes == []
    ident = _identification(level_roll_deg=Estimate(0.1, 0.0123, True), level_pitch_deg=Estimate(0.2, 0.0456, True),
                            latency_frames=Estimate(3.0, 0.0345, True), gain=Estimate(4.0, 0.22, True),
                            hollow=False, notes=[])
    rig = _identified_rig(RigConfig(), ident, 0.004, fitted=True)
    assert rig.plate.level_sigma_deg == 0.046 and rig.camera.latency_sigma_frames == 0.03
    assert rig.ball.hollow is False and rig.ball.gain_sigma == 0.055
    assert ident.notes == ["written as latency: camera + the drive's lag at the rig file's stepper limits "
                           "(3.00 frames), which the estimator predicts over"]


def test_the_rig_file_keeps_what_was_not_determined():
    base = RigConfig()
    ident = _identification(level_roll_deg=Estimate(0.1, 0.01, True), level_pitch_deg=Estimate(0.2, 0.1, False),
                            latency_frames=Estimate(2.0, 0.5, False), hollow=None, notes=[])
    rig = _identified_rig(base, ident, 0.0, fitted=False)
    assert rig.plate == base.plate and rig.camera == base.camera and rig.ball == base.ball
    rig = _identified_rig(base, ident, 0.0751, fitted=False)  # a slow drive's lag, told by its positions
    assert base.camera.latency_frames == 1.3 and rig.camera.latency_frames == 5.81  # 1.3 + 4.506 frames
    assert ident.notes == ["the latency is not determined, but the drive lags 75.1 ms more than its transport at "
                           "the rig file's stepper limits: written as the file's 1.3 frames + that = 5.81"]
    # a latency just over the determined sigma, whose fit had a real minimum: the fit's value, without a sigma
    close = _identification(level_roll_deg=Estimate(0.1, 0.01, True), level_pitch_deg=Estimate(0.2, 0.1, False),
                            latency_frames=Estimate(2.0, 0.12, False), hollow=None, notes=[])
    rig = _identified_rig(base, close, 0.0, fitted=True)
    assert rig.camera.latency_frames == 2.0 and rig.camera.latency_sigma_frames == base.camera.latency_sigma_frames
    assert rig.plate == base.plate and rig.ball == base.ball


def test_rolling_resistance_opposes_the_direction_of_rolling_and_the_tilt_enters_as_its_sine():
    t = np.arange(0.0, 1.0, 0.02)
    v = np.array([0.03, -0.04])
    xy = 0.01 + t[:, None] * v[None, :]
    xy[10] = np.nan  # a frame without a measurement is left out of the speed
    rec = Recording(t, xy, t[:1], np.zeros((1, 3), np.int64), RigConfig())
    grid = np.arange(0.1, 0.9, 0.002)
    roll, pitch = 0.3 * np.sin(7 * grid), 0.2 * np.cos(5 * grid)
    g, ux, uy, sx, sy, tm, xym, ax, ay = _regressors(rec, grid, roll, pitch)
    assert g is grid and tm is t and xym is xy
    assert ux == pytest.approx(np.sin(pitch), abs=1e-15)
    assert uy == pytest.approx(-np.sin(roll) * np.cos(pitch), abs=1e-15)
    assert sx == pytest.approx(np.full(grid.size, -0.6), abs=1e-12)  # -(3, -4) / 5
    assert sy == pytest.approx(np.full(grid.size, 0.8), abs=1e-12)
    assert np.array_equal(ax, pitch) and np.array_equal(ay, -roll)
    slow = Recording(t, 0.01 + t[:, None] * np.array([[0.001, 0.0]]), t[:1], np.zeros((1, 3), np.int64), RigConfig())
    sx = _regressors(slow, grid, roll, pitch)[3]
    assert sx == pytest.approx(np.full(grid.size, -0.2), abs=1e-12)  # below 5 mm/s the speed is held at 5 mm/s


def test_too_few_windows_are_refused_with_how_many_there_were():
    t = np.arange(0.0, 8.0, 1.0 / 64.0)  # four windows of 2 s
    xy = np.zeros((t.size, 2))
    rec = Recording(t, xy, t[:1], np.zeros((1, 3), np.int64), RigConfig())
    windows, frames = _usable_windows(rec)
    assert len(windows) == 4 and frames == t.size
    xy[-130:, 1] = np.nan
    with pytest.raises(DatasetError) as err:
        _usable_windows(Recording(t, xy, t[:1], np.zeros((1, 3), np.int64), RigConfig()))
    assert str(err.value) == (f"too little data: {t.size - 130} measured frames in 3 usable windows "
                              "(need 4 windows of 2 s without dropouts)")


def test_eliminating_the_blocks_own_unknowns_leaves_its_inputs_alone_and_takes_integer_columns():
    """Each block's rows less their least-squares fit on the block's own columns (``lstsq`` per block),
    with integer columns as given (a column of ones and a count) and the caller's arrays unchanged."""
    rng = np.random.default_rng(11)
    starts = np.array([0, 5, 12, 20])
    local = np.column_stack([np.ones(26, int), np.concatenate([np.arange(n) for n in (5, 7, 8, 6)])])
    shared, rhs = rng.normal(size=(26, 3)), rng.normal(size=26)
    for given in (local, local.astype(float)):
        before = given.copy(), shared.copy(), rhs.copy()
        a, b = eliminate_blocks(given, shared, rhs, starts)
        for got, kept in zip((given, shared, rhs), before):
            assert np.array_equal(got, kept)
    want = np.column_stack([shared, rhs]).astype(float)
    for lo, hi in zip(starts, [5, 12, 20, 26]):
        block = local[lo:hi].astype(float)
        want[lo:hi] -= block @ np.linalg.lstsq(block, want[lo:hi], rcond=None)[0]
    assert a == pytest.approx(want[:, :-1], abs=1e-12) and b == pytest.approx(want[:, -1], abs=1e-12)


def test_the_bootstrap_is_its_seeds_and_searches_within_a_frame_of_the_latency(capsys):
    parts, windows = _ball_that_obeys_the_equation()
    system, period = _BlockFit(parts, windows), 1.0 / 60.0
    first = _bootstrap(system, len(windows), TRUTH["L"], period, 4, 9, False)
    assert np.array_equal(_bootstrap(system, len(windows), TRUTH["L"], period, 4, 9, False), first)
    assert not np.array_equal(_bootstrap(system, len(windows), TRUTH["L"], period, 4, 10, False), first)
    # started three frames late, each draw's latency stays within a frame of the start: at its lowest end
    late = TRUTH["L"] + 3 * period
    draws = _bootstrap(system, len(windows), late, period, 2, 9, False)
    assert draws[:, 0] == pytest.approx(np.full(2, late - period), abs=1e-12)
    # started two frames early, at the highest end (the grid's last 2.5 ms step before a frame on)
    early = TRUTH["L"] - 2 * period
    draws = _bootstrap(system, len(windows), early, period, 2, 9, False)
    assert np.all((early + period - 0.0025 <= draws[:, 0]) & (draws[:, 0] < early + period))
    assert capsys.readouterr().err == ""  # no progress bar unless asked


def test_a_bootstrap_of_one_window_draws_that_window():
    parts, windows = _ball_that_obeys_the_equation()
    draws = _bootstrap(_BlockFit(parts, windows[:1]), 1, TRUTH["L"], 1.0 / 60.0, 2, 0, False)
    assert draws[:, 1] == pytest.approx(np.full(2, TRUTH["G"]), rel=1e-3)


def _drive_recording():
    rig = RigConfig()
    return Recording(np.zeros(1), np.zeros((1, 2)), np.zeros(1), np.zeros((1, 3), np.int64), rig,
                     np.zeros(2), np.zeros((2, 3), np.int64))


def test_the_drive_fit_notes_what_the_drive_showed_and_writes_its_lag(monkeypatch):
    import ballplate.calibration.identification as ident

    rec = _drive_recording()
    a0, period = rec.rig.stepper.max_accel_steps_s2, rec.rig.camera.frame_period
    found = [Estimate(0.0951, 0.0005, True), Estimate(0.85 * a0, 0.02 * a0, True), 1.2345, 0.1154]
    monkeypatch.setattr(ident, "fit_drive", lambda r: tuple(found))
    notes = []
    delay, accel, written, slow_lag = _drive_fit(rec, 0.03, True, notes)
    assert (delay, accel) == (found[0], found[1])
    assert written == pytest.approx(0.03 + 0.1154, abs=1e-15) and slow_lag == pytest.approx(0.1154 - 0.0951, abs=1e-15)
    # the camera's part 0.03 s = 1.80 frames at 60 fps
    assert notes == [f"the drive's reported positions: transport delay 95.1 ms, acceleration {0.85 * a0:.0f} steps/s^2 "
                     "(0.85x the rig file's); the replay matches them to 1.2 steps RMS; the latency is the camera's part "
                     "1.80 frames (positions to the ball received, the shafts' backlash included) + the drive's lag at "
                     "the rig file's stepper limits 115.4 ms"]
    notes = []
    found[1] = Estimate(a0, 0.02 * a0, False, "never fast")
    assert _drive_fit(rec, 0.03, False, notes)[3] == 0.0  # a run that does not move tells no lag
    assert notes == ["the drive's reported positions: transport delay 95.1 ms, acceleration not determined "
                     "(never fast); the replay matches them to 1.2 steps RMS; the latency is the camera's part "
                     "1.80 frames (positions to the ball received, the shafts' backlash included) + the drive's lag at "
                     "the rig file's stepper limits 115.4 ms"]
    # a lag no more than a tenth of a frame over the pure delay is none
    for lag in (0.0951 + 0.1 * period, 0.0951 + 0.05 * period, 0.0951 - 0.05 * period):
        found[3] = lag
        assert _drive_fit(rec, 0.03, True, [])[3] == 0.0
    found[3] = 0.0951 + 0.11 * period
    assert _drive_fit(rec, 0.03, True, [])[3] == pytest.approx(0.11 * period, abs=1e-15)
    rec.drive_t = None
    assert _drive_fit(rec, 0.03, True, notes) == (None, None, 0.03, 0.0)


def _driven_recording(delay, accel_scale, later_delay, size=60):
    """Targets sent every 40 ms for 12 s, and the positions a drive reports every 10 ms: the simulator's own
    steppers at the rig's speed and ``accel_scale`` times its acceleration, each target reaching them
    ``delay`` after it was sent (``later_delay`` from 8.5 s on)."""
    rig = RigConfig()
    home = _level_steps(Kinematics(rig))
    rng = np.random.default_rng(4)
    t_cmd = np.arange(0.0, 12.0, 0.04)
    steps = np.asarray(home)[None, :] + rng.integers(-size, size + 1, (t_cmd.size, 3))
    axes = [StepperAxis(h, rig.stepper.max_speed_steps_s, rig.stepper.max_accel_steps_s2 * accel_scale) for h in home]
    arrive = t_cmd + np.where(t_cmd < 8.5, delay, later_delay)
    drive_t = np.arange(0.005, 12.0, 0.01)
    drive_steps, k = [], 0
    for t in drive_t:
        while k < t_cmd.size and arrive[k] <= t:
            for axis, target in zip(axes, steps[k]):
                axis.retarget(arrive[k], int(target))
            k += 1
        drive_steps.append([int(round(a.state_at(t)[0])) for a in axes])
    return Recording(np.zeros(1), np.zeros((1, 2)), t_cmd, steps, rig, drive_t, np.array(drive_steps, np.int64))


def test_the_drive_fit_finds_the_delay_and_acceleration_of_its_first_eight_seconds():
    rec = _driven_recording(0.0115, 0.7, 0.029)
    a0 = rec.rig.stepper.max_accel_steps_s2
    delay, accel, rms, as_filed = fit_drive(rec)
    assert delay.value == pytest.approx(0.0115, abs=0.0005) and delay.determined
    assert accel.value == pytest.approx(0.7 * a0, rel=0.03) and accel.determined
    assert delay.sigma == 0.0005 and accel.sigma == pytest.approx(0.02 * a0, rel=1e-12)  # the fine grid's steps
    assert rms < 1.0  # whole steps reported: rounding is all that is left
    assert as_filed > delay.value  # the file's faster steppers need more delay to match a slower drive


@pytest.mark.parametrize("t_meas, drive_t", [
    ([1.0, 1.5, 2.0, 2.6], [1.3, 1.6, 2.2]),  # measured first and last
    ([1.4, 1.5, 2.0, 2.1], [1.0, 1.6, 2.2, 2.7]),  # reported first and last
])
def test_the_drive_plate_is_interpolated_from_before_the_first_to_after_the_last_row(t_meas, drive_t):
    rig = RigConfig()
    home = np.asarray(_level_steps(Kinematics(rig)))
    rec = _recording(t_meas, [1.0])
    rec.drive_t, rec.drive_steps = np.asarray(drive_t), np.repeat(home[None, :], len(drive_t), axis=0)
    grid, roll, pitch = drive_plate_tilt(rec)
    _assert_level_from_before_to_after(grid, roll, pitch, t_meas, drive_t)


def test_a_drive_whose_moves_never_reach_its_acceleration_limit_leaves_it_undetermined():
    rec = _driven_recording(0.0115, 0.7, 0.0115, size=1)  # moves of a step or two
    delay, accel, rms, _ = fit_drive(rec)
    assert not accel.determined
    assert accel.why == "the run's moves never reach the acceleration limit: it is left as the rig file says"


def _written_recording(path, rig_name="bench rig", received=True, drive_every=1):
    """A closed-loop recording written row by row: frames at 50 ms, ball seen on all but frame 2, a command on
    every even frame, the drive's report on every ``drive_every``-th command row."""
    from dataclasses import asdict

    from ballplate.core.types import Observation
    from ballplate.sources.dataset_format import DatasetWriter

    rig = RigConfig().replace(name=rig_name)
    meta = {"source": {"kind": "test"}, "fps": 20.0, "width_px": 32, "height_px": 24,
            "rig": dict(asdict(rig), name=rig_name)}
    with DatasetWriter(path, meta) as w:
        for i in range(8):
            t = 0.05 * i
            cols = {} if i == 2 else {"x_mm": 10.0 + i, "y_mm": -5.0 - 2 * i}
            if i % 2 == 0:
                cols.update(controller_updated=True, steps=[100 + i, 200 + i, 300 + i], t_cmd_s=t + 0.004)
                if (i // 2) % drive_every == 0:
                    cols.update(drive_t_s=t + 0.001, drive_steps=[1 + i, 2 + i, 3 + i])
            obs = Observation(t=t, frame_index=i, pixel=None, received_t=t + 0.03 if received else None)
            w.write_frame(obs, **cols)
    return path


def test_a_recording_reads_as_its_rows_say(tmp_path):
    rec = read_recording(_written_recording(tmp_path / "rec"))
    t = 0.05 * np.arange(8)
    assert rec.t_meas == pytest.approx(t + 0.03, abs=1e-12)  # the receive times, where recorded
    seen = np.array([i != 2 for i in range(8)])
    assert np.isnan(rec.xy[2]).all() and np.isfinite(rec.xy[seen]).all()
    assert rec.xy[seen] == pytest.approx(np.column_stack([10.0 + np.arange(8), -5.0 - 2 * np.arange(8)])[seen] / 1000.0,
                                         abs=1e-15)
    assert rec.t_cmd == pytest.approx(t[::2] + 0.004, abs=1e-12)
    assert rec.steps.dtype == np.int64 and rec.steps.tolist() == [[100 + i, 200 + i, 300 + i] for i in range(0, 8, 2)]
    assert rec.rig.name == "bench rig"
    assert rec.drive_t == pytest.approx(t[::2] + 0.001, abs=1e-12)
    assert rec.drive_steps.dtype == np.int64
    assert rec.drive_steps.tolist() == [[1 + i, 2 + i, 3 + i] for i in range(0, 8, 2)]
    other = RigConfig().replace(name="given")
    assert read_recording(tmp_path / "rec", other).rig is other


def test_without_receive_times_a_recording_reads_capture_time_plus_latency(tmp_path):
    rec = read_recording(_written_recording(tmp_path / "rec", received=False))
    latency = rec.rig.camera.latency_s
    assert latency > 0.0
    assert rec.t_meas == pytest.approx(0.05 * np.arange(8) + latency, abs=1e-12)


def test_drive_reports_on_too_few_command_rows_are_not_used(tmp_path):
    assert read_recording(_written_recording(tmp_path / "rec", drive_every=2)).drive_t is None  # 2 of 4 rows


def test_a_recording_without_its_rig_names_the_flag_to_give(tmp_path):
    path = _written_recording(tmp_path / "rec")
    meta = json.loads((path / "meta.json").read_text())
    del meta["rig"]
    (path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError) as err:
        read_recording(path)
    assert str(err.value) == f"{path}: its metadata holds no rig; give --rig"
