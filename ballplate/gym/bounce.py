"""``ballplate/Bounce-v0``: keep the ball bouncing to an asked apex over the reference, as a Gymnasium environment.

The balance environment's loop (:mod:`ballplate.gym.stepped_loop`) with the ball in
flight: the ``bounce`` rig profile, the ball dropped from the apex as in
``balance --sim --bounce``, the 3D estimator's height and vertical speed in the
observation (or the OpenCV camera's frames, where the height shows as the ball's size),
and the plate's height in the action. A policy replaces the
``bounce`` controller and nothing else.
"""

from __future__ import annotations

import math
from numbers import Real

import gymnasium as gym
import numpy as np

from ballplate.control.heave_bounds import bounce_feasibility
from ballplate.core.config import RigConfig
from ballplate.core.types import PoseCommand
from ballplate.evaluation.bounce_bench import bounce_plant
from ballplate.geometry.kinematics import Kinematics, heave_range
from ballplate.gym.balance import BalanceEnv, EnvError
from ballplate.gym.stepped_loop import SteppedLoop
from ballplate.pipeline.records import StopReason
from ballplate.sim.plant import Plant

DEFAULT_APEX_MM = 30.0
LANDING_WEIGHT = 1.0  # reward: share of the landing distance from the reference (in plate radii)
LOST_PENALTY = -10.0  # reward of the step the ball leaves the plate
HEIGHT_BOUND_M = 1.0  # observation space: the estimated height is within this (m)
SPEED_BOUND_M_S = 10.0
OBS_NAMES = ("x", "y", "vx", "vy", "z", "vz", "ref_x", "ref_y", "ref_apex")


def hop_reward(hop_apex_m: float, apex_m: float, landing_m: float, plate_radius: float) -> float:
    """``1 - min(|apex error| / apex, 1) - min(d / R, 1)`` for one hop: in [-1, 1], 1 for a hop to
    the asked apex landing on the reference."""
    return (1.0 - min(abs(hop_apex_m - apex_m) / apex_m, 1.0)
            - LANDING_WEIGHT * min(landing_m / plate_radius, 1.0))


