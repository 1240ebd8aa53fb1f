"""The run-time discrete LQR: a gain from SciPy's discrete Riccati solver.

Why not python-control's ``dlqr``: importing python-control (and the
matplotlib and the rest of SciPy it brings) costs several times the whole
start-up of a run, and a run needs only this one solve. python-control stays
for the offline design report (``ballplate design``).

The arithmetic is the one python-control 0.10 does without slycot: the
Riccati solution from ``scipy.linalg.solve_discrete_are`` with an explicit zero
cross-weight matrix (so SciPy forms the same generalised pencil), the gain
``(B'XB + R)^-1 (B'XA + N')`` and the closed-loop poles from ``scipy.linalg``'s
``solve`` and ``eigvals``. Same operations in the same order give the same
floating-point numbers, so a controller's gains do not move.

Importing ``scipy.linalg`` is most of a live run's start-up, and a rig's design is the same
run after run: each solve is kept in a cache (``$BALLPLATE_CACHE_DIR``, default
``~/.cache/ballplate``; ``off`` keeps none), keyed by the exact bytes of A, B, Q and R and by
the numpy and SciPy that solved it, so what a hit returns is the very array the solver gave.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

import numpy as np

CACHE_ENV = "BALLPLATE_CACHE_DIR"


def _checked(name: str, M: np.ndarray, rows: int, cols: int, symmetric: bool = False) -> None:
    """Raise a ValueError naming the matrix when its shape is wrong or it is not symmetric."""
    if M.shape != (rows, cols):
        raise ValueError(f"{name} must be {rows}x{cols}, not {M.shape[0]}x{M.shape[1]}")
    if symmetric and not np.all(M - M.T < np.finfo(float).eps):
        raise ValueError(f"{name} must be a symmetric matrix")


def discrete_lqr(A, B, Q, R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gain of the state feedback u = -K x minimising sum(x'Q x + u'R u) on x+ = A x + B u.

    Parameters
    ----------
    A, B : array_like
        Discrete dynamics (n x n) and input matrix (n x m).
    Q, R : array_like
        Symmetric state (n x n) and input (m x m) weights.

    Returns
    -------
    K : ndarray
        The gain, m x n.
    S : ndarray
        The stabilising solution of the discrete algebraic Riccati equation, n x n.
    poles : ndarray
        Eigenvalues of the closed loop A - B K (complex).

    Raises
    ------
    ValueError
        A matrix of the wrong shape or an asymmetric weight.
    numpy.linalg.LinAlgError
        No stabilising solution (an unstabilisable pair, or R not positive definite).
    """
    A = np.array(A, ndmin=2, dtype=float)
    B = np.array(B, ndmin=2, dtype=float)
    Q = np.array(Q, ndmin=2, dtype=float)
    R = np.array(R, ndmin=2, dtype=float)
    n, m = A.shape[0], B.shape[1]
    _checked("A", A, n, n)
    _checked("B", B, n, m)
    _checked("Q", Q, n, n, symmetric=True)
    _checked("R", R, m, m, symmetric=True)
    key = _key(A, B, Q, R)
    cached = _load(key)
    if cached is not None:
        return cached
    K, S, poles = _solve(A, B, Q, R)
    _store(key, K, S, poles)
    return K, S, poles


def _solve(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray):
    from scipy.linalg import eigvals, solve, solve_discrete_are

    n, m = A.shape[0], B.shape[1]
    cross = np.zeros((n, m))  # python-control's default cross weight, passed explicitly: the same pencil
    S = solve_discrete_are(A, B, Q, R, e=None, s=cross)
    K = solve(B.T @ S @ B + R, B.T @ S @ A + cross.T)
    poles = eigvals(A - B @ K)
    return K, S, poles


def cache_dir() -> Path | None:
    """Where solved designs are kept (None: ``$BALLPLATE_CACHE_DIR`` is ``off``)."""
    root = os.environ.get(CACHE_ENV)
    if root == "off":
        return None
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "ballplate")
    return Path(root) / "lqr"


def _solver_stamp() -> bytes:
    """The numpy and SciPy that solve (SciPy's version file read, not SciPy imported)."""
    spec = importlib.util.find_spec("scipy")
    version = b"?"
    if spec is not None and spec.origin:
        try:
            version = (Path(spec.origin).parent / "version.py").read_bytes()
        except OSError:
            version = spec.origin.encode()
    return np.__version__.encode() + b"|" + version


def _key(*arrays: np.ndarray) -> str:
    h = hashlib.sha256(_solver_stamp())
    for M in arrays:
        h.update(repr(M.shape).encode())
        h.update(np.ascontiguousarray(M, dtype=float).tobytes())
    return h.hexdigest()


def _load(key: str):
    folder = cache_dir()
    if folder is None:
        return None
    try:
        with np.load(folder / f"{key}.npz", allow_pickle=False) as f:
            return f["K"], f["S"], f["poles"]
    except (OSError, KeyError, ValueError):  # none yet, or unreadable: solve it again
        return None


def _store(key: str, K: np.ndarray, S: np.ndarray, poles: np.ndarray) -> None:
    """Keep a solve for next time; a cache that cannot be written is no error (the solve stands)."""
    folder = cache_dir()
    if folder is None:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{key}.{os.getpid()}.npz"
        np.savez(tmp, K=K, S=S, poles=poles)
        os.replace(tmp, folder / f"{key}.npz")
    except OSError:
        pass
