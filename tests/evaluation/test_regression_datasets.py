"""Regression on recorded datasets: the whole pipeline in batch mode against stored expectations.

A change that moves the ball estimate or the commands fails here with a
readable diff. Refresh on purpose with ``ballplate batch --update-expected``.
"""

import math
import subprocess
import sys
from pathlib import Path

import pytest
from cli_in_process import run_main

from ballplate.sources.dataset_files import datasets_under
from ballplate.evaluation.replay import replay
from ballplate.pipeline.expected_rows import EXPECTED_NAME, read_expected_rows, row_differences
from ballplate.core.config import load_rig

ROOT = Path(__file__).resolve().parents[2]
DATASETS = datasets_under(ROOT / "datasets")


def test_there_is_a_dataset_to_check():
    assert any(p.name == "run1" for p in DATASETS)


@pytest.mark.parametrize("path", DATASETS, ids=[p.name for p in DATASETS])
def test_dataset_matches_its_expectation(path):
    header, expected = read_expected_rows(path / EXPECTED_NAME)
    _, rows = replay(path, load_rig(header.get("rig", "default")), header["controller"])
    diffs = row_differences(expected, rows)
    assert not diffs, "\n".join(diffs)


def test_a_changed_gain_shows_as_a_readable_diff():
    path = ROOT / "datasets" / "run1"
    _, expected = read_expected_rows(path / EXPECTED_NAME)
    _, rows = replay(path, load_rig(), "pid", params={"kp": 9.0})
    diffs = row_differences(expected, rows)
    assert diffs and any("pitch_deg expected" in d or "roll_deg expected" in d for d in diffs)
    assert all(len(d) < 200 for d in diffs)


def test_set_targets_frames_decode_to_the_step_targets():
    from ballplate.link.framing import FrameDecoder
    from ballplate.link.messages import unpack

    _, rows = read_expected_rows(ROOT / "datasets" / "run1" / EXPECTED_NAME)
    dec = FrameDecoder()
    checked = 0
    for row in rows[:100]:
        if not row["set_targets_frame"]:
            continue
        frames = dec.feed(bytes.fromhex(row["set_targets_frame"]))
        assert len(frames) == 1
        msg, fields = unpack(frames[0].msg, frames[0].payload)
        assert msg.name == "SET_TARGETS" and list(fields["steps"]) == row["steps"]
        checked += 1
    assert checked > 50


