"""Reference trajectories ("ball patterns"): where the ball should be at time t.

The paper's sketch lists ball patterns as a to-do; here they are a one-word
spec on the command line (``--trajectory circle:80:4``), millimetres and
seconds at this edge, metres inside. Each gives position, velocity and
acceleration so a controller can feed the motion forward instead of chasing
it. A spec that cannot be parsed, or that would take the ball off the plate,
is a one-line :class:`TrajectoryError`.

Specs (mm, s)::

    hold:X,Y                     stay at (X, Y)
    step:X,Y[:AT]                centre until AT (default 0), then (X, Y)
    circle:R:PERIOD[:CX,CY]      counter-clockwise circle from angle 0
    figure8:R:PERIOD[:CX,CY]     x = R sin(wt), y = R/2 sin(2wt)
    wobble:R:PERIOD:A:HZ         a circle with a small fast oscillation on top (A mm at HZ along x,
                                 at 1.37 HZ along y): the rich motion `ballplate identify` asks for
    polygon:N:R:PERIOD[:CX,CY]   regular N-gon (vertices on radius R), constant speed
    square:R:PERIOD[:CX,CY]      polygon with N = 4 (triangle: N = 3, hexagon: N = 6)
    csv:FILE                     waypoints, columns t_s,x_mm,y_mm (and heave_mm, optional); linear in between
    seq:SEG+SEG+...              a bounce sequence (the bounce controllers read its tasks), SEG one of
        balance:D_S[:X,Y]                     balance at (X, Y) for D s
        bounce:APEX_MM:D_S[:X,Y]              bounce to APEX_MM above the plate, landing at (X, Y)
        bounce-circle:APEX_MM:R_MM:PERIOD_S:D_S   the landing point on a circle about the centre
        catch:D_S[:X,Y]                       catch the ball, then balance it at (X, Y)
        launch:APEX_MM                        toss a resting ball (refused where the rig cannot)
      the last segment lasts to the end of the run

Any spec may end with a plate height, the plate's heave about its home height (mm)::

    ...:heave=H                  hold the plate H mm above home (below for H < 0)
    ...:heave=H,A,HZ             H plus a sine of amplitude A mm at HZ Hz

so ``circle:80:4:heave=5,3,1`` circles with the plate moving 2-8 mm above home once a
second. Without it (every 2D spec) the reference leaves the height to the home pose
(``Reference.heave`` None). The stroke must stay inside ``loop.max_heave_mm``, its
speed inside ``loop.max_heave_speed_mm_s`` and a sine's acceleration inside what
``stepper.max_accel_steps_s2`` gives at the top of the stroke (10 mm at 1.5 Hz is too
much for the default rig's 30000 steps/s^2).
"""

from __future__ import annotations

import bisect
import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from ballplate.control.heave_bounds import bounce_feasibility, require_launch
from ballplate.core.config import G, RigConfig
from ballplate.core.errors import BallplateError, TrajectoryError
from ballplate.core.files import check_regular
from ballplate.core.types import Reference
from ballplate.geometry.kinematics import Kinematics, heave_range, heave_speed_limit

PLATE_MARGIN_M = 0.010  # keep the ball's edge this far inside the plate rim
NAMED_POLYGONS = {"triangle": 3, "square": 4, "pentagon": 5, "hexagon": 6}


def usable_radius(rig: RigConfig) -> float:
    """Largest distance from the plate centre a reference may ask for (m)."""
    return rig.geometry.plate_radius - rig.ball.radius - PLATE_MARGIN_M


def max_accel(rig: RigConfig) -> float:
    """The ball acceleration the tilt limit allows (m/s^2)."""
    return rig.ball.accel_gain * G * math.sin(math.radians(rig.loop.max_tilt_deg))


