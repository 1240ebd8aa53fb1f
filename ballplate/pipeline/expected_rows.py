"""The expected-rows format of batch mode: one JSON row per frame, and what "the same" means.

An expectation file is a header line (``{"header": {...}}``) then one row per
frame: the pixels, the plate position, the estimate, the tilt, the step targets
and the SET_TARGETS frame's bytes (hex). Comparing two sets of rows column by
column within :data:`TOLERANCES` turns any change that moves the ball estimate
or the commands into a readable list of differences.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ballplate.core.errors import DatasetError
from ballplate.core.files import atomic_file
from ballplate.pipeline.records import FrameRecord
from ballplate.sources.dataset_files import complete_rows, declared_frames

EXPECTED_NAME = "expected.jsonl"

# What "the same" means, per column (absolute tolerances).
TOLERANCES = {
    "u_px": 0.01, "v_px": 0.01, "x_mm": 0.01, "y_mm": 0.01,
    "est_x_mm": 0.01, "est_y_mm": 0.01, "est_vx_mm_s": 0.1, "est_vy_mm_s": 0.1,
    "roll_deg": 1e-3, "pitch_deg": 1e-3, "steps": 1,
}
EXACT = ("frame", "detected")
# The vertical columns, in the rows of a dataset that records the ball's height only (so the
# expectation of a flat dataset, and its header's tolerances, do not change).
TOLERANCES_3D = {"z_mm": 0.01, "truth_z_mm": 0.01, "truth_vz_mm_s": 0.1, "est_z_mm": 0.01, "est_vz_mm_s": 0.1}
EXACT_3D = ("mode", "impacts", "est_mode")
# The estimate's height columns appear when the estimator gains a height: an expectation made
# before that does not fail on their appearance (it does when they vanish, or when they differ).
NEW_OUTPUT = "est_"


def rounded(value: float | None, digits: int = 4) -> float | None:
    """``value`` rounded to ``digits`` decimals; None for a missing or non-finite one (JSON has no NaN)."""
    return round(float(value), digits) if value is not None and math.isfinite(value) else None


def vertical_columns(rec: FrameRecord, z_mm: float | None) -> dict:
    """A frame's vertical columns: the height the observation carried (``z_mm``), the truth's
    height, rate, mode and impact count, and the estimate's height where the estimator has one."""
    truth = rec.truth or {}
    cols = {"z_mm": rounded(z_mm), "truth_z_mm": rounded(truth.get("z_mm")),
            "truth_vz_mm_s": rounded(truth.get("vz_mm_s"), 3), "mode": truth.get("mode"),
            "impacts": truth.get("impacts")}
    z = getattr(rec.est, "z", None)
    if z is not None:
        cols.update(est_z_mm=rounded(z * 1000), est_vz_mm_s=rounded(getattr(rec.est, "vz", math.nan) * 1000, 3),
                    est_mode=getattr(rec.est, "mode", None))
    return cols


def expected_row(rec: FrameRecord, frame_bytes: bytes, vertical: dict | None = None) -> dict:
    """One frame's row: what the loop saw, estimated and commanded, and the SET_TARGETS bytes sent on
    it; then ``vertical`` (:func:`vertical_columns`), for a dataset that records the ball's height."""
    return {
        "frame": rec.frame, "detected": int(rec.measured),
        "u_px": rounded(rec.u), "v_px": rounded(rec.v),
        "x_mm": rounded(rec.x_meas * 1000), "y_mm": rounded(rec.y_meas * 1000),
        "est_x_mm": rounded(rec.est.x * 1000), "est_y_mm": rounded(rec.est.y * 1000),
        "est_vx_mm_s": rounded(rec.est.vx * 1000, 3), "est_vy_mm_s": rounded(rec.est.vy * 1000, 3),
        "roll_deg": rounded(math.degrees(rec.tilt.roll), 6), "pitch_deg": rounded(math.degrees(rec.tilt.pitch), 6),
        "steps": list(rec.steps), "set_targets_frame": frame_bytes.hex(),
        **(vertical or {}),
    }


