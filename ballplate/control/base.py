"""The controller plugin interface: state and reference in, tilt command out.

Controllers see estimated ball state and a reference, never pixels, ports or
the simulator. Each declares its parameters (:class:`Param`) so they can be
validated, listed by ``ballplate controllers`` and set with ``--param``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from ..config import RigConfig
from ..errors import ControllerError


@dataclass(frozen=True)
class BallState:
    """Estimated ball state in the plate frame (m, m/s)."""

    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    valid: bool = True  # False while the ball has never been seen
    # the acceleration the commanded tilt does not explain (a plate that is not level), m/s^2
    ax_bias: float = 0.0
    ay_bias: float = 0.0


@dataclass(frozen=True)
class Reference:
    """Where the ball should be now (plate frame, m), with feed-forward terms."""

    x: float = 0.0
    y: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    ax: float = 0.0
    ay: float = 0.0


@dataclass(frozen=True)
class TiltCommand:
    """Plate tilt to command (rad): roll about plate x, pitch about plate y."""

    roll: float
    pitch: float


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
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    params: ClassVar[tuple[Param, ...]] = ()
    estimator: ClassVar[str] = "kalman"  # or "raw": the latest measurement, no filter

    def __init__(self, rig: RigConfig, dt: float, **values: Any):
        self.rig = rig
        self.dt = dt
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

    def update(self, t: float, state: BallState, ref: Reference) -> TiltCommand:
        raise NotImplementedError

    def estimator_options(self) -> dict:
        """Settings this controller wants for its Kalman estimator (e.g. ``latency_s``).

        The default, empty, lets the estimator predict over the camera latency only.
        """
        return {}

    def describe(self) -> dict:
        return {"name": self.name, **self.p}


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


def clip_tilt(tilt: TiltCommand, max_tilt: float) -> TiltCommand:
    """``tilt`` scaled along its own direction to at most ``max_tilt`` (rad); ``tilt`` itself if inside."""
    mag = math.hypot(tilt.roll, tilt.pitch)
    if mag <= max_tilt:
        return tilt
    return TiltCommand(tilt.roll * max_tilt / mag, tilt.pitch * max_tilt / mag)
