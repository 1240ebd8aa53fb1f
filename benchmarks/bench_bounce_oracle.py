"""The steady bounce with the simulator's true state fed to the controller: does the planner itself hold it?

Why: on held-out plants the bounce decays; fed the truth in place of the estimate
(:class:`ballplate.evaluation.truth_estimator.TruthEstimator`), a controller that still lets it
decay falls short on its own. Per plant it prints the figures ``bench bounce`` reports for the
steady case (apex RMS over the hops after the drop, hops, when the bounce decayed) and, at every
impact, what the plate did against what the impact law needed: the plate's world speed at the
impact (the simulator's truth, sampled every millisecond) beside ``V = (u - e v_in) / (1 + e)``
(``u`` the take-off speed of the asked apex, ``e`` the plant's restitution, ``v_in`` the ball's
true fall speed), and the plate's acceleration there (below 0: braking, where an apex error shrinks).

    python benchmarks/bench_bounce_oracle.py                       # bounce, 6 plants, 10 s, the truth
    python benchmarks/bench_bounce_oracle.py --bounds --plants 20          # the drive's bounds on paper first
    python benchmarks/bench_bounce_oracle.py --estimate            # the same runs through the Pixy2 estimate
    python benchmarks/bench_bounce_oracle.py --hops --plants 1     # every impact of the first plant
    python benchmarks/bench_bounce_oracle.py --no-backlash         # the plants' gear backlash taken out
    python benchmarks/bench_bounce_oracle.py --seeds 10003,10004 --hops   # chosen held-out plants
    python benchmarks/bench_bounce_oracle.py --plant-accel         # the planner told each plant's true drive (a diagnosis)
    python benchmarks/bench_bounce_oracle.py --identify            # each plant's drive identified first, as bench bounce does
    python benchmarks/bench_bounce_oracle.py --estimate --beliefs --seeds 10000   # per impact the estimate against the truth
    python benchmarks/bench_bounce_oracle.py --estimate --true-heights 5   # the estimator fed the true heights + 5 mm white noise
    python benchmarks/bench_bounce_oracle.py --estimate --fit-bound --seeds 10000   # the rate a hop's sightings allow
    python benchmarks/bench_bounce_oracle.py --estimate --impact-fit --plants 20    # each impact re-timed from its sightings

With ``--hops`` each impact also shows what the planner had planned for it: the planned impact is
where the commanded heave, shifted forward by the planner's lead, crosses the home height rising
(its profile is at home, rising at the planned speed, when the ball comes down to it), the planned
speed the command's slope there; beside them the true impact's time and the plate's true speed.

With ``--beliefs`` each impact shows what the state handed to the controller said about it against
the simulator's truth, all relative to the plate as the state is: the impact time predicted from the
last state a planner's lead (``lead_s`` + ``late_s``) or more before the impact (the ballistic fall
from its height and rate, :func:`ballplate.control.controllers.bounce.time_to_fall`), the fall speed
it implies, the rate on the first state after the impact (the rebound) and the highest height of
the hop before; beside each, the truth at the same moments. A state is taken at the time it is for:
the frame's capture plus the estimator's horizon (the rig file's latency; the truth: when the
command is sent). Then the plate at the true impact, mm over home and mm/s: as commanded (the heave
last sent, held; what the 3D estimator takes the plate to be) and the truth; and the error of every
state in flight against the truth at its time (height and rate over the plate).

With ``--fit-bound`` every state in flight is also set beside what the hop's own sightings allow: the
least-squares parabola of known g through the sightings since the true impact that began the hop,
anchored at the plate there (its time and height taken from the simulator), its rate carried to the
state's time, and the impact it predicts a planner's lead before; beside it the same fit unanchored (two
unknowns), the estimate's rate with its plate's speed added back (the world rate), and the sightings'
own height error against the truth at their capture.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import statistics
import sys
from dataclasses import replace
from unittest import mock

import numpy as np

import ballplate.evaluation.simulate as simulate
from ballplate.control.estimator_3d import Kalman3DEstimator, plate_surface_z
from ballplate.control.hop_fit import plate_at
from ballplate.control.vertical import VerticalEstimator
from ballplate.core.config import G, load_rig
from ballplate.control.controllers.bounce import time_to_fall
from ballplate.control.heave_bounds import heave_limits
from ballplate.control.registry import get_controller
from ballplate.evaluation.bounce_bench import (STEADY_APEX_M, Sample, bounce_plant, hop_figures, hops_of,
                                                identified_rig, plant_rig, time_to_rest)
from ballplate.evaluation.simulate import run_sim
from ballplate.sim.plant import HELD_OUT_SEEDS, TUNING_SEEDS

SAMPLE_S = 0.001  # the plate's truth is sampled this often


def _sampler(trace: list):
    """An ``on_sim`` callback that records (t, plate height, plate speed, ball height over the plate,
    its rate) every SAMPLE_S of sim time."""
    def start(sim) -> None:
        def tick(s) -> None:
            st = s.state
            trace.append((s.t, st.height, st.height_rate, st.z, st.vz))
            s.at(s.t + SAMPLE_S, tick)

        sim.at(0.0, tick)
    return start


def impact_rows(sim, trace: list, apex: float, e: float) -> list[dict]:
    """Per impact after the drop's: the plate's speed and acceleration there and the speed the law needed."""
    u = math.sqrt(2.0 * G * apex)
    rows, k = [], 0
    for imp in sim.impacts[1:]:
        while k + 1 < len(trace) and trace[k][0] < imp.t:
            k += 1
        if k == 0 or k + 1 >= len(trace):
            continue
        speed = trace[k][2]
        accel = (trace[k + 1][2] - trace[k - 1][2]) / (trace[k + 1][0] - trace[k - 1][0])
        v_in = imp.approach - speed  # the ball's world fall speed: the closing speed less the plate's
        rows.append({"t": imp.t, "plate_speed": speed, "need": (u - e * v_in) / (1.0 + e), "accel": accel,
                     "v_in": v_in, "rolls": imp.rolls})
    return rows


def planned_impacts(commands: list, home: float, lead: float) -> list[tuple[float, float]]:
    """(time s, plate speed m/s) of every impact the planner planned: the commanded heave (held
    between frames) shifted ``lead`` later, crossing ``home`` rising, and its slope there."""
    out = []
    for (t0, h0), (t1, h1) in zip(commands, commands[1:]):
        if h0 < home <= h1 and t1 > t0:
            slope = (h1 - h0) / (t1 - t0)
            out.append((t0 + (home - h0) / slope + lead, slope))
    return out


def with_plans(rows: list[dict], plans: list[tuple[float, float]]) -> list[dict]:
    """Each impact row with the planned impact nearest it: its time offset (true - planned) and speed."""
    for r in rows:
        if not plans:
            r["planned_speed"] = r["late"] = math.nan
            continue
        tp, vp = min(plans, key=lambda p: abs(p[0] - r["t"]))
        r["planned_speed"], r["late"] = vp, r["t"] - tp
    return rows


def _truth_at(trace: list, t: float) -> tuple:
    """The sampled truth nearest ``t`` (the trace is in time order, SAMPLE_S apart)."""
    k = min(max(int(round((t - trace[0][0]) / SAMPLE_S)), 0), len(trace) - 1)
    return trace[k]


def commanded_plate(home: float, sent: list, times: list[float]) -> list[tuple[float, float]]:
    """(height over home m, rate m/s) of the commanded heave at each of ``times`` (in order): the
    heave last sent, held, and its slope over the last two; ``sent`` is (send time, height) per command."""
    out, k = [], 0
    for t in times:
        while k < len(sent) and sent[k][0] <= t:
            k += 1
        held = sent[k - 1][1] if k else home
        rate = (held - sent[k - 2][1]) / (sent[k - 1][0] - sent[k - 2][0]) if k >= 2 else 0.0
        out.append((held - home, rate))
    return out


def flight_errors(trace: list, beliefs: list) -> list[tuple[float, float]]:
    """(height error m, rate error m/s) over the plate of every state in flight against the truth
    at its time, where the true ball is in the air too (``beliefs``: (time, BallState))."""
    out = []
    for t, s in beliefs:
        if s is None or not s.valid or s.mode != "flight":
            continue
        true = _truth_at(trace, t)
        if true[3] > 0.0:
            out.append((s.z - true[3], s.vz - true[4]))
    return out


def belief_rows(sim, trace: list, beliefs: list, lead: float) -> list[dict]:
    """Per impact after the drop's: the state's predicted impact time, fall speed, rebound and the
    hop's apex before it, each beside the truth (``beliefs``: (the time the state is for, BallState) per frame)."""
    rows, prev = [], sim.impacts[0].t if sim.impacts else 0.0
    for imp in sim.impacts[1:]:
        before = [(t, s) for t, s in beliefs if t <= imp.t - lead and s is not None and s.valid]
        after = [(t, s) for t, s in beliefs if t > imp.t and s is not None and s.valid]
        hop = [s.z for t, s in beliefs if prev < t <= imp.t and s is not None and s.valid]
        true_top = max((x[3] for x in trace if prev < x[0] <= imp.t), default=math.nan)
        row = {"t": imp.t, "rolls": imp.rolls, "true_v_in": imp.approach, "true_rebound": imp.rebound,
               "apex": max(hop, default=math.nan), "true_apex": true_top, "late": math.nan, "v_in": math.nan,
               "rebound": math.nan, "rebound_true_then": math.nan}
        if before and before[-1][1].mode == "flight":
            t, s = before[-1]
            row["late"] = t + time_to_fall(s.z, s.vz) - imp.t
            row["v_in"] = math.sqrt(s.vz * s.vz + 2.0 * G * max(s.z, 0.0))
        if after:
            t, s = after[0]
            row["rebound"], row["rebound_true_then"] = s.vz, _truth_at(trace, t)[4]
        rows.append(row)
        prev = imp.t
    return rows


