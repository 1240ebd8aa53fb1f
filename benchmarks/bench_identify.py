#!/usr/bin/env python3
"""``ballplate identify`` on simulated recordings of random plants: how close each estimate comes.

For each plant (``random_plant(seed)``, seeds 500 and up: neither the tuners' nor the held-out
benchmark's; `identify`'s design choices were made on 500-519, so ``--first-seed 700`` gives plants
it never saw), a 30 s ``wobble:60:5:4:0.7`` run is recorded on that plant with the default rig,
identified, and compared with the plant's truth: level error (deg), latency (frames: the plant's
camera latency plus its transport delay), the ball kind. Then the 100 mm step is run on the plant
with the identified rig and with the default rig, and on the default plant with the default rig
(the nominal reference): settling times side by side. Each plant's least possible settling time
(``plant_bound``: its loop delay, then the time-optimal move at its own stepper limits) is printed
too: a plant with slower steppers than the config cannot settle as fast as the nominal plant, so the
step is also compared as a ratio to that bound, against the nominal plant's own ratio.

    python benchmarks/bench_identify.py [--plants 20] [--jobs 2] [--first-seed 500]
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FIRST_SEED = 500
STEP_SEEDS = 3


def settle(rig, plant, seeds) -> float:
    from ballplate.app.simulate import run_sim

    out = []
    for seed in seeds:
        m = run_sim(rig, None, duration=6.0, start_xy=(0.1, 0.0), seed=seed, plant=plant).metrics
        out.append(m["settling_time_s"] if m["settling_time_s"] is not None else math.inf)
    return float(np.median(out))


def one(seed: int) -> dict:
    from ballplate.api import BalanceOptions, balance, load_rig
    from ballplate.app.bench import plant_bound
    from ballplate.app.identify import IdentifyOptions, identify
    from ballplate.sim.plant import random_plant

    plant = random_plant(seed)
    default = load_rig("default")
    work = Path(tempfile.mkdtemp())
    try:
        rec = work / "rec"
        balance(BalanceOptions(trajectory="wobble:60:5:4:0.7", duration_s=30.0, record=str(rec), plant=plant,
                               seed=seed))
        out = work / "identified.toml"
        ident = identify(IdentifyOptions(dataset=str(rec), out=str(out)))
        rig = load_rig(str(out))
        true_latency = plant.latency_frames + plant.transport_delay_ms / 1000.0 * rig.camera.fps
        seeds = range(seed * 10, seed * 10 + STEP_SEEDS)
        return {"seed": seed, "roll_err": ident.level_roll_deg.value - plant.roll_offset_deg,
                "pitch_err": ident.level_pitch_deg.value - plant.pitch_offset_deg,
                "latency_err": ident.latency_frames.value - true_latency,
                "latency_sigma": ident.latency_frames.sigma, "latency_determined": ident.latency_frames.determined,
                "kind_right": ident.hollow == plant.hollow, "hollow": plant.hollow,
                "accel_scale": plant.accel_scale, "backlash": float(np.mean(plant.backlash)),
                "bound": plant_bound(default, plant),
                "settle_identified": settle(rig, plant, seeds),
                "settle_default_rig": settle(default, plant, seeds)}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv=None) -> int:
    from ballplate.app.bench import plant_bound
    from ballplate.app.rig import load_rig
    from ballplate.sim.plant import Plant

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=20)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=FIRST_SEED,
                    help="the first plant's seed (default %(default)s; every plant must stay below 1000, where the tuners' seeds begin)")
    args = ap.parse_args(argv)
    if not (0 <= args.first_seed and args.first_seed + args.plants <= 1000):
        ap.error("--first-seed: the plants must stay below seed 1000 (the tuners' seeds start there)")
    seeds = list(range(args.first_seed, args.first_seed + args.plants))
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, seeds))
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
    # the drive's backlash is not in the fit's plate (it cannot be told from latency: docs/identify.md)
    backlash = np.array([r["backlash"] for r in rows])
    if len(rows) >= 3 and np.ptp(backlash) > 0:  # a line needs plants with different backlash
        slope, icpt = np.polyfit(backlash, lat, 1)
        print(f"  latency error against the plant's mean backlash: {icpt:+.3f} {slope:+.3f} frames per step "
              f"(correlation {np.corrcoef(backlash, lat)[0, 1]:.2f})")
    ratio = np.array([r["settle_identified"] / nominal for r in rows])
    print(f"step settling (median of {STEP_SEEDS} noise seeds) with the identified rig / the default rig on the "
          f"default plant ({nominal:.2f} s): median {np.median(ratio):.2f}, within 10 %: "
          f"{int(np.sum(ratio <= 1.1))}/{len(rows)}; with the default rig on the same plants: median "
          f"{np.median([r['settle_default_rig'] / nominal for r in rows]):.2f}")
    # as a ratio to each plant's own least possible settling time, against the nominal plant's ratio
    own = np.array([r["settle_identified"] / r["bound"] for r in rows]) / (nominal / nominal_bound)
    print(f"  against each plant's bound: the nominal plant settles in {nominal / nominal_bound:.2f}x its "
          f"{nominal_bound:.2f} s bound; the identified rig's ratio over that: median {np.median(own):.2f}, "
          f"within 10 %: {int(np.sum(own <= 1.1))}/{len(rows)}, worst {own.max():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
