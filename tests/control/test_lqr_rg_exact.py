"""The lqr-rg reference governor piece by piece, against its statement
(ballplate/control/controllers/lqr_rg.py).

- the response rows: for each period k of the horizon (rg_horizon_s / dt periods, at least two),
  the rows (c, cd, -K x) of the unsaturated closed loop x(k+1) = (A - B K) x(k) from x(0) = unit
  vectors, checked against that loop run here; the shift is minus the position column.
- ``_kappa``: the largest kappa in [0, 1] with |a + kappa d| <= lim row by row (|d| <= 1e-15 is no
  constraint), on hand-made arrays.
- ``_reanchor_shift``: the smallest shift along the segment from 0 to the minimiser of the worst
  ratio max |a + s b| / lim that brings it to max(1, its minimum); golden section over [-span, span]
  (30 steps, the bracket shrinks by g = (sqrt 5 - 1) / 2 each), then 20 halvings of [0, 1].
- ``reference_offset``: first sight puts the governed reference on the ball; the limits each row may
  use are the rig's minus what the reference's own motion takes (at least 5 % of it) times
  rg_margin; one kappa for both axes; a demand over rg_reanchor times the limits three periods in
  a row re-anchors, using rg_recover_margin instead of rg_margin; a re-anchor with the ball slipping
  faster than rg_push_speed_mm_s against the reference is a push, and from the next period the walk
  home uses rg_walk_margin (0: rg_margin) until the offset is under 1 mm. These are checked with hand-made
  response rows (set on a built controller) so that every number is hand-computable.
- ``update``: a frame without a ball forgets the offset.
"""

import cmath
import math
from dataclasses import replace

import numpy as np
import pytest

from ballplate.control.controllers.lqr_rg import LQRGovernor
from ballplate.core.config import GeometryConfig, load_rig
from ballplate.core.types import BallState, Reference

pytestmark = pytest.mark.exact

RIG = load_rig()
G_RATIO = 0.5 * (math.sqrt(5.0) - 1.0)
TOL = dict(rel=1e-12, abs=1e-15)


def worst(a, b, lim, s):
    return float(np.max(np.abs(np.asarray(a) + s * np.asarray(b)) / np.asarray(lim)))


def test_parameters_are_the_lqrs_with_the_tuned_defaults_then_the_governors_own():
    from ballplate.control.controllers.lqr import LQR_PARAMS
    from ballplate.control.controllers.lqr_rg import _OVERRIDES

    params = LQRGovernor.params
    assert [p.name for p in params] == [p.name for p in LQR_PARAMS] + [
        "rg_margin", "rg_horizon_s", "rg_recover_margin", "rg_reanchor", "rg_walk_margin", "rg_push_speed_mm_s",
        "rg_step_margin"]
    for mine, base in zip(params, LQR_PARAMS):
        assert (mine.help, mine.low, mine.high, mine.unit) == (base.help, base.low, base.high, base.unit)
        assert mine.default == _OVERRIDES.get(base.name, base.default), base.name
    assert {p.name for p, b in zip(params, LQR_PARAMS) if p.default != b.default} == set(_OVERRIDES)
    assert params[0].unit == "mm" and params[0].name == "pos_mm"


def test_with_defaults_replaces_only_the_named_defaults():
    from ballplate.control.base import Param
    from ballplate.control.controllers.lqr_rg import _with_defaults

    base = (Param("a", 1.0, "help a", 0.0, 2.0, "mm"), Param("b", 2.0, "help b", -1.0, 5.0, "s"),
            Param("c", 3.0, "help c"))
    out = _with_defaults(base, {"a": 1.5, "c": 0.25})
    assert out == (Param("a", 1.5, "help a", 0.0, 2.0, "mm"), Param("b", 2.0, "help b", -1.0, 5.0, "s"),
                   Param("c", 0.25, "help c"))
    assert isinstance(out, tuple)
    assert _with_defaults(base, {}) == base


# --- the response rows -------------------------------------------------------------------

@pytest.mark.parametrize("horizon, dt, steps", [(0.106, 0.02, 5), (0.114, 0.02, 6), (0.1, 0.1, 2), (0.1, 0.2, 2)])
def test_rows_are_the_closed_loop_tilt_rate_and_input_over_the_horizon(horizon, dt, steps):
    c = LQRGovernor(RIG, dt, rg_horizon_s=horizon)
    n = len(c.K)
    assert c.rg_rows.shape == (3 * steps, n)
    closed = c.A - c.B @ c.K[None, :]
    for j in range(n):
        x = np.zeros(n)
        x[j] = 1.0
        for k in range(steps):
            np.testing.assert_allclose(c.rg_rows[3 * k:3 * k + 3, j], [x[c.idx["c"]], x[c.idx["cd"]], -(c.K @ x)],
                                       rtol=1e-9, atol=1e-12)
            x = closed @ x
    np.testing.assert_array_equal(c.rg_shift, -c.rg_rows[:, c.idx["p"]])