class BounceEnv(BalanceEnv):
    """The ball bouncing on the simulated plate; the agent commands tilt and height once per control period.

    Observation, ``observation="state"`` (the default; ``float64``, shape 9)
        ``[x, y, vx, vy, z, vz, ref_x, ref_y, ref_apex]``: the ball as the loop's 3D Kalman
        estimator sees it (plate frame, m and m/s; ``z`` the ball's lowest point above the
        plate, ``vz`` its rate, both measured from the simulated camera's ball size), the
        reference it is to land on (m) and the apex asked (m: the reference's, else
        ``apex_mm``). The estimate itself is not clipped.
    Observation, ``observation="pixels"`` (``uint8``, shape (height, width, 3))
        As in the balance environment: the frame the simulated OpenCV camera rendered and the
        loop's tracker located the ball in, at the rig config's image size; the camera is then
        ``"opencv"``. The camera looks down on the plate, so the height shows as size: the ball
        is drawn in the air at its true height, nearer the camera and so larger, its shadow
        left on the plate. ``info`` still holds the 3D estimate and the reference.
    Action (``float32``, shape 3)
        ``[roll, pitch, heave]``: the tilt (rad) and the plate height (m) to command, the
        height bounded by the rig's heave stroke (``low_height``..``high_height``, the
        safety stage's). The loop's safety stage takes it as a controller's
        :class:`~ballplate.core.types.PoseCommand`: the tilt clipped and rate-limited as in
        the balance environment, the height clipped to the stroke and moved at most the heave
        speed limit per period; a non-finite action levels the plate and ends the episode.
    Reward
        0 on a step with no impact. The step a hop ends (the simulator counted an impact),
        ``1 - min(|a - apex| / apex, 1) - min(d / R, 1)`` in [-1, 1]: ``a`` the hop's highest
        true height above the plate (sampled at the control updates), ``apex`` the asked
        one, ``d`` the true distance of the landing from the reference, ``R`` the plate
        radius. The drop is the first hop. The step the ball leaves the plate earns -10 and
        ends the episode. A ball left at rest earns nothing more.
    Step, episode
        As :class:`~ballplate.gym.balance.BalanceEnv` (one control update; terminated when
        the ball is lost, truncated after ``duration_s``).
    Reset options
        Those of :class:`~ballplate.gym.balance.BalanceEnv`, the random and held-out plants
        with a ping-pong ball's restitution (those ``bench bounce`` draws); ``start`` is where
        the ball is dropped from (default: the plate's centre, also for a held-out plant).
    """

    def __init__(self, rig: RigConfig | str | None = "bounce", plant: str | Plant = "default",
                 duration_s: float = 10.0, camera: str | None = None, estimator_params: dict | None = None,
                 trajectory=None, apex_mm: float = DEFAULT_APEX_MM, observation: str = "state"):
        super().__init__(rig, plant=plant, duration_s=duration_s, camera=camera,
                         estimator_params=estimator_params, trajectory=trajectory, observation=observation)
        room = self.rig.camera.height_mm - self.rig.ball.diameter_mm
        if isinstance(apex_mm, bool) or not (isinstance(apex_mm, Real) and math.isfinite(apex_mm)
                                             and 0.0 < apex_mm < room):
            raise EnvError(f"apex_mm must be a height in (0, {room:g}) mm (below the camera), got {apex_mm!r}")
        self.apex = float(apex_mm) / 1000.0
        bounce_feasibility(self.rig, self.rig.ball.restitution, self.apex).require()
        self.low_height, self.high_height = heave_range(self.rig, Kinematics(self.rig))
        r2 = 2 * self.radius
        bound = np.array([r2, r2, SPEED_BOUND_M_S, SPEED_BOUND_M_S, HEIGHT_BOUND_M, SPEED_BOUND_M_S, r2, r2,
                          HEIGHT_BOUND_M])
        self.observation_space = (self._pixel_space() if observation == "pixels"
                                  else gym.spaces.Box(-bound, bound, dtype=np.float64))
        low = np.array([-self.max_tilt, -self.max_tilt, self.low_height], dtype=np.float32)
        high = np.array([self.max_tilt, self.max_tilt, self.high_height], dtype=np.float32)
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._impacts = 0
        self._hop_top = 0.0

    # ------------------------------------------------------------ the episode
    @staticmethod
    def _plant_of_seed(seed: int) -> Plant:
        return bounce_plant(seed)

    def _episode(self, options: dict):
        plant, noise_seed, start = super()._episode(options)
        return plant, noise_seed, (start if "start" in options else (0.0, 0.0))

    def _make_loop(self, plant: Plant, noise_seed: int, start: tuple[float, float]) -> SteppedLoop:
        return SteppedLoop(self.rig, self.duration_s, start, noise_seed, plant=plant, camera=self.camera,
                           trajectory=self.trajectory, estimator_params=self.estimator_params,
                           start_z=self.apex, measure_height=True)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        truth = self.loop.sim.state
        # the loop's first update comes a period into the drop: the first hop's top is the drop height
        self._impacts, self._hop_top = truth.impacts, max(truth.z, self.apex)
        return obs, info

    def step(self, action):
        if self.loop is None or self.loop.pending is None:
            raise EnvError("step() needs a reset() first (and again after the episode ended)")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (3,):
            raise EnvError(f"action must be [roll, pitch, heave] in rad, rad, m, got shape {a.shape}")
        loop = self.loop
        decision = loop.act(PoseCommand(float(a[0]), float(a[1]), float(a[2])))
        truth = loop.sim.state
        if decision is not None:
            state, ref, info = decision.state, decision.ref, self._decision_info(decision)
        else:
            result = loop.ended.result
            last = result.records[-1]
            state, ref = last.est, last.ref
            info = {"stop": result.stop.reason.value, "message": result.message, "t": last.t_cmd,
                    "state": state, "ref": ref}
        reward = 0.0
        if truth.impacts > self._impacts:  # a hop ended in this step: judge it
            info["hop_apex"] = self._hop_top
            reward = hop_reward(self._hop_top, self._apex_of(ref), math.hypot(truth.x - ref.x, truth.y - ref.y),
                                self.radius)
            self._impacts, self._hop_top = truth.impacts, truth.z
        self._hop_top = max(self._hop_top, truth.z)
        info["impacts"] = truth.impacts
        if decision is not None:
            return self._observe(state, ref), reward, False, False, info
        if loop.ended.result.stop.reason is StopReason.BALL_LOST:
            reward = LOST_PENALTY
        truncated = loop.ended.result.stop.reason is StopReason.DURATION
        return self._observe(state, ref), reward, not truncated, truncated, info

    # ------------------------------------------------------------ helpers
    def _apex_of(self, ref) -> float:
        return self.apex if ref.apex is None else ref.apex

    def _observe(self, state, ref) -> np.ndarray:
        if self.observation == "pixels":
            return self._frame()
        return np.array([state.x, state.y, state.vx, state.vy, state.z, state.vz, ref.x, ref.y,
                         self._apex_of(ref)], dtype=np.float64)
