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
from dataclasses import dataclass, field
from pathlib import Path

from ballplate.calibration.mapper_choice import choose_mapper
from ballplate.control.registry import make_controller, make_estimator
from ballplate.core.config import RigConfig
from ballplate.core.errors import DatasetError
from ballplate.core.files import atomic_file, check_writable
from ballplate.core.types import Observation
from ballplate.link.frame_actuator import FrameEncodingActuator
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import FrameRecord
from ballplate.pipeline.sinks import Sink
from ballplate.sources.dataset import DatasetSource
from ballplate.vision.locate import BallLocator

EXPECTED_NAME = "expected.jsonl"
DEFAULT_CONTROLLER = "pid"

# What "the same" means, per column (absolute tolerances).
TOLERANCES = {
    "u_px": 0.01, "v_px": 0.01, "x_mm": 0.01, "y_mm": 0.01,
    "est_x_mm": 0.01, "est_y_mm": 0.01, "est_vx_mm_s": 0.1, "est_vy_mm_s": 0.1,
    "roll_deg": 1e-3, "pitch_deg": 1e-3, "steps": 1,
}
EXACT = ("frame", "detected")


def _r(v: float, nd: int = 4):
    return round(float(v), nd) if v is not None and math.isfinite(v) else None


def row_of(rec: FrameRecord, frame_bytes: bytes) -> dict:
    return {
        "frame": rec.frame, "detected": int(rec.measured),
        "u_px": _r(rec.u), "v_px": _r(rec.v),
        "x_mm": _r(rec.x_meas * 1000), "y_mm": _r(rec.y_meas * 1000),
        "est_x_mm": _r(rec.est.x * 1000), "est_y_mm": _r(rec.est.y * 1000),
        "est_vx_mm_s": _r(rec.est.vx * 1000, 3), "est_vy_mm_s": _r(rec.est.vy * 1000, 3),
        "roll_deg": _r(math.degrees(rec.tilt.roll), 6), "pitch_deg": _r(math.degrees(rec.tilt.pitch), 6),
        "steps": list(rec.steps), "set_targets_frame": frame_bytes.hex(),
    }


class _Rows(Sink):
    """Collects one expectation row per frame, with the SET_TARGETS bytes sent on it."""

    def __init__(self, actuator: FrameEncodingActuator):
        self.actuator = actuator
        self.rows: list[dict] = []

    def frame(self, rec: FrameRecord, obs: Observation) -> None:
        self.rows.append(row_of(rec, self.actuator.last_frame if rec.updated else b""))


def _locator(source: DatasetSource, signature=None) -> BallLocator:
    """The tracker for a dataset with frames (its recorded signature), else the recorded blocks."""
    if not source.has_frames:
        return BallLocator()
    from ballplate.vision.signatures import parse_signature
    from ballplate.vision.tracker import BallTracker

    sig = signature or source.meta.get("signature")
    return BallLocator(BallTracker(parse_signature(sig if isinstance(sig, str) else None)))


def replay(path: str | Path, rig: RigConfig, controller: str = DEFAULT_CONTROLLER, params: dict | None = None,
           mapping: str = "camera", progress: bool = False) -> tuple[dict, list[dict]]:
    """Run a dataset through the whole pipeline.

    Parameters
    ----------
    path : str or Path
        A dataset directory.
    rig : RigConfig
        The rig the pipeline is built for.
    controller : str
        The controller that decides the commands (default ``pid``).
    params : dict, optional
        Its parameters.
    mapping : {"camera", "paper-linear"}
        The pixel -> plate mapping (no calibration is looked for: the result must
        not depend on the machine).
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    (dict, list of dict)
        The header and one row per frame (pixels, plate position, estimate, tilt,
        steps and the SET_TARGETS frame's bytes).
    """
    path = Path(path)
    source = DatasetSource(path).open()
    ctrl = make_controller(controller, rig, rig.control_period, params)
    actuator = FrameEncodingActuator(rig)
    rows = _Rows(actuator)
    choice = choose_mapper(rig, mapping=mapping)
    loop = Pipeline(rig, source, _locator(source), choice.mapper, make_estimator(rig, ctrl), ctrl, actuator,
                    sinks=[rows], mapping_size=choice.image_size)
    try:
        loop.run(progress=progress)
    finally:
        source.close()
    header = {"dataset": path.name, "controller": controller, "params": ctrl.describe(), "rig": rig.name,
              "mapping": mapping, "frames": len(rows.rows), "tolerances": TOLERANCES}
    return header, rows.rows


def write_expected(path: str | Path, header: dict, rows: list[dict]) -> None:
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


def default_datasets_root() -> Path:
    """``./datasets`` when run from a checkout, else the repository's own next to the package."""
    here = Path("datasets")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[2] / "datasets"


