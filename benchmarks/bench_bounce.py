"""Steady bounce in the simulator on the default plant: apex error, hops within 10 %, landing spread, balls lost.

The figures are :mod:`ballplate.evaluation.bounce_bench`'s (the simulator's truth at each control
frame, the drop skipped); ``ballplate bench bounce`` runs them on held-out plants.

    python benchmarks/bench_bounce.py                     # --rig bounce, 30 mm, 20 s, seeds 0-2
    python benchmarks/bench_bounce.py --rig default --apex-mm 30 --duration 5
    python benchmarks/bench_bounce.py --camera opencv --seeds 1 --duration 10 --skip-s 2 \
        --trajectory seq:bounce:30:2+bounce-circle:30:50:8:8     # the landing point on a circle
    python benchmarks/bench_bounce.py --catch-mm 40 --duration 3  # catch: time to rest from a drop
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from ballplate.control.heave_bounds import bounce_feasibility
from ballplate.control.trajectories import parse_trajectory
from ballplate.core.config import load_rig
from ballplate.evaluation.bounce_bench import Sample, hop_figures, hops_of
from ballplate.evaluation.simulate import run_sim


def bounce_run(rig, apex: float, duration: float, seed: int, camera: str = "pixy2", params: dict | None = None,
               drop: float | None = None, start_xy: tuple[float, float] = (0.0, 0.0), trajectory=None,
               skip_s: float = 0.0) -> dict:
    """One run on the default plant from a drop at ``drop`` (default ``apex``, m) at ``start_xy`` (m); the
    figures of its hops after the first (and after ``skip_s``; :mod:`ballplate.evaluation.bounce_bench`),
    landing points from the reference (the centre, or the trajectory's point at the impact's frame)."""
    sims, samples, refs = [], [], {}

    def status(rec) -> None:
        s = sims[0].state
        samples.append(Sample(sims[0].t, s.z, s.x, s.y, s.impacts, s.lost))
        refs[sims[0].t] = (0.0, 0.0) if rec.ref is None else (rec.ref.x, rec.ref.y)

    result = run_sim(rig, "bounce", {"apex_mm": apex * 1000.0, **(params or {})}, duration=duration,
                     start_xy=start_xy, seed=seed, start_z=apex if drop is None else drop, camera=camera,
                     on_sim=sims.append, status=status, trajectory=trajectory)
    hops = [h for h in hops_of(samples) if h.t_land >= skip_s]
    lost = bool(samples and samples[-1].lost) or result.stop is not None and "lost" in str(result.stop).lower()
    out = {"seed": seed, "hops": max(len(hops) - 1, 0), "lost": lost, "t_end": len(samples) * rig.control_period}
    if len(hops) > 1:
        fig = hop_figures(hops, apex, lambda t: refs[t])
        out["apex_rms_mm"] = fig["apex_rms_mm"]
        out["apex_mean_mm"] = 1000.0 * sum(h.apex for h in hops[1:]) / (len(hops) - 1)
        out["within_10pct"] = fig["within"]
        out["landing_rms_mm"] = fig["landing_rms_mm"]
    return out


def catch_run(rig, drop: float, duration: float, seed: int, camera: str = "pixy2", controller: str = "bounce-catch",
              hop: float = 0.001) -> dict:
    """A ball dropped from ``drop`` (m) onto the plate under ``controller``: the time (s) of the last
    hop higher than ``hop`` (the ball is at rest from then on: the catch time), the hops, lost."""
    sims, samples = [], []

    def status(rec) -> None:
        s = sims[0].state
        samples.append((rec.t_cmd, s.z, s.impacts, s.lost))

    result = run_sim(rig, controller, {}, duration=duration, start_xy=(0.0, 0.0), seed=seed, start_z=drop,
                     camera=camera, on_sim=sims.append, status=status)
    if result.stop is not None and result.stop.reason.value == "fault":
        raise RuntimeError(f"catch run seed {seed}: {result.stop.message}")
    at_rest, top, last_impacts, start, hops = 0.0, 0.0, 0, 0.0, 0
    for t, z, impacts, _ in samples:
        if impacts > last_impacts:
            if top > hop and last_impacts > 0:
                at_rest, hops = t, hops + 1
            top, last_impacts = 0.0, impacts
        top = max(top, z)
    if top > hop:  # still hopping when the run ended
        at_rest = math.inf
    return {"seed": seed, "catch_s": at_rest, "hops_over_1mm": hops, "lost": bool(samples and samples[-1][3])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rig", default="bounce")
    ap.add_argument("--apex-mm", type=float, default=30.0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--camera", default="pixy2", choices=("pixy2", "opencv"))
    ap.add_argument("--drop-mm", type=float, default=None, help="drop height (default: the apex)")
    ap.add_argument("--start-x-mm", type=float, default=0.0, help="where the ball is dropped, off the centre")
    ap.add_argument("--trajectory", default=None, help="a reference (e.g. a seq: with a bounce-circle)")
    ap.add_argument("--skip-s", type=float, default=0.0, help="hops before this time are not counted")
    ap.add_argument("--catch-mm", type=float, default=None, help="catch a ball dropped from this height instead")
    args = ap.parse_args(argv)
    rig = load_rig(args.rig)
    if args.catch_mm is not None:
        for seed in range(args.seeds):
            r = catch_run(rig, args.catch_mm / 1000.0, args.duration, seed, args.camera)
            print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()}))
        return 0
    traj = None if args.trajectory is None else parse_trajectory(args.trajectory, rig)
    apex = args.apex_mm / 1000.0
    feas = bounce_feasibility(rig, rig.ball.restitution, apex)
    print(f"rig {args.rig}: a steady {args.apex_mm:g} mm bounce at e={feas.restitution:.3f} needs "
          f"{feas.need_accel:.3f} m/s^2, {feas.need_speed:.4f} m/s; ratios accel {feas.accel_ratio:.2f} "
          f"speed {feas.speed_ratio:.2f} stroke {feas.stroke_ratio:.2f} -> "
          f"{'reachable' if feas.reaches else 'OUT OF REACH (' + feas.binding + ')'}")
    drop = None if args.drop_mm is None else args.drop_mm / 1000.0
    start = (args.start_x_mm / 1000.0, 0.0)
    runs = [bounce_run(rig, apex, args.duration, seed, args.camera, drop=drop, start_xy=start, trajectory=traj,
                       skip_s=args.skip_s)
            for seed in range(args.seeds)]
    for r in runs:
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()}))
    lost = sum(r["lost"] for r in runs)
    print(f"balls lost: {lost} of {len(runs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