def test_reset_forgets_the_offset_and_the_counters():
    c = LQRGovernor(RIG, 0.02)
    assert c.offset is None and c.last_kappa == 1.0 and c.reanchors == 0 and c.out_count == 0
    for k in range(3):
        c.update(0.02 * k, BallState(0.1, 0.0, 2.0, 0.0), Reference())
    assert c.offset is not None and c.last_kappa < 1.0
    c.reanchors, c.out_count = 5, 2
    c.reset()
    assert c.offset is None and c.last_kappa == 1.0 and c.reanchors == 0 and c.out_count == 0
    assert c.t_prev is None  # the LQR's own state too


# --- the ratio test ----------------------------------------------------------------------

def test_kappa_is_the_tightest_row_up_and_down_capped_to_zero_and_one():
    k = LQRGovernor._kappa
    a = np.array([0.0, 0.1, 0.2])
    d = np.array([0.5, 0.5, 0.1])
    assert k(a, d, np.full(3, 1.0)) == 1.0  # (2, 1.8, 8): capped at 1
    assert k(a, d, np.full(3, 0.3)) == pytest.approx(0.4, **TOL)  # (0.6, 0.4, 1)
    # rows moving down are bounded by -lim: (lim + a) / -d
    a = np.array([0.2, -0.3])
    d = np.array([0.5, -0.25])
    assert k(a, d, np.array([0.5, 0.35])) == pytest.approx(0.2, **TOL)  # up 0.6, down 0.05 / 0.25
    assert k(a, d, np.array([0.3, 0.9])) == pytest.approx(0.2, **TOL)  # up 0.1 / 0.5, down 2.4
    assert k(-a, -d, np.array([0.3, 0.9])) == pytest.approx(0.2, **TOL)  # the mirror image
    assert k(a, d, np.array([1.0, 1.0])) == 1.0
    # a row already out in the direction it moves: 0; out but moving back in: no bound from it
    assert k(np.array([1.5]), np.array([0.5]), np.array([1.0])) == 0.0
    assert k(np.array([-1.5]), np.array([-0.5]), np.array([1.0])) == 0.0
    assert k(np.array([-1.5]), np.array([0.5]), np.array([1.0])) == 1.0
    assert k(np.array([1.5]), np.array([-5.0]), np.array([1.0])) == pytest.approx(0.5, **TOL)  # (1 + 1.5) / 5


def test_kappa_ignores_rows_the_move_does_not_change():
    k = LQRGovernor._kappa
    for d in (0.0, 1e-15, -1e-15, 1e-16):
        assert k(np.array([5.0, 0.0]), np.array([d, 0.0]), np.array([1.0, 1.0])) == 1.0, d
        assert k(np.array([-5.0, 0.0]), np.array([d, 0.0]), np.array([1.0, 1.0])) == 1.0, d
    # just over the threshold they count
    assert k(np.array([0.0]), np.array([2e-15]), np.array([1e-15])) == pytest.approx(0.5, **TOL)
    assert k(np.array([0.0]), np.array([-2e-15]), np.array([1e-15])) == pytest.approx(0.5, **TOL)


# --- re-anchoring ------------------------------------------------------------------------

BISECT = 2.0 ** -20  # the bisection's resolution, as a fraction of the minimiser's shift


@pytest.mark.parametrize("a, b, lim, span, first", [
    ([3.0, -0.5], [-1.0, 0.2], [1.0, 1.0], 10.0, 2.0),  # |3 - s| <= 1 first at s = 2 (minimum 0.083 at 2.92)
    ([-3.0, 0.0], [-1.0, 0.0], [1.0, 1.0], 10.0, -2.0),  # the other way: |-3 - s| <= 1 at s = -2
    ([3.0, -0.5], [-1.0, 0.2], [2.0, 1.0], 10.0, 1.0),  # a looser first row: |3 - s| <= 2
    ([0.0, 0.0, 1.0], [-0.1, -0.2, -0.4], [0.95, 0.95, 0.95], 0.3, 0.125),  # (1 - 0.95) / 0.4
])
def test_reanchor_shift_is_the_first_admissible_shift_toward_the_minimum(a, b, lim, span, first):
    s = LQRGovernor._reanchor_shift(np.array(a), np.array(b), np.array(lim), span=span)
    assert worst(a, b, lim, s) <= 1.0 + 1e-6
    # no smaller shift in the same direction is admissible: s is within one halving above it, or
    # below it by what the 1e-6 relative allowance on the goal admits (lim / slope 1e-6, at most 2.4e-6 here)
    assert abs(first) - 3e-6 <= abs(s) <= abs(first) + 2.0 * span * BISECT
    assert math.copysign(1.0, s) == math.copysign(1.0, first)


