"""``ballplate/Balance-v0``: hold the ball at the reference on the simulated rig, as a Gymnasium environment.

A policy here replaces the controller and nothing else: each step is one control
update of ``balance --sim``'s own loop (:mod:`ballplate.gym.stepped_loop`), so a
policy trained on it meets the same camera model, estimator, safety stage,
steppers and plants that the benchmark judges controllers on.
"""

from __future__ import annotations

import math
import weakref
from numbers import Integral

import gymnasium as gym
import numpy as np

from ballplate.control.bounds import STEP_M
from ballplate.core.config import RigConfig, load_rig
from ballplate.core.errors import BallplateError
from ballplate.core.types import TiltCommand
from ballplate.evaluation.simulate import SIM_CAMERAS
from ballplate.gym.stepped_loop import Decision, SteppedLoop
from ballplate.pipeline.records import StopReason
from ballplate.sim.plant import HELD_OUT_SEEDS, TUNING_SEEDS, Plant, load_plant, random_plant

PLANT_CHOICES = ("default", "ideal", "random", "held-out")
DISTANCE_WEIGHT = 0.9  # reward: share of the squared distance from the reference (in plate radii)
TILT_WEIGHT = 0.1  # reward: share of the squared commanded tilt (in max tilts)
START_RADIUS_SHARE = 0.5  # a drawn start lies within this share of the plate radius
OBS_NAMES = ("x", "y", "vx", "vy", "ref_x", "ref_y")
OBSERVATIONS = ("state", "pixels")


class EnvError(BallplateError):
    """A reset option or an action the environment cannot take."""


def step_reward(distance_m: float, tilt: TiltCommand, plate_radius: float, max_tilt: float) -> float:
    """``1 - 0.9 (d/R)^2 - 0.1 (|tilt|/max_tilt)^2``: in [0, 1] while the ball is on the plate."""
    d = min(distance_m / plate_radius, 1.0)
    a = min(math.hypot(tilt.roll, tilt.pitch) / max_tilt, 1.0)
    return 1.0 - DISTANCE_WEIGHT * d * d - TILT_WEIGHT * a * a


