#!/usr/bin/env python3
"""``ballplate identify`` on simulated recordings of random plants: how close each estimate comes.

For each plant (``random_plant(seed)``, seeds 500 and up: neither the tuners' nor the held-out
benchmark's; `identify`'s design choices were made on 500-519, so ``--first-seed 700`` gives plants
it never saw), a 30 s ``wobble:60:5:4:0.7`` run is recorded on that plant with the default rig,
identified, and compared with the plant's truth: level error (deg), latency (frames: the plant's
camera latency plus the plate's true lag behind the rig file's replay of the targets sent, transport,
slow drive and backlash: :mod:`ballplate.evaluation.latency_truth`), the ball kind. Then the 100 mm step is run on the plant
with the identified rig and with the default rig, and on the default plant with the default rig
(the nominal reference): settling times side by side. Each plant's least possible settling time
(``plant_bound``: its loop delay, then the time-optimal move at its own stepper limits) is printed
too: a plant with slower steppers than the config cannot settle as fast as the nominal plant, so the
step is also compared as a ratio to that bound, against the nominal plant's own ratio.

``--hold-margin M`` holds ``lqr-rg``'s margin for a setpoint change at ``M`` on the identified rig's
runs (its ``rg_step_margin``; 0.383 is the unidentified file's): what the margin rule buys on the same files.

``--held-out`` runs the whole pipeline on the held-out benchmark's plants instead (``bench control``'s
seeds 10000 and up, which nothing tunes on; nothing in ``identify`` was chosen on them either): record
the wobble run, identify, then the held-out step exactly as ``bench control`` runs it (one 6 s run, the
plant's seed as the noise seed), with the identified rig, the default rig and the rig of the plant's
true level and ball (``known_rig``), against the held-out targets; and ``bench control``'s four push
cases on the plant with the identified and the default rig.

``--nominal N`` measures the fit where the nominal targets are judged instead: the default plant,
recorded with noise seeds 0 to N-1 (the same 30 s wobble run, ``balance --sim --seed S``), each
latency against its truth and its own sigma (a sigma that is honest misses by more than two of itself
on about 1 recording in 20), and the nominal 100 mm step with each file ``identify`` writes (noise
seeds 0-19, as ``bench control`` runs it): the margin the file's sigmas give, the worst and the median.

    python benchmarks/bench_identify.py [--plants 20] [--jobs 2] [--first-seed 500] [--held-out]
                                        [--hold-margin M] [--nominal N] [--cluster tcp://host:8786]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

# Each job runs single-threaded (the sweep's executor limits its workers' BLAS too), before numpy loads its
# BLAS: `identify`'s least squares in two jobs of two BLAS threads each on a 2-core machine took 90 s a plant
# instead of 20 (before its block solve; a job still has nothing to gain from a second thread on a shared machine).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FIRST_SEED = 500
STEP_SEEDS = 3
NOMINAL_STEP_SEEDS = 20  # --nominal: the step's noise seeds with each file, as `bench control` runs it
RECORD_SEED_OFFSET = 100_000  # --held-out: the recorded run's noise seed, clear of every plant's seed


def settle(rig, plant, seeds, params=None) -> float:
    """The held-out step's settling time on ``plant``, the median over the noise ``seeds``."""
    from ballplate.evaluation.held_out import held_out_run, settling_or_inf

    return float(np.median([settling_or_inf(held_out_run(rig, None, plant, seed, params).metrics) for seed in seeds]))


def held_out_step(rig, plant, seed: int, params=None) -> tuple[float, bool]:
    """``bench control``'s held-out step on one plant: its settling time (inf if never) and whether the ball was lost."""
    from ballplate.evaluation.held_out import held_out_run, settling_or_inf

    m = held_out_run(rig, None, plant, seed, params).metrics
    return settling_or_inf(m), bool(m["ball_lost"])


