"""The identification fit: what the rig really is, from any recorded closed-loop run.

A recorded closed-loop run holds what was commanded (the step targets, with the
host time they were sent) and what the camera saw (the ball on the plate, with
the host time it arrived). Between the two sits the rig: the plate's level
error, the loop's latency, the ball's inertia. Their effect on the ball is one
equation per axis (small tilts, the plate's tilt from the recorded targets
through the stepper model and the forward kinematics):

    x''(t) = G * sin(pitch(t - L)) + G * pitch_offset - f * sign(x'(t))
    y''(t) = -G * sin(roll(t - L)) cos(pitch(t - L)) - G * roll_offset - f * sign(y'(t))

with G = k g (k = 5/7 solid, 3/5 hollow), L the latency from a command leaving
the host to the ball's response being received (camera, transport and the drive's
lag behind the replay: what the estimator predicts over, ``[camera] latency_frames``) and f the rolling
resistance. Integrated twice over short windows (each with its own start
position and velocity), the equation is linear in everything but L: for each L
on a grid one least-squares fit, and the L of least residual wins (each fit solved by
blocks: every window's own unknowns eliminated first, so a fit costs milliseconds). Uncertainties
come from a bootstrap over the windows. When the run recorded the motor positions
the drive reported (``drive_steps``: the firmware's STATUS, or the simulated
motors), the plate's tilt comes from those instead, L is then the camera's part
alone, and the drive's delay and acceleration are fitted from its positions
against the targets sent; L reported and written is the camera's part plus the
drive's lag at the rig file's stepper limits (what the estimator predicts over).
The loop maps each pixel at the pose it commanded, which the lagging plate has not
reached; the fit re-maps every measurement at the plate's modelled pose at its capture
(:mod:`ballplate.calibration.pose_remap`), or a moving plate reads as a shorter latency.
Like Klipper's ``Z_TILT_ADJUST`` and ``SHAPER_CALIBRATE``, it turns a recorded
motion into numbers for the config; the ``identify`` job (:mod:`ballplate.app.identify`)
writes them as a rig file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ballplate.core.config import G, RigConfig, from_dict
from ballplate.core.errors import DatasetError

WINDOW_S = 2.0  # each window brings two nuisance unknowns per axis; long enough to integrate over
GRID_S = 0.002  # the plate's pose is evaluated on this grid (the latency is resolved finer, by interpolation)
MAX_LATENCY_FRAMES = 4.0
BOOTSTRAP = 30
MIN_WINDOWS = 4
MAX_GAP_FRAMES = 3.0  # a window ends where frames stopped arriving for longer than this many frame intervals
MIN_TILT_STD_RAD = 0.003  # about 0.2 deg of tilt motion over the run
MIN_DEPTH = 0.01  # the residual must rise 1 % away from the best latency
MIN_DRIVE_FRACTION = 0.9  # the drive's positions are used when at least this share of command rows has them
MAX_DRIVE_DELAY_S = 0.03  # the longest transport delay the drive fit looks for
DRIVE_FIT_S = 8.0  # seconds of the drive's reports the fit replays
RECOMMENDED_RUN = "`ballplate balance --trajectory wobble:60:5:4:0.7 --duration 30 --record DIR`"
SOLID, HOLLOW = 5.0 / 7.0, 3.0 / 5.0

# what a recording must pin down for its estimate to be written
LEVEL_SIGMA_DEG = 0.05
LEVEL_SIGMA_FLOOR_DEG = 0.005  # the written uncertainty never claims better than this (the file rounds to 0.001)
LATENCY_SIGMA_FRAMES = 0.1
GAIN_SIGMA_FRACTION = 0.03  # solid and hollow differ by 16 %
# the written uncertainties never claim better than these (the file rounds them to 0.01 frames and 0.001)
LATENCY_SIGMA_FLOOR_FRAMES = 0.01
GAIN_SIGMA_FLOOR = 0.001


@dataclass
class Estimate:
    """One identified quantity: value, 1-sigma uncertainty, and whether the run determines it."""

    value: float
    sigma: float
    determined: bool
    why: str = ""


@dataclass
class Identification:
    """Everything ``identify`` found.

    Attributes
    ----------
    level_roll_deg, level_pitch_deg : Estimate
        The plate's tilt when commanded level (the rig file's ``[plate] level_offset_*``).
    latency_frames : Estimate
        A target leaving the host to the ball's response received, in camera frames, with the plate
        modelled as following the targets at the rig file's stepper limits: what the estimator predicts
        over and the rig file's ``latency_frames`` (a slower drive's lag and its backlash included).
    gain : Estimate
        k g in m/s^2 (the ball's inertia): 7.01 for a solid ball, 5.89 for a hollow one.
    hollow : bool or None
        The ball kind that gain points to (None when not determined).
    rolling : Estimate
        The rolling resistance's deceleration, m/s^2.
    rig : RigConfig
        The recorded rig with what was determined written in.
    windows, frames : int
        How much of the recording was used.
    """

    level_roll_deg: Estimate
    level_pitch_deg: Estimate
    latency_frames: Estimate
    gain: Estimate
    hollow: bool | None
    rolling: Estimate
    rig: RigConfig
    windows: int
    frames: int
    notes: list = field(default_factory=list)
    drive_delay_s: Estimate | None = None  # from the drive's reported positions, when the run has them
    drive_accel: Estimate | None = None  # steps/s^2, likewise
    restitution: object | None = None  # a RestitutionEstimate, for a recording with the ball's heights

    def lines(self) -> list[str]:
        def line(label, e: Estimate, unit: str, digits: int) -> str:
            if math.isnan(e.value):  # not fitted at all (a recording too short for the rolling fit)
                return f"  {label:<24} NOT DETERMINED: {e.why}"
            text = f"  {label:<24} {e.value:+.{digits}f} +- {e.sigma:.{digits}f} {unit}"
            return text + ("" if e.determined else f"   NOT DETERMINED: {e.why}")

        kind = "n/a" if self.hollow is None else ("hollow (3/5)" if self.hollow else "solid (5/7)")
        out = [f"identify: {self.frames} frames in {self.windows} windows of {WINDOW_S:g} s",
               line("plate level error, roll", self.level_roll_deg, "deg", 3),
               line("plate level error, pitch", self.level_pitch_deg, "deg", 3),
               line("latency, command to ball", self.latency_frames, "frames", 2),
               line("ball gain k g", self.gain, "m/s^2", 2) + f"   -> {kind}",
               line("rolling resistance", self.rolling, "m/s^2", 4)]
        if self.restitution is not None:
            out.append(self.restitution.line())
        return out + [f"  {n}" for n in self.notes]


# ---------------------------------------------------------------- the recording
@dataclass
class Recording:
    """The columns ``identify`` needs, on the host's clock (s)."""

    t_meas: np.ndarray  # when each measurement arrived
    xy: np.ndarray  # (N, 2) m, the mapped measurement (NaN: none)
    t_cmd: np.ndarray  # when each command left
    steps: np.ndarray  # (M, 3) the step targets sent
    rig: RigConfig
    drive_t: np.ndarray | None = None  # when each motor position the drive reported refers to
    drive_steps: np.ndarray | None = None  # (K, 3) those positions (None: the run recorded none)
    # (N, 2, 2) each measurement's d(x, y)/d(roll, pitch) at the pose it was mapped at, and (N, 2) that
    # pose's roll and pitch (None: the mapping is not known or ignores the pose)
    pose_jacobian: np.ndarray | None = None
    mapped_tilt: np.ndarray | None = None


def _recorded_rig(path: str | Path, meta: dict) -> RigConfig:
    """The rig a dataset's metadata says it was recorded with."""
    saved = meta.get("rig")
    if not isinstance(saved, dict):
        raise DatasetError(f"{path}: its metadata holds no rig; give --rig")
    saved = {k: v for k, v in saved.items() if k != "name"}
    return from_dict(saved, name=str(meta["rig"].get("name", "recorded")))


def read_recording(path: str | Path, rig: RigConfig | None = None) -> Recording:
    """A ``balance --record`` dataset's measurements and commands (refuses what is not one).

    ``rig``: the rig to read it with (default: the one its metadata holds)."""
    from ballplate.sources.dataset_format import DatasetReader

    reader = DatasetReader(path)
    rig_cfg = _recorded_rig(path, reader.meta) if rig is None else rig
    latency = rig_cfg.camera.latency_s
    t_meas, xy, t_cmd, steps, drive_t, drive_steps = [], [], [], [], [], []
    t_capture, pixels, poses = [], [], []
    for row in reader.rows():
        t_capture.append(float(row["t_s"]))
        pixels.append(_pixel_of(row))
        dt_, ds = row.get("drive_t_s"), row.get("drive_steps")
        if (isinstance(dt_, (int, float)) and math.isfinite(dt_) and isinstance(ds, list) and len(ds) == 3
                and all(isinstance(v, int) and not isinstance(v, bool) for v in ds)):
            drive_t.append(float(dt_))
            drive_steps.append(ds)
        received = row.get("received_t_s")
        t = received if isinstance(received, (int, float)) else row["t_s"] + latency
        x, y = row.get("x_mm"), row.get("y_mm")
        seen = isinstance(x, (int, float)) and isinstance(y, (int, float))
        t_meas.append(float(t))
        xy.append((x / 1000.0, y / 1000.0) if seen else (math.nan, math.nan))
        if row.get("controller_updated") and isinstance(row.get("steps"), list) and len(row["steps"]) == 3:
            tc = row.get("t_cmd_s", t)
            t_cmd.append(float(tc))
            steps.append([int(s) for s in row["steps"]])
            poses.append(_commanded_pose_of(row, rig_cfg))
    if not t_cmd:
        raise DatasetError(f"{path}: no commands recorded (record a closed-loop run: {RECOMMENDED_RUN})")
    drive = None, None
    # the drive's positions stand in for the replay only when (nearly) every command row has them
    if len(drive_t) >= max(MIN_DRIVE_FRACTION * len(t_cmd), 2) and np.all(np.diff(drive_t) >= 0):
        drive = np.array(drive_t), np.array(drive_steps, np.int64)
    rec = Recording(np.array(t_meas), np.array(xy, float), np.array(t_cmd), np.array(steps, np.int64), rig_cfg,
                    *drive)
    return _with_pose_sensitivity(rec, reader.meta, np.array(t_capture), np.array(pixels, float), np.array(poses))


def _pixel_of(row: dict) -> tuple[float, float]:
    """The pixel a row's measurement was mapped from (NaN: none)."""
    u, v = row.get("u_px"), row.get("v_px")
    ok = all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in (u, v))
    return (float(u), float(v)) if ok else (math.nan, math.nan)