class TrueHeights(Kalman3DEstimator):
    """The 3D estimator fed the simulator's true height at each capture, plus white noise of ``sigma``
    (m), in place of the camera's: what the estimate makes of heights whose error is white and
    independent frame to frame, not quantised as a Pixy2 block's size is (a diagnosis, no rig has it).
    The height is given over the pose the loop hands it at the frame's measured position, as the
    camera's height stage gives it; every frame with a sighting takes it, the first one's too."""

    def __init__(self, planar, rig, trace: list, sigma: float, seed: int, **options):
        super().__init__(planar, rig, **options)
        self.trace, self.sigma = trace, float(sigma)
        self.rng = np.random.default_rng([seed, 0x4E16])

    def update(self, t, meas, tilt, height=None, pose=None):
        if height is not None and self.trace and meas is not None:
            true = _truth_at(self.trace, t)  # (t, plate height, its rate, ball over the plate, its rate)
            over = true[1] + true[3] - plate_surface_z(pose if pose is not None else self.home, *meas)
            height = over + self.radius + self.sigma * self.rng.standard_normal()
        return super().update(t, meas, tilt, height=height, pose=pose)


@contextlib.contextmanager
def true_heights(trace: list, sigma: float | None, seed: int):
    """Within it ``run_sim`` builds :class:`TrueHeights` where it would build the 3D estimator (``sigma``
    None: left as it is)."""
    if sigma is None:
        yield
        return

    def build(estimator, rig, **options):
        return TrueHeights(estimator, rig, trace, sigma, seed, **options)

    with mock.patch.object(simulate, "with_height", build):
        yield


