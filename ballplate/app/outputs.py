"""What every run job shares at its edges: the report and the files it names.

The Rerun stream is :mod:`ballplate.pipeline.rerun_stream`, the loggers
:mod:`ballplate.pipeline.balance_loggers`, the summary lines :mod:`ballplate.pipeline.run_summary`.

Kept apart from the jobs so that their heavy imports (rerun, numpy) load only
when a run starts.
"""

from __future__ import annotations

from dataclasses import dataclass

from ballplate.core.files import write_json_atomic
from ballplate.pipeline.records import RunResult, exit_code


@dataclass
class BalanceReport:
    """What a ``balance`` run gives back.

    Attributes
    ----------
    result : RunResult
        Records, metrics and why the run stopped.
    lines : list of str
        The summary, as the command prints it.
    metrics : dict
        What ``metrics`` was (or would be) written with.
    exit_code : int
        0 done, 1 the run failed (ball lost, feed degraded, the rig stopped it, a
        device failed), 130 interrupted (:func:`ballplate.pipeline.records.exit_code`).
    """

    result: RunResult
    lines: list[str]
    metrics: dict
    exit_code: int


def finish_run(options, result: RunResult, lines: list[str], metrics: dict) -> BalanceReport:
    """Write what was asked for and name it in the summary."""
    if options.rerun.save:
        lines.append(f"  rerun recording: {options.rerun.save}")
    if options.record:
        lines.append(f"  dataset: {options.record}")
    code = exit_code(result)
    if metrics.get("shutdown", "ok") != "ok" and code == 0:
        code = 1
    metrics["exit_code"] = code
    if options.metrics:
        write_json_atomic(options.metrics, metrics)
        lines.append(f"  metrics: {options.metrics}")
    return BalanceReport(result, lines, metrics, code)
