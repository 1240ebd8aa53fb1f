"""What a steady hop's Pixy2 sightings allow: the rate and the impact time, against the vertical channel's.

Why: through the Pixy2 the bounce decays where the truth holds it, and the estimate's rate in flight and
its predicted impacts are far off. This sets them beside what the sightings themselves carry, away from
the closed loop: a ball bouncing steadily at APEX on a plate that meets it at the impact law's speed
(a sine stroke of one hop's period), seen by each held-out plant's simulated Pixy2 (its noise, its
whole-pixel block sizes, its capture jitter; ``SimPixy2.frame_of``) and measured by the rig's height
stage as the loop measures it. Per plant:

* sightings: each height's error against the truth at its capture (median, RMS);
* bound: the least-squares parabola of known g through the hop's sightings so far, anchored at the
  plate at the true impact (the best those sightings allow: the impact's time given), its speed's
  standard error from the closed form ``sigma / sqrt(sum d^2)`` beside the measured spread;
* the vertical channel (:class:`~ballplate.control.vertical.VerticalEstimator`, as the 3D estimator
  builds it, handed out at the capture), with and without its impact fit;
* per impact, the time each predicts for it from the last sighting a planner's lead (``--lead-ms``) before,
  and every state's rate error; ratios of the channel's median |error| over the bound's.

    python benchmarks/bench_hop_bound.py                 # 6 held-out plants, 60 hops each
    python benchmarks/bench_hop_bound.py --plants 20 --hops 120
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys

import numpy as np

from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.control.controllers.bounce import time_to_fall
from ballplate.control.estimator_3d import height_meas_noise
from ballplate.control.vertical import VerticalEstimator
from ballplate.core.config import G, load_rig
from ballplate.evaluation.bounce_bench import bounce_plant
from ballplate.sim import SimPixy2, SimRig
from ballplate.sim.plant import HELD_OUT_SEEDS
from ballplate.sim.source import SimulatedSource
from ballplate.vision.height import BallHeight
from ballplate.vision.locate import BallLocator
from bench_bounce_oracle import anchored_fit, planner_lead  # benchmarks/, the script's own directory


class SteadyHops:
    """A ball bouncing at ``apex`` for ever: the plate's sine stroke rises at ``V`` through home at each impact.

    The ball leaves at u = sqrt(2 g apex) every T = 2 u / g; the impact law's plate speed is
    V = u (1 - e) / (1 + e), and a stroke ``V T / (2 pi) sin(2 pi t / T)`` passes home at it.
    """

    def __init__(self, apex: float, e: float, t0: float = 0.0):
        self.u = math.sqrt(2.0 * G * apex)
        self.period = 2.0 * self.u / G
        self.speed = self.u * (1.0 - e) / (1.0 + e)
        self.t0 = t0

    def plate(self, t: float) -> tuple[float, float]:
        """(height over home, speed) of the plate at ``t``."""
        w = 2.0 * math.pi / self.period
        return self.speed / w * math.sin(w * (t - self.t0)), self.speed * math.cos(w * (t - self.t0))

    def ball(self, t: float) -> tuple[float, float, float]:
        """(world height of the ball's bottom over home, its world speed, its last impact's time)."""
        k = math.floor((t - self.t0) / self.period)
        t_i = self.t0 + k * self.period
        d = t - t_i
        return self.u * d - 0.5 * G * d * d, self.u - G * d, t_i


def pixy2_heights(rig, seed: int, plant, hops: SteadyHops, n: int,
                  lag: float) -> list[tuple[float, float, float, float, float]]:
    """(capture t, measured height over the commanded plate, true height over the plate, commanded plate z,
    its speed) of ``n`` frames of held-out ``plant`` ``seed``'s Pixy2 (its jitter on the capture times), the
    ball near the plate's centre; the plate trails its command by ``lag`` s, and the height stage measures at
    the commanded pose, as the loop's does."""
    sim = SimRig(rig, seed=seed, start_xy=(0.0, 0.0), plant=plant)
    camera = SimPixy2(sim, seed=seed + 1)
    locator = BallLocator()
    locator.height = BallHeight(choose_mapper(rig, mapping="camera", search=False).mapper,
                                SimulatedSource(sim, camera, ()))
    home = rig.geometry.home_height
    rng = np.random.default_rng([seed, 0xB0B])
    jitter = sim.params.latency_jitter_s
    out = []
    for k in range(1, n + 1):
        t = k * rig.camera.frame_period + max(-0.4 * rig.camera.frame_period,
                                              min(0.4 * rig.camera.frame_period, jitter * rng.standard_normal()))
        bz, _, _ = hops.ball(t)
        over = max(bz - hops.plate(t)[0], 0.0)
        pz, pv = hops.plate(t + lag)  # the command the plate is still catching up with
        x, y = rng.uniform(-0.005, 0.005, 2)  # where the ball lands wanders by a few mm
        obs = camera.frame_of(x, y, (home + hops.plate(t)[0], 0.0, 0.0), over, t)
        locator.pose = (home + pz, 0.0, 0.0)
        locator.locate(obs)
        if obs.z_mm is not None:
            out.append((t, obs.z_mm / 1000.0 - rig.ball.radius, over, pz, pv))
    return out


