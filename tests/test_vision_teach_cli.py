"""``ballplate teach`` end to end: a signature file the tracker then uses."""

from pathlib import Path

import cv2

from ballplate.cli import main
from ballplate.vision.signatures import parse_signature
from ballplate.vision.tracker import BallTracker

FOOTAGE = Path(__file__).resolve().parent.parent / "datasets" / "real-footage"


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