def test_reanchor_shift_goes_as_low_as_it_can_when_nothing_is_admissible():
    # max(|3 - s|, |1 + s|): least (2) at s = 1, where nothing is admissible; from 0 it falls to 2 at s = 1
    a, b, lim = np.array([3.0, 1.0]), np.array([-1.0, 1.0]), np.array([1.0, 1.0])
    s = LQRGovernor._reanchor_shift(a, b, lim, span=10.0)
    assert s == pytest.approx(1.0, abs=1e-5)
    # the minimum beyond the span: the search stops at its edge, and the shift is there
    a, b, lim = np.array([30.0]), np.array([-1.0]), np.array([1.0])
    s = LQRGovernor._reanchor_shift(a, b, lim, span=10.0)
    assert s == pytest.approx(10.0, abs=1e-4)
    s = LQRGovernor._reanchor_shift(-a, b, lim, span=10.0)
    assert s == pytest.approx(-10.0, abs=1e-4)


def test_reanchor_shift_from_an_admissible_start_is_one_halving_of_the_golden_sections_result():
    # |0.5 - 0.01 s| falls over all of [-10, 10]: each golden step moves lo to x1, the bracket is
    # [10 - 20 g^30, 10] after 30 steps, its middle 10 - 10 g^30; s = 0 is admissible already, so every
    # halving keeps the upper end down to 2^-20 of it
    a, b, lim = np.array([0.5]), np.array([-0.01]), np.array([1.0])
    s = LQRGovernor._reanchor_shift(a, b, lim, span=10.0)
    assert s == pytest.approx((10.0 - 10.0 * G_RATIO ** 30) * BISECT, rel=1e-9)
    s = LQRGovernor._reanchor_shift(a, -b, lim, span=10.0)  # rising: the bracket closes on -10 instead
    assert s == pytest.approx(-(10.0 - 10.0 * G_RATIO ** 30) * BISECT, rel=1e-9)
    # a minimum inside: the bracket holds it, (1 - 0.2 s) least at 5
    s = LQRGovernor._reanchor_shift(np.array([1.0]), np.array([-0.2]), lim, span=10.0)
    assert s == pytest.approx(5.0 * BISECT, rel=2e-5)


def test_reanchor_shift_admits_the_goal_with_a_relative_allowance_of_one_in_a_million():
    # |1.05 - 0.01 s| <= 1 (1 + 1e-6) first at s = 4.9999, not 5: the allowance is 1e-4 here, ten
    # times the bisection's resolution (10 / 2^20)
    s = LQRGovernor._reanchor_shift(np.array([1.05]), np.array([-0.01]), np.array([1.0]), span=10.0)
    assert 4.9999 - 1e-9 <= s <= 4.9999 + 10.0 * BISECT


def test_reanchor_shift_ties_in_the_golden_section_keep_the_upper_part():
    # a demand no shift changes: every comparison ties, the bracket closes on +span, and s = 0 being
    # admissible, the result is 2^-20 of the bracket's middle, on the positive side
    s = LQRGovernor._reanchor_shift(np.array([2.0, 0.5]), np.array([0.0, 0.0]), np.array([1.0, 1.0]), span=10.0)
    assert s == pytest.approx((10.0 - 10.0 * G_RATIO ** 30) * BISECT, rel=1e-9)


def test_reanchor_shift_admits_a_demand_exactly_at_the_allowed_goal():
    # for any falling ratio the golden section follows the same path to the same middle B (read off an
    # admissible start: B 2^-20, exact); then a demand that equals goal (1 + 1e-6) to the last bit at
    # s = B / 2 is admitted at the first halving, and no later halving goes below it
    lim, b = np.array([1.0]), np.array([-0.01])
    B = LQRGovernor._reanchor_shift(np.array([0.5]), b, lim, span=10.0) / BISECT
    target = 1.0 * (1.0 + 1e-6)
    step_b = (0.5 * B) * -0.01
    a0 = target - step_b
    assert abs(a0 + step_b) / 1.0 == target  # exact in floating point
    s = LQRGovernor._reanchor_shift(np.array([a0]), b, lim, span=10.0)
    assert s == 0.5 * B