@dataclass
class BatchOptions:
    """Settings of ``batch``.

    Attributes
    ----------
    rig : RigConfig or str, optional
        The rig the pipeline is built for.
    datasets : list of str
        Dataset directories (default: every dataset under ``./datasets`` or the repository's).
    controller : str
        The controller that decides the commands.
    update_expected : bool
        Rewrite each dataset's ``expected.jsonl`` from this run instead of comparing.
    out : str, optional
        Also write this run's rows here (one dataset only).
    progress : bool
        A progress bar on stderr.
    force : bool
        With ``update_expected``: rewrite an expectation even when the dataset now holds
        fewer frames than it (a truncated dataset would otherwise shrink it silently).
    """

    rig: RigConfig | str | None = None
    datasets: list[str] = field(default_factory=list)
    controller: str = DEFAULT_CONTROLLER
    update_expected: bool = False
    out: str | None = None
    progress: bool = True
    force: bool = False

    def validate(self) -> tuple[RigConfig, list[Path]]:
        from ballplate.app.rig import resolve_rig

        rig = resolve_rig(self.rig)
        paths = [Path(p) for p in self.datasets] or datasets_under(default_datasets_root())
        if not paths:
            raise DatasetError("no datasets found (give DATASET directories or run from the repository root)")
        if self.out and len(paths) != 1:
            raise DatasetError("--out takes exactly one DATASET")
        if self.out:
            check_writable(self.out, "--out")
        for path in paths:
            if not (path / "meta.json").is_file():
                raise DatasetError(f"{path}: not a dataset (no meta.json)")
        if self.force and not self.update_expected:
            raise DatasetError("--force applies to --update-expected")
        if self.update_expected and not self.force:
            for path in paths:
                _refuse_shrinking(path)
        make_controller(self.controller, rig, rig.control_period)
        return rig, paths


def _complete_rows(path: Path) -> int:
    """Whole JSON lines in a dataset's frames.jsonl (a cut-off last line does not count)."""
    try:
        data = (path / "frames.jsonl").read_bytes()
    except OSError:
        return 0
    rows = 0
    for line in data.split(b"\n"):
        if line.strip():
            try:
                json.loads(line)
            except ValueError:
                continue
            rows += 1
    return rows


def _refuse_shrinking(path: Path) -> None:
    """Before any work: an update that would drop frames from an expectation needs --force."""
    target = path / EXPECTED_NAME
    if not target.is_file():
        return
    try:
        expected = sum(1 for line in target.read_text().splitlines()[1:] if line.strip())
    except (OSError, UnicodeDecodeError):
        return
    have = _complete_rows(path)
    try:
        declared = json.loads((path / "meta.json").read_text()).get("frames")
    except (OSError, ValueError, AttributeError):
        declared = None
    if have < expected or (isinstance(declared, int) and have < declared):
        what = f"its meta.json says {declared}" if isinstance(declared, int) and have < declared else \
            f"{target} holds {expected}"
        raise DatasetError(f"{path}: the dataset now has {have} readable frames and {what} (truncated?); "
                           f"--update-expected --force to rewrite the expectation from it anyway")


@dataclass
class BatchReport:
    """What ``batch`` gives back.

    Attributes
    ----------
    lines : list of str
        Per dataset: frames matched, or the differences against its expectation.
    failed : int
        Datasets that differ from their expectation (``exit_code`` 1 when any).
    """

    lines: list[str]
    failed: int

    @property
    def exit_code(self) -> int:
        return 1 if self.failed else 0


def batch(options: BatchOptions) -> BatchReport:
    """Replay datasets through the whole pipeline and compare each with its ``expected.jsonl``.

    Parameters
    ----------
    options : BatchOptions

    Returns
    -------
    BatchReport
        ``exit_code`` 1 when any dataset differs.
    """
    rig, paths = options.validate()
    lines: list[str] = []
    failed = 0
    for path in paths:
        header, rows = replay(path, rig, options.controller, progress=options.progress)
        if options.out:
            write_expected(options.out, header, rows)
        target = path / EXPECTED_NAME
        if options.update_expected:
            write_expected(target, header, rows)
            lines.append(f"{path}: {len(rows)} frames; expectation written to {target}")
            continue
        exp_header, expected = read_expected(target)
        diffs = compare(expected, rows)
        if exp_header.get("controller") != header["controller"]:
            diffs.insert(0, f"controller: expected {exp_header.get('controller')}, got {header['controller']}")
        if diffs:
            failed += 1
            lines.append(f"{path}: {len(diffs)} difference(s) against {target}:")
            lines.extend(f"  {line}" for line in diffs)
        else:
            lines.append(f"{path}: {len(rows)} frames match {target}")
    return BatchReport(lines, failed)
