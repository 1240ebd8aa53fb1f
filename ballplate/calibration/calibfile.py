"""The calibration file: TOML, written atomically, loaded with every field checked.

Layout (units in the key names)::

    format = 1
    board = "chessboard:9x6:25"     # the spec used
    source = "datasets/board1/intrinsics"
    date = "2026-12-13T09:30:00+00:00"

    [camera]                         # intrinsics, from `calibrate --board --images`
    width = 316
    height = 208
    matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortion = [k1, k2, p1, p2, k3]
    rms_px = 0.12

    [plate]                          # camera-from-plate pose at the home pose
    rvec = [rx, ry, rz]              # Rodrigues, rad
    tvec_mm = [tx, ty, tz]
    rms_px = 0.1
    centre_px = [u, v]               # derived, for people: what the sketch hard-codes
    ...

    [points]                         # Pixy2 point calibration, from `calibrate --points`
    model = "homography+radial"
    homography = [[...], [...], [...]]
    ...

The camera in the base frame combines ``[plate]`` with the rig's home pose
from the kinematics: base <- plate(home) <- camera.

Every value is checked where it is read, for type and for what a real camera can
be: a focal length between 0.05 and 20 image widths (fields of view from 5 to 170
deg), square-ish pixels, the principal point in the image, bounded distortion, a
plate in front of the camera within 100 m; a point homography that is not singular,
has no horizon inside the image and maps it onto 1 cm to 20 m of plate. A file that
fails is one :class:`CalibrationError` line, at ``calibration show`` already, never
a crash once the motors are on.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ballplate.core.config import RigConfig, dict_to_toml
from ballplate.core.errors import CalibrationError
from ballplate.core.files import check_regular, write_text_atomic

FORMAT = 1
DEFAULT_NAME = "calibration.toml"
ENV_VAR = "BALLPLATE_CALIBRATION"


def default_path() -> Path:
    """Where ``track``/``balance`` look when no ``--calibration`` is given.

    ``$BALLPLATE_CALIBRATION`` if set, else ``./calibration.toml`` if it exists,
    else ``~/.config/ballplate/calibration.toml`` (also where ``calibrate``
    writes by default).
    """
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env)
    local = Path.cwd() / DEFAULT_NAME
    if local.exists():
        return local
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "ballplate" / DEFAULT_NAME


@dataclass
class CameraSection:
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    rms_px: float


@dataclass
class PlateSection:
    rvec: np.ndarray  # camera-from-plate, rad
    tvec: np.ndarray  # m
    rms_px: float
    views: int = 1
    board_offset_mm: tuple[float, float] = (0.0, 0.0)
    board_thickness_mm: float = 0.0
    derived: dict = field(default_factory=dict)


@dataclass
class PointsSection:
    model: str  # "homography" | "homography+radial"
    H: np.ndarray  # 3x3, (u', v', 1) -> plate (x, y) in m (at the ball-centre plane)
    k1: float  # radial term about centre_px, per px^2
    centre_px: tuple[float, float]
    rms_mm: float
    max_mm: float
    marks: int
    width: int = 0
    height: int = 0


@dataclass
class CalibrationData:
    """What is in the file (no rig needed)."""

    board: str = ""
    source: str = ""
    date: str = ""
    camera: CameraSection | None = None
    plate: PlateSection | None = None
    points: PointsSection | None = None

    @property
    def image_size(self) -> tuple[int, int] | None:
        if self.camera is not None:
            return self.camera.width, self.camera.height
        if self.points is not None and self.points.width:
            return self.points.width, self.points.height
        return None

    # ---------------------------------------------------------------- write
    def to_dict(self) -> dict:
        out: dict = {"format": FORMAT, "board": self.board, "source": self.source,
                     "date": self.date or now_iso()}
        if self.camera is not None:
            c = self.camera
            out["camera"] = {"width": int(c.width), "height": int(c.height),
                             "matrix": [[float(v) for v in row] for row in c.K],
                             "distortion": [float(v) for v in np.ravel(c.dist)[:5]],
                             "rms_px": float(c.rms_px)}
        if self.plate is not None:
            p = self.plate
            out["plate"] = {"rvec": [float(v) for v in p.rvec], "tvec_mm": [float(v) * 1000 for v in p.tvec],
                            "rms_px": float(p.rms_px), "views": int(p.views),
                            "board_offset_mm": [float(v) for v in p.board_offset_mm],
                            "board_thickness_mm": float(p.board_thickness_mm)}
            out["plate"].update(p.derived)
        if self.points is not None:
            q = self.points
            out["points"] = {"model": q.model, "homography": [[float(v) for v in row] for row in q.H],
                             "k1_per_px2": float(q.k1), "centre_px": [float(v) for v in q.centre_px],
                             "rms_mm": float(q.rms_mm), "max_mm": float(q.max_mm), "marks": int(q.marks),
                             "width": int(q.width), "height": int(q.height)}
        return out

    def write(self, path: str | Path) -> Path:
        """Write atomically (:func:`ballplate.core.files.write_text_atomic`)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = "# ballplate calibration (see docs/reference/calibration-file.md)\n" + dict_to_toml(self.to_dict()) + "\n"
        write_text_atomic(path, text)
        return path