@contextlib.contextmanager
def fitted_impacts(on: bool):
    """Within it (``on``) the 3D estimator ``run_sim`` builds re-times each impact from its sightings
    (``Kalman3DEstimator(impact_fit=True)``), over whatever builds it (:func:`true_heights` too)."""
    if not on:
        yield
        return
    build = simulate.with_height

    def with_fit(estimator, rig, **options):
        return build(estimator, rig, impact_fit=True, **options)

    with mock.patch.object(simulate, "with_height", with_fit):
        yield


@contextlib.contextmanager
def tapped_sightings(seen: list, learnt: list | None = None):
    """Within it every height sighting the vertical channel takes is appended to ``seen`` as
    (capture time, ball z, plate z, plate vz), world m (the plate the channel puts under the ball),
    and its restitution after each to ``learnt``."""
    update = VerticalEstimator.update

    def tap(self, t, height, plate_z, plate_vz, *rest, **kw):
        if height is not None:
            seen.append((t, plate_z + height, plate_z, plate_vz))
        out = update(self, t, height, plate_z, plate_vz, *rest, **kw)
        if learnt is not None:
            learnt.append(self.restitution)
        return out

    with mock.patch.object(VerticalEstimator, "update", tap):
        yield


def anchored_fit(seen: list, t_i: float, z_i: float, t_c: float, t_s: float) -> tuple[float, float] | None:
    """(world height, world rate) at ``t_s`` of the parabola of known g leaving (``t_i``, ``z_i``), its speed
    least squares over the sightings in (t_i, t_c]; None without one."""
    num = den = 0.0
    for t, z, _, _ in seen:
        if t_i < t <= t_c:
            d = t - t_i
            num += d * (z - z_i + 0.5 * G * d * d)
            den += d * d
    if den <= 0.0:
        return None
    d = t_s - t_i
    return z_i + num / den * d - 0.5 * G * d * d, num / den - G * d


