"""``sim-rig --metrics``: a live run judged on the virtual rig's own ball, with ``balance --sim``'s fields.

The host's ``balance --live --metrics`` can only judge its run on its estimate; the virtual rig
knows where its simulated ball was. Its latest RUNNING stretch (:mod:`ballplate.emulation.ball_truth`)
goes through the same definitions (:func:`ballplate.pipeline.metrics.metrics_of`), against the
plate's centre (the reference of a run that holds it), so a live run and ``balance --sim`` of the
same plant compare figure by figure. A run in which the ball hit the plate also gets its hops (each
flight's apex and landing point, as ``bench bounce`` counts them), which a host cannot see as well.
"""

from __future__ import annotations

import numpy as np

from ballplate.core.files import write_json_atomic
from ballplate.evaluation.bounce_bench import Sample, hops_of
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
            "rig_clock_per_wall_s": None if ratio is None else round(ratio, 4), **board_clock(vr.vf),
            "plate_hold_mean_ms": _ms(np.mean, vr.plate_hold_s),
            "message": "ball lost" if metrics["ball_lost"] else
            ("the run ended" if run.ended_s is not None else "still running when sim-rig stopped"),
            **metrics, **hop_record(run)}


def board_clock(vf) -> dict:
    """How the board kept time (s of stalls it caught up on and did not), and two delays on the board's
    clock (ms), each as its median and its mean: from a camera frame to its BLOCKS leaving the board (the
    board's part of the loop's latency), and from a BLOCKS leaving to the next SET_TARGETS arriving (the
    host's part, link included). The means are what a least-squares fit of the latency reads."""
    return {"board_caught_up_s": round(vf.caught_up_s, 3), "board_behind_s": round(vf.behind_s, 3),
            "blocks_transport_ms": _ms(np.median, vf.blocks_transport_s),
            "targets_round_trip_ms": _ms(np.median, vf.targets_round_trip_s),
            "blocks_transport_mean_ms": _ms(np.mean, vf.blocks_transport_s),
            "targets_round_trip_mean_ms": _ms(np.mean, vf.targets_round_trip_s)}


def _ms(statistic, seconds) -> float | None:
    values = list(seconds)
    return round(float(statistic(values)) * 1000.0, 2) if values else None


def hop_record(run) -> dict:
    """A bounced run's flights: the drop first, each apex (mm above the plate) and landing point (mm),
    when it landed (s into the run); nothing for a run whose ball never hit the plate."""
    if not run.impacts or run.impacts[-1] == run.impacts[0]:
        return {}
    samples = [Sample(t, z, x, y, n, False) for t, z, (x, y), n in zip(run.t, run.z, run.xy, run.impacts)]
    hops = hops_of(samples)
    return {"hops": [{"apex_mm": round(h.apex * 1000.0, 2), "landed_s": round(h.t_land, 4),
                      "landed_mm": [round(h.x_land * 1000.0, 2), round(h.y_land * 1000.0, 2)]} for h in hops]}


def write_truth_metrics(path: str, vr, seed: int) -> dict:
    """Write :func:`truth_metrics` to ``path`` atomically (a reader never sees half a file); returns them."""
    metrics = truth_metrics(vr, seed)
    write_json_atomic(path, metrics)
    return metrics