class Trajectory:
    """A reference as a function of time; ``spec`` is what the user typed."""

    spec: str = ""
    period: float | None = None  # s, for periodic patterns
    home_height: float = 0.0  # m, what a heave is measured from (set by parse_trajectory)

    def reference(self, t: float) -> Reference:
        raise NotImplementedError

    def carries_height(self) -> bool:
        """Whether the reference asks for a plate height at all (every 2D pattern: no)."""
        return False

    def heave_bounds(self) -> tuple[float, float]:
        """(lowest, highest) plate height about home the reference asks for (m)."""
        return 0.0, 0.0

    def heave_extent(self) -> float:
        """Largest distance of the plate height from home the reference asks for (m)."""
        low, high = self.heave_bounds()
        return max(-low, high)

    def peak_heave_speed(self) -> float:
        """Largest plate speed up or down the reference asks for (m/s)."""
        return 0.0

    def peak_heave_accel(self) -> float:
        """Largest plate acceleration up or down the reference asks for (m/s^2); waypoint corners not counted."""
        return 0.0

    def extent(self) -> float:
        """Largest distance from the plate centre the reference reaches (m)."""
        raise NotImplementedError

    def peak_accel(self) -> float:
        """Largest feed-forward acceleration (m/s^2); corners of polygons are not counted."""
        return 0.0


@dataclass
class Hold(Trajectory):
    x: float
    y: float
    spec: str = ""

    def reference(self, t: float) -> Reference:
        return Reference(self.x, self.y)

    def extent(self) -> float:
        return math.hypot(self.x, self.y)


@dataclass
class Step(Trajectory):
    x: float
    y: float
    at: float = 0.0
    spec: str = ""

    def reference(self, t: float) -> Reference:
        return Reference(self.x, self.y) if t >= self.at else Reference(0.0, 0.0)

    def extent(self) -> float:
        return math.hypot(self.x, self.y)


@dataclass
class Circle(Trajectory):
    radius: float
    period: float
    cx: float = 0.0
    cy: float = 0.0
    spec: str = ""

    def reference(self, t: float) -> Reference:
        w = 2.0 * math.pi / self.period
        c, s = math.cos(w * t), math.sin(w * t)
        r = self.radius
        return Reference(self.cx + r * c, self.cy + r * s, -r * w * s, r * w * c,
                         -r * w * w * c, -r * w * w * s)

    def extent(self) -> float:
        return math.hypot(self.cx, self.cy) + self.radius

    def peak_accel(self) -> float:
        return self.radius * (2.0 * math.pi / self.period) ** 2


@dataclass
class Wobble(Trajectory):
    """A circle plus a small oscillation at two higher frequencies: the tilt then moves at
    several speeds at once, so a latency (a phase that grows with frequency) can be told
    apart from rolling resistance (a phase that does not)."""

    radius: float
    amplitude: float
    hz: float
    period: float = 4.0
    spec: str = ""
    y_ratio: float = 1.37  # the y oscillation's frequency over x's: incommensurate, so every phase occurs

    def reference(self, t: float) -> Reference:
        w = 2.0 * math.pi / self.period
        c, s = math.cos(w * t), math.sin(w * t)
        r, a = self.radius, self.amplitude
        wx = 2.0 * math.pi * self.hz
        wy = wx * self.y_ratio
        sx, cx = math.sin(wx * t), math.cos(wx * t)
        sy, cy = math.sin(wy * t), math.cos(wy * t)
        return Reference(r * c + a * sx, r * s + a * sy,
                         -r * w * s + a * wx * cx, r * w * c + a * wy * cy,
                         -r * w * w * c - a * wx * wx * sx, -r * w * w * s - a * wy * wy * sy)

    def extent(self) -> float:
        return self.radius + math.sqrt(2.0) * self.amplitude

    def peak_accel(self) -> float:
        wx = 2.0 * math.pi * self.hz
        return self.radius * (2.0 * math.pi / self.period) ** 2 + self.amplitude * wx * wx * (1.0 + self.y_ratio ** 2) ** 0.5


@dataclass
class Figure8(Trajectory):
    radius: float
    period: float
    cx: float = 0.0
    cy: float = 0.0
    spec: str = ""

    def reference(self, t: float) -> Reference:
        w = 2.0 * math.pi / self.period
        r = self.radius
        s1, c1 = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        return Reference(self.cx + r * s1, self.cy + 0.5 * r * s2,
                         r * w * c1, r * w * c2,
                         -r * w * w * s1, -2.0 * r * w * w * s2)

    def extent(self) -> float:
        # |(sin a, sin(2a)/2)| peaks at 1 (a = pi/2); the centre offset adds on top.
        return math.hypot(self.cx, self.cy) + self.radius

    def peak_accel(self) -> float:
        w = 2.0 * math.pi / self.period
        # |(sin a, 2 sin 2a)| sampled finely (its peak is near a = pi/4)
        peak = max(math.hypot(math.sin(a), 2.0 * math.sin(2.0 * a))
                   for a in (k * math.pi / 720.0 for k in range(721)))
        return self.radius * w * w * peak


