"""``balance``: the closed loop on the simulated rig (default) or the live one, from an options dataclass.

:class:`BalanceOptions` holds every setting of the job and checks them all in
one place (:meth:`BalanceOptions.validate`): a setting that does not apply to
the chosen mode is refused with the flag's name, never silently ignored.
:func:`balance` runs the job and returns a :class:`BalanceReport`; it prints
nothing itself (progress and setup lines go to ``say``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError
from ballplate.core.files import check_folder_output, check_outputs_apart, check_writable
from ballplate.core.settings import check_modes, check_values, mode_fields, setting

if TYPE_CHECKING:
    from ballplate.app.outputs import BalanceReport
    from ballplate.pipeline.rerun_stream import RerunOptions

DEMO_DURATION_S = 6.0
MAX_DURATION_S = 24 * 3600.0  # a day; leave the duration out on the live rig to run until Ctrl-C
DEFAULT_START_MM = (100.0, 0.0)
MODES = ("sim", "live")
MODE_FLAGS = {"sim": "--sim", "live": "--live"}


def _rerun_options() -> "RerunOptions":
    """No Rerun output; imported at use so that declaring the options stays light (``--help``)."""
    from ballplate.pipeline.rerun_stream import RerunOptions

    return RerunOptions()


@dataclass
class BalanceOptions:
    """Every setting of a ``balance`` run.

    Each field declares its flag, help, range and mode once (:func:`ballplate.core.settings.setting`):
    ``ballplate balance``'s flags are built from them and :meth:`validate` checks them.

    Attributes
    ----------
    rig : RigConfig or str, optional
        The rig: a config, a profile name (``"default"``, ``"paper"``) or a TOML file.
    mode : {"sim", "live"}
        The simulated rig, or the real one through the firmware link.
    controller : str, optional
        A registered controller (default: the rig's ``[controller] name``).
    params : dict
        Controller parameters.
    trajectory : str, optional
        A reference spec such as ``"circle:80:4"`` (default: hold the centre).
    duration_s : float, optional
        Run length (default 6 s in the simulator; on the live rig, until Ctrl-C).
    mapping : {"camera", "paper-linear"}, optional
        The pixel -> plate mapping (default: the calibration's camera, else the rig's).
    start_mm, seed, pushes, randomize, sim_camera, plant
        Simulator only: where the ball starts at rest (mm), the noise seed, velocity
        kicks ``(t_s, vx_m_s, vy_m_s)``, a randomised plant, the camera model
        (``"pixy2"`` blocks or ``"opencv"`` rendered frames), and the true plant
        (a ``[plant]`` TOML file, ``"ideal"``, ``"random:SEED"``, or a ``Plant``).
    bounce_mm : float, optional
        A steady bounce with its apex this high above the plate (mm): the ``bounce``
        controller; in the simulator the ball dropped from that height (at the centre unless
        ``start_mm`` says where; its Z, if given, is the drop height), live wherever it is.
    port, baud, calibration, uncalibrated, pixy2, pixy2_baud, camera
        Live rig only: the firmware's serial port and rate, the calibration file
        (or permission to run without one), and where the ball is seen (default:
        the Pixy2 blocks the firmware forwards; a Pixy2 on its own port, or OpenCV
        camera N).
    metrics : str, optional
        Write the metrics as JSON here.
    record : str, optional
        Record the run as a dataset in this new directory.
    rerun : RerunOptions
        Rerun outputs.
    progress : bool
        A progress bar on stderr.
    health : HealthLimits, optional
        The loop's health limits (Python API only; default
        :class:`ballplate.pipeline.health.HealthLimits`, documented in docs/reference/firmware.md).
    """

    rig: RigConfig | str | None = None
    mode: str = "sim"
    controller: str | None = setting(None, flag="--controller",
                                     help="controller name (default: the rig's [controller] name)")
    params: dict = setting(default_factory=dict, flag="--param", metavar="KEY=VALUE", repeat=True,
                           help="controller parameter (repeatable)")
    estimator_params: dict = setting(default_factory=dict, flag="--estimator-param", metavar="KEY=VALUE",
                                     repeat=True, help="estimator parameter (repeatable), over the rig file's "
                                                       "[estimator] params and the controller's tuned values")
    trajectory: str | None = setting(None, flag="--trajectory", metavar="SPEC",
                                     help="reference, e.g. circle:80:4 (see docs/reference/controllers.md)")
    duration_s: float | None = setting(
        None, flag="--duration", metavar="S", unit="s", low=0.0, low_open=True, high=MAX_DURATION_S,
        rule=f"must be a positive number of seconds, at most {MAX_DURATION_S:g}",
        help=f"run length in s (default {DEMO_DURATION_S:g} in the simulator; live: until Ctrl-C)")
    mapping: str | None = setting(
        None, flag="--mapping", choices=("camera", "paper-linear"),
        help="pixel->plate mapping (default: the calibration's camera, else the rig's nominal camera)")
    start_mm: tuple[float, ...] | None = setting(
        None, flag="--start-mm", metavar="X,Y[,Z]", unit="mm", mode="sim",
        help="ball starts here at rest (default 100,0); Z: dropped from that height above the plate")
    bounce_mm: float | None = setting(
        None, flag="--bounce", metavar="HEIGHT_MM", unit="mm", low=0.0, low_open=True, high=500.0,
        rule="must be a positive height in mm, at most 500",
        help="a steady bounce with its apex HEIGHT_MM above the plate (the bounce controller; in the "
             "simulator the ball is dropped from that height at the centre unless --start-mm gives a Z)")
    seed: int | None = setting(
        None, flag="--seed", metavar="N", low=0, rule="must not be negative", mode="sim",
        help="random seed (>= 0) of the sensor noise, and with --randomize of the plant (default 0)")
    pushes: list[tuple[float, float, float]] = setting(
        default_factory=list, flag="--push", metavar="T:VX,VY", repeat=True, mode="sim",
        help="kick the ball (m/s) at T s (repeatable)")
    randomize: bool = setting(False, flag="--randomize", mode="sim",
                              help="draw the true plant from the seed (docs/reference/plant-model.md ranges)")
    sim_camera: str | None = setting(
        None, flag="--sim-camera", choices=("pixy2", "opencv"), mode="sim",
        help="the Pixy2 block model (default) or rendered frames through the OpenCV "
             "tracker (the whole perception path; about 100 ms per frame)")
    plant: object | None = setting(
        None, flag="--plant", metavar="FILE.toml|ideal|random:N", mode="sim",
        help="the true plant: how the simulated rig differs from the rig config (a [plant] table; "
             "default: the config's rig with a real loop's 5 ms transport and 1.5 ms jitter)")
    port: str | None = setting(None, flag="--port", mode="live",
                               help="firmware serial port (or the path sim-rig printed)")
    baud: int | None = setting(
        None, flag="--baud", metavar="B", unit="baud", low=1, rule="must be positive", mode="live",
        help="the firmware link's serial rate in baud (default 115200, as the sketch's Serial.begin)")
    calibration: str | None = setting(None, flag="--calibration", metavar="FILE", mode="live",
                                      help="calibration file for the pixel->plate mapping")
    uncalibrated: bool = setting(False, flag="--uncalibrated", mode="live",
                                 help="allow running without a calibration (the rig's nominal camera, or --mapping)")
    pixy2: str | None = setting(None, flag="--pixy2", metavar="PORT", mode="live",
                                help="read blocks from a Pixy2 on this port (or 'usb') instead")
    pixy2_baud: int | None = setting(None, flag="--pixy2-baud", unit="baud", low=1, rule="must be positive",
                                     mode="live", help="the Pixy2 UART rate (its default: 19200)")
    camera: int | None = setting(None, flag="--camera", metavar="N", low=0, rule="must not be negative",
                                 mode="live", help="use OpenCV camera N with the tracker")
    metrics: str | None = setting(None, flag="--metrics", metavar="FILE.json", help="write the run metrics as JSON")
    record: str | None = setting(None, flag="--record", metavar="DIR", help="record the run as a dataset")
    rerun: RerunOptions = field(default_factory=_rerun_options)
    progress: bool = setting(False, flag="--progress",
                             help="a progress bar on stderr (the default when stderr is a terminal)")
    health: object | None = None

    def validate(self) -> RigConfig:
        """Check every setting against the mode and the rig; returns the rig. Raises BallplateError."""
        from ballplate.calibration.rig_file import resolve_rig

        if self.mode not in MODES:
            raise BallplateError(f"mode {self.mode!r}: expected 'sim' or 'live'")
        check_modes(self, self.mode, MODE_FLAGS)
        rig = resolve_rig(self.rig)
        check_values(self)
        if self.mode == "sim":
            self._check_start(rig)
            check_values(self, "sim")
            if self.bounce_mm is not None:
                self._check_bounce(rig)
            self._check_events_inside(rig)
            if self.randomize and self.plant is not None:
                raise BallplateError("--randomize draws the plant from --seed: give it or --plant, not both")
            from ballplate.sim.plant import resolve_plant

            resolve_plant(self.plant)  # a bad plant file fails here, before anything runs
        else:
            if not self.port:
                raise BallplateError("--live needs --port PORT: the firmware's serial port (`ballplate ports` "
                                     "lists them) or the path `ballplate sim-rig` printed")
            if self.calibration is not None and self.uncalibrated:
                raise BallplateError("--calibration and --uncalibrated: give a calibration, or run without one")
            if self.pixy2 is not None and self.camera is not None:
                raise BallplateError("--pixy2 and --camera: give one place to see the ball")
            check_values(self, "live")
            if self.bounce_mm is not None:
                self._check_bounce(rig)
        if self.metrics:
            check_writable(self.metrics, "--metrics")
        self.rerun.check()
        if self.record:
            check_folder_output(self.record, "--record")
        trajectory_file = self.trajectory[4:] if (self.trajectory or "").startswith("csv:") else None
        check_outputs_apart({"--calibration": self.calibration, "--trajectory": trajectory_file,
                             "--plant": self.plant if isinstance(self.plant, str) else None,
                             "--rig": self.rig if isinstance(self.rig, str) else None},
                            {"--metrics": self.metrics, "--save": self.rerun.save, "--record": self.record})
        return rig

    def _check_start(self, rig: RigConfig) -> None:
        """The simulated ball's start: on the plate, and below the camera when it is dropped."""
        start = tuple(self.start_mm) if self.start_mm is not None else DEFAULT_START_MM
        if len(start) not in (2, 3):
            raise BallplateError(f"--start-mm {start}: expected X,Y or X,Y,Z in mm")
        x, y = start[:2]
        if not all(math.isfinite(v) for v in start):
            raise BallplateError(f"--start-mm {x:g},{y:g}: must be finite")
        if math.hypot(x, y) >= rig.geometry.plate_radius_mm:
            raise BallplateError(f"--start-mm {x:g},{y:g}: outside the plate "
                                 f"(radius {rig.geometry.plate_radius_mm} mm)")
        if len(start) == 3:
            room = rig.camera.height_mm - rig.ball.diameter_mm
            if not 0.0 <= start[2] < room:
                raise BallplateError(f"--start-mm {x:g},{y:g},{start[2]:g}: the height is off the workspace "
                                     f"(0 to {room:g} mm above the plate: the ball must stay below the camera)")

    def _check_bounce(self, rig: RigConfig) -> None:
        """A bounce needs the heave controller and a height the rig's steppers can hold."""
        from ballplate.control.heave_bounds import bounce_feasibility

        if self.controller not in (None, "bounce"):
            raise BallplateError(f"--bounce runs the bounce controller: drop --controller {self.controller}")
        room = rig.camera.height_mm - rig.ball.diameter_mm
        if self.bounce_mm >= room:
            raise BallplateError(f"--bounce {self.bounce_mm:g}: above the workspace (under {room:g} mm: "
                                 "the ball must stay below the camera)")
        # the ball the rig file declares is the design case the feasibility is judged for
        bounce_feasibility(rig, rig.ball.restitution, self.bounce_mm / 1000.0).require()

    def bounce_plan(self) -> tuple[str | None, dict, tuple[float, ...] | None]:
        """(controller, params, start mm) of the run: with --bounce the bounce controller at its
        apex and the ball dropped from it at the centre (or where --start-mm puts it)."""
        if self.bounce_mm is None:
            return self.controller, self.params, self.start_mm
        start = tuple(self.start_mm) if self.start_mm is not None else (0.0, 0.0)
        if len(start) == 2:
            start = (*start, self.bounce_mm)
        return "bounce", {"apex_mm": self.bounce_mm, **self.params}, start

    def _check_events_inside(self, rig: RigConfig) -> None:
        """A push or a step after the simulated run's end would never happen: refuse it rather than ignore it."""
        duration = self.duration_s if self.duration_s is not None else DEMO_DURATION_S
        for t, _, _ in self.pushes or ():
            if t >= duration:
                raise BallplateError(f"--push at {t:g} s: after the run's end ({duration:g} s); "
                                     "lengthen --duration or push earlier")
        if self.trajectory:
            from ballplate.control.trajectories import Step, parse_trajectory

            traj = parse_trajectory(self.trajectory, rig)
            if isinstance(traj, Step) and traj.at >= duration:
                raise BallplateError(f"--trajectory {self.trajectory}: the step at {traj.at:g} s is after the "
                                     f"run's end ({duration:g} s)")


