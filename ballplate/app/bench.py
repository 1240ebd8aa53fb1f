"""``bench control``: every controller on the same simulated scenarios, side by side.

The scenarios, the held-out protocol and the bounds are library parts
(:mod:`ballplate.evaluation.scenarios`, :mod:`ballplate.evaluation.held_out`,
:mod:`ballplate.control.bounds`); this job runs them on each rig
(:func:`ballplate.evaluation.benchmark.bench_rig`) and writes the tables
(:mod:`ballplate.evaluation.bench_table`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ballplate.core.config import RigConfig
from ballplate.evaluation.bench_table import MARKDOWN_INTRO, table
from ballplate.evaluation.benchmark import RigBench, bench_rig
from ballplate.evaluation.executor import SweepExecutor


@dataclass
class BenchOptions:
    """Settings of ``bench control``.

    Attributes
    ----------
    rigs : list of RigConfig or str
        The rigs to run on (default: the default and the paper's).
    controllers : list of str
        The controllers to compare (default: every built-in, ``pid-paper`` first).
    quick : bool
        Shorter runs and one step seed (a smoke test).
    step_seeds : int
        Noise seeds for the step (its worst and median are reported).
    held_out_plants : int
        Random plants of the held-out seeds for the robustness section (0: none; 10 with ``quick``).
    plant : Plant or str, optional
        The true plant of the nominal sections (a file, ``ideal``, ``random:SEED``; default: the default plant).
    out : str, optional
        Also write the tables as Markdown here.
    progress : bool
        A progress bar on stderr.
    jobs : int
        Local processes to run the held-out plants in (1: in this process).
    cluster : str, optional
        A Dask scheduler's address: the held-out plants run on its workers instead (the same rows).
    """

    rigs: list = field(default_factory=list)
    controllers: list[str] = field(default_factory=list)
    quick: bool = False
    step_seeds: int = 20
    held_out_plants: int = 100
    plant: object | None = None
    out: str | None = None
    progress: bool = False
    jobs: int = 1
    cluster: str | None = None

    def validate(self) -> tuple[list[RigConfig], list[str]]:
        from ballplate.calibration.rig_file import resolve_rig
        from ballplate.control.registry import builtin_controllers, get_controller
        from ballplate.core.errors import BallplateError
        from ballplate.core.files import check_writable

        if self.jobs < 1:
            raise BallplateError(f"--jobs: need at least 1, got {self.jobs}")
        if self.step_seeds < 1:
            raise BallplateError(f"--step-seeds: need at least 1, got {self.step_seeds}")
        from ballplate.sim.plant import HELD_OUT_SEEDS

        if not 0 <= self.held_out_plants <= len(HELD_OUT_SEEDS):
            raise BallplateError(f"--held-out-plants: 0..{len(HELD_OUT_SEEDS)}, got {self.held_out_plants}")
        if self.out:
            check_writable(self.out, "--out")
        names = list(self.controllers)
        for n in names:
            get_controller(n)  # unknown names: one-line error before any run
        if not names:
            found = sorted(n for n, c in builtin_controllers().items() if c.task == "balance")
            names = (["pid-paper"] if "pid-paper" in found else []) + [n for n in found if n != "pid-paper"]
        rigs = [resolve_rig(r) for r in self.rigs] if self.rigs else [resolve_rig("default"), resolve_rig("paper")]
        return rigs, names


def bench(options: BenchOptions) -> list[RigBench]:
    """Run every controller on every rig; writes ``options.out`` when given.

    Parameters
    ----------
    options : BenchOptions

    Returns
    -------
    list of RigBench
        One per rig; :func:`table` formats each.
    """
    from ballplate.core.files import write_text_atomic
    from ballplate.sim.plant import resolve_plant

    rigs, names = options.validate()
    plant = resolve_plant(options.plant)
    step_seeds = 1 if options.quick else options.step_seeds
    held = min(options.held_out_plants, 10) if options.quick else options.held_out_plants
    with SweepExecutor(options.jobs, options.cluster) as executor:
        if options.cluster and held:
            executor.connect()  # an unreachable cluster fails before the first scenario, not after it
        results = [bench_rig(rig, names, quick=options.quick, progress=options.progress, step_seeds=step_seeds,
                             plant=plant, held_out_plants=held, executor=executor)
                   for rig in rigs]
    if options.out:
        text = ("# Control benchmark (`ballplate bench control`)\n\n" + MARKDOWN_INTRO + "\n\n"
                + "\n\n".join(table(b, markdown=True) for b in results) + "\n")
        write_text_atomic(options.out, text)
    return results


@dataclass
class BounceBenchOptions:
    """Settings of ``bench bounce``.

    Attributes
    ----------
    rig : RigConfig or str
        The rig (default: the ``bounce`` profile; a rig whose heave cannot bounce is refused).
    camera : {"pixy2", "opencv"}
        The simulated camera (the OpenCV one renders every frame: about 100 ms each).
    plants : int
        Held-out plants per case (default 20; 3 with ``quick`` unless given).
    quick : bool
        Shorter runs (a smoke test).
    out : str, optional
        Also write the table as Markdown here.
    progress : bool
        A progress bar on stderr.
    jobs : int
        Local processes to run the runs in (1: this one); the same rows.
    cluster : str, optional
        A Dask scheduler's address to run them on instead; the same rows.
    controller : str
        The bounce controller to run (a controller whose task is ``bounce``).
    truth : bool
        Feed the controller the simulator's true state in place of the camera's estimate.
    """

    rig: RigConfig | str = "bounce"
    camera: str = "pixy2"
    plants: int | None = None
    quick: bool = False
    out: str | None = None
    progress: bool = False
    jobs: int = 1
    cluster: str | None = None
    controller: str = "bounce"
    truth: bool = False

    def validate(self) -> tuple[RigConfig, int]:
        from ballplate.calibration.rig_file import resolve_rig
        from ballplate.control.registry import get_controller
        from ballplate.core.errors import BallplateError
        from ballplate.core.files import check_writable
        from ballplate.evaluation.bounce_bench import DEFAULT_PLANTS, QUICK_PLANTS, check_can_bounce
        from ballplate.evaluation.simulate import SIM_CAMERAS

        plants = self.plants if self.plants is not None else (QUICK_PLANTS if self.quick else DEFAULT_PLANTS)
        if plants < 1:
            raise BallplateError(f"--plants: need at least 1, got {plants}")
        if self.jobs < 1:
            raise BallplateError(f"--jobs: need at least 1, got {self.jobs}")
        if self.camera not in SIM_CAMERAS:
            raise BallplateError(f"--camera: unknown camera '{self.camera}' (known: {', '.join(SIM_CAMERAS)})")
        if self.out:
            check_writable(self.out, "--out")
        if get_controller(self.controller).task != "bounce":
            raise BallplateError(f"--controller: {self.controller} is not a bounce controller")
        rig = resolve_rig(self.rig)
        check_can_bounce(rig)
        return rig, plants


def bench_bounce(options: BounceBenchOptions):
    """The bounce benchmark on held-out plants (:mod:`ballplate.evaluation.bounce_bench`); writes
    ``options.out`` when given.

    Parameters
    ----------
    options : BounceBenchOptions
        The rig, camera, number of held-out plants, quick or full, and where to write the table.

    Returns
    -------
    BounceBench
        :func:`ballplate.evaluation.bounce_table.table` formats it.
    """
    from ballplate.core.files import write_text_atomic
    from ballplate.evaluation import bounce_bench as bb
    from ballplate.evaluation.bounce_table import table as bounce_table

    from ballplate.evaluation.executor import SweepExecutor

    rig, plants = options.validate()
    with SweepExecutor(options.jobs, options.cluster) as executor:
        if options.cluster:
            executor.connect()  # an unreachable cluster fails before any run
        result = bb.bench_bounce(rig, options.camera, plants, quick=options.quick, progress=options.progress,
                                 controller=options.controller, executor=executor, truth=options.truth)
    if options.out:
        write_text_atomic(options.out, "# Bounce benchmark (`ballplate bench bounce`)\n\n"
                          + bounce_table(result, markdown=True) + "\n")
    return result