@dataclass
class Polygon(Trajectory):
    sides: int
    radius: float
    period: float
    cx: float = 0.0
    cy: float = 0.0
    spec: str = ""

    def __post_init__(self):
        self.vertices = [(self.cx + self.radius * math.cos(2 * math.pi * k / self.sides),
                          self.cy + self.radius * math.sin(2 * math.pi * k / self.sides))
                         for k in range(self.sides)]
        self.edge_time = self.period / self.sides

    def reference(self, t: float) -> Reference:
        phase = (t % self.period) / self.edge_time
        k = int(phase) % self.sides
        f = phase - int(phase)
        (x0, y0), (x1, y1) = self.vertices[k], self.vertices[(k + 1) % self.sides]
        vx, vy = (x1 - x0) / self.edge_time, (y1 - y0) / self.edge_time
        return Reference(x0 + f * (x1 - x0), y0 + f * (y1 - y0), vx, vy)

    def extent(self) -> float:
        return math.hypot(self.cx, self.cy) + self.radius


@dataclass
class Waypoints(Trajectory):
    """Piecewise-linear through (t, x, y) rows; before the first and after the last it holds.

    ``heaves`` (m about home, one per row) when the file has a ``heave_mm`` column.
    """

    times: list
    xs: list
    ys: list
    spec: str = ""
    heaves: list | None = None

    def reference(self, t: float) -> Reference:
        ts = self.times
        if t <= ts[0] or t >= ts[-1]:
            i = 0 if t <= ts[0] else -1
            if self.heaves is None:
                return Reference(self.xs[i], self.ys[i])
            return Reference(self.xs[i], self.ys[i], heave=self.home_height + self.heaves[i])
        i = bisect.bisect_right(ts, t) - 1
        h = ts[i + 1] - ts[i]
        f = (t - ts[i]) / h
        vx = (self.xs[i + 1] - self.xs[i]) / h
        vy = (self.ys[i + 1] - self.ys[i]) / h
        ref = Reference(self.xs[i] + f * (self.xs[i + 1] - self.xs[i]),
                        self.ys[i] + f * (self.ys[i + 1] - self.ys[i]), vx, vy)
        if self.heaves is None:
            return ref
        z0, z1 = self.heaves[i], self.heaves[i + 1]
        return dataclasses.replace(ref, heave=self.home_height + z0 + f * (z1 - z0), vheave=(z1 - z0) / h)

    def extent(self) -> float:
        # Segments between points inside a disc stay inside it.
        return max(math.hypot(x, y) for x, y in zip(self.xs, self.ys))

    def carries_height(self) -> bool:
        return self.heaves is not None

    def heave_bounds(self) -> tuple[float, float]:
        return (min(self.heaves), max(self.heaves)) if self.heaves else (0.0, 0.0)

    def peak_heave_speed(self) -> float:
        if not self.heaves:
            return 0.0
        return max(abs(self.heaves[i + 1] - self.heaves[i]) / (self.times[i + 1] - self.times[i])
                   for i in range(len(self.times) - 1)) if len(self.times) > 1 else 0.0


@dataclass
class Heaving(Trajectory):
    """Another trajectory with the plate height on top: ``offset`` plus a sine (m, Hz), about home."""

    inner: Trajectory
    offset: float
    amplitude: float = 0.0
    hz: float = 0.0
    spec: str = ""

    def __post_init__(self):
        self.period = self.inner.period

    def reference(self, t: float) -> Reference:
        ref = self.inner.reference(t)
        w = 2.0 * math.pi * self.hz
        s, c = math.sin(w * t), math.cos(w * t)
        a = self.amplitude
        return dataclasses.replace(ref, heave=self.home_height + self.offset + a * s,
                                   vheave=a * w * c, aheave=-a * w * w * s)

    def extent(self) -> float:
        return self.inner.extent()

    def peak_accel(self) -> float:
        return self.inner.peak_accel()

    def carries_height(self) -> bool:
        return True

    def heave_bounds(self) -> tuple[float, float]:
        return self.offset - self.amplitude, self.offset + self.amplitude

    def peak_heave_speed(self) -> float:
        return self.amplitude * 2.0 * math.pi * self.hz

    def peak_heave_accel(self) -> float:
        return self.amplitude * (2.0 * math.pi * self.hz) ** 2


