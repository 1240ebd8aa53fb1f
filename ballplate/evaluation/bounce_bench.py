"""The bounce benchmark: a bouncing ball on held-out plants, each figure beside the physics' bound.

Why held-out plants and bounds: a bounce controller tuned on the default plant says nothing about
a ball it was not told about, and a figure on a plant whose steppers cannot give the plate the
acceleration a steady bounce needs is a statement about the steppers, not the controller. So
every plant is drawn as ``bench control`` draws them (:func:`ballplate.sim.plant.random_plant`
with a held-out seed, then a ping-pong ball's restitution in :data:`BOUNCE_RESTITUTION`), and
every case reports, per plant, the acceleration it asks of the plate over what the plant's
steppers give and the asked apex over the highest steady apex they allow
(:mod:`ballplate.control.heave_bounds`).

Every figure comes from the simulator's truth at each control frame: an apex is the highest
lowest-point height of one stretch between impacts, a landing point the ball's (x, y) at the
frame an impact is counted, the first hop (the drop) is the start and is skipped. The runs are
independent jobs mapped in one place (:func:`run_jobs`), so an executor can take them.

Before its cases each plant's drive is identified as ``identify`` identifies a rig's: a short bounce
is recorded on it, and the drive's acceleration fitted from the targets sent and the positions it
reported (:func:`ballplate.calibration.identification.fit_drive`) is written into the rig file the
cases run with (``[stepper] drive_accel_steps_s2``), as a user would before asking a bounce of a
rig (:func:`identified_rig`). The controller reads that file, never the plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable

import numpy as np

from ballplate.calibration.identification import Recording, fit_drive
from ballplate.control.controllers.bounce import measured_drive
from ballplate.control.heave_bounds import bounce_feasibility, heave_limits, require_launch
from ballplate.control.registry import get_controller
from ballplate.control.trajectories import Circle, parse_trajectory
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, ConfigError
from ballplate.evaluation.simulate import SIM_CAMERAS, run_sim
from ballplate.sim.plant import HELD_OUT_SEEDS, random_plant

BOUNCE_RESTITUTION = (0.75, 0.92)  # a ping-pong ball on a plate: below the ITTF's 0.887-0.923 on steel
STEADY_APEX_M = 0.030
CIRCLE_RADIUS_M = 0.050
CIRCLE_PERIOD_S = 8.0
LAUNCH_APEX_M = 0.040
CATCH_FROM_M = 0.040
CATCH_AT_S = 3.0  # the catch is asked after this much of a steady bounce at CATCH_FROM_M
REST_HOP_M = 0.001  # at rest: no hop above this after it
WITHIN_FRACTION = 0.10
IDENTIFY_S = 3.0  # the bounce recorded on each plant to identify its drive from
DEFAULT_PLANTS = 20
QUICK_PLANTS = 3

# case -> (full duration s, --quick duration s)
DURATIONS_S = {"steady": (60.0, 10.0), "circle": (2 * CIRCLE_PERIOD_S, CIRCLE_PERIOD_S),
               "launch": (3.0, 3.0), "catch": (CATCH_AT_S + 3.0, CATCH_AT_S + 3.0)}
CASES = ("steady", "circle", "launch", "catch")



def bounce_plant(seed: int):
    """The held-out plant of ``seed`` with a ping-pong ball's restitution drawn in :data:`BOUNCE_RESTITUTION`.

    The restitution comes from its own stream of the seed, so every other draw is the plant
    ``bench control`` runs on that seed.
    """
    lo, hi = BOUNCE_RESTITUTION
    u = float(np.random.default_rng([int(seed), 0xB0C3]).random())
    return replace(random_plant(seed), restitution=lo + u * (hi - lo))


def plant_rig(rig: RigConfig, plant) -> RigConfig:
    """``rig`` with the plant's real stepper limits: the heave the plant's plate can really make."""
    stepper = replace(rig.stepper, max_speed_steps_s=plant.max_speed(rig), max_accel_steps_s2=plant.max_accel(rig))
    return rig.replace(stepper=stepper)


def drive_recording(rig: RigConfig, records: list) -> Recording:
    """The columns :func:`fit_drive` reads, from a run's frame records: the targets sent and the
    positions the drive reported."""
    sent = [r for r in records if r.updated and r.steps is not None]
    told = [r.drive for r in records if r.drive is not None]
    return Recording(np.zeros(0), np.zeros((0, 2)), np.array([r.t_cmd for r in sent]),
                     np.array([r.steps for r in sent], np.int64), rig,
                     np.array([t for t, _ in told]), np.array([s for _, s in told], np.int64))


def identified_rig(rig: RigConfig, plant, seed: int) -> RigConfig:
    """``rig`` with the drive acceleration identified on ``plant`` written in (``rig`` itself where the
    recording does not pin it down: the drive then reaches what the file says, as far as it tells).

    The recording is :data:`IDENTIFY_S` of a 30 mm bounce with the Pixy2, the controller planning at
    the file's limits, whose strokes ask the drive for all it has.
    """
    records: list = []
    run_sim(rig, "bounce", {"apex_mm": STEADY_APEX_M * 1000.0}, duration=IDENTIFY_S, seed=seed, camera="pixy2",
            plant=plant, start_z=STEADY_APEX_M, status=records.append)
    _, accel, _, _ = fit_drive(drive_recording(rig, records))
    if not accel.determined:
        return rig
    return rig.replace(stepper=replace(rig.stepper, drive_accel_steps_s2=round(float(accel.value))))


def max_steady_apex(rig: RigConfig, restitution: float, limits=None, top: float = 1.0) -> float:
    """The highest apex (m) of a steady bounce ``rig``'s heave allows for ``restitution`` (0: none).

    The acceleration bound does not depend on the apex, the speed and stroke bounds grow with
    it, and the acceleration left at the impact's plate speed falls with it: the feasible apexes
    are an interval from 0, found by bisection on :func:`bounce_feasibility` (to 0.01 mm).
    """
    limits = limits if limits is not None else heave_limits(rig)

    def reaches(apex: float) -> bool:
        return bounce_feasibility(rig, restitution, apex, limits).reaches

    low, high = 1e-5, top
    if not reaches(low):
        return 0.0
    if reaches(high):
        return high
    while high - low > 1e-5:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if reaches(mid) else (low, mid)
    return low


def plant_bounds(rig: RigConfig, plant, apex: float) -> dict:
    """The asked plate acceleration over what the plant's steppers give, and the asked apex over the
    highest they allow (each <= 1 where the physics admits the case)."""
    real = plant_rig(rig, plant)
    limits = heave_limits(real)
    feas = bounce_feasibility(real, plant.restitution, apex, limits)
    top = max_steady_apex(real, plant.restitution, limits)
    return {"accel_over_limit": 1.0 / feas.accel_ratio if feas.accel_ratio > 0 else math.inf,
            "apex_over_max": apex / top if top > 0 else math.inf, "max_apex_mm": top * 1000.0,
            "feasible": feas.reaches, "drive_accel": limits.max_accel, "bound_accel": feas.need_accel,
            "drive_over_bound": feas.accel_ratio}


# ---------------------------------------------------------------- the figures of one run
@dataclass
class Sample:
    """The simulator's truth at one control frame."""

    t: float
    z: float  # the ball's lowest point above the plate (m)
    x: float
    y: float
    impacts: int
    lost: bool


