"""The closed-form image of a sphere and the Pixy2 block of it, shared by the height tests of geometry,
vision and sim.

The image of a sphere is the conic of its tangent cone: with C its centre in the camera frame
and r its radius, the rays x with (x . C)^2 = |x|^2 (|C|^2 - r^2). Here that conic is built as a 3x3
matrix and its centre and bounding box read off its inverse (the dual conic) -- none of the ellipse
formulas the code inverts.
"""

import math

import numpy as np

from ballplate.geometry.camera import PinholeCamera


def sphere_image(cam: PinholeCamera, centre_b: np.ndarray, r: float):
    """(u, v, width, height) px of a sphere's image: its ellipse's centre and bounding box."""
    C = (centre_b - cam.c_b) @ cam.R_bc
    M = np.outer(C, C) - (C @ C - r * r) * np.eye(3)  # x^T M x = 0 on the rim, > 0 inside
    A, b, c = M[:2, :2], M[:2, 2], M[2, 2]
    x0 = -np.linalg.solve(A, b)
    k = b @ np.linalg.solve(A, b) - c  # (x - x0)^T A (x - x0) = k on the rim
    Ainv = np.linalg.inv(A / k)  # positive definite: the ellipse's shape
    hx, hy = math.sqrt(Ainv[0, 0]), math.sqrt(Ainv[1, 1])
    K = cam.K
    return (K[0, 0] * x0[0] + K[0, 2], K[1, 1] * x0[1] + K[1, 2], 2 * K[0, 0] * hx, 2 * K[1, 1] * hy)


def pixy_box(u: float, v: float, w: float, h: float):
    """A Pixy2 block of the ellipse: centre rounded, box the whole pixels its ends touch."""
    rnd = lambda a: math.floor(a + 0.5)  # noqa: E731
    return (rnd(u), rnd(v), rnd(u + w / 2) - rnd(u - w / 2) + 1, rnd(v + h / 2) - rnd(v - h / 2) + 1)
