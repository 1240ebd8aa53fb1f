"""Pixy2 point calibration: the ball on known marks, averaged blocks, a fitted pixel -> plate map.

A Pixy2 in normal use sends blocks, not frames, so no board can be seen. The
user puts the ball on marks at known plate positions (the centre and a ring,
or a ``--marks`` CSV ``name,x_mm,y_mm``); the blocks at each mark are averaged
(a median, robust to a stray blob) and a homography, plus a radial term about
the image centre when there are enough marks, is fitted from pixels to the
ball-centre plane at the home pose. Residuals per mark say how good it is.

Recorded input (non-interactive): a CSV ``frame,t_s,u_px,v_px,mark`` or a
dataset folder holding ``points.csv`` in that format.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ballplate.calibration.calibfile import PointsSection
from ballplate.core.errors import CalibrationError, DatasetError
from ballplate.core.files import check_regular
from ballplate.vision.locate import BallLocator

DEFAULT_MARKS = {
    "centre": (0.0, 0.0),
    "x+": (100.0, 0.0), "x-": (-100.0, 0.0), "y+": (0.0, 100.0), "y-": (0.0, -100.0),
    "x+y+": (70.0, 70.0), "x+y-": (70.0, -70.0), "x-y+": (-70.0, 70.0), "x-y-": (-70.0, -70.0),
}
MIN_MARKS = 4
RADIAL_MIN_MARKS = 6
MIN_SAMPLES = 3


@dataclass
class MarkFit:
    name: str
    x_mm: float
    y_mm: float
    u_px: float
    v_px: float
    samples: int
    residual_mm: float = math.nan


def read_marks(path: str | Path | None) -> dict[str, tuple[float, float]]:
    """Marks from a CSV ``name,x_mm,y_mm`` (header required), or the nine defaults."""
    if path is None:
        return dict(DEFAULT_MARKS)
    p = Path(path)
    check_regular(p, "--marks")
    try:
        rows = list(csv.DictReader(p.read_text(encoding="utf-8").splitlines()))
    except OSError as exc:
        raise CalibrationError(f"--marks {p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"--marks {p}: not a text CSV (not UTF-8)") from None
    if not rows or not {"name", "x_mm", "y_mm"} <= set(rows[0]):
        raise CalibrationError(f"--marks {p}: expected a CSV with columns name,x_mm,y_mm")
    marks = {}
    for i, r in enumerate(rows, start=2):
        try:
            x, y = float(r["x_mm"]), float(r["y_mm"])
        except (TypeError, ValueError):
            raise CalibrationError(f"--marks {p}: line {i}: x_mm, y_mm must be numbers") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise CalibrationError(f"--marks {p}: line {i}: x_mm, y_mm must be finite")
        name = (r["name"] or "").strip()
        if not name or name in marks:
            raise CalibrationError(f"--marks {p}: line {i}: empty or repeated mark name {name!r}")
        marks[name] = (x, y)
    if len(marks) < MIN_MARKS:
        raise CalibrationError(f"--marks {p}: need at least {MIN_MARKS} marks, got {len(marks)}")
    return marks


def read_blocks(path: str | Path) -> tuple[dict[str, list[tuple[float, float]]], tuple[int, int] | None]:
    """Recorded ball pixels per mark, and the frame size if the recording says.

    ``path`` is a ``ballplate record`` dataset (rows with a ``mark`` column) or
    a CSV ``frame,t_s,u_px,v_px,mark``.
    """
    p = Path(path)
    if p.is_dir() and (p / "meta.json").exists():
        return _read_dataset(p)
    check_regular(p, "--blocks")
    try:
        text = p.read_text(encoding="utf-8")
    except IsADirectoryError:
        raise DatasetError(f"{p}: a folder but not a dataset (no meta.json)") from None
    except OSError as exc:
        raise DatasetError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise DatasetError(f"--blocks {p}: not a text CSV (not UTF-8)") from None
    rows = list(csv.DictReader(text.splitlines()))
    need = {"u_px", "v_px", "mark"}
    if not rows or not need <= set(rows[0]):
        raise DatasetError(f"{p}: expected a CSV with columns frame,t_s,u_px,v_px,mark")
    out: dict[str, list[tuple[float, float]]] = {}
    for i, r in enumerate(rows, start=2):
        if (r.get("u_px") or "").strip() == "":  # a frame with no ball
            continue
        try:
            u, v = float(r["u_px"]), float(r["v_px"])
        except ValueError:
            raise DatasetError(f"{p}: line {i}: u_px, v_px must be numbers") from None
        out.setdefault((r["mark"] or "").strip(), []).append((u, v))
    return out, None


def _read_dataset(p: Path):
    from ballplate.sources.dataset_format import DatasetReader

    reader = DatasetReader(p)
    out: dict[str, list[tuple[float, float]]] = {}
    marked = 0
    for row in reader.rows():
        mark = row.get("mark")
        if mark is None:
            continue
        marked += 1
        if row.get("detected") and row.get("u_px") is not None and row.get("v_px") is not None:
            out.setdefault(str(mark), []).append((float(row["u_px"]), float(row["v_px"])))
    if not marked:
        raise DatasetError(f"{p}: no rows with a 'mark' column (record with `calibrate --points --record`)")
    meta = reader.meta
    w, h = meta.get("width_px"), meta.get("height_px")
    size = (int(w), int(h)) if isinstance(w, int) and isinstance(h, int) else None
    return out, size


def average_marks(marks: dict, samples: dict[str, list[tuple[float, float]]]) -> list[MarkFit]:
    """Median pixel per mark after dropping samples beyond 3 robust sigmas of it."""
    fits = []
    unknown = sorted(set(samples) - set(marks))
    if unknown:
        raise CalibrationError(f"blocks for unknown marks: {', '.join(unknown)} (marks: {', '.join(marks)})")
    for name, (x, y) in marks.items():
        pts = np.asarray(samples.get(name, []), float).reshape(-1, 2)
        if len(pts) < MIN_SAMPLES:
            continue
        med = np.median(pts, axis=0)
        dist = np.hypot(*(pts - med).T)
        mad = max(float(np.median(dist)) * 1.4826, 0.5)
        keep = pts[dist <= 3 * mad]
        c = keep.mean(axis=0)
        fits.append(MarkFit(name, x, y, float(c[0]), float(c[1]), int(len(keep))))
    return fits


def fit_points(fits: list[MarkFit], width: int, height: int) -> PointsSection:
    """Homography (+ radial k1 about the image centre with >= 6 marks), least squares in plate mm."""
    import cv2
    from scipy.optimize import least_squares

    if len(fits) < MIN_MARKS:
        raise CalibrationError(f"too few marks with ball blocks: {len(fits)} (need {MIN_MARKS}; "
                               f"each needs {MIN_SAMPLES}+ samples)")
    px = np.array([[f.u_px, f.v_px] for f in fits])
    xy = np.array([[f.x_mm, f.y_mm] for f in fits]) / 1000.0
    bad = ~(np.isfinite(px).all(axis=1) & np.isfinite(xy).all(axis=1))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise CalibrationError(f"mark {i + 1}: its pixel or plate position is not a finite number "
                               f"(u, v = {px[i, 0]}, {px[i, 1]}; x, y = {xy[i, 0] * 1000}, {xy[i, 1] * 1000} mm)")
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    H0, _ = cv2.findHomography(px, xy, 0)
    if H0 is None:
        raise CalibrationError("the marks are degenerate (collinear or repeated); spread them over the plate")
    H0 = H0 / H0[2, 2]
    radial = len(fits) >= RADIAL_MIN_MARKS
    scale = 1.0 / (max(width, height) / 2.0) ** 2  # k1 is fitted in units of the half-diagonal

    def apply(params):
        H = np.append(params[:8], 1.0).reshape(3, 3)
        k1 = params[8] * scale if radial else 0.0
        d = px - centre
        p = centre + d * (1.0 + k1 * np.sum(d * d, axis=1, keepdims=True))
        h = np.concatenate([p, np.ones((len(p), 1))], 1) @ H.T
        return h[:, :2] / h[:, 2:3], H, k1

    def resid(params):
        return (apply(params)[0] - xy).ravel() * 1000.0  # mm

    x0 = np.append(H0.ravel()[:8], 0.0) if radial else H0.ravel()[:8]
    sol = least_squares(resid, x0, method="lm" if 2 * len(fits) >= len(x0) else "trf")
    est, H, k1 = apply(sol.x)
    res = np.hypot(*((est - xy) * 1000.0).T)
    for f, r in zip(fits, res):
        f.residual_mm = float(r)
    return PointsSection("homography+radial" if radial else "homography", H, float(k1),
                         (float(centre[0]), float(centre[1])), float(np.sqrt(np.mean(res ** 2))),
                         float(res.max()), len(fits), int(width), int(height))


def collect_live(source, marks: dict, samples: int, ask=input, say=print,
                 writer=None, locator: BallLocator | None = None) -> dict[str, list[tuple[float, float]]]:
    """Interactive: for each mark, ask the user to place the ball, then read ``samples`` ball pixels.

    With a :class:`~ballplate.sources.dataset_format.DatasetWriter` every observation is also
    recorded with its ``mark``, so the fit can be re-run from the recording.
    """
    locator = locator or BallLocator()
    out: dict[str, list[tuple[float, float]]] = {}
    for name, (x, y) in marks.items():
        ask(f"put the ball on mark '{name}' at x {x:g} mm, y {y:g} mm and press Enter ")
        got, frames = [], 0
        while len(got) < samples:
            obs = source.read()
            frames += 1
            if obs is not None:
                locator.locate(obs)
            if writer is not None and obs is not None:
                writer.write_frame(obs, mark=name)
            if obs is not None and obs.pixel is not None:
                got.append((float(obs.pixel[0]), float(obs.pixel[1])))
            if frames > samples * 10:
                raise CalibrationError(f"mark '{name}': the camera saw the ball in only {len(got)} of "
                                       f"{frames} frames; check the signature and lighting")
        out[name] = got
        u, v = np.mean(got, axis=0)
        say(f"  {name}: ({u:.2f}, {v:.2f}) px from {len(got)} blocks")
    return out


def record_live(port: str, marks: dict, samples: int, size: tuple[int, int], record: str | None = None,
                ask=input, say=print) -> tuple[dict[str, list[tuple[float, float]]], int, int]:
    """:func:`collect_live` from a Pixy2 on ``port`` (recorded as a dataset in ``record`` when given).

    Returns the blocks of each mark and the frame size (the Pixy2's own when it reports one, else ``size``).
    """
    from ballplate.sources.open import make_pixy2_source

    if samples < MIN_SAMPLES:
        raise CalibrationError(f"--samples: need at least {MIN_SAMPLES}")
    width, height = size
    writer = None
    with make_pixy2_source(port) as src:
        if getattr(src, "resolution", None):
            width, height = src.resolution
        if record:
            from ballplate.sources.dataset_format import DatasetWriter

            writer = DatasetWriter(record, {"source": f"pixy2 {port}", "width_px": width, "height_px": height,
                                            "synthetic": False, "purpose": "calibrate --points"})
        try:
            got = collect_live(src, marks, samples, ask=ask, say=say, writer=writer)
        finally:
            if writer is not None:
                writer.close()
    return got, width, height


def mark_samples(marks: dict, size: tuple[int, int], blocks: str | None = None, port: str | None = None,
                 samples: int = 30, record: str | None = None, ask=input, say=print):
    """The blocks of every mark, recorded (``blocks``) or from a live Pixy2 (``port``).

    Returns
    -------
    (dict, int, int, str)
        The blocks of each mark, the camera's frame size, and where they came from.
    """
    width, height = size
    if blocks:
        got, recorded = read_blocks(blocks)
        if recorded is not None:
            width, height = recorded
        return got, width, height, str(blocks)
    if not port:
        raise CalibrationError("--points needs --blocks FILE (recorded) or --port PORT (live Pixy2)")
    got, width, height = record_live(port, marks, samples, (width, height), record, ask, say)
    return got, width, height, f"pixy2 {port}"
