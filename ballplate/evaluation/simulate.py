"""The closed loop on the simulated rig: the engine of ``balance --sim``, the benchmark and the tuner.

It builds the parts (plant, camera model, mapping, estimator, controller,
actuator) and hands them to the one :class:`~ballplate.pipeline.loop.Pipeline`;
the simulator is a source and an actuator there, nothing more.
"""

from __future__ import annotations

import math
from typing import Callable, Iterable

from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.control.estimator_3d import with_height
from ballplate.control.registry import make_controller, make_estimator
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError
from ballplate.core.types import Observation
from ballplate.evaluation.truth_estimator import TruthEstimator
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import FrameRecord, RunResult, Stop, StopReason
from ballplate.pipeline.sinks import Sink
from ballplate.sim import SimPixy2, SimRig
from ballplate.sim.actuator import SimActuator
from ballplate.sim.plant import Plant
from ballplate.sim.source import SimulatedSource
from ballplate.vision.height import BallHeight, rest_size_offset
from ballplate.vision.locate import BallLocator

SIM_CAMERAS = ("pixy2", "opencv")


def sim_camera(sim: SimRig, camera: str, seed: int):
    """The simulated sensor ``camera`` names and the locator that reads it."""
    if camera == "pixy2":
        return SimPixy2(sim, seed=seed + 1), BallLocator()
    if camera == "opencv":
        from ballplate.sim.opencv_camera import SimOpenCVCamera
        from ballplate.vision.tracker import BallTracker

        return SimOpenCVCamera(sim, seed=seed + 1), BallLocator(BallTracker())
    raise BallplateError(f"unknown simulated camera '{camera}' (known: {', '.join(SIM_CAMERAS)})")


def sees_height(mapper, source) -> bool:
    """Whether the ball's height can be measured here: a mapping with a camera (K, pose) and a
    source whose observations carry the ball's size. A run without (the sketch's linear map)
    stays flat, as it always was."""
    return hasattr(mapper, "to_plate_3d") and bool(getattr(source, "gives_size", False))


REST_POINTS_M = ((0.0, 0.0), (0.05, 0.0), (0.0, 0.05), (-0.05, 0.0), (0.0, -0.05),
                 (0.035, 0.035), (-0.035, 0.035), (0.035, -0.035))
MIN_HEIGHT_NOISE_M = 0.002  # resting frames have no motion blur; a ball in flight (1 m/s) moves mm in an exposure


def resting_height_calibration(sensor, mapper, rig: RigConfig, seed: int) -> tuple[float, float]:
    """(size offset px, height noise m) of the simulated OpenCV camera, measured as a rig would:
    on frames of the ball resting on the level plate, whose centre is one radius up.

    The offset is the tracker's edge bias (:func:`ballplate.vision.height.rest_size_offset`);
    the noise is the RMS height error left on those frames once it is taken out, what the
    estimator is told the sub-pixel sizes are worth. The frames come from a renderer of their
    own, so the run's frames (and their noise) are the ones they always were.
    """
    from ballplate.vision.render import RigRenderer
    from ballplate.vision.tracker import BallTracker

    own = sensor.renderer
    renderer = RigRenderer(rig, camera=own.camera, options=own.options, seed=seed + 7919)
    home = (rig.geometry.home_height, 0.0, 0.0)
    seen = []
    for k, xy in enumerate(REST_POINTS_M):
        frame, _ = renderer.render(xy, home, (0.0, 0.0))
        seen.append(BallLocator(BallTracker()).locate(Observation(t=0.0, frame_index=k, pixel=None, frame=frame)))
    offset = rest_size_offset(mapper, seen, rig.ball.radius)
    stage = BallHeight(mapper, size_offset_px=offset)
    errors = [c[2] - rig.ball.radius for c in (stage.measure(o) for o in seen) if c is not None]
    noise = math.sqrt(sum(e * e for e in errors) / len(errors))
    return offset, max(noise, MIN_HEIGHT_NOISE_M)


