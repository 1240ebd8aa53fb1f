"""Board specs, detection (chessboard and partial ChArUco views) and printable boards."""

import math

import numpy as np
import pytest

from ballplate.calibration.boards import BoardSpec, Detection, Rejection, detect, render_pattern, write_board_png
from ballplate.calibration.render import render_view, rotation_about
from ballplate.core.errors import CalibrationError

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
DIST = np.array([-0.1, 0.02, 0.0, 0.0, 0.0])


def test_parse_round_trip():
    s = BoardSpec.parse("chessboard:9x6:25")
    assert (s.kind, s.cols, s.rows, s.square_mm) == ("chessboard", 9, 6, 25.0)
    assert str(s) == "chessboard:9x6:25" and s.corner_count == 54 and s.squares == (10, 7)
    c = BoardSpec.parse("charuco:7x5:30:22:dict_6x6_250")
    assert (c.cols, c.rows, c.marker_mm, c.dictionary) == (7, 5, 22.0, "DICT_6X6_250")
    assert str(BoardSpec.parse(str(c))) == str(c) and c.corner_count == 24


@pytest.mark.parametrize("text, words", [
    ("chess:9x6:25", "unknown kind"),
    ("chessboard:9x6", "expected chessboard"),
    ("chessboard:9by6:25", "not COLSxROWS"),
    ("chessboard:9x6:-3", "must be positive"),
    ("chessboard:9x6:abc", "not a number"),
    ("chessboard:2x6:25", "at least 3x3"),
    ("charuco:7x5:30:22", "expected chessboard"),
    ("charuco:7x5:30:35:DICT_6X6_250", "must be smaller"),
    ("charuco:7x5:30:22:DICT_9X9_250", "unknown ArUco dictionary"),
    ("charuco:30x30:30:22:DICT_4X4_50", "has only 50"),
])
def test_malformed_specs_are_one_line_errors(text, words):
    with pytest.raises(CalibrationError) as exc:
        BoardSpec.parse(text)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def _view(spec, shift=(0.0, 0.0), tilt=0.35):
    R = rotation_about([1.0, 0.3, 0.0], tilt)
    t = np.array([shift[0], shift[1], 0.45]) - R @ spec.all_object_points().mean(axis=0)
    img = render_view(spec, K, DIST, (640, 480), R, t, supersample=2, rng=np.random.default_rng(3))
    return img, R, t


def _truth_error(det, R, t):
    import cv2

    uv, _ = cv2.projectPoints(det.object_points, cv2.Rodrigues(R)[0], t, K, DIST)
    return np.abs(uv.reshape(-1, 2) - det.image_points).max()


def test_chessboard_detection_is_subpixel_and_oriented():
    spec = BoardSpec.parse("chessboard:9x6:25")
    img, R, t = _view(spec)
    det = detect(spec, img, "v")
    assert isinstance(det, Detection) and det.count == 54
    # corner 0 is the one next to the black corner square: errors vs truth stay sub-pixel
    assert _truth_error(det, R, t) < 0.25
    flipped = detect(spec, np.ascontiguousarray(img[::-1, ::-1]), "flipped")
    assert isinstance(flipped, Detection)
    # the 180-degree turned image must still start at the black corner (now bottom-right)
    assert flipped.image_points[0, 0] > flipped.image_points[-1, 0]


def test_charuco_full_and_partial_views():
    spec = BoardSpec.parse("charuco:7x5:30:22:DICT_6X6_250")
    img, R, t = _view(spec)
    det = detect(spec, img, "full")
    assert isinstance(det, Detection) and det.count == 24
    assert _truth_error(det, R, t) < 0.5
    img2, R2, t2 = _view(spec, shift=(0.22, 0.0))  # a third of the board out of the frame
    part = detect(spec, img2, "partial")
    assert isinstance(part, Detection) and 6 <= part.count < 24
    assert _truth_error(part, R2, t2) < 0.5


def test_blank_view_is_rejected_with_a_reason():
    blank = np.full((480, 640), 128, np.uint8)
    r = detect(BoardSpec.parse("chessboard:9x6:25"), blank, "blank.png")
    assert isinstance(r, Rejection) and "no 9x6 chessboard" in r.reason
    r = detect(BoardSpec.parse("charuco:7x5:30:22:DICT_6X6_250"), blank, "blank.png")
    assert isinstance(r, Rejection) and "no ChArUco corners" in r.reason