def _commanded_pose_of(row: dict, rig: RigConfig) -> tuple[float, float, float]:
    """(heave m, roll rad, pitch rad) a command row sent (its tilt, at the rig's home height when it has none)."""
    def number(key, default):
        v = row.get(key)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else default

    heave = number("heave_mm", rig.geometry.home_height * 1000.0) / 1000.0
    return heave, math.radians(number("roll_deg", 0.0)), math.radians(number("pitch_deg", 0.0))


def _with_pose_sensitivity(rec: Recording, meta: dict, t_capture, pixels, poses) -> Recording:
    """``rec`` with each measurement's mapping derivative at the pose the loop mapped it at (the last pose
    commanded by its capture), so the fit can re-map it at the pose the plate really had."""
    from ballplate.calibration.pose_remap import mapped_poses, pose_sensitivity, recorded_mapper

    mapper = recorded_mapper(meta, rec.rig)
    if mapper is None or not len(poses):
        return rec
    used = mapped_poses(t_capture, rec.t_cmd, poses, rec.rig.geometry.home_height)
    jac = pose_sensitivity(mapper, pixels, used, rec.xy)
    return replace(rec, pose_jacobian=jac, mapped_tilt=used[:, 1:])


def plate_tilt(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, roll, pitch) of the plate on a fine grid: the recorded targets through the steppers and FK.

    The steppers start at the level pose (every run starts by levelling) and follow each
    target from the moment it was sent under the rig's speed and acceleration limits;
    the latency the fit finds is measured from there.
    """
    from ballplate.geometry.fastkin import FastKinematics
    from ballplate.geometry.kinematics import Kinematics

    kin = Kinematics(rec.rig)
    fk = FastKinematics(kin)
    t0 = min(rec.t_cmd[0], np.nanmin(rec.t_meas)) - 0.1
    t1 = max(rec.t_cmd[-1], rec.t_meas[-1]) + 0.05
    grid = np.arange(t0, t1, GRID_S)
    positions = _replay_at(rec, grid, _level_steps(kin), rec.rig.stepper.max_accel_steps_s2)
    roll, pitch = _tilt_of(kin, fk, positions)
    return grid, roll, pitch


def drive_plate_tilt(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, roll, pitch) on a fine grid from the motor positions the drive reported (linear between
    reports): the plate as it really moved, whatever its steppers' limits and transport delay."""
    from ballplate.geometry.fastkin import FastKinematics
    from ballplate.geometry.kinematics import Kinematics

    kin = Kinematics(rec.rig)
    t0 = min(rec.drive_t[0], np.nanmin(rec.t_meas)) - 0.1
    t1 = max(rec.drive_t[-1], rec.t_meas[-1]) + 0.05
    grid = np.arange(t0, t1, GRID_S)
    positions = np.stack([np.interp(grid, rec.drive_t, rec.drive_steps[:, i].astype(float)) for i in range(3)], -1)
    roll, pitch = _tilt_of(kin, FastKinematics(kin), positions)
    return grid, roll, pitch


