"""Boards with exact expectations: every SPEC rule and message, the board geometry by hand, detection on
the stored image files against their truth (datasets/board1: rendered views of a known camera and pose;
datasets/opencv-chessboard-left: OpenCV's own sample photos) and on printed patterns whose corners are
known to the pixel, and the printable image edge by edge."""

import math
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.calibration import boards
from ballplate.calibration.boards import (BoardSpec, Detection, Rejection, corner_spacing, detect, dictionary_id,
                                          label_board, render_pattern, to_gray, write_board_png)
from ballplate.core.errors import CalibrationError

pytestmark = pytest.mark.exact

DATA = Path(__file__).resolve().parents[2] / "datasets"
BOARD1 = DATA / "board1"
TRUTH = tomllib.loads((BOARD1 / "truth.toml").read_text())
K1 = np.array(TRUTH["camera"]["matrix"])
DIST1 = np.array(TRUTH["camera"]["distortion"])
SPEC1 = BoardSpec.parse(TRUTH["board"])  # chessboard:9x6:30
CHARUCO = BoardSpec.parse("charuco:5x4:30:20:DICT_4X4_50")


def view(name, folder="intrinsics"):
    return cv2.imread(str(BOARD1 / folder / f"{name}.png"), cv2.IMREAD_UNCHANGED)


def truth_corners(name):
    v = TRUTH["views"][name]
    uv, _ = cv2.projectPoints(SPEC1.all_object_points(), np.array(v["rvec"]), np.array(v["tvec_mm"]) / 1000.0,
                              K1, DIST1)
    return uv.reshape(-1, 2)


def spec_error(text):
    with pytest.raises(CalibrationError) as e:
        BoardSpec.parse(text)
    return str(e.value)


# ------------------------------------------------------------------ SPEC strings
USAGE = "expected chessboard:COLSxROWS:SQUARE_MM or charuco:SQUARESXxSQUARESY:SQUARE_MM:MARKER_MM:DICT"


def test_spec_spelling_is_forgiving_and_prints_canonically():
    s = BoardSpec.parse("  ChessBoard: 9 X 6 : 25.50 ")
    assert s == BoardSpec("chessboard", 9, 6, 25.5) and str(s) == "chessboard:9x6:25.5"
    c = BoardSpec.parse("CHARUCO:5x4:30:20.25: dict_4x4_50 ")
    assert c == BoardSpec("charuco", 5, 4, 30.0, 20.25, "DICT_4X4_50")
    assert str(c) == "charuco:5x4:30:20.25:DICT_4X4_50"
    assert str(BoardSpec.parse("chessboard:3x3:1e-3")) == "chessboard:3x3:0.001"


def test_spec_errors_word_for_word():
    assert spec_error("chess:9x6:25") == f"board spec 'chess:9x6:25': unknown kind 'chess'; {USAGE}"
    assert spec_error("chessboard:9x6") == f"board spec 'chessboard:9x6': {USAGE}"
    assert spec_error("chessboard:9x6:25:1") == f"board spec 'chessboard:9x6:25:1': {USAGE}"
    assert spec_error("charuco:5x4:30:20") == f"board spec 'charuco:5x4:30:20': {USAGE}"
    assert spec_error("chessboard:9*6:25") == "board spec 'chessboard:9*6:25': size '9*6' is not COLSxROWS"
    assert spec_error("chessboard:9x6x2:25") == "board spec 'chessboard:9x6x2:25': size '9x6x2' is not COLSxROWS"
    assert spec_error("chessboard:201x3:25") == ("board spec 'chessboard:201x3:25': at most 200 squares or "
                                                 "corners along a side")
    assert spec_error("chessboard:3x201:25").endswith("at most 200 squares or corners along a side")
    assert spec_error("chessboard:2x3:25") == "board spec 'chessboard:2x3:25': need at least 3x3 inner corners"
    assert spec_error("chessboard:3x2:25") == "board spec 'chessboard:3x2:25': need at least 3x3 inner corners"
    for text in ("charuco:2x2:30:20:DICT_4X4_50", "charuco:1x6:30:20:DICT_4X4_50", "charuco:6x1:30:20:DICT_4X4_50"):
        assert spec_error(text) == f"board spec {text!r}: a ChArUco board needs at least 2x2 squares"
    assert spec_error("chessboard:9x6:abc") == "board spec 'chessboard:9x6:abc': square size 'abc' is not a number (mm)"
    for bad in ("0", "-3", "inf", "nan"):
        assert spec_error(f"chessboard:9x6:{bad}") == (f"board spec 'chessboard:9x6:{bad}': square size must be "
                                                       f"positive, got {bad}")
    assert spec_error("charuco:5x4:30:x:DICT_4X4_50") == ("board spec 'charuco:5x4:30:x:DICT_4X4_50': marker size "
                                                          "'x' is not a number (mm)")
    assert spec_error("charuco:5x4:30:0:DICT_4X4_50") == ("board spec 'charuco:5x4:30:0:DICT_4X4_50': marker size "
                                                          "must be positive, got 0")
    assert spec_error("charuco:5x4:30:30:DICT_4X4_50") == ("board spec 'charuco:5x4:30:30:DICT_4X4_50': marker "
                                                           "(30.0 mm) must be smaller than the square (30.0 mm)")
    assert spec_error("charuco:11x10:30:20:DICT_4X4_50") == ("board spec 'charuco:11x10:30:20:DICT_4X4_50': 55 "
                                                             "markers needed but DICT_4X4_50 has only 50")


def test_spec_limits_are_inclusive():
    assert BoardSpec.parse("chessboard:200x3:1").cols == 200
    assert BoardSpec.parse("chessboard:3x200:1").rows == 200
    assert BoardSpec.parse("chessboard:3x3:1").corner_count == 9
    assert BoardSpec.parse("charuco:2x3:30:20:DICT_4X4_50").corner_count == 2
    assert BoardSpec.parse("charuco:3x2:30:29.9:DICT_4X4_50").marker_mm == 29.9
    assert BoardSpec.parse("charuco:10x10:30:20:DICT_4X4_50").rows == 10  # 50 markers of 50
    assert BoardSpec.parse("charuco:200x2:30:20:DICT_4X4_250").cols == 200  # 200 markers of 250
    assert BoardSpec.parse("charuco:20x20:30:20:DICT_ARUCO_ORIGINAL").dictionary == "DICT_ARUCO_ORIGINAL"