def free_rate(seen: list, t_i: float, t_c: float, t_s: float) -> float | None:
    """World rate at ``t_s`` of the parabola of known g through the sightings in (t_i, t_c], its height and
    speed both least squares; None with fewer than two."""
    pts = [(t, z + 0.5 * G * (t - t_c) ** 2) for t, z, _, _ in seen if t_i < t <= t_c]
    if len(pts) < 2:
        return None
    tm = sum(t for t, _ in pts) / len(pts)
    ym = sum(y for _, y in pts) / len(pts)
    den = sum((t - tm) ** 2 for t, _ in pts)
    if den <= 0.0:
        return None
    b = sum((t - tm) * (y - ym) for t, y in pts) / den  # the speed at t_c
    return b - G * (t_s - t_c)


def _anchor(trace: list, seen: list, t_i: float) -> float:
    """The channel's plate height at ``t_i``: at the nearest sighting, moved as the true plate moved since."""
    near = min(seen, key=lambda x: abs(x[0] - t_i))
    return near[2] + (_truth_at(trace, t_i)[1] - _truth_at(trace, near[0])[1])


def fit_bound_rows(sim, trace: list, seen: list, beliefs: list, horizon: float, lead: float) -> dict:
    """Per state in flight: (the estimate's, the anchored fit's, the free fit's) rate error over the plate
    (m/s), each against the truth at the state's time; per impact the time each of the first two predicts
    for it from the last state a planner's ``lead`` before it, less the true one; the sightings' height
    errors (m)."""
    impacts = [imp for imp in sim.impacts if not imp.rolls]
    rows, timing = [], []
    for t_s, s in beliefs:
        if s is None or not s.valid or s.mode != "flight":
            continue
        true = _truth_at(trace, t_s)
        t_c = t_s - horizon
        began = [imp for imp in impacts if imp.t <= t_c]
        if true[3] <= 0.0 or not began:
            continue
        t_i = began[-1].t
        plate_z, plate_vz = min(seen, key=lambda x: abs(x[0] - t_c))[2:]
        anchored = anchored_fit(seen, t_i, _anchor(trace, seen, t_i), t_c, t_s)
        free = free_rate(seen, t_i, t_c, t_s)
        rows.append((s.vz - true[4], None if anchored is None else anchored[1] - plate_vz - true[4],
                     None if free is None else free - plate_vz - true[4], s.vz + plate_vz - true[4] - true[2],
                     t_s - t_i))
        ahead = [imp for imp in impacts if imp.t > t_s + lead]
        if anchored is not None and ahead:
            nxt = ahead[0].t
            timing.append((nxt, t_s + time_to_fall(s.z, s.vz) - nxt,
                           t_s + time_to_fall(anchored[0] - plate_z - plate_vz * horizon, anchored[1] - plate_vz) - nxt))
    last = {}
    for nxt, est, fit in timing:  # the last state a lead before each impact
        last[nxt] = (est, fit)
    errors = [z - pz - _truth_at(trace, t)[3] for t, z, pz, _ in seen if _truth_at(trace, t)[3] > 0.001]
    plate = [plate_at(seen, imp.t)[1] - _truth_at(trace, imp.t)[2] for imp in impacts
             if seen[0][0] < imp.t < seen[-1][0]]
    return {"rows": rows, "timing": list(last.values()), "height_errors": errors, "plate_speed": plate}