def test_batch_cli_reports_match_and_exit_0():
    out = subprocess.run([sys.executable, "-m", "ballplate", "batch", str(ROOT / "datasets" / "run1")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "match" in out.stdout


# ---------------------------------------------------------------- drop1: a ball dropped on the plate
DROP1 = ROOT / "datasets" / "drop1"


def test_drop1_batch_cli_matches_with_its_vertical_columns():
    # through main() in this process: test_batch_cli_reports_match_and_exit_0 runs batch as a process
    code, out, err = run_main(["batch", str(DROP1)])
    assert code == 0, out + err
    assert "drop1: 180 frames match" in out
    _, rows = read_expected_rows(DROP1 / EXPECTED_NAME)
    assert all({"z_mm", "truth_z_mm", "truth_vz_mm_s", "mode", "impacts"} <= set(r) for r in rows)
    assert {r["mode"] for r in rows} >= {"flight", "rolling"}


def test_run1_expectation_has_no_vertical_columns():
    header, rows = read_expected_rows(ROOT / "datasets" / "run1" / EXPECTED_NAME)
    assert not {"z_mm", "mode", "truth_z_mm"} & set(rows[0])
    assert "z_mm" not in header["tolerances"]


def _flights(rows: list[dict]) -> dict[int, list[tuple[float, float]]]:
    """(delivery time, truth centre height) of every recorded frame, by the impacts before it."""
    by_impacts: dict[int, list[tuple[float, float]]] = {}
    for row in rows:
        truth = row["truth"]
        by_impacts.setdefault(truth["impacts"], []).append((row["received_t_s"], truth["z_mm"]))
    return by_impacts


def test_drop1_apex_heights_follow_e_squared_h_within_the_sampling_bound():
    """After impact n the ball rises to e^2n h (h: the drop height of its lowest point, level still plate).

    A frame samples the flight every T = 1/fps; a flight longer than T has a sample within T/2 of
    its apex, and a parabola is g (T/2)^2 / 2 = g T^2 / 8 below its apex there (0.34 mm at 60 fps):
    the highest sample of each flight is at most that below e^2n h, and never above it (a 0.01 mm
    allowance for the controller's small tilts moving the surface under the ball).
    """
    import json

    meta = json.loads((DROP1 / "meta.json").read_text())
    e = meta["rig"]["ball"]["restitution"]
    radius_mm = meta["rig"]["ball"]["diameter_mm"] / 2.0
    h_mm = meta["run"]["start_mm"][2]
    rows = [json.loads(line) for line in (DROP1 / "frames.jsonl").read_text().splitlines()]
    times = [r["received_t_s"] for r in rows]
    period = max(b - a for a, b in zip(times, times[1:]))
    assert abs(period - 1.0 / meta["fps"]) < 1e-9
    bound_mm = 9.81 * period ** 2 / 8.0 * 1000.0
    flights = _flights(rows)
    checked = 0
    for n, samples in sorted(flights.items()):
        apex_mm = h_mm * e ** (2 * n)
        duration_s = 2.0 * math.sqrt(2.0 * apex_mm / 1000.0 / 9.81)
        if n == 0 or duration_s <= period or max(z for _, z in samples) <= radius_mm:
            continue  # the release (its apex is at t = 0), a hop shorter than a frame, the ball rolling
        highest_mm = max(z for _, z in samples) - radius_mm
        assert -0.01 <= apex_mm - highest_mm <= bound_mm, (n, apex_mm, highest_mm, bound_mm)
        checked += 1
    assert checked >= 8  # 51.2, 32.8, 21.0, 13.4, 8.6, 5.5, 3.5, 2.3 mm ... all resolved at 60 fps
    assert bound_mm == pytest.approx(0.3406, abs=1e-4)
    # and it settles: the last frames roll on the plate (its centre one radius above the surface)
    assert all(r["truth"]["mode"] == "rolling" and abs(r["truth"]["z_mm"] - radius_mm) < 1e-9 for r in rows[-30:])


# ---------------------------------------------------------------- bounce1: a steady bounce on the bounce rig
BOUNCE1 = ROOT / "datasets" / "bounce1"


def test_bounce1_batch_cli_matches_on_the_bounce_rig():
    code, out, err = run_main(["batch", str(BOUNCE1)])  # in this process, as drop1's above
    assert code == 0, out + err
    assert "bounce1: 300 frames match" in out
    header, rows = read_expected_rows(BOUNCE1 / EXPECTED_NAME)
    assert header["rig"] == "bounce" and header["controller"] == "bounce"
    assert {"z_mm", "truth_z_mm", "mode", "impacts"} <= set(rows[0])


def test_bounce1_keeps_bouncing_near_30_mm_with_the_plate_heaving():
    """A steady bounce, not a decaying drop: 5 s of 30 mm hops (0.156 s each, about 30 impacts), the
    ball never rolling after the drop, each hop from the fifth on peaking within 10 mm of 30 mm (the
    ball's lowest point: centre height less the radius; on a still plate they would be under
    30 e^10 = 7.4 mm by then), and the plate moving in heave by more than
    the 1.8 mm peak-to-peak the least-acceleration profile needs at e = 0.87 (H (1 - e)/(1 + e))."""
    import json

    meta = json.loads((BOUNCE1 / "meta.json").read_text())
    radius_mm = meta["rig"]["ball"]["diameter_mm"] / 2.0
    rows = [json.loads(line) for line in (BOUNCE1 / "frames.jsonl").read_text().splitlines()]
    impacts = rows[-1]["truth"]["impacts"]
    assert 25 <= impacts <= 35
    assert all(r["truth"]["mode"] != "rolling" for r in rows)
    flights = _flights(rows)
    late = [max(z for _, z in flights[n]) - radius_mm for n in range(5, impacts)]
    assert all(abs(h - 30.0) <= 10.0 for h in late), late
    heave = [r["heave_mm"] for r in rows]
    assert max(heave) - min(heave) > 30.0 * (1 - 0.87) / (1 + 0.87)
    assert BOUNCE1.stat().st_size < 1_000_000 and sum(p.stat().st_size for p in BOUNCE1.iterdir()) < 1_000_000