# --- the governor step on hand-made rows -------------------------------------------------

def governed(rows_p, rows_v=(0.0, 0.0, 0.0), rows_c=(0.0, 0.0, 0.0), rows_cd=(0.0, 0.0, 0.0), r=None,
             limits=(1.0, 1.0, 1.0), **params):
    """An lqr-rg whose response rows are two periods: zero, then (c, cd, w) per unit of error in p, v, c, cd."""
    params = {"stiction_ff": 0.0, **params}
    c = LQRGovernor(r or RIG, 0.02, delay_s=0.02, int_mm_s=0.0, hold_band_mm=0.0, **params)
    assert list(c.idx) == ["p", "v", "c", "cd"]
    rows = np.zeros((6, 4))
    rows[3:, 0], rows[3:, 1], rows[3:, 2], rows[3:, 3] = rows_p, rows_v, rows_c, rows_cd
    c.rg_rows = rows
    c.rg_shift = -rows[:, 0]
    c.c_max, c.cd_max, c.w_max = limits
    return c


def offset(c, x, y, vx=0.0, vy=0.0, ref=Reference(), acc=(0.0, 0.0), jerk=(0.0, 0.0), snap=(0.0, 0.0)):
    return c.reference_offset(BallState(x, y, vx, vy), ref, acc, jerk, snap)


def test_first_sight_starts_on_the_ball_and_one_kappa_walks_both_axes_home():
    c = governed((1.0, 2.0, 4.0), rg_margin=0.5)  # every row may use 0.5
    # offsets 0.25, -0.1; the w row binds on x: 0.5 / (4 * 0.25) = 0.5 (y alone would allow 1.25)
    assert offset(c, 0.25, -0.1) == (pytest.approx(0.125, **TOL), pytest.approx(-0.05, **TOL))
    assert c.last_kappa == pytest.approx(0.5, **TOL)
    # the ball stays: x's w row is at its limit (4 * 0.125 = 0.5), nothing moves
    assert offset(c, 0.25, -0.1) == (pytest.approx(0.125, **TOL), pytest.approx(-0.05, **TOL))
    assert c.last_kappa == 0.0
    # the ball comes 50 mm closer: x's w row (0.5 - 0.3) / 0.5 = 0.4 binds (y's rows allow 1.5, 9, 4)
    assert offset(c, 0.2, -0.1) == (pytest.approx(0.075, **TOL), pytest.approx(-0.03, **TOL))
    assert c.last_kappa == pytest.approx(0.4, **TOL)
    assert c.reanchors == 0 and c.out_count == 0


def test_first_sight_offset_of_each_axis_and_a_move_of_exactly_one_metre():
    c = governed((1.0, 2.0, 4.0), rg_margin=0.5)
    offset(c, -1.0, 0.3, ref=Reference(0.0, 0.1))  # offsets -1 (a move of +1 m) and 0.2
    assert c.last_kappa == pytest.approx(0.125, **TOL)  # 0.5 / 4
    assert c.offset == [pytest.approx(-0.875, **TOL), pytest.approx(0.175, **TOL)]


def test_first_sight_offset_is_the_ball_less_the_reference():
    c = governed((1.0, 2.0, 4.0), rg_margin=0.5)
    offset(c, 0.3, 0.0, ref=Reference(0.1, 0.0))  # offset 0.2: kappa 0.5 / 0.8
    assert c.last_kappa == pytest.approx(0.625, **TOL)
    assert c.offset == [pytest.approx(0.075, **TOL), 0.0]


def test_nothing_to_move_is_a_kappa_of_one():
    c = governed((1.0, 2.0, 4.0), rg_margin=0.5)
    assert offset(c, 0.1, -0.2, ref=Reference(0.1, -0.2)) == (0.0, 0.0)
    assert c.last_kappa == 1.0


@pytest.mark.parametrize("row", [0, 1, 2])
@pytest.mark.parametrize("axis", [0, 1])
def test_each_rows_limit_is_the_rigs_less_the_references_own_use_times_the_margin(row, axis):
    rows_p = [0.0, 0.0, 0.0]
    rows_p[row] = 1.0
    acc, jerk, snap = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
    acc[axis], jerk[axis], snap[axis] = 0.6, -0.3, 0.2
    # the limits 2, 0.5, 4 less |0.6|, |-0.3|, |0.2|, times 0.5; the other axis keeps the whole limits
    expected = [0.7, 0.1, 1.9][row]
    c = governed(rows_p, limits=(2.0, 0.5, 4.0), rg_margin=0.5)
    pos = [0.0, 0.0]
    pos[axis] = 4.0  # an offset of 4 m: kappa = lim / 4
    offset(c, *pos, acc=tuple(acc), jerk=tuple(jerk), snap=tuple(snap))
    assert c.last_kappa == pytest.approx(expected / 4.0, **TOL)
    # nearly all of a limit taken: at least 5 % of it stays
    acc[axis], jerk[axis], snap[axis] = -1.99, 0.49, -3.99
    c = governed(rows_p, limits=(2.0, 0.5, 4.0), rg_margin=0.5)
    offset(c, *pos, acc=tuple(acc), jerk=tuple(jerk), snap=tuple(snap))
    assert c.last_kappa == pytest.approx([0.05, 0.0125, 0.1][row] / 4.0, **TOL)