def test_dictionary_names():
    assert dictionary_id("DICT_4X4_50") == cv2.aruco.DICT_4X4_50
    assert dictionary_id(" dict_6x6_250 ") == cv2.aruco.DICT_6X6_250
    assert dictionary_id("DICT_APRILTAG_16h5") == cv2.aruco.DICT_APRILTAG_16H5
    for bad in ("DICT_9X9_250", "getPredefinedDictionary", "4X4_50"):
        with pytest.raises(CalibrationError) as e:
            dictionary_id(bad)
        msg = str(e.value)
        assert msg.startswith(f"unknown ArUco dictionary {bad!r} (known: DICT_4X4_100, DICT_4X4_1000, ")
        assert msg.endswith(", DICT_ARUCO_ORIGINAL)")
        assert "DICT_APRILTAG_16H5, DICT_APRILTAG_25H9" in msg and "16h5" not in msg  # the upper-case names only


# ------------------------------------------------------------------ geometry
def test_board_geometry_by_hand():
    s = BoardSpec.parse("chessboard:4x3:20")
    assert s.square == 0.02 and s.squares == (5, 4) and s.size_mm == (100.0, 80.0) and s.corner_count == 12
    assert s.texture_origin_mm() == (20.0, 20.0) and not s.symmetric
    pts = s.all_object_points()
    assert pts.dtype == np.float64 and pts.shape == (12, 3)
    assert pts[:5].tolist() == [[0, 0, 0], [0.02, 0, 0], [0.04, 0, 0], [0.06, 0, 0], [0, 0.02, 0]]
    assert pts[-1] == pytest.approx([0.06, 0.04, 0.0], abs=1e-15)
    assert BoardSpec.parse("chessboard:4x4:20").symmetric and BoardSpec.parse("chessboard:9x7:20").symmetric
    c = CHARUCO
    assert c.square == 0.03 and c.squares == (5, 4) and c.size_mm == (150.0, 120.0) and c.corner_count == 12
    assert c.texture_origin_mm() == (0.0, 0.0) and not c.symmetric
    cp = c.all_object_points()
    assert cp.dtype == np.float64 and cp.shape == (12, 3)
    want = [[0.03 * (i + 1), 0.03 * (j + 1), 0.0] for j in range(3) for i in range(4)]  # inner corners, row by row
    assert cp == pytest.approx(np.array(want), abs=1e-7)


def test_the_opencv_board_object():
    b = CHARUCO.cv_board()
    assert b.getChessboardSize() == (5, 4)
    assert b.getSquareLength() == pytest.approx(0.03) and b.getMarkerLength() == pytest.approx(0.02)
    assert b.getDictionary().markerSize == 4 and len(b.getIds()) == 10
    assert BoardSpec.parse("charuco:5x4:30:20:DICT_6X6_250").cv_board().getDictionary().markerSize == 6
    with pytest.raises(CalibrationError) as e:
        SPEC1.cv_board()
    assert str(e.value) == "a chessboard has no OpenCV board object"


# ------------------------------------------------------------------ grey images
def test_to_gray_takes_grey_bgr_and_bgra():
    g = view("view00")
    assert to_gray(g) is g
    bgr = np.dstack([g, g // 2, g // 3])
    want = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    assert np.array_equal(to_gray(bgr), want)
    bgra = np.dstack([bgr, np.full_like(g, 7)])
    assert np.array_equal(to_gray(bgra), want)
    assert not np.array_equal(to_gray(np.ascontiguousarray(bgr[..., ::-1])), want)  # BGR, not RGB


def test_a_pixel_type_other_than_8_bit_is_rejected_by_name():
    g = view("view00")
    r = detect(SPEC1, g.astype(np.uint16) * 256, "deep.png")
    assert r == Rejection("deep.png", "unsupported pixel type uint16")
    assert detect(SPEC1, g.astype(np.float32), "f").reason == "unsupported pixel type float32"
    assert detect(SPEC1, [[0, 1], [2, 3]], "list").reason == "unsupported pixel type int64"


# ------------------------------------------------------------------ chessboard detection on image files
@pytest.mark.parametrize("name", ["view00", "view06", "view01", "view29"])  # classic detector; the last two the SB one
def test_board1_corners_are_subpixel_and_start_at_the_black_square(name):
    img = view(name)
    det = detect(SPEC1, img, name)
    assert isinstance(det, Detection) and det.name == name and det.image_size == (316, 208)
    assert det.count == 54 and det.image_points.shape == (54, 2) and det.image_points.dtype == np.float64
    assert np.array_equal(det.ids, np.arange(54)) and np.array_equal(det.object_points, SPEC1.all_object_points())
    # the rendered truth: sub-pixel everywhere (measured at most 0.10 px on these views); in the wrong order
    # (from the other end) the corners would be off by most of the board
    err = np.linalg.norm(det.image_points - truth_corners(name), axis=1)
    assert err.max() < 0.15
    same = detect(SPEC1, cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), name)
    assert np.array_equal(same.image_points, det.image_points)


@pytest.mark.parametrize("name", ["view00", "view29"])
def test_a_view_turned_by_180_degrees_still_starts_at_the_black_square(name):
    img = view(name)
    det = detect(SPEC1, img, "a")
    turned = detect(SPEC1, np.ascontiguousarray(img[::-1, ::-1]), "b")
    # a pixel (u, v) of the turned image is (315 - u, 207 - v) of the original; same corner, same index
    back = np.array([315.0, 207.0]) - turned.image_points
    assert np.abs(back - det.image_points).max() < 0.02


def test_views_that_cannot_be_used_say_why():
    assert detect(SPEC1, view("view19"), "view19.png") == Rejection("view19.png", "no 9x6 chessboard found")
    r = detect(BoardSpec.parse("chessboard:8x6:30"), view("view26"), "view26.png")
    assert r == Rejection("view26.png", "a larger chessboard is in view (9x6 inner corners, not 8x6): check the "
                                        "--board spec")
    blank = np.full((208, 316), 128, np.uint8)
    assert detect(SPEC1, blank) == Rejection("", "no 9x6 chessboard found")  # unnamed
    assert detect(SPEC1, view("view00")).name == ""
    # a 9x5 spec on the 9x6 board: OpenCV's sample photo, and two low-resolution board1 views where the
    # quick search with CALIB_CB_FAST_CHECK missed the larger board (their 9x5 corners were accepted)
    for img, name in ((cv2.imread(str(DATA / "opencv-chessboard-left" / "left08.jpg"), cv2.IMREAD_GRAYSCALE),
                       "left08.jpg"), (view("view02"), "view02.png"), (view("view08"), "view08.png")):
        r = detect(BoardSpec.parse("chessboard:9x5:30"), img, name)
        assert r == Rejection(name, "a larger chessboard is in view (9x6 inner corners, not 9x5): check the "
                                    "--board spec")


def test_a_wrong_spec_is_caught_on_underexposed_views_by_either_thresholding():
    # board1's views underexposed: at 60 % view02 hides its 9x6 board from the adaptive search but not from
    # the plain one, view04 its 9x6 from the plain one only (a 9x5 / 8x6 spec was accepted with one of them);
    # at 80 % view02 hides it from adaptive thresholding with or without normalising, not from the plain one
    def dim(name, exposure):
        return (view(name).astype(np.float64) * exposure).astype(np.uint8)

    for name, exposure, wrong in (("view02", 0.6, "chessboard:9x5:30"), ("view04", 0.6, "chessboard:8x6:30"),
                                  ("view02", 0.8, "chessboard:9x5:30")):
        r = detect(BoardSpec.parse(wrong), dim(name, exposure), name)
        spec = BoardSpec.parse(wrong)
        assert r == Rejection(name, f"a larger chessboard is in view (9x6 inner corners, not {spec.cols}x"
                                    f"{spec.rows}): check the --board spec")
        # the right spec on the same dim view is still found, with no false larger board
        assert isinstance(detect(SPEC1, dim(name, exposure), name), Detection)


def opencv_recipe(gray, size):
    """OpenCV's own calibration sample: findChessboardCorners, then cornerSubPix (5, 5) to 0.001 px."""
    found, c = cv2.findChessboardCorners(gray, size)
    assert found
    c = c.astype(np.float32)
    cv2.cornerSubPix(gray, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 0.001))
    return c.reshape(-1, 2).astype(np.float64)


