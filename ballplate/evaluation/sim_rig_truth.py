"""``sim-rig --metrics``: a live run judged on the virtual rig's own ball, with ``balance --sim``'s fields.

The host's ``balance --live --metrics`` can only judge its run on its estimate; the virtual rig
knows where its simulated ball was. Its latest RUNNING stretch (:mod:`ballplate.emulation.ball_truth`)
goes through the same definitions (:func:`ballplate.pipeline.metrics.metrics_of`), against the
plate's centre (the reference of a run that holds it), so a live run and ``balance --sim`` of the
same plant compare figure by figure.
"""

from __future__ import annotations

import numpy as np

from ballplate.core.files import write_json_atomic
from ballplate.pipeline.metrics import metrics_of


def truth_metrics(vr, seed: int) -> dict:
    """The metrics of the virtual rig ``vr``'s latest run, on its ball's truth (``"source": "truth"``)."""
    run = vr.truth.last_run
    plant = vr.sim.plant
    head = {"mode": "sim-rig", "source": "truth", "seed": seed, "plant": plant.name,
            "plant_differences": plant.describe(), "runs": len(vr.truth.runs), "setpoint_mm": [0.0, 0.0]}
    if run is None:
        return {**head, **metrics_of(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), []),
                "message": "the firmware never ran"}
    t, xy, tilt, seen = run.arrays()
    metrics = metrics_of(t, xy, np.zeros_like(xy), tilt, seen, ball_lost=run.lost)
    ratio = run.clock_ratio
    return {**head, "started_s": run.started_s, "ended_s": run.ended_s,
            "rig_clock_per_wall_s": None if ratio is None else round(ratio, 4),
            "message": "ball lost" if metrics["ball_lost"] else
            ("the run ended" if run.ended_s is not None else "still running when sim-rig stopped"),
            **metrics}


def write_truth_metrics(path: str, vr, seed: int) -> dict:
    """Write :func:`truth_metrics` to ``path`` atomically (a reader never sees half a file); returns them."""
    metrics = truth_metrics(vr, seed)
    write_json_atomic(path, metrics)
    return metrics