def test_the_prediction_is_the_rows_times_the_error_state_with_the_references_chain():
    # rows on p, v, c, cd (second period only): c-row (1, 0, 0.1, 0), w-row (4, 1, 0, 0.5)
    c = governed((1.0, 0.0, 4.0), rows_v=(0.0, 0.0, 1.0), rows_c=(0.1, 0.0, 0.0), rows_cd=(0.0, 0.0, 0.5),
                 rg_margin=0.5)
    # x: e = (0, 0.05 - 0.02, -0.4, -0.2) -> a = (-0.04, 0, 0.03 - 0.1); the move -0.3 gives d = (0.3, 0, 1.2)
    # limits (1 - 0.4, 1 - 0.2, 1) / 2: kappa = min((0.3 + 0.04) / 0.3, (0.5 + 0.07) / 1.2) = 0.475
    out = offset(c, 0.3, 0.0, vx=0.05, ref=Reference(vx=0.02), acc=(0.4, 0.0), jerk=(0.2, 0.0))
    assert c.last_kappa == pytest.approx(0.475, rel=1e-12)
    assert out == (pytest.approx(0.3 * 0.525, rel=1e-12), 0.0)


def test_a_demand_out_for_three_periods_reanchors_with_the_recovery_margin():
    # w row: 4 per m of position error, 1 per m/s of velocity error; limits 0.5, recovery 0.25
    c = governed((1.0, 2.0, 4.0), rows_v=(0.0, 0.0, 1.0), rg_margin=0.5, rg_recover_margin=0.25, rg_reanchor=1.5)
    ref = Reference(0.0, 0.0)
    for k in range(2):  # demand 1 / 0.5 = 2 > 1.5: out, but only for k + 1 periods
        offset(c, 0.05, 0.0, vx=1.0, ref=ref)
        assert c.out_count == k + 1 and c.reanchors == 0
        assert c.offset == [pytest.approx(0.05, **TOL), 0.0]  # the w row is out: kappa 0
        assert c.last_kappa == 0.0
    offset(c, 0.05, 0.0, vx=1.0, ref=ref)
    assert c.out_count == 3 and c.reanchors == 1
    # the shift s: max(s, 2 s, |1 - 4 s|) / 0.25 is least (4/3) at s = 1/6, the first shift reaching it;
    # then a = (-1/6, -1/3, 1/3), the move -(0.05 + 1/6) = -13/60 is bounded by the w row:
    # kappa = (0.5 - 1/3) / (4 * 13/60) = 5/26, the offset 13/60 * 21/26 = 0.175
    assert c.last_kappa == pytest.approx(5.0 / 26.0, abs=2e-5)
    assert c.offset[0] == pytest.approx(0.175, abs=2e-5) and c.offset[1] == 0.0
    # back inside: the count starts again
    offset(c, 0.0, 0.0, ref=ref)
    assert c.out_count == 0 and c.reanchors == 1


def reanchored(**params):
    """The re-anchor above (the ball at 0.05 m slipping at 1 m/s for three periods), then the ball at rest there."""
    c = governed((1.0, 2.0, 4.0), rows_v=(0.0, 0.0, 1.0), rg_margin=0.5, rg_recover_margin=0.25, rg_reanchor=1.5,
                 **params)
    for _ in range(3):
        offset(c, 0.05, 0.0, vx=1.0)
    assert c.reanchors == 1
    return c, c.offset[0]