# settings that belong to one mode only, and the flag that sets each (declared on the fields above)
SIM_ONLY = mode_fields(BalanceOptions, "sim")
LIVE_ONLY = mode_fields(BalanceOptions, "live")


def balance(options: BalanceOptions, say: Callable[[str], None] = lambda line: None) -> BalanceReport:
    """Run ``balance`` with ``options``.

    Parameters
    ----------
    options : BalanceOptions
        The run's settings (validated here first).
    say : callable, optional
        Receives the setup and progress lines of a live run as they happen.

    Returns
    -------
    BalanceReport

    Raises
    ------
    BallplateError
        A bad setting, a missing device or file: before any motor moves.
    """
    rig = options.validate()
    if options.mode == "live":
        from ballplate.app.live import run_live

        return run_live(rig, options, say)
    return _run_simulated(rig, options)


def _run_simulated(rig: RigConfig, options: BalanceOptions) -> BalanceReport:
    from ballplate.app.outputs import finish_run
    from ballplate.control.registry import make_controller, make_estimator
    from ballplate.control.trajectories import reference_of
    from ballplate.evaluation.simulate import run_sim
    from ballplate.pipeline.balance_loggers import balance_sinks
    from ballplate.pipeline.rerun_stream import close_rerun
    from ballplate.pipeline.run_summary import summary_lines

    controller, params, start_mm = options.bounce_plan()
    name = controller or rig.controller.name
    # a bad name or value fails before any file
    make_estimator(rig, make_controller(name, rig, rig.control_period, params), options.estimator_params)
    trajectory = reference_of(options.trajectory, rig)
    start = start_mm if start_mm is not None else DEFAULT_START_MM
    seed = options.seed if options.seed is not None else 0
    mapping = options.mapping or "camera"
    duration = options.duration_s if options.duration_s is not None else DEMO_DURATION_S
    from ballplate.sim.plant import random_plant, resolve_plant

    plant = None if options.randomize else resolve_plant(options.plant)
    sim_plant = random_plant(seed) if options.randomize else plant
    meta = {"source": "sim", "fps": rig.camera.fps, "width_px": rig.camera.width_px,
            "height_px": rig.camera.height_px, "synthetic": True, "rig": rig.to_dict(),
            "mapping": {"kind": mapping, "description": "the simulated rig's own camera" if mapping == "camera"
                        else "paper-linear (the sketch's convertToMillimeters)", "calibration": None},
            "calibration": None}
    sinks, recording = balance_sinks(options.rerun, options.record, rig, meta)
    try:
        result = run_sim(rig, name, params, duration=duration,
                         start_xy=(start[0] / 1000.0, start[1] / 1000.0), seed=seed, trajectory=trajectory,
                         start_z=start[2] / 1000.0 if len(start) == 3 else 0.0,
                         pushes=options.pushes, mapping=mapping, sinks=sinks, progress=options.progress,
                         randomize=options.randomize, camera=options.sim_camera or "pixy2", keep_errors=True,
                         plant=plant, estimator_params=options.estimator_params or None)
    finally:
        close_rerun(options.rerun, recording)
    lines = summary_lines(result, rig, name)
    metrics = {"controller": name, "rig": rig.name, "mode": "sim", "source": "truth", "seed": seed,
               "plant": sim_plant.name, "plant_differences": sim_plant.describe(),
               "stopped": result.stop.reason.value, "message": result.message, **result.metrics}
    return finish_run(options, result, lines, metrics)
