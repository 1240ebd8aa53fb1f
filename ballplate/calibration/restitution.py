"""The ball's coefficient of restitution from a recorded bounce: the camera's heights and the drive's heave.

Why from flight times and not from the heights' peaks: a Pixy2 block's width moves by one pixel
for about 15 mm of height, so a hop's apex read from the heights is coarse, while the hop's
duration is fixed by gravity once its two impacts are timed. Each impact is timed where the
ballistic arcs before and after it cross: every flight's world heights (the measured height
above the plate, plus the commanded plate height the mapping measured it at) are fitted with
a parabola of curvature -g (two unknowns), and two arcs with the same curvature cross at one
time, ``t = (A2 - A1) / (B1 - B2)`` for ``z = A + B t - g t^2 / 2``. Between impacts at ``t0``
and ``t1``, with the plate's surface at ``h0`` and ``h1``, the ball leaves at
``(h1 - h0) / T + g T / 2`` and arrives at ``g T / 2 - (h1 - h0) / T`` (``T = t1 - t0``). The
impact law acts on the speeds relative to the plate moving up at ``V``:
``e = (v_out - V) / (v_in + V)``; ``V`` and the surface heights come from the motor positions
the drive reported, through the forward kinematics. Without the plate's speed the estimate
would read ``e + (1 + e) V / v_in``, about 0.2 too high on a 30 mm bounce.

The estimate is the mean over the impacts that have a timed hop on both sides, its uncertainty
the standard error of that mean. The plate's speed is a central difference over +-0.5 ms of the
drive's positions (linear between reports): where the plate's acceleration turns at the impact,
as on the least-acceleration profile, that reads V low by up to a dt / 2. The plate's tilt (a few
degrees) is neglected (cos 3 deg = 0.9986).

Where the flights are too short or too coarse for an arc each (a Pixy2's heights step by about
9 mm; a bounce that decays), the hops are fitted as one simulated sequence instead
(:mod:`ballplate.calibration.hop_sequence`), the plate between the drive's reports from its
replayed motion (:func:`replayed_heave`); the more certain of the two estimates is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ballplate.calibration.hop_sequence import SEEN_NOISE_FACTOR, SIGMA_FLOOR, WINDOW_S, PlateHeave, fit_sequence
from ballplate.core.config import G, RigConfig
from ballplate.core.errors import DatasetError
from ballplate.sim.params import drag_per_metre

MIN_FLIGHT_SAMPLES = 4  # a parabola of two unknowns, with residuals to spare
AIR_FRACTION = 0.25  # a frame is in the air above this fraction of the recording's high (90th pct) heights
MIN_AIR_M = 0.003  # ... and never below this gap over the resting height
MIN_IMPACTS = 3
PLATE_SPEED_DT = 5e-4  # s, half the span of the central difference that reads the plate's speed at an impact
MAX_RESIDUAL_FRACTION = 0.3  # a flight's fit residual (RMS) over its height above the plate
RESTITUTION_SIGMA = 0.02  # written into the rig file only when known this well
REPLAY_STEP_S = 5e-4  # s, the grid the drive's motion is replayed on between its reports


@dataclass
class RestitutionEstimate:
    """The restitution a recording shows, with its 1-sigma uncertainty and how many impacts gave it."""

    value: float
    sigma: float
    impacts: int
    naive: float  # the same impacts with the plate taken as still: what the heave correction removes
    why: str = ""  # why it is not determined (empty when it is)
    how: str = "timed impacts"  # how the impacts were timed

    @property
    def determined(self) -> bool:
        return (not self.why and self.impacts >= MIN_IMPACTS and self.sigma <= RESTITUTION_SIGMA
                and 0.0 < self.value < 1.0)

    @property
    def reason(self) -> str:
        """Why it is not determined (empty when it is): ``why``, or an estimate outside (0, 1) or too uncertain."""
        if self.why or self.determined:
            return self.why
        return f"not within (0, 1) +- {RESTITUTION_SIGMA:g}"

    def line(self) -> str:
        if self.why:
            return f"  {'restitution':<24} NOT DETERMINED: {self.why}"
        text = (f"  {'restitution':<24} {self.value:+.3f} +- {self.sigma:.3f}      from {self.impacts} {self.how} "
                f"(the plate's heave speed taken out; {self.naive:.3f} without)")
        return text + ("" if self.determined else f"   NOT DETERMINED: {self.reason}")


@dataclass
class BounceTrack:
    """What a recording holds of a bounce: the measured heights and the plate's motion."""

    t: np.ndarray  # capture time of each measured height (s)
    z: np.ndarray  # the ball centre's height above the plate surface, as measured (m)
    plate_at_capture: np.ndarray  # the commanded plate height the mapping measured each at (m)
    drive_t: np.ndarray  # when each reported motor position refers to (s)
    drive_height: np.ndarray  # the plate height at those positions (m)
    radius: float  # the ball's radius (m)
    drag: float = 0.0  # the ball's quadratic air drag, deceleration per squared speed (1/m)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def plate_heights(rig: RigConfig, steps: np.ndarray) -> np.ndarray:
    """The plate's height (m) at each row of motor step positions (forward kinematics, warm-started)."""
    from ballplate.geometry.fastkin import FastKinematics
    from ballplate.geometry.kinematics import Kinematics

    kin = Kinematics(rig)
    fk = FastKinematics(kin)
    out = np.empty(len(steps))
    q = (rig.geometry.home_height, 0.0, 0.0)
    prev = inv = None
    for i, th in enumerate(kin.steps_to_angles(steps)):
        th = tuple(float(v) for v in th)
        q, inv = fk.forward(th, q, prev, inv)
        prev = th
        out[i] = q[0]
    return out