def now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


# -------------------------------------------------------------------- read
def read_calibration(path: str | Path) -> CalibrationData:
    """Parse and check a calibration file; any problem is one :class:`CalibrationError` line."""
    path = Path(path)
    check_regular(path, "calibration")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CalibrationError(f"{path}: no such calibration file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read: {exc}") from None
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise CalibrationError(f"{path}: corrupt calibration file (not valid TOML: {exc})") from None
    try:
        return _parse(data)
    except CalibrationError as exc:
        raise CalibrationError(f"{path}: corrupt calibration file: {exc}") from None


def calibration_meta(path: str | Path | None) -> dict | None:
    """The calibration a run used, for its dataset's meta.json: the file and its content (None: none)."""
    if path is None:
        return None
    return {"path": str(path), **read_calibration(path).to_dict()}


def read_existing(path: Path, force: bool) -> CalibrationData | None:
    """The calibration already at ``path`` that a new run would replace; None if there is none.

    An unreadable one is an error (it is not replaced) unless ``force``.
    """
    if not path.exists():
        return None
    try:
        return read_calibration(path)
    except CalibrationError as exc:
        if not force:
            raise CalibrationError(f"{exc}; not replacing it (use --force)") from None
        return None


def _num(sec: dict, key: str, where: str) -> float:
    v = sec.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CalibrationError(f"{where}.{key}: expected a finite number, got {v!r}")
    return float(v)


def _int(sec: dict, key: str, where: str, positive: bool = True) -> int:
    v = sec.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or v < 0 or (positive and v == 0):
        kind = "a positive" if positive else "a non-negative"
        raise CalibrationError(f"{where}.{key}: expected {kind} integer, got {v!r}")
    return v


def _array(sec: dict, key: str, where: str, shape: tuple[int, ...]) -> np.ndarray:
    v = sec.get(key)
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != shape or not np.all(np.isfinite(arr)):
        dims = "x".join(str(s) for s in shape)
        raise CalibrationError(f"{where}.{key}: expected {dims} finite numbers, got {v!r}")
    return arr


def _table(data: dict, key: str) -> dict | None:
    v = data.get(key)
    if v is None:
        return None
    if not isinstance(v, dict):
        raise CalibrationError(f"[{key}]: expected a table")
    return v


MIN_FOCAL_WIDTHS, MAX_FOCAL_WIDTHS = 0.05, 20.0  # f / image width: 170 deg to 5 deg of view
MAX_ASPECT = 2.0
MAX_RADIAL, MAX_TANGENTIAL = 1000.0, 1.0
MAX_PLATE_DISTANCE_M = 100.0
FOOTPRINT_M = (0.01, 20.0)  # what a point calibration's image may span on the plate


def check_camera(cam: CameraSection) -> None:
    """The intrinsics of a real camera of this image size (CalibrationError otherwise)."""
    w, h = cam.width, cam.height
    if not (8 <= w <= 100000 and 8 <= h <= 100000):
        raise CalibrationError(f"camera.width/height {w}x{h}: not an image size")
    K = cam.K
    fx, fy, skew, cx, cy = K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]
    for name, f in (("fx", fx), ("fy", fy)):
        if not MIN_FOCAL_WIDTHS * w <= f <= MAX_FOCAL_WIDTHS * w:
            raise CalibrationError(f"camera.matrix: {name} = {f:g} px is not a focal length for a {w} px wide "
                                   f"image ({MIN_FOCAL_WIDTHS:g}-{MAX_FOCAL_WIDTHS:g} widths)")
    if not 1.0 / MAX_ASPECT <= fx / fy <= MAX_ASPECT:
        raise CalibrationError(f"camera.matrix: fx/fy = {fx / fy:.3g}, pixels that far from square are not plausible")
    if abs(skew) > 0.1 * fx:
        raise CalibrationError(f"camera.matrix: skew {skew:g} px is not plausible (at most 0.1 fx)")
    if not (0 <= cx <= w and 0 <= cy <= h):
        raise CalibrationError(f"camera.matrix: principal point ({cx:g}, {cy:g}) is outside the {w}x{h} image")
    d = np.ravel(cam.dist)
    radial, tangential = d[[0, 1, 4]], d[[2, 3]]
    if np.any(np.abs(radial) > MAX_RADIAL) or np.any(np.abs(tangential) > MAX_TANGENTIAL):
        raise CalibrationError(f"camera.distortion {list(map(float, d))}: coefficients out of range "
                               f"(radial within +-{MAX_RADIAL:g}, tangential within +-{MAX_TANGENTIAL:g})")
    if not 0 <= cam.rms_px <= 1000:
        raise CalibrationError(f"camera.rms_px {cam.rms_px:g}: expected 0-1000")