def outer_square_mean(gray, p0, p_across, p_down):
    """Mean grey of the square diagonally outside corner p0 (the grid stepped back half a square each way)."""
    q = p0 - 0.5 * (p_across - p0) - 0.5 * (p_down - p0)
    u, v = int(round(q[0])), int(round(q[1]))
    return float(gray[v - 1:v + 2, u - 1:u + 2].mean())


def test_opencv_sample_photo_with_a_false_larger_board():
    # on left13 the quick search also "finds" a 10x6 board running along the outer edge: not a real one
    gray = cv2.imread(str(DATA / "opencv-chessboard-left" / "left13.jpg"), cv2.IMREAD_GRAYSCALE)
    spec = BoardSpec.parse("chessboard:9x6:25")
    det = detect(spec, gray, "left13.jpg")
    assert isinstance(det, Detection) and det.count == 54 and det.image_size == (640, 480)
    ref = opencv_recipe(gray, (9, 6))
    if np.linalg.norm(ref[0] - det.image_points[0]) > 5:
        ref = ref[::-1]
    assert np.array_equal(ref, det.image_points)  # the same corners as OpenCV's recipe, to the bit
    g = det.image_points.reshape(6, 9, 2)
    first = outer_square_mean(gray, g[0, 0], g[0, 1], g[1, 0])
    last = outer_square_mean(gray, g[-1, -1], g[-1, -2], g[-2, -1])
    assert first < 80 and last > 120 and last - first > 80  # black outside corner 0, white outside the last


def test_a_symmetric_board_keeps_opencvs_order():
    # 4 x 4 inner corners: a half turn maps the board onto itself, no end is "first"
    spec = BoardSpec.parse("chessboard:4x4:10")
    img = render_pattern(spec, 4.0, margin_mm=10)
    warped = cv2.warpPerspective(img, np.array([[1.0, 0.08, 20.0], [-0.06, 1.0, 30.0], [0.0003, 0.0, 1.0]]),
                                 (320, 320), flags=cv2.INTER_AREA, borderValue=255)
    turned = np.ascontiguousarray(warped[::-1, ::-1])
    for g in (warped, turned):
        det = detect(spec, g, "s")
        assert np.array_equal(det.image_points, opencv_recipe(g, (4, 4)))


def test_a_printed_board_cut_through_its_corner_square():
    # the frame cuts the black corner square (its centre, where the orientation probe looks, stays in):
    # still found, corner 0 still at it, the corners OpenCV's recipe gives
    img = render_pattern(SPEC1, 2.0, margin_mm=10)  # 9x6 inner corners, 60 px squares, margin 20 px
    crop = np.ascontiguousarray(img[35:, 35:])  # the black square [20, 80) px now starts at -15
    det = detect(SPEC1, crop, "cut")
    assert isinstance(det, Detection)
    assert np.array_equal(det.image_points, opencv_recipe(crop, (9, 6)))
    assert det.image_points[0] == pytest.approx([44.5, 44.5], abs=0.05)
    full = detect(SPEC1, img, "whole")  # uncut: corner 0 at the top-left
    assert full.image_points[0] == pytest.approx([79.5, 79.5], abs=0.05)


@pytest.mark.parametrize("name,turn,crop", [
    ("view29", False, (slice(None), slice(0, 296))),  # 20 px off the right: 1.5 squares out of corner 0 is off it
    ("view01", False, (slice(0, 152), slice(None))),  # 56 px off the bottom
    ("view29", True, (slice(None), slice(30, None))),  # turned, 30 px off the left: a probe on the first column
])
def test_orientation_of_a_board_the_frame_cuts_close(name, turn, crop):
    # views the sector detector finds from the white end: the four probes round the first corner decide the
    # turn even when the frame cuts the board a square and a half out from that corner
    img = view(name)
    truth = truth_corners(name)
    if turn:
        img = np.ascontiguousarray(img[::-1, ::-1])
        truth = np.array([315.0, 207.0]) - truth
    cut = np.ascontiguousarray(img[crop])
    truth = truth - np.array([crop[1].start or 0, crop[0].start or 0])
    det = detect(SPEC1, cut, name)
    assert isinstance(det, Detection)
    assert np.linalg.norm(det.image_points - truth, axis=1).max() < 0.15


