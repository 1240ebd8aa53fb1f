"""Batch mode: replay a dataset through the whole pipeline with no hardware.

Tracker (for frame datasets) or the recorded blocks, mapping, estimator,
controller, safety, kinematics, and the step targets encoded exactly as the
firmware would receive them (SET_TARGETS frames of the link protocol). The
output is one row per frame; comparing it with a stored expectation turns any
change that moves the ball estimate or the commands into a failing test with
a readable diff. ``ballplate batch DATASET --update-expected`` refreshes the
expectation on purpose.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .actuators import travel_limits_steps
from .config import RigConfig
from .errors import DatasetError
from .loop import BalanceLoop, FrameRecord, make_estimator, make_mapper
from .observation import Observation, locate_ball

EXPECTED_NAME = "expected.jsonl"

# What "the same" means, per column (absolute tolerances).
TOLERANCES = {
    "u_px": 0.01, "v_px": 0.01, "x_mm": 0.01, "y_mm": 0.01,
    "est_x_mm": 0.01, "est_y_mm": 0.01, "est_vx_mm_s": 0.1, "est_vy_mm_s": 0.1,
    "roll_deg": 1e-3, "pitch_deg": 1e-3, "steps": 1,
}
EXACT = ("frame", "detected")


class FrameEncodingActuator:
    """Clamps like every actuator and keeps the bytes of the SET_TARGETS frame it would send."""

    def __init__(self, rig: RigConfig):
        from .link import framing, messages

        self._pack = messages.pack
        self._encode = framing.encode_frame
        self.low, self.high = travel_limits_steps(rig)
        self.seq = 0
        self.last_frame = b""

    def send(self, steps: np.ndarray) -> np.ndarray:
        steps = np.clip(np.asarray(steps, dtype=np.int64), self.low, self.high)
        msg, payload = self._pack("SET_TARGETS", steps=[int(s) for s in steps])
        self.last_frame = self._encode(self.seq, msg, payload)
        self.seq = (self.seq + 1) & 0xFF
        return steps


class _TrackedSource:
    """Dataset observations, re-tracked from their images when the dataset has frames."""

    def __init__(self, path: Path, rig: RigConfig, signature=None):
        from .vision.sources import DatasetSource

        self.src = DatasetSource(path).open()
        self.tracker = None
        if self.src.has_frames:
            from .vision.signatures import parse_signature
            from .vision.tracker import BallTracker

            sig = signature or self.src.meta.get("signature")
            self.tracker = BallTracker(parse_signature(sig if isinstance(sig, str) else None))

    def read(self) -> Observation | None:
        obs = self.src.read()
        return None if obs is None else locate_ball(obs, self.tracker)

    def close(self) -> None:
        self.src.close()


def _r(v: float, nd: int = 4):
    return round(float(v), nd) if v is not None and math.isfinite(v) else None


def row_of(rec: FrameRecord, frame_bytes: bytes) -> dict:
    return {
        "frame": rec.frame, "detected": int(rec.detected),
        "u_px": _r(rec.u), "v_px": _r(rec.v),
        "x_mm": _r(rec.x_meas * 1000), "y_mm": _r(rec.y_meas * 1000),
        "est_x_mm": _r(rec.est.x * 1000), "est_y_mm": _r(rec.est.y * 1000),
        "est_vx_mm_s": _r(rec.est.vx * 1000, 3), "est_vy_mm_s": _r(rec.est.vy * 1000, 3),
        "roll_deg": _r(math.degrees(rec.tilt.roll), 6), "pitch_deg": _r(math.degrees(rec.tilt.pitch), 6),
        "steps": list(rec.steps), "set_targets_frame": frame_bytes.hex(),
    }


def replay(path: str | Path, rig: RigConfig, controller: str = "pid", params: dict | None = None,
           mapping: str = "camera", progress: bool = False) -> tuple[dict, list[dict]]:
    """Run the dataset through the pipeline; returns (header, rows)."""
    from .control.registry import make_controller

    path = Path(path)
    source = _TrackedSource(path, rig)
    ctrl = make_controller(controller, rig, rig.control_period, params)
    actuator = FrameEncodingActuator(rig)
    loop = BalanceLoop(rig, source, make_mapper(rig, mapping), make_estimator(rig, ctrl), ctrl, actuator)
    rows: list[dict] = []
    iterator = None
    if progress:
        from tqdm import tqdm

        import sys

        iterator = tqdm(desc=f"batch {path.name}", unit="frame", leave=False, disable=not sys.stderr.isatty())
    try:
        while True:
            obs = source.read()
            if obs is None:
                break
            rec = loop.step(obs)
            rows.append(row_of(rec, actuator.last_frame if rec.updated else b""))
            if iterator is not None:
                iterator.update()
    finally:
        source.close()
        if iterator is not None:
            iterator.close()
    header = {"dataset": path.name, "controller": controller, "params": ctrl.describe(), "rig": rig.name,
              "mapping": mapping, "frames": len(rows), "tolerances": TOLERANCES}
    return header, rows


def write_expected(path: str | Path, header: dict, rows: list[dict]) -> None:
    path = Path(path)
    if path.is_dir():
        raise DatasetError(f"{path}: is a directory; give a file name")
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise DatasetError(f"{path}: cannot write: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(json.dumps({"header": header}) + "\n")
            for row in rows:
                fh.write(json.dumps(row, separators=(",", ":")) + "\n")
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise DatasetError(f"{path}: cannot write: {exc.strerror}") from None


def read_expected(path: str | Path) -> tuple[dict, list[dict]]:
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


def compare(expected: list[dict], got: list[dict], limit: int = 12) -> list[str]:
    """Readable differences, at most ``limit`` lines (plus a count of the rest)."""
    diffs: list[str] = []
    total = 0
    if len(expected) != len(got):
        diffs.append(f"frame count: expected {len(expected)}, got {len(got)}")
        total += 1
    for e, g in zip(expected, got):
        for key in EXACT:
            if e.get(key) != g.get(key):
                total += 1
                if len(diffs) < limit:
                    diffs.append(f"frame {e.get('frame')}: {key} expected {e.get(key)!r}, got {g.get(key)!r}")
        for key, tol in TOLERANCES.items():
            a, b = e.get(key), g.get(key)
            if a is None or b is None:
                bad = (a is None) != (b is None)
            elif isinstance(a, list):
                bad = len(a) != len(b) or any(abs(x - y) > tol for x, y in zip(a, b))
            else:
                bad = abs(a - b) > tol
            if bad:
                total += 1
                if len(diffs) < limit:
                    diffs.append(f"frame {e.get('frame')}: {key} expected {a}, got {b} (tolerance {tol})")
    if total > len(diffs):
        diffs.append(f"... {total - len(diffs)} more differences")
    return diffs


def datasets_under(root: str | Path) -> list[Path]:
    """Every ballplate-format dataset directly under ``root`` (board image sets are skipped)."""
    found = []
    for meta in sorted(Path(root).glob("*/meta.json")):
        try:
            if json.loads(meta.read_text()).get("format") == "ballplate-dataset":
                found.append(meta.parent)
        except (OSError, json.JSONDecodeError):
            continue
    return found
