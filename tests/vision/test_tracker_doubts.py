"""The tracker says when it is unsure: repeated video frames, a tracked blob that is not ball-like."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.cli import main
from ballplate.sources.video import VideoSource
from ballplate.vision.signatures import NAMED
from ballplate.vision.tracker import BallTracker


def _moving_dot_frames(count: int, size=(160, 120)):
    """Distinct frames: a bright disc that moves 3 px a frame on a noisy grey background."""
    rng = np.random.default_rng(7)
    width, height = size
    out = []
    for i in range(count):
        image = rng.integers(90, 110, (height, width, 3), dtype=np.uint8)
        cv2.circle(image, (20 + 3 * i, 60), 8, (0, 120, 250), -1)
        out.append(image)
    return out


def _write(path, frames, fps):
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    for frame in frames:
        writer.write(frame)
    writer.release()


@pytest.mark.parametrize("hold", [1, 4, 23])
def test_repeated_frames_are_counted_and_the_distinct_rate_reported(tmp_path, hold):
    """A container at 250 fps whose pictures each last ``hold`` frames holds 250 / hold fps of content."""
    distinct = 30
    frames = [f for f in _moving_dot_frames(distinct) for _ in range(hold)]
    path = tmp_path / "held.avi"
    _write(path, frames, 250.0)
    warnings = []
    source = VideoSource(path, warn=warnings.append)
    with source:
        read = len(list(source))
    assert read == distinct * hold
    assert source.repeats.repeats == distinct * (hold - 1)
    assert source.describe()["distinct_fps"] == pytest.approx(250.0 / hold)
    said = [w for w in warnings if "repeat" in w]
    if hold == 1:
        assert said == []
    else:
        assert len(said) == 1 and f"{250.0 / hold:.3g} fps" in said[0] and "250 fps container" in said[0]


def test_track_prints_the_distinct_rate_of_a_video_whose_frames_repeat(tmp_path, capsys):
    path = tmp_path / "held.avi"
    _write(path, [f for f in _moving_dot_frames(20) for _ in range(10)], 250.0)
    assert main(["track", "--replay", str(path), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "timing: 250 fps (the container's rate); 25 fps of distinct frames (180 repeat the one before)" \
        in captured.out
    assert "180 of 200 frames repeat the one before" in captured.err


CLIP = Path(__file__).resolve().parents[2] / "datasets" / "real-footage" / "clip_3200-4299.mp4"
STEP = 5  # every fifth frame of the real clip: the ball still moves, the test stays quick


def _clip_frames():
    cap = cv2.VideoCapture(str(CLIP))
    frames, index = [], 0
    while True:
        ok, frame = cap.read()
        if not ok:
            cap.release()
            return frames
        if index % STEP == 0:
            frames.append(frame)
        index += 1


def test_a_pen_mark_of_the_ball_colour_is_doubted_and_the_real_ball_suggested(tmp_path, capsys):
    """The default (orange) signature on the real clip with an orange mark drawn on it tracks the
    mark; the watch says the blob is not ball-like and points teach at the green ball."""
    frames = _clip_frames()
    painted = []
    for frame in frames:
        frame = frame.copy()
        # a half disc in BGR orange (hue ~13) on the dark floor, clear of the wooden plate (which
        # the orange signature also sees): its rim is round enough for the tracker, its box is not
        cv2.ellipse(frame, (590, 420), (30, 30), 0, 0, 180, (0, 100, 230), -1)
        painted.append(frame)
    path = tmp_path / "mark.avi"
    _write(path, painted, 11.0)
    assert main(["track", "--replay", str(path), "--no-progress"]) == 0
    err = capsys.readouterr().err
    doubt = [line for line in err.splitlines() if "not ball-like" in line]
    assert len(doubt) == 1 and "not round" in doubt[0], err
    found = re.search(r"ballplate teach VIDEO --frame (\d+) --roi (\d+),(\d+),(\d+),(\d+)", doubt[0])
    assert found, doubt[0]
    index, x, y, w, h = (int(v) for v in found.groups())
    ball = BallTracker(NAMED["green"]).detect(frames[index])[0]  # the green ball, found by its own colour
    assert x <= ball.x <= x + w and y <= ball.y <= y + h
    diameter = max(ball.size_u, ball.size_v)  # the blob's measured extent (its box may be cut by glare)
    assert 0.6 * diameter <= w <= 1.3 * diameter and 0.6 * diameter <= h <= 1.3 * diameter
    # and the suggestion works: teach on that box, then track with what it learned
    taught = tmp_path / "taught.json"
    assert main(["teach", str(path), "--frame", str(index), "--roi", f"{x},{y},{w},{h}",
                 "--out", str(taught)]) == 0
    capsys.readouterr()
    assert main(["track", "--replay", str(path), "--signature", str(taught), "--no-progress"]) == 0
    captured = capsys.readouterr()
    rate = float(re.search(r"detected \d+ \(([\d.]+)%\)", captured.out).group(1))
    assert rate >= 95.0 and "not ball-like" not in captured.err, captured.out + captured.err


def test_the_real_ball_is_not_doubted(capsys):
    assert main(["track", "--replay", str(CLIP), "--signature", "green", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "(100.00%)" in captured.out  # the ball is found in every frame ...
    assert "not ball-like" not in captured.err  # ... and not doubted


def test_track_on_a_pixy2_counts_blocks_outside_its_frame_as_no_detection(tmp_path, capsys):
    """A Pixy2's frame is 316x208 px: a block centred beyond it is impossible, so not a detection."""
    from pixy2_standin import Pixy2Standin

    from ballplate.core.types import Block

    inside = [Block(1, 100 + i, 80, 10, 10) for i in range(10)]
    outside = [Block(1, 400 + i, 300, 10, 10) for i in range(10)]  # beyond u = 315.5 and v = 207.5
    edge = [Block(1, 315, 207, 6, 6), Block(1, 316, 100, 6, 6)]  # the last pixel (in), one past it (out)
    frames = [[b] for pair in zip(inside, outside) for b in pair] + [[b] for b in edge]
    summary = tmp_path / "s.json"
    table = tmp_path / "t.csv"
    with Pixy2Standin(frames, camera_fps=60) as standin:
        assert main(["track", "--pixy2", standin.port, "--frames", str(len(frames)), "--no-progress",
                     "--summary-json", str(summary), "--out", str(table)]) == 0
    out = capsys.readouterr().out
    assert f"frames {len(frames)}   detected 11 " in out
    assert "health: 11 located pixels lie outside the 316x208 frame" in out
    assert json.loads(summary.read_text())["rejected_outside_frame"] == 11
    with open(table, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(frames)
    for row, (block,) in zip(rows, frames):
        if block.x <= 315 and block.y <= 207:  # inside: detected at the block's centre (on the plate or not)
            assert row["detected"] == "1" and row["rejected"] in ("", "off_plate")
            assert (float(row["u_px"]), float(row["v_px"])) == (block.x, block.y)
        else:  # the health stage's verdict: no detection, no pixel
            assert (row["detected"], row["u_px"], row["v_px"], row["rejected"]) == ("0", "", "", "outside_frame")


def test_track_with_a_mapping_marks_a_ball_beyond_the_plate(tmp_path):
    """A block inside the frame that maps beyond the plate's rim is seen but not measured: off_plate."""
    from pixy2_standin import Pixy2Standin

    from ballplate.core.types import Block

    # the paper-linear mapping puts the frame's centre at the plate's centre; the frame's corner is
    # far beyond a 10 mm margin past the rim
    frames = [[Block(1, 158, 104, 10, 10)], [Block(1, 1, 1, 10, 10)]]
    table = tmp_path / "t.csv"
    with Pixy2Standin(frames, camera_fps=60) as standin:
        assert main(["track", "--pixy2", standin.port, "--frames", "2", "--no-progress", "--mapping", "paper-linear",
                     "--out", str(table), "--no-estimator"]) == 0
    with open(table, newline="") as fh:
        centre, corner = list(csv.DictReader(fh))
    assert (centre["detected"], centre["rejected"]) == ("1", "") and abs(float(centre["x_mm"])) < 20
    assert (corner["detected"], corner["rejected"], corner["x_mm"]) == ("1", "off_plate", "")


def test_the_largest_round_mover_is_found_in_closed_form_frames():
    """A disc of radius 12 px crossing a still scene with a moving bar: the disc's inscribed square."""
    from ballplate.vision.ball_watch import largest_round_mover

    frames = []
    for i in range(8):
        image = np.full((120, 200, 3), 60, np.uint8)
        cv2.rectangle(image, (10, 100), (150, 106), (200, 200, 200), -1)  # still: part of the scene
        cv2.rectangle(image, (5 + 10 * i, 10), (60 + 10 * i, 16), (0, 0, 255), -1)  # moves, not round
        cv2.circle(image, (40 + 15 * i, 60), 12, (0, 255, 0), -1)
        frames.append((i, image))
    frames.append((99, np.zeros((50, 50, 3), np.uint8)))  # another size: left out, not an error
    index, (x, y, w, h) = largest_round_mover(frames)
    cu = 40 + 15 * index
    side = 2 * int(12 / np.sqrt(2.0)) + 1  # the square inside the inscribed circle (radius ~12 px)
    assert abs(w - side) <= 2 and abs(h - side) <= 2
    assert abs(x + w / 2 - (cu + 0.5)) <= 1.5 and abs(y + h / 2 - 60.5) <= 1.5
    assert largest_round_mover(frames[:2]) is None
