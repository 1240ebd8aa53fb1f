"""The one loop that ties source, mapper, estimator, controller, safety, kinematics and actuator.

``balance`` (sim and live) and the batch replay of datasets both run
:class:`BalanceLoop`; the simulator is plugged in here as a source and an
actuator and never calls a controller itself. Sinks (dataset recorder, Rerun)
receive every :class:`FrameRecord`; the slow ones run on their own thread
(:class:`ThreadedSink`) so logging never stalls the control path.
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Protocol

import numpy as np

from .actuators import SimActuator
from .config import RigConfig
from .control.base import BallState, Controller, Reference, TiltCommand
from .errors import BallplateError
from .kinematics import Kinematics
from .metrics import compute_metrics
from .observation import Observation
from .safety import Safety

BALL_LOST_LEVEL_S = 0.5  # no detection for this long: level the plate until it is seen again


class Source(Protocol):
    def read(self) -> Observation | None: ...


class Actuator(Protocol):
    def send(self, steps: np.ndarray) -> np.ndarray: ...


class Mapper(Protocol):
    def to_plate(self, u: float, v: float, pose=None) -> tuple[float, float]: ...


@dataclass
class FrameRecord:
    """Everything one frame produced, for metrics, datasets and Rerun."""

    frame: int
    t: float  # capture time of the observation
    t_cmd: float  # when the command was computed and sent
    detected: bool
    u: float
    v: float
    x_meas: float
    y_meas: float
    est: BallState
    ref: Reference
    tilt: TiltCommand
    steps: tuple[int, int, int]
    limited: bool
    updated: bool  # the controller ran on this frame (it may run slower than the camera)
    truth: dict | None = None
    cost_s: float = 0.0  # estimator + controller time on this frame (not safety, IK, actuator)
    step_s: float = 0.0  # the whole step: mapping, estimator, controller, safety, IK, actuator


@dataclass
class RunResult:
    records: list[FrameRecord]
    metrics: dict
    message: str | None  # why the run ended early, if it did
    ok: bool = True

    def array(self, name: str) -> np.ndarray:
        """A column over all frames, e.g. ``array('truth_x')`` or ``array('roll')``."""
        getters: dict[str, Callable[[FrameRecord], float]] = {
            "t": lambda r: r.t_cmd,
            "x": lambda r: r.est.x, "y": lambda r: r.est.y,
            "vx": lambda r: r.est.vx, "vy": lambda r: r.est.vy,
            "ref_x": lambda r: r.ref.x, "ref_y": lambda r: r.ref.y,
            "roll": lambda r: r.tilt.roll, "pitch": lambda r: r.tilt.pitch,
            "x_meas": lambda r: r.x_meas, "y_meas": lambda r: r.y_meas,
            "truth_x": lambda r: r.truth["x"] if r.truth else math.nan,
            "truth_y": lambda r: r.truth["y"] if r.truth else math.nan,
            "cost": lambda r: r.cost_s,
            "step": lambda r: r.step_s,
        }
        return np.array([getters[name](r) for r in self.records])


class Sink:
    """Receives the run: ``start(meta)``, ``frame(record, obs)``, ``end(result)``."""

    def start(self, meta: dict) -> None: ...

    def frame(self, record: FrameRecord, obs: Observation) -> None: ...

    def end(self, result: RunResult) -> None: ...


class ThreadedSink(Sink):
    """Runs a slow sink on its own thread, off the control path.

    A sink that falls ``maxsize`` frames behind loses frames (counted in
    ``dropped`` and reported at the end) rather than stalling the control loop.
    """

    def __init__(self, inner: Sink, maxsize: int = 10000):
        self.inner = inner
        self.q: queue.Queue = queue.Queue(maxsize)
        self.error: BaseException | None = None
        self.dropped = 0
        self.thread = threading.Thread(target=self._work, daemon=True)
        self.thread.start()

    def _work(self) -> None:
        while True:
            item = self.q.get()
            if item is None:
                return
            kind, args = item
            if self.error is not None:
                continue
            try:
                getattr(self.inner, kind)(*args)
            except BaseException as exc:  # reported at the end, never kills the loop
                self.error = exc

    def start(self, meta):
        self.q.put(("start", (meta,)))

    def frame(self, record, obs):
        try:
            self.q.put_nowait(("frame", (record, obs)))
        except queue.Full:
            self.dropped += 1

    def end(self, result):
        self.q.put(("end", (result,)))
        self.q.put(None)
        self.thread.join()
        if self.dropped:
            print(f"warning: {type(self.inner).__name__} fell behind and skipped {self.dropped} frames",
                  file=sys.stderr)
        if self.error is not None:
            raise self.error


class BalanceLoop:
    """One control step per observation, following the DESIGN data flow."""

    def __init__(self, rig: RigConfig, source: Source, mapper: Mapper, estimator: Any,
                 controller: Controller, actuator: Actuator, trajectory: Any = None,
                 sinks: Iterable[Sink] = ()):
        self.rig = rig
        self.source = source
        self.mapper = mapper
        self.estimator = estimator
        self.controller = controller
        self.actuator = actuator
        self.trajectory = trajectory
        self.sinks = list(sinks)
        self.kin = Kinematics(rig)
        self.period = rig.control_period
        self.safety = Safety(rig, self.kin, self.period)
        self.height = rig.geometry.home_height
        self.last_tilt = TiltCommand(0.0, 0.0)
        self.last_steps = tuple(int(s) for s in self.safety.level_steps)
        self.next_update = -math.inf
        self.last_seen: float | None = None
        self.records: list[FrameRecord] = []
        self.fault: str | None = None
        # (time, tilt) of recent commands, to map each observation at the pose of its capture
        self._tilt_history: deque[tuple[float, TiltCommand]] = deque([(-math.inf, self.last_tilt)], maxlen=64)

    def reference(self, t: float) -> Reference:
        return self.trajectory.reference(t) if self.trajectory is not None else Reference()

    def commanded_pose(self, t: float) -> tuple[float, float, float]:
        """The plate pose commanded at time ``t`` (what the mapper assumes the plate was doing)."""
        tilt = self.last_tilt
        for when, cmd in reversed(self._tilt_history):
            if when <= t:
                tilt = cmd
                break
        return (self.height, tilt.roll, tilt.pitch)

    def step(self, obs: Observation) -> FrameRecord:
        t_cmd = obs.received_t if obs.received_t is not None else obs.t
        step_tic = time.perf_counter()
        u = v = xm = ym = math.nan
        meas = None
        if obs.pixel is not None:
            u, v = obs.pixel
            xm, ym = self.mapper.to_plate(u, v, self.commanded_pose(obs.t))
            if math.isfinite(xm) and math.isfinite(ym):
                meas = (xm, ym)
                self.last_seen = t_cmd
        tic = time.perf_counter()
        state = self.estimator.update(obs.t, meas, self.last_tilt)
        cost = time.perf_counter() - tic
        ref = self.reference(t_cmd)
        updated = False
        limited = False
        if t_cmd + 1e-9 >= self.next_update:
            updated = True
            self.next_update = max(self.next_update + self.period, t_cmd + self.period * 0.5)
            lost_for = math.inf if self.last_seen is None else t_cmd - self.last_seen
            # raw-measurement controllers (the sketch's) carry their own ball-lost policy
            if lost_for > BALL_LOST_LEVEL_S and self.controller.estimator != "raw":
                res = self.safety.check(TiltCommand(0.0, 0.0))
            else:
                try:
                    tic = time.perf_counter()
                    cmd = self.controller.update(t_cmd, state, ref)
                    cost += time.perf_counter() - tic
                except Exception as exc:  # a plugin must not take the loop down
                    cmd = None
                    self.fault = f"controller {self.controller.name} raised {type(exc).__name__}: {exc}"
                res = self.safety.check(cmd)
                if res.fault and not self.fault:
                    self.fault = f"controller {self.controller.name}: {res.fault}"
            limited = res.limited
            steps = self.actuator.send(np.asarray(res.steps, dtype=np.int64))
            self.last_tilt = res.tilt
            self.last_steps = tuple(int(s) for s in steps)
            self._tilt_history.append((t_cmd, res.tilt))
        rec = FrameRecord(obs.frame_index, obs.t, t_cmd, meas is not None, u, v, xm, ym, state, ref,
                          self.last_tilt, self.last_steps, limited, updated, obs.truth,
                          cost, time.perf_counter() - step_tic)
        self.records.append(rec)
        for sink in self.sinks:
            sink.frame(rec, obs)
        return rec

    def run(self, duration: float, meta: dict | None = None, progress: bool = False,
            stop: Callable[[FrameRecord, Observation], str | None] | None = None,
            status: Callable[[FrameRecord], None] | None = None) -> RunResult:
        """Run until ``duration`` (s of source time), the source ends, a fault, or ``stop`` says why."""
        for sink in self.sinks:
            sink.start(meta or {})
        message = None
        bar = None
        if progress:
            from tqdm import tqdm

            import sys

            bar = tqdm(total=round(duration, 2), unit="s", desc="balance", leave=False,
                       disable=not sys.stderr.isatty(),
                       bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]")
        t0 = None
        try:
            while True:
                obs = self.source.read()
                if obs is None:
                    break
                if t0 is None:
                    t0 = obs.t
                rec = self.step(obs)
                if bar is not None:
                    bar.update(max(0.0, min(rec.t_cmd, duration) - bar.n))
                if status is not None:
                    status(rec)
                if self.fault:
                    message = f"{self.fault}; plate levelled, run stopped"
                    self.actuator.send(np.asarray(self.safety.level().steps))
                    break
                if stop is not None:
                    why = stop(rec, obs)
                    if why:
                        message = why
                        break
                if rec.t_cmd >= duration:
                    break
        finally:
            if bar is not None:
                bar.close()
        ball_lost = bool(message and "ball lost" in message)
        metrics = compute_metrics(self.records, ball_lost=ball_lost)
        result = RunResult(self.records, metrics, message, ok=self.fault is None)
        errors = []
        for sink in self.sinks:
            try:
                sink.end(result)
            except BallplateError:
                raise
            except Exception as exc:
                errors.append(f"{type(sink).__name__}: {exc}")
        if errors:
            raise BallplateError("logging failed: " + "; ".join(errors))
        return result


# ------------------------------------------------------------------ simulated runs
def make_estimator(rig: RigConfig, controller: Controller, params: dict | None = None):
    """The estimator a controller asks for: the Kalman filter unless it wants raw measurements."""
    if controller.estimator == "raw":
        from .control.passthrough import PassthroughEstimator

        return PassthroughEstimator()
    from .control.estimator import KalmanEstimator

    options = dict(controller.estimator_options())
    options.update(params or {})
    return KalmanEstimator(rig, rig.control_period, **options)


def make_mapper(rig: RigConfig, kind: str = "camera", calibration=None):
    """The pixel -> plate mapping for blob centres (what the Pixy2 and the tracker both report).

    A camera mapping carries the silhouette correction (vision/perspective.py): a
    ball off the axis images as an ellipse whose centre is not its projected centre.
    """
    from .calibration.mapping import CameraMapper, PaperLinearMapper
    from .vision.perspective import corrected

    if calibration is not None:
        return corrected(calibration.mapper())
    if kind == "paper-linear":
        return PaperLinearMapper(rig)
    if kind == "camera":
        return corrected(CameraMapper(rig))
    raise BallplateError(f"unknown mapping '{kind}' (known: camera, paper-linear)")


class _SimSource:
    """The simulated Pixy2, with scheduled pushes applied at their time."""

    def __init__(self, sim, camera, pushes):
        self.sim = sim
        self.camera = camera
        self.pushes = sorted(pushes)

    def read(self) -> Observation | None:
        next_t = self.sim.t + self.camera.frame_period
        while self.pushes and self.pushes[0][0] <= next_t:
            when, dvx, dvy = self.pushes.pop(0)
            self.sim.advance_to(max(when, self.sim.t))
            self.sim.push(dvx, dvy)
        obs = self.camera.read()
        if obs is not None and obs.truth is not None:
            # the truth when the command goes out, so metrics compare ball and reference at one time
            now = self.sim.state
            obs.truth = {**obs.truth, "x_now": now.x, "y_now": now.y}
        return obs


def run_sim(rig: RigConfig, controller_name: str | None = None, params: dict | None = None,
            duration: float = 5.0, start_xy: tuple[float, float] = (0.1, 0.0), seed: int = 0,
            trajectory=None, pushes=(), mapping: str = "camera", sinks: Iterable[Sink] = (),
            progress: bool = False, randomize: bool = False, estimator_params: dict | None = None,
            status: Callable[[FrameRecord], None] | None = None, camera: str = "pixy2") -> RunResult:
    """Run the closed loop on the simulated rig: the engine of ``balance --sim`` and the benchmarks.

    ``pushes`` are ``(t_s, dvx, dvy)`` velocity kicks (m/s) given to the ball. ``camera``
    is ``"pixy2"`` (the block sensor model) or ``"opencv"`` (rendered frames through
    the OpenCV tracker: the whole perception path, about 100 ms per frame).
    """
    from .control.registry import make_controller
    from .sim import SimPixy2, SimRig

    name = controller_name or rig.controller.name
    controller = make_controller(name, rig, rig.control_period, params)
    sim = SimRig(rig, seed=seed, start_xy=start_xy, randomize=randomize)
    mapper = make_mapper(rig, mapping)
    if camera == "pixy2":
        sensor = SimPixy2(sim, seed=seed + 1)
    elif camera == "opencv":
        from .vision.sim_camera import SimOpenCVCamera

        sensor = SimOpenCVCamera(sim, seed=seed + 1)
    else:
        raise BallplateError(f"unknown simulated camera '{camera}' (known: pixy2, opencv)")
    loop = BalanceLoop(rig, _SimSource(sim, sensor, pushes), mapper,
                       make_estimator(rig, controller, estimator_params), controller,
                       SimActuator(rig, sim), trajectory, sinks)

    def stop(rec: FrameRecord, obs: Observation) -> str | None:
        if sim.state.lost:
            return f"ball lost: it left the plate at t={sim.t:.2f} s"
        return None

    meta = {"mode": "sim", "rig": rig.name, "controller": name, "params": controller.describe(),
            "seed": seed, "start_mm": [start_xy[0] * 1000, start_xy[1] * 1000], "mapping": mapping,
            "camera": camera,
            "duration_s": duration}
    return loop.run(duration, meta=meta, progress=progress, stop=stop, status=status)