def _numbers(text: str, count: int, what: str, spec: str) -> list[float]:
    parts = text.split(",")
    if len(parts) != count:
        raise TrajectoryError(f"trajectory {spec!r}: expected {what}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise TrajectoryError(f"trajectory {spec!r}: expected {what}, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise TrajectoryError(f"trajectory {spec!r}: {what} must be finite")
    return values


def _positive(text: str, what: str, spec: str) -> float:
    (v,) = _numbers(text, 1, what, spec)
    if v <= 0:
        raise TrajectoryError(f"trajectory {spec!r}: {what} must be positive, got {text}")
    return v


def _centre(parts: list[str], spec: str) -> tuple[float, float]:
    if not parts:
        return 0.0, 0.0
    if len(parts) > 1:
        raise TrajectoryError(f"trajectory {spec!r}: too many fields")
    cx, cy = _numbers(parts[0], 2, "a centre CX_MM,CY_MM", spec)
    return cx / 1000.0, cy / 1000.0


def _read_waypoints(path_text: str, spec: str) -> Waypoints:
    path = Path(path_text)
    check_regular(path, "--trajectory")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"trajectory {spec!r}: cannot read {path}: "
                              f"{getattr(exc, 'strerror', None) or exc}") from None
    rows = list(csv.reader(line for line in text.splitlines() if line.strip() and not line.startswith("#")))
    if not rows:
        raise TrajectoryError(f"trajectory {spec!r}: {path} is empty")
    header = [h.strip() for h in rows[0]]
    need = ("t_s", "x_mm", "y_mm")
    missing = [h for h in need if h not in header]
    if missing:
        raise TrajectoryError(f"trajectory {spec!r}: {path} needs columns t_s,x_mm,y_mm "
                              f"(missing {', '.join(missing)})")
    with_heave = "heave_mm" in header
    idx = [header.index(h) for h in need + (("heave_mm",) if with_heave else ())]
    times, xs, ys, zs = [], [], [], []
    for lineno, row in enumerate(rows[1:], start=2):
        try:
            values = [float(row[i]) for i in idx]
        except (ValueError, IndexError):
            raise TrajectoryError(f"trajectory {spec!r}: {path} row {lineno}: expected numbers") from None
        if not all(math.isfinite(v) for v in values):
            raise TrajectoryError(f"trajectory {spec!r}: {path} row {lineno}: values must be finite")
        t, x, y = values[:3]
        if times and t <= times[-1]:
            raise TrajectoryError(f"trajectory {spec!r}: {path} row {lineno}: t_s must increase")
        times.append(t)
        xs.append(x / 1000.0)
        ys.append(y / 1000.0)
        if with_heave:
            zs.append(values[3] / 1000.0)
    if not times:
        raise TrajectoryError(f"trajectory {spec!r}: {path} has no waypoints")
    return Waypoints(times, xs, ys, heaves=zs if with_heave else None)


HEAVE_TERM = "heave="


def _split_heave(spec: str, body: str) -> tuple[str, tuple[float, float, float] | None]:
    """``body`` without a trailing ``:heave=H[,A,HZ]`` term, and the term (offset m, amplitude m, Hz)."""
    head, sep, last = body.rpartition(":")
    if not sep or not last.strip().lower().startswith(HEAVE_TERM):
        if body.strip().lower().startswith(HEAVE_TERM) or f":{HEAVE_TERM}" in body.lower():
            raise TrajectoryError(f"trajectory {spec!r}: the heave term goes last, after the pattern")
        return body, None
    text = last.strip()[len(HEAVE_TERM):]
    if "," not in text:
        (h,) = _numbers(text, 1, "a heave H_MM or H_MM,A_MM,HZ", spec)
        return head, (h / 1000.0, 0.0, 0.0)
    h, a, hz = _numbers(text, 3, "a heave H_MM or H_MM,A_MM,HZ", spec)
    if a < 0 or hz <= 0:
        raise TrajectoryError(f"trajectory {spec!r}: heave amplitude must be >= 0 and its frequency positive")
    return head, (h / 1000.0, a / 1000.0, hz)