@dataclass
class Hop:
    """One flight between impacts: its apex and where and when it landed."""

    apex: float
    t_land: float
    x_land: float
    y_land: float


def hops_of(samples: list[Sample]) -> list[Hop]:
    """Every completed flight of a run, the drop included (its first)."""
    hops, top, last = [], 0.0, None
    for s in samples:
        if last is None:
            last = s.impacts
        if s.impacts > last:
            hops.append(Hop(top, s.t, s.x, s.y))
            top, last = 0.0, s.impacts
        top = max(top, s.z)
    return hops


def time_to_rest(samples: list[Sample], since: float, rest: float = REST_HOP_M) -> float | None:
    """Seconds from ``since`` to the last frame the ball was above ``rest`` (None: it never rests
    before the run ends, or was lost)."""
    if not samples or samples[-1].lost:
        return None
    after = [s for s in samples if s.t >= since]
    if not after:
        return None
    high = [s.t for s in after if s.z > rest]
    if not high:
        return 0.0
    if high[-1] >= after[-1].t:
        return None
    return high[-1] - since


def follow_lag(times, commanded, actual, longest: float = 0.1, step: float = 0.0005) -> float | None:
    """How late (s) the plate's height follows its commanded height: the shift of the command
    (held between frames, as the motors get it) that fits the plate's truth best, least squares.

    Why: the stepper drive moves to each target and stops there, behind the link's delay; how far
    the plate trails a moving command is what a bounce planner must lead it by. None for a
    command that never moved, or a best fit at ``longest`` (no lag within the range fits).
    """
    t, cmd, got = (np.asarray(v, dtype=float) for v in (times, commanded, actual))
    if len(t) < 3 or np.ptp(cmd) <= 0.0:
        return None
    cmd, got = cmd - cmd.mean(), got - got.mean()
    shifts = np.arange(0.0, longest + 0.5 * step, step)
    err = [np.mean((got - cmd[np.clip(np.searchsorted(t, t - d, side="right") - 1, 0, None)]) ** 2)
           for d in shifts]
    best = int(np.argmin(err))
    return None if best == len(shifts) - 1 else float(shifts[best])


