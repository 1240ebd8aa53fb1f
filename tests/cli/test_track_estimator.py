"""``track`` runs the loop's Kalman estimator so its parameters can be tuned offline on a recording."""

import json
import subprocess
import sys
from pathlib import Path

from cli_in_process import run_main

RUN1 = Path(__file__).resolve().parents[2] / "datasets" / "run1"


def track(tmp_path, *extra):
    """(summary, stdout) of ``track`` on run1's first 200 frames, through main() in this process (the bad
    parameter below and tests/cli/test_signals.py run ``track`` as a real process)."""
    out = tmp_path / f"s{len(list(tmp_path.iterdir()))}.json"
    code, text, err = run_main(["track", "--replay", str(RUN1), "--mapping", "camera", "--frames", "200",
                                        "--summary-json", str(out), *extra])
    assert code == 0, err
    return json.loads(out.read_text()), text


def test_estimator_figures_are_reported_and_follow_its_parameters(tmp_path):
    base, text = track(tmp_path)
    assert base["est_rms_mm"] is not None and "estimator:" in text
    stiff, _ = track(tmp_path, "--estimator-param", "process_accel=20", "--estimator-param",
                     "meas_noise_mm=0.2")
    smooth, _ = track(tmp_path, "--estimator-param", "process_accel=0.05")
    # trusting the measurements follows them (raw-like error); a sluggish model lags the moving ball
    assert abs(stiff["est_rms_mm"] - base["rms_mm"]) < abs(smooth["est_rms_mm"] - base["rms_mm"])
    assert smooth["est_rms_mm"] > base["est_rms_mm"]


def test_no_estimator_and_bad_parameter(tmp_path):
    none, text = track(tmp_path, "--no-estimator")
    assert none["est_rms_mm"] is None and "estimator:" not in text
    res = subprocess.run([sys.executable, "-m", "ballplate", "track", "--replay", str(RUN1), "--mapping", "camera",
                          "--estimator-param", "gate=-1"], capture_output=True, text=True)
    assert res.returncode == 2 and "gate" in res.stderr and res.stderr.count("\n") == 1
