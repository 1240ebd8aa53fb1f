"""The simulator's fast kinematics against values computed here: the hand IK of
tests/geometry/test_kinematics_exact.py and its finite-difference Jacobian, the exact edges of the legs'
closing (a rig whose lengths are binary fractions, so the law of cosines lands on +-1 exactly),
the 3x3 inverse against numpy, and forward's warm start, damping and stopping rules step by step.

Every FastKinematics is built inside its test (one built at import would hide the constructor's
mutants from the mutation runner)."""

import math

import numpy as np
import pytest
from test_kinematics_exact import (CRANK, HOME_H, OFFSET, POSE, ROD, hand_angles, hand_cos_arg, hand_jacobian,
                                   hand_legs, level_rate)

from ballplate.core.config import from_dict, load_rig
from ballplate.core.errors import WorkspaceError
from ballplate.geometry.fastkin import FastKinematics
from ballplate.geometry.kinematics import Kinematics

pytestmark = pytest.mark.exact

RIG = load_rig()
HOME = (HOME_H, 0.0, 0.0)


@pytest.fixture
def fk():
    return FastKinematics(Kinematics(RIG))


def hand_inside(h, roll, pitch):
    """Every leg closes: the law of cosines' cosine strictly inside (-1, 1)."""
    return all(abs(hand_cos_arg(math.sqrt(sum(c * c for c in leg)))) < 1.0 for leg in hand_legs(h, roll, pitch))


def newton_step(pose, target):
    """One Newton step of the hand IK towards the target angles, from pose."""
    return np.linalg.solve(hand_jacobian(*pose), np.array(target) - np.array(hand_angles(*pose)))


def test_it_keeps_the_kinematics_it_was_built_on():
    kin = Kinematics(RIG)
    fk = FastKinematics(kin)
    assert fk.kin is kin
    assert (fk.s, fk.f, fk.offset) == (CRANK, ROD, OFFSET)


# --------------------------------------------------------------- ik_jac
@pytest.mark.parametrize("pose", [POSE, HOME, (0.03, -0.2, 0.1), (0.05, 0.1, 0.12)])
def test_ik_and_jacobian_are_the_hand_ones(pose, fk):
    angles, jac = fk.ik_jac(*pose)
    assert np.allclose(angles, hand_angles(*pose), rtol=0, atol=1e-13)
    assert len(jac) == 9
    assert np.allclose(np.array(jac).reshape(3, 3), hand_jacobian(*pose), rtol=1e-7, atol=1e-7)


# crank 62.5 mm, rod 125 mm, offset 125 mm: binary fractions of a metre, so at a level plate a leg
# is exactly 187.5 mm (crank + rod, cosine +1) at h = 62.5 mm and 62.5 mm (rod - crank, -1) at -62.5 mm
DYADIC = {"geometry": {"rod_mm": 125.0, "crank_mm": 62.5, "height_offset_mm": 125.0}}


def test_a_leg_exactly_stretched_or_folded_is_outside():
    fk = FastKinematics(Kinematics(from_dict(DYADIC)))
    s, f = 0.0625, 0.125
    for h, length in ((0.0625, s + f), (-0.0625, f - s)):
        assert h + 0.125 == length and abs((length * length + s * s - f * f) / (2 * s * length)) == 1.0
        with pytest.raises(WorkspaceError, match="^simulated plate left the workspace"):
            fk.ik_jac(h, 0.0, 0.0)
    # a hair (2^-54 m) inside either edge the legs close, at nearly +-90 deg
    assert 0.0625 < -0.0625 + 2.0 ** -54 + 0.125 and 0.0625 - 2.0 ** -54 + 0.125 < 0.1875
    up, _ = fk.ik_jac(0.0625 - 2.0 ** -54, 0.0, 0.0)
    down, _ = fk.ik_jac(-0.0625 + 2.0 ** -54, 0.0, 0.0)
    assert all(math.pi / 2 - 1e-6 < a < math.pi / 2 for a in up)
    assert all(-math.pi / 2 < a < -math.pi / 2 + 1e-6 for a in down)