def check_points(pts: PointsSection, size: tuple[int, int] | None) -> None:
    """A point calibration that maps the image onto a plausible piece of plate."""
    H = pts.H / np.max(np.abs(pts.H)) if np.max(np.abs(pts.H)) > 0 else pts.H
    cond = np.linalg.cond(H) if np.all(np.isfinite(H)) else math.inf
    if not math.isfinite(cond) or cond > 1e12:
        raise CalibrationError("points.homography: singular (it maps the image onto a line or a point)")
    for key in ("rms_mm", "max_mm"):
        v = getattr(pts, key)
        if not 0 <= v <= 1e4:
            raise CalibrationError(f"points.{key} {v:g}: expected 0-10000 mm")
    if pts.marks < 4:
        raise CalibrationError(f"points.marks {pts.marks}: a homography needs at least 4 marks")
    if size is None:
        return
    w, h = size
    cu, cv = pts.centre_px
    if not (-w <= cu <= 2 * w and -h <= cv <= 2 * h):
        raise CalibrationError(f"points.centre_px ({cu:g}, {cv:g}): far outside the {w}x{h} image")
    corners = np.array([[0, 0], [w, 0], [0, h], [w, h], [w / 2, h / 2]], float)
    d = corners - np.array(pts.centre_px)
    r2 = np.sum(d * d, axis=1, keepdims=True)
    if np.any(np.abs(pts.k1 * r2) >= 0.5):
        raise CalibrationError(f"points.k1_per_px2 {pts.k1:g}: the radial term folds the {w}x{h} image over")
    p = np.array(pts.centre_px) + d * (1.0 + pts.k1 * r2)
    hom = np.concatenate([p, np.ones((5, 1))], 1) @ H.T
    den = hom[:, 2]
    if not (np.all(den > 0) or np.all(den < 0)) or np.min(np.abs(den)) < 1e-9 * np.max(np.abs(hom)):
        raise CalibrationError("points.homography: its horizon crosses the image (no plate behind some pixels)")
    xy = hom[:, :2] / den[:, None]
    span = float(np.max(np.ptp(xy[:4], axis=0)))
    if not FOOTPRINT_M[0] <= span <= FOOTPRINT_M[1] or float(np.hypot(*xy[4])) > FOOTPRINT_M[1]:
        raise CalibrationError(f"points.homography: the {w}x{h} image would span {span:.3g} m of plate with its "
                               f"centre at ({xy[4][0]:.3g}, {xy[4][1]:.3g}) m; a camera over a ball plate sees "
                               f"{FOOTPRINT_M[0] * 100:g} cm to {FOOTPRINT_M[1]:g} m")


def check_plate(plate: PlateSection) -> None:
    if np.linalg.norm(plate.rvec) > 4 * math.pi:
        raise CalibrationError("plate.rvec: not a rotation vector (more than two turns)")
    dist = float(np.linalg.norm(plate.tvec))
    if plate.tvec[2] <= 0:
        raise CalibrationError("plate.tvec_mm: the plate must be in front of the camera (z > 0)")
    if dist > MAX_PLATE_DISTANCE_M:
        raise CalibrationError(f"plate.tvec_mm: the plate {dist:.3g} m from the camera is not plausible")
    if not 0 <= plate.rms_px <= 1000:
        raise CalibrationError(f"plate.rms_px {plate.rms_px:g}: expected 0-1000")
    if not 0 <= plate.board_thickness_mm <= 1000 or not all(abs(v) <= 10000 for v in plate.board_offset_mm):
        raise CalibrationError("plate.board_thickness_mm/board_offset_mm: out of range")


