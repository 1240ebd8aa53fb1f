"""The true plant: how the simulated rig differs from the rig config the loop is built from.

A real rig is never the config: its plate is not level, its camera is a little
off, the latency has jitter and a transport part, the steppers are slower, the
ball may be hollow. A :class:`Plant` says how, key by key (the ``[plant]``
table of a TOML file, ``balance --sim --plant FILE.toml``); the controller and
the mapping are still built from the config, so a run shows what the
difference costs. Metrics stay on the simulator's truth.

The default plant (no file) is already not ideal, because no loop is: the
camera's frames are one frame old with 1.5 ms of jitter, and a command takes
5 ms to reach the motors (host step, SET_TARGETS over 115200 baud, the
firmware's planner tick; the figures and their sources are in docs/reference/plant-model.md).
The default rig config's ``camera.latency_frames`` (1.3) is that total.

:func:`random_plant` draws a plant from :data:`PLANT_RANGES` (at least as wide
as the differences measured on real builds of the paper's rig) for robust
tuning and the held-out benchmark. Seeds are split so that no seed serves two
purposes: :data:`TUNING_SEEDS` for tuners, :data:`HELD_OUT_SEEDS` for the
benchmark only, everything below 1000 for tests and examples.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from ballplate.core.errors import ConfigError

DEFAULT_CAMERA_LATENCY_FRAMES = 1.0  # a Pixy2 delivers a frame's blocks one frame after its exposure
DEFAULT_LATENCY_JITTER_MS = 1.5  # spread of the frame age (1 sigma) when the host polls at 60 Hz
DEFAULT_TRANSPORT_DELAY_MS = 5.0  # host step + SET_TARGETS at 115200 baud + the firmware planner tick

TUNING_SEEDS = range(1000, 2000)  # tuners draw their random plants from these
HELD_OUT_SEEDS = range(10_000, 20_000)  # the benchmark's held-out plants; nothing tunes on them

# name: (low, high) of a uniform draw, or ("p", probability) of a yes; see docs/reference/plant-model.md
PLANT_RANGES: dict[str, tuple] = {
    "roll_offset_deg": (-0.5, 0.5),
    "pitch_offset_deg": (-0.5, 0.5),
    "latency_frames": (1.0, 1.6),
    "latency_jitter_ms": (0.0, 3.0),
    "transport_delay_ms": (2.0, 9.0),
    "accel_scale": (0.4, 1.0),  # max_accel_steps_s2 as a fraction of the config's
    "speed_scale": (0.8, 1.0),
    "backlash_steps": (0.0, 10.0),  # per motor
    "hollow": ("p", 0.25),  # the config says solid; a ping-pong ball was used instead
    "rolling_resistance_scale": (0.5, 2.0),  # log-uniform
    # the camera as a board calibration leaves it (docs/benchmarks/calibration.md: mapping error under 0.1 mm);
    # an uncalibrated camera's placement error is a static offset no controller can see
    "camera_offset_mm": (-0.3, 0.3),  # per axis
    "camera_yaw_deg": (-0.2, 0.2),
    "camera_height_error_mm": (-2.0, 2.0),
    "noise_px": (0.3, 0.6),  # the config's 0.4 px, 0.75x to 1.5x
    "dropout_rate": (0.0, 0.05),
    "false_blob_rate": (0.0, 0.02),
    # drawn last, so every earlier draw is what it was before the ball could bounce
    "restitution": (0.6, 0.9),  # a hard ball on a hard plate; the config's 0.8 in the middle
}


@dataclass(frozen=True)
class Plant:
    """How the real rig differs from its config. ``None``: as the config says.

    Attributes
    ----------
    roll_offset_deg, pitch_offset_deg : float
        The plate's tilt when the kinematics commands it level.
    latency_frames : float
        Camera latency, exposure to the host, in frames (default 1).
    latency_jitter_ms : float
        Spread (1 sigma, clipped at 3) of each frame's age.
    transport_delay_ms : float
        From the host's command to the motors starting on it.
    max_speed_steps_s, max_accel_steps_s2 : float, optional
        The steppers' real limits.
    backlash_steps : float or (float, float, float)
        Dead band at each motor's output shaft.
    hollow : bool, optional
        The real ball (a thin shell: 3/5 instead of 5/7).
    rolling_resistance : float, optional
        The real ball on the real plate.
    camera_offset_mm : (float, float)
        The camera's real position over the plate minus the config's (base frame).
    camera_yaw_deg : float
        The camera's real rotation about the vertical minus the config's.
    camera_height_error_mm : float
        The camera's real height minus the config's.
    noise_px, dropout_rate, false_blob_rate : float, optional
        The real sensor's centroid noise and glitches.
    restitution : float, optional
        The real ball's normal coefficient of restitution on the real plate, in [0, 1).
    """

    roll_offset_deg: float = 0.0
    pitch_offset_deg: float = 0.0
    latency_frames: float = DEFAULT_CAMERA_LATENCY_FRAMES
    latency_jitter_ms: float = DEFAULT_LATENCY_JITTER_MS
    transport_delay_ms: float = DEFAULT_TRANSPORT_DELAY_MS
    max_speed_steps_s: float | None = None
    max_accel_steps_s2: float | None = None
    backlash_steps: float | tuple = 0.0
    hollow: bool | None = None
    rolling_resistance: float | None = None
    camera_offset_mm: tuple = (0.0, 0.0)
    camera_yaw_deg: float = 0.0
    camera_height_error_mm: float = 0.0
    noise_px: float | None = None
    dropout_rate: float | None = None
    false_blob_rate: float | None = None
    restitution: float | None = None
    name: str = "default"

    def __post_init__(self):
        _check(self)

    def max_speed(self, rig) -> float:
        return self.max_speed_steps_s if self.max_speed_steps_s is not None else rig.stepper.max_speed_steps_s

    def max_accel(self, rig) -> float:
        return self.max_accel_steps_s2 if self.max_accel_steps_s2 is not None else rig.stepper.max_accel_steps_s2

    def rolling(self, rig) -> float:
        return self.rolling_resistance if self.rolling_resistance is not None else rig.ball.rolling_resistance

    @property
    def backlash(self) -> tuple[float, float, float]:
        b = self.backlash_steps
        return tuple(float(v) for v in b) if isinstance(b, (tuple, list)) else (float(b),) * 3

    def to_dict(self) -> dict:
        d = asdict(self)
        d["camera_offset_mm"] = list(self.camera_offset_mm)
        if isinstance(self.backlash_steps, (tuple, list)):
            d["backlash_steps"] = list(self.backlash_steps)
        return {k: v for k, v in d.items() if v is not None}

    def describe(self) -> str:
        """One line of what differs from an ideal plant."""
        ideal = Plant(latency_frames=DEFAULT_CAMERA_LATENCY_FRAMES, latency_jitter_ms=0.0, transport_delay_ms=0.0)
        parts = []
        for f in fields(self):
            if f.name == "name":
                continue
            v, w = getattr(self, f.name), getattr(ideal, f.name, 1.0)
            if v != w and v is not None:
                parts.append(f"{f.name}={_compact_text(v)}")
        return ", ".join(parts) or "ideal"


def _compact_text(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_compact_text(x) for x in v) + "]"
    return str(v)


# key -> (low, high) of what a real rig can have; checked when a plant is built
_LIMITS = {
    "roll_offset_deg": (-5.0, 5.0), "pitch_offset_deg": (-5.0, 5.0),
    "latency_frames": (0.0, 10.0), "latency_jitter_ms": (0.0, 50.0), "transport_delay_ms": (0.0, 200.0),
    "max_speed_steps_s": (1.0, 1e6), "max_accel_steps_s2": (1.0, 1e7),
    "rolling_resistance": (0.0, 0.2), "camera_yaw_deg": (-180.0, 180.0),
    "camera_height_error_mm": (-200.0, 200.0), "noise_px": (0.0, 20.0),
    "dropout_rate": (0.0, 0.99), "false_blob_rate": (0.0, 0.99),
}


def _number(key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"plant.{key}: expected a finite number, got {v!r}")
    return float(v)


def _check(p: Plant) -> None:
    for key, (lo, hi) in _LIMITS.items():
        v = getattr(p, key)
        if v is None:
            continue
        v = _number(key, v)
        if not lo <= v <= hi:
            raise ConfigError(f"plant.{key}: must be in [{lo:g}, {hi:g}], got {v:g}")
    if p.restitution is not None and not 0.0 <= _number("restitution", p.restitution) < 1.0:
        raise ConfigError(f"plant.restitution: must be in [0, 1), got {p.restitution:g}")
    if p.hollow is not None and not isinstance(p.hollow, bool):
        raise ConfigError(f"plant.hollow: expected true or false, got {p.hollow!r}")
    back = p.backlash_steps
    vals = list(back) if isinstance(back, (tuple, list)) else [back]
    if len(vals) not in (1, 3):
        raise ConfigError("plant.backlash_steps: expected a number or three (motors A, B, C)")
    for v in vals:
        if not 0.0 <= _number("backlash_steps", v) <= 200.0:
            raise ConfigError(f"plant.backlash_steps: must be in [0, 200] steps, got {v}")
    off = p.camera_offset_mm
    if not isinstance(off, (tuple, list)) or len(off) != 2:
        raise ConfigError(f"plant.camera_offset_mm: expected [dx, dy] in mm, got {off!r}")
    for v in off:
        if abs(_number("camera_offset_mm", v)) > 200.0:
            raise ConfigError(f"plant.camera_offset_mm: at most 200 mm each, got {v}")


def plant_from_dict(data: dict, name: str = "plant") -> Plant:
    """A plant from a ``[plant]`` table (a dict); unknown keys and impossible values are one-line errors."""
    if not isinstance(data, dict):
        raise ConfigError(f"plant: expected a table, got {data!r}")
    known = {f.name for f in fields(Plant)} - {"name"}
    for key in data:
        if key not in known:
            raise ConfigError(f"unknown key 'plant.{key}' (known: {', '.join(sorted(known))})")
    values = dict(data)
    for key in ("camera_offset_mm", "backlash_steps"):
        if isinstance(values.get(key), list):
            values[key] = tuple(values[key])
    return Plant(**values, name=name)


def resolve_plant(plant: Plant | str | Path | None) -> Plant:
    """A Plant as given, or loaded from a spec (:func:`load_plant`); None: the default."""
    return plant if isinstance(plant, Plant) else load_plant(plant)


def load_plant(spec: str | Path | None) -> Plant:
    """``None``/``"default"``: the default plant; ``"ideal"``: no delay, no jitter; ``random:N``; a TOML file."""
    if spec is None or str(spec) == "default":
        return Plant()
    text = str(spec)
    if text == "ideal":
        return Plant(latency_jitter_ms=0.0, transport_delay_ms=0.0, name="ideal")
    if text.startswith("random:"):
        try:
            seed = int(text.split(":", 1)[1])
        except ValueError:
            raise ConfigError(f"--plant {text}: expected random:SEED with an integer seed") from None
        if seed < 0:
            raise ConfigError(f"--plant {text}: the seed must not be negative")
        return random_plant(seed)
    path = Path(text)
    if not path.is_file():
        raise ConfigError(f"--plant {text}: no such file (or 'default', 'ideal', 'random:SEED')")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    extra = set(doc) - {"plant"}
    if extra:
        raise ConfigError(f"{path}: unknown table or key '{sorted(extra)[0]}' (a plant file has one [plant] table)")
    try:
        return plant_from_dict(doc.get("plant", {}), name=path.stem)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def random_plant(seed: int) -> Plant:
    """A plant drawn from :data:`PLANT_RANGES`, the same for the same seed (nominal stepper limits scaled)."""
    rng = np.random.default_rng([int(seed), 0x91A27])
    u = rng.random(24).tolist()
    it = iter(u)

    def uniform(key: str) -> float:
        lo, hi = PLANT_RANGES[key]
        return lo + next(it) * (hi - lo)

    roll = uniform("roll_offset_deg")
    pitch = uniform("pitch_offset_deg")
    latency = uniform("latency_frames")
    jitter = uniform("latency_jitter_ms")
    transport = uniform("transport_delay_ms")
    accel = uniform("accel_scale")
    speed = uniform("speed_scale")
    backlash = tuple(uniform("backlash_steps") for _ in range(3))
    hollow = next(it) < PLANT_RANGES["hollow"][1]
    lo, hi = PLANT_RANGES["rolling_resistance_scale"]
    rolling = math.exp(math.log(lo) + next(it) * (math.log(hi) - math.log(lo)))
    cam = (uniform("camera_offset_mm"), uniform("camera_offset_mm"))
    yaw = uniform("camera_yaw_deg")
    height = uniform("camera_height_error_mm")
    noise = uniform("noise_px")
    dropout = uniform("dropout_rate")
    false_blob = uniform("false_blob_rate")
    restitution = uniform("restitution")
    return RandomPlant(restitution=restitution, roll_offset_deg=roll, pitch_offset_deg=pitch, latency_frames=latency,
                       latency_jitter_ms=jitter, transport_delay_ms=transport, backlash_steps=backlash,
                       hollow=hollow, camera_offset_mm=cam, camera_yaw_deg=yaw, camera_height_error_mm=height,
                       noise_px=noise, dropout_rate=dropout, false_blob_rate=false_blob,
                       name=f"random:{seed}", accel_scale=accel, speed_scale=speed, rolling_scale=rolling)


@dataclass(frozen=True)
class RandomPlant(Plant):
    """A drawn plant: its stepper limits and rolling resistance are scales of the rig's."""

    accel_scale: float = 1.0
    speed_scale: float = 1.0
    rolling_scale: float = 1.0

    def max_speed(self, rig) -> float:
        return rig.stepper.max_speed_steps_s * self.speed_scale

    def max_accel(self, rig) -> float:
        return rig.stepper.max_accel_steps_s2 * self.accel_scale

    def rolling(self, rig) -> float:
        return rig.ball.rolling_resistance * self.rolling_scale
