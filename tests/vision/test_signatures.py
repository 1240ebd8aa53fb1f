"""Colour signatures: names, explicit ranges, hue wrap, files, and teaching from a real frame."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.core.errors import ConfigError
from ballplate.vision.signatures import (
    NAMED,
    ColourSignature,
    gray_combines_bytes,
    learn_signature,
    load_signature,
    parse_signature,
    save_signature,
)
from ballplate.vision.tracker import BallTracker

FOOTAGE = Path(__file__).resolve().parents[2] / "datasets" / "real-footage"
STILL = FOOTAGE / "2018-12-19-220215.jpg"
BRIGHT = FOOTAGE / "2018-12-19-220401.jpg"


def test_default_is_orange_and_names_resolve():
    assert parse_signature(None) is NAMED["orange"]
    for name in ("orange", "green", "red", "yellow", "blue", "GREEN"):
        assert parse_signature(name).name == name.lower()


def test_explicit_range_round_trips_and_red_wraps():
    sig = parse_signature("170,100,60:5,255,255")
    assert sig.lower == (170, 100, 60) and sig.upper == (5, 255, 255) and sig.wraps
    assert parse_signature(sig.spec()) == sig
    hsv = np.array([[[175, 200, 200], [2, 200, 200], [90, 200, 200], [175, 50, 200]]], np.uint8)
    assert sig.mask(hsv).ravel().tolist() == [255, 255, 0, 0]


@pytest.mark.parametrize("spec", ["1,2:3,4,5", "a,b,c:1,2,3", "0,0,0:200,255,255",
                                  "0,200,0:10,100,255", "purple", "no/such/file.json"])
def test_bad_signature_is_one_config_error(spec):
    with pytest.raises(ConfigError):
        parse_signature(spec)


@pytest.fixture(scope="module")
def every_hsv_value() -> np.ndarray:
    """Every (H, S, V) OpenCV's conversion can give, 180 x 256 x 256 pixels as one image (35 MB: built once,
    each test takes a copy, which the byte-wise mask overwrites)."""
    h, s, v = np.meshgrid(np.arange(180, dtype=np.uint8), np.arange(256, dtype=np.uint8),
                          np.arange(256, dtype=np.uint8), indexing="ij")
    return np.stack([h, s, v], axis=-1).reshape(180 * 256, 256, 3)


@pytest.mark.parametrize("spec,folded", [
    ("orange", True), ("green", True), ("40,80,16:90,255,255", True), ("7,0,255:7,255,255", True),
    ("0,0,0:178,255,255", True), ("blue", False), ("0,0,0:179,255,255", False), ("0,255,0:0,255,0", False),
    ("179,1,1:179,254,254", False), ("40,80,16:90,254,255", False), ("red", False)])
def test_bytewise_mask_is_inranges_on_every_hsv_value(every_hsv_value, spec, folded):
    # the set of pixels each bound lets through, counted independently of OpenCV, by the two-pass
    # form (a hue range of odd length, saturation and value open to 255) and the three-pass one; a
    # hue range that wraps takes inRange, which leaves hsv as it was
    assert gray_combines_bytes()
    sig = parse_signature(spec)
    assert (sig._folded is not None) == folded
    hsv = every_hsv_value.copy()
    dst = np.full(hsv.shape[:2], 7, np.uint8)
    expected = sig.mask(hsv)
    got = sig.mask_bytewise(hsv, dst, np.empty_like(hsv))
    assert got is dst or np.shares_memory(got, dst)
    assert np.array_equal(dst, expected)
    (h0, s0, v0), (h1, s1, v1) = sig.lower, sig.upper
    hues = (180 - h0 + h1 + 1) if sig.wraps else (h1 - h0 + 1)
    assert np.count_nonzero(dst) == hues * (s1 - s0 + 1) * (v1 - v0 + 1)
    assert np.array_equal(hsv, every_hsv_value) == sig.wraps


@pytest.mark.parametrize("spec", ["blue", "40,80,16:90,254,255", "179,1,1:179,254,254"])
def test_bytewise_mask_allocates_its_own_scratch(every_hsv_value, spec):
    # the three-pass form without a scratch image given: the same pixels as the box they are counted from
    sig = parse_signature(spec)
    assert sig._folded is None
    dst = np.empty(every_hsv_value.shape[:2], np.uint8)
    sig.mask_bytewise(every_hsv_value.copy(), dst)
    (h0, s0, v0), (h1, s1, v1) = sig.lower, sig.upper
    assert np.count_nonzero(dst) == (h1 - h0 + 1) * (s1 - s0 + 1) * (v1 - v0 + 1)
    assert np.array_equal(dst, sig.mask(every_hsv_value))


def test_bytewise_mask_takes_inrange_where_the_gray_conversion_does_not_combine_bytes(monkeypatch):
    # a build whose gray conversion cannot tell three 255 bytes apart: mask_bytewise must not touch hsv
    # (the byte-wise path overwrites it) and must give mask's pixels
    from ballplate.vision import signatures

    monkeypatch.setattr(signatures, "gray_combines_bytes", lambda: False)
    sig = parse_signature("blue")
    hsv = np.array([[[110, 200, 200], [90, 200, 200], [130, 100, 40], [131, 255, 255]]], np.uint8)
    before = hsv.copy()
    dst = np.empty(hsv.shape[:2], np.uint8)
    assert sig.mask_bytewise(hsv, dst) is dst
    assert dst.ravel().tolist() == [255, 0, 255, 0]
    assert np.array_equal(hsv, before)


def test_signature_file_round_trip_and_rejects_foreign_json(tmp_path):
    sig = ColourSignature((40, 80, 40), (90, 255, 255), "mine")
    path = tmp_path / "sig.json"
    save_signature(sig, path)
    assert parse_signature(str(path)) == sig
    assert list(tmp_path.iterdir()) == [path]  # no temp file left behind
    bad = tmp_path / "other.json"
    bad.write_text('{"hello": 1}')
    with pytest.raises(ConfigError, match="not a ballplate signature"):
        load_signature(bad)
    bad.write_text("{not json")
    with pytest.raises(ConfigError):
        load_signature(bad)


def test_teach_green_ball_from_real_frame_finds_it_in_another_frame():
    frame = cv2.imread(str(STILL))
    sig = learn_signature(frame, (232, 226, 30, 30), "green-taught")
    h_lo, h_hi = sig.lower[0], sig.upper[0]
    assert 70 <= h_lo <= 85 <= h_hi <= 95  # the ball's hue is about 83-88 in this still
    other = cv2.imread(str(BRIGHT))
    ball, _ = BallTracker(sig).update(other)
    assert ball is not None and abs(ball.x - 246) < 3 and abs(ball.y - 241) < 3


def test_teach_red_ball_wraps_through_zero():
    frame = cv2.imread(str(BRIGHT))  # the red ball's hue straddles 0 / 179 here
    sig = learn_signature(frame, (390, 226, 24, 24))
    assert sig.wraps
    ball, _ = BallTracker(sig).update(frame)
    assert ball is not None and abs(ball.x - 401) < 3 and abs(ball.y - 237) < 3


def test_teach_rejects_grey_or_outside_roi():
    frame = cv2.imread(str(STILL))
    with pytest.raises(ConfigError, match="too few coloured"):
        learn_signature(frame, (300, 300, 20, 20))  # bare plate
    with pytest.raises(ConfigError, match="outside"):
        learn_signature(frame, (630, 470, 20, 20))
