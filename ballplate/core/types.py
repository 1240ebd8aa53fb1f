"""The pipeline's vocabulary: what a source saw, where the ball is, where it should be, the plate's pose.

Every layer speaks these types and none of them imports anything of ours, so
perception, control and the loop can all use them without importing each
other. A Pixy2 colour-connected-components block and the OpenCV tracker's
detection share :class:`Block`, so nothing downstream cares where a ball came
from. Pixel coordinates follow the image convention: u right, v down, origin at
the top-left pixel's centre. Plate quantities are SI (m, m/s, rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Block:
    """One colour-connected component, as the Pixy2 reports it (pixels)."""

    signature: int
    x: float  # centroid u
    y: float  # centroid v
    width: float
    height: float
    angle: float = 0.0  # colour-code angle, deg (0 for plain signatures)
    index: int = 0  # tracking index
    age: int = 0  # frames this block has been tracked
    # the blob's sub-pixel extent across u and v (px) where the detector measures one (the
    # OpenCV tracker); a Pixy2 gives only the whole-pixel width and height above
    size_u: float | None = None
    size_v: float | None = None

    @property
    def area(self) -> float:
        return self.width * self.height

    def to_dict(self) -> dict:
        return {"sig": self.signature, "x": self.x, "y": self.y, "w": self.width,
                "h": self.height, "angle": self.angle, "index": self.index, "age": self.age}

    @classmethod
    def from_dict(cls, d: dict) -> "Block":
        return cls(int(d["sig"]), float(d["x"]), float(d["y"]), float(d["w"]), float(d["h"]),
                   float(d.get("angle", 0.0)), int(d.get("index", 0)), int(d.get("age", 0)))


@dataclass(frozen=True)
class PoseCommand:
    """Plate pose to command: roll about plate x and pitch about plate y (rad), heave (m).

    ``heave`` is the plate's height (the sketch's ``hz``, the kinematics' ``height``);
    None, the default, means the rig's home height, so a tilt-only command
    (``PoseCommand(roll, pitch)`` or its older name ``TiltCommand(roll, pitch)``)
    keeps the plate at home, exactly as before heave could be commanded.
    """

    roll: float
    pitch: float
    heave: float | None = None

    def height(self, home: float) -> float:
        """The plate height this command asks for (m): ``heave``, or ``home`` when it is None."""
        return home if self.heave is None else self.heave


# The name of the tilt-only command: the same type, so plugins that build or check a
# ``TiltCommand`` keep working and command the home height.
TiltCommand = PoseCommand


@dataclass
class Observation:
    """What a source saw at one frame.

    ``t`` is the capture time (s) on the source's clock; ``pixel`` is the
    selected ball centre (u, v) or None when no ball was seen (an observation
    with no ball, not an error). ``frame`` is the image when the source has
    one, ``truth`` the simulator's ground truth when there is one. A replayed
    recording also carries the tilt that was commanded when the frame was taken
    (``commanded``) and the image file's bytes (``encoded``: bytes, suffix).
    ``size`` is the ball's apparent size with its pixel, None where the source
    gives none (a replayed pixel without blocks); ``z_mm`` the height measured from it.
    """

    t: float
    frame_index: int
    pixel: tuple[float, float] | None
    blocks: list[Block] = field(default_factory=list)
    frame: Any = None
    truth: dict | None = None
    received_t: float | None = None  # when the host got it (a board-stamped source: its estimate of that)
    commanded: TiltCommand | None = None
    encoded: tuple[bytes, str] | None = None
    host_t: float | None = None  # time.perf_counter() when it arrived (or its estimate), where the source knows it
    # the ball's apparent diameters across u and v (px) with ``pixel``, where the source saw its
    # size: what its distance along the ray, so its height above the plate, is measured from
    size: tuple[float, float] | None = None
    # the ball centre's height above the plate's top surface (mm; its radius when it rolls), measured
    # from ``size`` where a height stage ran (:class:`ballplate.vision.height.BallHeight`)
    z_mm: float | None = None

    @property
    def detected(self) -> bool:
        return self.pixel is not None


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
    # the vertical channel (a 3D estimator; a 2D one leaves the defaults): the ball's lowest point
    # above the plate's surface under it (m, 0 on the plate) and its rate (m/s, 0 on the plate), as
    # the simulator's SimState z and vz; where it is ("rolling", "flight", or "impact" in this frame)
    z: float = 0.0
    vz: float = 0.0
    mode: str = "rolling"


@dataclass(frozen=True)
class Reference:
    """Where the ball should be now (plate frame, m), with feed-forward terms.

    ``heave`` is the plate height the trajectory asks for (m; None: the home height,
    as every 2D trajectory leaves it), with its rate ``vheave`` (m/s) and
    acceleration ``aheave`` (m/s^2) for a controller that moves the plate up and down.
    ``task`` names what a bounce sequence asks of the ball now ("balance", "bounce", "catch"; None:
    the controller's own mode), ``apex`` the bounce's height above the plate (m; None: its own).
    """

    x: float = 0.0
    y: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    ax: float = 0.0
    ay: float = 0.0
    heave: float | None = None
    vheave: float = 0.0
    aheave: float = 0.0
    task: str | None = None
    apex: float | None = None
