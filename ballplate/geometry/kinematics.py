"""3-RPS inverse and forward kinematics, following the paper's equations (1)-(8).

Pure mathematics: numpy and the config, nothing else of ours. Poses are
(height, roll, pitch) with height in metres (the sketch's ``hz``, before its
``HEIGHT_OFFSET`` is added) and angles in radians. The rotation is the paper's
R = Rz(0) Ry(pitch) Rx(roll) (equation 5). Legs are ordered A, B, C at 0, 120
and 240 degrees around the plate, leg A on plate +x.

The motor angle is the sketch's ``theta = 90deg - acos((L^2 + s^2 - f^2) / (2 s L))``
(equation 8 measured from the vertical) and the step target its
``round((angleOrigin - theta) * 3200/360 * 5.18)``, rounding half away from zero
as Arduino's ``round`` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.core.config import G, RigConfig
from ballplate.core.errors import ConfigError, WorkspaceError

LEG_NAMES = ("A", "B", "C")
LEG_ANGLES = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)


def rotation(roll: float, pitch: float) -> np.ndarray:
    """Plate-to-base rotation Ry(pitch) @ Rx(roll) (equation 5)."""
    ca, sa = math.cos(roll), math.sin(roll)
    cb, sb = math.cos(pitch), math.sin(pitch)
    return np.array([[cb, sa * sb, sb * ca],
                     [0.0, ca, -sa],
                     [-sb, cb * sa, ca * cb]])


def rotation_batch(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Vectorised :func:`rotation`, shape (N, 3, 3)."""
    ca, sa = np.cos(roll), np.sin(roll)
    cb, sb = np.cos(pitch), np.sin(pitch)
    zero = np.zeros_like(ca)
    return np.stack([np.stack([cb, sa * sb, sb * ca], -1),
                     np.stack([zero, ca, -sa], -1),
                     np.stack([-sb, cb * sa, ca * cb], -1)], -2)


def round_half_away(x: np.ndarray | float) -> np.ndarray:
    """Arduino/C ``round``: halves go away from zero (numpy's rounds to even)."""
    x = np.asarray(x, dtype=float)
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


@dataclass(frozen=True)
class Solution:
    """One pose solved: everything the bring-up tool prints."""

    legs: np.ndarray  # (3, 3) leg vectors in the base frame, m
    leg_lengths: np.ndarray  # (3,) m
    motor_angles: np.ndarray  # (3,) rad
    steps: np.ndarray  # (3,) int64 step targets
    clamped: bool = False  # True if the request was outside the workspace and clamped
    scale: float = 1.0  # the factor the requested tilt was scaled by when clamped

    @property
    def motor_deg(self) -> np.ndarray:
        return np.degrees(self.motor_angles)


