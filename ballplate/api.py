"""The Python API: every job of the command line as a function taking an options dataclass.

::

    from ballplate.api import BalanceOptions, balance
    report = balance(BalanceOptions(duration_s=3.0))
    print(report.metrics["settling_time_s"])

=================  ====================================  ==========================
function           options                               returns
=================  ====================================  ==========================
``balance``        :class:`BalanceOptions`               :class:`BalanceReport`
``track``          :class:`TrackOptions`                 :class:`TrackReport`
``batch``          :class:`BatchOptions`                 :class:`BatchReport`
``calibrate``      :class:`CalibrateOptions`             the report lines
``bench``          :class:`BenchOptions`                 a ``RigBench`` per rig
``bench_bounce``   :class:`BounceBenchOptions`           a ``BounceBench``
``identify``       :class:`IdentifyOptions`              :class:`Identification`
``teach``          :class:`TeachOptions`                 :class:`TeachReport`
``tune``           keyword arguments, a :class:`Spec`    :class:`TuneResult`
``run_sim``        keyword arguments                     :class:`RunResult`
``load_rig``       a profile name or a rig file          :class:`RigConfig`
``flash``          :class:`FlashOptions`                 :class:`FlashReport`
``check_rig``      :class:`CheckOptions`                 :class:`CheckReport`
``jog``, ``level`` :class:`JogOptions`, `LevelOptions`   their reports
=================  ====================================  ==========================

Every function raises :class:`~ballplate.core.errors.BallplateError` (one line)
on a bad setting, a missing file or device, before anything moves or is written.
The parts the jobs are built from (sources, controllers, the pipeline) are
importable too; see "What is where" in docs/reference/architecture.md.
"""

from ballplate.app.balance import BalanceOptions, balance
from ballplate.app.batch import BatchOptions, BatchReport, batch
from ballplate.app.bench import BenchOptions, BounceBenchOptions, bench, bench_bounce
from ballplate.app.bringup import CheckOptions, CheckReport, JogOptions, LevelOptions, jog, level
from ballplate.app.bringup import check as check_rig
from ballplate.app.calibrate import CalibrateOptions, calibrate
from ballplate.app.flash import FlashOptions, FlashReport, flash
from ballplate.app.identify import IdentifyOptions, identify
from ballplate.app.outputs import BalanceReport
from ballplate.pipeline.rerun_stream import RerunOptions
from ballplate.calibration.rig_file import load_rig
from ballplate.app.teach import TeachOptions, TeachReport, teach
from ballplate.app.track import TrackOptions, TrackReport, track
from ballplate.calibration.identification import Identification
from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError
from ballplate.evaluation.benchmark import RigBench
from ballplate.evaluation.bounce_bench import BounceBench
from ballplate.evaluation.simulate import run_sim
from ballplate.evaluation.tuning import Spec, TuneResult, tune
from ballplate.pipeline.records import RunResult, Stop, StopReason

__all__ = ["BalanceOptions", "BalanceReport", "BallplateError", "BatchOptions", "BatchReport", "BenchOptions",
           "BounceBench", "BounceBenchOptions", "bench_bounce",
           "CalibrateOptions", "CheckOptions", "CheckReport", "FlashOptions", "FlashReport", "Identification",
           "IdentifyOptions", "JogOptions", "LevelOptions", "RerunOptions", "RigBench", "RigConfig", "RunResult",
           "Spec", "Stop", "StopReason", "TeachOptions", "TeachReport", "TrackOptions", "TrackReport", "TuneResult",
           "balance", "batch", "bench", "calibrate", "check_rig", "flash", "identify", "jog", "level", "load_rig",
           "run_sim", "teach", "track", "tune"]