ORIENT = BoardSpec.parse("chessboard:4x3:10")  # 5 x 4 printed squares; 4 + 3 odd: one end is the first


def orient_print():
    """ORIENT printed at 2 px/mm with a 20 px margin, and its corners in order (corner 0 by the black corner
    square, inner corner (i, j) at 20 + 20 (i + 1) - 0.5 px), a quarter pixel off as a detector leaves them."""
    img = render_pattern(ORIENT, 2.0, margin_mm=10)
    pts = np.array([[20 + 20 * (i + 1) - 0.25, 20 + 20 * (j + 1) - 0.25] for j in range(3) for i in range(4)])
    return img, pts


def repainted(img, a, b):
    """The print with its square ``a`` across, ``b`` down (black when a + b is even) in the other colour."""
    out = img.copy()
    sq = (slice(20 + 20 * b, 40 + 20 * b), slice(20 + 20 * a, 40 + 20 * a))
    out[sq] = 255 - out[sq]
    return out


def test_one_misread_square_of_the_four_round_the_first_corner_is_outvoted():
    # the vote reads the square outside corner 0 and the three inside it (black, white, white, black
    # from the black end; white, black, black, white from the other): a glare spot or a smudge on any
    # one of them leaves three against one, and the order comes out right from either end
    img, pts = orient_print()
    ends = ((pts, [(0, 0), (1, 0), (0, 1), (1, 1)]), (pts[::-1], [(4, 3), (3, 3), (4, 2), (3, 2)]))
    for given, squares in ends:
        assert np.array_equal(boards._orient_chessboard(ORIENT, img, given.copy()), pts)
        for a, b in squares:
            assert np.array_equal(boards._orient_chessboard(ORIENT, repainted(img, a, b), given.copy()), pts)


def test_squares_that_tell_nothing_leave_the_order_as_found():
    img, pts = orient_print()
    grey = np.full(img.shape, 128, np.uint8)
    # two of the four misread, outside the corner and beside it: two against two
    for given, (a, b, c, d) in ((pts, (0, 0, 1, 0)), (pts[::-1], (4, 3, 3, 3))):
        assert np.array_equal(boards._orient_chessboard(ORIENT, grey, given.copy()), given)
        tie = repainted(repainted(img, a, b), c, d)
        assert np.array_equal(boards._orient_chessboard(ORIENT, tie, given.copy()), given)


def test_a_probe_on_the_first_row_or_column_of_the_image_is_read():
    # the print turned by 180 degrees (its black corner square bottom right) and cut 29 px from the top,
    # the corners given from the white end: the probe outside that corner, at v = 29.25 - 29, reads row 0
    img, pts = orient_print()
    turned = np.array([139.0, 119.0]) - pts  # corner 0 still by the black square
    cut = np.ascontiguousarray(img[::-1, ::-1][29:])
    given = turned[::-1] - [0.0, 29.0]
    assert given[0] - [10.0, 10.0] == pytest.approx([29.25, 0.25])  # the probe, half a square out each way
    assert np.array_equal(boards._orient_chessboard(ORIENT, cut, given.copy()), turned - [0.0, 29.0])
    # and with the last corner's squares cut off too, so that corner 0's alone decide: on the first row, on the
    # first column (the probe outside the last corner at v = 60.25 or u = 80.25, one past the cut's edge)
    for rows, cols in ((slice(29, 89), slice(None)), (slice(None), slice(29, 109)), (slice(29, 89), slice(29, 109))):
        off = np.array([cols.start or 0.0, rows.start or 0.0])
        cut = np.ascontiguousarray(img[::-1, ::-1][rows, cols])
        got = boards._orient_chessboard(ORIENT, cut, turned[::-1] - off)
        assert np.array_equal(got, turned - off)


def test_where_the_frame_cuts_a_square_round_corner_0_the_last_corner_decides():
    # cut 31 px off the top and left, the probe outside corner 0 is at (-1.25, -1.25): the four round the last
    # corner decide; cut 31 px off the right and bottom, the same for the other end; both cut: as found
    img, pts = orient_print()
    for cut, off in ((img[31:, 31:], 31.0), (img[:89, :109], 0.0)):
        for given in (pts - off, (pts - off)[::-1]):
            got = boards._orient_chessboard(ORIENT, np.ascontiguousarray(cut), given.copy())
            assert np.array_equal(got, pts - off)
    both = np.ascontiguousarray(img[31:89, 31:109])
    for given in (pts - 31.0, (pts - 31.0)[::-1]):
        assert np.array_equal(boards._orient_chessboard(ORIENT, both, given.copy()), given)


def test_a_probe_out_of_the_frame_on_one_side_only_is_not_read():
    # the probe outside corner 0 two pixels and more beyond one edge but within the other: its window is empty
    # (or wraps round the image), so the last corner's squares decide; given from the white end, each way
    img, pts = orient_print()
    turned = np.array([139.0, 119.0]) - pts
    above = np.ascontiguousarray(img[::-1, ::-1][32:])  # the probe at v = 29.25 - 32, u = 29.25
    assert np.array_equal(boards._orient_chessboard(ORIENT, above, turned[::-1] - [0.0, 32.0]), turned - [0.0, 32.0])
    below = np.ascontiguousarray(img[:88])  # from the white end: the probe at v = 89.75, u = 109.75 (< 140)
    assert np.array_equal(boards._orient_chessboard(ORIENT, below, pts[::-1].copy()), pts)