def _tilt_of(kin, fk, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch of the plate at each row of motor positions (forward kinematics, warm-started)."""
    angles = kin.steps_to_angles(positions)
    roll = np.empty(len(positions))
    pitch = np.empty(len(positions))
    q = (kin.rig.geometry.home_height, 0.0, 0.0)
    prev = inv = None
    for i, th in enumerate(angles):
        th = tuple(float(v) for v in th)
        q, inv = fk.forward(th, q, prev, inv)
        prev = th
        roll[i], pitch[i] = q[1], q[2]
    return roll, pitch


def _level_steps(kin) -> list[int]:
    """The motors' positions at the level pose, where every run starts."""
    from ballplate.geometry.kinematics import level_pose

    return [int(s) for s in kin.solve(*level_pose(kin.rig)).steps]


def _replay_at(rec: Recording, times: np.ndarray, home, accel: float, delay: float = 0.0) -> np.ndarray:
    """The motor positions at ``times`` if, starting from ``home``, each target reached the motors
    ``delay`` after it was sent and they moved at the config's speed limit and acceleration ``accel``."""
    return replay_of(rec, home, accel, delay).positions(times)


def replay_of(rec: Recording, home, accel: float, delay: float = 0.0) -> "_ReplayPlan":
    """The motion of :func:`_replay_at`, planned once: its positions at any times are one evaluation."""
    order = np.argsort(rec.t_cmd, kind="stable")
    return _replay_plan(rec.t_cmd[order] + delay, rec.steps[order], home, rec.rig.stepper.max_speed_steps_s,
                        accel)


class _ReplayPlan:
    """Each motor's motion as pieces of constant acceleration, so that its position at any times is one
    vectorised evaluation (a replay at another transport delay is the same motion, shifted in time)."""

    def __init__(self, pieces: list[np.ndarray]):
        self.pieces = pieces  # per motor: rows of (valid from, t0, p0, v0, a)

    def positions(self, times: np.ndarray) -> np.ndarray:
        """(len(times), 3) positions: each motor's last piece begun by then, p0 + v0 tau + a tau^2 / 2."""
        out = np.empty((np.size(times), 3))
        flat = np.ravel(times)
        for axis, piece in enumerate(self.pieces):
            k = np.searchsorted(piece[:, 0], flat, side="right") - 1
            tau = np.maximum(flat - piece[k, 1], 0.0)
            out[:, axis] = piece[k, 2] + piece[k, 3] * tau + 0.5 * piece[k, 4] * tau * tau
        return out


def _replay_plan(t_cmd: np.ndarray, targets: np.ndarray, home, vmax: float, amax: float) -> _ReplayPlan:
    """The motions :class:`~ballplate.sim.steppers.StepperAxis` makes from ``home`` under the targets
    (time-sorted), with its arithmetic: every retarget plans a time-optimal move from the state then."""
    from ballplate.sim.steppers import plan_move

    vmax, amax = float(vmax), float(amax)
    pieces = []
    for axis, start in enumerate(home):
        rows = [(-math.inf, 0.0, float(start), 0.0, 0.0)]  # at rest at home before the first target
        segs: list = []
        rest_p, current = float(start), int(start)
        for tc, target in zip(t_cmd.tolist(), targets[:, axis].tolist()):
            if target == current:
                continue
            p, v = rest_p, 0.0  # the state at tc, as StepperAxis.state_at gives it
            for t0, t1, p0, v0, a in segs:
                if tc < t1:
                    tau = max(tc - t0, 0.0)
                    p, v = p0 + v0 * tau + 0.5 * a * tau * tau, v0 + a * tau
                    break
            while rows[-1][0] >= tc:  # what the previous move had planned from here on is replaced
                rows.pop()
            segs = []
            ts, ps, vs = tc, p, v
            for dur, a in plan_move(p, v, float(target), vmax, amax):
                segs.append((ts, ts + dur, ps, vs, a))
                ps += vs * dur + 0.5 * a * dur * dur
                vs += a * dur
                ts += dur
            current, rest_p = int(target), float(target)
            rows.extend((t0, t0, p0, v0, a) for t0, _, p0, v0, a in segs)
            rows.append((segs[-1][1] if segs else tc, 0.0, rest_p, 0.0, 0.0))
        pieces.append(np.array(rows))
    return _ReplayPlan(pieces)


def _targets_sent_by(rec: Recording, t_last: float) -> np.ndarray:
    """The targets' indices in the order sent, up to ``t_last``: a target sent after the last report moves
    nothing reported."""
    order = np.argsort(rec.t_cmd, kind="stable")
    return order[rec.t_cmd[order] <= t_last]


def _replay_errors(plan: _ReplayPlan, times: np.ndarray, measured: np.ndarray, delays) -> np.ndarray:
    """The replay's mean squared error (steps^2) against the reported positions at each delay: one motion,
    shifted in time."""
    delays = np.asarray(delays, float)
    shifted = (times[None, :] - delays[:, None]).ravel()
    d = plan.positions(shifted).reshape(delays.size, times.size, 3) - measured
    return np.mean(d * d, axis=(1, 2))


def fit_drive(rec: Recording) -> tuple[Estimate, Estimate, float, float]:
    """The drive's transport delay (s) and acceleration (steps/s^2), the fit's RMS error (steps), and
    the drive's lag as the rig file's steppers would need it (s: the pure delay that best brings
    their replay onto the positions), from the targets sent and the positions it reported: the replay
    of least squared error, on a coarse grid and then a fine one around its best. A run whose moves
    never reach the acceleration limit cannot tell it (the error hardly changes): not determined."""
    from ballplate.geometry.kinematics import Kinematics

    # the first DRIVE_FIT_S of reports are plenty (the drive does not change) and keep the replays quick
    use = rec.drive_t <= rec.drive_t[0] + DRIVE_FIT_S
    times, measured = rec.drive_t[use], rec.drive_steps[use].astype(float)
    a0 = rec.rig.stepper.max_accel_steps_s2
    home = _level_steps(Kinematics(rec.rig))
    order = _targets_sent_by(rec, times[-1])
    plans: dict = {}

    def errors(scale: float, delays) -> np.ndarray:
        if scale not in plans:
            plans[scale] = _replay_plan(rec.t_cmd[order], rec.steps[order], home, rec.rig.stepper.max_speed_steps_s,
                                        a0 * scale)
        return _replay_errors(plans[scale], times, measured, delays)

    def err(scale: float, delay: float) -> float:
        return float(errors(scale, [delay])[0])

    def search(scales, delays):
        table = np.array([errors(sc, delays) for sc in scales])
        i, j = np.unravel_index(int(np.argmin(table)), table.shape)
        return scales[i], delays[j], table

    sc, de, _ = search(np.arange(0.30, 1.21, 0.10), np.arange(0.0, MAX_DRIVE_DELAY_S + 1e-9, 0.002))
    sc, de, table = search(np.arange(max(sc - 0.08, 0.05), sc + 0.081, 0.02),
                           np.arange(max(de - 0.002, 0.0), de + 0.00201, 0.0005))
    best = float(table.min())
    # determined: 10 % more or less acceleration must make the replay measurably worse
    sensitive = min(err(sc * 0.9, de), err(sc * 1.1, de)) > (1.0 + MIN_DEPTH) * best + 0.25
    delay = Estimate(float(de), 0.0005, True)  # sigma: the fine grid's step
    accel = Estimate(float(a0 * sc), a0 * 0.02, sensitive,
                     "the run's moves never reach the acceleration limit: it is left as the rig file says")
    return delay, accel, math.sqrt(best), _lag_as_filed(rec, home)


def _lag_as_filed(rec: Recording, home) -> float:
    """The pure delay (s) that best lays the rig file's replay of the targets onto every position the drive
    reported: the drive's lag as the estimator's model of it would need it. Over the whole run, as the ball's
    fit is: a slow drive lags more in the large moves of a run's start than in the wobble after them."""
    order = _targets_sent_by(rec, rec.drive_t[-1])
    plan = _replay_plan(rec.t_cmd[order], rec.steps[order], home, rec.rig.stepper.max_speed_steps_s,
                        rec.rig.stepper.max_accel_steps_s2)
    lags = np.arange(0.0, MAX_DRIVE_DELAY_S + 0.05 + 1e-9, 0.001)
    errors = _replay_errors(plan, rec.drive_t, rec.drive_steps.astype(float), lags)
    return float(lags[int(np.argmin(errors))])


# ---------------------------------------------------------------- the fit
def _cumulative(y: np.ndarray, dt: float) -> np.ndarray:
    out = np.empty_like(y)
    out[0] = 0.0
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * dt)
    return out


