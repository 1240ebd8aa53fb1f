"""The truth in the estimator's place: the controller gets the simulator's state as each command goes out."""

import math

from ballplate.core.config import load_rig
from ballplate.evaluation.bounce_bench import BounceJob, bounce_plant, run_job
from ballplate.evaluation.simulate import run_sim
from ballplate.sim.plant import HELD_OUT_SEEDS


def test_every_state_the_controller_gets_is_the_simulators_at_that_moment():
    rig = load_rig("bounce")
    sims, pairs = [], []

    def status(rec) -> None:
        pairs.append((rec.est, sims[0].state))

    run_sim(rig, "bounce", {}, duration=1.0, start_xy=(0.02, -0.01), start_z=0.03, plant=bounce_plant(HELD_OUT_SEEDS[0]),
            on_sim=sims.append, status=status, oracle=True)
    assert len(pairs) >= 55
    for got, truth in pairs:
        assert (got.x, got.y, got.vx, got.vy, got.z, got.vz, got.mode) == (
            truth.x, truth.y, truth.vx, truth.vy, truth.z, truth.vz, truth.mode)
    assert any(got.mode == "flight" for got, _ in pairs) and any(got.z > 0.02 for got, _ in pairs)


def test_a_bench_job_fed_the_truth_differs_from_the_estimated_one_and_repeats():
    rig = load_rig("bounce")
    seed = HELD_OUT_SEEDS[0]
    truth = run_job(BounceJob(rig, "steady", seed, "pixy2", 2.0, oracle=True))
    assert truth == run_job(BounceJob(rig, "steady", seed, "pixy2", 2.0, oracle=True))
    estimated = run_job(BounceJob(rig, "steady", seed, "pixy2", 2.0))
    assert truth["apex_rms_mm"] != estimated["apex_rms_mm"]
    assert math.isfinite(truth["apex_rms_mm"]) and truth["hops"] >= 8