def test_a_view_cut_within_half_a_square_of_corner_0_starts_at_the_black_square():
    # board1's view05 turned and cut 40 px off the top: the detector starts at the white end, and the square
    # outside that corner is cut off (its probe at v = -1.4): the last corner's squares give the turn
    img = np.ascontiguousarray(view("view05")[::-1, ::-1][40:])
    truth = np.array([315.0, 207.0]) - truth_corners("view05") - [0.0, 40.0]
    det = detect(SPEC1, img, "view05")
    assert isinstance(det, Detection)
    assert np.linalg.norm(det.image_points - truth, axis=1).max() < 0.15


def test_printed_chessboard_corners_to_the_pixel():
    # a printed 9x6 board at 2 px/mm with a 20 px margin: inner corner (i, j) is at 20 + 60 (i + 1) - 0.5
    img = render_pattern(SPEC1, 2.0, margin_mm=10)
    for g in (img, np.ascontiguousarray(img[::-1, ::-1])):
        det = detect(SPEC1, g, "print")
        want = np.array([[20 + 60 * (i + 1) - 0.5, 20 + 60 * (j + 1) - 0.5] for j in range(6) for i in range(9)])
        if g is not img:
            want = np.array([g.shape[1] - 1, g.shape[0] - 1]) - want  # turned: the black corner is bottom right
        assert np.abs(det.image_points - want).max() < 0.02


def test_small_squares_get_a_smaller_refinement_window(monkeypatch):
    windows = []
    real = cv2.cornerSubPix

    def spy(gray, corners, win, zero, criteria):
        windows.append((tuple(win), tuple(criteria)))
        return real(gray, corners, win, zero, criteria)

    monkeypatch.setattr(cv2, "cornerSubPix", spy)
    spec = BoardSpec.parse("chessboard:9x6:10")
    for ppm, want in ((2.0, (5, 5)), (0.7, (3, 3))):  # squares of 20 px; of 7 px
        img = render_pattern(spec, ppm, margin_mm=10)
        assert isinstance(detect(spec, cv2.resize(img, None, fx=1.0, fy=1.0), "w"), Detection)
        assert windows[-1] == (want, (3, 100, 0.001))


def test_corner_spacing_and_the_window_rule():
    grid = np.array([[0, 0], [4, 0], [8, 0], [0, 3], [4, 3], [8, 3]], float)
    assert corner_spacing(grid, 3) == 3.0
    assert corner_spacing(np.array([[0, 0], [5, 0], [9, 0]], float), 3) == 4.0  # one row: along it only
    tall = np.array([[0, 0], [10, 0], [0, 6], [10, 6], [0, 16], [10, 16]], float)
    assert corner_spacing(tall, 2) == 6.0
    diag = np.array([[0, 0], [1, 1], [0, 2], [1, 3]], np.float32)  # single-precision corners, as OpenCV gives
    assert corner_spacing(diag, 2) == math.sqrt(2)  # in double precision
    for spacing, half in ((20.0, 5), (10.0, 5), (9.0, 4), (7.0, 3), (5.0, 2), (3.0, 2), (1.0, 2)):
        pts = np.array([[0, 0], [spacing, 0], [0, spacing], [spacing, spacing]], np.float32).reshape(-1, 1, 2)
        assert boards._subpix_window(pts, 2) == (half, half)


def test_saddle_samples_round_to_pixels_and_clip_to_the_frame():
    rng = np.random.default_rng(7)
    gray = rng.integers(0, 256, (12, 14), dtype=np.uint8)
    # a 2 x 3 grid reaching every edge; along a row the step is (6, 0), down (0, 10), so the four samples
    # of a point are 0.3 * ((6, 0) +- (0, 10)) away: (+-1.8, +-3)
    grid = np.array([[[0.0, 0.0], [6.0, 0.0], [12.0, 0.0]], [[0.0, 10.0], [6.0, 10.0], [12.0, 10.0]]])

    def px(u, v):  # nearest pixel, clipped to the frame
        return float(gray[min(max(int(np.rint(v)), 0), 11), min(max(int(np.rint(u)), 0), 13)])

    want = np.zeros((2, 3))
    for j in range(2):
        for i in range(3):
            u, v = grid[j, i]
            pp, mm = px(u + 1.8, v + 3.0), px(u - 1.8, v - 3.0)
            pm, mp = px(u + 1.8, v - 3.0), px(u - 1.8, v + 3.0)
            want[j, i] = abs((pp + mm) - (pm + mp)) / 2
    assert np.array_equal(boards._saddle(gray, grid), want)
    assert boards._saddle(gray, grid.astype(np.float32)).dtype == np.float64


def painted_grid(inner_contrast):
    """A 3 x 3 grid of points 100 px apart on grey: a hard 2 x 2 checker under each outer point, and one of
    the given contrast under the centre one (40 px squares: the samples are 30 px away diagonally)."""
    img = np.full((300, 300), 128, np.uint8)
    grid = np.array([[[50.0 + 100 * i, 50.0 + 100 * j] for i in range(3)] for j in range(3)])
    for j in range(3):
        for i in range(3):
            u, v = int(grid[j, i, 0]), int(grid[j, i, 1])
            lo, hi = (0, 255) if (i, j) != (1, 1) else (128, 128 + inner_contrast)
            img[v - 40:v, u - 40:u] = img[v:v + 40, u:u + 40] = lo
            img[v - 40:v, u:u + 40] = img[v:v + 40, u - 40:u] = hi
    return img, grid


def test_outer_lines_rule_against_the_inner_median():
    img, grid = painted_grid(0)  # no contrast at the centre: inner median 0
    s = boards._saddle(img, grid)
    assert s[1, 1] == 0.0 and s[0, 0] == 255.0
    assert not boards._outer_lines_are_corners(img, grid)  # nothing inside to compare with
    img, grid = painted_grid(1)  # the faintest inner saddle, 1: every outer line beats half of it
    assert boards._saddle(img, grid)[1, 1] == 1.0
    assert boards._outer_lines_are_corners(img, grid)