def _rms(values: Iterable[float]) -> float | None:
    v = list(values)
    return math.sqrt(sum(d * d for d in v) / len(v)) if v else None


def hop_figures(hops: list[Hop], apex: float, reference: Callable[[float], tuple[float, float]]) -> dict:
    """Apex RMS error (mm), fraction within 10 % of ``apex`` and landing RMS (mm) from ``reference(t)``
    over the hops after the drop."""
    bounced = hops[1:]
    if not bounced:
        return {"hops": 0, "apex_rms_mm": None, "within": None, "landing_rms_mm": None}
    err = [h.apex - apex for h in bounced]
    miss = [math.hypot(h.x_land - reference(h.t_land)[0], h.y_land - reference(h.t_land)[1]) for h in bounced]
    return {"hops": len(bounced), "apex_rms_mm": 1000.0 * _rms(err),
            "within": sum(abs(d) <= WITHIN_FRACTION * apex for d in err) / len(err),
            "landing_rms_mm": 1000.0 * _rms(miss)}


# ---------------------------------------------------------------- the jobs
@dataclass(frozen=True)
class BounceJob:
    """One run: a case on one held-out plant (picklable, so any executor can run it)."""

    rig: RigConfig
    case: str
    seed: int
    camera: str
    duration: float
    controller: str = "bounce"
    oracle: bool = False  # the simulator's truth in place of the estimate
    drive_rig: RigConfig | None = None  # ``rig`` with the plant's drive identified (None: identified in the job)


def case_refusal(rig: RigConfig, controller: str, case: str) -> str | None:
    """Why ``case`` cannot run with ``controller`` on ``rig`` (None: it can). Every case is a bounce
    task the bounce controllers read from the reference (a ``seq:`` trajectory for launch and catch);
    a launch the rig's heave cannot give is refused with its bound, as ``balance`` refuses it."""
    if get_controller(controller).task != "bounce":
        return f"not available: {controller} is not a bounce controller"
    if case == "launch":
        try:
            require_launch(rig, LAUNCH_APEX_M)
        except ConfigError as exc:
            return f"out of reach: {exc}"
    return None


