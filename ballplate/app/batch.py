"""``batch``: replay datasets through the whole pipeline with no hardware and compare with their expectations.

The replay is :func:`ballplate.evaluation.replay.replay` (one row per frame,
down to the SET_TARGETS bytes); the rows' format and comparison are
:mod:`ballplate.pipeline.expected_rows`. Comparing with a stored expectation
turns any change that moves the ball estimate or the commands into a failing
test with a readable diff. ``ballplate batch DATASET --update-expected``
refreshes the expectation on purpose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ballplate.calibration.rig_file import resolve_rig
from ballplate.control.registry import make_controller
from ballplate.core.config import RigConfig
from ballplate.core.errors import DatasetError
from ballplate.core.files import check_outputs_apart, check_writable
from ballplate.core.output_lock import claim_output
from ballplate.evaluation.replay import replay, replay_setup
from ballplate.pipeline.expected_rows import (EXPECTED_NAME, read_expected_rows, refuse_shrinking, row_differences,
                                             write_expected_rows)
from ballplate.sources.dataset_files import datasets_under, default_datasets_root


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
                refuse_shrinking(path)
        if self.update_expected:
            for path in paths:  # two updates of one expectation: the second is refused before its replay
                claim_output(path / EXPECTED_NAME, "--update-expected")
        if self.controller is not None:
            checked = rig if rig is not None else resolve_rig(None)
            make_controller(self.controller, checked, checked.control_period)
        return rig, paths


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