def one(seed: int, held: bool = False, hold_margin: float = 0.0) -> dict:
    """One plant's row (in a sweep's worker: one BLAS thread); ``hold_margin`` > 0 holds the identified rig's
    step margin there."""
    from ballplate.api import BalanceOptions, balance, load_rig
    from ballplate.control.bounds import plant_bound
    from ballplate.evaluation.held_out import known_rig
    from ballplate.evaluation.latency_truth import true_latency_frames
    from ballplate.evaluation.scenarios import push_cases
    from ballplate.app.identify import IdentifyOptions, identify
    from ballplate.sim.plant import random_plant

    plant = random_plant(seed)
    default = load_rig("default")
    work = Path(tempfile.mkdtemp())
    try:
        rec = work / "rec"
        # the held-out step uses the plant's seed as its noise seed: the recorded run gets another one
        balance(BalanceOptions(trajectory="wobble:60:5:4:0.7", duration_s=30.0, record=str(rec), plant=plant,
                               seed=seed + RECORD_SEED_OFFSET if held else seed))
        out = work / "identified.toml"
        ident = identify(IdentifyOptions(dataset=str(rec), out=str(out)))
        rig = load_rig(str(out))
        true_latency = true_latency_frames(rec, plant.latency_frames)
        row = {"seed": seed, "roll_err": ident.level_roll_deg.value - plant.roll_offset_deg,
               "pitch_err": ident.level_pitch_deg.value - plant.pitch_offset_deg,
               "latency_err": ident.latency_frames.value - true_latency,
               "latency_sigma": ident.latency_frames.sigma, "latency_determined": ident.latency_frames.determined,
               "kind_right": ident.hollow == plant.hollow, "hollow": plant.hollow,
               "accel_scale": plant.accel_scale, "backlash": float(np.mean(plant.backlash)),
               "bound": plant_bound(default, plant)}
        mine = {"rg_step_margin": hold_margin} if hold_margin > 0 else None
        if held:
            for key, r, p in (("identified", rig, mine), ("default_rig", default, None),
                              ("known", known_rig(default, plant), None)):
                row["settle_" + key], row["lost_" + key] = held_out_step(r, plant, seed, p)
            for key, r, p in (("identified", rig, mine), ("default_rig", default, None)):
                figures, _, _ = push_cases(r, None, params=p, seed=seed, plant=plant)
                worst = figures["push_recover_s"]
                row["push_" + key] = math.inf if worst is None else worst
                row["push_lost_" + key] = bool(figures["push_lost"])
        else:
            seeds = range(seed * 10, seed * 10 + STEP_SEEDS)
            row.update(settle_identified=settle(rig, plant, seeds, mine), settle_default_rig=settle(default, plant, seeds))
        return row
    finally:
        shutil.rmtree(work, ignore_errors=True)


def nominal_one(seed: int) -> dict:
    """The default plant recorded with noise seed ``seed``: the latency fitted against its truth, and the
    nominal step (noise seeds 0-19) with the written file: its margin, worst and median settling."""
    from ballplate.api import BalanceOptions, balance, load_rig
    from ballplate.app.identify import IdentifyOptions, identify
    from ballplate.control.registry import make_controller
    from ballplate.evaluation.latency_truth import true_latency_frames
    from ballplate.sim.plant import Plant

    work = Path(tempfile.mkdtemp())
    try:
        rec, out = work / "rec", work / "identified.toml"
        balance(BalanceOptions(trajectory="wobble:60:5:4:0.7", duration_s=30.0, record=str(rec), seed=seed))
        latency = identify(IdentifyOptions(dataset=str(rec), out=str(out))).latency_frames
        rig = load_rig(str(out))
        steps = [held_out_step(rig, None, s)[0] for s in range(NOMINAL_STEP_SEEDS)]  # the default plant
        return {"seed": seed, "latency": latency.value, "sigma": latency.sigma,
                "truth": true_latency_frames(rec, Plant().latency_frames),
                "written_sigma": rig.camera.latency_sigma_frames,
                "margin": make_controller("lqr-rg", rig, rig.control_period, None).step_margin,
                "worst": max(steps), "median": float(np.median(steps))}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def nominal_summary(rows: list[dict]) -> None:
    """Each recording's latency against its truth and sigma, its file's nominal step; then the fit's bias and
    whether its sigmas are honest (the errors' spread over the sigmas', the share missed by two sigmas)."""
    print(f"{'seed':>5} {'latency':>8} {'sigma':>6} {'truth':>6} {'error':>7} {'z':>6} {'written':>7} "
          f"{'margin':>7} {'worst s':>7} {'median s':>8}")
    for r in rows:
        print(f"{r['seed']:>5} {r['latency']:8.3f} {r['sigma']:6.3f} {r['truth']:6.3f} {r['latency'] - r['truth']:+7.3f} "
              f"{(r['latency'] - r['truth']) / r['sigma']:+6.2f} {r['written_sigma']:7.2f} {r['margin']:7.4f} "
              f"{r['worst']:7.2f} {r['median']:8.2f}")
    err = np.array([r["latency"] - r["truth"] for r in rows])
    sigma = np.array([r["sigma"] for r in rows])
    z = err / sigma
    worst = np.array([r["worst"] for r in rows])
    spread = f"{np.std(err, ddof=1):.3f}" if len(rows) > 1 else "-"
    print(f"\nthe default plant, {len(rows)} recordings: latency error mean {np.mean(err):+.3f} frames "
          f"(standard error {np.std(err, ddof=1) / np.sqrt(len(rows)) if len(rows) > 1 else math.nan:.3f}), spread {spread}, "
          f"RMS sigma {np.sqrt(np.mean(sigma ** 2)):.3f}; |error| over 2 sigma on {int(np.sum(np.abs(z) > 2))} of "
          f"{len(rows)}; the nominal step's worst over {NOMINAL_STEP_SEEDS} seeds within 1.2 s with "
          f"{int(np.sum(worst <= 1.2))} of {len(rows)} files (worst of all {worst.max():.2f} s)")