def _parse(spec: str) -> Trajectory:
    body, heave = _split_heave(spec, spec)
    traj = _parse_pattern(spec, body)
    if heave is None:
        return traj
    if isinstance(traj, Waypoints) and traj.heaves is not None:
        raise TrajectoryError(f"trajectory {spec!r}: the file has a heave_mm column already")
    return Heaving(traj, *heave)


def _parse_pattern(spec: str, body: str) -> Trajectory:
    kind, _, rest = body.partition(":")
    kind = kind.strip().lower()
    if kind == "seq":
        return _parse_sequence(spec, rest)
    if kind == "csv":
        if not rest:
            raise TrajectoryError(f"trajectory {spec!r}: expected csv:FILE")
        return _read_waypoints(rest, spec)
    parts = rest.split(":") if rest else []
    if kind in ("hold", "step"):
        if not parts:
            raise TrajectoryError(f"trajectory {spec!r}: expected {kind}:X_MM,Y_MM")
        x, y = _numbers(parts[0], 2, "a point X_MM,Y_MM", spec)
        if kind == "hold":
            if len(parts) > 1:
                raise TrajectoryError(f"trajectory {spec!r}: too many fields")
            return Hold(x / 1000.0, y / 1000.0)
        at = 0.0
        if len(parts) > 1:
            (at,) = _numbers(parts[1], 1, "a switch time AT_S", spec)
            if at < 0:
                raise TrajectoryError(f"trajectory {spec!r}: switch time must be >= 0")
        if len(parts) > 2:
            raise TrajectoryError(f"trajectory {spec!r}: too many fields")
        return Step(x / 1000.0, y / 1000.0, at)
    if kind in ("circle", "figure8"):
        if len(parts) < 2:
            raise TrajectoryError(f"trajectory {spec!r}: expected {kind}:R_MM:PERIOD_S")
        r = _positive(parts[0], "radius R_MM", spec) / 1000.0
        period = _positive(parts[1], "period PERIOD_S", spec)
        cx, cy = _centre(parts[2:], spec)
        return (Circle if kind == "circle" else Figure8)(r, period, cx, cy)
    if kind == "wobble":
        if len(parts) != 4:
            raise TrajectoryError(f"trajectory {spec!r}: expected wobble:R_MM:PERIOD_S:A_MM:HZ")
        r = _positive(parts[0], "radius R_MM", spec) / 1000.0
        period = _positive(parts[1], "period PERIOD_S", spec)
        a = _positive(parts[2], "wobble amplitude A_MM", spec) / 1000.0
        hz = _positive(parts[3], "wobble frequency HZ", spec)
        return Wobble(r, a, hz, period)
    if kind == "polygon" or kind in NAMED_POLYGONS:
        if kind == "polygon":
            if not parts:
                raise TrajectoryError(f"trajectory {spec!r}: expected polygon:N:R_MM:PERIOD_S")
            (n,) = _numbers(parts[0], 1, "a side count N", spec)
            if n != int(n) or n < 3:
                raise TrajectoryError(f"trajectory {spec!r}: N must be an integer >= 3")
            sides, parts = int(n), parts[1:]
        else:
            sides = NAMED_POLYGONS[kind]
        if len(parts) < 2:
            raise TrajectoryError(f"trajectory {spec!r}: expected R_MM:PERIOD_S")
        r = _positive(parts[0], "radius R_MM", spec) / 1000.0
        period = _positive(parts[1], "period PERIOD_S", spec)
        cx, cy = _centre(parts[2:], spec)
        return Polygon(sides, r, period, cx, cy)
    known = "hold, step, circle, figure8, polygon, " + ", ".join(NAMED_POLYGONS) + ", csv, seq"
    raise TrajectoryError(f"trajectory {spec!r}: unknown kind {kind!r} (known: {known})")


SEQUENCE_TASKS = ("balance", "bounce", "bounce-circle", "catch", "launch")
SEQUENCE_SEPARATOR = "+"