def run_sim(rig: RigConfig, controller_name: str | None = None, params: dict | None = None,
            duration: float = 5.0, start_xy: tuple[float, float] = (0.1, 0.0), seed: int = 0,
            trajectory=None, pushes=(), mapping: str = "camera", sinks: Iterable[Sink] = (),
            progress: bool = False, randomize: bool = False, estimator_params: dict | None = None,
            status: Callable[[FrameRecord], None] | None = None, camera: str = "pixy2",
            meta: dict | None = None, keep_errors: bool = False, plant: Plant | None = None,
            start_z: float = 0.0, on_sim: Callable[[SimRig], None] | None = None,
            oracle: bool = False) -> RunResult:
    """Run the closed loop on the simulated rig.

    Parameters
    ----------
    rig : RigConfig
        The rig to simulate (and to build the controller and mapping for).
    controller_name, params : str and dict, optional
        A registered controller (default: the rig's ``[controller] name``) and parameters
        over the rig's ``[controller.params]``.
    duration, start_xy, seed
        Simulated seconds; where the ball starts at rest (m, plate frame); the seed of
        the sensor noise (and of the plant, with ``randomize``).
    trajectory, pushes
        The reference (default: hold the centre); velocity kicks ``(t_s, dvx, dvy)`` (m/s).
    mapping : {"camera", "paper-linear"}
        The pixel -> plate mapping (the rig's nominal camera, or the sketch's linear map).
    sinks, progress, status, meta
        Loggers (Rerun, dataset), a progress bar on stderr, a callback with every
        frame's record, extra run metadata for the sinks.
    randomize, plant
        Draw the plant from the seed (:func:`ballplate.sim.plant.random_plant`), or how the
        simulated rig differs from ``rig`` (default: the default plant, a real loop's latency
        jitter and transport delay on the config's rig).
    estimator_params : dict, optional
        Kalman filter parameters.
    camera : {"pixy2", "opencv"}
        The Pixy2 block model, or rendered frames through the OpenCV tracker
        (the whole perception path, about 100 ms per frame).
    keep_errors : bool
        Return an error under the run (a logger that failed) in the result instead of raising it.
    start_z : float
        The ball's start height above the plate (m); above 0 it is dropped (ballplate.sim.flight).
    on_sim : callable, optional
        Called with the simulated rig before the run (a benchmark that samples its truth, ``sim.at``).
    oracle : bool
        Feed the controller the simulator's true state in place of the estimate
        (:class:`~ballplate.evaluation.truth_estimator.TruthEstimator`): the controller judged on its own.

    Returns
    -------
    RunResult
        Records and metrics (positions are the simulator's truth); ``stop.reason``
        is ``BALL_LOST`` when the ball left the plate.
    """
    name = controller_name or rig.controller.name
    controller = make_controller(name, rig, rig.control_period, params)
    sim = SimRig(rig, seed=seed, start_xy=start_xy, randomize=randomize, plant=plant, start_z=start_z)
    choice = choose_mapper(rig, mapping=mapping, search=False)
    if on_sim is not None:
        on_sim(sim)
    sensor, locator = sim_camera(sim, camera, seed)
    source = SimulatedSource(sim, sensor, pushes)
    estimator = make_estimator(rig, controller, estimator_params)
    if oracle:
        estimator = TruthEstimator(sim)
    elif sees_height(choice.mapper, source):
        # the camera gives sizes and the mapping has a camera: the height is measured and estimated
        # the Pixy2's whole-pixel sizes: no offset, and the estimator's noise from one pixel of width
        offset, noise = (resting_height_calibration(sensor, choice.mapper, rig, seed) if camera == "opencv"
                         else (0.0, None))
        locator.height = BallHeight(choice.mapper, source, size_offset_px=offset)
        estimator = with_height(estimator, rig, height_noise=noise)
    loop = Pipeline(rig, source, locator, choice.mapper, estimator,
                    controller, SimActuator(rig, sim), trajectory, sinks, mapping_size=choice.image_size)
    run_meta = {"mode": "sim", "rig": rig.name, "controller": name, "params": controller.describe(),
                "seed": seed, "start_mm": [start_xy[0] * 1000, start_xy[1] * 1000] + ([start_z * 1000] if start_z else []),
                "mapping": choice.description, "camera": camera, "duration_s": duration,
                "plant": sim.plant.name, **(meta or {})}
    return loop.run(duration, meta=run_meta, progress=progress, stop=_stop_when_lost(sim), status=status,
                    keep_errors=keep_errors)


def _stop_when_lost(sim: SimRig) -> Callable[[FrameRecord, object], Stop | None]:
    """The loop's stop test: the ball has left the simulated plate."""
    def stop(rec: FrameRecord, obs) -> Stop | None:
        if sim.state.lost:
            return Stop(StopReason.BALL_LOST, f"ball lost: it left the plate at t={sim.t:.2f} s")
        return None

    return stop
