"""The control benchmark of one rig: every controller through the scenarios, and the bounds beside them.

The time-optimal bounds (:mod:`ballplate.control.bounds`) say how far from the
physics the best controller still is; the held-out section
(:mod:`ballplate.evaluation.held_out`) how it fares on plants nothing was tuned on.
"""

from __future__ import annotations

from dataclasses import dataclass

from ballplate.control.bounds import STEP_M, min_push_excursion, time_optimal_tilt_only, time_optimal_with_actuator
from ballplate.core.config import RigConfig
from ballplate.sim.plant import HELD_OUT_SEEDS
from ballplate.evaluation.executor import SweepExecutor
from ballplate.evaluation.held_out import held_out_bounds, held_out_figures, held_out_jobs, run_held_out_job
from ballplate.evaluation.scenarios import PUSH_SPEED, ControllerResult, run_controller


@dataclass
class RigBench:
    """One rig's benchmark: each controller's result and the bounds they are measured against.

    Attributes
    ----------
    rig : RigConfig
    results : list of ControllerResult
    bound_tilt_s, bound_actuator_s : float
        The time-optimal 100 mm rest-to-rest move at the tilt limit alone, and with the steppers' limits too.
    push_bound_mm : float
        The least peak excursion of the 0.3 m/s push.
    plant : str
        The true plant of the nominal scenarios.
    """

    rig: RigConfig
    results: list
    bound_tilt_s: float
    bound_actuator_s: float
    push_bound_mm: float
    plant: str = "default"


def _add_held_out(result: ControllerResult, rig: RigConfig, params: dict | None, plants: int,
                  bounds: list[float], executor: SweepExecutor, progress: bool) -> None:
    """The held-out figures of one controller, with the rig as configured and with each plant's level and ball
    (both sets of runs in one sweep, so that a pool or a cluster runs them side by side)."""
    seeds = list(HELD_OUT_SEEDS[:plants])
    jobs = (held_out_jobs(rig, result.controller, plants, params)
            + held_out_jobs(rig, result.controller, plants, params, rig_known=True))
    runs = executor.map(run_held_out_job, jobs, progress=progress, desc=f"held-out {result.controller}")
    figures = held_out_figures(seeds, runs[:plants], bounds)
    result.notes += figures.pop("ho_notes")
    result.figures.update(figures)
    known = held_out_figures(seeds, runs[plants:], bounds)
    result.notes += [f"(level and ball known) {n}" for n in known.pop("ho_notes")]
    result.figures.update({"known_" + k: v for k, v in known.items()})


def bench_rig(rig: RigConfig, controllers: list[str], quick: bool = False, progress: bool = False,
              params: dict | None = None, step_seeds: int = 20, plant=None, held_out_plants: int = 0,
              executor: SweepExecutor | None = None) -> RigBench:
    """Every controller of ``controllers`` through the scenarios on ``rig`` (``params``: per controller name),
    plus ``held_out_plants`` held-out plants; ``plant`` is the true plant of the nominal scenarios.
    ``executor`` runs the held-out plants (default: in this process; the rows are the same anywhere)."""
    from tqdm import tqdm

    results = []
    bounds = held_out_bounds(rig, held_out_plants) if held_out_plants else None
    own = executor is None
    executor = SweepExecutor() if own else executor
    try:
        for name in tqdm(controllers, desc=f"bench {rig.name}", leave=False, disable=not progress):
            result = run_controller(rig, name, (params or {}).get(name), quick=quick, step_seeds=step_seeds,
                                    plant=plant)
            if held_out_plants:
                _add_held_out(result, rig, (params or {}).get(name), held_out_plants, bounds, executor, progress)
            results.append(result)
    finally:
        if own:
            executor.close()
    # Nothing can react before the frame that shows the push arrives: the camera latency.
    coast = rig.camera.latency_s
    return RigBench(rig, results, time_optimal_tilt_only(rig, STEP_M),
                    time_optimal_with_actuator(rig, STEP_M),
                    min_push_excursion(rig, PUSH_SPEED, coast) * 1000.0,
                    plant.name if plant is not None else "default")
