"""The restitution of a bounce fitted as one sequence of hops: the flight's closed form against a numerical
integration, closed-form decaying bounces measured as coarsely as a Pixy2 measures them, and too few hops."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ballplate.calibration.hop_sequence import PlateHeave, fit_sequence, flight
from ballplate.calibration.restitution import (MIN_IMPACTS, BounceTrack, restitution_from_hops,
                                               restitution_from_track)
from ballplate.core.errors import DatasetError

G = 9.81
HOME, RADIUS, FPS = 0.0377, 0.020, 60.0
STEP_MM = 8.8  # a Pixy2 height reading's step near the plate (a pixel of block width is about 15 mm)


@pytest.mark.parametrize("w0", [0.9, -0.4])
def test_flight_with_drag_follows_the_equation_of_motion(w0):
    """z'' = -g - c |z'| z', integrated numerically, against the closed forms (tan rising, tanh falling)."""
    c = 0.14  # a ping-pong ball's rho Cd A / 2m

    def motion(_, y):
        return [y[1], -G - c * abs(y[1]) * y[1]]

    s = np.linspace(0.0, 0.3, 31)
    ref = solve_ivp(motion, (0.0, 0.3), [0.01, w0], rtol=1e-11, atol=1e-13, dense_output=True).sol(s)
    z, w = flight(0.01, w0, s, c)
    assert np.max(np.abs(z - ref[0])) < 1e-9 and np.max(np.abs(w - ref[1])) < 1e-9
    z0, w0_ = flight(0.01, w0, s, 0.0)
    assert np.allclose(z0, 0.01 + w0 * s - 0.5 * G * s * s) and np.allclose(w0_, w0 - G * s)


def decaying_drop(e: float, h0: float):
    """The ball centre's height over a plate held at home, dropped from ``h0`` at t = 0: hop k rises to
    e^2k h0 (no drag), then it rests."""
    def ball(t):
        start, v = math.sqrt(2 * h0 / G), e * math.sqrt(2 * G * h0)
        if t < start:
            return HOME + RADIUS + h0 - 0.5 * G * t * t
        while t > start + 2 * v / G:
            start, v = start + 2 * v / G, e * v
            if v * v / (2 * G) < 5e-4:
                return HOME + RADIUS
        s = t - start
        return HOME + RADIUS + v * s - 0.5 * G * s * s

    return ball


def coarse_track(ball, duration: float, bias_mm: float = 1.7) -> BounceTrack:
    """60 fps heights above the plate rounded to the Pixy2's steps, read ``bias_mm`` high; the drive's
    reports once a frame."""
    t = np.arange(0.003, duration, 1.0 / FPS)
    gap_mm = (np.array([ball(s) for s in t]) - HOME - RADIUS) * 1000.0
    measured = (np.round(gap_mm / STEP_MM) * STEP_MM + bias_mm) / 1000.0 + RADIUS
    return BounceTrack(t, measured, np.full_like(t, HOME), t.copy(), np.full_like(t, HOME), RADIUS)


@pytest.mark.parametrize("e, arcs_time_it", [(0.75, False), (0.8, False), (0.92, True)])
def test_a_decaying_bounce_read_in_pixy2_steps_gives_its_restitution(e, arcs_time_it):
    """Hops of 30, 17, 9.5 mm ... (e = 0.75) last 9, 7, 5 frames, read in 8.8 mm steps: too coarse for
    an arc per flight (no three impacts timed; at e = 0.92 the hops last long enough), but the sequence
    of hops the impact law ties together gives e from all the heights at once, within its uncertainty."""
    track = coarse_track(decaying_drop(e, 0.030), 3.0)
    if not arcs_time_it:
        with pytest.raises(DatasetError, match="impacts could be timed"):
            restitution_from_track(track)
    est = restitution_from_hops(track)
    assert est.determined, est.line()
    assert est.impacts >= MIN_IMPACTS
    assert abs(est.value - e) <= max(3 * est.sigma, 0.01), est.line()
    assert est.naive == pytest.approx(est.value, abs=1e-3)  # the plate is still: nothing to take out


def test_a_bounce_on_a_moving_plate_is_read_with_the_plate_s_speed_at_each_impact():
    """The least-acceleration steady bounce (impacts every T = 2u/g, the plate rising at
    V = u (1 - e)/(1 + e) at each): v_out = v_in, so a still-plate reading would say 1."""
    e, apex = 0.8, 0.030
    u = math.sqrt(2 * G * apex)
    period, speed = 2 * u / G, u * (1 - e) / (1 + e)
    slope = 4 * speed / period

    def plate(t):
        s = t % period
        r = period - s
        return HOME + speed * s - 0.5 * slope * s * s if s <= period / 2 else HOME - speed * r + 0.5 * slope * r * r

    def ball(t):
        s = t % period
        return HOME + RADIUS + u * s - 0.5 * G * s * s

    t = np.arange(0.003, 1.0, 1.0 / FPS)
    fine = np.arange(0.0, 1.1, 5e-4)
    heave = PlateHeave(fine, np.array([plate(s) for s in fine]))
    world = np.array([ball(s) for s in t])
    fit = fit_sequence(t, np.round(world * 1000.0 / STEP_MM) * STEP_MM / 1000.0, heave, RADIUS)
    assert fit.seen >= 5
    assert abs(fit.value - e) <= max(3 * fit.sigma, 0.01), (fit.value, fit.sigma)
    assert abs(fit.naive - e) > 0.03  # the plate speed at the impacts matters: the same fit without it is far off


def test_too_few_hops_above_the_noise_are_refused_with_how_many_and_the_noise():
    """e = 0.5 from 30 mm: two hops (7.5 and 1.9 mm), then the ball rests: two impacts tell no spread, so
    no restitution, and the line says how many hops it saw and what it needs."""
    est = restitution_from_hops(coarse_track(decaying_drop(0.5, 0.030), 1.5))
    assert not est.determined
    assert est.impacts == 2
    line = est.line()
    assert "NOT DETERMINED: only 2 hops rise above the heights' noise" in line and f"need {MIN_IMPACTS}" in line
    assert "\n" not in line


def test_a_ball_at_rest_whose_heights_flicker_by_a_step_shows_no_hop():
    """A Pixy2 block a pixel off reads a resting ball a whole step (8.8 mm) high or low, on single frames
    and, where the ball sits on a pixel's edge, for five frames in a row (a stretch as long as an 8 mm
    hop): a short hop fits such a stretch, but no hop explains the heights better than the ball at
    rest does, so none is counted."""
    rng = np.random.default_rng(3)
    t = np.arange(0.003, 3.0, 1.0 / FPS)
    flicker = rng.choice([-1.0, 0.0, 1.0], size=len(t), p=[0.08, 0.84, 0.08]) * STEP_MM
    for start in range(10, len(t), 40):
        flicker[start:start + 5] = STEP_MM
    z = RADIUS + (1.7 + flicker) / 1000.0
    track = BounceTrack(t, z, np.full_like(t, HOME), t.copy(), np.full_like(t, HOME), RADIUS)
    est = restitution_from_hops(track)
    assert est.impacts == 0 and not est.determined
