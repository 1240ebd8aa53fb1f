"""Simulator speed and accuracy, and inverse/forward kinematics cost per pose.

Prints figures, never asserts. Run: ``python benchmarks/bench_sim.py [--seconds S]``.

* speed: the simulated rig plus the Pixy2 model in a closed loop whose step
  targets change every frame (a PD on the camera's pixels, scalar IK); the
  time inside ``cam.read()`` and ``sim.set_step_targets()`` is the simulator's,
  the rest is the stand-in controller's.
* accuracy: a closed loop on the true state at several internal steps,
  against a 1/1920 s reference.
* kinematics: IK per pose (scalar, full solve, vectorised batch) and FK per
  pose (numpy Newton vs the simulator's warm-started solver).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.geometry.fastkin import FastKinematics
from ballplate.geometry.kinematics import Kinematics
from ballplate.sim import SimPixy2, SimRig
from ballplate.vision.locate import BallLocator


def closed_loop(rig: RigConfig, seconds: float, randomize: bool = False):
    """PD on pixels -> tilt -> scalar IK -> step targets, every frame. Returns timings."""
    kin = Kinematics(rig)
    sim = SimRig(rig, seed=3, start_xy=(0.10, -0.05), randomize=randomize)
    cam = SimPixy2(sim, seed=4)
    fk = FastKinematics(kin)
    locator = BallLocator()
    m_per_px = 0.44 / rig.camera.focal_px
    home = kin.home_height
    spd = rig.stepper.steps_per_deg
    origin = math.degrees(kin.motor_origin)
    prev = None
    t_sim = 0.0
    t_all0 = time.process_time()
    n = int(round(seconds * rig.camera.fps))
    for _ in range(n):
        t0 = time.process_time()
        obs = cam.read()
        t_sim += time.process_time() - t0
        locator.locate(obs)
        if obs.pixel is not None:
            x = (obs.pixel[1] - 104.0) * m_per_px
            y = (obs.pixel[0] - 158.0) * m_per_px
            vx, vy = (0.0, 0.0) if prev is None else ((x - prev[0]) * 60.0, (y - prev[1]) * 60.0)
            prev = (x, y)
            pitch = max(-0.1, min(0.1, -(0.6 * x + 0.35 * vx)))
            roll = max(-0.1, min(0.1, (0.6 * y + 0.35 * vy)))
        angles = fk.ik_jac(home, roll if obs.pixel is not None else 0.0,
                           pitch if obs.pixel is not None else 0.0)[0]
        steps = [int(math.floor((origin - math.degrees(a)) * spd + 0.5)) for a in angles]
        t0 = time.process_time()
        sim.set_step_targets(steps)
        t_sim += time.process_time() - t0
    t_all = time.process_time() - t_all0
    s = sim.state
    return t_sim, t_all, n, s, sim.max_friction_needed


def truth_loop_run(rig: RigConfig, dt: float, seconds: float) -> np.ndarray:
    """A PD on the true state, full IK every frame; the ball path at each frame."""
    kin = Kinematics(rig)
    sim = SimRig(rig, start_xy=(0.10, -0.05), dt=dt)
    out = []
    for k in range(1, int(round(seconds * rig.camera.fps)) + 1):
        sim.advance_to(k * rig.camera.frame_period)
        s = sim.state
        out.append((s.x, s.y))
        pitch = max(-0.1, min(0.1, -(0.6 * s.x + 0.35 * s.vx)))
        roll = max(-0.1, min(0.1, 0.6 * s.y + 0.35 * s.vy))
        sim.set_step_targets([int(v) for v in kin.solve(kin.home_height, roll, pitch).steps])
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per speed run")
    args = ap.parse_args()
    rig = RigConfig()

    t0 = time.process_time()
    import scipy.optimize  # noqa: F401  the flight solver's root finder, imported at a run's first landing
    print(f"== one-time import of scipy.optimize (a run pays it at its first landing): "
          f"{(time.process_time() - t0) * 1000:.0f} ms, not counted below ==")
    print("== speed: sim + Pixy2 model, step targets every frame (60 fps) ==")
    glitchy = rig.replace(camera=dataclasses.replace(rig.camera, dropout_rate=0.1,
                                                     false_blob_rate=0.05))
    for label, r, rnd in [("default rig", rig, False), ("default rig, randomize", rig, True),
                          ("10% dropouts, 5% blobs", glitchy, False)]:
        t_sim, t_all, n, s, mu_need = closed_loop(r, args.seconds, rnd)
        sim_s = n / r.camera.fps
        print(f"{label:24s} {sim_s:5.1f} s simulated: sim+camera {t_sim * 1000:7.1f} ms "
              f"= {sim_s / t_sim:6.0f}x real time; with stand-in controller "
              f"{sim_s / t_all:5.0f}x; final |r| {math.hypot(s.x, s.y) * 1000:5.1f} mm, "
              f"lost={s.lost}, friction needed {mu_need:.3f}")

    print("\n== accuracy vs internal step dt (closed loop on the truth, 5 s, "
          "vs dt = 1/1920 s) ==")
    for mu in (0.0, rig.ball.rolling_resistance):
        r = rig.replace(ball=dataclasses.replace(rig.ball, rolling_resistance=mu))
        ref = truth_loop_run(r, 1 / 1920, 5.0)
        for dt in (1 / 60, 1 / 120, 1 / 240, 1 / 480):
            err = np.hypot(*(truth_loop_run(r, dt, 5.0) - ref).T)
            print(f"rolling resistance {mu:.3f}, dt = 1/{round(1 / dt):3d} s: ball path error "
                  f"max {err.max() * 1e6:7.1f} um, rms {np.sqrt(np.mean(err ** 2)) * 1e6:7.1f} um")

    print("\n== inverse kinematics per pose ==")
    kin = Kinematics(rig)
    fk = FastKinematics(kin)
    rng = np.random.default_rng(0)
    N = 20000
    roll = rng.uniform(-0.1, 0.1, N)
    pitch = rng.uniform(-0.1, 0.1, N)
    h = np.full(N, kin.home_height)
    rl, pl = roll.tolist(), pitch.tolist()
    t0 = time.process_time()
    for a, b in zip(rl, pl):
        fk.ik_jac(kin.home_height, a, b)
    t_scalar = (time.process_time() - t0) / N
    t0 = time.process_time()
    for a, b in zip(rl[:2000], pl[:2000]):
        kin.solve(kin.home_height, a, b)
    t_solve = (time.process_time() - t0) / 2000
    t0 = time.process_time()
    kin.solve_batch(h, roll, pitch)
    t_batch = (time.process_time() - t0) / N
    t0 = time.process_time()
    for i in range(500):
        kin.solve_batch(h[i:i + 1], roll[i:i + 1], pitch[i:i + 1])
    t_batch1 = (time.process_time() - t0) / 500
    print(f"scalar IK (fastkin, + Jacobian) {t_scalar * 1e6:5.2f} us/pose")
    print(f"full Kinematics.solve        {t_solve * 1e6:8.2f} us/pose")
    print(f"solve_batch, N={N}       {t_batch * 1e6:8.3f} us/pose  "
          f"({t_scalar / t_batch:5.1f}x faster than scalar)")
    print(f"solve_batch, N=1             {t_batch1 * 1e6:8.2f} us/pose")

    print("\n== forward kinematics per pose ==")
    angles = [fk.ik_jac(kin.home_height, a, b)[0] for a, b in zip(rl[:500], pl[:500])]
    t0 = time.process_time()
    for th in angles:
        kin.forward(th)
    t_np = (time.process_time() - t0) / len(angles)
    # warm start as in the simulator: neighbouring poses 1 ms of full-speed motion apart
    path = [fk.ik_jac(kin.home_height, 0.05 * math.sin(i / 300), 0.05 * math.cos(i / 300))[0]
            for i in range(2000)]
    q, inv = fk.forward(path[0], (kin.home_height, 0.0, 0.0))
    prev = path[0]
    worst = 0.0
    t0 = time.process_time()
    for th in path[1:]:
        q, inv = fk.forward(th, q, prev, inv)
        prev = th
    t_fast = (time.process_time() - t0) / (len(path) - 1)
    for th in path[::100]:
        q_ref = kin.forward(th)
        q_f, _ = fk.forward(th, (kin.home_height, 0.0, 0.0))
        worst = max(worst, max(abs(a - b) for a, b in zip(q_ref, q_f)))
    print(f"Kinematics.forward (numpy)   {t_np * 1e6:8.1f} us/pose")
    print(f"sim warm-started FK          {t_fast * 1e6:8.1f} us/pose "
          f"({t_np / t_fast:5.1f}x faster), max difference {worst:.1e}")


if __name__ == "__main__":
    main()