def held_out_summary(rows: list[dict], hold_margin: float = 0.0) -> None:
    """The held-out step's median / p90 / worst (as ``bench control`` counts them) for each rig."""
    from ballplate.evaluation.held_out import HELD_OUT_TARGETS as t
    from ballplate.evaluation.held_out import held_out_passes, held_out_settling

    def cell(v: float | None) -> str:
        return "never" if v is None else f"{v:.2f}"

    print(f"\nheld-out step (100 mm, 2 % band; targets median <= {t['median_s']} s, p90 <= {t['p90_s']} s, "
          f"worst <= {t['worst_s']} s, {t['lost']} lost):")
    mine = f"identified rig, margin {hold_margin:g}" if hold_margin > 0 else "identified rig"
    for key, label in (("identified", mine), ("default_rig", "default rig"),
                       ("known", "true level and ball in the rig")):
        f = held_out_settling([r["settle_" + key] for r in rows])
        f["ho_lost"] = sum(r["lost_" + key] for r in rows)
        print(f"  {label:32s} median {cell(f['ho_settle_median_s'])}  p90 {cell(f['ho_settle_p90_s'])}  "
              f"worst {cell(f['ho_settle_worst_s'])}  never {f['ho_never']}  lost {f['ho_lost']}  "
              f"targets {'met' if held_out_passes(f) else 'missed'}")
    print("0.3 m/s push (bench control's four cases), the worst case's time back within 2 mm, per plant:")
    for key, label in (("identified", mine), ("default_rig", "default rig")):
        w = np.array([r["push_" + key] for r in rows])
        f = held_out_settling(w)
        print(f"  {label:32s} median {cell(f['ho_settle_median_s'])}  p90 {cell(f['ho_settle_p90_s'])}  "
              f"under 2 s on {int(np.sum(w < 2.0))}  not back in 6 s on {f['ho_never']}  a ball lost on "
              f"{sum(r['push_lost_' + key] for r in rows)} of {len(rows)}")


def nominal_main(args) -> int:
    """``--nominal N``: the default plant's recordings with noise seeds 0 to N-1, in ``--jobs`` processes."""
    from ballplate.core.errors import BallplateError
    from ballplate.evaluation.executor import map_runs

    try:
        rows = map_runs(nominal_one, list(range(args.nominal)), cluster=args.cluster, workers=args.jobs,
                        progress=True, desc="identify the default plant")
    except BallplateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    nominal_summary(rows)
    return 0