def report_fit_bound(r: dict) -> None:
    """The estimate's rate in flight against what the hop's sightings allow, medians of |error|."""
    rows, he = r["fit_bound"]["rows"], r["fit_bound"]["height_errors"]
    print(f"    restitution the vertical channel learnt by the run's end {r['learnt_e']:.3f} (the plant's {r['e']:.3f})")
    both = [(abs(a), abs(b)) for a, b, *_ in rows if b is not None]
    free = [(abs(a), abs(c)) for a, _, c, *_ in rows if c is not None]
    est, anch = _median(a for a, _ in both), _median(b for _, b in both)
    print(f"    sightings in flight - truth: {1000 * _median(he):+.2f} mm median, RMS "
          f"{1000 * math.sqrt(sum(e * e for e in he) / max(len(he), 1)):.2f} mm over {len(he)}")
    print(f"    rate in flight, median |error|: estimate {1000 * est:.0f} mm/s, anchored fit {1000 * anch:.0f} "
          f"over {len(both)} states (ratio {est / anch:.2f}); free fit {1000 * _median(c for _, c in free):.0f} "
          f"(the estimate {1000 * _median(a for a, _ in free):.0f}) over {len(free)}")
    signed = [(a, b) for a, b, *_ in rows if b is not None]
    print(f"    rate in flight, median error: estimate {1000 * _median(a for a, _ in signed):+.0f} mm/s, "
          f"anchored fit {1000 * _median(b for _, b in signed):+.0f}; the estimate's world rate (its plate's speed "
          f"added back) {1000 * _median(w[3] for w in rows):+.0f} (|.| {1000 * _median(abs(w[3]) for w in rows):.0f})")
    plate = r["fit_bound"]["plate_speed"]
    print(f"    the plate's speed the channel takes at the true impacts (its commanded poses between sightings) - "
          f"the true: median {1000 * _median(plate):+.0f} mm/s (|.| {1000 * _median(abs(p) for p in plate):.0f}) "
          f"over {len(plate)}")
    timing = r["fit_bound"]["timing"]
    est, fit = _median(abs(a) for a, _ in timing), _median(abs(b) for _, b in timing)
    print(f"    impact predicted a lead before it, median |error|: estimate {1000 * est:.1f} ms, anchored fit "
          f"{1000 * fit:.1f} ms over {len(timing)} impacts (ratio {est / fit:.2f})")


@contextlib.contextmanager
def kept_estimators(built: list):
    """Within it each estimator ``run_sim`` builds is appended to ``built`` (the state each frame hands
    out is for its capture plus that estimator's ``latency_s``, extra latency included)."""
    make = simulate.make_estimator

    def keep(*args, **kw):
        built.append(make(*args, **kw))
        return built[-1]

    with mock.patch.object(simulate, "make_estimator", keep):
        yield


def state_time(t: float, estimator) -> float:
    """The time a state the estimator handed out on the frame captured at ``t`` is for: ``t`` plus its
    horizon (none: the frame's own)."""
    return t + (estimator.latency_s or 0.0)


def planner_lead(controller: str, params: dict) -> float:
    """The planner's lead (s): its ``lead_s`` + ``late_s``, as set or by default."""
    defaults = {p.name: p.default for p in get_controller(controller).params}
    return params.get("lead_s", defaults.get("lead_s", 0.0)) + params.get("late_s", defaults.get("late_s", 0.0))


def with_plates(believed: list[dict], home: float, sent: list, trace: list) -> list[dict]:
    """Each impact row with the plate there: (commanded height over home, its rate, the true two)."""
    for b, plate in zip(believed, commanded_plate(home, sent, [b["t"] for b in believed])):
        true = _truth_at(trace, b["t"])
        b["plate"] = (*plate, true[1] - home, true[2])
    return believed