def _windows(t: np.ndarray, ok: np.ndarray) -> list[np.ndarray]:
    """Index sets of consecutive good measurements, cut into windows of about WINDOW_S, and cut where no
    frame arrived for longer than ``MAX_GAP_FRAMES`` frame intervals (a host or a rig that stalled: what
    the plate and the ball did meanwhile is not in the recording, and a window across it fits a guess)."""
    out = []
    start = None
    gap = MAX_GAP_FRAMES * float(np.median(np.diff(t))) if len(t) > 1 else math.inf
    for i in range(len(t) + 1):
        good = i < len(t) and ok[i]
        if good and start is None:
            start = i
        if start is not None and (not good or t[i] - t[start] >= WINDOW_S or t[i] - t[i - 1] > gap):
            idx = np.arange(start, i)
            if idx.size >= 12:
                out.append(idx)
            start = i if good else None
    return out


def _design(tau: float, grid, ux, uy, sx, sy, t, xy, ax, ay, windows):
    """The stacked linear system (A, b) for one latency: unknowns per window (x0, vx0, y0, vy0),
    then G, G*pitch_offset, G*roll_offset, f, and c: the ball's response to the plate's angular
    acceleration (it sits a radius above the surface), whose double integral is the angle itself."""
    dt = GRID_S
    shifted = grid + tau  # the response at time t follows the tilt at t - tau
    ix1 = _cumulative(ux, dt)
    ix2 = _cumulative(ix1, dt)
    iy1 = _cumulative(uy, dt)
    iy2 = _cumulative(iy1, dt)
    fx1 = _cumulative(sx, dt)
    fx2 = _cumulative(fx1, dt)
    fy1 = _cumulative(sy, dt)
    fy2 = _cumulative(fy1, dt)
    n_w = len(windows)
    n_u = 4 * n_w + 5
    ax1 = np.gradient(ax, dt)
    ay1 = np.gradient(ay, dt)
    rows, rhs = [], []
    for w, idx in enumerate(windows):
        tw = t[idx]
        ta = tw[0]

        def double(i1, i2, times, grid_times=shifted):
            v2 = np.interp(times, grid_times, i2)
            a2 = np.interp(ta, grid_times, i2)
            a1 = np.interp(ta, grid_times, i1)
            return v2 - a2 - a1 * (times - ta)

        gx = double(ix1, ix2, tw)
        gy = double(iy1, iy2, tw)
        # the angle's own "double integral of its second derivative": angle - angle(ta) - rate(ta) (t - ta)
        kx = double(ax1, ax, tw)
        ky = double(ay1, ay, tw)
        # friction acts on the ball's own motion, which is not delayed
        hx = double(fx1, fx2, tw, grid)
        hy = double(fy1, fy2, tw, grid)
        q = 0.5 * (tw - ta) ** 2
        for axis, (g_, h_, k_, meas) in enumerate(((gx, hx, kx, xy[idx, 0]), (gy, hy, ky, xy[idx, 1]))):
            block = np.zeros((tw.size, n_u))
            block[:, 4 * w + 2 * axis] = 1.0
            block[:, 4 * w + 2 * axis + 1] = tw - ta
            block[:, 4 * n_w] = g_
            block[:, 4 * n_w + 1 + axis] = q
            block[:, 4 * n_w + 3] = h_
            block[:, 4 * n_w + 4] = k_
            rows.append(block)
            rhs.append(meas)
    return np.vstack(rows), np.concatenate(rhs)


