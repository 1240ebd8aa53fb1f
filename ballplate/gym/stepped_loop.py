"""The simulated closed loop of ``balance --sim``, paused at every control update for an outside decision.

The environment must not re-implement the loop: its physics, perception,
estimator, safety stage and actuator have to be the ones a simulated run uses,
or a policy trained on it learns another rig. So the one
:class:`~ballplate.pipeline.loop.Pipeline` runs unchanged in a worker thread,
with a controller (:class:`HandoffController`) that hands each update's
estimated state to the caller and waits for the tilt to command. The two
threads strictly alternate (one waits while the other runs), so a run is as
deterministic as ``run_sim``.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass

from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.control.base import Controller
from ballplate.control.estimator_3d import with_height
from ballplate.control.registry import make_estimator
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError
from ballplate.core.types import BallState, Reference, TiltCommand
from ballplate.evaluation.simulate import resting_height_calibration, sees_height, sim_camera
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import RunResult, Stop, StopReason
from ballplate.sim import SimRig
from ballplate.sim.actuator import SimActuator
from ballplate.sim.plant import Plant
from ballplate.sim.source import SimulatedSource
from ballplate.vision.height import BallHeight


class LoopClosed(BallplateError):
    """The caller closed the run; raised inside the loop's controller call to end it."""


@dataclass(frozen=True)
class Decision:
    """What the controller is asked to act on at one control update."""

    t: float
    state: BallState
    ref: Reference


@dataclass(frozen=True)
class Ended:
    """The run is over: its result (records, metrics, why it stopped), or the error under it."""

    result: RunResult | None
    error: BaseException | None = None


class HandoffController(Controller):
    """A controller whose decisions are made outside the loop, one update at a time."""

    name = "handoff"
    description = "hands the estimated state out and commands the tilt it is given back"

    def __init__(self, rig: RigConfig, dt: float, to_caller: queue.Queue, from_caller: queue.Queue,
                 estimator_params: dict | None = None):
        super().__init__(rig, dt)
        self._to_caller = to_caller
        self._from_caller = from_caller
        self._estimator_params = dict(estimator_params or {})

    def estimator_options(self) -> dict:
        return dict(self._estimator_params)

    def update(self, t: float, state: BallState, ref: Reference) -> TiltCommand:
        self._to_caller.put(Decision(t, state, ref))
        reply = self._from_caller.get()
        if not isinstance(reply, TiltCommand):
            raise LoopClosed("run closed by its caller")
        return reply


class FrameTap:
    """The loop's locate stage, keeping the observation it was last given (for a policy that sees pixels)."""

    def __init__(self, locator):
        self.locator = locator
        self.observation = None

    @property
    def frame(self):
        """The last located frame (None before the first, or from a source of blocks)."""
        return None if self.observation is None else self.observation.frame

    @property
    def height(self):
        """The wrapped locator's height stage (None: it measures no height)."""
        return self.locator.height

    @property
    def pose(self):
        return self.locator.pose

    @pose.setter
    def pose(self, value) -> None:
        self.locator.pose = value

    def locate(self, obs):
        self.observation = obs
        return self.locator.locate(obs)


class SteppedLoop:
    """One simulated run of ``balance --sim``'s loop, advanced one control update per :meth:`act`.

    Parameters are those of :func:`ballplate.evaluation.simulate.run_sim` (the same
    parts are built the same way), less the controller: the caller is the controller.
    ``estimator_params`` are the Kalman filter's options (a built-in controller's
    ``estimator_options()`` gives the filter it was designed with). :attr:`tap` holds the
    observation the loop last located the ball in, with its capture's truth, and its frame
    (None from the Pixy2 model, which gives blocks).
    ``start_z`` drops the ball from that height (m); ``measure_height`` adds the height stage
    and the 3D estimator where ``run_sim`` does (a camera mapping and a source giving sizes),
    so the caller sees the ball's height and vertical speed.
    """

    def __init__(self, rig: RigConfig, duration: float, start_xy: tuple[float, float], seed: int,
                 plant: Plant | None = None, camera: str = "pixy2", trajectory=None,
                 estimator_params: dict | None = None, start_z: float = 0.0, measure_height: bool = False):
        self._to_caller: queue.Queue = queue.Queue()
        self._from_caller: queue.Queue = queue.Queue()
        controller = HandoffController(rig, rig.control_period, self._to_caller, self._from_caller,
                                       estimator_params)
        self.sim = SimRig(rig, seed=seed, start_xy=start_xy, plant=plant, start_z=start_z)
        choice = choose_mapper(rig, mapping="camera", search=False)
        sensor, locator = sim_camera(self.sim, camera, seed)
        self.source = SimulatedSource(self.sim, sensor)
        estimator = make_estimator(rig, controller, estimator_params)
        if measure_height:
            if not sees_height(choice.mapper, self.source):
                raise BallplateError(f"the '{camera}' camera on rig '{rig.name}' cannot measure the ball's height")
            offset, noise = (resting_height_calibration(sensor, choice.mapper, rig, seed) if camera == "opencv"
                             else (0.0, None))
            locator.height = BallHeight(choice.mapper, self.source, size_offset_px=offset)
            estimator = with_height(estimator, rig, height_noise=noise)
        self.tap = FrameTap(locator)
        self.pipeline = Pipeline(rig, self.source, self.tap, choice.mapper, estimator, controller,
                                 SimActuator(rig, self.sim), trajectory, mapping_size=choice.image_size)
        self.duration = float(duration)
        self.ended: Ended | None = None
        self._thread = threading.Thread(target=self._run, name="ballplate-gym-loop", daemon=True)
        self._thread.start()
        self.pending = self._next()

    def _run(self) -> None:
        try:
            result = self.pipeline.run(self.duration, stop=self._stop_when_lost)
            self._to_caller.put(Ended(result))
        except BaseException as exc:  # handed to the caller's thread, raised there
            self._to_caller.put(Ended(None, exc))

    def _stop_when_lost(self, rec, obs) -> Stop | None:
        """The stop test of ``run_sim``: the ball has left the simulated plate."""
        if self.sim.state.lost:
            return Stop(StopReason.BALL_LOST, f"ball lost: it left the plate at t={self.sim.t:.2f} s")
        return None

    def _next(self) -> Decision | None:
        msg = self._to_caller.get()
        if isinstance(msg, Ended):
            self.ended = msg
            self._thread.join()
            if msg.error is not None:
                raise msg.error
            return None
        return msg

    def act(self, tilt: TiltCommand) -> Decision | None:
        """Command ``tilt`` at the pending update; the next update's decision, or None when the run ended."""
        if self.pending is None:
            raise BallplateError("the run has ended: reset before acting again")
        self._from_caller.put(tilt)
        self.pending = self._next()
        return self.pending

    def close(self) -> None:
        """End the run (if it is still going) and wait for its thread."""
        if self.pending is not None:
            self.pending = None
            self._from_caller.put(None)
            while not isinstance(self._to_caller.get(), Ended):
                self._from_caller.put(None)
        self._thread.join()
