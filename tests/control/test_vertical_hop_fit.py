"""The vertical channel's impact fit on a steady bounce: impacts re-timed, the sightings' offset learnt."""

import math
import statistics

import numpy as np

from ballplate.control.vertical import VerticalEstimator
from ballplate.core.config import G

FRAME = 1.0 / 60.0
APEX = 0.03
E = 0.88


def steady_bounce(seconds, noise, offset, seed=0):
    """Sightings (t, height over the plate, plate z, plate vz) of a ball bouncing to APEX on a plate whose
    sine stroke rises through 0 at the impact law's speed V = u (1 - e) / (1 + e) at each impact (every
    T = 2 u / g), heights seen ``offset`` high with white ``noise``; and the true impact times."""
    u = math.sqrt(2.0 * G * APEX)
    period = 2.0 * u / G
    speed = u * (1.0 - E) / (1.0 + E)
    w = 2.0 * math.pi / period
    rng = np.random.default_rng(seed)
    out = []
    t0 = 0.003  # the first impact; the ball starts in the air, falling from APEX
    for k in range(int(seconds / FRAME)):
        t = k * FRAME + 0.002 * rng.standard_normal() * 0.5
        phase = (t - t0) % period
        z = u * phase - 0.5 * G * phase * phase
        pz, pv = speed / w * math.sin(w * (t - t0)), speed * math.cos(w * (t - t0))
        out.append((t, max(z - pz, 0.0) + offset + noise * rng.standard_normal(), pz, pv))
    impacts = [t0 + k * period for k in range(int(seconds / period) + 1)]
    return out, impacts


def run(sightings, hop_fit):
    ve = VerticalEstimator(0.0087, restitution=0.8, hop_fit=hop_fit)
    for t, h, pz, pv in sightings:
        ve.update(t, h, pz, pv)
    return ve


def timing_errors(ve, impacts):
    got = [imp.t for imp in ve.impacts if imp.rebound > 0.0][5:]  # after the first hops have taught it
    return [min(abs(t - ti) for ti in impacts) for t in got]


def test_impacts_are_re_timed_from_the_sightings_on_both_sides():
    seen, impacts = steady_bounce(6.0, 0.005, 0.0)
    fitted, filtered = run(seen, True), run(seen, False)
    fit_err, filter_err = timing_errors(fitted, impacts), timing_errors(filtered, impacts)
    assert len(fit_err) > 25
    # 5 mm of noise, ~9 sightings a hop falling and rising at 0.77 m/s: a few ms
    assert statistics.median(fit_err) < 0.004
    assert statistics.median(fit_err) < statistics.median(filter_err)


def test_sightings_that_read_high_are_learnt_and_taken_off():
    seen, impacts = steady_bounce(6.0, 0.004, 0.004, seed=3)
    ve = run(seen, True)
    assert 0.0025 < ve.height_bias < 0.0055
    assert statistics.median(timing_errors(ve, impacts)) < 0.004

