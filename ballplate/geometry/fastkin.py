"""Forward kinematics for the simulator's inner loop, in plain floats.

:meth:`ballplate.geometry.kinematics.Kinematics.forward` is a general numpy Newton
solver with a finite-difference Jacobian: right for a one-off, far too slow
at hundreds of calls per simulated second. Here the inverse kinematics and
its analytic Jacobian are evaluated together for the three legs, and the
forward solve is warm-started from the previous pose: a predictor step with
the previous Jacobian, then Newton corrections until the step is below
1e-6 rad (so the error left is about 1e-12), usually one. The same Jacobian turns motor rates into pose rates.
"""

from __future__ import annotations

import math

from ballplate.core.errors import WorkspaceError
from ballplate.geometry.kinematics import LEG_ANGLES, Kinematics


class FastKinematics:
    """Scalar IK + Jacobian and a warm-started FK for one rig."""

    def __init__(self, kin: Kinematics):
        self.kin = kin
        self.offset = kin.height_offset
        self.s = kin.crank
        self.f = kin.rod
        self.legs = tuple(
            (kin.platform_radius * math.cos(a), kin.platform_radius * math.sin(a),
             kin.base_radius * math.cos(a), kin.base_radius * math.sin(a))
            for a in LEG_ANGLES)

    def ik_jac(self, h: float, roll: float, pitch: float):
        """Motor angles (3,) and d(angles)/d(h, roll, pitch) as 9 floats row-major.

        Raises WorkspaceError when a leg cannot be closed by crank and rod.
        """
        ca, sa = math.cos(roll), math.sin(roll)
        cb, sb = math.cos(pitch), math.sin(pitch)
        hz = h + self.offset
        s2 = 2.0 * self.s
        k2 = self.s * self.s - self.f * self.f
        sasb, sacb, casb, cacb = sa * sb, sa * cb, ca * sb, ca * cb
        sqrt, asin = math.sqrt, math.asin
        out = []
        jac = []
        for px, py, bx, by in self.legs:
            lx = px * cb + py * sasb - bx
            ly = py * ca - by
            lz = hz - px * sb + py * sacb
            l2 = lx * lx + ly * ly + lz * lz
            length = sqrt(l2)
            c = (l2 + k2) / (s2 * length)
            if not -1.0 < c < 1.0:
                raise WorkspaceError(
                    f"simulated plate left the workspace: leg length {length * 1000:.2f} mm "
                    f"cannot be closed by crank {self.s * 1000:.0f} mm and rod "
                    f"{self.f * 1000:.0f} mm")
            out.append(asin(c))
            # d theta/dc * dc/dL / L, times l . dl/dq
            g = (l2 - k2) / (s2 * l2 * length * sqrt(1.0 - c * c))
            jac += (g * lz,
                    g * py * (casb * lx - sa * ly + cacb * lz),
                    g * ((py * sacb - px * sb) * lx - (px * cb + py * sasb) * lz))
        return out, jac

    @staticmethod
    def inverse3(m):
        """Inverse of a 3x3 matrix given as 9 floats row-major."""
        a, b, c, d, e, f, g, h, i = m
        co0 = e * i - f * h
        co1 = f * g - d * i
        co2 = d * h - e * g
        det = a * co0 + b * co1 + c * co2
        if det == 0.0 or not math.isfinite(det):
            raise WorkspaceError("simulated plate at a singular pose of the mechanism")
        r = 1.0 / det
        return (co0 * r, (c * h - b * i) * r, (b * f - c * e) * r,
                co1 * r, (a * i - c * g) * r, (c * d - a * f) * r,
                co2 * r, (b * g - a * h) * r, (a * e - b * d) * r)

    def forward(self, angles, guess, guess_angles=None, guess_inv=None,
                tol: float = 1e-6, max_iter: int = 50):
        """Pose (h, roll, pitch) for motor angles, and the inverse Jacobian there.

        ``guess`` is a nearby pose; with ``guess_angles`` (its motor angles) and
        ``guess_inv`` (its inverse Jacobian) the first step needs no IK call.
        """
        t0, t1, t2 = angles
        q0, q1, q2 = guess
        if guess_inv is not None and guess_angles is not None:
            m = guess_inv
            d0, d1, d2 = t0 - guess_angles[0], t1 - guess_angles[1], t2 - guess_angles[2]
            q0 += m[0] * d0 + m[1] * d1 + m[2] * d2
            q1 += m[3] * d0 + m[4] * d1 + m[5] * d2
            q2 += m[6] * d0 + m[7] * d1 + m[8] * d2
        ik_jac, inverse3 = self.ik_jac, self.inverse3
        try:
            th, jac = ik_jac(q0, q1, q2)
        except WorkspaceError:
            # the predicted first step left the workspace: start from the guess itself
            q0, q1, q2 = guess
            th, jac = ik_jac(q0, q1, q2)
        for _ in range(max_iter):
            m = inverse3(jac)
            d0, d1, d2 = t0 - th[0], t1 - th[1], t2 - th[2]
            s0 = m[0] * d0 + m[1] * d1 + m[2] * d2
            s1 = m[3] * d0 + m[4] * d1 + m[5] * d2
            s2 = m[6] * d0 + m[7] * d1 + m[8] * d2
            converged = abs(s0) + abs(s1) + abs(s2) < tol  # judged on the full Newton step
            # damped step: halve it while the trial pose leaves the workspace
            # (a long step near a fully stretched leg)
            for _ in range(40):
                try:
                    th_new, jac_new = ik_jac(q0 + s0, q1 + s1, q2 + s2)
                    break
                except WorkspaceError:
                    s0, s1, s2 = s0 * 0.5, s1 * 0.5, s2 * 0.5
            else:
                raise WorkspaceError("simulated forward kinematics left the workspace")
            q0, q1, q2 = q0 + s0, q1 + s1, q2 + s2
            th, jac = th_new, jac_new
            if converged:
                # quadratic convergence: the error left is about tol^2; the inverse
                # Jacobian handed back is the one at the returned pose
                return (q0, q1, q2), inverse3(jac)
        raise WorkspaceError("simulated forward kinematics did not converge")

    @staticmethod
    def rates(inv, rates):
        """Pose rates (dh, droll, dpitch) from motor angle rates through the inverse Jacobian."""
        r0, r1, r2 = rates
        m = inv
        return (m[0] * r0 + m[1] * r1 + m[2] * r2,
                m[3] * r0 + m[4] * r1 + m[5] * r2,
                m[6] * r0 + m[7] * r1 + m[8] * r2)
