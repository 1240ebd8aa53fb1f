"""Calibration boards: the SPEC strings, their geometry, detection in an image, printing.

Two kinds, written on the command line as

* ``chessboard:COLSxROWS:SQUARE_MM`` - COLS x ROWS *inner* corners (OpenCV's
  ``patternSize``); the printed board has (COLS+1) x (ROWS+1) squares with a
  black square at the top-left.
* ``charuco:SQUARESXxSQUARESY:SQUARE_MM:MARKER_MM:DICT`` - OpenCV's
  ``CharucoBoard((SQUARESX, SQUARESY), square, marker, dictionary)``.

Object points are in the board frame of OpenCV (x along the columns, y along
the rows, z = x cross y, into the printed face), in metres. Detection always
refines to sub-pixel accuracy and returns a :class:`Detection` or the reason
the view cannot be used, so the caller can list every rejected view.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ballplate.core.errors import CalibrationError
from ballplate.core.files import atomic_path, check_writable

# Sub-pixel refinement: a (5, 5) window as in OpenCV's own calibration test, smaller for tiny squares.
SUBPIX_WINDOW = (5, 5)
SUBPIX_CRITERIA = (3, 100, 0.001)  # EPS + COUNT: converge to 0.001 px (OpenCV's test stops at 0.1 px)
MIN_CHARUCO_CORNERS = 6



MAX_BOARD_SIDE = 200  # squares/corners along a side: far beyond any printable board
MAX_RENDER_PIXELS = 400_000_000  # a board image larger than this is a typo, not a board

@dataclass(frozen=True)
class BoardSpec:
    """A parsed SPEC. ``cols``/``rows`` are inner corners (chessboard) or squares (ChArUco)."""

    kind: str  # "chessboard" | "charuco"
    cols: int
    rows: int
    square_mm: float
    marker_mm: float = 0.0
    dictionary: str = ""

    # ------------------------------------------------------------ parsing
    @classmethod
    def parse(cls, text: str) -> "BoardSpec":
        """Parse a SPEC string; a malformed one is a one-line :class:`CalibrationError`."""
        usage = ("expected chessboard:COLSxROWS:SQUARE_MM or "
                 "charuco:SQUARESXxSQUARESY:SQUARE_MM:MARKER_MM:DICT")
        parts = str(text).strip().split(":")
        kind = parts[0].lower()
        if kind not in ("chessboard", "charuco"):
            raise CalibrationError(f"board spec {text!r}: unknown kind {parts[0]!r}; {usage}")
        want = 3 if kind == "chessboard" else 5
        if len(parts) != want:
            raise CalibrationError(f"board spec {text!r}: {usage}")
        m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", parts[1])
        if not m:
            raise CalibrationError(f"board spec {text!r}: size {parts[1]!r} is not COLSxROWS")
        cols, rows = int(m.group(1)), int(m.group(2))
        if max(cols, rows) > MAX_BOARD_SIDE:
            raise CalibrationError(f"board spec {text!r}: at most {MAX_BOARD_SIDE} squares or corners "
                                   "along a side")
        square = _positive_mm(text, "square", parts[2])
        if kind == "chessboard":
            if cols < 3 or rows < 3:
                raise CalibrationError(f"board spec {text!r}: need at least 3x3 inner corners")
            return cls(kind, cols, rows, square)
        if cols < 2 or rows < 2 or cols * rows < 6:
            raise CalibrationError(f"board spec {text!r}: a ChArUco board needs at least 2x2 squares")
        marker = _positive_mm(text, "marker", parts[3])
        if marker >= square:
            raise CalibrationError(f"board spec {text!r}: marker ({marker} mm) must be smaller "
                                   f"than the square ({square} mm)")
        name = parts[4].strip().upper()
        dictionary_id(name)  # validates
        spec = cls(kind, cols, rows, square, marker, name)
        needed = (cols * rows) // 2
        size = int(re.search(r"_(\d+)$", name).group(1)) if re.search(r"_(\d+)$", name) else None
        if size is not None and needed > size:
            raise CalibrationError(f"board spec {text!r}: {needed} markers needed but "
                                   f"{name} has only {size}")
        return spec

    def __str__(self) -> str:
        sq = _number_text(self.square_mm)
        if self.kind == "chessboard":
            return f"chessboard:{self.cols}x{self.rows}:{sq}"
        return f"charuco:{self.cols}x{self.rows}:{sq}:{_number_text(self.marker_mm)}:{self.dictionary}"

    # ----------------------------------------------------------- geometry
    @property
    def square(self) -> float:
        return self.square_mm / 1000.0

    @property
    def squares(self) -> tuple[int, int]:
        """Printed squares (across, down)."""
        if self.kind == "chessboard":
            return self.cols + 1, self.rows + 1
        return self.cols, self.rows

    @property
    def size_mm(self) -> tuple[float, float]:
        """Printed pattern size without margin (width, height) in mm."""
        sx, sy = self.squares
        return sx * self.square_mm, sy * self.square_mm

    @property
    def corner_count(self) -> int:
        if self.kind == "chessboard":
            return self.cols * self.rows
        return (self.cols - 1) * (self.rows - 1)

    def all_object_points(self) -> np.ndarray:
        """Every corner in the board frame (N, 3) m, in detection id order."""
        if self.kind == "chessboard":
            gx, gy = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
            pts = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], -1) * self.square
            return pts.astype(np.float64)
        return np.asarray(self.cv_board().getChessboardCorners(), np.float64).reshape(-1, 3)

    def texture_origin_mm(self) -> tuple[float, float]:
        """Where board-frame (0, 0) lies from the pattern's top-left outer corner (mm)."""
        if self.kind == "chessboard":
            return self.square_mm, self.square_mm
        return 0.0, 0.0

    @property
    def symmetric(self) -> bool:
        """True when a 180-degree turn maps the board onto itself (its pose is then ambiguous)."""
        return self.kind == "chessboard" and (self.cols + self.rows) % 2 == 0

    def cv_board(self):
        """The OpenCV ``CharucoBoard`` (ChArUco specs only)."""
        import cv2

        if self.kind != "charuco":
            raise CalibrationError("a chessboard has no OpenCV board object")
        dic = cv2.aruco.getPredefinedDictionary(dictionary_id(self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square, self.marker_mm / 1000.0, dic)


def _number_text(x: float) -> str:
    return f"{x:g}"


def _positive_mm(text: str, what: str, value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise CalibrationError(f"board spec {text!r}: {what} size {value!r} is not a number (mm)") from None
    if not (math.isfinite(v) and v > 0):
        raise CalibrationError(f"board spec {text!r}: {what} size must be positive, got {value}")
    return v


def dictionary_id(name: str) -> int:
    """OpenCV's id for a predefined ArUco dictionary name such as ``DICT_6X6_250``."""
    import cv2

    key = name.strip().upper()
    if not key.startswith("DICT_") or not hasattr(cv2.aruco, key):
        known = sorted(k for k in dir(cv2.aruco) if k.startswith("DICT_") and k == k.upper())
        raise CalibrationError(f"unknown ArUco dictionary {name!r} (known: {', '.join(known)})")
    return int(getattr(cv2.aruco, key))


# ------------------------------------------------------------------ detection
@dataclass
class Detection:
    """The corners found in one view: image points (N, 2) px, object points (N, 3) m, ids."""

    name: str
    image_size: tuple[int, int]  # (width, height)
    image_points: np.ndarray
    object_points: np.ndarray
    ids: np.ndarray

    @property
    def count(self) -> int:
        return int(self.image_points.shape[0])


@dataclass
class Rejection:
    name: str
    reason: str


def to_gray(image: np.ndarray) -> np.ndarray:
    import cv2

    if image.ndim == 2:
        return image
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def detect(spec: BoardSpec, image: np.ndarray, name: str = "") -> Detection | Rejection:
    """Find the board in one image; a :class:`Rejection` says why a view is unusable."""
    gray = to_gray(np.asarray(image))
    if gray.dtype != np.uint8:
        return Rejection(name, f"unsupported pixel type {gray.dtype}")
    if spec.kind == "chessboard":
        return _detect_chessboard(spec, gray, name)
    return _detect_charuco(spec, gray, name)


def _detect_chessboard(spec: BoardSpec, gray: np.ndarray, name: str) -> Detection | Rejection:
    import cv2

    size = (gray.shape[1], gray.shape[0])
    found, corners = cv2.findChessboardCorners(gray, (spec.cols, spec.rows))
    if not found:
        # The sector-based detector copes with blur and low resolution (PixyMon frames).
        found, corners = cv2.findChessboardCornersSB(gray, (spec.cols, spec.rows),
                                                     flags=cv2.CALIB_CB_EXHAUSTIVE)
        if not found:
            return Rejection(name, f"no {spec.cols}x{spec.rows} chessboard found")
    # A board with a row or column more also holds the spec's pattern, and the detector
    # finds it: a wrong spec would calibrate with every square misplaced by one. No
    # CALIB_CB_FAST_CHECK here: on PixyMon-sized views (datasets/board1) it misses the larger board;
    # and both thresholdings, since on dim views each misses it somewhere the other does not.
    searches = (cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE, 0)
    for cols, rows in ((spec.cols + 1, spec.rows), (spec.cols, spec.rows + 1)):
        for flags in searches:
            ok, bigger = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
            if ok and _outer_lines_are_corners(gray, bigger.reshape(rows, cols, 2)):
                return Rejection(name, f"a larger chessboard is in view ({cols}x{rows} inner corners, not "
                                       f"{spec.cols}x{spec.rows}): check the --board spec")
    corners = np.ascontiguousarray(corners, np.float32).reshape(-1, 1, 2)
    cv2.cornerSubPix(gray, corners, _subpix_window(corners, spec.cols), (-1, -1), SUBPIX_CRITERIA)
    pts = corners.reshape(-1, 2).astype(np.float64)
    pts = _orient_chessboard(spec, gray, pts)
    ids = np.arange(pts.shape[0])
    return Detection(name, size, pts, spec.all_object_points(), ids)


def _saddle(gray: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """How much each grid point looks like a chessboard corner (rows, cols): the contrast between
    its two diagonal pairs of quadrants, sampled a third of a square away along the grid."""
    g = grid.astype(np.float64)
    a = np.gradient(g, axis=1)  # along a row: one square
    b = np.gradient(g, axis=0) if g.shape[0] > 1 else np.zeros_like(g)
    H, W = gray.shape[:2]

    def at(p):
        u = np.clip(np.rint(p[..., 0]).astype(int), 0, W - 1)
        v = np.clip(np.rint(p[..., 1]).astype(int), 0, H - 1)
        return gray[v, u].astype(np.float64)

    k = 0.3
    pp, mm = at(g + k * (a + b)), at(g - k * (a + b))
    pm, mp = at(g + k * (a - b)), at(g - k * (a - b))
    return np.abs((pp + mm) - (pm + mp)) / 2


def _outer_lines_are_corners(gray: np.ndarray, grid: np.ndarray) -> bool:
    """A detection of a larger board is real when its first and last rows and columns are chessboard
    corners like the inner ones; a false one runs along the board's outer edge, which is no saddle."""
    s = _saddle(gray, grid)
    inner = np.median(s[1:-1, 1:-1]) if s.shape[0] > 2 and s.shape[1] > 2 else np.median(s)
    outer = [s[0, :], s[-1, :], s[:, 0], s[:, -1]]
    return bool(inner > 0 and min(np.median(line) for line in outer) > 0.5 * inner)


def corner_spacing(points: np.ndarray, cols: int) -> float:
    """Smallest distance (px) between neighbouring corners of a full chessboard grid."""
    g = np.asarray(points, float).reshape(-1, cols, 2)
    across = np.linalg.norm(np.diff(g, axis=1), axis=2)
    down = np.linalg.norm(np.diff(g, axis=0), axis=2) if g.shape[0] > 1 else across
    return float(min(across.min(), down.min()))


def _subpix_window(corners: np.ndarray, cols: int) -> tuple[int, int]:
    """OpenCV's (5, 5) unless the squares are so small that the window would reach the next corner."""
    half = int(max(2, min(SUBPIX_WINDOW[0], corner_spacing(corners.reshape(-1, 2), cols) * 0.5)))
    return half, half


def _orient_chessboard(spec: BoardSpec, gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Order corners so corner 0 touches the black corner square (OpenCV may start at either end).

    Only an asymmetric board (COLS + ROWS odd) has a defined orientation; the
    plate pose needs one, intrinsics do not care. The four squares round corner 0
    decide; where the frame cuts one of them off, the four round the last corner
    do (white outside it when corner 0 is right, so their vote counts the other
    way); with both cut off the order stays as found.
    """
    import cv2

    if spec.symmetric:
        return pts
    obj = spec.all_object_points()[:, :2] / spec.square
    H, _ = cv2.findHomography(obj, pts)
    if H is None:
        return pts
    # outside square (-,-) and inner (+,+) are black, the two others white, when corner 0 is right
    probes = np.array([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]])
    vote = _corner_vote(gray, H, probes)
    if vote is None:
        far = _corner_vote(gray, H, np.array([spec.cols - 1, spec.rows - 1]) - probes)
        vote = None if far is None else -far
    if vote is not None and vote > 0:
        return pts[::-1].copy()
    return pts


def _corner_vote(gray: np.ndarray, H: np.ndarray, probes: np.ndarray) -> float | None:
    """Grey of the probes' squares (mapped through the board's homography ``H``), the first and
    last against the middle two; None when a probe's centre pixel is outside the image."""
    import cv2

    uv = cv2.perspectiveTransform(probes.reshape(-1, 1, 2), H).reshape(-1, 2)
    vals = []
    for u, v in uv:
        iu, iv = int(round(u)), int(round(v))
        if not (0 <= iu < gray.shape[1] and 0 <= iv < gray.shape[0]):
            return None
        vals.append(float(gray[max(iv - 1, 0):iv + 2, max(iu - 1, 0):iu + 2].mean()))
    return vals[0] + vals[3] - (vals[1] + vals[2])


def _detect_charuco(spec: BoardSpec, gray: np.ndarray, name: str) -> Detection | Rejection:
    import cv2

    board = spec.cv_board()
    detector = cv2.aruco.CharucoDetector(board)
    corners, ids, marker_corners, marker_ids = detector.detectBoard(gray)
    n_markers = 0 if marker_ids is None else len(marker_ids)
    if ids is None or len(ids) == 0:
        return Rejection(name, f"no ChArUco corners found ({n_markers} markers of {spec.dictionary} seen)")
    if len(ids) < MIN_CHARUCO_CORNERS:
        return Rejection(name, f"only {len(ids)} ChArUco corners (need {MIN_CHARUCO_CORNERS})")
    if board.checkCharucoCornersCollinear(ids):
        return Rejection(name, "ChArUco corners are collinear")
    # detectBoard's corners are already refined (interpolated through the markers' homographies
    # and sub-pixel); a second cornerSubPix with a (5, 5) window left them as they were with
    # squares of ~24 px and 1.2-1.4x further from the truth with ~40 px squares on rendered views
    # of known intrinsics (python benchmarks/bench_calibration.py --charuco), so there is none
    corners = np.asarray(corners, np.float64).reshape(-1, 2)
    ids = np.asarray(ids).ravel().astype(int)
    obj = spec.all_object_points()[ids]
    return Detection(name, (gray.shape[1], gray.shape[0]), corners, obj, ids)


# ------------------------------------------------------------------ printing
def render_pattern(spec: BoardSpec, px_per_mm: float, margin_mm: float = 0.0) -> np.ndarray:
    """The board as a greyscale image at ``px_per_mm``, true scale to within half a pixel.

    Square edges fall at ``round(k * square * px_per_mm)`` so the overall size is
    exact and no square is off by more than one pixel.
    """
    import cv2

    w_mm, h_mm = spec.size_mm
    W = int(round(w_mm * px_per_mm))
    H = int(round(h_mm * px_per_mm))
    if W * H > MAX_RENDER_PIXELS:
        raise CalibrationError(f"board image would be {W}x{H} px ({W * H / 1e6:.0f} Mpx); lower --dpi or "
                               f"the square size (at most {MAX_RENDER_PIXELS / 1e6:.0f} Mpx)")
    if W < 2 * spec.squares[0] or H < 2 * spec.squares[1]:
        raise CalibrationError(f"resolution too low: {px_per_mm * 25.4:.0f} dpi gives a "
                               f"{W}x{H} px board")
    if spec.kind == "chessboard":
        img = np.full((H, W), 255, np.uint8)
        sx, sy = spec.squares
        xs = [int(round(k * spec.square_mm * px_per_mm)) for k in range(sx + 1)]
        ys = [int(round(k * spec.square_mm * px_per_mm)) for k in range(sy + 1)]
        xs[-1], ys[-1] = W, H
        for j in range(sy):
            for i in range(sx):
                if (i + j) % 2 == 0:
                    img[ys[j]:ys[j + 1], xs[i]:xs[i + 1]] = 0
    else:
        img = spec.cv_board().generateImage((W, H), marginSize=0, borderBits=1)
    m = int(round(margin_mm * px_per_mm))
    if m > 0:
        img = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
    return img


def label_board(img: np.ndarray, spec: BoardSpec, margin_px: int) -> bool:
    """Write the spec and the square size in the bottom margin (in place), small and clear of the
    board, so a print says what it is and what to measure. False when the margin is too thin."""
    import cv2

    if margin_px < 14:
        return False
    text = f"{spec}   square {spec.square_mm:g} mm: measure it; print at 100 %, not fit to page"
    H, W = img.shape[:2]
    font = cv2.FONT_HERSHEY_SIMPLEX
    (tw, th), _ = cv2.getTextSize(text, font, 1.0, 1)
    scale = min(0.35 * margin_px / th, 0.9 * W / tw)
    thick = max(1, int(round(scale * 1.5)))
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    if th < 6:
        return False
    org = ((W - tw) // 2, H - (margin_px - th) // 2 - base // 2)
    cv2.putText(img, text, org, font, scale, 0, thick, cv2.LINE_AA)
    return True


def write_board_png(spec: BoardSpec, path, dpi: float = 300.0, margin_mm: float = 10.0) -> dict:
    """Write a printable PNG (with its DPI recorded) atomically; returns what was written."""
    from pathlib import Path

    from PIL import Image

    if not (math.isfinite(dpi) and 50 <= dpi <= 2400):
        raise CalibrationError(f"--dpi must be between 50 and 2400, got {dpi:g}")
    if not (math.isfinite(margin_mm) and margin_mm >= 0):
        raise CalibrationError(f"--margin-mm must not be negative, got {margin_mm:g}")
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise CalibrationError(f"{path}: the board is written as PNG; name the file *.png")
    check_writable(path, "--out")
    img = render_pattern(spec, dpi / 25.4, margin_mm)
    label_board(img, spec, int(round(margin_mm * dpi / 25.4)))
    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(img).save(tmp, format="PNG", dpi=(dpi, dpi))
    sq_px = spec.square_mm * dpi / 25.4
    return {"path": str(path), "width_px": img.shape[1], "height_px": img.shape[0], "dpi": dpi,
            "width_mm": img.shape[1] / dpi * 25.4, "height_mm": img.shape[0] / dpi * 25.4,
            "square_px": sq_px}
