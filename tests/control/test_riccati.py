"""The run-time discrete LQR (ballplate/control/riccati.py) against python-control's ``dlqr``.

The run path designs its LQR gains without python-control; python-control stays the reference
here. Pinned: the gain, the Riccati solution and the closed-loop poles agree to 1e-9 (relative)
on every design the lqr controllers make on the built-in rigs and on random stabilisable
systems; on the controllers' designs they agree bit for bit with python-control's SciPy path,
which is what keeps every benchmark figure where it was.
"""

import numpy as np
import pytest

control = pytest.importorskip("control")

from ballplate.control import riccati  # noqa: E402
from ballplate.control.registry import make_controller  # noqa: E402
from ballplate.core.config import load_rig  # noqa: E402

REL = 1e-9


def relative_gap(mine, reference) -> float:
    mine, reference = np.asarray(mine), np.asarray(reference)
    assert mine.shape == reference.shape
    return float(np.linalg.norm(mine - reference) / max(np.linalg.norm(reference), 1e-300))


def assert_same_design(mine, reference, rel=REL):
    for name, a, b in zip(("K", "S", "poles"), mine, reference):
        assert relative_gap(a, b) <= rel, (name, relative_gap(a, b))


def controller_designs() -> list[tuple[str, tuple]]:
    """Every (A, B, Q, R) the lqr controllers solve on the built-in rigs, as the controllers pass them."""
    designs = []
    real = riccati.discrete_lqr

    def recording(A, B, Q, R):
        designs.append((label, (A, B, Q, R)))
        return real(A, B, Q, R)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(riccati, "discrete_lqr", recording)
        for rig_name in ("default", "paper"):
            rig = load_rig(rig_name)
            for name, params in (("lqr", {}), ("lqr-rg", {}), ("lqr", {"int_mm_s": 0.0, "delay_s": 0.1}),
                                 ("lqr", {"hold_band_mm": 5.0})):
                label = f"{name} {params} on {rig_name}"
                make_controller(name, rig, rig.control_period, params)
    return designs


DESIGNS = controller_designs()


def test_the_controllers_design_through_it_stiff_and_holding_designs_alike():
    labels = [label for label, _ in DESIGNS]
    assert len(DESIGNS) == 12  # per rig: lqr 1, lqr-rg 2 (stiff + holding), no-integral lqr 1, holding lqr 2
    assert sum("lqr-rg" in label for label in labels) == 4
    assert {args[0].shape[0] for _, args in DESIGNS} >= {5, 6}  # several delay chains and the integral


@pytest.mark.parametrize("label, args", DESIGNS, ids=[label for label, _ in DESIGNS])
def test_the_controllers_designs_equal_python_control_dlqr(label, args):
    assert_same_design(riccati.discrete_lqr(*args), control.dlqr(*args))


@pytest.mark.parametrize("label, args", DESIGNS, ids=[label for label, _ in DESIGNS])
def test_the_controllers_designs_are_bit_for_bit_python_controls_scipy_path(label, args):
    mine = riccati.discrete_lqr(*args)
    reference = control.dlqr(*args, method="scipy")
    for a, b in zip(mine, reference):
        np.testing.assert_array_equal(a, b)


def test_a_controllers_gain_is_the_dlqr_gain_of_its_own_model():
    rig = load_rig("default")
    c = make_controller("lqr-rg", rig, rig.control_period)
    _, (A, B, Q, R) = next((label, args) for label, args in DESIGNS if label.startswith("lqr-rg")
                           and label.endswith("default"))
    np.testing.assert_array_equal(c.A, A)
    K, _, poles = control.dlqr(A, B, Q, R, method="scipy")
    np.testing.assert_array_equal(c.K, np.asarray(K).ravel())
    np.testing.assert_array_equal(c.poles, poles)


def random_stabilisable(rng, n: int, m: int):
    """A random (A, B) with some unstable modes, B generic (controllable almost surely), Q, R > 0."""
    A = rng.normal(size=(n, n)) * rng.uniform(0.3, 1.5) / np.sqrt(n)
    B = rng.normal(size=(n, m))
    M = rng.normal(size=(n, n))
    N = rng.normal(size=(m, m))
    Q = M @ M.T + 1e-3 * np.eye(n)
    R = N @ N.T + 0.1 * np.eye(m)
    return A, B, 0.5 * (Q + Q.T), 0.5 * (R + R.T)


@pytest.mark.parametrize("seed", range(40))
def test_random_stabilisable_systems_equal_python_control_dlqr(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 9))
    m = int(rng.integers(1, min(n, 3) + 1))
    A, B, Q, R = random_stabilisable(rng, n, m)
    mine = riccati.discrete_lqr(A, B, Q, R)
    assert_same_design(mine, control.dlqr(A, B, Q, R))
    K, S, poles = mine
    assert K.shape == (m, n) and S.shape == (n, n)
    assert np.max(np.abs(poles)) < 1.0  # the stabilising solution


def test_unstable_random_systems_are_among_those_checked():
    unstable = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 9))
        m = int(rng.integers(1, min(n, 3) + 1))
        A, *_ = random_stabilisable(rng, n, m)
        unstable += bool(np.max(np.abs(np.linalg.eigvals(A))) > 1.0)
    assert unstable >= 10


def test_an_unreachable_unstable_mode_has_no_stabilising_solution():
    A = np.diag([2.0, 0.5])
    B = np.array([[0.0], [1.0]])
    with pytest.raises(np.linalg.LinAlgError):
        riccati.discrete_lqr(A, B, np.eye(2), np.eye(1))


def test_wrong_shapes_and_asymmetric_weights_are_named():
    A, B = np.eye(2), np.ones((2, 1))
    with pytest.raises(ValueError, match="^B must be 2x1, not 3x1$"):
        riccati.discrete_lqr(A, np.ones((3, 1)), np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match="^A must be 2x2, not 2x3$"):
        riccati.discrete_lqr(np.ones((2, 3)), B, np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match="^Q must be a symmetric matrix$"):
        riccati.discrete_lqr(A, B, np.array([[1.0, 0.5], [0.0, 1.0]]), np.eye(1))
    with pytest.raises(ValueError, match="^R must be 1x1, not 2x2$"):
        riccati.discrete_lqr(A, B, np.eye(2), np.eye(2))


def test_scalar_weights_and_lists_are_accepted_as_matrices():
    K, S, poles = riccati.discrete_lqr([[1.0]], [[1.0]], 1.0, 1.0)
    golden = (1.0 + np.sqrt(5.0)) / 2.0  # s = 1 + s - s^2 / (s + 1)  ->  s^2 = s + 1
    assert S[0, 0] == pytest.approx(golden, rel=1e-12)
    assert K[0, 0] == pytest.approx(golden / (golden + 1.0), rel=1e-12)
    assert poles[0] == pytest.approx(1.0 - K[0, 0], rel=1e-12)
