"""The calibrate / board / calibration show commands, and every bad input: one line, exit 2, nothing overwritten."""

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.cli import main
from cli_in_process import run_main

ROOT = Path(__file__).resolve().parents[2]
LEFT = ROOT / "datasets" / "opencv-chessboard-left"
BOARD = "chessboard:9x6:25"


def run(*argv):
    return run_main(list(argv))


def one_line_error(code, err):
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    """(calibration file, what `calibrate` printed) of the left chessboard views, calibrated once for the file."""
    out = tmp_path_factory.mktemp("cal") / "calibration.toml"
    code, printed, _ = run("calibrate", "--board", BOARD, "--images", str(LEFT), "--out", str(out))
    assert code == 0
    return out, printed


@pytest.fixture
def good_file(good_run):
    return good_run[0]


def test_calibrate_and_show(good_file, tmp_path):
    text = good_file.read_text()
    for key in ("[camera]", "width = 640", "height = 480", "matrix = [[", "distortion = [", "rms_px", "board = ",
                "source = ", "date = "):
        assert key in text
    # a 640x480 calibration is for a rig with that camera; the default rig's is 316x208
    code, _, err = run("calibration", "show", str(good_file))
    assert code == 2 and "640x480" in err and "316x208" in err
    rig = tmp_path / "webcam.toml"
    rig.write_text("[camera]\nwidth_px = 640\nheight_px = 480\n")
    code, out, _ = run("calibration", "show", str(good_file), "--rig", str(rig))
    assert code == 0 and "640x480" in out and "RMS 0.19" in out


def test_board_command(tmp_path):
    code, out, _ = run("board", "charuco:5x7:30:22:DICT_6X6_250", "--out", str(tmp_path / "b.png"),
                       "--dpi", "150")
    assert code == 0 and (tmp_path / "b.png").exists() and "150 dpi" in out


def _copy(tmp_path, names, sub="imgs"):
    d = tmp_path / sub
    d.mkdir()
    for n in names:
        shutil.copy(LEFT / n, d / n)
    return d


def test_no_board_in_any_view_lists_the_files(tmp_path):
    d = tmp_path / "blank"
    d.mkdir()
    for n in ("a.png", "b.png"):
        cv2.imwrite(str(d / n), np.full((48, 64), 90, np.uint8))
    out = tmp_path / "c.toml"
    line = one_line_error(*run("calibrate", "--board", BOARD, "--images", str(d), "--out", str(out))[::2])
    assert "no chessboard:9x6:25 board found in any of the 2 views" in line and "a.png, b.png" in line
    assert not out.exists()


def test_too_few_usable_views(tmp_path):
    d = _copy(tmp_path, ["left01.jpg", "left02.jpg", "left03.jpg"])
    line = one_line_error(*run("calibrate", "--board", BOARD, "--images", str(d),
                               "--out", str(tmp_path / "c.toml"))[::2])
    assert "too few usable views: 3" in line


def test_mixed_image_sizes(tmp_path):
    d = _copy(tmp_path, ["left01.jpg", "left02.jpg", "left03.jpg", "left04.jpg"])
    img = cv2.imread(str(d / "left04.jpg"))
    cv2.imwrite(str(d / "left04.jpg"), cv2.resize(img, (800, 600)))
    line = one_line_error(*run("calibrate", "--board", BOARD, "--images", str(d),
                               "--out", str(tmp_path / "c.toml"))[::2])
    assert "mixed image sizes" in line and "640x480" in line and "800x600" in line


@pytest.mark.parametrize("spec, words", [("charuco:5x7:30:22:DICT_FOO", "unknown ArUco dictionary"),
                                         ("chessboard:9x6", "expected chessboard")])
def test_bad_specs(tmp_path, spec, words):
    line = one_line_error(*run("calibrate", "--board", spec, "--images", str(LEFT),
                               "--out", str(tmp_path / "c.toml"))[::2])
    assert words in line
    line = one_line_error(*run("board", spec, "--out", str(tmp_path / "b.png"))[::2])
    assert words in line
    assert not list(tmp_path.iterdir())


def test_corrupt_file_is_not_overwritten(tmp_path):
    bad = tmp_path / "c.toml"
    bad.write_text("[camera\nwidth = 640\n")
    line = one_line_error(*run("calibrate", "--board", BOARD, "--images", str(LEFT), "--out", str(bad))[::2])
    assert "corrupt calibration file" in line and "--force" in line
    assert bad.read_text() == "[camera\nwidth = 640\n"
    line = one_line_error(*run("calibration", "show", str(bad))[::2])
    assert "corrupt calibration file" in line
    bad.write_text('format = 1\n[camera]\nwidth = 640\nheight = 480\nmatrix = [[1, 0]]\n'
                   'distortion = [0, 0, 0, 0, 0]\nrms_px = 0.1\n')
    line = one_line_error(*run("calibration", "show", str(bad))[::2])
    assert "camera.matrix" in line