def channel_states(rig, seen, hop_fit: bool, horizon: float) -> list[tuple[float, float, float]]:
    """(t, ball world z over home, world vz) the vertical channel hands out at each sighting: the state at
    the capture + ``horizon``, its plate held at the capture's speed (as the 3D estimator hands it)."""
    ve = VerticalEstimator(height_meas_noise(rig), latency_s=horizon, restitution=rig.ball.restitution,
                           hop_fit=hop_fit)
    out = []
    for t, h, _, pz, pv in seen:
        s = ve.update(t, h, pz, pv)
        out.append((t + horizon, pz + pv * horizon + s.height, s.vz))
    return out


def anchored_states(seen, hops: SteadyHops, horizon: float) -> list[tuple[float, float, float] | None]:
    """(t, world z over home, world vz) at each sighting's capture + ``horizon`` of the parabola through the
    hop's sightings so far, anchored at the plate at the true impact (carried over an impact inside the
    horizon as the ball truly rebounds: the bound leaves the next impact's law to the truth)."""
    world = [(t, pz + h, pz, pv) for t, h, _, pz, pv in seen]  # as bench_bounce_oracle's anchored_fit takes them
    out = []
    for k, (t, _, _, _) in enumerate(world):
        t_i = hops.ball(t)[2]
        t_s = t + horizon
        fit = anchored_fit(world[:k + 1], t_i, hops.plate(t_i)[0], t, t_s)
        out.append(None if fit is None or hops.ball(t_s)[2] != t_i else (t_s, *fit))
    return out


def errors(states, hops: SteadyHops, lead: float, skip: float) -> tuple[list[float], list[float]]:
    """(world rate errors m/s of every state in flight, predicted - true impact time s from the last state a
    ``lead`` before each impact) after ``skip`` s; the impact predicted as the planner does, the fall to home."""
    rates, timing = [], {}
    for state in states:
        if state is None or state[0] < skip:
            continue
        t_s, z, vz = state
        true_z, true_vz, t_i = hops.ball(t_s)
        if true_z - hops.plate(t_s)[0] <= 0.0:
            continue
        rates.append(vz - true_vz)
        t_next = t_i + hops.period
        if t_s <= t_next - lead:
            timing[t_next] = t_s + time_to_fall(z, vz) - t_next
    return rates, list(timing.values())


def med_abs(values) -> float:
    return statistics.median(abs(v) for v in values) if values else math.nan


