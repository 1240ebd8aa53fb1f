"""The physical parameters a simulated run uses: the rig's, or perturbed from a seed.

A controller tuned on one exact model tends to fail on the real rig;
``randomize=True`` draws the quantities that are least known on a real rig
from ranges a careful engineer would accept (domain randomisation). Every
range is listed in :data:`RANDOM_RANGES` and in docs/sim.md.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ballplate.core.config import G, RigConfig

# name: (kind, low, high); "scale" multiplies the rig value, "add" is added to it,
# "set" replaces it; log-uniform where noted so that x0.5 and x2 are equally likely.
RANDOM_RANGES = {
    "rolling_resistance": ("log-scale", 0.5, 2.0),
    "max_accel_steps_s2": ("scale", 0.8, 1.0),
    "max_speed_steps_s": ("scale", 0.9, 1.0),
    "roll_offset_deg": ("set", -0.3, 0.3),
    "pitch_offset_deg": ("set", -0.3, 0.3),
    "backlash_steps": ("set", 0.0, 10.0),  # per motor, dead band at the output shaft
    "latency_frames": ("add", -0.3, 0.3),
    "noise_px": ("scale", 0.75, 1.5),
}


@dataclass(frozen=True)
class SimParams:
    """Effective parameters of one simulated run (SI inside)."""

    g: float
    inertia_factor: float
    ball_radius: float
    rolling_resistance: float
    max_speed_steps_s: float
    max_accel_steps_s2: float
    roll_offset: float = 0.0  # rad, plate level error added to the kinematic tilt
    pitch_offset: float = 0.0
    backlash_steps: tuple = (0.0, 0.0, 0.0)
    latency_frames: float = 1.0
    noise_px: float = 0.4

    @classmethod
    def nominal(cls, rig: RigConfig) -> "SimParams":
        return cls(g=G, inertia_factor=rig.ball.inertia_factor, ball_radius=rig.ball.radius,
                   rolling_resistance=rig.ball.rolling_resistance,
                   max_speed_steps_s=rig.stepper.max_speed_steps_s,
                   max_accel_steps_s2=rig.stepper.max_accel_steps_s2,
                   latency_frames=rig.camera.latency_frames, noise_px=rig.camera.noise_px)

    @classmethod
    def randomized(cls, rig: RigConfig, seed: int) -> "SimParams":
        """Nominal parameters perturbed within :data:`RANDOM_RANGES`, reproducibly from seed."""
        rng = np.random.default_rng([seed, 0x5EED])
        draws = rng.random(len(RANDOM_RANGES) + 2).tolist()
        nom = cls.nominal(rig)

        def pick(name: str, u: float, base: float) -> float:
            kind, lo, hi = RANDOM_RANGES[name]
            if kind == "log-scale":
                return base * math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
            val = lo + u * (hi - lo)
            return base * val if kind == "scale" else base + val if kind == "add" else val

        u = dict(zip(RANDOM_RANGES, draws))
        return cls(
            g=nom.g, inertia_factor=nom.inertia_factor, ball_radius=nom.ball_radius,
            rolling_resistance=pick("rolling_resistance", u["rolling_resistance"],
                                    nom.rolling_resistance),
            max_speed_steps_s=pick("max_speed_steps_s", u["max_speed_steps_s"],
                                   nom.max_speed_steps_s),
            max_accel_steps_s2=pick("max_accel_steps_s2", u["max_accel_steps_s2"],
                                    nom.max_accel_steps_s2),
            roll_offset=math.radians(pick("roll_offset_deg", u["roll_offset_deg"], 0.0)),
            pitch_offset=math.radians(pick("pitch_offset_deg", u["pitch_offset_deg"], 0.0)),
            backlash_steps=tuple(pick("backlash_steps", v, 0.0)
                                 for v in (u["backlash_steps"], *draws[-2:])),
            latency_frames=max(0.0, pick("latency_frames", u["latency_frames"],
                                         nom.latency_frames)),
            noise_px=pick("noise_px", u["noise_px"], nom.noise_px),
        )

    def to_dict(self) -> dict:
        """Edge units for printing and metrics files."""
        d = asdict(self)
        d["roll_offset_deg"] = math.degrees(d.pop("roll_offset"))
        d["pitch_offset_deg"] = math.degrees(d.pop("pitch_offset"))
        d["ball_radius_mm"] = d.pop("ball_radius") * 1000.0
        d["g_m_s2"] = d.pop("g")
        d["backlash_steps"] = list(d["backlash_steps"])
        return d
