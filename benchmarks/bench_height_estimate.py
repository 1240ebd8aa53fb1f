"""The 3D estimator's height during the hops of a dropped ball, against the simulator's truth.

``balance --sim --start-mm X,Y,Z`` on the default rig: the ball is dropped from Z above the plate,
the rig's controller holds the centre, the camera's sizes give heights (``vision.height``) and
the estimator (``control.estimator_3d``) follows them with its flight model. The estimate handed
out is the ball at capture + latency, so it is compared with the simulator's truth at that same
instant (sampled every 0.5 ms, linear in between). Rows:

* hops: frames whose true height at that instant is above 1 mm (the ball in the air);
* RMS and worst: estimate minus truth (mm) over those frames;
* camera at capture: the height the blob's size gives alone (no filter) against the truth at the
  capture, the floor the filter starts from; camera held: that same height taken as the ball's at
  capture + latency, what a controller would have without the estimator's prediction;
* apex: the first three hops' highest estimate against their true apex (mm).

Prints the table (no assertions; ``tests/control/test_estimator_3d.py`` holds a generous bar).

    python benchmarks/bench_height_estimate.py [--camera pixy2 opencv] [--height-mm 80] [--seeds 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.evaluation.simulate import run_sim

SAMPLE_S = 5e-4
IN_AIR_M = 0.001


class TruthSampler:
    """The simulator's ball height (lowest point over the plate, m) every SAMPLE_S of its own clock."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        self.t: list[float] = []
        self.z: list[float] = []

    def __call__(self, sim) -> None:
        for i in range(round(self.seconds / SAMPLE_S) + 2):
            sim.at(i * SAMPLE_S, self._take)

    def _take(self, sim) -> None:
        self.t.append(sim.t)
        self.z.append(sim.state.z)

    def at(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, np.asarray(self.t), np.asarray(self.z))


class HeightTap:
    """A sink that keeps each observation's measured height (the ball's centre, mm) by capture time."""

    name = "height-tap"

    def __init__(self):
        self.seen: dict[float, float] = {}

    def start(self, meta):
        pass

    def frame(self, record, obs):
        if obs.z_mm is not None and record.measured:
            self.seen[record.t] = obs.z_mm / 1000.0

    def end(self, result):
        pass

    def abort(self):
        pass


def _rms(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan")


def hops_of(t: np.ndarray, z: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) of each interval the truth spends in the air."""
    air = z > IN_AIR_M
    out, start = [], None
    for ti, a in zip(t, air):
        if a and start is None:
            start = ti
        elif not a and start is not None:
            out.append((start, ti))
            start = None
    return out


def measure(rig: RigConfig, camera: str, height: float, seed: int, seconds: float) -> dict:
    truth = TruthSampler(seconds)
    tic = time.perf_counter()
    tap = HeightTap()
    res = run_sim(rig, duration=seconds, start_xy=(0.0, 0.0), start_z=height, seed=seed,
                  camera=camera, on_sim=truth, sinks=[tap])
    wall = time.perf_counter() - tic
    lat = rig.camera.latency_s
    recs = [r for r in res.records if r.est is not None and r.est.valid]
    t_out = np.array([r.t + lat for r in recs])
    est = np.array([r.est.z for r in recs])
    real = truth.at(t_out)
    air = real > IN_AIR_M
    err = (est - real)[air] * 1000.0
    # the camera alone: its centre height less the radius is the lowest point's
    t_cap = np.array(sorted(tap.seen))
    z_cap = np.array([tap.seen[t] for t in t_cap]) - rig.ball.radius
    at_cap, then = truth.at(t_cap), truth.at(t_cap + lat)
    cam_now = (z_cap - at_cap)[at_cap > IN_AIR_M] * 1000.0
    cam_held = (z_cap - then)[then > IN_AIR_M] * 1000.0
    dense_t = np.asarray(truth.t)
    dense_z = np.asarray(truth.z)
    apex_rows = []
    for a, b in hops_of(dense_t, dense_z)[1:4]:  # the first "hop" is the drop itself
        inside = (t_out > a) & (t_out < b)
        if inside.any():
            apex_rows.append((float(dense_z[(dense_t > a) & (dense_t < b)].max()) * 1000.0,
                              float(est[inside].max()) * 1000.0))
    modes = [r.est.mode for r in recs]
    return {"frames": int(air.sum()), "rms": _rms(err), "cam_now": _rms(cam_now), "cam_held": _rms(cam_held),
            "worst": float(np.max(np.abs(err))) if err.size else float("nan"), "apex": apex_rows,
            "impacts": modes.count("impact"), "wall": wall}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camera", nargs="+", default=["pixy2"], choices=["pixy2", "opencv"])
    ap.add_argument("--height-mm", type=float, default=80.0)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=1.5)
    args = ap.parse_args()
    rig = RigConfig()
    e = rig.ball.restitution
    h = args.height_mm / 1000.0
    print(f"drop from {args.height_mm:g} mm at the centre, default rig, e = {e:g}, "
          f"{args.seconds:g} s, controller {rig.controller.name}")
    print("| camera | seed | frames in the air | estimate RMS (mm) | estimate worst (mm) | camera at capture RMS (mm) "
          "| camera held RMS (mm) | estimated impacts | apex 1-3: true / estimated (mm) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for camera in args.camera:
        all_err = []
        for seed in range(args.seeds):
            m = measure(rig, camera, h, seed, args.seconds)
            apex = ", ".join(f"{a:.1f} / {b:.1f}" for a, b in m["apex"])
            print(f"| {camera} | {seed} | {m['frames']} | {m['rms']:.2f} | {m['worst']:.2f} | {m['cam_now']:.2f} | "
                  f"{m['cam_held']:.2f} | {m['impacts']} | {apex} |", flush=True)
            all_err.append((m["frames"], m["rms"]))
        n = sum(f for f, _ in all_err)
        pooled = np.sqrt(sum(f * r * r for f, r in all_err) / n) if n else float("nan")
        print(f"| {camera} | all (pooled) | {n} | {pooled:.2f} | | | | | |", flush=True)


if __name__ == "__main__":
    main()