def test_saddle_strength_of_grid_points_on_a_printed_board():
    # a 4x4-square board of 100 px squares in a 100 px white margin: inner corners are full saddles (255),
    # a point on the board's outline sees one square and three of margin (127.5) or white only (0)
    spec = BoardSpec.parse("chessboard:3x3:10")
    img = render_pattern(spec, 10.0, margin_mm=10)
    inner = np.array([[[100 + 100 * i - 0.5, 100 + 100 * j - 0.5] for i in range(1, 4)] for j in range(1, 4)])
    assert np.array_equal(boards._saddle(img, inner), np.full((3, 3), 255.0))
    wide = np.array([[[100 + 100 * i - 0.5, 100 + 100 * j - 0.5] for i in range(5)] for j in range(5)])
    s = boards._saddle(img, wide)
    assert s[1:4, 1:4].tolist() == [[255.0] * 3] * 3
    assert s[0].tolist() == [127.5, 127.5, 127.5, 127.5, 0.0] and s[4].tolist() == [0.0, 127.5, 127.5, 127.5, 127.5]
    assert s[:, 0].tolist() == [127.5, 127.5, 127.5, 127.5, 0.0]
    row = boards._saddle(img, inner[1:2])  # one row: no step down the grid, every sample on the row's line
    assert row.shape == (1, 3) and np.array_equal(row, np.zeros((1, 3)))
    assert boards._outer_lines_are_corners(img, inner)
    assert not boards._outer_lines_are_corners(img, wide)
    assert not boards._outer_lines_are_corners(np.full_like(img, 200), inner)  # no contrast at all
    assert boards._outer_lines_are_corners(img, inner[:2])  # two rows: every point counts as inner
    off = inner.copy()
    off[0, :, 1] -= 200  # the first row moved off the board: its points are no corners
    assert not boards._outer_lines_are_corners(img, off)
    for rows, cols in ((slice(-1, None), slice(None)), (slice(None), slice(-1, None))):  # the last row; column
        off = wide[1:4, 1:4].copy()
        off[rows, cols] += 50  # to the squares' centres: no longer on corners, the rest of the grid still is
        assert not boards._outer_lines_are_corners(img, off)
    # three rows: the middle row alone is "inner" (255), so an outline of 127.5 does not beat half of it;
    # the median of all would be 127.5 and let it through
    assert not boards._outer_lines_are_corners(img, wide[:3])
    assert not boards._outer_lines_are_corners(img, wide[:, :3])  # three columns, the same
    two_cols = wide[1:4, 1:3].copy()
    two_cols[:, 1] += 50  # second column off the corners: inner is the median of all points
    assert boards._outer_lines_are_corners(img, wide[1:4, 1:3]) and not boards._outer_lines_are_corners(img, two_cols)


# ------------------------------------------------------------------ ChArUco detection
def charuco_print():
    return render_pattern(CHARUCO, 4.0, margin_mm=10)  # 120 px squares, 40 px margin


def charuco_truth(ids, H=np.eye(3)):
    pts = CHARUCO.all_object_points()[ids, :2] * 1000.0 * 4.0 + 40.0 - 0.5
    return cv2.perspectiveTransform(pts.reshape(-1, 1, 2), H).reshape(-1, 2)


def test_charuco_print_and_a_perspective_view():
    img = charuco_print()
    det = detect(CHARUCO, img, "print")
    assert isinstance(det, Detection) and det.count == 12 and det.image_size == (680, 560) and det.name == "print"
    assert np.array_equal(det.ids, np.arange(12)) and det.ids.dtype.kind == "i" and det.image_points.dtype == np.float64
    assert np.array_equal(det.object_points, CHARUCO.all_object_points())
    assert np.abs(det.image_points - charuco_truth(det.ids)).max() < 0.01
    H = np.array([[0.8, 0.1, 30.0], [-0.05, 0.75, 20.0], [0.0002, 0.0001, 1.0]])
    warped = cv2.warpPerspective(img, H, (640, 480), flags=cv2.INTER_AREA, borderValue=255)
    det = detect(CHARUCO, cv2.cvtColor(warped, cv2.COLOR_GRAY2BGR), "warped")
    assert det.count == 12 and np.abs(det.image_points - charuco_truth(det.ids, H)).max() < 0.2  # measured 0.11


def test_a_partial_charuco_view_keeps_its_own_corners():
    img = charuco_print()[:, :460]  # the right two columns of squares out of the frame
    det = detect(CHARUCO, img, "part")
    assert isinstance(det, Detection) and 6 <= det.count < 12
    assert set(det.ids.tolist()) <= {0, 1, 4, 5, 8, 9, 2, 6, 10}
    assert np.array_equal(det.object_points, CHARUCO.all_object_points()[det.ids])
    assert np.abs(det.image_points - charuco_truth(det.ids)).max() < 0.01


def test_charuco_views_that_cannot_be_used_say_why():
    blank = np.full((300, 400), 128, np.uint8)
    assert detect(CHARUCO, blank, "b") == Rejection("b", "no ChArUco corners found (0 markers of DICT_4X4_50 seen)")
    few = charuco_print()[:420, :420]
    assert detect(CHARUCO, few, "few") == Rejection("few", "only 4 ChArUco corners (need 6)")
    other = BoardSpec.parse("charuco:5x4:30:20:DICT_6X6_250")
    r = detect(other, charuco_print(), "other")
    assert isinstance(r, Rejection) and r.reason.startswith("no ChArUco corners found (") and "DICT_6X6_250" in r.reason
    long = BoardSpec.parse("charuco:8x4:30:20:DICT_4X4_50")
    strip = render_pattern(long, 4.0, margin_mm=10)[:300]  # one row of 7 corners
    assert detect(long, strip, "strip") == Rejection("strip", "ChArUco corners are collinear")
    only_markers = render_pattern(long, 4.0, margin_mm=10)[100:340]
    r = detect(long, only_markers, "m")
    assert r == Rejection("m", "no ChArUco corners found (4 markers of DICT_4X4_50 seen)")