class BalanceEnv(gym.Env):
    """The ball on the simulated plate; the agent commands the plate's tilt once per control period.

    Observation, ``observation="state"`` (the default; ``float64``, shape 6)
        ``[x, y, vx, vy, ref_x, ref_y]``: the ball as the loop's Kalman estimator sees it
        (plate frame, m and m/s: predicted over the latency, from the simulated camera's
        noisy, late, sometimes missing blocks, never the simulator's truth) and the
        reference it is to follow (m). Positions are bounded by twice the plate radius,
        speeds by 10 m/s, for the space; the estimate itself is not clipped.
    Observation, ``observation="pixels"`` (``uint8``, shape (height, width, 3))
        The frame the simulated OpenCV camera rendered (the camera's latency, motion blur
        and noise included) that the loop's tracker located the ball in, at the rig
        config's image size; the camera is then ``"opencv"`` (about 0.1 to 0.3 s a step).
        ``info`` still holds the estimate and the reference.
    Action (``float32``, shape 2)
        ``[roll, pitch]`` (rad), the plate command. It goes through the loop's own safety
        stage, as a controller's does: clipped to ``loop.max_tilt_deg`` along its own
        direction, then to the tilt-rate limit and the workspace; a non-finite action is
        a controller fault there, which levels the plate and ends the episode.
    Reward
        Per step, with the ball on the plate, ``1 - 0.9 (d/R)^2 - 0.1 (|tilt|/max_tilt)^2``
        in [0, 1]: ``d`` the true (simulator's) distance of the ball from the reference
        after the step, ``R`` the plate radius, ``tilt`` the command that left the safety
        stage. The step the ball leaves the plate earns 0 and ends the episode, so a
        lost ball forfeits every later step's reward.
    Step
        One control update of the loop (1/60 s on the default rig). While the loop has not
        seen the ball for 0.5 s it levels the plate by itself, asking no controller, as in
        ``balance --sim``; a step then lasts until the next update it asks for (``info["t"]``).
    Episode
        ``terminated`` when the ball leaves the plate (or the loop's health stage or
        safety stage ends the run); ``truncated`` after ``duration_s`` simulated seconds.
        ``info["stop"]`` is the loop's stop reason then.
    Reset options
        ``plant``: ``"default"`` (the default plant: a real loop's latency, jitter and
        transport delay), ``"ideal"``, ``"random"`` (drawn from the tuning seeds with the
        reset's generator), ``"held-out"`` with ``index`` k (the benchmark's held-out plant
        k: its seed also seeds the sensor noise and the ball starts 100 mm out at rest, as
        in ``bench control --held-out-plants``), or a :class:`~ballplate.sim.plant.Plant`.
        ``start``: (x, y) m, the ball at rest there (default: drawn within half the
        radius). ``noise_seed``: the sensor noise's seed (default: drawn).
    """

    metadata = {"render_modes": []}

    def __init__(self, rig: RigConfig | str | None = None, plant: str | Plant = "default",
                 duration_s: float = 10.0, camera: str | None = None, estimator_params: dict | None = None,
                 trajectory=None, observation: str = "state"):
        self.rig = rig if isinstance(rig, RigConfig) else load_rig(rig)
        if observation not in OBSERVATIONS:
            raise EnvError(f"unknown observation '{observation}' (known: {', '.join(OBSERVATIONS)})")
        camera = camera or ("opencv" if observation == "pixels" else "pixy2")
        if observation == "pixels" and camera != "opencv":
            raise EnvError(f"pixels need the 'opencv' camera (the '{camera}' model gives blocks, not frames)")
        if camera not in SIM_CAMERAS:
            raise EnvError(f"unknown simulated camera '{camera}' (known: {', '.join(SIM_CAMERAS)})")
        if isinstance(duration_s, bool) or not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s)
                                                and duration_s > 0):
            raise EnvError(f"duration_s must be a positive number of seconds, got {duration_s!r}")
        self._check_plant(plant)
        self.plant = plant
        self.duration_s = float(duration_s)
        self.camera = camera
        self.observation = observation
        self.estimator_params = dict(estimator_params or {})
        self.trajectory = trajectory
        self.radius = self.rig.geometry.plate_radius
        self.max_tilt = math.radians(self.rig.loop.max_tilt_deg)
        bound = np.array([2 * self.radius, 2 * self.radius, 10.0, 10.0, 2 * self.radius, 2 * self.radius])
        if observation == "pixels":
            self.observation_space = self._pixel_space()
        else:
            self.observation_space = gym.spaces.Box(-bound, bound, dtype=np.float64)
        self.action_space = gym.spaces.Box(-self.max_tilt, self.max_tilt, shape=(2,), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": self.rig.camera.fps}
        self.loop: SteppedLoop | None = None
        self._finalizer = None

    # ------------------------------------------------------------ options
    @staticmethod
    def _check_plant(plant) -> None:
        if not (isinstance(plant, Plant) or (isinstance(plant, str) and plant in PLANT_CHOICES)):
            raise EnvError(f"plant must be a Plant or one of {', '.join(PLANT_CHOICES)}, got {plant!r}")

    def _episode(self, options: dict) -> tuple[Plant, int, tuple[float, float]]:
        """(plant, noise seed, start) of the episode the reset options ask for."""
        known = {"plant", "index", "start", "noise_seed"}
        unknown = sorted(set(options) - known)
        if unknown:
            raise EnvError(f"unknown reset option '{unknown[0]}' (known: {', '.join(sorted(known))})")
        kind = options.get("plant", self.plant)
        self._check_plant(kind)
        rng = self.np_random
        start = None
        noise_seed = int(rng.integers(0, 2**31 - 1))
        if isinstance(kind, Plant):
            plant = kind
        elif kind == "held-out":
            index = options.get("index")
            if not isinstance(index, Integral) or not 0 <= index < len(HELD_OUT_SEEDS):
                raise EnvError(f"plant 'held-out' needs an integer index in [0, {len(HELD_OUT_SEEDS)}), "
                               f"got {index!r}")
            noise_seed = HELD_OUT_SEEDS[int(index)]
            plant = self._plant_of_seed(noise_seed)
            start = (STEP_M, 0.0)
        elif kind == "random":
            plant = self._plant_of_seed(int(rng.integers(TUNING_SEEDS.start, TUNING_SEEDS.stop)))
        else:
            plant = load_plant(kind)
        if "index" in options and kind != "held-out":
            raise EnvError("reset option 'index' is for plant 'held-out'")
        if "noise_seed" in options:
            noise_seed = options["noise_seed"]
            if not isinstance(noise_seed, Integral) or noise_seed < 0:
                raise EnvError(f"noise_seed must be a non-negative integer, got {noise_seed!r}")
        if "start" in options:
            start = self._start(options["start"])
        elif start is None:
            r = START_RADIUS_SHARE * self.radius * math.sqrt(rng.random())
            angle = 2 * math.pi * rng.random()
            start = (r * math.cos(angle), r * math.sin(angle))
        return plant, int(noise_seed), start

    @staticmethod
    def _plant_of_seed(seed: int) -> Plant:
        """The random plant of ``seed`` (a tuning or held-out seed)."""
        return random_plant(seed)

    def _make_loop(self, plant: Plant, noise_seed: int, start: tuple[float, float]) -> SteppedLoop:
        """The episode's run of the loop."""
        return SteppedLoop(self.rig, self.duration_s, start, noise_seed, plant=plant, camera=self.camera,
                           trajectory=self.trajectory, estimator_params=self.estimator_params)

    def _start(self, value) -> tuple[float, float]:
        try:
            x, y = (float(v) for v in value)
        except (TypeError, ValueError):
            raise EnvError(f"start must be (x, y) in m, got {value!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)) or math.hypot(x, y) >= self.radius:
            raise EnvError(f"start {value!r} is not on the plate (radius {self.radius * 1000:.1f} mm)")
        return x, y

    # ------------------------------------------------------------ the API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        plant, noise_seed, start = self._episode(dict(options or {}))
        self.close()
        self.loop = self._make_loop(plant, noise_seed, start)
        self._finalizer = weakref.finalize(self, self.loop.close)
        decision = self.loop.pending
        if decision is None:  # a run that ended before its first update
            raise EnvError(f"the run ended before its first control update: {self.loop.ended.result.message}")
        info = {"plant": plant.name, "noise_seed": noise_seed, "start": start, **self._decision_info(decision)}
        return self._observe(decision.state, decision.ref), info

    def step(self, action):
        if self.loop is None or self.loop.pending is None:
            raise EnvError("step() needs a reset() first (and again after the episode ended)")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise EnvError(f"action must be [roll, pitch] in rad, got shape {a.shape}")
        loop = self.loop
        decision = loop.act(TiltCommand(float(a[0]), float(a[1])))
        tilt = loop.pipeline.last_tilt
        if decision is not None:
            truth = loop.sim.state
            reward = step_reward(math.hypot(truth.x - decision.ref.x, truth.y - decision.ref.y), tilt,
                                 self.radius, self.max_tilt)
            return self._observe(decision.state, decision.ref), reward, False, False, self._decision_info(decision)
        result = loop.ended.result
        last = result.records[-1]
        lost = result.stop.reason is StopReason.BALL_LOST
        truth = loop.sim.state
        ref = last.ref
        reward = 0.0 if lost else step_reward(math.hypot(truth.x - ref.x, truth.y - ref.y), tilt,
                                               self.radius, self.max_tilt)
        truncated = result.stop.reason is StopReason.DURATION
        info = {"stop": result.stop.reason.value, "message": result.message, "t": last.t_cmd,
                "state": last.est, "ref": ref}
        return self._observe(last.est, ref), reward, not truncated, truncated, info

    def close(self):
        if self._finalizer is not None:
            self._finalizer()  # ends the loop's thread once
            self._finalizer = None
        self.loop = None

    # ------------------------------------------------------------ helpers
    def _observe(self, state, ref) -> np.ndarray:
        if self.observation == "pixels":
            return self._frame()
        return np.array([state.x, state.y, state.vx, state.vy, ref.x, ref.y], dtype=np.float64)

    def _frame(self) -> np.ndarray:
        """The frame the loop last located the ball in, as a copy: the policy may keep it."""
        return np.array(self.loop.tap.frame, dtype=np.uint8)

    def _pixel_space(self) -> gym.spaces.Box:
        """The rendered frame's space: the rig config's image size, three channels (BGR, as OpenCV's)."""
        shape = (self.rig.camera.height_px, self.rig.camera.width_px, 3)
        return gym.spaces.Box(0, 255, shape=shape, dtype=np.uint8)

    @staticmethod
    def _decision_info(decision: Decision) -> dict:
        """The full estimate (validity, bias) and reference the observation was read from."""
        return {"t": decision.t, "state": decision.state, "ref": decision.ref, "valid": decision.state.valid}