def _case_setup(case: str, rig: RigConfig) -> tuple[dict, float, tuple[float, float], object, float]:
    """(params, start height m, start xy m, trajectory, asked apex m) of a case."""
    if case == "steady":
        return {"apex_mm": STEADY_APEX_M * 1000.0}, STEADY_APEX_M, (0.0, 0.0), None, STEADY_APEX_M
    if case == "circle":
        circle = Circle(CIRCLE_RADIUS_M, CIRCLE_PERIOD_S, spec=f"circle:{CIRCLE_RADIUS_M * 1000:g}:{CIRCLE_PERIOD_S:g}")
        return ({"apex_mm": STEADY_APEX_M * 1000.0}, STEADY_APEX_M, (CIRCLE_RADIUS_M, 0.0), circle, STEADY_APEX_M)
    if case == "launch":
        toss = parse_trajectory(f"seq:launch:{LAUNCH_APEX_M * 1000:g}+catch:3", rig)
        return {}, 0.0, (0.0, 0.0), toss, LAUNCH_APEX_M
    if case == "catch":
        catch = parse_trajectory(f"seq:bounce:{CATCH_FROM_M * 1000:g}:{CATCH_AT_S:g}+catch:3", rig)
        return {"apex_mm": CATCH_FROM_M * 1000.0}, CATCH_FROM_M, (0.0, 0.0), catch, CATCH_FROM_M
    raise BallplateError(f"unknown bounce case '{case}' (known: {', '.join(CASES)})")


def run_job(job: BounceJob) -> dict:
    """One case on one plant, its drive identified first: its figures and its bounds."""
    plant = bounce_plant(job.seed)
    rig = job.drive_rig if job.drive_rig is not None else identified_rig(job.rig, plant, job.seed)
    drive = measured_drive(rig)
    params, start_z, start_xy, trajectory, apex = _case_setup(job.case, job.rig)
    sims, samples, heave = [], [], []
    home = job.rig.geometry.home_height

    def status(rec) -> None:
        s = sims[0].state
        samples.append(Sample(sims[0].t, s.z, s.x, s.y, s.impacts, s.lost))
        heave.append((sims[0].t, home if rec.tilt is None else rec.tilt.height(home), s.height))

    result = run_sim(rig, job.controller, params, duration=job.duration, start_xy=start_xy, seed=job.seed,
                     trajectory=trajectory, camera=job.camera, plant=plant, start_z=start_z,
                     on_sim=sims.append, status=status, oracle=job.oracle)
    lost = bool(samples and samples[-1].lost) or (result.stop is not None and "lost" in str(result.stop).lower())
    if trajectory is None:
        def reference(t):
            return (0.0, 0.0)
    else:
        def reference(t):
            r = trajectory.reference(t)
            return (r.x, r.y)
    hops = hops_of(samples)
    out = {"seed": job.seed, "case": job.case, "restitution": plant.restitution, "lost": lost,
           **hop_figures(hops, apex, reference), **plant_bounds(job.rig, plant, apex),
           "identified_accel": None if drive is None else drive.max_accel}
    if job.case == "launch":  # the toss from rest is the first flight: it is the figure
        out["first_apex_error_mm"] = 1000.0 * (hops[0].apex - apex) if hops else None
    if job.case == "catch":
        out["rest_s"] = None if lost else time_to_rest(samples, CATCH_AT_S)
    bounced = job.duration
    if job.case in ("steady", "circle"):
        # a bounce that decayed to rolling is balanced, so not lost: say when it stopped (None: it
        # was still bouncing at the run's end, or lost)
        out["decayed_s"] = None if lost else time_to_rest(samples, 0.0)
        bounced = out["decayed_s"] if out["decayed_s"] is not None else bounced
    if job.case == "catch":
        bounced = CATCH_AT_S
    # the lag while the plate strokes for a bounce (not the balance after it, nor the catch)
    lag = follow_lag(*zip(*[h for h in heave if h[0] <= bounced])) if heave else None
    out["plate_lag_ms"] = None if lag is None else 1000.0 * lag
    return out


