"""``ballplate teach`` end to end: a signature file the tracker then uses."""

import json
from pathlib import Path

import cv2

from ballplate.cli import main
from ballplate.vision.signatures import parse_signature
from ballplate.vision.tracker import BallTracker

FOOTAGE = Path(__file__).resolve().parents[2] / "datasets" / "real-footage"


def test_teach_writes_a_signature_that_tracks_the_ball(tmp_path, capsys):
    out = tmp_path / "yellow.json"
    rc = main(["teach", str(FOOTAGE / "2018-12-19-220215.jpg"), "--roi", "378,58,26,26", "--out", str(out)])
    assert rc == 0
    assert "ball in this frame" in capsys.readouterr().out
    sig = parse_signature(str(out))
    ball, blocks = BallTracker(sig).update(cv2.imread(str(FOOTAGE / "2018-12-19-220215.jpg")))
    assert ball is not None and abs(ball.x - 391) < 4 and abs(ball.y - 71) < 5
    assert len(blocks) == 1  # not the green or red ball, not the orange surround


def test_teach_bad_inputs_are_one_line_exit_2(tmp_path, capsys):
    frame = str(FOOTAGE / "2018-12-19-220215.jpg")
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    for argv in (["teach", str(tmp_path / "none.png"), "--roi", "1,1,5,5"],
                 ["teach", str(broken), "--roi", "1,1,5,5"],
                 ["teach", frame, "--roi", "1,1,5"],
                 ["teach", frame, "--roi", "600,400,100,100"],
                 ["teach", frame, "--roi", "300,300,20,20", "--out", str(tmp_path / "s.json")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("ballplate teach: error:")
    assert not (tmp_path / "s.json").exists()


def test_teach_from_a_video_frame_keeps_the_ball_inside_the_roi(tmp_path, capsys):
    """The issue's case: frame 40 of the clip, the ROI on the green ball over a brownish plate."""
    from ballplate.cli import main

    clip = Path(__file__).resolve().parents[2] / "datasets" / "real-footage" / "clip_3200-4299.mp4"
    out = tmp_path / "green.json"
    assert main(["teach", str(clip), "--frame", "40", "--roi", "463,255,50,50", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "inside the ROI" in text
    sig = json.loads(out.read_text())
    assert 30 <= sig["hsv_lower"][0] <= 45  # the plate's hue (about 20) is left out
    # a region without the ball: an existing file is kept, a new one written with a warning
    out.write_text('{"keep": 1}')
    assert main(["teach", str(clip), "--frame", "40", "--roi", "300,100,40,40", "--out", str(out)]) == 2
    assert json.loads(out.read_text()) == {"keep": 1}
    assert "--force" in capsys.readouterr().err


def test_teach_frame_flag_is_for_videos_only(tmp_path, capsys):
    from ballplate.cli import main

    still = Path(__file__).resolve().parents[2] / "datasets" / "real-footage" / "2018-12-19-220215.jpg"
    assert main(["teach", str(still), "--frame", "3", "--roi", "232,226,30,30",
                 "--out", str(tmp_path / "s.json")]) == 2
    assert "--frame applies to a video" in capsys.readouterr().err
    assert not (tmp_path / "s.json").exists()