def read_bounce_track(path: str | Path, rig: RigConfig) -> BounceTrack:
    """The heights, the commanded heave and the drive's positions of a ``balance --record`` dataset."""
    from ballplate.sources.dataset_format import DatasetReader

    t, z, cmd_t, cmd_h, drive_t, drive_steps = [], [], [], [], [], []
    for row in DatasetReader(path).rows():
        if row.get("controller_updated") and _number(row.get("heave_mm")) and _number(row.get("t_cmd_s")):
            cmd_t.append(float(row["t_cmd_s"]))
            cmd_h.append(row["heave_mm"] / 1000.0)
        if _number(row.get("z_mm")) and _number(row.get("t_s")):
            t.append(float(row["t_s"]))
            z.append(row["z_mm"] / 1000.0)
        ds = row.get("drive_steps")
        if _number(row.get("drive_t_s")) and isinstance(ds, list) and len(ds) == 3 and all(map(_number, ds)):
            drive_t.append(float(row["drive_t_s"]))
            drive_steps.append(ds)
    if len(t) < 2 * MIN_FLIGHT_SAMPLES or not cmd_t:
        raise DatasetError(f"{path}: no heights of a ball in the air recorded (record a bounce: balance --sim "
                           "--bounce 30 --rig bounce --record DIR)")
    if len(drive_t) < 2:
        raise DatasetError(f"{path}: the drive's motor positions are not recorded; the plate's heave speed at "
                           "each impact cannot be told")
    t_arr = np.array(t)
    # the mapping measured at the pose last commanded before the capture (home before the first command)
    idx = np.searchsorted(np.array(cmd_t), t_arr, side="right") - 1
    heave = np.where(idx >= 0, np.array(cmd_h)[np.clip(idx, 0, None)], rig.geometry.home_height)
    order = np.argsort(drive_t, kind="stable")
    d_t = np.array(drive_t)[order]
    d_h = plate_heights(rig, np.array(drive_steps, float)[order])
    return BounceTrack(t_arr, np.array(z), heave, d_t, d_h, rig.ball.radius, drag_per_metre(rig.ball))


def flights(track: BounceTrack) -> list[np.ndarray]:
    """The sample indices of each stretch in the air (consecutive samples above the air threshold)."""
    gap = track.z - track.radius
    high = float(np.percentile(gap, 90))
    air = gap > max(AIR_FRACTION * high, MIN_AIR_M)
    out, start = [], None
    for i, up in enumerate(np.append(air, False)):
        if up and start is None:
            start = i
        elif not up and start is not None:
            if i - start >= MIN_FLIGHT_SAMPLES:
                out.append(np.arange(start, i))
            start = None
    return out


