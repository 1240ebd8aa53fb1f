"""The oracle's ``--beliefs`` rows against closed-form hops: a state that is the truth predicts
each impact where it happens; a state whose speeds are low predicts it off by the ballistic amount."""

import importlib.util
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from ballplate.core.config import G
from ballplate.core.types import BallState
from ballplate.sim.flight import Impact

ROOT = Path(__file__).resolve().parents[2]
SPEC = importlib.util.spec_from_file_location("bench_bounce_oracle", ROOT / "benchmarks" / "bench_bounce_oracle.py")
oracle = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(oracle)

U = 0.7  # every hop leaves the (still) plate at 0.7 m/s
HOP = 2.0 * U / G
IMPACTS = [HOP * k for k in range(4)]  # the first is the drop's


def ball(t: float) -> tuple[float, float]:
    """(height, rate) of the ball over a still plate at ``t``: the same hop again and again."""
    d = t - HOP * math.floor(t / HOP)
    return U * d - 0.5 * G * d * d, U - G * d


def fixture(speed_scale: float = 1.0):
    sim = SimpleNamespace(impacts=[Impact(t, 0.0, 0.0, U, U, False) for t in IMPACTS])
    trace = [(k * oracle.SAMPLE_S, 0.0, 0.0, *ball(k * oracle.SAMPLE_S))
             for k in range(int((IMPACTS[-1] + 0.05) / oracle.SAMPLE_S))]
    frames = [k / 60.0 for k in range(int((IMPACTS[-1] + 0.05) * 60.0))]
    states = []
    for t in frames:
        z, vz = ball(t)
        states.append((t, BallState(0.0, 0.0, z=z, vz=vz * speed_scale, mode="flight")))
    return sim, trace, states


def test_a_state_that_is_the_truth_predicts_each_impact_where_it_happens():
    rows = oracle.belief_rows(*fixture(), lead=0.045)
    assert len(rows) == len(IMPACTS) - 1
    for r in rows:
        assert r["late"] == pytest.approx(0.0, abs=1e-6)
        assert r["v_in"] == pytest.approx(U, abs=1e-6)
        # the truth is sampled to the nearest SAMPLE_S: the rate within half a sample's fall
        assert r["rebound"] == pytest.approx(r["rebound_true_then"], abs=0.5 * G * oracle.SAMPLE_S + 1e-9)
        # the frames sample the hop: their highest is at most the apex, within a frame's fall of it
        assert U * U / (2.0 * G) - 0.5 * G * (1 / 60.0) ** 2 <= r["apex"] <= r["true_apex"] + 1e-9
        assert r["true_apex"] == pytest.approx(U * U / (2.0 * G), abs=1e-6)


def test_a_state_with_low_speeds_predicts_the_impact_off_by_the_ballistic_amount():
    sim, trace, states = fixture(speed_scale=0.9)
    rows = oracle.belief_rows(sim, trace, states, lead=0.045)
    for r, t_imp in zip(rows, IMPACTS[1:]):
        t, s = [(t, s) for t, s in states if t <= t_imp - 0.045][-1]
        z, vz = ball(t)
        fall = (0.9 * vz + math.sqrt((0.9 * vz) ** 2 + 2.0 * G * z)) / G
        assert r["late"] == pytest.approx(t + fall - t_imp, abs=1e-9)
        # from the same height a slower rise lands sooner, a slower fall later
        assert (r["late"] < 0.0) == (vz > 0.0)
        assert r["v_in"] == pytest.approx(math.sqrt((0.9 * vz) ** 2 + 2.0 * G * z), abs=1e-9)


def test_the_commanded_plate_is_the_heave_last_sent_held_with_its_last_slope():
    home = 0.1
    sent = [(k / 60.0, home + 0.001 * k) for k in range(1, 6)]  # rising 1 mm a frame: 60 mm/s
    got = oracle.commanded_plate(home, sent, [0.0, 1.5 / 60.0, 2.0 / 60.0, 10.0])
    assert got[0] == (0.0, 0.0)  # nothing sent yet: home, still
    assert got[1][0] == pytest.approx(0.001) and got[1][1] == 0.0  # one command: no slope yet
    assert got[2][0] == pytest.approx(0.002) and got[2][1] == pytest.approx(0.06)  # sent at 2/60 exactly
    assert got[3][0] == pytest.approx(0.005) and got[3][1] == pytest.approx(0.06)


def test_flight_errors_are_each_state_less_the_truth_at_its_time():
    sim, trace, states = fixture()
    shifted = [(t, BallState(0.0, 0.0, z=s.z + 0.002, vz=s.vz - 0.05, mode=s.mode)) for t, s in states]
    errors = oracle.flight_errors(trace, shifted)
    assert errors  # the ball is in the air between impacts
    for dz, dv in errors:
        # the truth sampled to the nearest SAMPLE_S: within half a sample's motion of the offsets
        assert dz == pytest.approx(0.002, abs=0.5 * U * oracle.SAMPLE_S + 1e-9)
        assert dv == pytest.approx(-0.05, abs=0.5 * G * oracle.SAMPLE_S + 1e-9)
    rolling = [(t, BallState(0.0, 0.0, z=0.0, vz=0.0, mode="rolling")) for t, _ in states]
    assert oracle.flight_errors(trace, rolling) == []


