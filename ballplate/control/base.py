"""The controller plugin interface: state and reference in, pose command (tilt, heave) out.

Controllers see estimated ball state and a reference, never pixels, ports or
the simulator. Each declares its parameters (:class:`Param`) so they can be
validated, listed by ``ballplate controllers`` and set with ``--param``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

from ballplate.core.config import RigConfig
from ballplate.core.errors import ControllerError

# the vocabulary a controller speaks, re-exported so that a plugin needs this one module
from ballplate.core.types import BallState, PoseCommand, Reference, TiltCommand

__all__ = ["BallState", "Reference", "PoseCommand", "TiltCommand", "Param", "Controller", "Estimator",
           "accel_to_tilt", "clip_tilt"]


@dataclass(frozen=True)
class Param:
    """One declared controller parameter."""

    name: str
    default: float
    help: str
    low: float = -math.inf
    high: float = math.inf
    unit: str = ""

    def check(self, value: Any) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ControllerError(f"parameter {self.name}: expected a number, got {value!r}") from None
        if not math.isfinite(v) or not self.low <= v <= self.high:
            raise ControllerError(
                f"parameter {self.name}={value}: out of range [{self.low:g}, {self.high:g}]")
        return v


class Controller:
    """Base class of every controller plugin.

    Subclasses set ``name``, ``description``, ``params`` and implement
    :meth:`update`; :meth:`reset` clears internal state between runs. The loop
    calls ``update`` once per control period ``dt`` (s) with the estimated
    state; the safety stage after it clamps the command whatever it returns.
    ``update`` returns a :class:`PoseCommand`; one without a heave (a 2D
    controller's ``TiltCommand(roll, pitch)``) keeps the plate at the home height.
    """

    name: ClassVar[str] = ""
    task: ClassVar[str] = "balance"  # what it is for: "balance" (a ball on the plate) or "bounce"
    description: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()
    estimator: ClassVar[str] = "kalman"  # or "raw": the latest measurement, no filter
    # The Kalman filter's values this design was tuned with, by the estimator's own parameter names
    # (its declared table: ``ballplate.control.estimator.ESTIMATOR_PARAMS``); a rig file's [estimator]
    # table and ``--estimator-param`` go over them.
    estimator_params: ClassVar[dict[str, float]] = {}
    # Former ``--param`` names of estimator values, accepted with a warning: old name -> estimator name.
    estimator_aliases: ClassVar[dict[str, str]] = {}

    def __init__(self, rig: RigConfig, dt: float, **values: Any):
        self.rig = rig
        self.dt = dt
        self.estimator_values = dict(self.estimator_params)
        for old in [key for key in values if key in self.estimator_aliases]:
            new = self.estimator_aliases[old]
            what = "an estimator parameter" if new == old else f"the estimator's '{new}'"
            warnings.warn(f"controller {self.name}: '{old}' is {what} now: set it with --estimator-param "
                          f"{new}=... or the rig file's [estimator] params", FutureWarning, stacklevel=2)
            self.estimator_values[new] = values.pop(old)
        known = {p.name: p for p in self.params}
        for key in values:
            if key not in known:
                names = ", ".join(known) or "none"
                raise ControllerError(f"controller {self.name}: unknown parameter '{key}' (known: {names})")
        self.p = {p.name: p.check(values.get(p.name, p.default)) for p in self.params}
        self.max_tilt = math.radians(rig.loop.max_tilt_deg)
        self.reset()

    def reset(self) -> None:
        """Forget all internal state (integrators, filters)."""

    def update(self, t: float, state: BallState, ref: Reference) -> PoseCommand:
        raise NotImplementedError

    def estimator_options(self) -> dict:
        """The Kalman estimator's values this controller was tuned with (its ``estimator_params``,
        with any former ``--param`` alias it was given), by the estimator's parameter names.

        Empty (the default) leaves the estimator at its own defaults.
        """
        return dict(self.estimator_values)

    def describe(self) -> dict:
        return {"name": self.name, **self.p}


@runtime_checkable
class Estimator(Protocol):
    """The role between the mapping and the controller: plate measurements in, ball state out.

    The loop calls :meth:`update` once per camera frame, dropouts included, with
    the tilt in force at that frame, so a model-based estimator can coast
    through a missed detection and predict over the loop's latency.
    ``ballplate.control.registry.make_estimator`` builds the one a controller asks
    for (its ``estimator`` attribute: ``"kalman"`` or ``"raw"``).

    Two capabilities are declared here with their defaults, so the loop reads them
    instead of probing: ``wants_height`` (the update also takes ``height=`` and
    ``pose=``, as a 3D estimator's does) and ``latency_s`` (the horizon the returned
    state is predicted over; None: the state is the frame's own).
    """

    wants_height: ClassVar[bool] = False
    latency_s: float | None = None

    def reset(self) -> None:
        """Forget every measurement seen so far."""

    def update(self, t: float, meas: tuple[float, float] | None, tilt: TiltCommand | None) -> BallState:
        """Fold in one frame.

        Parameters
        ----------
        t : float
            Capture time of the frame (s).
        meas : (float, float) or None
            The ball on the plate (m, plate frame), or None when the frame had no ball.
        tilt : TiltCommand or None
            The tilt commanded and in force since the previous frame.

        Returns
        -------
        BallState
            The state the controller should act on (``valid`` False until the ball was seen).
        """


def accel_to_tilt(ax: float, ay: float, rig: RigConfig, max_tilt: float | None = None) -> TiltCommand:
    """The tilt that gives the ball the plate-frame acceleration (ax, ay) (m/s^2).

    With R = Ry(pitch) Rx(roll) a rolling ball accelerates +x at k g sin(pitch)
    and -y at k g sin(roll) cos(pitch), k = 5/7 (solid) or 3/5 (hollow).
    The request is clipped to ``max_tilt`` (rad) along its own direction.
    """
    kg = rig.ball.accel_gain * 9.81
    sp = max(-1.0, min(1.0, ax / kg))
    pitch = math.asin(sp)
    sr = max(-1.0, min(1.0, -ay / (kg * math.cos(pitch))))
    roll = math.asin(sr)
    tilt = TiltCommand(roll, pitch)
    return tilt if max_tilt is None else clip_tilt(tilt, max_tilt)


def clip_tilt(tilt: PoseCommand, max_tilt: float) -> PoseCommand:
    """``tilt`` scaled along its own direction to at most ``max_tilt`` (rad); ``tilt`` itself if inside.

    The heave is kept as it was: the safety stage limits it on its own.
    """
    mag = math.hypot(tilt.roll, tilt.pitch)
    if mag <= max_tilt:
        return tilt
    return PoseCommand(tilt.roll * max_tilt / mag, tilt.pitch * max_tilt / mag, tilt.heave)
