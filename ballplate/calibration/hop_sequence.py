"""The restitution of a bounce whose hops are too short to fit one by one: the whole sequence of hops,
simulated over the plate's recorded heave, fitted to every measured height at once.

Why a fit of the sequence: a Pixy2 block's width steps by a pixel for about 15 mm of height, so
its heights move in steps of about 9 mm, and a decaying bounce's hops (30, 19, 12, 8 mm ...) last
a handful of frames each (a 12 mm hop, 6 frames at 60 fps). No parabola can be fitted to a hop of
that, so no impact between two of them is timed by the crossing of arcs. The hops are still tied
to one another by the impact law: where the ball is and how fast it moves at the start, the
restitution ``e`` and the plate's motion fix every later impact (``v_out = e (v_in + V) + V``, ``V``
the plate rising at the impact, from the drive's reported positions) and so every height after it.
Four unknowns (``e``, the ball's height and vertical speed at the first sample in the air, and the
heights' constant bias) are fitted by least squares to all the heights of the window. That fit
alone carries each impact's timing error into every later hop (the plate's speed at an impact
depends on when it falls in the plate's stroke), so it only places the impacts: a hop counts as
seen when it rises above twice that fit's residual RMS, and the impact times of the leading run of
seen hops are then fitted freely (each hop the one arc from the plate's surface at one impact to
the next). Each impact's ``e`` comes from the arcs on either side of it and the plate's speed
there, as in :mod:`ballplate.calibration.restitution`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from ballplate.core.config import G

WINDOW_S = 1.5  # s of heights fitted from the first sample in the air: the decay, or about ten steady hops
STEP_S = 1e-3  # the grid the ball's gap to the plate is searched on for the next impact
REST_HOP_M = 5e-4  # a rebound that would rise less than this above the plate leaves the ball resting
SEEN_NOISE_FACTOR = 2.0  # a hop is seen when it rises above this many residual RMS
START_RESTITUTIONS = (0.6, 0.8, 0.95)
GROWING_WINDOWS_S = (0.35, 0.6, 0.9, 1.2)  # s: the rough fit's windows before the whole one


@dataclass
class HopFit:
    """The restitution at each impact of a fitted sequence of hops."""

    values: np.ndarray  # the impact law's e at each impact with a seen hop after it
    naive: np.ndarray  # the same with the plate taken as still (v_out / v_in)
    impacts: np.ndarray  # the fitted impact times (s); the last one ends the last seen hop
    noise: float  # the rough sequence's residual RMS (m)


class PlateHeave:
    """The plate's height (m) and upward speed (m/s) at any time, from the drive's reported positions."""

    def __init__(self, t: np.ndarray, height: np.ndarray, speed_dt: float):
        self.t, self.h, self.dt = t, height, speed_dt

    def height(self, t):
        return np.interp(t, self.t, self.h)

    def speed(self, t: float) -> float:
        return float((self.height(t + self.dt) - self.height(t - self.dt)) / (2 * self.dt))


def _next_impact(t0: float, z0: float, w0: float, t_end: float, plate: PlateHeave, radius: float):
    """The first time after ``t0`` the ball's bottom on the arc from (``z0``, ``w0``) meets the plate
    (None: not before ``t_end``), linear between the grid points that bracket it."""
    grid = np.arange(t0, t_end + STEP_S, STEP_S)
    s = grid - t0
    gap = z0 + w0 * s - 0.5 * G * s * s - radius - plate.height(grid)
    hit = np.nonzero(gap[1:] <= 0.0)[0]
    if len(hit) == 0:
        return None
    k = hit[0] + 1
    g0, g1 = gap[k - 1], gap[k]
    return float(grid[k - 1] + (grid[k] - grid[k - 1]) * g0 / (g0 - g1))


def simulate_hops(e: float, z0: float, w0: float, times: np.ndarray, plate: PlateHeave,
                  radius: float) -> tuple[np.ndarray, list]:
    """The ball centre's height (m) at ``times`` (from ``times[0]``, in the air at ``z0`` moving up at
    ``w0``), and the impacts as (time, rebound speed relative to the plate): ballistic flights, the
    impact law at each impact, at rest on the plate once a rebound would not rise :data:`REST_HOP_M`."""
    out = np.empty(len(times))
    t0, t_end, impacts = float(times[0]), float(times[-1]), []
    while True:
        hit = _next_impact(t0, z0, w0, t_end, plate, radius)
        stop = t_end + 1.0 if hit is None else hit
        inside = (times >= t0) & (times < stop)
        s = times[inside] - t0
        out[inside] = z0 + w0 * s - 0.5 * G * s * s
        if hit is None:
            return out, impacts
        v_in = G * (hit - t0) - w0  # downward
        lift = plate.speed(hit)
        rebound = e * (v_in + lift)  # relative to the plate
        if rebound <= 0.0 or rebound * rebound / (2 * G) < REST_HOP_M:
            rest = times >= hit
            out[rest] = plate.height(times[rest]) + radius
            return out, impacts
        impacts.append((hit, rebound))
        t0, z0, w0 = hit, float(plate.height(hit)) + radius, rebound + lift


def _fit(times, world, plate, radius, start):
    def residuals(p):
        return simulate_hops(p[0], p[1], p[2], times, plate, radius)[0] + p[3] - world

    return least_squares(residuals, start, bounds=([0.05, -np.inf, -np.inf, -0.05], [0.999, np.inf, np.inf, 0.05]),
                         diff_step=1e-3, x_scale=[0.1, 0.01, 0.1, 0.005])


def rough_sequence(times: np.ndarray, world: np.ndarray, plate: PlateHeave, radius: float):
    """The simulated sequence of hops nearest ``world`` (the best of a few starts on the first
    :data:`GROWING_WINDOWS_S`, each longer window started from the shorter one's: a small error in
    the restitution or in the start moves the later impacts against the plate's strokes, so a fit
    of the whole window at once finds minima that match the first hops only): its impacts as
    (time, rebound speed relative to the plate), the ball's speed down at the first, the heights'
    bias, and the residual RMS (m)."""
    rise = math.sqrt(2 * G * max(float(np.max(world)) - float(np.min(world)), 1e-3))
    starts = [[e, world[0], w, 0.0] for e in START_RESTITUTIONS for w in (0.0, rise, -rise)]
    best = None
    for span in GROWING_WINDOWS_S:
        use = times <= times[0] + span
        fits = [_fit(times[use], world[use], plate, radius, x) for x in (starts if best is None else [best.x])]
        best = min(fits, key=lambda r: r.cost)
    best = _fit(times, world, plate, radius, best.x)
    e, z0, w0, bias = best.x
    noise = math.sqrt(2 * best.cost / max(len(times) - len(best.x), 1))
    impacts = simulate_hops(e, z0, w0, times, plate, radius)[1]
    arrival = G * (impacts[0][0] - times[0]) - w0 if impacts else 0.0
    return impacts, arrival, float(bias), noise


def knot_heights(p: np.ndarray, times: np.ndarray, plate: PlateHeave, radius: float) -> np.ndarray:
    """The ball centre's height at ``times`` (before the last impact) for the impacts at ``p[2:-1]``
    after the first ``p[0]`` it reached falling at ``p[1]``, ``p[-1]`` the heights' bias: each hop the
    one arc of curvature -g from the plate's surface at one impact to the next."""
    knots = np.concatenate([[p[0]], p[2:-1]])
    surface = plate.height(knots) + radius
    out = np.empty(len(times))
    tau = knots[0] - times
    first = times < knots[0]
    out[first] = surface[0] + p[1] * tau[first] - 0.5 * G * tau[first] ** 2
    for k in range(len(knots) - 1):
        span = knots[k + 1] - knots[k]
        inside = (times >= knots[k]) & (times < knots[k + 1])
        s = times[inside] - knots[k]
        up = (surface[k + 1] - surface[k]) / span + 0.5 * G * span
        out[inside] = surface[k] + up * s - 0.5 * G * s * s
    return out + p[-1]