def write_expected_rows(path: str | Path, header: dict, rows: list[dict]) -> None:
    """Write an expectation file (header line, then one JSON row per frame), complete or not at all."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{path}: is a directory; give a file name")
    try:
        with atomic_file(path) as fh:
            fh.write(json.dumps({"header": header}) + "\n")
            for row in rows:
                fh.write(json.dumps(row, separators=(",", ":")) + "\n")
    except OSError as exc:
        raise DatasetError(f"{path}: cannot write: {exc.strerror}") from None


def read_expected_rows(path: str | Path) -> tuple[dict, list[dict]]:
    """An expectation file's header and rows (refuses a missing file or one that is not an expectation)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no expectation; create it with `ballplate batch {path.parent} --update-expected`")
    lines = path.read_text().splitlines()
    try:
        header = json.loads(lines[0])["header"]
        rows = [json.loads(x) for x in lines[1:]]
    except (IndexError, KeyError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: not an expectation file: {exc}") from None
    return header, rows


def _column_differs(expected, got, tolerance: float) -> bool:
    if expected is None or got is None:
        return (expected is None) != (got is None)
    if isinstance(expected, list):
        return len(expected) != len(got) or any(abs(x - y) > tolerance for x, y in zip(expected, got))
    return abs(expected - got) > tolerance


def row_differences(expected: list[dict], got: list[dict], limit: int = 12) -> list[str]:
    """Readable differences, at most ``limit`` lines (plus a count of the rest).

    The vertical columns are compared where either side has them: a column only one
    side has is a difference (a flat expectation against vertical rows, or the reverse),
    except the estimate's height appearing where the expectation has none (:data:`NEW_OUTPUT`).
    """
    diffs: list[str] = []
    total = 0

    def note(line: str) -> None:
        nonlocal total
        total += 1
        if len(diffs) < limit:
            diffs.append(line)

    if len(expected) != len(got):
        note(f"frame count: expected {len(expected)}, got {len(got)}")
    for e, g in zip(expected, got):
        frame = e.get("frame")
        for key in (k for k in EXACT_3D + tuple(TOLERANCES_3D) if (k in e) != (k in g)):
            if key in e or not key.startswith(NEW_OUTPUT):
                note(f"frame {frame}: column {key} {'missing' if key in e else 'unexpected'}")
        for key in EXACT + tuple(k for k in EXACT_3D if k in e and k in g):
            if e.get(key) != g.get(key):
                note(f"frame {frame}: {key} expected {e.get(key)!r}, got {g.get(key)!r}")
        vertical = {k: t for k, t in TOLERANCES_3D.items() if k in e and k in g}
        for key, tol in {**TOLERANCES, **vertical}.items():
            a, b = e.get(key), g.get(key)
            if _column_differs(a, b, tol):
                note(f"frame {frame}: {key} expected {a}, got {b} (tolerance {tol})")
    if total > len(diffs):
        diffs.append(f"... {total - len(diffs)} more differences")
    return diffs


def refuse_shrinking(path: Path) -> None:
    """Before any work: an update that would drop frames from a dataset's expectation needs --force.

    Raises
    ------
    DatasetError
        The dataset now holds fewer whole frames than its expectation or its meta.json says.
    """
    target = path / EXPECTED_NAME
    if not target.is_file():
        return
    try:
        expected = sum(1 for line in target.read_text().splitlines()[1:] if line.strip())
    except (OSError, UnicodeDecodeError):
        return
    have = complete_rows(path)
    declared = declared_frames(path)
    if have < expected or (declared is not None and have < declared):
        what = f"its meta.json says {declared}" if declared is not None and have < declared else \
            f"{target} holds {expected}"
        raise DatasetError(f"{path}: the dataset now has {have} readable frames and {what} (truncated?); "
                           f"--update-expected --force to rewrite the expectation from it anyway")
