"""``sim-rig --metrics``: a live run judged on the virtual rig's own ball, with balance --sim's definitions."""

import json
import math
import os
import signal
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from ballplate.emulation.ball_truth import BallTruth
from ballplate.evaluation.sim_rig_truth import truth_metrics
from ballplate.sim.plant import Plant

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

FPS = 60.0


def _state(x, y=0.0, roll=0.0, pitch=0.0, lost=False, z=0.0, impacts=0):
    return SimpleNamespace(x=x, y=y, roll=roll, pitch=pitch, lost=lost, z=z, impacts=impacts)


def _rig_with(truth, transport_s=(), caught_up_s=0.0, behind_s=0.0, round_trip_s=(), hold_s=()):
    board = SimpleNamespace(blocks_transport_s=list(transport_s), caught_up_s=caught_up_s, behind_s=behind_s,
                            targets_round_trip_s=list(round_trip_s))
    return SimpleNamespace(truth=truth, sim=SimpleNamespace(plant=Plant()), vf=board, plate_hold_s=list(hold_s))


def test_the_board_clock_fields_are_the_median_transport_and_the_stalls():
    truth = BallTruth()
    truth.on_state(0.0, True)
    truth.sample(0.0, _state(0.0), [1])
    truth.sample(1 / FPS, _state(0.0), [1])
    m = truth_metrics(_rig_with(truth, [0.004, 0.002, 0.009], caught_up_s=0.25, behind_s=0.1,
                                round_trip_s=[0.0031, 0.0012, 0.0025, 0.0100], hold_s=[0.0002, 0.0011]), seed=0)
    assert m["blocks_transport_ms"] == 4.0  # the middle of 2, 4 and 9 ms
    assert m["targets_round_trip_ms"] == 2.8  # the mean of the middle two, 2.5 and 3.1 ms
    assert m["blocks_transport_mean_ms"] == 5.0 and m["targets_round_trip_mean_ms"] == 4.2  # (2+4+9)/3, 16.8/4
    assert m["board_caught_up_s"] == 0.25 and m["board_behind_s"] == 0.1
    assert m["plate_hold_mean_ms"] == 0.65  # (0.2 + 1.1) / 2
    none = truth_metrics(_rig_with(truth), seed=0)
    assert none["blocks_transport_ms"] is None and none["targets_round_trip_ms"] is None
    assert none["blocks_transport_mean_ms"] is None and none["targets_round_trip_mean_ms"] is None
    assert none["plate_hold_mean_ms"] is None


def test_only_running_stretches_are_kept_and_timed_from_their_start():
    truth = BallTruth()
    truth.sample(0.5, _state(0.1), [1])  # before RUNNING: not a run
    truth.on_state(1.0, True)
    for k in range(3):
        truth.sample(1.0 + k / FPS, _state(0.1 - k * 0.01, roll=0.01), [1] if k else [])
    truth.on_state(1.2, False)
    truth.sample(1.3, _state(0.0), [1])  # after it: not a run either
    (run,) = truth.runs
    t, xy, tilt, seen = run.arrays()
    assert np.allclose(t, [0, 1 / FPS, 2 / FPS]) and np.allclose(xy[:, 0], [0.1, 0.09, 0.08])
    assert np.allclose(tilt, 0.01) and seen.tolist() == [False, True, True]
    assert run.started_s == 1.0 and run.ended_s == 1.2 and truth.last_run is run


def test_an_exponential_approach_settles_when_the_closed_form_says():
    """x(t) = 100 mm e^(-t/tau): inside the 2 % band (2 mm) from t = tau ln 50 on; no overshoot."""
    tau = 0.4
    truth = BallTruth()
    truth.on_state(3.0, True)
    times = np.arange(0, 4, 1 / FPS)
    for t in times:
        truth.sample(3.0 + t, _state(0.1 * math.exp(-t / tau), pitch=0.02 * math.exp(-t / tau)), [1])
    m = truth_metrics(_rig_with(truth), seed=0)
    first_inside = times[times > tau * math.log(50)][0]
    assert m["settling_time_s"] == pytest.approx(first_inside, abs=1e-9)
    assert m["overshoot_pct"] == 0.0 and m["initial_error_mm"] == pytest.approx(100.0)
    assert m["max_tilt_deg"] == pytest.approx(math.degrees(0.02))
    assert m["source"] == "truth" and m["ball_lost"] is False and m["frames"] == len(times)
    assert m["message"] == "still running when sim-rig stopped" and m["detection_rate"] == 1.0


def test_a_bounced_run_lists_each_flight_with_its_apex_and_landing_and_a_rolled_one_none():
    """Ballistic hops of closed-form heights h_n = h0 e^(2n) on a still plate: each apex and landing time."""
    g, h0, e = 9.81, 0.030, 0.8
    truth = BallTruth()
    truth.on_state(0.0, True)
    t, z, v, impacts, dt = 0.0, h0, 0.0, 0, 1e-4
    landings, last_sample = [], 0.0
    while t < 0.45:
        if round(t / dt) % 100 == 0:  # a sample every 10 ms
            truth.sample(t, _state(0.01, z=max(z, 0.0), impacts=impacts), [1])
            last_sample = t
        v -= g * dt
        z += v * dt
        t += dt
        if z <= 0.0 and v < 0.0:
            z, v, impacts = 0.0, -e * v, impacts + 1
            landings.append(t)
    m = truth_metrics(_rig_with(truth), seed=0)
    hops = m["hops"]
    assert len(hops) == len([tl for tl in landings if tl <= last_sample]) >= 4
    for n, hop in enumerate(hops):
        assert hop["apex_mm"] == pytest.approx(1000.0 * h0 * e ** (2 * n), abs=0.5)  # the 10 ms samples
        assert hop["landed_s"] == pytest.approx(landings[n], abs=0.011)
        assert hop["landed_mm"] == [10.0, 0.0]
    rolled = BallTruth()
    rolled.on_state(0.0, True)
    for k in range(10):
        rolled.sample(k / FPS, _state(0.05), [1])
    assert "hops" not in truth_metrics(_rig_with(rolled), seed=0)


