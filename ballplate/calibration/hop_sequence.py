"""The restitution of a bounce whose hops are too short to fit one by one: the whole sequence of hops,
simulated over the plate's heave, fitted to every measured height at once.

Why a fit of the sequence: a Pixy2 block's width steps by a pixel for about 15 mm of height, so
its heights move in steps of about 9 mm, and a decaying bounce's hops (30, 19, 12, 8 mm ...) last
a handful of frames each (a 12 mm hop, 6 frames at 60 fps). No parabola can be fitted to a hop of
that, so no impact between two of them is timed by the crossing of arcs. The hops are still tied
to one another by the impact law: where the ball is and how fast it moves at the start, the
restitution ``e`` and the plate's motion fix every later impact (``v_out = e (v_in + V) + V``, ``V``
the plate rising at the impact) and so every height after it. Four unknowns (``e``, the ball's
height and vertical speed at the first sample in the air, and the heights' constant bias) are
fitted by least squares to all the heights of the window, from a few starts on a short window,
each longer window started from the shorter one's (a small error in the restitution moves the
later impacts against the plate's strokes, so a fit of the whole window at once finds minima that
match the first hops only).

The plate's speed at an impact decides ``e`` (a steady bounce leaves as fast as it came), so the
plate must be known between the drive's reports (once a frame): :class:`PlateHeave` takes the
drive's motion replayed at its fitted acceleration and delay where the caller has it.

The uncertainty is the jackknife's over the hops (each hop's heights left out in turn; the
heights' quantisation is not white noise, and the fit's own covariance reads it too small), but
never under :data:`SIGMA_FLOOR`: what every hop shares (the heights' steps, the camera's height
scale, the plate's tilt under the ball) moves all of them alike, which no resampling of the hops
sees. Against the simulator's known restitution on seeds the floor was not chosen on (plants of
0.75-0.92, the Pixy2, ``benchmarks/bench_restitution.py --seeds 4,5,6``) the restitution identify
reports is off by 0.012 RMS, 0.025 at worst. A hop counts as seen when it rises above
:data:`SEEN_NOISE_FACTOR` times the fit's residual RMS, and none is where the fit leaves no less
than :data:`MIN_EXPLAINED` times less than a ball at rest would (a rolling ball's heights, a
Pixy2's flicker: 1.0). The flights carry the ball's air drag (the rig's ``[ball]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.core.config import G

WINDOW_S = 1.5  # s of heights fitted from the first sample in the air: the decay, or about ten steady hops
STEP_S = 1e-3  # the grid the ball's gap to the plate is searched on for the next impact
SEARCH_S = 0.25  # s of that grid evaluated at once (a 75 mm hop lasts 0.25 s)
REST_HOP_M = 5e-4  # a rebound that would rise less than this above the plate leaves the ball resting
SEEN_NOISE_FACTOR = 2.0  # a hop is seen when it rises above this many residual RMS
MIN_EXPLAINED = 1.5  # a ball at rest must leave this many times the fit's residual RMS (a bounce: 1.8-6)
START_RESTITUTIONS = (0.6, 0.8, 0.95)
GROWING_WINDOWS_S = (0.35, 0.6, 0.9, 1.2)  # s: the windows fitted before the whole one
SIGMA_FLOOR = 0.01  # about the fit's RMS error against the simulator's restitution (benchmarks/bench_restitution.py)


@dataclass
class SequenceFit:
    """The restitution one fitted sequence of hops gives, with what the fit saw of them."""

    value: float
    sigma: float  # the jackknife's over the seen hops, at least SIGMA_FLOOR
    seen: int  # impacts whose rebound rose above the heights' noise
    noise: float  # the fit's residual RMS (m)
    naive: float  # the same fit with the plate's speed left out of the impact law


def flight(z0: float, w0: float, s, drag: float):
    """The height and upward speed ``s`` after leaving ``z0`` moving up at ``w0``, under gravity and the
    quadratic air drag ``drag`` (deceleration per squared speed, 1/m; 0: the parabola): the closed forms
    with the terminal speed ``u = sqrt(g / drag)``, ``w = u tan(phi - g s / u)`` rising and
    ``w = -u tanh(g (s - s_apex) / u)`` falling."""
    s = np.asarray(s, float)
    if drag <= 0.0:
        return z0 + w0 * s - 0.5 * G * s * s, w0 - G * s
    u, length = math.sqrt(G / drag), 1.0 / drag
    phi = math.atan(w0 / u) if w0 > 0 else 0.0
    psi = math.atanh(min(-w0 / u, 0.999999)) if w0 < 0 else 0.0
    s_apex = (phi - psi) * u / G
    z_apex = z0 - length * math.log(math.cos(phi)) + length * math.log(math.cosh(psi))
    rising = s < s_apex
    arg_up = np.where(rising, phi - G * s / u, 0.0)
    arg_down = np.where(rising, 0.0, G * (s - s_apex) / u)
    z = np.where(rising, z0 + length * np.log(np.cos(arg_up) / math.cos(phi)),
                 z_apex - length * np.log(np.cosh(arg_down)))
    w = np.where(rising, u * np.tan(arg_up), -u * np.tanh(arg_down))
    return z, w


class PlateHeave:
    """The plate's height (m) and upward speed (m/s) at any time: a cubic spline through the heights
    given (the drive's reports, or its replayed motion on a fine grid)."""

    def __init__(self, t: np.ndarray, height: np.ndarray):
        from scipy.interpolate import CubicSpline  # imported here: identify pays for it only on a flight

        keep = np.append(np.diff(t) > 0, True)  # a repeated report adds nothing to a spline
        self.t0, self.t1 = float(t[0]), float(t[-1])
        self._spline = CubicSpline(t[keep], height[keep])
        self._speed = self._spline.derivative()

    def height(self, t):
        return self._spline(np.clip(t, self.t0, self.t1))

    def speed(self, t: float) -> float:
        return float(self._speed(min(max(t, self.t0), self.t1)))


def _next_impact(t0: float, z0: float, w0: float, t_end: float, plate: PlateHeave, radius: float, drag: float):
    """The first time after ``t0`` the ball's bottom on the arc from (``z0``, ``w0``) meets the plate
    (None: not before ``t_end``), linear between the grid points that bracket it; searched a
    :data:`SEARCH_S` at a time (most hops end within the first)."""
    start = t0
    while start < t_end:
        grid = np.arange(start, min(start + SEARCH_S, t_end) + STEP_S, STEP_S)
        gap = flight(z0, w0, grid - t0, drag)[0] - radius - plate.height(grid)
        hit = np.nonzero(gap[1:] <= 0.0)[0]
        if len(hit):
            k = hit[0] + 1
            g0, g1 = gap[k - 1], gap[k]
            return float(grid[k - 1] + (grid[k] - grid[k - 1]) * g0 / (g0 - g1))
        start = float(grid[-1])
    return None


def simulate_hops(e: float, z0: float, w0: float, times: np.ndarray, plate: PlateHeave, radius: float,
                  drag: float = 0.0, plate_speed: bool = True) -> tuple[np.ndarray, list]:
    """The ball centre's height (m) at ``times`` (from ``times[0]``, in the air at ``z0`` moving up at
    ``w0``), and the impacts as (time, rebound speed relative to the plate): flights (:func:`flight`), the
    impact law at each impact (the plate's speed left out with ``plate_speed`` False), at rest on the
    plate once a rebound would not rise :data:`REST_HOP_M`."""
    out = np.empty(len(times))
    t0, t_end, impacts = float(times[0]), float(times[-1]), []
    while True:
        hit = _next_impact(t0, z0, w0, t_end, plate, radius, drag)
        stop = t_end + 1.0 if hit is None else hit
        inside = (times >= t0) & (times < stop)
        out[inside] = flight(z0, w0, times[inside] - t0, drag)[0]
        if hit is None:
            return out, impacts
        v_in = -float(flight(z0, w0, hit - t0, drag)[1])  # downward
        lift = plate.speed(hit) if plate_speed else 0.0
        rebound = e * (v_in + lift)  # relative to the plate
        if rebound <= 0.0 or rebound * rebound / (2 * G) < REST_HOP_M:
            rest = times >= hit
            out[rest] = plate.height(times[rest]) + radius
            return out, impacts
        impacts.append((hit, rebound))
        t0, z0, w0 = hit, float(plate.height(hit)) + radius, rebound + lift


def _fit(times, world, plate, radius, drag, start, plate_speed=True):
    from scipy.optimize import least_squares

    def residuals(p):
        return simulate_hops(p[0], p[1], p[2], times, plate, radius, drag, plate_speed)[0] + p[3] - world

    return least_squares(residuals, start, bounds=([0.05, -np.inf, -np.inf, -0.05], [0.999, np.inf, np.inf, 0.05]),
                         diff_step=1e-3, x_scale=[0.1, 0.01, 0.1, 0.005])


def _grown_fit(times, world, plate, radius, drag):
    """The least-squares sequence over the whole window, grown from the best of a few starts on the
    first of :data:`GROWING_WINDOWS_S`."""
    rise = math.sqrt(2 * G * max(float(np.max(world)) - float(np.min(world)), 1e-3))
    starts = [[e, world[0], w, 0.0] for e in START_RESTITUTIONS for w in (0.0, rise, -rise)]
    best = None
    for span in GROWING_WINDOWS_S:
        use = times <= times[0] + span
        fits = [_fit(times[use], world[use], plate, radius, drag, x) for x in (starts if best is None else [best.x])]
        best = min(fits, key=lambda r: r.cost)
    return _fit(times, world, plate, radius, drag, best.x)


def _jackknife(times, world, plate, radius, drag, best, impacts) -> float:
    """The jackknife's standard error of ``e`` over the hops: each hop's heights (from one impact to the
    next, the first flight before the first impact) left out in turn, the fit restarted from ``best``."""
    edges = [times[0] - 1.0] + [t for t, _ in impacts] + [times[-1] + 1.0]
    values = []
    for lo, hi in zip(edges, edges[1:]):
        keep = (times < lo) | (times >= hi)
        keep[0] = True  # the sequence starts at the first sample
        values.append(_fit(times[keep], world[keep], plate, radius, drag, best.x).x[0])
    v = np.array(values)
    return float(math.sqrt((len(v) - 1) / len(v) * np.sum((v - v.mean()) ** 2)))


def fit_sequence(times: np.ndarray, world: np.ndarray, plate: PlateHeave, radius: float,
                 drag: float = 0.0) -> SequenceFit:
    """The restitution of the hops in ``world`` (the ball centre's measured height, m, at ``times``,
    from the first sample in the air; the first :data:`WINDOW_S` of it; ``drag``: the ball's, as
    :func:`flight` takes it), with its uncertainty (inf with fewer than two seen hops)."""
    use = times <= times[0] + WINDOW_S
    times, world = times[use], world[use]
    best = _grown_fit(times, world, plate, radius, drag)
    e, z0, w0, _ = best.x
    noise = math.sqrt(2 * best.cost / max(len(times) - len(best.x), 1))
    impacts = simulate_hops(e, z0, w0, times, plate, radius, drag)[1]
    resting = float(np.std(world - plate.height(times) - radius))  # the heights of a ball that never left
    seen = [(t, v) for t, v in impacts if v * v / (2 * G) > SEEN_NOISE_FACTOR * noise]
    if resting < MIN_EXPLAINED * noise:
        seen = []  # the hops explain the heights no better than a ball at rest: noise, not a bounce
    sigma = max(_jackknife(times, world, plate, radius, drag, best, seen), SIGMA_FLOOR) if len(seen) >= 2 else math.inf
    naive = _fit(times, world, plate, radius, drag, best.x, plate_speed=False).x[0]
    return SequenceFit(float(e), sigma, len(seen), noise, float(naive))
