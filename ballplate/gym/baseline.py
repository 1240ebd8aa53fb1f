"""The score a learned policy has to beat: a registry controller driving the env through its actions.

    python -m ballplate.gym.baseline                       the LQR on held-out plants 0-9
    python -m ballplate.gym.baseline --controller pid --plants 20 --duration 6
    python -m ballplate.gym.baseline --env bounce          the bounce controller on the bounce env

A controller decides each step from ``info["state"]`` and ``info["ref"]`` (the
full-precision estimate the observation is read from), so the episode is the one
``balance --sim`` runs with that controller; the zero policy (the plate held level)
is printed beside it.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from ballplate.control.registry import make_controller
from ballplate.core.config import load_rig
from ballplate.core.errors import BallplateError
from ballplate.gym.balance import BalanceEnv
from ballplate.gym.bounce import BounceEnv


@dataclass(frozen=True)
class Episode:
    """One episode's return, length, how it ended and the ball's true distance from the reference at the end."""

    ret: float
    steps: int
    stop: str
    final_error_m: float
    hops: int = 0  # hops judged (the bounce env's info["hop_apex"])
    hop_ret: float = 0.0  # the reward of those steps


def drive(env: BalanceEnv, policy, options: dict | None = None, seed: int | None = None) -> Episode:
    """Run one episode with ``policy(obs, info) -> (roll, pitch)``."""
    obs, info = env.reset(seed=seed, options=options)
    total, steps, hops, hop_ret = 0.0, 0, 0, 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        total += reward
        steps += 1
        if "hop_apex" in info and not terminated:
            hops += 1
            hop_ret += reward
        if terminated or truncated:
            truth = env.loop.sim.state
            ref = info["ref"]
            return Episode(total, steps, info["stop"], math.hypot(truth.x - ref.x, truth.y - ref.y), hops,
                           hop_ret)


def controller_policy(controller):
    """A registry controller as a policy: it acts on the estimate and the reference in ``info``."""
    def policy(obs, info):
        cmd = controller.update(info["t"], info["state"], info["ref"])
        return cmd.roll, cmd.pitch

    return policy


def pose_policy(controller, home: float):
    """A heave controller (``bounce``) as a policy for the bounce env: its tilt and plate height, ``home``
    (m) when it leaves the height to the rig."""
    def policy(obs, info):
        cmd = controller.update(info["t"], info["state"], info["ref"])
        return cmd.roll, cmd.pitch, cmd.height(home)

    return policy


def level_policy(obs, info):
    """The plate held level: what a policy that learned nothing does."""
    return 0.0, 0.0


ENVS = {"balance": BalanceEnv, "bounce": BounceEnv}
DEFAULT_CONTROLLER = {"balance": "lqr", "bounce": "bounce"}
DEFAULT_RIG = {"balance": None, "bounce": "bounce"}


def held_out_scores(name: str, plants: int, duration_s: float, rig=None, env_name: str = "balance") -> dict:
    """Mean return and losses on held-out plants 0..plants-1 of ``name`` and of the level plate."""
    rig = rig if rig is not None else load_rig(DEFAULT_RIG[env_name])
    make_env, home = ENVS[env_name], rig.geometry.home_height
    rows = {}
    for label in (name, "level"):
        episodes, tic = [], time.perf_counter()
        for k in range(plants):
            if label == "level":
                env = make_env(rig, duration_s=duration_s)
                policy = level_policy if env_name == "balance" else (lambda obs, info: (0.0, 0.0, home))
            else:
                controller = make_controller(name, rig, rig.control_period)
                env = make_env(rig, duration_s=duration_s, estimator_params=controller.estimator_options())
                policy = controller_policy(controller) if env_name == "balance" else pose_policy(controller, home)
            episodes.append(drive(env, policy, {"plant": "held-out", "index": k}))
            env.close()
        wall = time.perf_counter() - tic
        rows[label] = {"mean_return": float(np.mean([e.ret for e in episodes])),
                       "lost": sum(e.stop == "ball lost" for e in episodes),
                       "median_final_error_mm": float(np.median([e.final_error_m for e in episodes])) * 1000,
                       "reward_per_hop": sum(e.hop_ret for e in episodes) / max(sum(e.hops for e in episodes), 1),
                       "steps_per_s": sum(e.steps for e in episodes) / wall}
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ballplate.gym.baseline", description=__doc__.split("\n")[0])
    parser.add_argument("--env", choices=tuple(ENVS), default="balance", help="the task (default: balance)")
    parser.add_argument("--controller", default=None,
                        help="a registered controller (default: lqr; bounce with --env bounce)")
    parser.add_argument("--plants", type=int, default=10, help="held-out plants 0..N-1 (default: 10)")
    parser.add_argument("--duration", type=float, default=6.0, help="episode length, s (default: 6)")
    args = parser.parse_args(argv)
    try:
        if not 1 <= args.plants <= 10_000:
            raise BallplateError(f"--plants must be in [1, 10000], got {args.plants}")
        name = args.controller or DEFAULT_CONTROLLER[args.env]
        rows = held_out_scores(name, args.plants, args.duration, env_name=args.env)
    except BallplateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    steps = round(args.duration * load_rig(DEFAULT_RIG[args.env]).camera.fps)
    bound = f"return <= {steps}" if args.env == "balance" else "reward <= 1 a hop"
    print(f"{args.plants} held-out plants, {args.duration:g} s episodes (at most {steps} steps, {bound})")
    for label, row in rows.items():
        hop = f"  {row['reward_per_hop']:5.2f} a hop" if args.env == "bounce" else ""
        print(f"  {label:10s} mean return {row['mean_return']:7.1f}{hop}  lost {row['lost']:3d}  "
              f"median final error {row['median_final_error_mm']:6.2f} mm  {row['steps_per_s']:6.0f} steps/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