@pytest.mark.parametrize("walk", [0.3, 0.35])
def test_after_a_push_the_walk_home_uses_the_walk_margin_until_the_offset_is_home(walk):
    c, o = reanchored(rg_walk_margin=walk)
    assert c.recovering
    # the ball at rest at 0.1 m: the w row binds, a = 4 (0.1 - o), d = 4 o, kappa = (walk - 4 (0.1 - o)) / (4 o)
    # (6/7 and 13/14 with o = 0.175); the cd row allows (walk + 2 (o - 0.1)) / (2 o), more. The demand,
    # 4 |0.1 - o| / walk, stays under rg_reanchor: no second re-anchor. At rg_margin (0.5) kappa would be 1.
    offset(c, 0.1, 0.0)
    assert c.reanchors == 1
    assert c.last_kappa == pytest.approx((walk - 4.0 * (0.1 - o)) / (4.0 * o), rel=1e-12)
    assert c.last_kappa < 1.0
    for _ in range(200):
        if not c.recovering:
            break
        before = math.hypot(*c.offset)
        offset(c, c.offset[0], 0.0)  # the ball kept on the governed reference
        assert math.hypot(*c.offset) < before
    assert not c.recovering and math.hypot(*c.offset) < 1e-3


def test_a_slow_reanchor_or_a_zero_walk_margin_walks_home_at_rg_margin():
    for params in ({"rg_push_speed_mm_s": 1500.0}, {"rg_walk_margin": 0.0}):
        c, _ = reanchored(**params)
        assert c.recovering == ("rg_walk_margin" in params)  # 1 m/s is under 1.5 m/s: not a push
        offset(c, 0.1, 0.0)  # as above, at rg_margin 0.5: the w row allows (0.5 + 0.3) / 0.7, more than the move
        assert c.last_kappa == 1.0 and c.offset == [0.0, 0.0]


def test_reanchoring_is_per_axis_and_needs_a_demand_beyond_the_threshold():
    # x's demand exactly at the threshold (1 / 0.5 = 2), y's beyond it (1.5 / 0.5 = 3): only y re-anchors
    c = governed((1.0, 2.0, 4.0), rows_v=(0.0, 0.0, 1.0), rg_margin=0.5, rg_recover_margin=0.95, rg_reanchor=2.0)
    for _ in range(3):
        offset(c, 0.0, 0.0, vx=1.0, vy=1.5)
    assert c.reanchors == 1 and c.out_count == 3
    # y: |1.5 - 4 s| <= 0.95 first at s = 0.1375 (2 s, s within 0.95); then the w row is out: kappa 0
    assert c.offset == [0.0, pytest.approx(0.1375, abs=1e-6)]
    assert c.last_kappa == 0.0
    # x alone at the threshold is not out
    c = governed((1.0, 2.0, 4.0), rows_v=(0.0, 0.0, 1.0), rg_margin=0.5, rg_recover_margin=0.95, rg_reanchor=2.0)
    for _ in range(4):
        offset(c, 0.0, 0.0, vx=1.0)
    assert c.out_count == 0 and c.reanchors == 0 and c.offset == [0.0, 0.0]
    # x just beyond it: re-anchored at (1.0001 - 0.95) / 4
    c = governed((1.0, 2.0, 4.0), rows_v=(0.0, 0.0, 1.0), rg_margin=0.5, rg_recover_margin=0.95, rg_reanchor=2.0)
    for _ in range(3):
        offset(c, 0.0, 0.0, vx=1.0001)
    assert c.reanchors == 1 and c.offset == [pytest.approx(0.0501 / 4.0, abs=1e-6), 0.0]


def test_reanchoring_searches_within_the_plate_radius():
    r = RIG.replace(geometry=GeometryConfig(plate_radius_mm=100.0))
    c = governed((1.0, 2.0, 4.0), rows_v=(0.0, 0.0, 1.0), r=r, rg_margin=0.5, rg_recover_margin=0.95)
    for _ in range(3):  # demand 10 / 0.5 = 20: the least demand is beyond 0.1 m, so the shift is 0.1 m
        offset(c, 0.0, 0.0, vx=10.0)
    assert c.reanchors == 1
    assert c.offset[0] == pytest.approx(0.1, abs=1e-5)
    offset(c, 0.0, 0.0, vx=10.0)  # still 9.6 / 0.5 out: another 0.1 m
    assert c.reanchors == 2 and c.out_count == 4
    assert c.offset[0] == pytest.approx(0.2, abs=2e-5)


# --- update ------------------------------------------------------------------------------

def test_update_hands_the_lqr_the_governed_reference_and_forgets_it_without_a_ball():
    c = governed((1.0, 2.0, 4.0), rg_margin=0.5)
    c.K = np.array([1.0, 0.0, 0.0, 0.0])  # the first step's w = -(p - governed reference)
    c.update(0.0, BallState(0.25, -0.1), Reference())
    assert c.offset == [pytest.approx(0.125, **TOL), pytest.approx(-0.05, **TOL)]
    w = (c.x_int[0][3] / c.dt, c.x_int[1][3] / c.dt)
    assert w == (pytest.approx(-0.125, **TOL), pytest.approx(0.05, **TOL))
    c.update(0.02, BallState(0.0, 0.0, valid=False), Reference())
    assert c.offset is None
    c.update(0.04, BallState(-0.25, 0.1), Reference())  # seen again: on the ball anew, then kappa 0.5 / 1
    assert c.offset == [pytest.approx(-0.125, **TOL), pytest.approx(0.05, **TOL)]