@pytest.mark.parametrize("h", [0.09, -0.05])  # a leg somewhat too long (cosine 1.08), too short (-1.69)
def test_a_leg_too_long_or_too_short_is_refused_by_name(h, fk):
    length = h + OFFSET
    c = hand_cos_arg(length)
    assert 1.0 < abs(c) < 2.0
    with pytest.raises(WorkspaceError) as err:
        fk.ik_jac(h, 0.0, 0.0)
    assert str(err.value) == (f"simulated plate left the workspace: leg length {length * 1000:.2f} mm "
                              "cannot be closed by crank 60 mm and rod 100 mm")


def test_the_message_gives_crank_and_rod_in_whole_mm():
    """A rig whose 600 mm crank and 1000 mm rod would show a wrong scale in their last digit."""
    rig = from_dict({"geometry": {"rod_mm": 1000.0, "crank_mm": 600.0, "height_offset_mm": 800.0}})
    fk = FastKinematics(Kinematics(rig))
    with pytest.raises(WorkspaceError) as err:
        fk.ik_jac(0.9, 0.0, 0.0)  # a level plate 1700 mm above the base joints: past 1600 mm
    assert str(err.value) == ("simulated plate left the workspace: leg length 1700.00 mm "
                              "cannot be closed by crank 600 mm and rod 1000 mm")


# ------------------------------------------------------------- inverse3
@pytest.mark.parametrize("m", [[[2.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 4.0]],
                               [[4.0, -2.0, 1.0], [3.0, 6.0, -4.0], [2.0, 1.0, 8.0]],
                               [[0.5, 7.0, -3.0], [-1.5, 0.25, 2.0], [6.0, -2.0, 0.75]]])
def test_inverse3_is_the_inverse(m):
    inv = FastKinematics.inverse3(tuple(np.ravel(m)))
    assert np.allclose(np.reshape(inv, (3, 3)), np.linalg.inv(m), rtol=1e-14, atol=1e-15)


def test_inverse3_of_the_identity_and_of_singular_matrices():
    eye = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    assert FastKinematics.inverse3(eye) == eye
    for m in ((1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 1.0, 0.0, 1.0),  # two rows parallel: det exactly 0
              (1.0, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0, 1.0),
              (1.0, 0.0, 0.0, 0.0, math.inf, 0.0, 0.0, 0.0, 1.0)):
        with pytest.raises(WorkspaceError) as err:
            FastKinematics.inverse3(m)
        assert str(err.value) == "simulated plate at a singular pose of the mechanism"


# -------------------------------------------------------------- forward
def test_warm_start_predicts_with_the_given_inverse_then_corrects(fk):
    """tol = inf: the first Newton step counts as converged, so one correction is returned."""
    guess = POSE
    pose = (POSE[0] + 0.002, POSE[1] - 0.03, POSE[2] + 0.02)
    target = hand_angles(*pose)
    guess_angles = hand_angles(*guess)
    inv = np.linalg.inv(hand_jacobian(*guess))
    q, _ = fk.forward(target, guess, guess_angles, tuple(inv.ravel()), tol=math.inf, max_iter=1)
    predicted = np.array(guess) + inv @ (np.array(target) - np.array(guess_angles))
    assert np.allclose(q, predicted + newton_step(predicted, target), rtol=0, atol=1e-12)
    assert np.allclose(q, pose, rtol=0, atol=1e-5)  # and that is nearly the pose already


def test_warm_start_needs_both_the_angles_and_the_inverse(fk):
    guess = POSE
    target = hand_angles(POSE[0] + 0.002, POSE[1] - 0.03, POSE[2] + 0.02)
    cold = np.array(guess) + newton_step(guess, target)
    inv = tuple(np.linalg.inv(hand_jacobian(*guess)).ravel())
    for angles, inverse in ((hand_angles(*guess), None), (None, inv), (None, None)):
        q, _ = fk.forward(target, guess, angles, inverse, tol=math.inf, max_iter=1)
        assert np.allclose(q, cold, rtol=0, atol=1e-10)  # a 0.03 rad step: the hand Jacobian's 1e-9