class Kinematics:
    """The paper's 3-RPS model for one rig."""

    def __init__(self, rig: RigConfig):
        g = rig.geometry
        self.rig = rig
        self.base_radius = g.base_radius_mm / 1000.0
        self.platform_radius = g.platform_radius_mm / 1000.0
        self.rod = g.rod_mm / 1000.0  # f
        self.crank = g.crank_mm / 1000.0  # s
        self.height_offset = g.height_offset_mm / 1000.0
        self.home_height = g.home_height_mm / 1000.0
        self.motor_origin = math.radians(g.motor_origin_deg)
        self.steps_per_rad = rig.stepper.steps_per_deg * 180.0 / math.pi
        self.min_angle = math.radians(rig.stepper.min_angle_deg)
        self.max_angle = math.radians(rig.stepper.max_angle_deg)
        ang = np.array(LEG_ANGLES)
        self.base_joints = np.stack(
            [self.base_radius * np.cos(ang), self.base_radius * np.sin(ang), np.zeros(3)], -1)
        self.platform_joints = np.stack(
            [self.platform_radius * np.cos(ang), self.platform_radius * np.sin(ang), np.zeros(3)], -1)
        # the same joints as plain float tuples, for the scalar path
        self._joint_pairs = list(zip(map(tuple, self.platform_joints.tolist()),
                                     map(tuple, self.base_joints.tolist())))
        try:
            self.home = self._solve(self.home_height, 0.0, 0.0)
        except WorkspaceError as exc:  # the rig file's home pose breaks a travel limit
            raise ConfigError(f"geometry.home_height_mm: {exc}") from None

    # ---------------------------------------------------------------- inverse
    def plate_points(self, height: float, roll: float, pitch: float,
                     points: np.ndarray | None = None) -> np.ndarray:
        """Points given in the plate frame (default: the joints), expressed in the base frame."""
        pts = self.platform_joints if points is None else np.asarray(points, float)
        t = np.array([0.0, 0.0, height + self.height_offset])
        return pts @ rotation(roll, pitch).T + t

    def leg_vectors(self, height: float, roll: float, pitch: float) -> np.ndarray:
        """l_i = T + R p_i - b_i (equation 6), shape (3, 3)."""
        return self.plate_points(height, roll, pitch) - self.base_joints

    def _cos_arg(self, lengths: np.ndarray) -> np.ndarray:
        s, f = self.crank, self.rod
        return (lengths * lengths + s * s - f * f) / (2.0 * s * lengths)

    def solve(self, height: float, roll: float, pitch: float, clamp: bool = False) -> Solution:
        """Full inverse kinematics for one pose.

        Outside the workspace (no crank angle closes a leg, or a travel limit is
        broken) this raises :class:`WorkspaceError`, or with ``clamp=True``
        scales the tilt back to the nearest reachable pose along the same
        direction and returns it flagged ``clamped``.
        """
        try:
            return self._solve(height, roll, pitch)
        except WorkspaceError:
            if not clamp:
                raise
        scale = self._reachable_scale(height, roll, pitch, 1.0, 50)
        sol = self._solve(height, roll * scale, pitch * scale)
        return Solution(sol.legs, sol.leg_lengths, sol.motor_angles, sol.steps, clamped=True, scale=scale)

    def _reachable_scale(self, height: float, roll: float, pitch: float, upper: float, iterations: int) -> float:
        """Largest s in [0, upper] with the tilt (s roll, s pitch) reachable, by bisection."""
        self._solve(height, 0.0, 0.0)  # a level plate at this height must be reachable
        lo, hi = 0.0, upper
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            try:
                self._solve(height, roll * mid, pitch * mid)
                lo = mid
            except WorkspaceError:
                hi = mid
        return lo

    def _solve(self, height: float, roll: float, pitch: float) -> Solution:
        if not all(math.isfinite(v) for v in (height, roll, pitch)):
            raise WorkspaceError(f"pose must be finite, got height={height} roll={roll} pitch={pitch}")
        legs = self.leg_vectors(height, roll, pitch)
        lengths = np.sqrt(np.einsum("ij,ij->i", legs, legs))
        arg = self._cos_arg(lengths)
        bad = np.flatnonzero(np.abs(arg) > 1.0)
        if bad.size:
            leg = LEG_NAMES[bad[0]]
            raise WorkspaceError(
                f"pose height={height * 1000:.2f} mm roll={math.degrees(roll):.2f} deg "
                f"pitch={math.degrees(pitch):.2f} deg is outside the workspace: "
                f"leg {leg} would need length {lengths[bad[0]] * 1000:.2f} mm, the crank and "
                f"rod reach {abs(self.rod - self.crank) * 1000:.0f}-{(self.rod + self.crank) * 1000:.0f} mm")
        angles = math.pi / 2.0 - np.arccos(arg)
        self._check_travel(angles, height, roll, pitch)
        return Solution(legs, lengths, angles, self.angles_to_steps(angles))

    def _check_travel(self, angles: np.ndarray, height: float, roll: float, pitch: float) -> None:
        out = np.flatnonzero((angles < self.min_angle) | (angles > self.max_angle))
        if out.size:
            i = out[0]
            raise WorkspaceError(
                f"pose height={height * 1000:.2f} mm roll={math.degrees(roll):.2f} deg "
                f"pitch={math.degrees(pitch):.2f} deg needs motor {LEG_NAMES[i]} at "
                f"{math.degrees(angles[i]):.2f} deg, outside its travel "
                f"[{math.degrees(self.min_angle):.1f}, {math.degrees(self.max_angle):.1f}] deg")

    def motor_angles(self, height: float, roll: float, pitch: float) -> np.ndarray:
        return self._solve(height, roll, pitch).motor_angles

    def motor_angles_fast(self, height: float, roll: float, pitch: float) -> tuple[float, float, float]:
        """Scalar IK in plain floats (no numpy, no checks): the simulator's inner loop.

        Returns NaN for a leg outside the workspace; callers check.
        """
        ca, sa = math.cos(roll), math.sin(roll)
        cb, sb = math.cos(pitch), math.sin(pitch)
        hz = height + self.height_offset
        s, f = self.crank, self.rod
        out = []
        for (px, py, _), (bx, by, _) in self._joint_pairs:
            nx = px * cb + py * sa * sb - bx
            ny = py * ca - by
            nz = hz - px * sb + py * cb * sa
            length = math.sqrt(nx * nx + ny * ny + nz * nz)
            arg = (length * length + s * s - f * f) / (2.0 * s * length)
            out.append(math.pi / 2.0 - math.acos(arg) if -1.0 <= arg <= 1.0 else math.nan)
        return out[0], out[1], out[2]

    def solve_batch(self, height, roll, pitch) -> dict:
        """Vectorised IK for many poses at once.

        Returns arrays ``leg_lengths`` (N, 3), ``motor_angles`` (N, 3), ``steps``
        (N, 3) and a boolean ``valid`` (N,); invalid rows hold NaN angles and
        step 0, never a silent NaN-derived step.
        """
        height, roll, pitch = np.broadcast_arrays(
            np.asarray(height, float), np.asarray(roll, float), np.asarray(pitch, float))
        shape = height.shape
        h, r, p = height.ravel(), roll.ravel(), pitch.ravel()
        rot = rotation_batch(r, p)  # (N, 3, 3)
        pts = np.einsum("nij,kj->nki", rot, self.platform_joints)
        pts[..., 2] += (h + self.height_offset)[:, None]
        legs = pts - self.base_joints[None]
        lengths = np.sqrt(np.einsum("nki,nki->nk", legs, legs))
        arg = self._cos_arg(lengths)
        ok = np.all(np.abs(arg) <= 1.0, axis=1)
        with np.errstate(invalid="ignore"):
            angles = math.pi / 2.0 - np.arccos(np.where(ok[:, None], arg, np.nan))
            ok &= np.all((angles >= self.min_angle) & (angles <= self.max_angle), axis=1)
        angles[~ok] = np.nan
        steps = np.where(ok[:, None], self.angles_to_steps(np.nan_to_num(angles)), 0)
        return {
            "leg_lengths": lengths.reshape(shape + (3,)),
            "motor_angles": angles.reshape(shape + (3,)),
            "steps": steps.reshape(shape + (3,)),
            "valid": ok.reshape(shape),
        }

    # ---------------------------------------------------------- motor <-> steps
    def angles_to_steps(self, angles: np.ndarray) -> np.ndarray:
        """Motor angles (rad) to step targets, exactly as the sketch rounds them."""
        deg = np.degrees(np.asarray(angles, float))
        origin_deg = math.degrees(self.motor_origin)
        st = self.rig.stepper
        # the sketch's order of operations: (angleOrigin - theta) * angleToStep * gearRatio
        return round_half_away((origin_deg - deg) * (st.microsteps_per_rev / 360.0) * st.gear_ratio).astype(np.int64)

    def steps_to_angles(self, steps: np.ndarray) -> np.ndarray:
        """Step positions to motor angles (rad); the inverse of :meth:`angles_to_steps`."""
        steps = np.asarray(steps, float)
        return self.motor_origin - steps / self.steps_per_rad

    # ---------------------------------------------------------------- forward
    def forward(self, motor_angles, guess: tuple[float, float, float] | None = None,
                tol: float = 1e-13, max_iter: int = 50) -> tuple[float, float, float]:
        """Motor angles (rad) to the pose (height m, roll rad, pitch rad), by Newton's method.

        Starts from ``guess`` (default: the home pose) and iterates on the
        inverse kinematics with a finite-difference Jacobian.
        """
        target = np.asarray(motor_angles, float)
        x = np.array(guess if guess is not None else (self.home_height, 0.0, 0.0), float)
        for _ in range(max_iter):
            f0 = np.array(self.motor_angles_fast(*x)) - target
            if not np.all(np.isfinite(f0)):
                raise WorkspaceError("forward kinematics left the workspace; the motor angles "
                                     "do not correspond to a reachable pose")
            jac = self._jacobian(x)
            dx = np.linalg.solve(jac, -f0)
            # damped step: halve until the trial pose stays inside the workspace
            # and does not increase the residual
            norm0 = float(np.max(np.abs(f0)))
            for _ in range(30):
                trial = np.array(self.motor_angles_fast(*(x + dx))) - target
                if np.all(np.isfinite(trial)) and float(np.max(np.abs(trial))) <= norm0:
                    break
                dx = dx * 0.5
            x = x + dx
            if np.max(np.abs(dx)) < tol:
                break
        residual = np.array(self.motor_angles_fast(*x)) - target
        if not np.all(np.abs(residual) < 1e-10):
            raise WorkspaceError(f"forward kinematics did not converge (residual {np.max(np.abs(residual)):.2e} rad)")
        return float(x[0]), float(x[1]), float(x[2])

    def _jacobian(self, x: np.ndarray, eps: float = 1e-7) -> np.ndarray:
        jac = np.empty((3, 3))
        for j in range(3):
            xp = x.copy()
            xp[j] += eps
            xm = x.copy()
            xm[j] -= eps
            jac[:, j] = (np.array(self.motor_angles_fast(*xp)) - np.array(self.motor_angles_fast(*xm))) / (2 * eps)
        return jac

    def jacobian(self, height: float, roll: float, pitch: float) -> np.ndarray:
        """d(motor angles)/d(height, roll, pitch) at a pose, (3, 3)."""
        return self._jacobian(np.array([height, roll, pitch], float))

    # -------------------------------------------------------------- workspace
    def max_tilt(self, height: float | None = None, direction: float = 0.0) -> float:
        """Largest reachable tilt (rad) at ``height`` along tilt-axis ``direction``.

        ``direction`` is the angle of the tilt vector (roll, pitch) = t (cos d, sin d).
        """
        h = self.home_height if height is None else height
        return self._reachable_scale(h, math.cos(direction), math.sin(direction), math.radians(45.0), 60)


def travel_limits_steps(rig: RigConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) step positions of the motor travel limits (steps fall as the angle rises)."""
    kin = Kinematics(rig)
    a = kin.angles_to_steps(np.full(3, math.radians(rig.stepper.min_angle_deg)))
    b = kin.angles_to_steps(np.full(3, math.radians(rig.stepper.max_angle_deg)))
    return np.minimum(a, b), np.maximum(a, b)


def sketch_inputs_to_tilt(nx: float, ny: float) -> tuple[float, float]:
    """The sketch's ``moveTo(hz, nx, ny)`` inputs to (roll, pitch) in radians.

    ``alpha = ny * 7/(5 g)`` degrees is roll and ``beta = nx * 7/(5 g)`` degrees is pitch.
    """
    coeff = 7.0 / (5.0 * G)
    return math.radians(ny * coeff), math.radians(nx * coeff)
