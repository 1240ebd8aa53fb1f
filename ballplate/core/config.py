"""Rig configuration: validated dataclasses loaded from TOML, defaults = the paper's rig.

Units at this edge are in the key names (``_mm``, ``_deg``, ``_s``); the properties
without a unit suffix give SI values for the code inside. Every problem is a
:class:`ConfigError` whose message names the offending key, so the CLI can print
one line.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, get_type_hints

from ballplate.core.errors import ConfigError
from ballplate.core.files import check_regular
from ballplate.core.settings import Setting, declared, setting

G = 9.81  # m/s^2, the value the paper's sketch uses (InverseKinematics.cpp GRAVITY)


@dataclass(frozen=True)
class GeometryConfig:
    """The 3-RPS mechanism, as ``Plant(b, p, f, s)`` and the constants of the sketch."""

    base_radius_mm: float = setting(125.0, unit="mm", low=1.0, high=2000.0,
                                    help="b: base centre to each motor joint")
    platform_radius_mm: float = setting(125.0, unit="mm", low=1.0, high=2000.0,
                                        help="p: plate centre to each spherical joint")
    rod_mm: float = setting(100.0, unit="mm", low=1.0, high=2000.0, help="f: link #1, crank tip to spherical joint")
    crank_mm: float = setting(60.0, unit="mm", low=1.0, high=2000.0, help="s: link #2, the motor arm")
    height_offset_mm: float = setting(77.69, unit="mm", low=-2000.0, high=2000.0,
                                      help="the sketch's HEIGHT_OFFSET: added to the commanded height")
    home_height_mm: float = setting(37.75, unit="mm", low=-2000.0, high=2000.0,
                                    help="the home pose's height, the sketch's moveTo(37.75, ...)")
    motor_origin_deg: float = setting(-2.24, unit="deg", low=-360.0, high=360.0,
                                      help="the sketch's angleOrigin: motor angle at step 0")
    plate_radius_mm: float = setting(228.6, unit="mm", low=10.0, high=5000.0,
                                     help="the plate's radius (1.5 ft diameter, paper section II)")
    plate_thickness_mm: float = setting(0.0, unit="mm", low=0.0, high=200.0,
                                        help="joint plane to the plate's top surface")

    @property
    def home_height(self) -> float:
        return self.home_height_mm / 1000.0

    @property
    def plate_radius(self) -> float:
        return self.plate_radius_mm / 1000.0


@dataclass(frozen=True)
class StepperConfig:
    """Drive train and the limits the firmware enforces."""

    microsteps_per_rev: int = setting(3200, unit="microsteps", low=24, high=1_048_576,
                                      help="microsteps per motor revolution")
    gear_ratio: float = setting(5.18, low=0.01, high=1000.0, help="motor revolutions per crank revolution")
    max_speed_steps_s: float = setting(6000.0, unit="steps/s", low=1.0, high=1e7,
                                       help="the firmware's speed limit")
    max_accel_steps_s2: float = setting(30000.0, unit="steps/s^2", low=10.0, high=1e10,
                                        help="the firmware's acceleration limit")
    drive_accel_steps_s2: float = setting(
        0.0, unit="steps/s^2", low=0.0, high=1e10,
        help="the acceleration the drive was measured to reach, from its reported positions (`identify` writes "
             "it; 0: not measured); lqr-rg's margin and the bounce planner's strokes keep within what it gives")
    min_angle_deg: float = setting(-40.0, unit="deg", low=-360.0, high=360.0,
                                   help="travel limit in motor-angle degrees (theta, not steps)")
    max_angle_deg: float = setting(80.0, unit="deg", low=-360.0, high=360.0,
                                   help="travel limit in motor-angle degrees (theta, not steps)")

    @property
    def steps_per_deg(self) -> float:
        return self.microsteps_per_rev / 360.0 * self.gear_ratio


@dataclass(frozen=True)
class BallConfig:
    """The ball: its rolling on the plate, and off it (ballplate.sim.flight) the impact laws and the air drag."""

    diameter_mm: float = setting(40.0, unit="mm", low=1.0, high=500.0, help="the ball's diameter")
    hollow: bool = setting(False, help="a thin shell (ping-pong) instead of a solid ball: 3/5 instead of 5/7")
    rolling_resistance: float = setting(0.002, low=0.0, high=0.5,
                                        help="rolling resistance coefficient (force / normal force)")
    restitution: float = setting(0.8, low=0.0, high=1.0, rule="must be in [0, 1)",
                                 help="normal coefficient of restitution at an impact")
    tangential_restitution: float = setting(0.0, low=-1.0, high=1.0,
                                            help="Garwin's e_x: 0 the ball leaves rolling, 1 a perfect super ball")
    impact_friction: float = setting(0.3, low=0.0, high=5.0,
                                     help="Coulomb limit on the tangential impulse (the ball slides through the impact)")
    drag_coefficient: float = setting(0.5, low=0.0, high=2.0, help="quadratic air drag's C_d (a sphere at Re ~ 1e4)")
    mass_g: float = setting(0.0, unit="g", low=0.0, high=100000.0,
                            help="0: not given (a hollow ball is a 2.7 g ping-pong ball, a solid one has no drag)")
    gain_sigma: float = setting(
        -1.0, low=-1.0, high=1.0,
        help="1-sigma uncertainty of the ball's gain k g as identified, a fraction of it (`identify` writes it; "
             "negative: not identified); lqr-rg's margins follow it")

    @property
    def radius(self) -> float:
        return self.diameter_mm / 2000.0

    @property
    def inertia_factor(self) -> float:
        """I / (m r^2): 2/5 for a solid sphere, 2/3 for a thin shell."""
        return 2.0 / 3.0 if self.hollow else 2.0 / 5.0

    @property
    def accel_gain(self) -> float:
        """Acceleration per g*sin(tilt): 5/7 (solid) or 3/5 (hollow)."""
        return 1.0 / (1.0 + self.inertia_factor)


@dataclass(frozen=True)
class CameraConfig:
    """The camera above the plate. Defaults: a Pixy2 at 460 mm, 316x208 px, 60 fps.

    ``yaw_deg`` rotates the image axes about the vertical. At 0 the image ``v``
    (down) axis runs along plate +x (toward leg A) and ``u`` (right) along plate
    +y, which is the axis swap the paper's sketch hard-codes (ball x = m_y).
    """

    kind: str = setting("pixy2", choices=("pixy2", "opencv"), rule="expected 'pixy2' or 'opencv'",
                        help="a Pixy2's blocks or an OpenCV camera's frames")
    width_px: int = setting(316, unit="px", low=16, high=20000, help="image width")
    height_px: int = setting(208, unit="px", low=16, high=20000, help="image height")
    fps: float = setting(60.0, unit="1/s", low=1.0, high=1000.0, help="frames per second")
    height_mm: float = setting(460.0, unit="mm", low=10.0, high=10000.0,
                               help="lens above the plate's top surface at the home pose")
    hfov_deg: float = setting(60.0, unit="deg", rule="must be in (0, 170)", help="horizontal field of view")
    offset_x_mm: float = setting(0.0, unit="mm", low=-5000.0, high=5000.0, help="lens position over the plate, base x")
    offset_y_mm: float = setting(0.0, unit="mm", low=-5000.0, high=5000.0, help="lens position over the plate, base y")
    yaw_deg: float = setting(0.0, unit="deg", low=-360.0, high=360.0, help="image axes about the vertical")
    latency_frames: float = setting(
        1.3, unit="frames", low=0.0, high=10.0,
        help="exposure to the command taking effect at the motors: the camera's frame (1) plus the transport "
             "(5 ms at 60 fps); what the estimator predicts over")
    latency_sigma_frames: float = setting(
        -1.0, unit="frames", low=-1.0, high=10.0,
        help="1-sigma uncertainty of latency_frames as identified (`identify` writes it; negative: not "
             "identified); lqr-rg's margins follow it")
    noise_px: float = setting(0.4, unit="px", low=0.0, high=50.0, help="std of the centroid noise before rounding")
    dropout_rate: float = setting(0.0, rule="must be in [0, 1)", help="fraction of frames without the ball")
    false_blob_rate: float = setting(0.0, rule="must be in [0, 1)", help="fraction of frames with a false blob")

    @property
    def frame_period(self) -> float:
        return 1.0 / self.fps

    @property
    def latency_s(self) -> float:
        """Exposure to the command taking effect at the motors (s): ``latency_frames`` frame periods."""
        return self.latency_frames * self.frame_period

    @property
    def focal_px(self) -> float:
        return (self.width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)


LOOP_PERIOD_S = (0.001, 1.0)  # or 0: one control update per camera frame
MIN_TILT_DEG = 0.1  # below this no controller has authority over rolling resistance (0.11 deg)
MAX_HEAVE_MM = 15.0  # the heave stroke about home the firmware's envelope admits (loop.max_heave_mm at most)


@dataclass(frozen=True)
class LoopConfig:
    """The host loop and its safety stage."""

    period_s: float = setting(
        0.0, unit="s", rule=f"0 (every camera frame) or in [{LOOP_PERIOD_S[0]:g}, {LOOP_PERIOD_S[1]:g}] s",
        help="the control period (0: one control update per camera frame)")
    max_tilt_deg: float = setting(10.0, unit="deg", rule=f"must be in [{MIN_TILT_DEG:g}, 45)",
                                  help="the safety stage's tilt limit")
    max_tilt_rate_deg_s: float = setting(400.0, unit="deg/s", low=1.0, high=100000.0,
                                         help="the safety stage's tilt rate limit")
    max_heave_mm: float = setting(10.0, unit="mm", low=0.0, high=MAX_HEAVE_MM,
                                  help="the plate's height may leave home by this much either way")
    max_heave_speed_mm_s: float = setting(100.0, unit="mm/s", low=1.0, high=100000.0,
                                          help="the safety stage's heave speed limit")

    def period(self, camera: CameraConfig) -> float:
        return self.period_s if self.period_s > 0 else camera.frame_period


MAX_LEVEL_OFFSET_DEG = 5.0  # a plate further off level than this is a build problem, not a calibration


@dataclass(frozen=True)
class PlateConfig:
    """How the plate really sits: its level error, measured by ``ballplate identify`` or by hand.

    ``level_offset_roll_deg`` / ``level_offset_pitch_deg`` is the tilt the plate has
    when the kinematics commands it level (same sign as a commanded tilt); the
    loop commands the opposite so the plate is level when it is asked to be.
    """

    level_offset_roll_deg: float = setting(0.0, unit="deg", rule=f"must be within +-{MAX_LEVEL_OFFSET_DEG:g} deg",
                                           help="the plate's roll when commanded level")
    level_offset_pitch_deg: float = setting(0.0, unit="deg", rule=f"must be within +-{MAX_LEVEL_OFFSET_DEG:g} deg",
                                            help="the plate's pitch when commanded level")
    level_sigma_deg: float = setting(
        0.0, unit="deg", rule=f"must be in [0, {MAX_LEVEL_OFFSET_DEG:g}] deg",
        help="1-sigma uncertainty of the two offsets as measured (`identify` writes it; 0: not measured); "
             "a controller that learns the level itself starts from this instead of its own prior")

    @property
    def level_offset(self) -> tuple[float, float]:
        """(roll, pitch) in rad."""
        return math.radians(self.level_offset_roll_deg), math.radians(self.level_offset_pitch_deg)


@dataclass(frozen=True)
class IdentifiedConfig:
    """Where the file's identified values came from: the stamp ``ballplate identify`` writes.

    Empty: the file was not identified (its sigmas, where negative or 0, say the same per key).
    """

    recording: str = setting("", help="the recorded run `identify` fitted this file's level, latency and ball "
                                      "to (empty: not identified)")
    date: str = setting("", help="when it was identified (UTC, ISO 8601)")

    @property
    def known(self) -> bool:
        """Whether the file says it was identified."""
        return bool(self.recording)


@dataclass(frozen=True)
class ControllerConfig:
    """The controller a run uses unless told otherwise."""

    name: str = setting("lqr-rg", help="a registered controller (`ballplate controllers` lists them)")
    params: dict = setting(default_factory=dict, help="its parameters, as `--param` takes them")


@dataclass(frozen=True)
class EstimatorConfig:
    """The Kalman estimator's values for this rig, over those the controller was tuned with."""

    params: dict = setting(default_factory=dict, help="its parameters, as `--estimator-param` takes them "
                                                      "(`ballplate controllers` lists them)")