def ballistic_fit(t: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """(A, B) of the least-squares ``w = A + B t - g t^2 / 2``: a free flight with gravity known."""
    design = np.stack([np.ones_like(t), t], axis=1)
    (a, b), *_ = np.linalg.lstsq(design, w + 0.5 * G * t * t, rcond=None)
    return float(a), float(b)


def ballistic_flights(track: BounceTrack) -> list[tuple[np.ndarray, float, float]]:
    """(indices, A, B) of each stretch in the air that gravity explains: its fit's RMS residual under
    :data:`MAX_RESIDUAL_FRACTION` of its height over the plate (at least :data:`MIN_AIR_M`). A
    resting ball whose height reads a step high for a while is no flight: no arc of curvature -g
    fits a flat run."""
    world = track.z + track.plate_at_capture
    out = []
    for idx in flights(track):
        a, b = ballistic_fit(track.t[idx], world[idx])
        t = track.t[idx]
        residual = float(np.sqrt(np.mean((world[idx] - (a + b * t - 0.5 * G * t * t)) ** 2)))
        rise = float(np.max(track.z[idx] - track.radius))
        if residual <= max(MAX_RESIDUAL_FRACTION * rise, MIN_AIR_M):
            out.append((idx, a, b))
    return out


def impact_times(track: BounceTrack) -> list[float]:
    """The time of every impact between two fitted flights: where their arcs cross, kept when it
    lies between the last sample of the one and the first of the next."""
    arcs = ballistic_flights(track)
    times = []
    for (i1, a1, b1), (i2, a2, b2) in zip(arcs, arcs[1:]):
        if b1 - b2 >= -1e-6:  # the later arc must leave faster upward than the earlier one arrives
            continue
        tc = (a2 - a1) / (b1 - b2)
        if track.t[i1[-1]] <= tc <= track.t[i2[0]]:
            times.append(tc)
    return times


def restitution_from_track(track: BounceTrack) -> RestitutionEstimate:
    """The restitution over every impact with a timed hop before and after it."""
    times = impact_times(track)
    height = np.interp(times, track.drive_t, track.drive_height)
    values, naive = [], []
    for k in range(1, len(times) - 1):
        before, after = times[k] - times[k - 1], times[k + 1] - times[k]
        # one hop per interval: a gap with a missed impact (a stretch not fitted) would read as one long hop
        if max(before, after) > 1.6 * min(before, after):
            continue
        v_in = 0.5 * G * before - (height[k] - height[k - 1]) / before
        v_out = 0.5 * G * after + (height[k + 1] - height[k]) / after
        dt = PLATE_SPEED_DT
        plate = float((np.interp(times[k] + dt, track.drive_t, track.drive_height)
                       - np.interp(times[k] - dt, track.drive_t, track.drive_height)) / (2 * dt))
        if v_in + plate <= 0:
            continue
        values.append((v_out - plate) / (v_in + plate))
        naive.append(v_out / v_in)
    if len(values) < MIN_IMPACTS:
        raise DatasetError(f"only {len(values)} impacts could be timed (need {MIN_IMPACTS}): record a longer "
                           "bounce")
    v = np.array(values)
    return RestitutionEstimate(float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))), len(v),
                               float(np.mean(naive)))


def replayed_heave(rec, t0: float, t1: float, delay: float, accel: float) -> PlateHeave:
    """The plate's heave from ``t0`` to ``t1`` as the drive moved it between its reports (once a frame):
    the targets replayed at the drive's fitted acceleration ``accel`` and delay ``delay``
    (:func:`ballplate.calibration.identification.fit_drive`) on a grid of :data:`REPLAY_STEP_S`,
    the replay's error at each report interpolated and added, so that it passes through every report."""
    from ballplate.calibration.identification import _level_steps, replay_of
    from ballplate.geometry.kinematics import Kinematics

    replay = replay_of(rec, _level_steps(Kinematics(rec.rig)), accel, delay)
    fine = np.arange(t0, t1, REPLAY_STEP_S)
    near = (rec.drive_t >= t0 - 0.1) & (rec.drive_t <= t1 + 0.1)
    told_t = rec.drive_t[near]
    told = plate_heights(rec.rig, rec.drive_steps[near].astype(float))
    replay_at_told = plate_heights(rec.rig, replay.positions(told_t))
    heave = plate_heights(rec.rig, replay.positions(fine))
    return PlateHeave(fine, heave + np.interp(fine, told_t, told - replay_at_told))