@dataclass
class Segment:
    """One stretch of a bounce sequence: what the ball should do, for how long, where."""

    task: str  # "balance", "bounce", "catch" or "launch" (a reference's task)
    duration: float  # s
    path: Trajectory  # where the ball (or the landing point) should be, from the segment's start
    apex: float | None = None  # m, a bounce's or a launch's height above the plate


@dataclass
class Sequence(Trajectory):
    """Segments one after another; the reference carries each one's task and apex."""

    segments: list
    spec: str = ""

    def reference(self, t: float) -> Reference:
        start = 0.0
        for seg in self.segments:
            if t < start + seg.duration or seg is self.segments[-1]:
                ref = seg.path.reference(max(t - start, 0.0))
                return dataclasses.replace(ref, task=seg.task, apex=seg.apex)
            start += seg.duration
        raise TrajectoryError("sequence: no segments")  # parse_trajectory never builds one

    def extent(self) -> float:
        return max(seg.path.extent() for seg in self.segments)

    def peak_accel(self) -> float:
        # a bounce's landing point moves through the air, not by rolling: only the balance counts
        return max((seg.path.peak_accel() for seg in self.segments if seg.task in ("balance", "catch")),
                   default=0.0)


def _segment(text: str, spec: str) -> Segment:
    kind, _, rest = text.strip().partition(":")
    kind = kind.strip().lower()
    parts = rest.split(":") if rest else []

    def at(fields: list[str]) -> Trajectory:
        if not fields:
            return Hold(0.0, 0.0)
        if len(fields) > 1:
            raise TrajectoryError(f"trajectory {spec!r}: segment {text!r} has too many fields")
        x, y = _numbers(fields[0], 2, "a point X_MM,Y_MM", spec)
        return Hold(x / 1000.0, y / 1000.0)

    if kind in ("balance", "catch"):
        if not parts:
            raise TrajectoryError(f"trajectory {spec!r}: expected {kind}:D_S[:X_MM,Y_MM]")
        return Segment(kind, _positive(parts[0], "duration D_S", spec), at(parts[1:]))
    if kind == "bounce":
        if len(parts) < 2:
            raise TrajectoryError(f"trajectory {spec!r}: expected bounce:APEX_MM:D_S[:X_MM,Y_MM]")
        apex = _positive(parts[0], "apex APEX_MM", spec) / 1000.0
        return Segment("bounce", _positive(parts[1], "duration D_S", spec), at(parts[2:]), apex)
    if kind == "bounce-circle":
        if len(parts) != 4:
            raise TrajectoryError(f"trajectory {spec!r}: expected bounce-circle:APEX_MM:R_MM:PERIOD_S:D_S")
        apex = _positive(parts[0], "apex APEX_MM", spec) / 1000.0
        r = _positive(parts[1], "radius R_MM", spec) / 1000.0
        period = _positive(parts[2], "period PERIOD_S", spec)
        return Segment("bounce", _positive(parts[3], "duration D_S", spec), Circle(r, period), apex)
    if kind == "launch":
        if len(parts) != 1:
            raise TrajectoryError(f"trajectory {spec!r}: expected launch:APEX_MM")
        apex = _positive(parts[0], "apex APEX_MM", spec) / 1000.0
        return Segment("launch", 2.0 * math.sqrt(2.0 * apex / G), Hold(0.0, 0.0), apex)
    raise TrajectoryError(f"trajectory {spec!r}: unknown segment {kind!r} (known: {', '.join(SEQUENCE_TASKS)})")


def _parse_sequence(spec: str, body: str) -> Sequence:
    texts = [t for t in body.split(SEQUENCE_SEPARATOR)]
    if not body.strip() or any(not t.strip() for t in texts):
        raise TrajectoryError(f"trajectory {spec!r}: expected seq:SEGMENT{SEQUENCE_SEPARATOR}SEGMENT..., "
                              "none of them empty")
    return Sequence([_segment(t, spec) for t in texts])


def _check_sequence(traj: Trajectory, spec: str, rig: RigConfig) -> None:
    """Each bounce within the rig's heave (the steady bound), each launch within what tosses a ball."""
    if not isinstance(traj, Sequence):
        return
    for seg in traj.segments:
        try:
            if seg.task == "bounce":
                bounce_feasibility(rig, rig.ball.restitution, seg.apex).require()
            elif seg.task == "launch":
                require_launch(rig, seg.apex)
        except BallplateError as exc:
            raise TrajectoryError(f"trajectory {spec!r}: {exc}") from None


