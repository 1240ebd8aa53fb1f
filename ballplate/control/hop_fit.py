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
    """The impact that best explains two hops' sightings: when, the plate there, the world speeds, and
    the height the sightings read the ball at on the plate (their offset)."""

    t: float
    plate_z: float
    plate_vz: float
    v_in: float  # world vertical speed just before (m/s; below the plate's: closing)
    v_out: float  # world vertical speed just after
    v_out_var: float  # its variance (m^2/s^2), from the sightings and the prior
    offset: float  # the sightings' height over the true one (m): where the two parabolas meet, over the plate
    cost: float  # squared residuals over the measurement variance, the priors' terms included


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


def _solve3(a, b):
    """x with a x = b for a symmetric 3x3 ``a`` (rows of tuples), and a's inverse's middle diagonal
    element; None when singular."""
    (a11, a12, a13), (_, a22, a23), (_, _, a33) = a
    c11 = a22 * a33 - a23 * a23
    c12 = a13 * a23 - a12 * a33
    c13 = a12 * a23 - a13 * a22
    det = a11 * c11 + a12 * c12 + a13 * c13
    if not det > 0.0:
        return None
    c22 = a11 * a33 - a13 * a13
    c23 = a12 * a13 - a11 * a23
    c33 = a11 * a22 - a12 * a12
    x = ((c11 * b[0] + c12 * b[1] + c13 * b[2]) / det, (c12 * b[0] + c22 * b[1] + c23 * b[2]) / det,
         (c13 * b[0] + c23 * b[1] + c33 * b[2]) / det)
    return x, c22 / det


def _solve_speeds(sightings, t_i: float, restitution: float, r: float, rebound_sigma: float,
                  offset_sigma: float, plate_sigma: float):
    """Least squares of (v_in, v_out, offset) for an impact at ``t_i``: (ImpactFit, or None where fewer than
    two sightings precede it, none follows, or the speeds do not close and leave)."""
    pz, pv = plate_at(sightings, t_i)
    da = ya = sa = db = yb = sb = sy = 0.0
    n_a = n_b = 0
    for t, z, _, _ in sightings:
        d = t - t_i
        y = z - pz + 0.5 * G * d * d  # z = pz + offset + v d - g d^2 / 2 on either side
        sy += y
        if d < 0.0:
            da, ya, sa, n_a = da + d * d, ya + d * y, sa + d, n_a + 1
        else:
            db, yb, sb, n_b = db + d * d, yb + d * y, sb + d, n_b + 1
    if n_a < 2 or n_b < 1 or da <= 0.0 or db <= 0.0:
        return None
    approach = ya / da - pv  # the hop before's own speed sets the prior's spread
    if approach >= 0.0:
        return None
    e = restitution
    # prior: v_out - pv = -e (v_in - pv), i.e. v_out + e v_in = (1 + e) pv, its spread the restitution's
    # (rebound_sigma of the approach) and the plate speed's, which enters (1 + e) times
    w = r / ((rebound_sigma * approach) ** 2 + ((1.0 + e) * plate_sigma) ** 2)
    wb = r / offset_sigma ** 2  # and the offset about 0
    c = (1.0 + e) * pv
    got = _solve3(((da + w * e * e, w * e, sa), (w * e, db + w, sb), (sa, sb, n_a + n_b + wb)),
                  (ya + w * e * c, yb + w * c, sy))
    if got is None:
        return None
    (v_in, v_out, offset), var = got
    if v_in >= pv or v_out <= pv:
        return None
    cost = w * (v_out + e * v_in - c) ** 2 + wb * offset * offset
    for t, z, _, _ in sightings:
        d = t - t_i
        v = v_in if d < 0.0 else v_out
        cost += (z - (pz + offset + v * d - 0.5 * G * d * d)) ** 2
    return ImpactFit(t_i, pz, pv, v_in, v_out, r * var, offset, cost / r)


def fit_impact(sightings, t_guess: float, span: float, restitution: float, r: float,
               rebound_sigma: float, offset_sigma: float = 0.01, plate_sigma: float = 0.0) -> ImpactFit | None:
    """The impact within ``span`` s of ``t_guess`` that best explains ``sightings``.

    ``sightings``: (t, ball z, plate z, plate vz) in time order, from the hop that ended at the
    impact and the one after it; ``r`` the height's measurement variance (m^2); ``rebound_sigma``
    the rebound's spread about ``-restitution`` times the approach, as a fraction of it;
    ``offset_sigma`` the prior spread (m) of the sightings' offset, the height a camera whose size
    reads a little large or small sees the ball at on the plate (both parabolas meet there);
    ``plate_sigma`` how far (m/s) the plate's speed under the ball may be from the sightings' at the
    impact (a commanded plate's speed against the drive's, which lags it).
    Trial times every :data:`TRIAL_STEP_S`, then the parabola through the best one and its
    neighbours. None when no trial time has two sightings before it and one after.
    """
    n = max(int(math.ceil(span / TRIAL_STEP_S)), 1)
    trials = [t_guess + k * TRIAL_STEP_S for k in range(-n, n + 1)]
    fits = [_solve_speeds(sightings, t, restitution, r, rebound_sigma, offset_sigma, plate_sigma) for t in trials]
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
            refined = _solve_speeds(sightings, trials[k] + shift, restitution, r, rebound_sigma, offset_sigma,
                                     plate_sigma)
            if refined is not None and refined.cost <= best.cost:
                best = refined
    return best