def test_update_stiction_pulls_toward_the_governed_reference_and_the_bias_band_is_round_the_real_one():
    from ballplate.core.config import BallConfig

    r = RIG.replace(ball=BallConfig(rolling_resistance=0.01))
    c = governed((1.0, 2.0, 4.0), r=r, rg_margin=0.5, stiction_ff=2.0, bias_band_mm=5.0)
    c.K = np.array([0.0, 0.0, 1.0, 0.0])  # the first step's w = the reference acceleration handed on
    c.update(0.0, BallState(0.006, 0.0, ax_bias=0.3, ay_bias=0.2), Reference())
    # the offset 0.006 goes home at once (kappa 0.5 / 0.024, capped at 1) ...
    assert c.offset == [0.0, 0.0]
    kg = 9.81 * 5.0 / 7.0
    # ... so the governed reference is the real one: 6 mm off, beyond the 2.115 mm band: the full breakaway;
    # 6 mm from the real reference is outside the 5 mm bias band: no bias cancelled
    w = (c.x_int[0][3] / c.dt, c.x_int[1][3] / c.dt)
    assert w == (pytest.approx(-2.0 * 0.01 * kg, rel=1e-9), 0.0)
    c = governed((100.0, 0.0, 400.0), r=r, rg_margin=0.5, stiction_ff=2.0, bias_band_mm=5.0)
    c.K = np.array([0.0, 0.0, 1.0, 0.0])
    c.update(0.0, BallState(0.004, 0.0, ax_bias=0.3, ay_bias=0.2), Reference())
    # kappa = 0.5 / (400 * 0.004) = 0.3125: the governed reference at 0.004 * 0.6875 = 2.75 mm, 1.25 mm
    # from the ball, inside the band: the breakaway scaled by 1.25 / 2.115; 4 mm from the real one: bias
    assert c.offset[0] == pytest.approx(0.00275, **TOL)
    assert w_of(c) == (pytest.approx(-2.0 * 0.01 * kg * 0.00125 / 0.002115 - 0.3, rel=1e-9),
                       pytest.approx(-0.2, rel=1e-9))


def w_of(c):
    return c.x_int[0][3] / c.dt, c.x_int[1][3] / c.dt


# --- what counts as a push, and when the walk home ends -----------------------------------

@pytest.mark.parametrize("threshold, push", [(250.0, False), (249.0, True)])
def test_a_push_is_the_ball_faster_than_the_threshold_against_the_moving_reference(threshold, push):
    # ball 1.25 m/s, reference 1.0 m/s along x: 0.25 m/s (250 mm/s, exact in floats) against it; the w row's
    # 8 per m/s of velocity error makes a demand of 2 / 0.5 = 4, over rg_reanchor 1.5: the third period
    # re-anchors. Strictly faster than rg_push_speed_mm_s is a push; at exactly the threshold it is not.
    c = governed((1.0, 2.0, 4.0), rows_v=(0.0, 0.0, 8.0), rg_margin=0.5, rg_recover_margin=0.25,
                 rg_reanchor=1.5, rg_push_speed_mm_s=threshold)
    moving = Reference(0.0, 0.0, 1.0, 0.0)
    for _ in range(3):
        offset(c, 0.05, 0.0, vx=1.25, ref=moving)
    assert c.reanchors == 1
    assert c.recovering == push


def test_the_walk_home_after_a_push_ends_once_the_offset_is_under_one_millimetre():
    for left, still in ((1e-3, True), (0.999e-3, False)):
        c, _ = reanchored(rg_walk_margin=0.5)
        assert c.recovering
        # the ball at rest at 0.15 m holds the governed reference where it is: the w row, 4 x (0.15 - left),
        # is already over its 0.5 in the direction of the move (kappa 0), and its demand (1.19) is under
        # rg_reanchor, so the offset stays exactly where it was put
        c.offset = [left, 0.0]
        offset(c, 0.15, 0.0)
        assert c.last_kappa == 0.0 and c.reanchors == 1 and c.offset == [left, 0.0]
        assert c.recovering == still, left


# --- the margin a measured drive allows, and what the run log says ------------------------