def test_a_ball_that_leaves_the_plate_is_lost_and_a_rig_never_run_says_so():
    truth = BallTruth()
    assert truth_metrics(_rig_with(truth), seed=0)["message"] == "the firmware never ran"
    truth.on_state(0.0, True)
    truth.sample(0.0, _state(0.1), [1])
    truth.sample(0.1, _state(0.2, lost=True), [])
    m = truth_metrics(_rig_with(truth), seed=0)
    assert m["ball_lost"] is True and m["message"] == "ball lost"


def _sim_rig(*args: str) -> subprocess.Popen:
    """``ballplate sim-rig ARGS`` once it has printed its pty (it then accepts a host)."""
    sim = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", *args], stdout=subprocess.PIPE, text=True)
    line = sim.stdout.readline()
    while line and not line.startswith("pty "):
        line = sim.stdout.readline()
    return sim


def _sim_keys():
    from ballplate.api import BalanceOptions, balance

    return set(balance(BalanceOptions(duration_s=0.3)).metrics)


def test_a_live_run_against_sim_rig_is_judged_on_truth_written_on_sigterm(tmp_path):
    port, truth, host = tmp_path / "tty", tmp_path / "truth.json", tmp_path / "host.json"
    sim = _sim_rig("--link", str(port), "--place-on-run", "--metrics", str(truth), "--duration", "120")
    try:
        out = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port),
                              "--uncalibrated", "--duration", "5", "--metrics", str(host)],
                             capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        assert out.returncode == 0, out.stdout + out.stderr
        assert "start-up: import" in out.stdout and "running" in out.stdout
        assert not truth.exists()  # written when sim-rig ends
    finally:
        sim.send_signal(signal.SIGTERM)
        log, _ = sim.communicate(timeout=20)
    assert "truth metrics" in log
    m, h = json.loads(truth.read_text()), json.loads(host.read_text())
    assert m["source"] == "truth" and h["source"] == "estimate"
    # the run's figures by balance --sim's own definitions, under the same names
    shared = {"settling_time_s", "overshoot_pct", "rms_error_mm", "max_tilt_deg", "ball_lost", "frames",
              "duration_s", "detection_rate", "initial_error_mm", "reference"}
    assert shared <= set(m) and shared <= _sim_keys()
    # the ball was put down at (100, 0) mm when the firmware ran, and the run lasted about 5 s
    assert m["initial_error_mm"] == pytest.approx(100.0, abs=1.0) and m["reference"] == "fixed"
    # it was balanced towards the centre (a ball left at 100 mm has an RMS of 100 mm); how well is the
    # benchmark's to say (benchmarks/bench_live_vs_sim.py): the live loop runs in wall time on a shared machine
    assert m["ball_lost"] is False and m["rms_error_mm"] < 60.0
    # the rig's clock never runs ahead of the wall's, and in wall seconds the run lasted the host's 5 s
    # (and its stop); a starved virtual rig's own seconds are fewer. A sample is stamped with the wall clock
    # when the board's thread makes it: after a stall the board catches up, and the samples of the stall are
    # stamped together at its end, so a stall at the run's start shortens the wall span by up to what was
    # caught up: the rig's seconds may exceed the wall's by that much
    rig_s, ratio = m["duration_s"], m["rig_clock_per_wall_s"]
    wall_s = rig_s / ratio
    assert 0 < ratio and wall_s >= rig_s - m["board_caught_up_s"] - 0.01, (rig_s, ratio, m["board_caught_up_s"])
    assert 4.5 < wall_s < 6.5, (rig_s, ratio)


def test_a_live_bounce_against_sim_rig_drops_the_ball_as_it_runs_and_the_truth_counts_its_hops(tmp_path):
    """``balance --live --bounce`` runs the bounce controller through the firmware; ``sim-rig --place-on-run``
    with a drop height lets the ball go as RUNNING starts, and its truth lists the hops (how well the
    Pixy2's heights hold the bounce is ``bench bounce``'s to say)."""
    port, truth = tmp_path / "tty", tmp_path / "truth.json"
    sim = _sim_rig("--rig", "bounce", "--link", str(port), "--start-mm", "0,0,30", "--place-on-run",
                   "--metrics", str(truth), "--duration", "120")
    try:
        out = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port),
                              "--rig", "bounce", "--uncalibrated", "--bounce", "30", "--duration", "3"],
                             capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        assert out.returncode == 0, out.stdout + out.stderr
        assert "controller bounce on rig 'bounce'" in out.stdout
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.communicate(timeout=20)
    m = json.loads(truth.read_text())
    hops = m["hops"]
    # the drop from 30 mm (its top a little under: the ball is let go as the plate levels) and hops after it
    assert 25.0 < hops[0]["apex_mm"] <= 30.5 and len(hops) >= 3
    assert m["ball_lost"] is False
