#!/usr/bin/env python3
"""``identify``'s restitution on simulated bounces against each plant's true restitution.

For each plant restitution and seed, the bounce a user runs first is recorded
(``balance --sim --rig bounce --bounce 30 --duration S --plant P --seed N --record DIR``, the
Pixy2 unless ``--camera opencv``), and the restitution ``identify`` reports is set against the
plant's: the value, its 1-sigma, how the impacts were timed, the error and the error in sigmas.

    python benchmarks/bench_restitution.py [--restitutions 0.75,0.8,0.85,0.92] [--seeds 1,2,3]
                                           [--duration 3] [--camera pixy2|opencv]
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
from pathlib import Path


def identified(directory: Path, restitution: float, seed: int, duration: float, camera: str):
    """The restitution estimate of one recorded bounce on a plant of ``restitution``."""
    from ballplate.calibration.identification import read_recording
    from ballplate.calibration.restitution import identify_restitution

    plant = directory / f"plant-{restitution:g}.toml"
    plant.write_text(f"[plant]\nrestitution = {restitution}\n")
    out = directory / f"bounce-{restitution:g}-{seed}"
    subprocess.run([sys.executable, "-m", "ballplate", "balance", "--sim", "--rig", "bounce", "--bounce", "30",
                    "--duration", str(duration), "--plant", str(plant), "--seed", str(seed), "--sim-camera", camera,
                    "--record", str(out)], check=True, capture_output=True)
    rec = read_recording(out)
    return identify_restitution(out, rec.rig, rec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--restitutions", default="0.75,0.8,0.85,0.92")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--camera", choices=("pixy2", "opencv"), default="pixy2")
    args = ap.parse_args()
    print(f"{'true':>5} {'seed':>4} {'identified':>16} {'error':>7} {'err/sig':>7}  how")
    errors, within, determined, cases = [], 0, 0, 0
    with tempfile.TemporaryDirectory() as tmp:
        for e in (float(v) for v in args.restitutions.split(",")):
            for seed in (int(v) for v in args.seeds.split(",")):
                est = identified(Path(tmp), e, seed, args.duration, args.camera)
                cases += 1
                if est is None or est.why:
                    print(f"{e:5.2f} {seed:4d} {'-':>16} {'':>7} {'':>7}  {est.why if est else 'no flight'}")
                    continue
                err = est.value - e
                errors.append(err)
                determined += est.determined
                within += abs(err) <= 2 * est.sigma
                flag = "" if est.determined else "   (not determined)"
                print(f"{e:5.2f} {seed:4d} {est.value:8.3f} +- {est.sigma:.3f} {err:+7.3f} {err / est.sigma:+7.1f}  "
                      f"{est.impacts} {est.how}{flag}")
    rms = math.sqrt(sum(x * x for x in errors) / len(errors)) if errors else math.nan
    print(f"{len(errors)} of {cases} estimated ({determined} determined): RMS error {rms:.3f}, "
          f"mean {sum(errors) / max(len(errors), 1):+.3f}, within 2 sigma {within} of {len(errors)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