def _identified_with_drive(share):
    """The default rig with the sigmas `identify` writes for the default plant and a drive measured at
    ``share`` of the file's acceleration (as tests/control/test_model_error.py builds them)."""
    return RIG.replace(plate=replace(RIG.plate, level_sigma_deg=0.005),
                       camera=replace(RIG.camera, latency_sigma_frames=0.06),
                       ball=replace(RIG.ball, gain_sigma=0.002),
                       stepper=replace(RIG.stepper, drive_accel_steps_s2=share * RIG.stepper.max_accel_steps_s2))


def _bandwidth(c):
    """The closed loop's fastest pole that is not a pure delay, |ln z| / dt (rad/s)."""
    closed = c.A - c.B @ c.K[None, :]
    return max(abs(cmath.log(z)) for z in np.linalg.eigvals(closed) if abs(z) > 1e-9) / c.dt


def _error(c, level_deg, latency_frames, gain):
    """A model error in closed form: the level's residual tilt over the tilt limit, the latency's phase
    at the loop's bandwidth, the gain's relative error."""
    return (math.sin(math.radians(level_deg)) / math.sin(c.tilt_max)
            + _bandwidth(c) * latency_frames * c.rig.camera.frame_period + gain)


def _unknown_error(c):
    """The unidentified rig's: +-0.5 deg of level, 0.84 frames of latency, a hollow ball's 16 % less gain."""
    return _error(c, 0.5, 0.84, 0.16)


def test_a_measured_drive_holds_the_step_margin_to_what_it_gives():
    # a 0.5x drive: the prediction asks margin x accel_margin of the file's tilt acceleration, and the
    # unidentified rig's headroom (1 + E) on top of that is exactly the 0.5 the drive gives
    c = LQRGovernor(_identified_with_drive(0.5), 0.02)
    unknown = _unknown_error(c)
    assert c.p["rg_margin"] < c.step_margin
    assert c.step_margin * c.p["accel_margin"] * (1.0 + unknown) == pytest.approx(0.5, rel=1e-9)
    # the same with another accel_margin: its share of the limit moves the margin inversely
    c = LQRGovernor(_identified_with_drive(0.5), 0.02, accel_margin=0.95)
    assert c.step_margin * 0.95 * (1.0 + _unknown_error(c)) == pytest.approx(0.5, rel=1e-9)
    # a drive slower than a real build's slowest (0.4x) keeps rg_margin, never less
    c = LQRGovernor(_identified_with_drive(0.30), 0.02)
    assert c.step_margin == c.p["rg_margin"]


def test_a_held_step_margin_replaces_the_rules_and_nothing_else():
    # held: whatever the file's sigmas and drive would give, the margin is the one asked for
    for rig in (RIG, _identified_with_drive(0.5), _identified_with_drive(1.0)):
        assert LQRGovernor(rig, 0.02, rg_step_margin=0.3).step_margin == 0.3
    # not held (0, the default): the rule's margin, bold on an identified file
    assert LQRGovernor(_identified_with_drive(1.0), 0.02).step_margin > 0.45
    # held at rg_margin, an identified file's governor is the unidentified one, command for command:
    # the sigmas and the drive enter the governor through its margin only
    held = LQRGovernor(_identified_with_drive(0.5), 0.02, rg_step_margin=0.383)
    plain = LQRGovernor(RIG, 0.02)
    for c in (held, plain):
        c.reset()
    for k in range(60):
        t = 0.02 * k
        ball = BallState(0.1 * math.cos(0.5 * t), 0.02 * t, -0.05 * math.sin(0.5 * t), 0.02)
        a, b = held.update(t, ball, Reference()), plain.update(t, ball, Reference())
        assert (a.roll, a.pitch) == (b.roll, b.pitch), k
    assert held.last_kappa == plain.last_kappa < 1.0


def test_describe_reports_the_step_margin_and_the_model_error_it_was_set_from():
    c = LQRGovernor(RIG, 0.02)
    d = c.describe()
    # the default rig is unidentified: its model error is the unknown one, and its margin rg_margin
    assert d["step_margin"] == c.p["rg_margin"] == 0.383
    assert d["model_error"] == pytest.approx(_unknown_error(c), rel=1e-9)
    assert d["name"] == "lqr-rg" and d["rg_horizon_s"] == 2.5
    # identified: 2 sigma of each, 0.01 deg of level, 0.12 frames of latency, 0.4 % of gain
    c = LQRGovernor(_identified_with_drive(0.5), 0.02)
    d = c.describe()
    assert d["step_margin"] == c.step_margin and 0.383 < d["step_margin"] < 0.45
    assert d["model_error"] == pytest.approx(_error(c, 0.01, 0.12, 0.004), rel=1e-9)