def restitution_from_hops(track: BounceTrack, plate: PlateHeave | None = None) -> RestitutionEstimate:
    """The restitution of the hops the heights show, fitted as one sequence
    (:mod:`ballplate.calibration.hop_sequence`): for hops too short, or heights too coarse, to fit
    each flight's arc on its own, as in a bounce that decays. ``plate``: the plate's heave between the
    drive's reports (:func:`replayed_heave`; default, a spline through the reports). With fewer than
    :data:`MIN_IMPACTS` hops seen it says so (``impacts``: how many it saw)."""
    air = flights(track)
    if not air:
        return RestitutionEstimate(math.nan, math.nan, 0, math.nan, why="the heights show no flight")
    first = int(air[0][0])
    plate = plate or PlateHeave(track.drive_t, track.drive_height)
    fit = fit_sequence(track.t[first:], (track.z + track.plate_at_capture)[first:], plate, track.radius,
                       track.drag)
    if fit.seen < MIN_IMPACTS:
        rise = "hop rises" if fit.seen == 1 else "hops rise"
        why = (f"only {fit.seen} {rise} above the heights' noise ({SEEN_NOISE_FACTOR:g} x {fit.noise * 1000:.1f} mm "
               f"RMS; need {MIN_IMPACTS}): record a higher bounce")
        return RestitutionEstimate(math.nan, math.nan, fit.seen, math.nan, why=why)
    return RestitutionEstimate(fit.value, fit.sigma, fit.seen, fit.naive, how="hops fitted as one sequence")


def restitution_of_bounce(track: BounceTrack, plate: PlateHeave | None = None) -> RestitutionEstimate:
    """The more certain of the restitution from the impacts timed flight by flight and from the hops'
    fitted sequence (which alone gives one on a decaying or coarsely measured bounce): of two
    determined or two estimated, the smaller uncertainty; of two undetermined, the reason of the one
    that saw hops. The sequence's uncertainty is never under :data:`SIGMA_FLOOR`: impacts timed that
    well are not fitted again."""
    try:
        arcs = restitution_from_track(track)
    except DatasetError as exc:
        arcs = RestitutionEstimate(math.nan, math.nan, 0, math.nan, why=str(exc))
    if arcs.determined and arcs.sigma <= SIGMA_FLOOR:
        return arcs
    hops = restitution_from_hops(track, plate)
    for chosen in ([e for e in (arcs, hops) if e.determined], [e for e in (arcs, hops) if not e.why]):
        if chosen:
            return min(chosen, key=lambda e: e.sigma)
    return hops if hops.impacts else arcs


def records_heights(path: str | Path) -> bool:
    """Whether a dataset holds measured ball heights at all (a 2-D recording has none: no restitution)."""
    from ballplate.sources.dataset_format import DatasetReader

    return any(_number(row.get("z_mm")) for row in DatasetReader(path).rows())


def identify_restitution(path: str | Path, rig: RigConfig, rec=None, drive=None) -> RestitutionEstimate | None:
    """The restitution of the ball a recording shows (``rig``: the rig it was recorded on; ``rec``: its
    :class:`~ballplate.calibration.identification.Recording`, whose targets replay the drive between
    its reports; ``drive``: :func:`~ballplate.calibration.identification.fit_drive`'s result on it, where
    already fitted); None for a recording without heights or without a flight, an estimate that says why
    where the heights do not show enough impacts."""
    from ballplate.calibration.identification import fit_drive

    if not records_heights(path):
        return None
    try:
        track = read_bounce_track(path, rig)
        plate = None
        air = flights(track)
        start = float(track.t[air[0][0]]) if air else math.inf
        end = min(start + WINDOW_S + 0.1, float(track.drive_t[-1]))
        if rec is not None and end - start > 0.1:
            delay, accel = (drive or fit_drive(rec))[:2]
            plate = replayed_heave(rec, start - 0.05, end, delay.value, accel.value)
        estimate = restitution_of_bounce(track, plate)
        if estimate.why and not estimate.impacts and not ballistic_flights(track):
            return None  # the ball never left the plate, as far as the heights tell
        return estimate
    except DatasetError as exc:
        return RestitutionEstimate(math.nan, math.nan, 0, math.nan, why=str(exc))