def oracle_run(rig, seed: int, controller: str, duration: float, truth: bool, camera: str,
               params: dict | None = None, backlash: bool = True, plant_accel: bool = False,
               identify: bool = False, beliefs: bool = False, heights: float | None = None,
               fit_bound: bool = False, impact_fit: bool = False) -> dict:
    """One steady 30 mm run on held-out plant ``seed``: bench bounce's figures and the impact rows
    (``backlash`` False: the plant's gear backlash taken out, everything else as drawn; ``plant_accel``:
    the planner's ``max_plate_accel`` set to the plant's true heave acceleration, a diagnosis; ``identify``:
    the plant's drive identified first and written into the rig file, as ``bench bounce`` does; ``heights``:
    the estimator fed the true heights with that white noise, m, :class:`TrueHeights`)."""
    plant = bounce_plant(seed)
    if not backlash:
        plant = replace(plant, backlash_steps=(0.0, 0.0, 0.0))
    accel = heave_limits(plant_rig(rig, plant)).max_accel
    if identify:
        rig = identified_rig(rig, plant, seed)
    params = {**(params or {}), **({"max_plate_accel": accel} if plant_accel else {})}
    sims, samples, trace, commands, states, sent, built, seen, learnt = [], [], [], [], [], [], [], [], []
    home = rig.geometry.home_height
    sampler = _sampler(trace)

    def on_sim(sim) -> None:
        sims.append(sim)
        sampler(sim)

    def status(rec) -> None:
        s = sims[0].state
        samples.append(Sample(sims[0].t, s.z, s.x, s.y, s.impacts, s.lost))
        commands.append((sims[0].t, home if rec.tilt is None else rec.tilt.height(home)))
        # the state is the ball at the frame's capture + the estimator's horizon (the truth: now)
        states.append((sims[0].t if truth else state_time(rec.t, built[0]), rec.est))
        if rec.updated and rec.tilt is not None:
            sent.append((rec.t_cmd, rec.tilt.height(home)))

    # only --fit-bound reads the sightings and what was learnt from them
    tapped = tapped_sightings(seen, learnt) if fit_bound else contextlib.nullcontext()
    with true_heights(trace, heights, seed), fitted_impacts(impact_fit), kept_estimators(built), tapped:
        run_sim(rig, controller, {"apex_mm": STEADY_APEX_M * 1000.0, **params}, duration=duration,
                start_xy=(0.0, 0.0), seed=seed, camera=camera, plant=plant, start_z=STEADY_APEX_M, on_sim=on_sim,
                status=status, oracle=truth)
    lost = bool(samples and samples[-1].lost)
    fig = hop_figures(hops_of(samples), STEADY_APEX_M, lambda t: (0.0, 0.0))
    lead = planner_lead(controller, params)
    rows = with_plans(impact_rows(sims[0], trace, STEADY_APEX_M, plant.restitution),
                      planned_impacts(commands, home, lead))
    believed = with_plates(belief_rows(sims[0], trace, states, lead) if beliefs else [], home, sent, trace)
    return {"seed": seed, "e": plant.restitution, "accel": accel, "lost": lost,
            "decayed_s": None if lost else time_to_rest(samples, 0.0), **fig, "impacts": rows,
            "beliefs": believed, "flight_errors": flight_errors(trace, states) if beliefs else [],
            "fit_bound": fit_bound_rows(sims[0], trace, seen, states, built[0].latency_s or 0.0, lead)
            if fit_bound and built and seen else None, "learnt_e": learnt[-1] if learnt else None}


def _median(values) -> float:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return statistics.median(v) if v else math.nan


def report(r: dict, hops: bool) -> None:
    rows = [x for x in r["impacts"] if not x["rolls"]]
    held = "held" if r["decayed_s"] is None and not r["lost"] else ("lost" if r["lost"] else f"decayed {r['decayed_s']:.1f} s")
    apex = "-" if r["apex_rms_mm"] is None else f"{r['apex_rms_mm']:.2f}"
    print(f"seed {r['seed']}  e {r['e']:.3f}  heave accel {r['accel']:.2f}  hops {r['hops']:3d}  apex RMS {apex:>6} mm  "
          f"{held:14s}  plate speed at impact {1000 * _median(x['plate_speed'] for x in rows):6.1f} mm/s "
          f"(needed {1000 * _median(x['need'] for x in rows):6.1f}), accel there {_median(x['accel'] for x in rows):5.2f} m/s^2")
    if hops:
        for x in r["impacts"]:
            print(f"    t {x['t']:7.3f}  v_in {x['v_in']:.3f}  plate {1000 * x['plate_speed']:7.1f} mm/s "
                  f"(planned {1000 * x['planned_speed']:6.1f}, needed {1000 * x['need']:6.1f})  "
                  f"{1000 * x['late']:+6.1f} ms from the plan  accel {x['accel']:6.2f}{'  (rolls)' if x['rolls'] else ''}")


