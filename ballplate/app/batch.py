"""``batch``: replay datasets through the whole pipeline with no hardware and compare with their expectations.

The replay is :func:`ballplate.evaluation.replay.replay` (one row per frame,
down to the SET_TARGETS bytes); the rows' format and comparison are
:mod:`ballplate.pipeline.expected_rows`. Comparing with a stored expectation
turns any change that moves the ball estimate or the commands into a failing
test with a readable diff. ``ballplate batch DATASET --update-expected``
refreshes the expectation on purpose.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from ballplate.control.registry import make_controller
from ballplate.core.config import RigConfig
from ballplate.core.errors import DatasetError
from ballplate.core.files import check_outputs_apart, check_writable
from ballplate.core.output_lock import claim_output
from ballplate.evaluation.replay import DEFAULT_CONTROLLER, replay
from ballplate.pipeline.expected_rows import EXPECTED_NAME, read_expected_rows, row_differences, write_expected_rows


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
        The rig the pipeline is built for (default: the one each dataset's expectation was made
        on, else the default rig).
    datasets : list of str
        Dataset directories (default: every dataset under ``./datasets`` or the repository's).
    controller : str, optional
        The controller that decides the commands (default: the one each dataset's expectation
        names, else ``pid``).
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
    controller: str | None = None
    update_expected: bool = False
    out: str | None = None
    progress: bool = True
    force: bool = False

    def validate(self) -> tuple[RigConfig | None, list[Path]]:
        from ballplate.calibration.rig_file import resolve_rig

        rig = None if self.rig is None else resolve_rig(self.rig)
        paths = [Path(p) for p in self.datasets] or datasets_under(default_datasets_root())
        if not paths:
            raise DatasetError("no datasets found (give DATASET directories or run from the repository root)")
        if self.out and len(paths) != 1:
            raise DatasetError("--out takes exactly one DATASET")
        if self.out:
            check_writable(self.out, "--out")
            check_outputs_apart({"DATASET": paths[0]}, {"--out": self.out})
        for path in paths:
            if not (path / "meta.json").is_file():
                raise DatasetError(f"{path}: not a dataset (no meta.json)")
        if self.force and not self.update_expected:
            raise DatasetError("--force applies to --update-expected")
        if self.update_expected and not self.force:
            for path in paths:
                _refuse_shrinking(path)
        if self.update_expected:
            for path in paths:  # two updates of one expectation: the second is refused before its replay
                claim_output(path / EXPECTED_NAME, "--update-expected")
        if self.controller is not None:
            checked = rig if rig is not None else resolve_rig(None)
            make_controller(self.controller, checked, checked.control_period)
        return rig, paths


def replay_setup(path: Path, rig: RigConfig | None, controller: str | None) -> tuple[RigConfig, str]:
    """The rig and controller to replay ``path`` with: those given, else those its expectation was
    made with (a bounce recorded on the bounce rig replays through the bounce controller there),
    else the default rig and ``pid``."""
    from ballplate.calibration.rig_file import resolve_rig
    from ballplate.core.errors import BallplateError

    header = {}
    target = path / EXPECTED_NAME
    if (rig is None or controller is None) and target.is_file():
        header = read_expected_rows(target)[0]
    if rig is None:
        name = header.get("rig", "default")
        try:
            rig = resolve_rig(name)
        except BallplateError as exc:
            raise DatasetError(f"{target}: made on the rig '{name}', which does not load ({exc}); give --rig") from None
    return rig, controller or header.get("controller", DEFAULT_CONTROLLER)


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
    given_rig, paths = options.validate()
    lines: list[str] = []
    failed = 0
    for path in paths:
        rig, controller = replay_setup(path, given_rig, options.controller)
        header, rows = replay(path, rig, controller, progress=options.progress)
        if options.out:
            write_expected_rows(options.out, header, rows)
        target = path / EXPECTED_NAME
        if options.update_expected:
            write_expected_rows(target, header, rows)
            lines.append(f"{path}: {len(rows)} frames; expectation written to {target}")
            continue
        exp_header, expected = read_expected_rows(target)
        diffs = row_differences(expected, rows)
        if exp_header.get("controller") != header["controller"]:
            diffs.insert(0, f"controller: expected {exp_header.get('controller')}, got {header['controller']}")
        if diffs:
            failed += 1
            lines.append(f"{path}: {len(diffs)} difference(s) against {target}:")
            lines.extend(f"  {line}" for line in diffs)
        else:
            lines.append(f"{path}: {len(rows)} frames match {target}")
    return BatchReport(lines, failed)