# ------------------------------------------------------------------ printing
def test_chessboard_pattern_edges_by_hand():
    # 4x4 squares of 10 mm at 1.25 px/mm: edges at round(12.5 k) = 0, 12, 25, 38, 50 (halves to even)
    spec = BoardSpec.parse("chessboard:3x3:10")
    img = render_pattern(spec, 1.25)
    assert img.shape == (50, 50) and img.dtype == np.uint8
    edges = [0, 12, 25, 38, 50]
    want = np.full((50, 50), 255, np.uint8)
    for j in range(4):
        for i in range(4):
            if (i + j) % 2 == 0:
                want[edges[j]:edges[j + 1], edges[i]:edges[i + 1]] = 0
    assert np.array_equal(img, want)
    framed = render_pattern(spec, 1.25, margin_mm=4.0)  # 5 px of white round it
    assert framed.shape == (60, 60) and np.array_equal(framed[5:55, 5:55], want)
    assert (framed[:5] == 255).all() and (framed[:, :5] == 255).all() and (framed[55:] == 255).all()
    assert np.array_equal(render_pattern(spec, 1.25, margin_mm=0.3), want)  # under half a pixel: no margin
    one = render_pattern(spec, 1.25, margin_mm=0.8)  # one pixel
    assert one.shape == (52, 52) and np.array_equal(one[1:51, 1:51], want) and (one[0] == 255).all()


def test_uneven_pattern_keeps_its_total_size():
    spec = BoardSpec.parse("chessboard:4x3:7.3")  # 5 x 4 squares of 7.3 mm at 3 px/mm: 109.5 x 87.6 px
    img = render_pattern(spec, 3.0)
    assert img.shape == (88, 110)  # round(87.6), round(109.5) (halves to even)
    row = img[3] < 128
    assert np.flatnonzero(np.diff(row.astype(int))).tolist() == [21, 43, 65, 87]  # edges at 22, 44, 66, 88
    col = img[:, 3] < 128
    assert np.flatnonzero(np.diff(col.astype(int))).tolist() == [21, 43, 65]


def test_charuco_pattern_is_opencvs_image():
    img = render_pattern(CHARUCO, 2.0, margin_mm=5.0)
    inner = CHARUCO.cv_board().generateImage((300, 240), marginSize=0, borderBits=1)
    assert img.shape == (260, 320) and np.array_equal(img[10:250, 10:310], inner)
    assert (img[:10] == 255).all() and (img[:, :10] == 255).all()


def test_pattern_size_limits():
    spec = BoardSpec.parse("chessboard:9x6:25")
    with pytest.raises(CalibrationError) as e:
        render_pattern(spec, 0.04)  # 10 x 7 px for 10 x 7 squares
    assert str(e.value) == "resolution too low: 1 dpi gives a 10x7 px board"
    assert render_pattern(spec, 0.08).shape == (14, 20)  # two pixels a square: just enough
    tall, wide = BoardSpec.parse("chessboard:3x6:10"), BoardSpec.parse("chessboard:6x3:10")  # 4 x 7, 7 x 4 squares
    assert render_pattern(tall, 0.2).shape == (14, 8) and render_pattern(wide, 0.2).shape == (8, 14)
    for spec, size in ((tall, "8x13"), (wide, "13x8")):  # one side a pixel short is enough to refuse
        with pytest.raises(CalibrationError) as e:
            render_pattern(spec, 0.192)
        assert str(e.value) == f"resolution too low: 5 dpi gives a {size} px board"
    with pytest.raises(CalibrationError) as e:
        render_pattern(BoardSpec.parse("chessboard:9x6:1"), 0.45)
    assert str(e.value) == "resolution too low: 11 dpi gives a 4x3 px board"  # 0.45 px/mm = 11.43 dpi
    big = BoardSpec.parse("chessboard:199x199:100")  # 200 x 200 squares of 100 mm = 20 m
    with pytest.raises(CalibrationError) as e:
        render_pattern(big, 1.0001)
    assert str(e.value) == ("board image would be 20002x20002 px (400 Mpx); lower --dpi or the square size "
                            "(at most 400 Mpx)")
    with pytest.raises(CalibrationError) as e:  # 17994 x 22313 px = 401.500122 Mpx: rounded to 402
        render_pattern(BoardSpec.parse("chessboard:149x185:100"), 1.1996)
    assert str(e.value).startswith("board image would be 17994x22313 px (402 Mpx); ")


def test_pattern_pixel_limit_is_inclusive(monkeypatch):
    spec = BoardSpec.parse("chessboard:3x3:10")  # 40 x 40 mm
    monkeypatch.setattr(boards, "MAX_RENDER_PIXELS", 2_500_001)
    assert render_pattern(spec, 0.5).shape == (20, 20)
    monkeypatch.setattr(boards, "MAX_RENDER_PIXELS", 400)
    assert render_pattern(spec, 0.5).shape == (20, 20)  # exactly the limit
    assert render_pattern(spec, 0.51).shape == (20, 20)  # 20.4 px: still 20
    with pytest.raises(CalibrationError) as e:
        render_pattern(spec, 0.53)  # 21 x 21 = 441 px
    assert str(e.value) == ("board image would be 21x21 px (0 Mpx); lower --dpi or the square size "
                            "(at most 0 Mpx)")
    monkeypatch.setattr(boards, "MAX_RENDER_PIXELS", 2_500_001)
    with pytest.raises(CalibrationError) as e:
        render_pattern(BoardSpec.parse("chessboard:199x199:10"), 0.8)  # 1600 x 1600 px = 2.56 Mpx
    assert str(e.value).endswith("(3 Mpx); lower --dpi or the square size (at most 3 Mpx)")


def test_label_goes_in_the_bottom_margin():
    spec = BoardSpec.parse("chessboard:9x6:25")
    img = render_pattern(spec, 4.0, margin_mm=10)  # 40 px margin
    before = img.copy()
    assert label_board(img, spec, 40) is True
    changed = np.argwhere(img != before)
    assert len(changed) > 200 and changed[:, 0].min() >= img.shape[0] - 40  # only in the bottom margin
    assert img.min() == 0
    text = f"{spec}   square 25 mm: measure it; print at 100 %, not fit to page"
    cols = changed[:, 1]
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)
    assert abs((cols.min() + cols.max()) / 2 - img.shape[1] / 2) < 3  # centred
    thin = before.copy()
    assert label_board(thin, spec, 13) is False and np.array_equal(thin, before)  # too thin a margin
    assert label_board(thin, spec, 15) is False and np.array_equal(thin, before)  # letters under 6 px
    assert label_board(thin, spec, 16) is True  # 6 px letters
    narrow = np.full((200, 60), 255, np.uint8)  # text shrunk to the width would be unreadable
    assert label_board(narrow, spec, 100) is False and (narrow == 255).all()