def _fit_knots(times, world, plate, radius, impacts, arrival, bias):
    """The impact times (and the first arrival's speed, the bias) of least squared height error, from the
    rough sequence's: each knot kept within a third of the hops beside it."""
    knots = np.array([t for t, _ in impacts])
    spans = np.diff(knots)
    slack = np.minimum(np.append(spans, spans[-1]), np.insert(spans, 0, spans[0])) / 3
    start = np.concatenate([[knots[0], arrival], knots[1:], [bias]])
    lo = np.concatenate([[knots[0] - slack[0], 0.0], knots[1:] - slack[1:], [-0.05]])
    hi = np.concatenate([[knots[0] + slack[0], 10.0], knots[1:] + slack[1:], [0.05]])
    start = np.clip(start, lo + 1e-9, hi - 1e-9)
    use = times < knots[-1]  # a knot moving past the last sample changes no residual: the spans are bounded
    t, w = times[use], world[use]
    fit = least_squares(lambda p: knot_heights(p, t, plate, radius) - w, start, bounds=(lo, hi),
                        diff_step=1e-4, x_scale=np.concatenate([[0.003, 0.1], np.full(len(knots) - 1, 0.003), [0.003]]))
    return fit.x


def hop_restitutions(times: np.ndarray, world: np.ndarray, plate: PlateHeave, radius: float) -> HopFit:
    """The restitution at every impact of the leading run of seen hops, each from the impact times
    fitted to all the heights at once (``world``: the ball centre's measured height, m, at ``times``,
    from the first sample in the air); none where no rebound rises above the heights' noise.
    """
    use = times <= times[0] + WINDOW_S
    times, world = times[use], world[use]
    impacts, arrival, bias, noise = rough_sequence(times, world, plate, radius)
    seen = 0
    while seen < len(impacts) - 1 and impacts[seen][1] ** 2 / (2 * G) > SEEN_NOISE_FACTOR * noise:
        seen += 1
    if seen < 1:
        return HopFit(np.zeros(0), np.zeros(0), np.zeros(0), noise)
    p = _fit_knots(times, world, plate, radius, impacts[:seen + 1], arrival, bias)
    knots = np.concatenate([[p[0]], p[2:-1]])
    surface = plate.height(knots)
    spans = np.diff(knots)
    rise = np.diff(surface) / spans
    v_out = rise + 0.5 * G * spans
    v_in = np.concatenate([[p[1]], 0.5 * G * spans[:-1] - rise[:-1]])
    lift = np.array([plate.speed(t) for t in knots[:-1]])
    return HopFit((v_out - lift) / (v_in + lift), v_out / v_in, knots, noise)