def main(argv=None) -> int:
    from functools import partial

    from ballplate.control.bounds import plant_bound
    from ballplate.core.errors import BallplateError
    from ballplate.evaluation.executor import map_runs
    from ballplate.calibration.rig_file import load_rig
    from ballplate.sim.plant import HELD_OUT_SEEDS, Plant

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=FIRST_SEED,
                    help="the first plant's seed (default %(default)s; every plant must stay below 1000, where the tuners' seeds begin)")
    ap.add_argument("--held-out", action="store_true",
                    help="the held-out benchmark's plants (seeds 10000 and up) and its step, against its targets")
    ap.add_argument("--hold-margin", type=float, default=0.0, metavar="M",
                    help="hold lqr-rg's step margin at M (0 < M <= 1) on the identified rig's runs (0.383: the "
                         "unidentified file's); default: the margin its sigmas and drive give")
    ap.add_argument("--nominal", type=int, default=0, metavar="N",
                    help="instead: the default plant recorded with noise seeds 0 to N-1, each latency against its "
                         "truth and sigma, and the nominal step with each identified file")
    ap.add_argument("--cluster", default=None, metavar="ADDRESS",
                    help="run the plants on a Dask scheduler's workers (tcp://host:8786) instead of --jobs processes")
    args = ap.parse_args(argv)
    if args.jobs < 1 or args.plants < 1:
        ap.error("--jobs and --plants: at least 1")
    if not 0.0 <= args.hold_margin <= 1.0:
        ap.error("--hold-margin: a fraction of each limit, 0 < M <= 1 (0: the rule's margin)")
    if args.nominal < 0 or (args.nominal and (args.held_out or args.hold_margin)):
        ap.error("--nominal: a count of recordings (at least 1), not with --held-out or --hold-margin")
    if args.nominal:
        return nominal_main(args)
    if args.held_out and args.first_seed != FIRST_SEED:
        ap.error("--first-seed: not with --held-out, whose plants are the held-out benchmark's (10000 up)")
    if args.held_out:
        if args.plants > len(HELD_OUT_SEEDS):
            ap.error(f"--plants: at most {len(HELD_OUT_SEEDS)} with --held-out")
        seeds = list(HELD_OUT_SEEDS[:args.plants])
    else:
        if not (0 <= args.first_seed and args.first_seed + args.plants <= 1000):
            ap.error("--first-seed: the plants must stay below seed 1000 (the tuners' seeds start there)")
        seeds = list(range(args.first_seed, args.first_seed + args.plants))
    try:
        rows = map_runs(partial(one, held=args.held_out, hold_margin=args.hold_margin), seeds, cluster=args.cluster, workers=args.jobs,
                        progress=True, desc="identify plants")
    except BallplateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    default = load_rig("default")
    nominal = settle(default, Plant(), range(20))
    nominal_bound = plant_bound(default, Plant())
    print(f"{'seed':>5} {'roll err':>9} {'pitch err':>9} {'latency err':>11} {'(sigma)':>8} {'kind':>5} "
          f"{'accel':>6} {'backlash':>8} {'settle id':>9} {'settle def':>10} {'bound':>6} {'id/bound':>8}")
    for r in rows:
        print(f"{r['seed']:>5} {r['roll_err']:+9.3f} {r['pitch_err']:+9.3f} {r['latency_err']:+11.2f} "
              f"{r['latency_sigma']:8.2f} {'ok' if r['kind_right'] else 'WRONG':>5} {r['accel_scale']:6.2f} "
              f"{r['backlash']:8.1f} {r['settle_identified']:9.2f} {r['settle_default_rig']:10.2f} "
              f"{r['bound']:6.2f} {r['settle_identified'] / r['bound']:8.2f}")
    lev = np.array([[r["roll_err"], r["pitch_err"]] for r in rows])
    lat = np.array([r["latency_err"] for r in rows])
    good = [r for r in rows if r["accel_scale"] > 0.9 and r["backlash"] < 3.0]
    print(f"\n{len(rows)} random plants (seeds {seeds[0]}-{seeds[-1]}): level error max |err| "
          f"{np.abs(lev).max():.3f} deg (rms {np.sqrt(np.mean(lev ** 2)):.3f}); latency max |err| "
          f"{np.abs(lat).max():.2f} frames (rms {np.sqrt(np.mean(lat ** 2)):.2f}, within 0.2: "
          f"{int(np.sum(np.abs(lat) <= 0.2))}/{len(rows)}); ball kind right {sum(r['kind_right'] for r in rows)}/{len(rows)}")
    if good:
        g = np.array([r["latency_err"] for r in good])
        print(f"  plants whose drive is as the config says (acceleration > 0.9 x, backlash < 3 steps): "
              f"{len(good)}, latency max |err| {np.abs(g).max():.2f} frames")
    # the truth counts the backlash's lag (the estimator must predict over it): no slope should be left
    backlash = np.array([r["backlash"] for r in rows])
    if len(rows) >= 3 and np.ptp(backlash) > 0:  # a line needs plants with different backlash
        slope, icpt = np.polyfit(backlash, lat, 1)
        print(f"  latency error against the plant's mean backlash: {icpt:+.3f} {slope:+.3f} frames per step "
              f"(correlation {np.corrcoef(backlash, lat)[0, 1]:.2f})")
    ratio = np.array([r["settle_identified"] / nominal for r in rows])
    runs = "one run, the held-out step's" if args.held_out else f"median of {STEP_SEEDS} noise seeds"
    print(f"step settling ({runs}) with the identified rig / the default rig on the "
          f"default plant ({nominal:.2f} s): median {np.median(ratio):.2f}, within 10 %: "
          f"{int(np.sum(ratio <= 1.1))}/{len(rows)}; with the default rig on the same plants: median "
          f"{np.median([r['settle_default_rig'] / nominal for r in rows]):.2f}")
    # as a ratio to each plant's own least possible settling time, against the nominal plant's ratio
    own = np.array([r["settle_identified"] / r["bound"] for r in rows]) / (nominal / nominal_bound)
    print(f"  against each plant's bound: the nominal plant settles in {nominal / nominal_bound:.2f}x its "
          f"{nominal_bound:.2f} s bound; the identified rig's ratio over that: median {np.median(own):.2f}, "
          f"within 10 %: {int(np.sum(own <= 1.1))}/{len(rows)}, worst {own.max():.2f}")
    if args.held_out:
        held_out_summary(rows, args.hold_margin)
    return 0


if __name__ == "__main__":
    sys.exit(main())