def test_label_layout_in_the_margin():
    spec = BoardSpec.parse("chessboard:9x6:25")
    for width, margin, by_width in ((2000, 60, False), (300, 60, True), (1200, 150, True), (3000, 150, False)):
        img = np.full((margin + 400, width), 255, np.uint8)
        assert label_board(img, spec, margin)
        rows, cols = np.nonzero(img < 255)
        assert rows.min() >= 400  # in the margin
        # centred across; at most 90 % of the width (a few % more with the strokes' thickness)
        assert abs((cols.min() + cols.max()) / 2 - width / 2) <= 2 and cols.max() - cols.min() <= 0.95 * width
        # vertically about the margin's middle (measured 0.51-0.54 of it: the descenders hang below)
        assert 0.47 * margin <= (rows.min() + rows.max()) / 2 - 400 <= 0.58 * margin
        height = rows.max() - rows.min() + 1
        if by_width:
            assert cols.max() - cols.min() >= 0.88 * width  # as wide as allowed (measured 0.90-0.94), letters smaller
        else:
            assert 0.32 * margin <= height <= 0.42 * margin  # a third of the margin tall (measured 0.367)
    colour = np.full((460, 1200, 3), 255, np.uint8)
    assert label_board(colour, spec, 60) and colour[400:].min() == 0 and (colour[:400] == 255).all()


def test_label_strokes_grow_with_the_letters():
    spec = BoardSpec.parse("chessboard:9x6:25")
    small = np.full((460, 2000), 255, np.uint8)  # letters 0.78 of OpenCV's size: 1 px strokes
    label_board(small, spec, 60)
    large = np.full((550, 3000), 255, np.uint8)  # 1.94 of it: 3 px strokes
    label_board(large, spec, 150)
    ink = [float((255 - x.astype(float)).sum() / 255) for x in (small, large)]
    # measured: 3615 (2 px strokes would give 5351) and 34199 (1 px strokes would give 23092)
    assert ink[0] < 4200 and ink[1] > 30000


def test_label_text_says_what_to_measure(monkeypatch):
    seen = []
    monkeypatch.setattr(cv2, "putText", lambda img, text, *a: seen.append(text))
    img = np.full((300, 2000), 255, np.uint8)
    assert label_board(img, CHARUCO, 60)
    assert seen == ["charuco:5x4:30:20:DICT_4X4_50   square 30 mm: measure it; print at 100 %, not fit to page"]


def test_write_board_png_records_what_it_wrote(tmp_path):
    from PIL import Image

    spec = BoardSpec.parse("chessboard:4x3:20")  # 5 x 4 squares: 100 x 80 mm
    info = write_board_png(spec, tmp_path / "b.PNG", dpi=254.0, margin_mm=5.0)  # 10 px/mm
    with Image.open(tmp_path / "b.PNG") as im:
        arr = np.asarray(im)
        assert tuple(round(v) for v in im.info["dpi"]) == (254, 254)
    assert arr.shape == (900, 1100)
    assert info == {"path": str(tmp_path / "b.PNG"), "width_px": 1100, "height_px": 900, "dpi": 254.0,
                    "width_mm": pytest.approx(110.0), "height_mm": pytest.approx(90.0),
                    "square_px": pytest.approx(200.0)}
    assert np.array_equal(arr[50:850, 50:1050], render_pattern(spec, 10.0))  # the board, labelled below it
    assert (arr[:50] == 255).all() and arr[850:].min() == 0
    info = write_board_png(spec, tmp_path / "edge.png", dpi=50, margin_mm=0)
    assert info["dpi"] == 50 and info["height_px"] == round(80 / 25.4 * 50)
    tiny = BoardSpec.parse("chessboard:3x3:1")
    assert write_board_png(tiny, tmp_path / "fine.png", dpi=2400, margin_mm=0)["square_px"] == pytest.approx(
        2400 / 25.4)


def test_write_board_png_defaults_and_label(tmp_path):
    from PIL import Image

    spec = BoardSpec.parse("chessboard:3x3:10")  # 40 x 40 mm
    info = write_board_png(spec, tmp_path / "d.png")  # 300 dpi, 10 mm margins
    assert info["dpi"] == 300.0 and info["width_mm"] == pytest.approx(60.0, abs=0.1)
    with Image.open(tmp_path / "d.png") as im:
        arr = np.asarray(im)
    m = round(10 * 300 / 25.4)  # 118 px
    want = render_pattern(spec, 300 / 25.4, 10.0)
    assert label_board(want, spec, m)
    assert np.array_equal(arr, want)  # the pattern with its label, pixel for pixel


def test_write_board_png_names_the_flag_when_the_folder_is_missing(tmp_path):
    with pytest.raises(Exception) as e:
        write_board_png(BoardSpec.parse("chessboard:3x3:10"), tmp_path / "no" / "such" / "b.png")
    assert str(e.value).startswith(f"--out {tmp_path / 'no' / 'such' / 'b.png'}: the folder ")


def test_write_board_png_refusals(tmp_path):
    spec = BoardSpec.parse("chessboard:4x3:20")
    for dpi, shown in ((49.9, "49.9"), (2401, "2401"), (math.nan, "nan"), (math.inf, "inf")):
        with pytest.raises(CalibrationError) as e:
            write_board_png(spec, tmp_path / "b.png", dpi=dpi)
        assert str(e.value) == f"--dpi must be between 50 and 2400, got {shown}"
    for margin, shown in ((-0.5, "-0.5"), (math.nan, "nan"), (math.inf, "inf")):
        with pytest.raises(CalibrationError) as e:
            write_board_png(spec, tmp_path / "b.png", margin_mm=margin)
        assert str(e.value) == f"--margin-mm must not be negative, got {shown}"
    with pytest.raises(CalibrationError) as e:
        write_board_png(spec, tmp_path / "b.tif")
    assert str(e.value) == f"{tmp_path / 'b.tif'}: the board is written as PNG; name the file *.png"
    assert not list(tmp_path.iterdir())
