"""The closed loop's loggers: the Rerun recording's sink and a recorded dataset, each sending from its own thread."""

from __future__ import annotations

from ballplate.core.config import RigConfig
from ballplate.pipeline.rerun_stream import RerunOptions, open_rerun


def balance_sinks(rerun: RerunOptions, record: str | None, rig: RigConfig, dataset_meta: dict):
    """The closed loop's loggers (Rerun, ``--record``), each sending from its own thread; and the Rerun stream.

    ``--save`` writes its file from a writer process of its own (no Rerun import here, and the SDK's
    import and encoding overlap the run on another core); the stream is then None. A viewer
    (``--spawn``, ``--connect``, ``--serve``) or ``--stdout`` is fed from this process.
    """
    from ballplate.pipeline.sinks import ThreadedSink, abort_all

    sinks, recording = [], None
    try:
        recording = _rerun_sink(rerun, rig, sinks)
        if record:
            from ballplate.pipeline.dataset_sink import DatasetSink

            sinks.append(ThreadedSink(DatasetSink(record, dataset_meta)))
    except BaseException:
        abort_all(sinks)  # nothing half-written: no writer process left behind
        raise
    return sinks, recording


def _rerun_sink(rerun: RerunOptions, rig: RigConfig, sinks: list):
    """The Rerun sink (appended to ``sinks``) and the stream it logs to (None for ``--save`` or no recording)."""
    recording = None
    if rerun.save:
        from ballplate.pipeline.rerun_file_sink import RerunFileSink

        rerun.prepare()
        sinks.append(RerunFileSink(rig, rerun.save))
    else:
        recording = open_rerun(rerun)
    if recording is not None:
        from ballplate.pipeline.rerun_sink import RerunSink

        sinks.append(RerunSink(rig, recording))  # sends from its own thread, a batch a few times a second
    return recording