def report_beliefs(r: dict) -> None:
    """The state's belief at each impact against the truth, then the medians of the errors."""
    ms = lambda v: f"{1000 * v:+7.1f}" if math.isfinite(v) else "      -"
    for b in r["beliefs"]:
        print(f"    t {b['t']:7.3f}  predicted impact {ms(b['late'])} ms  fall {b['v_in']:.3f} (true {b['true_v_in']:.3f}) m/s"
              f"  rebound {b['rebound']:+.3f} (true then {b['rebound_true_then']:+.3f}, at it {b['true_rebound']:.3f})"
              f"  apex before {1000 * b['apex']:5.1f} (true {1000 * b['true_apex']:5.1f}) mm"
              f"{'  (rolls)' if b['rolls'] else ''}")
        cz, cv, tz, tv = (1000 * x for x in b["plate"])
        print(f"        plate at it: commanded {cz:+5.2f} mm {cv:+6.1f} mm/s, true {tz:+5.2f} mm {tv:+6.1f} mm/s")
    live = [b for b in r["beliefs"] if not b["rolls"]]
    print(f"    median |predicted impact - true| {1000 * _median(abs(b['late']) for b in live):.1f} ms, "
          f"|rebound - true| {1000 * _median(abs(b['rebound'] - b['rebound_true_then']) for b in live):.0f} mm/s, "
          f"|fall - true| {1000 * _median(abs(b['v_in'] - b['true_v_in']) for b in live):.0f} mm/s, "
          f"|apex - true| {1000 * _median(abs(b['apex'] - b['true_apex']) for b in live):.1f} mm over {len(live)} impacts")
    print(f"    median predicted impact - true {1000 * _median(b['late'] for b in live):+.1f} ms; plate at the impact, "
          f"commanded - true: median {1000 * _median(b['plate'][0] - b['plate'][2] for b in live):+.2f} mm "
          f"(|.| {1000 * _median(abs(b['plate'][0] - b['plate'][2]) for b in live):.2f}), "
          f"{1000 * _median(b['plate'][1] - b['plate'][3] for b in live):+.1f} mm/s")
    err = r["flight_errors"]
    print(f"    states in flight - truth at their time: height {1000 * _median(dz for dz, _ in err):+.2f} mm "
          f"(|.| {1000 * _median(abs(dz) for dz, _ in err):.2f}), rate {1000 * _median(dv for _, dv in err):+.0f} mm/s "
          f"(|.| {1000 * _median(abs(dv) for _, dv in err):.0f}) over {len(err)} states")