def test_printed_board_is_true_scale(tmp_path):
    from PIL import Image

    spec = BoardSpec.parse("chessboard:9x6:25")
    out = tmp_path / "board.png"
    info = write_board_png(spec, out, dpi=300, margin_mm=10)
    with Image.open(out) as im:
        assert tuple(round(v) for v in im.info["dpi"]) == (300, 300)
        arr = np.asarray(im)
    # 10 x 7 squares of 25 mm plus 10 mm margins, at 300 dpi
    assert abs(arr.shape[1] - (250 + 20) / 25.4 * 300) <= 1
    assert abs(arr.shape[0] - (175 + 20) / 25.4 * 300) <= 1
    m = round(10 / 25.4 * 300)
    row = arr[m + 5, m:arr.shape[1] - m] < 128  # through the first row of squares
    edges = np.flatnonzero(np.diff(row.astype(int)))
    assert len(edges) == 9 and math.isclose(np.diff(edges).mean(), 25 / 25.4 * 300, rel_tol=0.01)
    assert row[0]  # black square at the top-left
    assert info["width_px"] == arr.shape[1]
    # a printed ChArUco board is found by its own detector
    ch = BoardSpec.parse("charuco:5x4:30:20:DICT_4X4_50")
    img = render_pattern(ch, 4.0, margin_mm=10)
    assert isinstance(detect(ch, img, "print"), Detection)


def test_board_png_bad_input(tmp_path):
    spec = BoardSpec.parse("chessboard:9x6:25")
    with pytest.raises(CalibrationError, match="dpi"):
        write_board_png(spec, tmp_path / "b.png", dpi=10)
    with pytest.raises(CalibrationError, match="PNG"):
        write_board_png(spec, tmp_path / "b.jpg")
    assert not list(tmp_path.iterdir())


def _pose(det, K0):
    import cv2

    ok, rvec, tvec = cv2.solvePnP(det.object_points, det.image_points, K0, None)
    assert ok
    return cv2.Rodrigues(rvec)[0], tvec.ravel()


@pytest.fixture(scope="module")
def view_to_turn():
    """(spec, K, R, t, image) of a chessboard view through a lens without distortion, rendered once for both
    cases below (the image is read only)."""
    spec = BoardSpec.parse("chessboard:9x6:25")
    K0 = np.array([[600.0, 0.0, 319.5], [0.0, 600.0, 239.5], [0.0, 0.0, 1.0]])  # centred: the turn is exact
    R = rotation_about([1.0, 0.3, 0.0], 0.3)
    t = np.array([0.01, -0.01, 0.45]) - R @ spec.all_object_points().mean(axis=0)
    img = render_view(spec, K0, np.zeros(5), (640, 480), R, t, supersample=2, rng=np.random.default_rng(3))
    img.flags.writeable = False
    return spec, K0, R, t, img


@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "dim-noisy"])
def test_a_view_turned_by_180_degrees_gives_the_same_board_pose(view_to_turn, noisy):
    """Turning the image by 180 deg is the camera rolled by 180 deg about its axis: the board's pose
    must be the same pose seen from the rolled camera, which needs corner 0 at the black corner
    square in both images. The dim, noisy view (a PixyMon frame's contrast) defeats the classic
    detector and goes through findChessboardCornersSB, which starts at the other end."""
    import cv2

    spec, K0, R, t, img = view_to_turn
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    if noisy:
        noise = np.random.default_rng(1).normal(0.0, 40.0, gray.shape)
        gray = np.clip(gray * 0.5 + 64 + noise, 0, 255).astype(np.uint8)
        assert not cv2.findChessboardCorners(gray, (9, 6))[0]  # this view takes the SB detector
    turned = np.ascontiguousarray(gray[::-1, ::-1])
    a, b = detect(spec, gray, "as seen"), detect(spec, turned, "turned")
    assert isinstance(a, Detection) and isinstance(b, Detection)
    Ra, ta = _pose(a, K0)
    Rb, tb = _pose(b, K0)
    roll = np.diag([-1.0, -1.0, 1.0])  # the camera rolled by 180 deg
    assert np.abs(Ra - R).max() < 0.02 and np.abs(ta - t).max() < 0.002  # the true pose, within 1 deg / 2 mm
    assert np.abs(Rb - roll @ Ra).max() < 0.01
    assert np.abs(tb - roll @ ta).max() < 0.001