def _parse(data: dict) -> CalibrationData:
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        raise CalibrationError(f"format {fmt!r} is not supported (this version reads {FORMAT})")
    out = CalibrationData(str(data.get("board", "")), str(data.get("source", "")), str(data.get("date", "")))
    cam = _table(data, "camera")
    if cam is not None:
        K = _array(cam, "matrix", "camera", (3, 3))
        if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1) > 1e-9 or K[1, 0] or K[2, 0] or K[2, 1]:
            raise CalibrationError("camera.matrix: not a camera matrix [[fx,s,cx],[0,fy,cy],[0,0,1]]")
        out.camera = CameraSection(_int(cam, "width", "camera"), _int(cam, "height", "camera"), K,
                                   _array(cam, "distortion", "camera", (5,)), _num(cam, "rms_px", "camera"))
        check_camera(out.camera)
    plate = _table(data, "plate")
    if plate is not None:
        if out.camera is None:
            raise CalibrationError("[plate] needs a [camera] section")
        off = plate.get("board_offset_mm", [0.0, 0.0])
        derived = {k: v for k, v in plate.items() if k not in
                   ("rvec", "tvec_mm", "rms_px", "views", "board_offset_mm", "board_thickness_mm")}
        out.plate = PlateSection(_array(plate, "rvec", "plate", (3,)),
                                 _array(plate, "tvec_mm", "plate", (3,)) / 1000.0,
                                 _num(plate, "rms_px", "plate"), _int({"views": 1, **plate}, "views", "plate"),
                                 tuple(_array({"board_offset_mm": off}, "board_offset_mm", "plate", (2,))),
                                 _num({"board_thickness_mm": 0.0, **plate}, "board_thickness_mm", "plate"),
                                 derived)
        check_plate(out.plate)
    pts = _table(data, "points")
    if pts is not None:
        model = pts.get("model")
        if model not in ("homography", "homography+radial"):
            raise CalibrationError(f"points.model: expected 'homography' or 'homography+radial', got {model!r}")
        out.points = PointsSection(model, _array(pts, "homography", "points", (3, 3)),
                                   _num(pts, "k1_per_px2", "points"),
                                   tuple(_array(pts, "centre_px", "points", (2,))),
                                   _num(pts, "rms_mm", "points"), _num(pts, "max_mm", "points"),
                                   _int(pts, "marks", "points"),
                                   _int({"width": 0, **pts}, "width", "points", positive=False),
                                   _int({"height": 0, **pts}, "height", "points", positive=False))
        q = out.points
        check_points(q, (q.width, q.height) if q.width and q.height else None)
    if out.camera is None and out.points is None:
        raise CalibrationError("neither a [camera] nor a [points] section")
    return out


# ---------------------------------------------------------------- for the loop
@dataclass
class Calibration:
    """A calibration bound to a rig: ``.camera`` in the base frame, ``.mapper()`` for the loop."""

    data: CalibrationData
    rig: RigConfig
    path: Path | None = None

    @property
    def camera(self):
        """The calibrated :class:`~ballplate.geometry.camera.PinholeCamera` in the base frame.

        Without a ``[plate]`` section the rig's nominal camera pose is kept and
        only the intrinsics are replaced.
        """
        from ballplate.geometry.camera import PinholeCamera, plate_frame

        c = self.data.camera
        if c is None:
            raise CalibrationError("this calibration has no [camera] section (points only)")
        nominal = PinholeCamera.nominal(self.rig)
        if self.data.plate is None:
            return PinholeCamera(c.width, c.height, c.K.copy(), c.dist.copy(), nominal.R_bc, nominal.c_b)
        R_cp = rodrigues(self.data.plate.rvec)
        t_cp = self.data.plate.tvec
        R_bp, o_b = plate_frame(self.rig, (self.rig.geometry.home_height, 0.0, 0.0))
        R_bc = R_bp @ R_cp.T
        c_b = o_b + R_bp @ (-R_cp.T @ t_cp)
        return PinholeCamera(c.width, c.height, c.K.copy(), c.dist.copy(), R_bc, c_b)

    def mapper(self):
        """The tilt-aware :class:`CameraMapper` when there is a camera, else the point fit."""
        from ballplate.geometry.mapping import CameraMapper, PointMapper

        if self.data.camera is not None:
            return CameraMapper(self.rig, self.camera)
        return PointMapper(self.data.points)


def load_calibration(path: str | Path | None, rig: RigConfig) -> Calibration:
    """Load ``path`` (None: :func:`default_path`) and check it fits the rig's camera."""
    p = Path(path) if path is not None else default_path()
    data = read_calibration(p)
    size = data.image_size
    want = (rig.camera.width_px, rig.camera.height_px)
    if size is not None and tuple(size) != want:
        raise CalibrationError(f"{p}: calibration is for a {size[0]}x{size[1]} camera but the rig's "
                               f"camera is {want[0]}x{want[1]}; recalibrate or fix camera.width_px/height_px")
    if data.points is not None and size is None:  # a point fit without its size: judge it at the rig's
        try:
            check_points(data.points, want)
        except CalibrationError as exc:
            raise CalibrationError(f"{p}: corrupt calibration file: {exc}") from None
    return Calibration(data, rig, p)


def rodrigues(rvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (no OpenCV needed in the loop)."""
    r = np.asarray(rvec, float).ravel()
    theta = float(np.linalg.norm(r))
    if theta < 1e-15:
        return np.eye(3)
    k = r / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * Kx + (1 - math.cos(theta)) * (Kx @ Kx)
