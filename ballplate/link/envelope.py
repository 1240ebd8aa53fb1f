"""The firmware's hard travel envelope, computed once from the rig geometry and compiled in.

The firmware cannot run the kinematics, yet it must refuse a pose the rig should
never take, whatever the host (or a corrupted line) sends. So the code generator
(``python scripts/protocol_codegen.py``) compiles into it what it needs from the
rig's geometry (``firmware/core/envelope_gen.h``):

* a hard box per motor: the motor travel of the rig (``stepper.min/max_angle_deg``);
  a target outside it is refused, and so are travel limits, a home or a ZERO
  outside it (so no later subtraction can overflow);
* each motor's leg length (mm, base joint to plate joint) as a polynomial in its
  step position: the crank/rod triangle, where nearly all of the mechanism's
  nonlinearity sits (the crank's lever shrinks toward the top of its travel, so a
  linear map in steps overstates a tilt by half again with the plate raised 15 mm);
* the linear map, at the nominal home pose, from leg-length deviations to the
  plate's height (mm), roll and pitch (deg): the inverse of the legs' Jacobian,
  and a tilt gain (at least 1) that makes the map never understate a tilt inside
  the region it is built for (heave over the stroke, a home up to 5 deg off level,
  tilt up to the hard limit plus the margin).

A target whose pose, relative to the home the host sent, tilts more than the host's
limit plus ``MARGIN_DEG`` (the host sends its limit once, capped at
``HARD_MAX_TILT_DEG``), or moves the plate's height by more than ``HEIGHT_BAND_MM``
(the heave stroke ``HEAVE_STROKE_MM`` the host may command, plus
``HEIGHT_MARGIN_MM`` for the map's own error), is refused. The home itself may sit at
most ``HOME_MAX_TILT_DEG`` from the nominal level pose (a plate's level error is at
most 5 deg, ``core.config``).

Over the stroke the map states a tilt between its true value and 4 % above it, and the
height to 0.2 mm (``tests/link/test_envelope.py`` and ``tests/link/test_heave_envelope.py``
check every command the host may send inside and every pose the firmware accepts
within the limits plus the margins, against the exact kinematics). Its hash travels in
IDENTIFY_REPLY: a host whose rig geometry differs from the one the firmware was built
for refuses to run it.

This module is the one definition: the header is generated from it, and the host's
actuator applies the same checks (:meth:`Envelope.accepts`, :meth:`Envelope.cap`),
float32 operation for float32 operation, so what it reports as commanded is what the
firmware does.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass

import numpy as np

from ballplate.core.config import MAX_HEAVE_MM, MAX_LEVEL_OFFSET_DEG, RigConfig
from ballplate.core.errors import ConfigError, WorkspaceError
from ballplate.geometry.kinematics import Kinematics, heave_range, rotation_batch, travel_limits_steps
from ballplate.link import protocol_table

MARGIN_DEG = protocol_table.CONST["ENVELOPE_MARGIN_CDEG"] / 100.0
HARD_MAX_TILT_DEG = protocol_table.CONST["HARD_MAX_TILT_CDEG"] / 100.0
TARGET_STEP_S = protocol_table.CONST["TARGET_STEP_MS"] / 1000.0
HEAVE_STROKE_MM = MAX_HEAVE_MM  # the heave about home the host may command (loop.max_heave_mm at most)
HEIGHT_MARGIN_MM = 1.0  # the map's own height error over the stroke is < 0.25 mm
HEIGHT_BAND_MM = HEAVE_STROKE_MM + HEIGHT_MARGIN_MM
LEG_POLY_DEGREE = 7  # leg length against steps over the whole travel: < 0.01 mm off on the default rig
HOME_MAX_TILT_DEG = MAX_LEVEL_OFFSET_DEG + 1.0
HOME_HEIGHT_BAND_MM = 1.0


def _f32(x: float) -> float:
    return float(np.float32(x))


def _c_float(x: float) -> str:
    """A float32 as a C++ literal that reads back to the same value."""
    text = f"{np.float32(x):.9g}"
    if not any(c in text for c in ".e"):
        text += ".0"
    return text + "f"


GAIN_TILTS_DEG = (3.0, 6.0, 9.0, 12.0, HARD_MAX_TILT_DEG + MARGIN_DEG)  # where the tilt gain is measured
GAIN_HEAVES = 7  # heave levels over the stroke, ends included
GAIN_DIRECTIONS = 24


def _normals(roll, pitch) -> np.ndarray:
    """Plate normals in the base frame, (N, 3)."""
    return rotation_batch(roll, pitch)[..., :, 2]


@dataclass(frozen=True)
class Envelope:
    """The compiled-in envelope of one rig geometry.

    Attributes
    ----------
    low, high : tuple of int
        The hard box per motor (steps).
    nominal_home : tuple of int
        The step targets of the level plate at home height, level error not taken off.
    leg_centre, leg_scale : float
        float32: a step position s enters the leg polynomial as x = (s - leg_centre) * leg_scale
        (x in [-1, 1] over the box).
    leg_poly : tuple of float
        float32, highest power first: the leg length (mm) at x, by Horner's rule.
    rows : tuple of tuple of float
        3x3, float32: leg-length deviations (mm) -> (height mm, roll deg, pitch deg).
    tilt_gain : float
        float32: the map's roll and pitch are multiplied by it (the least factor that
        never understates a tilt where the envelope is built for).
    forward : tuple of tuple of float
        3x3, float32: the step-space Jacobian, (height mm, roll deg, pitch deg) -> step
        deviations at the nominal home (for tests and tools; the checks use the legs).
    heave_top, heave_bottom : tuple of int
        The exact step targets of the level plate ``HEAVE_STROKE_MM`` above and below home, or
        as far as the travel reaches (for tests and tools).
    """

    low: tuple[int, int, int]
    high: tuple[int, int, int]
    nominal_home: tuple[int, int, int]
    leg_centre: float
    leg_scale: float
    leg_poly: tuple[float, ...]
    rows: tuple[tuple[float, float, float], ...]
    tilt_gain: float
    forward: tuple[tuple[float, float, float], ...]
    heave_top: tuple[int, int, int]
    heave_bottom: tuple[int, int, int]

    @classmethod
    def from_rig(cls, rig: RigConfig) -> "Envelope":
        kin = Kinematics(rig)
        h0 = rig.geometry.home_height
        low, high = travel_limits_steps(rig)
        home = kin.solve(h0, 0.0, 0.0).steps
        # every axis has the same drive train and travel: one polynomial serves the three
        centre, half = 0.5 * (float(low[0]) + float(high[0])), 0.5 * (float(high[0]) - float(low[0]))
        samples = np.linspace(float(low[0]), float(high[0]), 721)
        legs_mm = kin.leg_length_of_angle(kin.steps_to_angles(samples)) * 1000.0
        ok = np.isfinite(legs_mm)
        if ok.sum() < 2 * LEG_POLY_DEGREE:
            raise ConfigError("geometry: the rod cannot close a leg over the motor travel "
                              "(rod_mm shorter than crank_mm?): no envelope for the firmware")
        poly = np.polyfit((samples[ok] - centre) / half, legs_mm[ok], LEG_POLY_DEGREE)
        # d(leg mm)/d(height mm, roll deg, pitch deg) at the nominal home, and its inverse
        x0, eps = np.array([h0, 0.0, 0.0]), 1e-6
        jac_legs = np.zeros((3, 3))
        for j in range(3):
            up, down = x0.copy(), x0.copy()
            up[j] += eps
            down[j] -= eps
            jac_legs[:, j] = (np.linalg.norm(kin.leg_vectors(*up), axis=1)
                              - np.linalg.norm(kin.leg_vectors(*down), axis=1)) * 1000.0 / (2 * eps)
        jac_legs = jac_legs * np.array([1e-3, math.pi / 180.0, math.pi / 180.0])
        inv = np.linalg.inv(jac_legs)
        inv[np.abs(inv) < 1e-9 * np.abs(inv).max()] = 0.0  # exact zeros by symmetry, not rounding noise
        # the step-space Jacobian, steps fall as the motor angle rises (for tests and tools)
        jac = kin.jacobian(h0, 0.0, 0.0) * (-kin.steps_per_rad)
        jac = jac * np.array([1e-3, math.pi / 180.0, math.pi / 180.0])
        jac[np.abs(jac) < 1e-9 * np.abs(jac).max()] = 0.0
        # the stroke's ends (shortened where this rig's travel ends first: the host never commands past them)
        full = dataclasses.replace(rig, loop=dataclasses.replace(rig.loop, max_heave_mm=HEAVE_STROKE_MM))
        bottom_h, top_h = heave_range(full, kin)
        top, bottom = kin.solve(top_h, 0.0, 0.0).steps, kin.solve(bottom_h, 0.0, 0.0).steps
        env = cls(tuple(int(v) for v in low), tuple(int(v) for v in high), tuple(int(v) for v in home),
                  _f32(centre), _f32(1.0 / half), tuple(_f32(v) for v in poly),
                  tuple(tuple(_f32(v) for v in row) for row in inv), 1.0,
                  tuple(tuple(_f32(v) for v in row) for row in jac),
                  tuple(int(v) for v in top), tuple(int(v) for v in bottom))
        return dataclasses.replace(env, tilt_gain=_f32(max(1.0, 1.0 / env._least_tilt_ratio(kin, rig))))

    def _least_tilt_ratio(self, kin: Kinematics, rig: RigConfig) -> float:
        """The smallest (mapped tilt / true tilt) over the stroke, homes up to 5 deg off level,
        tilts up to the hard limit plus the margin in every direction (gain 1)."""
        h0 = rig.geometry.home_height
        offs = [(0.0, 0.0)] + [(-math.radians(MAX_LEVEL_OFFSET_DEG) * math.cos(a),
                                -math.radians(MAX_LEVEL_OFFSET_DEG) * math.sin(a))
                               for a in np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)]
        heaves = np.linspace(-HEAVE_STROKE_MM, HEAVE_STROKE_MM, GAIN_HEAVES) / 1000.0
        tilts = np.radians(GAIN_TILTS_DEG)
        dirs = np.linspace(0.0, 2.0 * math.pi, GAIN_DIRECTIONS, endpoint=False)
        hh, tt, dd = (a.ravel() for a in np.meshgrid(heaves, tilts, dirs, indexing="ij"))
        least = math.inf
        for o_roll, o_pitch in offs:
            try:
                home = kin.solve(h0, o_roll, o_pitch).steps
            except WorkspaceError:  # a rig whose travel cannot take this level error: no home of it to guard
                continue
            roll, pitch = o_roll + tt * np.cos(dd), o_pitch + tt * np.sin(dd)
            sol = kin.solve_batch(h0 + hh, roll, pitch)
            ok = sol["valid"]
            level = _normals(np.array([o_roll]), np.array([o_pitch]))[0]
            true = np.degrees(np.arccos(np.clip(_normals(roll, pitch) @ level, -1.0, 1.0)))
            if ok.any():
                q = self._pose_batch(home, sol["steps"][ok])
                least = min(least, float(np.min(np.hypot(q[:, 1], q[:, 2]) / true[ok])))
        return least

    def _pose_batch(self, ref, steps) -> np.ndarray:
        """:meth:`pose` without the tilt gain for many targets at once, (N, 3), in float64 (for the fit)."""
        poly = np.array(self.leg_poly, float)
        def legs(s):
            return np.polyval(poly, (np.asarray(s, float) - self.leg_centre) * self.leg_scale)
        return (legs(steps) - legs(ref)) @ np.array(self.rows, float).T

    # ------------------------------------------------------------ identity
    def canonical_text(self) -> str:
        lines = [f"low {' '.join(map(str, self.low))}", f"high {' '.join(map(str, self.high))}",
                 f"home {' '.join(map(str, self.nominal_home))}",
                 f"leg {_c_float(self.leg_centre)} {_c_float(self.leg_scale)} "
                 + " ".join(_c_float(v) for v in self.leg_poly)]
        lines += ["row " + " ".join(_c_float(v) for v in row) for row in self.rows]
        lines += [f"tilt_gain {_c_float(self.tilt_gain)}"]
        lines += ["forward " + " ".join(_c_float(v) for v in row) for row in self.forward]
        lines += [f"heave_top {' '.join(map(str, self.heave_top))}",
                  f"heave_bottom {' '.join(map(str, self.heave_bottom))}"]
        lines += [f"height_band_mm {_c_float(HEIGHT_BAND_MM)}", f"home_max_tilt_deg {_c_float(HOME_MAX_TILT_DEG)}",
                  f"home_height_band_mm {_c_float(HOME_HEIGHT_BAND_MM)}"]
        return "\n".join(lines) + "\n"

    @property
    def hash(self) -> int:
        return zlib.crc32(self.canonical_text().encode("ascii")) & 0xFFFFFFFF

    # ------------------------------------------------------------ the checks
    def in_box(self, steps) -> bool:
        return all(lo <= int(s) <= hi for s, lo, hi in zip(steps, self.low, self.high))

    def leg_mm(self, steps) -> np.ndarray:
        """Leg lengths (mm) at step positions inside the box, by the polynomial, element by element in float32.

        numpy's float32 arithmetic on an array rounds each element as the firmware's scalar
        ``float`` does, so the three legs (and a reference's) go through Horner's rule at once.
        """
        x = (np.asarray(steps, np.int64).astype(np.float32) - np.float32(self.leg_centre)) * np.float32(self.leg_scale)
        acc = np.full(x.shape, self.leg_poly[0], np.float32)
        for c in self.leg_poly[1:]:
            acc = acc * x + np.float32(c)
        return acc

    def pose(self, ref, steps) -> tuple[float, float, float]:
        """(height mm, roll deg, pitch deg) of ``steps`` relative to ``ref``, both inside the box (float32)."""
        legs = self.leg_mm(np.concatenate([np.asarray(steps, np.int64), np.asarray(ref, np.int64)]))
        terms = np.array(self.rows, np.float32) * (legs[:3] - legs[3:])  # row r, axis i: ROWS[r][i] * d[i]
        out = (terms[:, 0] + terms[:, 1]) + terms[:, 2]  # the firmware's sum, in its order
        gain = np.float32(self.tilt_gain)
        return float(out[0]), float(out[1] * gain), float(out[2] * gain)

    def accepts(self, home, steps, max_tilt_cdeg: int) -> bool:
        """The firmware's test of a target: in the box, and within the tilt and height bands of home.

        ``max_tilt_cdeg`` is the host's tilt limit in 0.01 deg, as SET_LIMITS sends it.
        """
        if not (self.in_box(home) and self.in_box(steps)):
            return False
        h, roll, pitch = (np.float32(v) for v in self.pose(home, steps))
        radius = np.float32(np.float32(int(max_tilt_cdeg) + protocol_table.CONST["ENVELOPE_MARGIN_CDEG"]) / np.float32(100.0))
        tilt2 = np.float32(np.float32(roll * roll) + np.float32(pitch * pitch))
        return bool(abs(h) <= np.float32(HEIGHT_BAND_MM) and tilt2 <= np.float32(radius * radius))

    def home_ok(self, home) -> bool:
        """A home (the level plate's targets) the firmware takes: near the nominal level pose."""
        if not self.in_box(home):
            return False
        h, roll, pitch = (np.float32(v) for v in self.pose(self.nominal_home, home))
        r = np.float32(HOME_MAX_TILT_DEG)
        return bool(abs(h) <= np.float32(HOME_HEIGHT_BAND_MM)
                    and np.float32(np.float32(roll * roll) + np.float32(pitch * pitch)) <= np.float32(r * r))

    @staticmethod
    def max_step(max_speed_steps_s: int) -> int:
        """The largest change of any axis's target from one SET_TARGETS to the next."""
        return int(max_speed_steps_s) * protocol_table.CONST["TARGET_STEP_MS"] // 1000

    @staticmethod
    def cap(previous, steps, max_speed_steps_s: int) -> tuple[np.ndarray, bool]:
        """``steps`` moved back toward ``previous`` so no axis changes by more than :meth:`max_step`.

        The deviation is scaled as a whole (integer arithmetic, truncated toward
        ``previous``, as the firmware does) so the capped target stays on the
        segment between two poses inside the (convex) envelope.
        """
        prev = np.asarray(previous, np.int64)
        d = np.asarray(steps, np.int64) - prev
        biggest = int(np.max(np.abs(d)))
        limit = Envelope.max_step(max_speed_steps_s)
        if biggest <= limit:
            return prev + d, False
        # integer truncation toward zero, as C++'s (d * limit) / biggest
        scaled = np.array([abs(int(v)) * limit // biggest * (1 if v >= 0 else -1) for v in d])
        return prev + scaled, True


def header(env: Envelope, rig_name: str) -> str:
    """The text of ``firmware/core/envelope_gen.h``."""
    def matrix(m) -> str:
        return ",\n".join("    {" + ", ".join(_c_float(v) for v in row) + "}" for row in m)

    def ints(v) -> str:
        return ", ".join(map(str, v))

    return "\n".join([
        "// GENERATED by `python scripts/protocol_codegen.py` from ballplate/link/envelope.py",
        f"// for the rig geometry '{rig_name}'. Do not edit: regenerate (`--rig FILE` for another rig).",
        "#pragma once",
        "#include <stdint.h>",
        "",
        "namespace bp {",
        "namespace envelope {",
        "",
        f"constexpr uint32_t HASH = 0x{env.hash:08x}UL;",
        "// the hard box per motor (steps): the rig's motor travel",
        f"constexpr int32_t BOX_LOW[3] = {{{ints(env.low)}}};",
        f"constexpr int32_t BOX_HIGH[3] = {{{ints(env.high)}}};",
        "// the level plate at home height (the home the host sends may differ by its level error)",
        f"constexpr int32_t NOMINAL_HOME[3] = {{{ints(env.nominal_home)}}};",
        "// a motor's leg length (mm) at step position s: x = (s - LEG_CENTRE) * LEG_SCALE in [-1, 1],",
        "// then LEG_POLY (highest power first) by Horner's rule (the crank/rod triangle, fitted)",
        f"constexpr float LEG_CENTRE = {_c_float(env.leg_centre)};",
        f"constexpr float LEG_SCALE = {_c_float(env.leg_scale)};",
        f"constexpr uint8_t LEG_POLY_TERMS = {len(env.leg_poly)};",
        f"constexpr float LEG_POLY[{len(env.leg_poly)}] = {{{', '.join(_c_float(v) for v in env.leg_poly)}}};",
        "// leg-length deviations (mm) from a home -> (height mm, roll deg, pitch deg), linearised at the",
        "// nominal home; roll and pitch then times TILT_GAIN (so a tilt is never understated)",
        "constexpr float ROWS[3][3] = {",
        matrix(env.rows),
        "};",
        f"constexpr float TILT_GAIN = {_c_float(env.tilt_gain)};",
        "// the step-space Jacobian: (height mm, roll deg, pitch deg) -> step deviations (for tests and tools)",
        "constexpr float FORWARD[3][3] = {",
        matrix(env.forward),
        "};",
        f"// the level plate {HEAVE_STROKE_MM:g} mm above and below home, exactly (for tests and tools)",
        f"constexpr int32_t HEAVE_TOP[3] = {{{ints(env.heave_top)}}};",
        f"constexpr int32_t HEAVE_BOTTOM[3] = {{{ints(env.heave_bottom)}}};",
        f"// the heave stroke {HEAVE_STROKE_MM:g} mm plus {HEIGHT_MARGIN_MM:g} mm for the map's own error",
        f"constexpr float HEIGHT_BAND_MM = {_c_float(HEIGHT_BAND_MM)};",
        f"constexpr float HOME_MAX_TILT_DEG = {_c_float(HOME_MAX_TILT_DEG)};",
        f"constexpr float HOME_HEIGHT_BAND_MM = {_c_float(HOME_HEIGHT_BAND_MM)};",
        "",
        "}  // namespace envelope",
        "}  // namespace bp",
        "",
    ])