def eliminate_blocks(local: np.ndarray, shared: np.ndarray, rhs: np.ndarray, starts: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``shared`` and ``rhs`` with each block's own unknowns projected out (a Schur complement, by rows).

    A least-squares system whose rows fall in blocks (``starts``: each block's first row, in order),
    each block with unknowns of its own (``local``: their columns, as many in every block) besides the
    ``shared`` ones: the shared unknowns' least-squares solution, and the residual, are those of the
    projected system. Each block's local columns are orthonormalised (Gram-Schmidt, twice) and removed
    from every column, so the work grows with the rows, not with their square.
    """
    n = local.shape[0]
    lengths = np.diff(np.append(starts, n))
    seg = np.repeat(np.arange(starts.size), lengths)

    def block_sums(v: np.ndarray) -> np.ndarray:
        return np.add.reduceat(v, starts, axis=0)

    basis = np.array(local, float, copy=True)
    for j in range(basis.shape[1]):
        for _ in range(2):  # twice is enough for orthogonality to rounding (Kahan-Parlett)
            for i in range(j):
                basis[:, j] -= block_sums(basis[:, i] * basis[:, j])[seg] * basis[:, i]
        basis[:, j] /= np.sqrt(block_sums(basis[:, j] ** 2))[seg]
    out = np.column_stack([shared, rhs]).astype(float)
    for _ in range(2):
        for j in range(basis.shape[1]):
            q = basis[:, j:j + 1]
            out -= block_sums(q * out)[seg] * q
    return out[:, :-1], out[:, -1]


class _BlockFit:
    """The fit's system for one recording, solved by blocks: the regressors integrated once, and per
    latency every window's rows with its own start position and velocity eliminated (cached, since the
    bootstrap draws the same windows again). Equal to the stacked system :func:`_design` solved whole."""

    def __init__(self, parts, windows: list[np.ndarray], remap=None):
        grid, ux, uy, sx, sy, t, xy, ax, ay = parts
        dt = GRID_S
        self.grid = grid
        self.ix1 = _cumulative(ux, dt)
        self.ix2 = _cumulative(self.ix1, dt)
        self.iy1 = _cumulative(uy, dt)
        self.iy2 = _cumulative(self.iy1, dt)
        fx1 = _cumulative(sx, dt)
        fy1 = _cumulative(sy, dt)
        self.ax, self.ay = ax, ay
        self.ax1, self.ay1 = np.gradient(ax, dt), np.gradient(ay, dt)
        idx = np.concatenate(windows)
        lengths = np.array([w.size for w in windows])
        self.seg = np.repeat(np.arange(len(windows)), lengths)
        self.ta_w = t[[int(w[0]) for w in windows]]
        self.tw = t[idx]
        self.since = self.tw - self.ta_w[self.seg]  # tw - ta
        self.q = 0.5 * self.since ** 2
        # friction acts on the ball's own motion, which is not delayed
        self.hx = self._double(fx1, _cumulative(fx1, dt), grid)
        self.hy = self._double(fy1, _cumulative(fy1, dt), grid)
        self.meas = xy[idx]
        # (J, mapped roll and pitch) per measurement: each re-mapped at the plate's pose at its capture
        self.remap = None if remap is None or remap[0] is None else (remap[0][idx], remap[1][idx])
        # rows: window by window, its x rows then its y rows (each axis a block with two unknowns of its own)
        first = np.concatenate([[0], np.cumsum(2 * lengths)[:-1]])
        self.n = int(lengths.sum())
        self.order = np.concatenate([np.concatenate([np.flatnonzero(self.seg == w)] * 2) for w in range(len(windows))])
        self.is_y = np.concatenate([np.repeat([0, 1], n_) for n_ in lengths]).astype(bool)
        self.starts = np.sort(np.concatenate([first, first + lengths]))
        self.rows = [np.arange(f, f + 2 * n_) for f, n_ in zip(first, lengths)]
        self._cache: dict = {}

    def _double(self, i1, i2, grid_times) -> np.ndarray:
        """The double integral over each window from its start: i2(t) - i2(ta) - i1(ta) (t - ta)."""
        a2 = np.interp(self.ta_w, grid_times, i2)[self.seg]
        a1 = np.interp(self.ta_w, grid_times, i1)[self.seg]
        return np.interp(self.tw, grid_times, i2) - a2 - a1 * self.since

    def _projected(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """Every window's rows at latency ``tau``, its own unknowns eliminated: (A, b) with the five shared columns."""
        if tau in self._cache:
            return self._cache[tau]
        shifted = self.grid + tau  # the response at time t follows the tilt at t - tau
        gx = self._double(self.ix1, self.ix2, shifted)
        gy = self._double(self.iy1, self.iy2, shifted)
        # the angle's own "double integral of its second derivative": angle - angle(ta) - rate(ta) (t - ta)
        kx = self._double(self.ax1, self.ax, shifted)
        ky = self._double(self.ay1, self.ay, shifted)
        o, y = self.order, self.is_y
        shared = np.zeros((o.size, 5))
        shared[:, 0] = np.where(y, gy[o], gx[o])
        shared[:, 1] = np.where(y, 0.0, self.q[o])
        shared[:, 2] = np.where(y, self.q[o], 0.0)
        shared[:, 3] = np.where(y, self.hy[o], self.hx[o])
        shared[:, 4] = np.where(y, ky[o], kx[o])
        meas = self._measured(tau)
        rhs = np.where(y, meas[o, 1], meas[o, 0])
        local = np.column_stack([np.ones(o.size), self.since[o]])
        self._cache[tau] = eliminate_blocks(local, shared, rhs, self.starts)
        return self._cache[tau]

    def _measured(self, tau: float) -> np.ndarray:
        """The measurements as mapped at the plate's modelled pose a latency ``tau`` before they arrived
        (its capture, when ``tau`` is the latency): ``x + J (pose - pose mapped at)``; as recorded without
        a mapping derivative."""
        if self.remap is None:
            return self.meas
        jac, used = self.remap
        # the plate's roll and pitch are the angular terms' angles: pitch along x, -roll along y
        model = np.column_stack([-np.interp(self.tw - tau, self.grid, self.ay),
                                 np.interp(self.tw - tau, self.grid, self.ax)])
        return self.meas + np.einsum("nij,nj->ni", jac, model - used)

    def fit(self, tau: float, pick) -> tuple[np.ndarray, float]:
        """The five shared unknowns (G, G*pitch_offset, G*roll_offset, f, c) and the squared residual at
        latency ``tau``, fitted on the windows ``pick`` (indices, repeats allowed)."""
        A, b = self._projected(tau)
        rows = np.concatenate([self.rows[int(w)] for w in pick])
        A, b = A[rows], b[rows]
        sol = np.linalg.lstsq(A, b, rcond=None)[0]
        r = A @ sol - b
        return sol, float(r @ r)

    def residuals(self, tau_grid, pick) -> np.ndarray:
        """The fit's squared residual at each latency of ``tau_grid``."""
        return np.array([self.fit(tau, pick)[1] for tau in tau_grid])


def _best(tau_grid, res) -> float:
    i = int(np.argmin(res))
    if 0 < i < len(tau_grid) - 1:  # parabola through the minimum and its neighbours
        y0, y1, y2 = res[i - 1], res[i], res[i + 1]
        den = y0 - 2 * y1 + y2
        if den > 0:
            return float(tau_grid[i] + 0.5 * (y0 - y2) / den * (tau_grid[1] - tau_grid[0]))
    return float(tau_grid[i])


# The replay's steppers are the config's, without backlash: a slower or looser drive than the config
# says shows up as latency, the effective lag the estimator should predict over.


def _regressors(rec: Recording, grid, roll, pitch):
    """Everything the fit needs for one replay of the plate: (grid, ux, uy, sx, sy, t, xy, ax, ay)."""
    ux = np.sin(pitch)
    uy = -np.sin(roll) * np.cos(pitch)
    t, xy = rec.t_meas, rec.xy
    ok = np.isfinite(xy).all(axis=1)
    sel = np.flatnonzero(ok)
    vx = np.gradient(xy[sel, 0], t[sel])
    vy = np.gradient(xy[sel, 1], t[sel])
    kernel = np.ones(5) / 5.0
    vx, vy = np.convolve(vx, kernel, "same"), np.convolve(vy, kernel, "same")
    # rolling resistance opposes the direction of rolling (the 2-D unit vector, not each axis's sign)
    gvx, gvy = np.interp(grid, t[sel], vx), np.interp(grid, t[sel], vy)
    speed = np.maximum(np.hypot(gvx, gvy), 0.005)
    # the angular-acceleration term follows the plate's pitch along x and -roll along y
    return grid, ux, uy, -gvx / speed, -gvy / speed, t, xy, pitch, -roll


def _usable_windows(rec: Recording) -> tuple[list[np.ndarray], int]:
    """The fit's windows and the count of measured frames (refuses a recording with too few windows)."""
    ok = np.isfinite(rec.xy).all(axis=1)
    windows = _windows(rec.t_meas, ok)
    if len(windows) < MIN_WINDOWS:
        raise DatasetError(f"too little data: {int(ok.sum())} measured frames in {len(windows)} usable windows "
                           f"(need {MIN_WINDOWS} windows of {WINDOW_S:g} s without dropouts)")
    return windows, int(ok.sum())


def _bootstrap(system: _BlockFit, n_windows: int, tau: float, period: float, bootstrap: int, seed: int,
               progress: bool) -> np.ndarray:
    """Rows of (latency, the five unknowns), each fitted on windows drawn with replacement, the latency
    re-fitted each time within a frame of ``tau``: the spread of every estimate."""
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    draws = []
    fine = np.arange(max(tau - 1.0 * period, 0.0), tau + 1.0 * period, 0.0025)
    for _ in tqdm(range(bootstrap), desc="identify: bootstrap", leave=False, disable=not progress):
        pick = rng.integers(0, n_windows, n_windows)
        residuals = system.residuals(fine, pick)
        tau_draw = _best(fine, residuals)
        draws.append([tau_draw, *system.fit(tau_draw, pick)[0]])
    return np.array(draws)


def drive_note(rig: RigConfig, delay: Estimate, accel: Estimate, rms: float) -> str:
    """What :func:`fit_drive` found, as the identification's note says it (``rig``: the rig recorded on)."""
    told = (f"{accel.value:.0f} steps/s^2 ({accel.value / rig.stepper.max_accel_steps_s2:.2f}x the rig file's)"
            if accel.determined else f"not determined ({accel.why})")
    return (f"the drive's reported positions: transport delay {delay.value * 1000:.1f} ms, acceleration {told}; "
            f"the replay matches them to {rms:.1f} steps RMS")


def with_drive_accel(rig: RigConfig, accel: Estimate | None) -> RigConfig:
    """``rig`` with the acceleration the drive reached written in, where its reported positions pin it down."""
    if accel is None or not accel.determined:
        return rig
    return rig.replace(stepper=replace(rig.stepper, drive_accel_steps_s2=round(float(accel.value))))


def _drive_fit(rec: Recording, tau: float, excite: bool, notes: list, drive=None):
    """With the drive's reported positions: its delay and acceleration, the latency the rig file gets
    (camera + the drive's lag at the file's stepper limits) and the lag a slow drive adds over its pure delay
    (0 without positions, or when the run does not move enough to tell). ``drive``: :func:`fit_drive`'s
    result where it was already fitted."""
    if rec.drive_t is None:
        return None, None, tau, 0.0
    period = rec.rig.camera.frame_period
    delay, accel, drive_rms, as_filed = drive or fit_drive(rec)
    notes.append(drive_note(rec.rig, delay, accel, drive_rms)
                 + f"; the latency is the camera's part "
                 f"{tau / period:.2f} frames (positions to the ball received, the shafts' backlash included) + the "
                 f"drive's lag at the rig file's stepper limits {as_filed * 1000:.1f} ms")
    # The estimator and the controllers model the plate as following the targets at the rig file's
    # stepper limits: a slower drive's lag is written into the latency, as the replay fit would have it.
    slow_lag = as_filed - delay.value if excite and as_filed > delay.value + 0.1 * period else 0.0
    return delay, accel, tau + as_filed, slow_lag


def _level_estimates(solution, draws: np.ndarray, determined: bool) -> tuple[Estimate, Estimate]:
    """The plate's level error, roll and pitch (deg), from the fitted G * offsets over G."""
    gain, g_pitch, g_roll = solution[0], solution[1], solution[2]
    pitch_off = math.degrees(g_pitch / gain) if gain > 0 else math.nan
    # uy = -sin(roll): the roll offset enters with a minus, and it was fitted as +G*roll_offset of uy
    roll_off = -math.degrees(g_roll / gain) if gain > 0 else math.nan
    pitch_sd = math.degrees(float(np.std(draws[:, 2] / draws[:, 1], ddof=1)))
    roll_sd = math.degrees(float(np.std(draws[:, 3] / draws[:, 1], ddof=1)))
    why = "the level error is not pinned down"
    return (Estimate(roll_off, roll_sd, determined and roll_sd <= LEVEL_SIGMA_DEG, why),
            Estimate(pitch_off, pitch_sd, determined and pitch_sd <= LEVEL_SIGMA_DEG, why))


def _ball_kind(gain: Estimate, notes: list) -> bool | None:
    """Hollow (True) or solid (False) from the gain k g; None when the gain is not determined."""
    if not gain.determined:
        return None
    k = gain.value / G
    if min(abs(k - HOLLOW), abs(k - SOLID)) > 0.06:
        notes.append(f"the ball's gain k = {k:.3f} is neither 5/7 nor 3/5: check the mapping's scale "
                     "(a camera height error shows here) before trusting the ball kind")
    return bool(abs(k - HOLLOW) < abs(k - SOLID))


def better_than_unidentified(latency: Estimate, fitted: bool) -> bool:
    """Whether a latency the run did not pin down is still known better than an unidentified file's.

    The file's own value may be off by ``LATENCY_BOUND_FRAMES`` (the margins' bound for it); a fit with
    a real minimum whose ``SIGMAS`` sigma lies inside that bound is the closer guess of the two.
    """
    from ballplate.control.model_error import LATENCY_BOUND_FRAMES, SIGMAS

    return fitted and math.isfinite(latency.sigma) and SIGMAS * latency.sigma < LATENCY_BOUND_FRAMES


def _written_latency(rig: RigConfig, new: RigConfig, latency: Estimate, slow_lag: float, fitted: bool,
                     notes: list) -> RigConfig:
    """``new`` with the latency the estimator should predict over, when the run tells it (``fitted``: the
    latency's fit had a real minimum on a run that moved)."""
    period = rig.camera.frame_period
    if latency.determined:
        sigma = max(round(float(latency.sigma), 2), LATENCY_SIGMA_FLOOR_FRAMES)
        new = new.replace(camera=replace(new.camera, latency_frames=round(latency.value, 2),
                                         latency_sigma_frames=sigma))
        if slow_lag:
            notes.append(f"written as latency: camera + the drive's lag at the rig file's stepper limits "
                         f"({latency.value:.2f} frames), which the estimator predicts over")
    elif better_than_unidentified(latency, fitted):
        # Not pinned down to the margins' credit, but closer than the file's guess: the value the estimator
        # predicts over is the fit's (camera + the drive's measured delay and lag); no sigma is written, so
        # the margins still take the latency as unknown.
        new = new.replace(camera=replace(new.camera, latency_frames=round(latency.value, 2)))
        notes.append(f"the latency is not determined to {LATENCY_SIGMA_FRAMES:g} frames, but closer than the file's "
                     f"{rig.camera.latency_frames:g}: written as the fit's {latency.value:.2f} frames without a "
                     f"sigma (the margins take it as unknown)")
    elif slow_lag:
        # The camera's part is not pinned down, but a slow drive's lag is, by its own positions: the file's
        # latency keeps its camera part and gains the lag the drive adds over its pure delay.
        kept = rig.camera.latency_frames + slow_lag / period
        new = new.replace(camera=replace(new.camera, latency_frames=round(kept, 2)))
        notes.append(f"the latency is not determined, but the drive lags {slow_lag * 1000:.1f} ms more than its "
                     f"transport at the rig file's stepper limits: written as the file's {rig.camera.latency_frames:g} "
                     f"frames + that = {kept:.2f}")
    return new


def _identified_rig(rig: RigConfig, ident: Identification, slow_lag: float, fitted: bool) -> RigConfig:
    """The recorded rig with what the run determined written in (level, latency, ball kind), each with its
    1-sigma uncertainty (``level_sigma_deg``, ``latency_sigma_frames``, ``gain_sigma``), and the acceleration
    the drive reached where its reported positions pin it down (``drive_accel_steps_s2``)."""
    roll, pitch = ident.level_roll_deg, ident.level_pitch_deg
    new = rig
    if roll.determined and pitch.determined:
        new = new.replace(plate=replace(new.plate, level_offset_roll_deg=round(roll.value, 3),
                                        level_offset_pitch_deg=round(pitch.value, 3),
                                        level_sigma_deg=max(round(max(roll.sigma, pitch.sigma), 3),
                                                            LEVEL_SIGMA_FLOOR_DEG)))
    new = _written_latency(rig, new, ident.latency_frames, slow_lag, fitted, ident.notes)
    new = with_drive_accel(new, ident.drive_accel)
    if ident.hollow is not None:
        # the gain's uncertainty as a fraction of the gain the file now implies (5/7 or 3/5 of g)
        gain_sigma = max(round(float(ident.gain.sigma / max(ident.gain.value, 1e-9)), 3), GAIN_SIGMA_FLOOR)
        new = new.replace(ball=replace(new.ball, hollow=bool(ident.hollow), gain_sigma=gain_sigma))
    return new


def identify_recording(rec: Recording, bootstrap: int = BOOTSTRAP, seed: int = 0,
                       progress: bool = False, drive=None) -> Identification:
    """Fit level error, latency, ball gain and rolling resistance to a recording.

    With the drive's reported positions the plate moves as they say, and the drive's delay and
    acceleration are fitted on their own (:func:`fit_drive`; ``drive``: its result, where the caller
    already fitted it); without them the plate is replayed
    through the config's steppers, and a drive slower or looser than that is absorbed into the
    latency (see the note above :func:`_regressors`).
    """
    windows, frames = _usable_windows(rec)
    period = rec.rig.camera.frame_period
    tau_grid = np.arange(0.0, MAX_LATENCY_FRAMES * period, 0.0025)
    # With the drive's own positions the plate is known as it moved: the fit's latency is then the
    # camera's alone, and the drive's delay and acceleration come from its positions against the targets.
    parts = _regressors(rec, *(drive_plate_tilt(rec) if rec.drive_t is not None else plate_tilt(rec)))
    system = _BlockFit(parts, windows, (rec.pose_jacobian, rec.mapped_tilt))
    everything = np.arange(len(windows))
    residuals = system.residuals(tau_grid, everything)
    tau = _best(tau_grid, residuals)
    solution = system.fit(tau, everything)[0]
    draws = _bootstrap(system, len(windows), tau, period, bootstrap, seed, progress)
    sd = draws.std(axis=0, ddof=1)
    ux, uy = parts[1], parts[2]
    # the tilt must move for anything to be told; and the latency's fit must have a real minimum
    excite = float(np.nanstd(ux[::10]) + np.nanstd(uy[::10])) > MIN_TILT_STD_RAD
    inside = (tau_grid[0] < tau < tau_grid[-1]
              and (float(residuals.max()) - float(residuals.min())) > MIN_DEPTH * float(residuals.min()))
    notes: list = []
    delay, accel, written, slow_lag = _drive_fit(rec, tau, excite, notes, drive)
    # one latency, the one the estimator predicts over and the rig file gets: from a target leaving the
    # host to the ball's response received, the plate modelled as following the targets at the file's limits
    latency = Estimate(written / period, sd[0] / period, sd[0] / period <= LATENCY_SIGMA_FRAMES and excite and inside,
                       f"the run does not pin it down: record {RECOMMENDED_RUN}")
    gain = solution[0]
    gain_e = Estimate(gain, sd[1], sd[1] / max(gain, 1e-9) <= GAIN_SIGMA_FRACTION and excite,
                      f"not enough tilt in the run to tell a solid ball from a hollow one: record {RECOMMENDED_RUN}")
    roll, pitch = _level_estimates(solution, draws, gain_e.determined)
    ident = Identification(roll, pitch, latency, gain_e, _ball_kind(gain_e, notes), Estimate(solution[3], sd[4], True),
                           rec.rig, len(windows), frames, notes, drive_delay_s=delay, drive_accel=accel)
    ident.rig = _identified_rig(rec.rig, ident, slow_lag, excite and inside)
    return ident


def undetermined(rec: Recording, why: str) -> Identification:
    """An identification of which nothing of the rolling fit is determined (``why``): a recording too
    short for it, which may still tell the ball's restitution from its bounce."""
    def nothing() -> Estimate:
        return Estimate(math.nan, math.nan, False, why)

    return Identification(nothing(), nothing(), nothing(), nothing(), None, nothing(), rec.rig, 0,
                          int(np.sum(np.isfinite(rec.xy[:, 0]))))
