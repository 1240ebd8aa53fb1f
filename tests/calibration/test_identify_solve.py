"""``identify``'s fast paths equal the slow ones they replace: the block solve against the whole stacked
least-squares system (random block systems and a real recording's), the vectorised stepper replay against
the simulator's own stepper motors, stepped one target at a time."""

import numpy as np
import pytest

from ballplate.api import BalanceOptions, balance
from ballplate.calibration.rig_file import load_rig
from ballplate.calibration.identification import (
    Recording,
    _BlockFit,
    _design,
    _level_steps,
    _regressors,
    _replay_at,
    _replay_plan,
    _usable_windows,
    drive_plate_tilt,
    eliminate_blocks,
    read_recording,
)
from ballplate.geometry.kinematics import Kinematics
from ballplate.sim.plant import Plant
from ballplate.sim.steppers import StepperAxis

REL = 1e-9


def dense_block_system(local_blocks, shared, rhs):
    """The whole system: each block's own unknowns in columns of their own, the shared ones last."""
    n, p = sum(len(b) for b in local_blocks), local_blocks[0].shape[1]
    A = np.zeros((n, p * len(local_blocks) + shared.shape[1]))
    row = 0
    for k, block in enumerate(local_blocks):
        A[row:row + len(block), p * k:p * (k + 1)] = block
        row += len(block)
    A[:, p * len(local_blocks):] = shared
    return A, rhs


@pytest.mark.parametrize("seed,p", [(0, 1), (1, 2), (2, 2), (3, 3)])
def test_eliminating_each_blocks_own_unknowns_gives_the_whole_systems_solution(seed, p):
    rng = np.random.default_rng(seed)
    lengths = rng.integers(p + 2, 60, rng.integers(3, 25))
    blocks = [rng.normal(size=(n, p)) * rng.uniform(0.1, 10.0, p) for n in lengths]
    n = int(lengths.sum())
    shared = rng.normal(size=(n, 5)) * np.array([1e-2, 1.0, 3.0, 0.1, 1e-3])
    truth = rng.normal(size=p * len(blocks) + 5)
    A, _ = dense_block_system(blocks, shared, np.zeros(n))
    rhs = A @ truth + 0.01 * rng.normal(size=n)
    whole, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    r_whole = A @ whole - rhs
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    S, b = eliminate_blocks(np.vstack(blocks), shared, rhs, starts)
    mine, *_ = np.linalg.lstsq(S, b, rcond=None)
    r = S @ mine - b
    assert mine == pytest.approx(whole[-5:], rel=REL, abs=1e-12)
    assert r @ r == pytest.approx(r_whole @ r_whole, rel=REL)
    # a block's own columns are gone from what is left: the projected rows are orthogonal to them
    for k, block in enumerate(blocks):
        rows = slice(starts[k], starts[k] + lengths[k])
        assert np.abs(block.T @ np.column_stack([S[rows], b[rows]])).max() < 1e-10 * np.abs(shared).max()


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("solve") / "rec"
    plant = Plant(roll_offset_deg=0.2, pitch_offset_deg=-0.1, latency_frames=1.2, transport_delay_ms=5.0,
                  max_accel_steps_s2=20000.0, name="solve")
    balance(BalanceOptions(trajectory="wobble:60:5:4:0.7", duration_s=12.0, record=str(path), plant=plant, seed=7))
    return read_recording(path)


def test_the_block_fit_equals_the_whole_stacked_system_on_a_real_recording(recording):
    windows, _ = _usable_windows(recording)
    parts = _regressors(recording, *drive_plate_tilt(recording))
    fit = _BlockFit(parts, windows)
    rng = np.random.default_rng(4)
    picks = [np.arange(len(windows)), rng.integers(0, len(windows), len(windows))]  # all, and a bootstrap draw
    for pick in picks:
        for tau in (0.0, 0.0173, 0.045):
            A, b = _design(tau, *parts, [windows[i] for i in pick])
            whole, *_ = np.linalg.lstsq(A, b, rcond=None)
            r = A @ whole - b
            shared, residual = fit.fit(tau, pick)
            assert shared == pytest.approx(whole[-5:], rel=REL)
            assert residual == pytest.approx(float(r @ r), rel=REL)