@dataclass(frozen=True)
class RigConfig:
    name: str = "default"
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    stepper: StepperConfig = field(default_factory=StepperConfig)
    ball: BallConfig = field(default_factory=BallConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    plate: PlateConfig = field(default_factory=PlateConfig)
    identified: IdentifiedConfig = field(default_factory=IdentifiedConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)

    @property
    def control_period(self) -> float:
        return self.loop.period(self.camera)

    def replace(self, **sections: Any) -> "RigConfig":
        return dataclasses.replace(self, **sections)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_toml(self) -> str:
        return dict_to_toml(self.to_dict())


# The sketch's own differences from our default: AccelStepper speed capped at
# 5000 steps/s with acceleration 0.7 x speed, and its 20 ms PID sample time.
PROFILES: dict[str, dict] = {
    "default": {},
    "paper": {
        "stepper": {"max_speed_steps_s": 5000.0, "max_accel_steps_s2": 3500.0},
        "loop": {"period_s": 0.020},
        "controller": {"name": "pid-paper"},
    },
    # A ping-pong ball bounced: the firmware's speed cap, and the acceleration a NEMA 17 with its
    # 5.18:1 gearbox reaches with torque to spare (docs/reference/bounce-feasibility.md).
    "bounce": {
        "stepper": {"max_speed_steps_s": 8000.0, "max_accel_steps_s2": 150000.0},
        "ball": {"hollow": True},
    },
}


def _check_value(key: str, value: Any, typ: Any) -> Any:
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        return float(value)
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if typ is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return dict(value)
    raise ConfigError(f"{key}: unsupported type")  # pragma: no cover


def _merge_section(prefix: str, current: Any, update: dict) -> Any:
    if not isinstance(update, dict):
        raise ConfigError(f"{prefix}: expected a table, got {update!r}")
    hints = get_type_hints(type(current))
    names = {f.name for f in fields(current)}
    changes = {}
    for key, value in update.items():
        full = f"{prefix}.{key}" if prefix else key
        if key not in names:
            raise ConfigError(f"unknown key '{full}'")
        typ = hints[key]
        sub = getattr(current, key)
        if is_dataclass(sub):
            changes[key] = _merge_section(full, sub, value)
        else:
            changes[key] = _check_value(full, value, typ)
    return dataclasses.replace(current, **changes)


# What a real rig can have is declared on each field (``low``/``high``, or a ``rule`` checked in
# _validate). Every value the code divides by, or loops over, is bounded away from zero and from
# the absurd, so no rig file can crash or hang a command (microsteps_per_rev = 1 divided by zero,
# latency_frames = 1e9 recursed, fps = 1e9 and max_accel_steps_s2 = 1e-12 hung the simulator).
SECTIONS = ("geometry", "stepper", "ball", "camera", "loop", "plate", "identified", "controller", "estimator")
MIN_STEPS_PER_DEG = 0.5  # a drive train coarser than 2 deg per step cannot balance anything
MAX_STEPS_PER_DEG = 100000.0


def declared_keys(cfg: "RigConfig | None" = None):
    """Each ``(section.key, field, Setting, value)`` of the rig config, in declaration order."""
    cfg = cfg or RigConfig()
    for section in SECTIONS:
        part = getattr(cfg, section)
        for f, s in declared(part):
            yield f"{section}.{f.name}", f, s, getattr(part, f.name)


def declaration(key: str) -> Setting:
    """What ``section.name`` declares about itself (its unit, range, help)."""
    section, name = key.split(".")
    return next(s for f, s in declared(getattr(RigConfig(), section)) if f.name == name)


def _refuse(key: str, value: Any) -> ConfigError:
    """The one-line error of a value outside its declared rule."""
    return ConfigError(f"{key}: {declaration(key).rule}, got {value}")


def _validate(cfg: RigConfig) -> RigConfig:
    g, st, b, c, lp = cfg.geometry, cfg.stepper, cfg.ball, cfg.camera, cfg.loop
    for key, _, s, value in declared_keys(cfg):
        if (s.low is not None or s.high is not None) and not s.low <= value <= s.high:
            raise ConfigError(f"{key}: {s.range_text()}, got {value:g}")
    if not MIN_STEPS_PER_DEG <= st.steps_per_deg <= MAX_STEPS_PER_DEG:
        raise ConfigError(f"stepper.microsteps_per_rev x gear_ratio: {st.steps_per_deg:.4g} steps per degree, "
                          f"outside [{MIN_STEPS_PER_DEG:g}, {MAX_STEPS_PER_DEG:g}]")
    if lp.period_s != 0 and not LOOP_PERIOD_S[0] <= lp.period_s <= LOOP_PERIOD_S[1]:
        raise _refuse("loop.period_s", f"{lp.period_s:g}")
    for key, value in {"camera.dropout_rate": c.dropout_rate,
                       "camera.false_blob_rate": c.false_blob_rate}.items():
        if not 0.0 <= value < 1.0:
            raise _refuse(key, value)
    if not 0.0 <= b.restitution < 1.0:
        raise _refuse("ball.restitution", b.restitution)
    if not 0 < c.hfov_deg < 170:
        raise _refuse("camera.hfov_deg", c.hfov_deg)
    if c.kind not in ("pixy2", "opencv"):
        raise _refuse("camera.kind", repr(c.kind))
    if not MIN_TILT_DEG <= lp.max_tilt_deg < 45:
        raise _refuse("loop.max_tilt_deg", lp.max_tilt_deg)
    for key, value in (("plate.level_offset_roll_deg", cfg.plate.level_offset_roll_deg),
                       ("plate.level_offset_pitch_deg", cfg.plate.level_offset_pitch_deg)):
        if abs(value) > MAX_LEVEL_OFFSET_DEG:
            raise _refuse(key, value)
    if not 0.0 <= cfg.plate.level_sigma_deg <= MAX_LEVEL_OFFSET_DEG:
        raise _refuse("plate.level_sigma_deg", cfg.plate.level_sigma_deg)
    off = math.hypot(cfg.plate.level_offset_roll_deg, cfg.plate.level_offset_pitch_deg)
    if off > MAX_LEVEL_OFFSET_DEG:  # the firmware's envelope allows a home this far from level, no more
        raise ConfigError(f"plate.level_offset_roll_deg/pitch_deg: the plate is {off:.2f} deg off level together, "
                          f"more than {MAX_LEVEL_OFFSET_DEG:g} deg")
    if st.min_angle_deg >= st.max_angle_deg:
        raise ConfigError("stepper.min_angle_deg: must be below stepper.max_angle_deg")
    # The crank and rod must close the loop at the home pose: |f - s| < L < f + s.
    length = math.hypot(g.platform_radius_mm - g.base_radius_mm,
                        g.home_height_mm + g.height_offset_mm)
    if not abs(g.rod_mm - g.crank_mm) < length < g.rod_mm + g.crank_mm:
        raise ConfigError(
            f"geometry.home_height_mm: home pose unreachable (leg {length:.2f} mm, "
            f"crank {g.crank_mm} + rod {g.rod_mm} mm)")
    if c.height_mm <= b.diameter_mm:
        raise ConfigError("camera.height_mm: camera must be above the ball")
    if b.diameter_mm / 2 >= g.plate_radius_mm:
        raise ConfigError("ball.diameter_mm: ball larger than the plate")
    # Whether the home pose also respects the motors' travel limits needs the inverse
    # kinematics, one layer up: ballplate.geometry.kinematics.Kinematics checks it
    # when it is built, and ballplate.calibration.rig_file.load_rig (what every command calls) builds one.
    return cfg


def from_dict(data: dict, base: RigConfig | None = None, name: str | None = None) -> RigConfig:
    """Overlay a nested dict (a parsed TOML file or a profile) on ``base`` and validate."""
    cfg = base or RigConfig()
    data = dict(data)
    rig_name = data.pop("name", name or cfg.name)
    if not isinstance(rig_name, str):
        raise ConfigError(f"name: expected a string, got {rig_name!r}")
    cfg = _merge_section("", cfg, data)
    return _validate(dataclasses.replace(cfg, name=rig_name))


def load_rig(spec: str | Path | None = None) -> RigConfig:
    """Load ``default``, ``paper`` or a TOML file (which may set ``profile = "paper"``)."""
    if spec is None or str(spec) == "default":
        return from_dict({}, name="default")
    spec_str = str(spec)
    if spec_str in PROFILES:
        return from_dict(PROFILES[spec_str], name=spec_str)
    path = Path(spec_str)
    if not path.exists():
        raise ConfigError(
            f"--rig {spec_str}: no such file or profile (profiles: {', '.join(PROFILES)})")
    check_regular(path, "--rig")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    profile = data.pop("profile", "default")
    if profile not in PROFILES:
        raise ConfigError(f"profile: unknown profile {profile!r} (known: {', '.join(PROFILES)})")
    base = from_dict(PROFILES[profile], name=profile)
    try:
        return from_dict(data, base=base, name=path.stem)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def dict_to_toml(data: dict, prefix: str = "") -> str:
    """A small TOML writer for nested dicts of scalars and lists (enough for our files)."""
    lines: list[str] = []
    tables: list[tuple[str, dict]] = []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        elif value is not None:
            lines.append(f"{key} = {_toml_value(value)}")
    out = "\n".join(lines)
    for key, value in tables:
        name = f"{prefix}.{key}" if prefix else key
        body = dict_to_toml(value, name)
        out += ("\n\n" if out else "") + f"[{name}]" + ("\n" + body if body else "")
    return out.replace("\n\n\n", "\n\n")
