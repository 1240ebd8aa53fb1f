"""An impact timed from the sightings on both sides of it: two parabolas of known g meeting the plate.

Why a fit and not the filter's prediction: a coarse camera's heights (a Pixy2 block's width moves in
steps of several mm of height) leave a Kalman filter's rate, and so its predicted impact, off by
tens of ms, and a filter that takes the impact where it predicted it anchors the next hop there
for good. Between two impacts a ball under gravity alone has one unknown once the impact is fixed
(its speed there), so the sightings of the hop that ended and of the one that began measure the
impact time itself: for each trial time the two speeds are a linear least-squares problem, with
the rebound tied to the approach by the restitution as a prior of known spread, and the time that
explains the sightings best is the impact.

Heights are world z (m) of the ball's bottom; each sighting carries the plate surface's height and
vertical speed under the ball at its time, so a moving plate is met where it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ballplate.core.config import G

TRIAL_STEP_S = 0.001  # impact times tried this far apart, then refined between the best three


@dataclass(frozen=True)
class ImpactFit:
    """The impact that best explains two hops' sightings: when, the plate there, the world speeds."""

    t: float
    plate_z: float
    plate_vz: float
    v_in: float  # world vertical speed just before (m/s; below the plate's: closing)
    v_out: float  # world vertical speed just after
    v_out_var: float  # its variance (m^2/s^2), from the sightings and the prior
    cost: float  # squared residuals over the measurement variance, the prior's term included


def plate_at(sightings, t: float) -> tuple[float, float]:
    """(height, speed) of the plate under the ball at ``t``, linear between the sightings around it."""
    before = [s for s in sightings if s[0] <= t]
    after = [s for s in sightings if s[0] > t]
    if before and after:
        (t0, _, z0, _), (t1, _, z1, _) = before[-1], after[0]
        speed = (z1 - z0) / (t1 - t0)
        return z0 + speed * (t - t0), speed
    edge = before[-1] if before else after[0]
    return edge[2] + edge[3] * (t - edge[0]), edge[3]


def _solve_speeds(sightings, t_i: float, restitution: float, r: float, rebound_sigma: float):
    """Least squares of (v_in, v_out) for an impact at ``t_i``: (ImpactFit, or None where fewer than two
    sightings precede it, none follows, or the speeds do not close and leave)."""
    pz, pv = plate_at(sightings, t_i)
    da = ya = db = yb = 0.0
    n_a = n_b = 0
    for t, z, _, _ in sightings:
        d = t - t_i
        y = z - pz + 0.5 * G * d * d  # z = pz + v d - g d^2 / 2 on either side
        if d < 0.0:
            da, ya, n_a = da + d * d, ya + d * y, n_a + 1
        else:
            db, yb, n_b = db + d * d, yb + d * y, n_b + 1
    if n_a < 2 or n_b < 1 or da <= 0.0 or db <= 0.0:
        return None
    approach = ya / da - pv  # the hop before's own speed sets the prior's spread
    if approach >= 0.0:
        return None
    e = restitution
    # prior: v_out - pv = -e (v_in - pv), i.e. v_out + e v_in = (1 + e) pv, sigma rebound_sigma |approach|
    w = r / (rebound_sigma * approach) ** 2
    c = (1.0 + e) * pv
    a11, a12, a22 = da + w * e * e, w * e, db + w
    b1, b2 = ya + w * e * c, yb + w * c
    det = a11 * a22 - a12 * a12
    v_in = (b1 * a22 - a12 * b2) / det
    v_out = (a11 * b2 - a12 * b1) / det
    if v_in >= pv or v_out <= pv:
        return None
    cost = w * (v_out + e * v_in - c) ** 2
    for t, z, _, _ in sightings:
        d = t - t_i
        v = v_in if d < 0.0 else v_out
        cost += (z - (pz + v * d - 0.5 * G * d * d)) ** 2
    return ImpactFit(t_i, pz, pv, v_in, v_out, r * a11 / det, cost / r)


def fit_impact(sightings, t_guess: float, span: float, restitution: float, r: float,
               rebound_sigma: float) -> ImpactFit | None:
    """The impact within ``span`` s of ``t_guess`` that best explains ``sightings``.

    ``sightings``: (t, ball z, plate z, plate vz) in time order, from the hop that ended at the
    impact and the one after it; ``r`` the height's measurement variance (m^2); ``rebound_sigma``
    the rebound's spread about ``-restitution`` times the approach, as a fraction of it. Trial
    times every :data:`TRIAL_STEP_S`, then the parabola through the best one and its neighbours.
    None when no trial time has two sightings before it and one after.
    """
    n = max(int(math.ceil(span / TRIAL_STEP_S)), 1)
    trials = [t_guess + k * TRIAL_STEP_S for k in range(-n, n + 1)]
    fits = [_solve_speeds(sightings, t, restitution, r, rebound_sigma) for t in trials]
    scored = [(f.cost, k) for k, f in enumerate(fits) if f is not None]
    if not scored:
        return None
    _, k = min(scored)
    best = fits[k]
    if 0 < k < len(fits) - 1 and fits[k - 1] is not None and fits[k + 1] is not None:
        lo, mid, hi = fits[k - 1].cost, best.cost, fits[k + 1].cost
        bend = lo - 2.0 * mid + hi
        if bend > 0.0:
            shift = 0.5 * (lo - hi) / bend * TRIAL_STEP_S
            refined = _solve_speeds(sightings, trials[k] + shift, restitution, r, rebound_sigma)
            if refined is not None and refined.cost <= best.cost:
                best = refined
    return best