def stepped_one_target_at_a_time(rec, times, home, accel, delay):
    """The replay as the simulator's motors make it: each target handed over when its time comes."""
    axes = [StepperAxis(s, rec.rig.stepper.max_speed_steps_s, accel) for s in home]
    order = np.argsort(rec.t_cmd, kind="stable")
    t_cmd, targets = rec.t_cmd[order] + delay, rec.steps[order]
    out = np.empty((times.size, 3))
    k = 0
    for i, t in enumerate(times):
        while k < len(t_cmd) and t_cmd[k] <= t:
            for axis, target in zip(axes, targets[k]):
                axis.retarget(t_cmd[k], int(target))
            k += 1
        out[i] = [a.state_at(t)[0] for a in axes]
    return out


def test_the_vectorised_replay_is_the_simulators_steppers_exactly(recording):
    home = _level_steps(Kinematics(recording.rig))
    times = np.arange(recording.t_cmd[0] - 0.1, recording.t_cmd[0] + 6.0, 0.002)
    for accel, delay in ((30000.0, 0.0), (9000.0, 0.0135)):
        expected = stepped_one_target_at_a_time(recording, times, home, accel, delay)
        assert np.array_equal(_replay_at(recording, times, home, accel, delay), expected)
        # a later delivery is the same motion later: what the drive fit evaluates instead of replaying again
        order = np.argsort(recording.t_cmd, kind="stable")
        plan = _replay_plan(recording.t_cmd[order], recording.steps[order], home,
                            recording.rig.stepper.max_speed_steps_s, accel)
        assert np.abs(plan.positions(times - delay) - expected).max() < 1e-6


def test_one_move_from_rest_is_the_trapezoid_in_closed_form():
    rig = load_rig("default")
    vmax, amax = rig.stepper.max_speed_steps_s, 12000.0
    home = _level_steps(Kinematics(rig))
    distance = 4000
    target = np.array([[home[0] + distance, home[1], home[2]]])
    rec = Recording(np.zeros(1), np.zeros((1, 2)), np.array([0.5]), target, rig)
    t_acc = vmax / amax
    t_cruise = (distance - vmax * t_acc) / vmax
    assert t_cruise > 0  # the move reaches the speed limit
    t = 0.5 + np.array([-0.1, 0.5 * t_acc, t_acc + 0.5 * t_cruise, 2 * t_acc + t_cruise - 0.01, 2 * t_acc + t_cruise + 1])
    x = _replay_at(rec, t, home, amax)[:, 0] - home[0]
    dec = 0.01
    expected = [0.0, 0.5 * amax * (0.5 * t_acc) ** 2, 0.5 * vmax * t_acc + vmax * 0.5 * t_cruise,
                distance - 0.5 * amax * dec ** 2, distance]
    assert x == pytest.approx(expected, abs=1e-6)
    assert np.array_equal(_replay_at(rec, t, home, amax)[:, 1:], np.tile(home[1:], (t.size, 1)))


def test_a_latency_is_the_closer_guess_while_its_two_sigmas_lie_inside_the_files_bound():
    """An unidentified file's latency may be off by 0.84 frames (camera 1.0-1.6 frames plus 2-9 ms of
    transport at 60 fps, against its 1.3): a fit is closer while 2 sigma < 0.84, i.e. sigma < 0.42."""
    from ballplate.calibration.identification import Estimate, better_than_unidentified

    worst_off = max(1.6 + 9.0 * 60.0 / 1000.0 - 1.3, 1.3 - (1.0 + 2.0 * 60.0 / 1000.0))
    assert worst_off == pytest.approx(0.84)
    assert better_than_unidentified(Estimate(1.7, 0.41, False), fitted=True)
    assert not better_than_unidentified(Estimate(1.7, 0.43, False), fitted=True)
    assert not better_than_unidentified(Estimate(1.7, 0.05, False), fitted=False)  # no real minimum
    assert not better_than_unidentified(Estimate(float("nan"), float("nan"), False), fitted=True)
