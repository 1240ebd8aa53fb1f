"""The design cache: a hit is the very array the solver gave (values and memory layout), and a warm
cache spares a run the SciPy import; an unusable cache is no error."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from ballplate.control import riccati

A = np.array([[1.0, 1 / 60], [0.0, 1.0]])
B = np.array([[0.5 / 3600], [1 / 60]])
Q, R = np.diag([400.0, 1.0]), np.array([[2.0]])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(riccati.CACHE_ENV, str(tmp_path / "cache"))
    return tmp_path / "cache" / "lqr"


def test_a_hit_is_the_solvers_own_array(cache, monkeypatch):
    first = riccati.discrete_lqr(A, B, Q, R)
    assert len(list(cache.glob("*.npz"))) == 1
    monkeypatch.setattr(riccati, "_solve", lambda *a: pytest.fail("solved again on a hit"))
    second = riccati.discrete_lqr(A, B, Q, R)
    for x, y in zip(first, second):
        assert x.dtype == y.dtype and x.strides == y.strides and x.tobytes() == y.tobytes()
    # and it is the Riccati solution: S = A'SA - A'SB (B'SB + R)^-1 B'SA + Q
    K, S, _ = second
    assert np.allclose(A.T @ S @ A - A.T @ S @ B @ np.linalg.solve(B.T @ S @ B + R, B.T @ S @ A) + Q, S)
    assert np.allclose(K, np.linalg.solve(B.T @ S @ B + R, B.T @ S @ A))


def test_other_weights_are_another_key(cache):
    riccati.discrete_lqr(A, B, Q, R)
    K2, _, _ = riccati.discrete_lqr(A, B, Q, 2 * R)
    assert len(list(cache.glob("*.npz"))) == 2
    assert not np.allclose(K2, riccati.discrete_lqr(A, B, Q, R)[0])


def test_off_keeps_nothing_and_a_broken_file_is_solved_again(tmp_path, monkeypatch, cache):
    riccati.discrete_lqr(A, B, Q, R)
    (path,) = cache.glob("*.npz")
    path.write_bytes(b"not a zip")
    K, _, _ = riccati.discrete_lqr(A, B, Q, R)
    assert np.isfinite(K).all()
    monkeypatch.setenv(riccati.CACHE_ENV, "off")
    assert riccati.cache_dir() is None
    riccati.discrete_lqr(A, B, 3 * Q, R)
    assert len(list(cache.glob("*.npz"))) == 1


def test_a_warm_cache_spares_a_run_the_scipy_import(tmp_path):
    probe = ("import contextlib, io, json, sys\nfrom ballplate.cli import main\n"
             "with contextlib.redirect_stdout(io.StringIO()):\n    main(['balance', '--sim', '--duration', '0.1'])\n"
             "print(json.dumps(sorted(sys.modules)))\n")
    env = {**__import__("os").environ, riccati.CACHE_ENV: str(tmp_path / "c")}
    runs = [subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=300)
            for _ in range(2)]
    cold, warm = (set(json.loads(r.stdout.splitlines()[-1])) for r in runs)
    assert "scipy.linalg" in cold and "scipy.linalg" not in warm