def _true_heights_over_a_still_plate(samples, plate, ball, sigma, seed):
    """``bench_bounce_oracle``'s TrueHeights on the bounce rig, its truth a plate ``plate`` m over home
    and the ball ``ball`` m over that, still for ``samples`` samples; and the rig's home height."""
    from ballplate.control.estimator import KalmanEstimator
    from ballplate.core.config import load_rig

    rig = load_rig("bounce")
    home = rig.geometry.home_height
    trace = [(k * oracle.SAMPLE_S, home + plate, 0.0, ball, 0.0) for k in range(samples)]
    return oracle.TrueHeights(KalmanEstimator(rig, rig.control_period), rig, trace, sigma=sigma, seed=seed), home


def test_true_heights_hands_the_vertical_channel_the_truth_over_the_commanded_plate():
    from ballplate.core.types import TiltCommand

    # the plate 2 mm over home, the ball 20 mm over it; the loop's pose says the plate is at home + 2 mm too
    est, home = _true_heights_over_a_still_plate(samples=200, plate=0.002, ball=0.020, sigma=0.0, seed=1)
    pose = (home + 0.002, 0.0, 0.0)
    for k in range(5):
        est.update(k / 60.0, (0.0, 0.0), TiltCommand(0.0, 0.0), height=0.5, pose=pose)  # the camera's 0.5 m ignored
    assert est.vertical.last_height == pytest.approx(0.020, abs=1e-12)
    # with the plate taken at home the same ball is 2 mm higher over it
    est.update(5 / 60.0, (0.0, 0.0), TiltCommand(0.0, 0.0), height=0.5, pose=(home, 0.0, 0.0))
    assert est.vertical.last_height == pytest.approx(0.022, abs=1e-12)


def test_true_heights_takes_the_plate_under_each_frames_measured_position_from_the_first_frame():
    from ballplate.core.types import TiltCommand

    # the ball 20 mm over a still plate at home + 2 mm; the pose pitched by 0.1 rad, so that the plate
    # under plate x lies x sin(0.1) lower and the ball that much higher over it; the ball moves 20 mm a frame
    est, home = _true_heights_over_a_still_plate(samples=200, plate=0.002, ball=0.020, sigma=0.0, seed=1)
    pose = (home + 0.002, 0.0, 0.1)
    for k in range(5):
        x = 0.02 * k
        est.update(k / 60.0, (x, 0.0), TiltCommand(0.0, 0.0), height=0.5, pose=pose)  # the camera's 0.5 m ignored
        assert est.vertical.last_height == pytest.approx(0.020 + x * math.sin(0.1), abs=1e-12)


def test_true_heights_noise_is_white_at_its_sigma():
    from ballplate.core.types import TiltCommand

    est, home = _true_heights_over_a_still_plate(samples=40000, plate=0.0, ball=0.0, sigma=0.005, seed=3)  # resting
    seen = []
    original = est.vertical.update

    def spy(t, height, *args, **kw):
        seen.append(height)
        return original(t, height, *args, **kw)

    est.vertical.update = spy
    for k in range(2000):
        est.update(k / 60.0, (0.0, 0.0), TiltCommand(0.0, 0.0), height=0.5, pose=(home, 0.0, 0.0))
    # the channel is handed the sighting as it is, below the plate too (it clips it for its filter itself):
    # N(0, sigma) about the resting ball, its mean within 3 sigma / sqrt(n) of 0
    values = [h for h in seen if h is not None]
    mean = sum(values) / len(values)
    spread = math.sqrt(sum((h - mean) ** 2 for h in values) / len(values))
    assert abs(mean) < 3.0 * 0.005 / math.sqrt(len(values))
    assert spread == pytest.approx(0.005, rel=0.08)
    assert sum(h < 0.0 for h in values) / len(values) == pytest.approx(0.5, abs=0.05)


def test_each_state_is_for_its_capture_plus_the_estimators_own_horizon_extra_latency_included():
    from ballplate.core.config import load_rig

    rig = load_rig("bounce")
    built = []
    with oracle.kept_estimators(built):
        est = oracle.simulate.make_estimator(rig, None, {"latency_extra_ms": 5.0})
    assert built == [est]
    assert oracle.state_time(1.0, est) == pytest.approx(1.0 + rig.camera.latency_s + 0.005, abs=1e-12)
    assert oracle.state_time(1.0, SimpleNamespace(latency_s=None)) == 1.0  # no horizon: the state is the frame's own


def test_true_heights_without_the_estimate_is_refused(capsys):
    with pytest.raises(SystemExit) as stop:
        oracle.main(["--true-heights", "0", "--plants", "1", "--duration", "0.1"])
    assert stop.value.code == 2
    assert "--true-heights needs --estimate" in capsys.readouterr().err