def test_a_prediction_out_of_the_workspace_starts_from_the_guess(fk):
    guess = POSE
    target = hand_angles(POSE[0] + 0.002, POSE[1] - 0.03, POSE[2] + 0.02)
    wrong_angles = [a - 2.0 for a in target]  # as if the plate had come 2 rad away on every motor
    inv = np.linalg.inv(hand_jacobian(*guess))
    predicted = np.array(guess) + inv @ (np.array(target) - np.array(wrong_angles))
    assert not hand_inside(*predicted)
    q, _ = fk.forward(target, guess, wrong_angles, tuple(inv.ravel()), tol=math.inf, max_iter=1)
    assert np.allclose(q, np.array(guess) + newton_step(guess, target), rtol=0, atol=1e-10)


@pytest.mark.parametrize("axis,size", [(0, 0.3), (1, 1.6), (2, -1.6)])
def test_a_step_out_of_the_workspace_is_halved_until_inside(axis, size, fk):
    """A target one linear step of `size` along one axis away from home: the step is halved until
    the pose is inside, then taken (tol = inf: returned after that one step)."""
    step = np.zeros(3)
    step[axis] = size
    target = np.array(hand_angles(*HOME)) + hand_jacobian(*HOME) @ step
    k = next(k for k in range(40) if hand_inside(*(np.array(HOME) + step / 2 ** k)))
    assert k >= 1  # the full step leaves the workspace
    q, _ = fk.forward(list(target), HOME, tol=math.inf, max_iter=1)
    assert np.allclose(q, np.array(HOME) + step / 2 ** k, rtol=0, atol=1e-6)


@pytest.mark.parametrize("halvings", [39, 40])
def test_forty_halvings_at_most(halvings, fk):
    """A target one (huge) linear height step away: 0.033 m after `halvings` halvings is inside
    (0.066 m is not). 39 fit in the 40 trials; 40 do not: the plate left the workspace."""
    rise = 0.033 * 2.0 ** halvings
    assert not hand_inside(HOME_H + 2 * 0.033, 0.0, 0.0) and hand_inside(HOME_H + 0.033, 0.0, 0.0)
    target = [hand_angles(*HOME)[0] + level_rate() * rise] * 3
    with pytest.raises(WorkspaceError) as err:
        fk.forward(target, HOME, max_iter=1)
    assert str(err.value) == {39: "simulated forward kinematics did not converge",
                              40: "simulated forward kinematics left the workspace"}[halvings]


def test_a_step_must_be_shorter_than_tol(fk):
    """At the exact solution the step is 0: tol = 0 never converges (the cap is reached)."""
    target, _ = fk.ik_jac(*POSE)
    with pytest.raises(WorkspaceError) as err:
        fk.forward(target, POSE, tol=0.0)
    assert str(err.value) == "simulated forward kinematics did not converge"
    q, _ = fk.forward(target, POSE, tol=1e-300)
    assert q == POSE
    with pytest.raises(WorkspaceError, match="did not converge"):
        fk.forward(target, POSE, max_iter=0)


def test_the_default_cap_is_fifty_iterations(fk):
    calls = []
    ik_jac = fk.ik_jac

    def counted(*q):
        calls.append(q)
        return ik_jac(*q)

    fk.ik_jac = counted
    target, _ = ik_jac(*POSE)
    with pytest.raises(WorkspaceError, match="did not converge"):
        fk.forward(target, POSE, tol=0.0)
    assert len(calls) == 1 + 50  # the start, then one per iteration (every trial inside)


def test_round_trip_returns_the_inverse_jacobian_at_the_pose(fk):
    pose = (0.045, -0.12, 0.09)
    q, inv = fk.forward(hand_angles(*pose), HOME)
    assert np.allclose(q, pose, rtol=0, atol=1e-12)
    assert np.allclose(np.reshape(inv, (3, 3)) @ hand_jacobian(*pose), np.eye(3), rtol=0, atol=1e-6)
