"""THE loop: source -> locate -> map -> health -> estimate -> [controller -> safety -> kinematics -> actuator] -> sinks.

Every job runs this one class. ``balance`` (simulated or live) and ``batch``
give it a controller and an actuator; ``track`` gives it neither and gets the
same perception (locate, map at the plate's pose, estimate) and the same sinks.
The simulator is plugged in as a source and an actuator and never calls a
controller itself; the loop is the only place that ties the parts together.

The health stage (:mod:`ballplate.pipeline.health`) drops measurements outside the
frame or off the plate and, with a controller, ends the run when the feed degrades
or the ball is lost; the plate is levelled whenever the loop ends a run itself.

Timing: an observation's ``t`` is its capture time. Sources on the host's clock
(a live Pixy2, the firmware's forwarded blocks, an OpenCV camera) are re-based
to the run (t = 0 at the first frame) and the camera latency is taken off their
receive time to give the capture time the estimator predicts forward from.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from typing import Callable, Iterable, Protocol

import numpy as np

from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError, RigStoppedError
from ballplate.core.roles import Actuator
from ballplate.core.types import BallState, Observation, PoseCommand, Reference, TiltCommand
from ballplate.geometry.kinematics import Kinematics
from ballplate.pipeline.health import HealthMonitor
from ballplate.pipeline.metrics import compute_metrics
from ballplate.pipeline.records import FrameRecord, RunResult, Stop, StopReason
from ballplate.pipeline.safety import Safety
from ballplate.pipeline.sinks import Sink, end_all, raise_sink_errors

BALL_LOST_LEVEL_S = 0.5  # no detection for this long: level the plate until it is seen again

LEVEL = TiltCommand(0.0, 0.0)


class Mapper(Protocol):
    """Pixel -> plate (m) at a plate pose (height m, roll rad, pitch rad)."""

    def to_plate(self, u: float, v: float, pose=None) -> tuple[float, float]: ...


StopCheck = Callable[[FrameRecord, Observation], "Stop | None"]


def with_reference_height(cmd, ref: Reference):
    """``cmd`` with the trajectory's plate height when the controller leaves the height open.

    A tilt-only command (heave None, every 2D controller's) keeps the plate at home
    unless the reference asks for a height: then the plate follows the reference's
    height while the controller balances. Anything else passes untouched (the safety
    stage judges it).
    """
    if ref.heave is None or not isinstance(cmd, PoseCommand) or cmd.heave is not None:
        return cmd
    return PoseCommand(cmd.roll, cmd.pitch, ref.heave)


class Pipeline:
    """One step per observation, following the DESIGN data flow.

    Parameters
    ----------
    rig : RigConfig
        The rig the parts were built for (control period, limits, home pose).
    source : Source
        Where observations come from.
    locator : BallLocator
        Finds the ball in each observation (tracker on frames, or among blocks).
    mapper : Mapper, optional
        Pixel -> plate; without one, a run only locates the ball in the image.
    estimator : Estimator, optional
        Plate measurements -> ball state.
    controller : Controller, optional
        With ``actuator``, closes the loop; both or neither.
    actuator : Actuator, optional
        Receives the checked step targets.
    trajectory : Trajectory, optional
        The reference (default: hold the centre).
    sinks : iterable of Sink
        Receive every frame.
    latency_s : float
        Taken off the receive time of host-clocked sources to give capture times.
    mapping_size : (int, int), optional
        The frame size the mapping is for; a source whose frames differ is refused
        (closed loop) or left unmapped with a warning (tracking).
    warn : callable, optional
        One-line warnings (default: stderr).
    health : HealthMonitor, optional
        The health stage (default: one for the rig; it watches the feed when a
        controller runs, and only gates measurements otherwise).
    """

    def __init__(self, rig: RigConfig, source, locator, mapper: Mapper | None = None,
                 estimator=None, controller=None, actuator: Actuator | None = None,
                 trajectory=None, sinks: Iterable[Sink] = (), latency_s: float = 0.0,
                 mapping_size: tuple[int, int] | None = None,
                 warn: Callable[[str], None] | None = None, health: HealthMonitor | None = None):
        if (controller is None) != (actuator is None):
            raise BallplateError("a controller needs an actuator and an actuator a controller")
        self.rig = rig
        self.source = source
        self.locator = locator
        self.mapper = mapper
        self.estimator = estimator
        self.controller = controller
        self.actuator = actuator
        # a locator with a height stage, and an estimator that takes its heights (a 3D one)
        self._sees_height = locator.height is not None
        self._estimates_height = estimator is not None and estimator.wants_height
        self.trajectory = trajectory
        self.sinks = list(sinks)
        self.latency_s = float(latency_s)
        self.mapping_size = tuple(mapping_size) if mapping_size else None
        self.warn = warn or (lambda m: print(f"warning: {m}", file=sys.stderr))
        self.records: list[FrameRecord] = []
        self.fault: str | None = None
        self._t0: float | None = None
        self._size_checked = False
        # the pixels it gates belong to the source's frame when the source knows it (a blocks-only
        # dataset records its camera's size), else to the mapping's, else to the rig's camera
        self.health = health or HealthMonitor(rig, source.frame_size or self.mapping_size,
                                              watch=controller is not None)
        if self.controlling:
            self.kin = Kinematics(rig)
            self.period = rig.control_period
            self.safety = Safety(rig, self.kin, self.period)
            self.height = rig.geometry.home_height
            self.last_tilt = LEVEL
            self.last_steps = tuple(int(s) for s in self.safety.level_steps)
            self.next_update = -math.inf
            self.last_seen: float | None = None
            # (time, tilt) of recent commands, to map each observation at the pose of its capture
            self._tilt_history: deque[tuple[float, TiltCommand]] = deque([(-math.inf, LEVEL)], maxlen=64)
        else:
            self.height = rig.geometry.home_height

    @property
    def controlling(self) -> bool:
        return self.controller is not None

    # ------------------------------------------------------------------ stages
    def reference(self, t: float) -> Reference:
        return self.trajectory.reference(t) if self.trajectory is not None else Reference()

    def commanded_pose(self, t: float) -> tuple[float, float, float]:
        """The plate pose commanded at time ``t`` (what the mapper assumes the plate was doing)."""
        tilt = self.last_tilt
        for when, cmd in reversed(self._tilt_history):
            if when <= t:
                tilt = cmd
                break
        return (tilt.height(self.height), tilt.roll, tilt.pitch)

    def _retime(self, obs: Observation) -> None:
        """Host-clock observations re-based to the run, capture time = receive time - latency."""
        received = obs.received_t if obs.received_t is not None else obs.t
        if self._t0 is None:
            self._t0 = received
        obs.received_t = received - self._t0
        obs.t = obs.received_t - self.latency_s

    def _check_size(self, obs: Observation) -> None:
        """The first frame's size against the mapping's (once)."""
        self._size_checked = True
        if obs.frame is not None:  # the pixels the health stage gates belong to this frame
            self.health.size = (obs.frame.shape[1], obs.frame.shape[0])
        if self.mapping_size is None or self.mapper is None or obs.frame is None:
            return
        h, w = obs.frame.shape[:2]
        if (w, h) == self.mapping_size:
            return
        text = (f"frames are {w}x{h} but the mapping is for {self.mapping_size[0]}x{self.mapping_size[1]}"
                " (give --rig with this camera size, or --calibration)")
        if self.controlling:
            raise BallplateError(text)
        self.warn(f"{text}: x_mm, y_mm left empty")
        self.mapper = None

    def _measure(self, obs: Observation, pose) -> tuple[float, float, float, float, tuple | None, str | None]:
        """(u, v, x, y, measurement or None, why the health gate refused it or None) for one observation."""
        if obs.pixel is None:
            return math.nan, math.nan, math.nan, math.nan, None, None
        u, v = obs.pixel
        if not self.health.pixel_ok(u, v):  # outside the frame: not a measurement
            return u, v, math.nan, math.nan, None, "outside_frame"
        if self.mapper is None:
            return u, v, math.nan, math.nan, None, None
        xm, ym = self.mapper.to_plate(u, v, pose)
        if self.health.plate_ok(xm, ym):
            return u, v, xm, ym, (xm, ym), None
        return u, v, xm, ym, None, "off_plate"

    def step(self, obs: Observation) -> FrameRecord:
        """Run one observation through every stage; returns its record."""
        step_tic = time.perf_counter()
        if self.source.host_clock:
            self._retime(obs)
        if not self._size_checked:
            self._check_size(obs)
        if self.controlling:
            pose = self.commanded_pose(obs.t)
            tilt_in_force = self.last_tilt
        else:
            tilt_in_force = obs.commanded or LEVEL
            pose = (tilt_in_force.height(self.height), tilt_in_force.roll, tilt_in_force.pitch)
        if self._sees_height:
            self.locator.pose = pose  # the height stage measures at the pose of the capture
        self.locator.locate(obs)
        t_cmd = obs.received_t if obs.received_t is not None else obs.t
        u, v, xm, ym, meas, rejected = self._measure(obs, pose)
        state: BallState | None = None
        cost = 0.0
        if self.estimator is not None:
            tic = time.perf_counter()
            if self._estimates_height:
                z = obs.z_mm / 1000.0 if meas is not None and obs.z_mm is not None else None
                state = self.estimator.update(obs.t, meas, tilt_in_force, height=z, pose=pose)
            else:
                state = self.estimator.update(obs.t, meas, tilt_in_force)
            cost = time.perf_counter() - tic
        if self.controlling:
            if meas is not None:
                self.last_seen = t_cmd
            rec = self._control(obs, t_cmd, u, v, xm, ym, meas, state, cost, step_tic)
        else:
            rec = FrameRecord(obs.frame_index, obs.t, t_cmd, obs.pixel is not None, meas is not None,
                              u, v, xm, ym, state, None, obs.commanded, None, truth=obs.truth, cost_s=cost)
        rec.rejected = rejected
        rec.step_s = time.perf_counter() - step_tic
        self.records.append(rec)
        for sink in self.sinks:
            sink.frame(rec, obs)
        return rec

    def _control(self, obs, t_cmd, u, v, xm, ym, meas, state, cost, step_tic) -> FrameRecord:
        """Controller, safety, kinematics and actuator, once per control period."""
        ref = self.reference(t_cmd)
        updated = limited = False
        if t_cmd + 1e-9 >= self.next_update:
            updated = True
            self.next_update = max(self.next_update + self.period, t_cmd + self.period * 0.5)
            lost_for = math.inf if self.last_seen is None else t_cmd - self.last_seen
            # raw-measurement controllers (the sketch's) carry their own ball-lost policy
            if lost_for > BALL_LOST_LEVEL_S and self.controller.estimator != "raw":
                res = self.safety.check(LEVEL)
            else:
                try:
                    tic = time.perf_counter()
                    aim = self._aim(obs, t_cmd, ref)
                    cmd = with_reference_height(self.controller.update(t_cmd, state, aim), aim)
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
        drive = None if self.actuator is None else \
            self.actuator.positions(t_cmd, obs.host_t if obs.host_t is not None else step_tic)
        return FrameRecord(obs.frame_index, obs.t, t_cmd, obs.pixel is not None, meas is not None,
                           u, v, xm, ym, state, ref, self.last_tilt, self.last_steps, limited, updated,
                           obs.truth, cost, drive=drive)

    def _aim(self, obs, t_cmd: float, ref: Reference) -> Reference:
        """The reference at the moment the estimator's state is for.

        An estimator that predicts over the loop's latency hands the controller the ball as
        it will be when the command takes effect (capture + latency); the reference it is
        compared with must be the one of that same moment, or a moving reference is
        followed late by the part of the latency after the frame's arrival (the transport).
        """
        horizon = None if self.estimator is None else self.estimator.latency_s
        if self.trajectory is None or horizon is None:
            return ref
        return self.reference(max(t_cmd, obs.t + horizon))

    def level(self) -> None:
        """Send the level plate (when the loop ends a run itself); best effort.

        An actuator that refuses (the rig already stopped, the port gone) is left to
        its own safe state; the run's stop reason already says why it ended.
        """
        if not self.controlling:
            return
        try:
            self.actuator.send(np.asarray(self.safety.level().steps))
        except BallplateError:
            pass

    # ------------------------------------------------------------------- run
    def run(self, duration: float = math.inf, meta: dict | None = None, progress: bool = False,
            stop: StopCheck | None = None, status: Callable[[FrameRecord], None] | None = None,
            realtime: bool = False, keep_errors: bool = False) -> RunResult:
        """Run until ``duration`` (s of source time), the source ends, a fault, Ctrl-C, or ``stop``.

        Parameters
        ----------
        duration : float
            Seconds of source time (``t_cmd``) to run; ``inf`` until the source ends.
        meta : dict, optional
            Run metadata handed to every sink's ``start``.
        progress : bool
            Show a progress bar on stderr (seconds for a timed run, frames otherwise).
        stop : callable, optional
            ``stop(record, obs) -> Stop | None``: ends the run with that reason.
        status : callable, optional
            Called with every record (a live status line, say).
        realtime : bool
            Pace the source at its recorded rate (replays).
        keep_errors : bool
            Return a :class:`~ballplate.core.errors.BallplateError` raised under the
            run (a device or file that failed) in ``result.error`` with ``stop.reason``
            ERROR, instead of raising it: the caller still gets the records and metrics.

        Returns
        -------
        RunResult
            Records, metrics and why it stopped. Every sink has been ended, also
            when the run failed; an error under the run is raised after that (unless
            ``keep_errors``). A :class:`~ballplate.core.errors.RigStoppedError` from the
            actuator is never raised: it ends the run with ``RIG_STOPPED``.
        """
        for sink in self.sinks:
            sink.start(meta or {})
        bar = self._progress_bar(duration) if progress else None
        stopped = Stop(StopReason.SOURCE_ENDED)
        error: BaseException | None = None
        pace = None
        try:
            while True:
                obs = self.source.read()
                if obs is None:
                    break
                if realtime:
                    pace = self._pace(obs, pace)
                rec = self.step(obs)
                if bar is not None:
                    bar.update(max(0.0, min(rec.t_cmd, duration) - bar.n) if bar.timed else 1)
                if status is not None:
                    status(rec)
                if self.fault:
                    stopped = Stop(StopReason.FAULT, f"{self.fault}; plate levelled, run stopped")
                    self.level()
                    break
                why = stop(rec, obs) if stop is not None else None
                if why is None and self.controlling:
                    why = self.health.check(rec)
                    if why is not None:
                        self.level()
                if why is not None:
                    stopped = why
                    break
                if rec.t_cmd >= duration:
                    stopped = Stop(StopReason.DURATION)
                    break
        except KeyboardInterrupt as exc:  # Ctrl-C, or a SIGTERM that balance --live turns into one
            stopped = Stop(StopReason.INTERRUPTED, f"interrupted ({exc.args[0] if exc.args else 'Ctrl-C'})")
        except RigStoppedError as exc:  # the firmware ended the run (watchdog HOLD, ESTOP, FAULT, reset)
            stopped = Stop(StopReason.RIG_STOPPED, str(exc))
        except BaseException as exc:  # ended below with the sinks, then raised again
            error = exc
            stopped = Stop(StopReason.ERROR, str(exc) or type(exc).__name__)
        finally:
            if bar is not None:
                bar.close()
        metrics = {}
        if self.controlling:
            metrics = compute_metrics(self.records, ball_lost=stopped.reason is StopReason.BALL_LOST)
            metrics["health"] = self.health.summary()
        result = RunResult(self.records, metrics, stopped)
        result.counters["health"] = self.health.summary()
        errors = end_all(self.sinks, result)
        if error is not None:
            if keep_errors and isinstance(error, BallplateError):
                result.error = error
                if errors:
                    result.stop = Stop(StopReason.ERROR, f"{stopped.message}; also, logging failed: "
                                                         + "; ".join(errors))
                return result
            raise error
        if keep_errors and errors:
            result.stop = Stop(StopReason.ERROR, "logging failed: " + "; ".join(errors)) if stopped.completed \
                else Stop(stopped.reason, f"{stopped.message}; also, logging failed: " + "; ".join(errors))
            result.error = BallplateError("logging failed: " + "; ".join(errors))
            return result
        raise_sink_errors(errors)
        return result

    def _progress_bar(self, duration: float):
        from tqdm import tqdm

        enabled = sys.stderr.isatty()
        if self.controlling and math.isfinite(duration):
            bar = tqdm(total=round(duration, 2), unit="s", desc="balance", leave=False, disable=not enabled,
                       bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")
            bar.timed = True
        else:
            total = self.source.expected_frames() if hasattr(self.source, "expected_frames") else None
            bar = tqdm(total=total, unit="frame", desc="balance" if self.controlling else "track",
                       file=sys.stderr, leave=False, disable=not enabled)
            bar.timed = False
        return bar

    @staticmethod
    def _pace(obs: Observation, pace):
        """Sleep until ``obs`` is due at its recorded rate; ``pace`` = (wall, source t) of the first."""
        if pace is None:
            return time.monotonic(), obs.t
        wall0, t0 = pace
        delay = (obs.t - t0) - (time.monotonic() - wall0)
        if delay > 0:
            time.sleep(delay)
        return pace