def _check_heave(traj: Trajectory, spec: str, rig: RigConfig) -> None:
    """The plate height a reference asks for: inside the stroke, the workspace, the heave speed and
    what the steppers can accelerate (all three motors alike, at the steepest point of the stroke)."""
    if not traj.carries_height():
        return
    stroke = traj.heave_extent()
    if stroke > rig.loop.max_heave_mm / 1000.0 + 1e-12:
        raise TrajectoryError(f"trajectory {spec!r}: moves the plate {stroke * 1000:.1f} mm from its home height, "
                              f"loop.max_heave_mm allows {rig.loop.max_heave_mm:g} mm")
    kin = Kinematics(rig)
    h0 = rig.geometry.home_height
    (low, high), (bottom, top) = traj.heave_bounds(), heave_range(rig, kin)
    if h0 + low < bottom - 1e-12 or h0 + high > top + 1e-12:
        raise TrajectoryError(f"trajectory {spec!r}: moves the plate {low * 1000:+.1f}..{high * 1000:+.1f} mm about "
                              f"home, the level plate reaches only {(bottom - h0) * 1000:+.1f}.."
                              f"{(top - h0) * 1000:+.1f} mm on this rig (stepper travel)")
    speed, fastest = traj.peak_heave_speed(), heave_speed_limit(rig, kin)
    if speed > fastest + 1e-12:
        if fastest < rig.loop.max_heave_speed_mm_s / 1000.0:
            why = f"stepper.max_speed_steps_s {rig.stepper.max_speed_steps_s:g} follows {fastest * 1000:.1f} mm/s"
        else:
            why = f"loop.max_heave_speed_mm_s allows {rig.loop.max_heave_speed_mm_s:g} mm/s"
        raise TrajectoryError(f"trajectory {spec!r}: moves the plate at {speed * 1000:.1f} mm/s, {why}")
    need = traj.peak_heave_accel()
    if need > 0.0:
        have = rig.stepper.max_accel_steps_s2 / kin.heave_steps_per_m(h0 + low, h0 + high)
        if need > have:
            raise TrajectoryError(f"trajectory {spec!r}: accelerates the plate at {need:.2f} m/s^2, "
                                  f"stepper.max_accel_steps_s2 {rig.stepper.max_accel_steps_s2:g} gives "
                                  f"{have:.2f} m/s^2 in heave (smaller amplitude or frequency)")


def parse_trajectory(spec: str, rig: RigConfig) -> Trajectory:
    """Parse a spec and check that it stays on the plate and within the tilt limit."""
    if not isinstance(spec, str) or not spec.strip():
        raise TrajectoryError("trajectory: empty spec")
    spec = spec.strip()
    traj = _parse(spec)
    traj.spec = spec
    traj.home_height = rig.geometry.home_height
    _check_heave(traj, spec, rig)
    _check_sequence(traj, spec, rig)
    limit = usable_radius(rig)
    reach = traj.extent()
    if reach > limit + 1e-12:
        raise TrajectoryError(
            f"trajectory {spec!r}: reaches {reach * 1000:.1f} mm from the centre, the plate allows "
            f"{limit * 1000:.1f} mm (radius {rig.geometry.plate_radius_mm:g} mm minus ball and margin)")
    need, have = traj.peak_accel(), max_accel(rig)
    if need > have:
        raise TrajectoryError(
            f"trajectory {spec!r}: needs {need:.2f} m/s^2, the {rig.loop.max_tilt_deg:g} deg tilt "
            f"limit gives {have:.2f} m/s^2 (larger period or smaller radius)")
    return traj


def reference_of(spec: str | None, rig: RigConfig) -> Trajectory | None:
    """The reference a run's ``--trajectory SPEC`` asks for (None: hold the centre)."""
    if spec is None:
        return None
    if not spec.strip():
        raise TrajectoryError("--trajectory: empty spec (see docs/reference/controllers.md for circle:R_MM:PERIOD_S "
                              "and the others)")
    return parse_trajectory(spec, rig)