def one_plant(rig, seed: int, n_hops: int, apex: float, lead: float, horizon: float, lag: float) -> dict:
    plant = bounce_plant(seed)
    hops = SteadyHops(apex, plant.restitution, t0=0.0)
    seen = pixy2_heights(rig, seed, plant, hops, int(n_hops * hops.period / rig.camera.frame_period), lag)
    skip = 5 * hops.period  # the channel learns the restitution over the first hops
    h_err = [pz + h - hops.ball(t)[0] for t, h, over, pz, _ in seen if over > 0.0]
    sigma = math.sqrt(sum(e * e for e in h_err) / len(h_err))
    fig = {"seed": seed, "e": plant.restitution, "h_median": statistics.median(h_err), "h_rms": sigma}
    for name, states in (("bound", anchored_states(seen, hops, horizon)),
                         ("filter", channel_states(rig, seen, False, horizon)),
                         ("fit", channel_states(rig, seen, True, horizon))):
        rates, timing = errors(states, hops, lead, skip)
        fig[name] = (med_abs(rates), med_abs(timing), statistics.median(rates) if rates else math.nan)
    # the closed form: a lead before the impact the anchored fit has the sightings up to T - lead
    frame = rig.camera.frame_period
    ds = [frame * (k + 0.5) for k in range(int((hops.period - lead - horizon) / frame))]
    fig["closed_form"] = sigma / math.sqrt(sum(d * d for d in ds)) if ds else math.nan
    return fig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=6)
    ap.add_argument("--hops", type=int, default=60)
    ap.add_argument("--apex-mm", type=float, default=30.0)
    ap.add_argument("--lead-ms", type=float, default=None,
                    help="impacts predicted this far ahead (default: the bounce planner's lead, lead_s + late_s)")
    ap.add_argument("--lag-ms", type=float, default=0.0,
                    help="the plate trails the pose the estimator is told by this much (bench bounce measures 17-50 ms)")
    ap.add_argument("--horizon-ms", type=float, default=None,
                    help="each state handed out this far past its capture (default: the rig's camera latency)")
    args = ap.parse_args(argv)
    rig = load_rig("bounce")
    lead = planner_lead("bounce", {}) if args.lead_ms is None else args.lead_ms / 1000.0
    horizon = rig.camera.latency_s if args.horizon_ms is None else args.horizon_ms / 1000.0
    print(f"steady {args.apex_mm:g} mm hops, {args.hops} a plant, the held-out plants' Pixy2; impacts predicted "
          f"{1000 * lead:g} ms ahead, the states {1000 * horizon:.1f} ms past their capture, the plate {args.lag_ms:g} ms "
          f"behind the pose the channel is told; |error| medians (rate mm/s, impact ms); the filter and the impact fit are the "
          f"vertical channel without and with its fit")
    figs = [one_plant(rig, s, args.hops, args.apex_mm / 1000.0, lead, horizon, args.lag_ms / 1000.0) for s in HELD_OUT_SEEDS[:args.plants]]
    for f in figs:
        b, k, x = f["bound"], f["filter"], f["fit"]
        print(f"seed {f['seed']}  e {f['e']:.3f}  heights {1000 * f['h_median']:+5.2f} mm median, {1000 * f['h_rms']:4.2f} RMS"
              f"  | rate: bound {1000 * b[0]:4.0f} (closed form {1000 * f['closed_form']:3.0f} a lead before), "
              f"filter {1000 * k[0]:4.0f} ({1000 * k[2]:+4.0f}), fit {1000 * x[0]:4.0f} ({1000 * x[2]:+4.0f})"
              f"  | impact: bound {1000 * b[1]:5.1f}, filter {1000 * k[1]:5.1f}, fit {1000 * x[1]:5.1f}")
    med = lambda name, i: statistics.median(f[name][i] for f in figs)
    print(f"median plant: rate bound {1000 * med('bound', 0):.0f} mm/s, filter {1000 * med('filter', 0):.0f} "
          f"({med('filter', 0) / med('bound', 0):.2f}x), fit {1000 * med('fit', 0):.0f} ({med('fit', 0) / med('bound', 0):.2f}x); "
          f"impact bound {1000 * med('bound', 1):.1f} ms, filter {1000 * med('filter', 1):.1f} "
          f"({med('filter', 1) / med('bound', 1):.2f}x), fit {1000 * med('fit', 1):.1f} ({med('fit', 1) / med('bound', 1):.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