def test_other_camera_size_is_not_overwritten(good_file, tmp_path):
    other = tmp_path / "other.toml"
    shutil.copy(good_file, other)
    before = other.read_text()
    d = tmp_path / "small"
    d.mkdir()
    # 6 of the 13 views: a calibration of another size is all the refusal needs (each run calibrates them)
    for n in sorted(p.name for p in LEFT.glob("*.jpg"))[:6]:
        img = cv2.imread(str(LEFT / n))
        cv2.imwrite(str(d / n.replace(".jpg", ".png")), cv2.resize(img, (480, 360), interpolation=cv2.INTER_AREA))
    line = one_line_error(*run("calibrate", "--board", BOARD, "--images", str(d), "--out", str(other))[::2])
    assert "640x480" in line and "480x360" in line and "--force" in line
    assert other.read_text() == before
    assert main(["calibrate", "--board", BOARD, "--images", str(d), "--out", str(other), "--force"]) == 0
    assert "width = 480" in other.read_text()


def test_video_input(tmp_path):
    """Eight of the sample views as a video, each twice: read frame by frame and the copies dropped. All 13 are
    calibrated as stills against OpenCV's own result in tests/calibration/test_opencv.py; eight give fx 533.6 and
    cx 342.4 px here (measured), within 1 px of the bounds' centres."""
    video = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (640, 480))
    assert writer.isOpened()
    for p in sorted(LEFT.glob("*.jpg"))[:8]:
        img = cv2.imread(str(p))
        for _ in range(2):  # each view twice: the second copy is the duplicate pose the run must drop
            writer.write(img)
    writer.release()
    out = tmp_path / "v.toml"
    code, text, _ = run("calibrate", "--board", BOARD, "--images", str(video), "--out", str(out))
    assert code == 0 and "views: 8 of 16 usable" in text and "same board pose as board.avi#0" in text
    from ballplate.calibration.calibfile import read_calibration

    K = read_calibration(out).camera.K
    assert abs(K[0, 0] - 532.8) < 5 and abs(K[0, 2] - 342.5) < 5  # MJPEG re-compression moves it a little


def test_missing_camera_is_one_line(tmp_path):
    line = one_line_error(*run("calibrate", "--board", BOARD, "--camera", "57",
                               "--out", str(tmp_path / "c.toml"))[::2])
    assert "camera 57" in line
    assert not (tmp_path / "c.toml").exists()


def test_plate_only_run_needs_intrinsics(tmp_path):
    line = one_line_error(*run("calibrate", "--board", BOARD, "--plate-images", str(LEFT / "left01.jpg"),
                               "--out", str(tmp_path / "c.toml"))[::2])
    assert "needs intrinsics" in line


def test_report_folder_must_be_a_folder(tmp_path):
    f = tmp_path / "rep"
    f.write_text("x")
    out = tmp_path / "c.toml"
    line = one_line_error(*run("calibrate", "--board", BOARD, "--images", str(LEFT), "--out", str(out),
                               "--report", str(f))[::2])
    assert "not a folder" in line and not out.exists()


def test_size_note_for_another_rig_camera(good_run):
    good_file, printed = good_run
    code, _, err = run("calibration", "show", str(good_file))  # a 640x480 file, a 316x208 rig
    assert code == 2 and "give --rig" in err
    assert "the rig's is 316x208" in printed  # what calibrating those 640x480 views said


@pytest.mark.parametrize("edit, words", [
    (lambda t: t.replace("width = 640", 'width = "640"'), "camera.width"),
    (lambda t: t.replace("rms_px = ", "rms_px = nan #"), "camera.rms_px"),
    (lambda t: t.replace("format = 1", "format = 7"), "format 7"),
    (lambda t: t + '\n[plate]\nrvec = [0, 0, 0]\ntvec_mm = [0, 0, 400]\nrms_px = 0.1\nviews = "two"\n', "plate.views"),
    (lambda t: t + '\n[plate]\nrvec = [0, 0]\ntvec_mm = [0, 0, 400]\nrms_px = 0.1\n', "plate.rvec"),
    (lambda t: t + '\n[points]\nmodel = "spline"\n', "points.model"),
])
def test_bad_fields_are_one_line(good_file, tmp_path, edit, words):
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(good_file.read_text()))
    line = one_line_error(*run("calibration", "show", str(bad))[::2])
    assert words in line