def identify_job(rig_seed: tuple[RigConfig, int]) -> RigConfig:
    """:func:`identified_rig` of one (rig, held-out seed) (picklable, for an executor)."""
    rig, seed = rig_seed
    return identified_rig(rig, bounce_plant(seed), seed)


def run_jobs(jobs: list[BounceJob], progress: bool = False, executor=None) -> list[dict]:
    """Every job's figures, in order: the one place the sweep runs, in this process or through
    ``executor`` (a :class:`ballplate.evaluation.executor.SweepExecutor`: local processes or a cluster).
    Each plant's drive is identified once, for every case that runs on it."""
    todo = {(id(j.rig), j.seed): (j.rig, j.seed) for j in jobs if j.drive_rig is None}  # a rig file holds dicts
    drives = dict(zip(todo, _mapped(identify_job, list(todo.values()), progress, executor, "bench bounce: the drives")))
    jobs = [j if j.drive_rig is not None else replace(j, drive_rig=drives[(id(j.rig), j.seed)]) for j in jobs]
    return _mapped(run_job, jobs, progress, executor, "bench bounce")


def _mapped(fn, items: list, progress: bool, executor, desc: str) -> list:
    if executor is not None:
        return executor.map(fn, items, progress=progress, desc=desc)
    from tqdm import tqdm

    return list(tqdm(map(fn, items), total=len(items), desc=desc, leave=False, disable=not progress))


# ---------------------------------------------------------------- the benchmark
@dataclass
class CaseResult:
    """One case over every plant, or why it did not run."""

    case: str
    runs: list = field(default_factory=list)
    available: bool = True
    why: str = ""

    def values(self, key: str) -> list:
        return [r[key] for r in self.runs if r.get(key) is not None]


@dataclass
class BounceBench:
    """The bounce benchmark of one rig and camera."""

    rig: RigConfig
    camera: str
    plants: int
    seeds: tuple[int, int]
    quick: bool
    cases: list
    controller: str = "bounce"
    truth: bool = False  # the controller was fed the simulator's true state


def check_can_bounce(rig: RigConfig) -> None:
    """Refuse (one line) a rig whose heave cannot hold the steady case for the lowest drawn restitution."""
    feas = bounce_feasibility(rig, BOUNCE_RESTITUTION[0], STEADY_APEX_M)
    if not feas.reaches:
        try:
            feas.require()
        except BallplateError as exc:
            raise BallplateError(f"rig {rig.name} cannot bounce: {exc} (try --rig bounce)") from None


def bench_bounce(rig: RigConfig, camera: str = "pixy2", plants: int = DEFAULT_PLANTS, quick: bool = False,
                 progress: bool = False, controller: str = "bounce", cases: tuple[str, ...] = CASES,
                 executor=None, truth: bool = False) -> BounceBench:
    """Every case of ``cases`` on ``plants`` held-out plants (seeds from the start of ``HELD_OUT_SEEDS``);
    with ``truth`` the controller is fed the simulator's true state in place of the estimate."""
    if camera not in SIM_CAMERAS:
        raise BallplateError(f"--camera: unknown camera '{camera}' (known: {', '.join(SIM_CAMERAS)})")
    if not 1 <= plants <= len(HELD_OUT_SEEDS):
        raise BallplateError(f"--plants: 1..{len(HELD_OUT_SEEDS)}, got {plants}")
    check_can_bounce(rig)
    seeds = list(HELD_OUT_SEEDS[:plants])
    results = {c: CaseResult(c) for c in cases}
    jobs = []
    for case in cases:
        refusal = case_refusal(rig, controller, case)
        if refusal is not None:
            results[case].available = False
            results[case].why = refusal
            continue
        duration = DURATIONS_S[case][1 if quick else 0]
        jobs += [BounceJob(rig, case, seed, camera, duration, controller, truth) for seed in seeds]
    for figures in run_jobs(jobs, progress, executor):
        results[figures["case"]].runs.append(figures)
    return BounceBench(rig, camera, plants, (seeds[0], seeds[-1]), quick, [results[c] for c in cases], controller,
                       truth)