def paper_bounds(rig, apex: float = STEADY_APEX_M, margin: float = 0.006) -> list[str]:
    """What a steady hop asks of the drive, per restitution: the plate speed at the impact, the least
    acceleration of any profile (the triangle, 4 V / T) and that of one stroke from rest per hop
    (the impact ``margin`` into the stroke's braking half, up to a frame's wait before it leaves),
    4 V / (T - 2 margin - frame), with the stroke that takes."""
    u = math.sqrt(2.0 * G * apex)
    period, frame = 2.0 * u / G, rig.control_period
    out = [f"a {apex * 1000:g} mm hop lasts {period * 1000:.1f} ms; a frame is {frame * 1000:.1f} ms"]
    for e in (0.75, 0.80, 0.85, 0.92):
        v = u * (1.0 - e) / (1.0 + e)
        need = 4.0 * v / (period - 2.0 * margin - frame)
        since = v / need + margin
        out.append(f"  e {e:.2f}: plate speed {v * 1000:5.1f} mm/s; least accel {4 * v / period:.2f} m/s^2, "
                   f"one stroke per hop {need:.2f} m/s^2 (stroke {0.25 * need * (since + v / need) ** 2 * 1000:.2f} mm)")
    return out


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="bounce")
    ap.add_argument("--plants", type=int, default=6)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--camera", default="pixy2", choices=("pixy2", "opencv"))
    ap.add_argument("--estimate", action="store_true", help="the camera's estimate, not the truth")
    ap.add_argument("--hops", action="store_true", help="print every impact")
    ap.add_argument("--bounds", action="store_true", help="print the drive's bounds on paper first")
    ap.add_argument("--no-backlash", action="store_true", help="take the plants' gear backlash out (a diagnosis)")
    ap.add_argument("--tuning", action="store_true", help="plants of the tuning seeds (choose settings on these)")
    ap.add_argument("--seeds", help="comma-separated held-out (or --tuning) seeds in place of the first --plants")
    ap.add_argument("--plant-accel", action="store_true",
                    help="set the planner's max_plate_accel to each plant's true heave acceleration (a diagnosis)")
    ap.add_argument("--identify", action="store_true",
                    help="identify each plant's drive first and write it into the rig file (as bench bounce does)")
    ap.add_argument("--beliefs", action="store_true",
                    help="per impact the state's predicted impact, fall, rebound and apex against the truth")
    ap.add_argument("--true-heights", type=float, metavar="MM",
                    help="with --estimate: the estimator fed the true heights plus this white noise (mm, 1 sigma) "
                         "in place of the camera's (a diagnosis)")
    ap.add_argument("--fit-bound", action="store_true",
                    help="with --estimate: each state's rate in flight beside the least-squares fit of its hop's sightings")
    ap.add_argument("--impact-fit", action="store_true",
                    help="with --estimate: the 3D estimator re-times each impact from the sightings on both sides")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a controller parameter")
    return ap


def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if args.true_heights is not None and not args.estimate:
        ap.error("--true-heights needs --estimate")
    if args.fit_bound and not args.estimate:
        ap.error("--fit-bound needs --estimate")
    if args.impact_fit and not args.estimate:
        ap.error("--impact-fit needs --estimate")
    rig = load_rig("bounce")
    if args.bounds:
        print("\n".join(paper_bounds(rig)))
    params = {k: float(v) for k, v in (p.split("=", 1) for p in args.param)}
    seeds = (TUNING_SEEDS if args.tuning else HELD_OUT_SEEDS)[:args.plants]
    if args.seeds:
        seeds = [int(s) for s in args.seeds.split(",")]
    results = [oracle_run(rig, seed, args.controller, args.duration, not args.estimate, args.camera, params,
                          not args.no_backlash, args.plant_accel, args.identify, args.beliefs,
                          None if args.true_heights is None else args.true_heights / 1000.0,
                          args.fit_bound, args.impact_fit) for seed in seeds]
    told = ("told the plants drives, " if args.plant_accel else "") + ("drives identified, " if args.identify else "")
    fed = f"estimate ({args.camera}{', impacts re-timed' if args.impact_fit else ''})" if args.estimate else "true state"
    if args.estimate and args.true_heights is not None:
        fed = f"estimate ({args.camera}'s positions, the true heights + {args.true_heights:g} mm white noise)"
    print(f"{args.controller} {params or ''}, {fed}, {told}{len(seeds)} {'tuning' if args.tuning else 'held-out'} "
          f"plants{' without backlash' if args.no_backlash else ''}, {args.duration:g} s at 30 mm")
    for r in results:
        report(r, args.hops)
        if args.beliefs:
            report_beliefs(r)
        if r["fit_bound"] is not None:
            report_fit_bound(r)
    held = sum(r["decayed_s"] is None and not r["lost"] for r in results)
    print(f"held {held} of {len(results)}, lost {sum(r['lost'] for r in results)}; apex RMS median "
          f"{_median(r['apex_rms_mm'] for r in results):.2f} mm, worst "
          f"{max((r['apex_rms_mm'] for r in results if r['apex_rms_mm'] is not None), default=math.nan):.2f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
