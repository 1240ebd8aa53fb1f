"""Small things a new user hit on the first day: step metrics, progress by default, warnings that
do not flood, the ball watch on the frame border, the label on a printed board."""

import math
from argparse import Namespace

import numpy as np
import pytest

from ballplate.core.types import Block, BallState, Observation, Reference, TiltCommand
from ballplate.pipeline.metrics import compute_metrics
from ballplate.pipeline.records import FrameRecord


def _records(xs, refs, dt=0.1):
    out = []
    for k, (x, r) in enumerate(zip(xs, refs)):
        out.append(FrameRecord(frame=k, t=k * dt, t_cmd=k * dt, seen=True, measured=True, u=0.0, v=0.0,
                               x_meas=x, y_meas=0.0, est=BallState(x, 0.0), ref=Reference(r, 0.0),
                               tilt=TiltCommand(0.0, 0.0), steps=(0, 0, 0)))
    return out


def test_settling_and_overshoot_are_measured_from_a_step():
    # hold 0 until t = 1 s, then a step to 50 mm: the ball overshoots to 60 mm and settles at 2.0 s
    t = np.arange(0, 4.0, 0.1)
    refs = np.where(t < 1.0 - 1e-9, 0.0, 0.05)
    xs = np.where(t < 1.05, 0.0, np.where(t < 1.5, 0.06, np.where(t < 1.95, 0.053, 0.05)))
    m = compute_metrics(_records(xs, refs))
    assert m["reference"] == "step" and m["step_at_s"] == pytest.approx(1.0)
    assert m["initial_error_mm"] == pytest.approx(50.0)
    assert m["overshoot_pct"] == pytest.approx(20.0)
    assert m["settling_time_s"] == pytest.approx(1.0)  # inside the band (2 mm) from 2.0 s: 1.0 s after the step
    moving = compute_metrics(_records(xs, 0.05 * np.sin(t)))
    assert moving["reference"] == "moving" and moving["settling_time_s"] is None


def test_balance_shows_progress_by_default_on_a_terminal(monkeypatch):
    from ballplate.commands.balance import _progress

    monkeypatch.setattr("sys.stderr.isatty", lambda: True)
    assert _progress(Namespace(progress=False, no_progress=False))
    assert not _progress(Namespace(progress=False, no_progress=True))
    monkeypatch.setattr("sys.stderr.isatty", lambda: False)
    assert not _progress(Namespace(progress=False, no_progress=False))
    assert _progress(Namespace(progress=True, no_progress=False))


def test_many_unreadable_frames_are_warned_three_times_then_counted(tmp_path):
    from ballplate.sources.images import ImageFolderSource

    for k in range(12):
        (tmp_path / f"{k:03d}.png").write_bytes(b"\x89PNG\r\n\x1a\n cut")
    warnings = []
    src = ImageFolderSource(tmp_path, warn=warnings.append)
    with src:
        assert list(src) == []
    assert len(warnings) == 4 and "9 more" in warnings[-1] and src.skipped == 12


def test_ball_watch_calls_out_a_find_on_the_frame_border():
    from ballplate.vision.ball_watch import BallWatch

    watch = BallWatch()
    frame = np.zeros((100, 160, 3), np.uint8)
    for k in range(30):
        x = 2.0 + 0.3 * (k % 2) + k  # moves along the top edge
        obs = Observation(t=k / 30, frame_index=k, pixel=(x, 3.0), frame=frame)
        obs.blocks = [Block(1, x, 3.0, 8.0, 6.0)]
        watch.observe(obs)
    found = watch.findings()
    assert any("border" in f for f in found) and not any("never moves" in f for f in found)


def test_printed_board_carries_its_spec_and_square():
    import cv2

    from ballplate.calibration.boards import BoardSpec, label_board, render_pattern

    spec = BoardSpec.parse("chessboard:9x6:25")
    img = render_pattern(spec, 300 / 25.4, 10.0)
    plain = img.copy()
    assert label_board(img, spec, int(round(10.0 * 300 / 25.4)))
    changed = np.nonzero(np.any(img != plain, axis=1))[0]
    assert changed.min() > img.shape[0] - int(round(10.0 * 300 / 25.4))  # only in the bottom margin
    assert cv2.findChessboardCorners(img, (9, 6))[0]
    assert not label_board(render_pattern(spec, 300 / 25.4, 0.5), spec, 6)  # no room: no label
    assert math.isfinite(spec.square_mm)
