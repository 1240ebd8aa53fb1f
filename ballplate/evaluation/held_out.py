"""The held-out protocol: the 100 mm step on random plants that nothing tunes on.

Each plant (:func:`ballplate.sim.plant.random_plant`) is drawn from the documented
ranges with its own seed from :data:`ballplate.sim.plant.HELD_OUT_SEEDS`, which
also seeds its sensor noise. A run that never settles counts as infinitely slow,
and every plant's settling is set against the least any controller could do
on it (:func:`ballplate.control.bounds.plant_bound`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ballplate.control.bounds import STEP_M, plant_bound
from ballplate.core.config import RigConfig
from ballplate.evaluation.simulate import run_sim
from ballplate.sim.plant import HELD_OUT_SEEDS, random_plant

HELD_OUT_TARGETS = {"median_s": 1.5, "p90_s": 2.0, "worst_s": 3.0, "lost": 0}
HELD_OUT_DURATION_S = 6.0
KNOWN_LEVEL_SIGMA_DEG = 0.01  # identify's level error on 20 random plants was 0.014 deg at most


def held_out_bounds(rig: RigConfig, plants: int) -> list[float]:
    """:func:`~ballplate.control.bounds.plant_bound` of each held-out plant (computed once, shared by every
    controller)."""
    return [plant_bound(rig, random_plant(seed)) for seed in HELD_OUT_SEEDS[:plants]]


def known_rig(rig: RigConfig, plant) -> RigConfig:
    """``rig`` with the plant's level error (and its uncertainty) and ball kind written in: the rig
    file ``identify`` writes from a recording of that plant, its small estimation errors left out."""
    plate = replace(rig.plate, level_offset_roll_deg=plant.roll_offset_deg,
                    level_offset_pitch_deg=plant.pitch_offset_deg, level_sigma_deg=KNOWN_LEVEL_SIGMA_DEG)
    ball = rig.ball if plant.hollow is None else replace(rig.ball, hollow=plant.hollow)
    return rig.replace(plate=plate, ball=ball)


def held_out_run(rig: RigConfig, name: str | None, plant, seed: int, params: dict | None = None):
    """One held-out step: 100 mm from rest on ``plant``, ``seed`` its noise seed, 6 s."""
    return run_sim(rig, name, params=params, duration=HELD_OUT_DURATION_S, start_xy=(STEP_M, 0.0), seed=seed,
                   plant=plant)


def settling_or_inf(metrics: dict) -> float:
    """A run's settling time, inf for one that never settled (so a median or a percentile counts it as slowest)."""
    t = metrics["settling_time_s"]
    return math.inf if t is None else t


def finite_or_none(value: float) -> float | None:
    """``value`` as a float, None where it is infinite (a run that never settled)."""
    return float(value) if math.isfinite(value) else None


def held_out_settling(settles) -> dict:
    """Median, 90th percentile (the higher sample, as a count of plants) and worst of settling times where
    inf is a run that never settled (None in the result), and how many never did."""
    s = np.asarray(settles, dtype=float)
    return {"ho_settle_median_s": finite_or_none(np.percentile(s, 50, method="higher")),
            "ho_settle_p90_s": finite_or_none(np.percentile(s, 90, method="higher")),
            "ho_settle_worst_s": finite_or_none(s.max()), "ho_never": int(np.sum(~np.isfinite(s)))}


def _bound_figures(settles: np.ndarray, bounds: list[float] | None) -> dict:
    """The least possible settling times (median, worst) and the runs' ratios to them."""
    if bounds is None:
        return {"ho_bound_median_s": None, "ho_bound_worst_s": None, "ho_ratio_median": None,
                "ho_ratio_worst": None}
    ratios = settles / np.array(bounds)
    return {"ho_bound_median_s": float(np.median(bounds)), "ho_bound_worst_s": float(np.max(bounds)),
            "ho_ratio_median": finite_or_none(np.percentile(ratios, 50, method="higher")),
            "ho_ratio_worst": finite_or_none(ratios.max())}


def held_out_jobs(rig: RigConfig, name: str, plants: int, params: dict | None = None,
                  rig_known: bool = False) -> list[tuple]:
    """The held-out runs of one controller as jobs for :func:`run_held_out_job`: small (the plant is drawn
    again from its seed where the job runs), so that a cluster receives little."""
    return [(rig, name, seed, params, rig_known) for seed in HELD_OUT_SEEDS[:plants]]


def run_held_out_job(job: tuple) -> tuple[dict, str]:
    """One held-out step of :func:`held_out_jobs`: its metrics and its message (a module-level function, so
    that a process pool or a cluster can call it)."""
    rig, name, seed, params, rig_known = job
    plant = random_plant(seed)
    res = held_out_run(known_rig(rig, plant) if rig_known else rig, name, plant, seed, params)
    return dict(res.metrics), res.message


def held_out_figures(seeds: list[int], runs: list[tuple[dict, str]], bounds: list[float] | None = None) -> dict:
    """The held-out figures of the runs of ``seeds`` (each a :func:`run_held_out_job` result, in seed order)."""
    settles, overs, lost, notes = [], [], 0, []
    for seed, (m, message) in zip(seeds, runs):
        settles.append(settling_or_inf(m))
        overs.append(m["overshoot_pct"] or 0.0)
        if m["ball_lost"]:
            lost += 1
            notes.append(f"held-out plant {seed}: {message}")
    s = np.array(settles)
    return {"ho_plants": len(seeds), "ho_seeds": (seeds[0], seeds[-1]), **held_out_settling(s),
            "ho_overshoot_median_pct": float(np.median(overs)), "ho_overshoot_worst_pct": float(np.max(overs)),
            "ho_lost": lost, "ho_notes": notes, **_bound_figures(s, bounds)}


def held_out(rig: RigConfig, name: str, plants: int, params: dict | None = None,
             bounds: list[float] | None = None, rig_known: bool = False, executor=None) -> dict:
    """The 100 mm step on ``plants`` random plants of the held-out seeds (nothing tunes on them).

    ``bounds``: each plant's least possible settling (:func:`held_out_bounds`), for the ratios.
    ``rig_known``: each run's rig file has its plant's level and ball (:func:`known_rig`).
    ``executor``: a :class:`~ballplate.evaluation.executor.SweepExecutor` to run the plants on (default:
    one after another in this process; the figures are the same).
    """
    jobs = held_out_jobs(rig, name, plants, params, rig_known)
    runs = executor.map(run_held_out_job, jobs) if executor is not None else [run_held_out_job(j) for j in jobs]
    return held_out_figures(list(HELD_OUT_SEEDS[:plants]), runs, bounds)


def held_out_passes(figures: dict) -> bool:
    """Whether the held-out figures meet :data:`HELD_OUT_TARGETS` (no ball lost, median, p90, worst)."""
    t = HELD_OUT_TARGETS
    return (figures["ho_lost"] <= t["lost"]
            and figures["ho_settle_median_s"] is not None and figures["ho_settle_median_s"] <= t["median_s"]
            and figures["ho_settle_p90_s"] is not None and figures["ho_settle_p90_s"] <= t["p90_s"]
            and figures["ho_settle_worst_s"] is not None and figures["ho_settle_worst_s"] <= t["worst_s"])
