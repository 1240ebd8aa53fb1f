"""The OpenCV tracker on real footage and on rendered frames with ground truth."""

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.core.config import load_rig
from ballplate.core.errors import ConfigError
from ballplate.core.types import Observation
from ballplate.vision.render import RigRenderer
from ballplate.vision.signatures import parse_signature
from ballplate.vision.tracker import BallTracker, TrackerParams, tracker_from_options

FOOTAGE = Path(__file__).resolve().parents[2] / "datasets" / "real-footage"
RIG = load_rig(None)
HOME = RIG.geometry.home_height


@pytest.fixture(scope="module")
def renderer():
    return RigRenderer(RIG, seed=3)


@pytest.mark.parametrize("name", ["2018-12-19-220215.jpg", "2018-12-19-220401.jpg"])
def test_real_stills_find_each_coloured_ball(name):
    frame = cv2.imread(str(FOOTAGE / name))
    expected = {"green": (247, 241), "red": (402, 238), "yellow": (391, 71)}
    for colour, (u, v) in expected.items():
        ball, _ = BallTracker(parse_signature(colour)).update(frame)
        assert ball is not None, colour
        assert math.hypot(ball.x - u, ball.y - v) < 4, (colour, ball)
        assert 24 <= ball.width / 2 <= 34  # the balls are about 29-31 px in radius


def test_real_dim_still_green_is_found_through_its_dark_shades_and_red_too():
    # the green ball's value is about 22 here, below the named range's floor of 40: only
    # a few of its pixels pass the full signature, and the limb hysteresis takes the rest
    frame = cv2.imread(str(FOOTAGE / "2018-12-19-220312.jpg"))
    assert BallTracker(parse_signature("green"), TrackerParams(limb_value=40)).update(frame)[0] is None
    ball, _ = BallTracker(parse_signature("green")).update(frame)
    assert ball is not None and math.hypot(ball.x - 247, ball.y - 241) < 4
    assert 24 <= ball.width / 2 <= 34
    ball, _ = BallTracker(parse_signature("red")).update(frame)
    assert ball is not None and math.hypot(ball.x - 402, ball.y - 240) < 4


def test_real_clip_with_hand_and_blur_tracks_every_frame_mostly_in_the_window():
    cap = cv2.VideoCapture(str(FOOTAGE / "clip_3200-4299.mp4"))
    tracker = BallTracker(parse_signature("green"))
    n = found = 0
    jumps = []
    last = None
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        n += 1
        ball, _ = tracker.update(frame)
        if ball is None:
            continue
        found += 1
        if last is not None:
            jumps.append(math.hypot(ball.x - last[0], ball.y - last[1]))
        last = (ball.x, ball.y)
    assert n == 394
    assert found / n >= 0.99
    assert tracker.stats.full_searches <= 0.02 * n  # the window does the work
    assert max(jumps) < 60  # the centre never leaves the ball for something else


def test_rendered_accuracy_and_no_false_detection(renderer):
    rng = np.random.default_rng(7)
    tracker = BallTracker()
    errors = []
    for _ in range(40):
        xy = (rng.uniform(-0.12, 0.12), rng.uniform(-0.2, 0.2))
        pose = (HOME, rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1))
        frame, truth = renderer.render(xy, pose)
        tracker.reset()
        ball, _ = tracker.update(frame)
        assert truth["visible"] and ball is not None
        errors.append(math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]))
        assert ball.signature == 1 and ball.width > 10
    assert math.sqrt(np.mean(np.square(errors))) < 0.3
    for _ in range(5):
        frame, truth = renderer.render(None, (HOME, rng.uniform(-0.1, 0.1), 0.0))
        assert not truth["visible"]
        assert tracker.update(frame) == (None, [])


def test_second_orange_object_is_ignored_while_tracking(renderer):
    tracker = BallTracker()
    for k in range(20):
        xy = (0.05 * math.cos(k / 5), 0.08 * math.sin(k / 5))
        frame, truth = renderer.render(xy, (HOME, 0.0, 0.0))
        if k >= 5:  # a bigger orange ball appears elsewhere
            cv2.circle(frame, (40, 40), 18, (30, 125, 255), -1, lineType=cv2.LINE_AA)
        ball, blocks = tracker.update(frame)
        assert math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]) < 0.5
    assert tracker.stats.full_searches == 1  # only the very first frame


def test_orange_non_ball_shapes_are_gated_out_even_on_a_fresh_start(renderer):
    frame, truth = renderer.render((0.02, -0.03), (HOME, 0.0, 0.0))
    cv2.rectangle(frame, (10, 10), (110, 30), (30, 125, 255), -1)  # a long orange bar
    cv2.rectangle(frame, (250, 150), (300, 200), (30, 125, 255), 3)  # an orange frame
    cv2.circle(frame, (290, 20), 1, (30, 125, 255), -1)  # a speck
    ball, blocks = BallTracker().update(frame)
    assert len(blocks) == 1
    assert math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]) < 0.3


def test_partial_occlusion_and_glare_keep_the_centre(renderer):
    frame, truth = renderer.render((0.0, 0.06), (HOME, 0.0, 0.0))
    u, v, r = truth["u_px"], truth["v_px"], truth["radius_px"]
    occluded = frame.copy()
    cv2.rectangle(occluded, (int(u + 0.3 * r), 0), (316, 208), (90, 100, 110), -1)  # a grey hand
    ball, _ = BallTracker().update(occluded)
    assert ball is not None and math.hypot(ball.x - u, ball.y - v) < 1.0
    glare = frame.copy()
    cv2.circle(glare, (int(u - 0.4 * r), int(v - 0.3 * r)), int(0.35 * r), (255, 255, 255), -1)
    ball, _ = BallTracker().update(glare)
    assert ball is not None and math.hypot(ball.x - u, ball.y - v) < 0.3


def test_ball_cut_by_the_image_border_is_found_near_its_centre(renderer):
    frame, truth = renderer.render((0.16, 0.0), (HOME, 0.0, 0.0))  # past the bottom edge in part
    assert 0.55 < truth["visible_fraction"] < 0.95
    ball, _ = BallTracker().update(frame)
    assert ball is not None and math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]) < 1.5


def test_ball_at_the_plate_rim_over_the_floor(renderer):
    frame, truth = renderer.render((0.0, 0.205), (HOME, 0.0, 0.0))  # ball centre 23 mm from the rim
    ball, _ = BallTracker().update(frame)
    assert truth["visible"] and math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]) < 0.3


def test_jump_falls_back_to_the_full_frame(renderer):
    tracker = BallTracker()
    f1, _ = renderer.render((0.05, 0.1), (HOME, 0.0, 0.0))
    f2, t2 = renderer.render((-0.1, -0.15), (HOME, 0.0, 0.0))
    tracker.update(f1)
    tracker.update(f1)
    ball, _ = tracker.update(f2)
    assert math.hypot(ball.x - t2["u_px"], ball.y - t2["v_px"]) < 0.3
    assert tracker.stats.full_searches == 2 and tracker.stats.window_searches == 2


def test_process_fills_an_observation_and_window_can_be_disabled(renderer):
    frame, truth = renderer.render((0.03, 0.03), (HOME, 0.0, 0.0))
    tracker = tracker_from_options("orange", use_window=False, min_radius_px=None)
    for k in range(3):
        obs = tracker.process(Observation(t=k / 60, frame_index=k, pixel=None, frame=frame))
        assert obs.detected and math.hypot(obs.pixel[0] - truth["u_px"], obs.pixel[1] - truth["v_px"]) < 0.3
    assert obs.blocks[0].age == 3
    assert tracker.stats.window_searches == 0 and tracker.stats.full_searches == 3


def test_size_gate_and_bad_parameters():
    rig_frame, _ = RigRenderer(RIG, seed=1).render((0.0, 0.0), (HOME, 0.0, 0.0))
    assert BallTracker(params=TrackerParams(max_radius_px=6)).update(rig_frame)[0] is None
    with pytest.raises(ConfigError):
        TrackerParams(min_radius_px=10, max_radius_px=5)
    with pytest.raises(ConfigError):
        tracker_from_options(None, no_such_knob=3)
    with pytest.raises(ConfigError):
        BallTracker().update(np.zeros((10, 10), np.uint8))


def test_fast_path_agrees_with_the_cleaned_mask_and_a_jump_uses_the_wider_window(renderer):
    fast, slow = BallTracker(), BallTracker(params=TrackerParams(fast_path=False))
    for k in range(12):
        frame, truth = renderer.render((0.05 * math.cos(k / 3), 0.05 * math.sin(k / 3)), (HOME, 0.0, 0.0))
        a, _ = fast.update(frame)
        b, _ = slow.update(frame)
        assert math.hypot(a.x - b.x, a.y - b.y) < 0.05
    tracker = BallTracker()
    for x in (0.0, 0.0, 0.0, 0.03):  # at rest, then 30 mm (about 19 px) in one frame
        frame, truth = renderer.render((x, 0.0), (HOME, 0.0, 0.0))
        ball, _ = tracker.update(frame)
    assert math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]) < 0.3
    assert tracker.stats.wide_searches == 1 and tracker.stats.full_searches == 1


def test_a_hidden_ball_is_not_swapped_for_another_orange_blob(renderer):
    tracker = BallTracker()
    for k in range(4):
        frame, truth = renderer.render((0.02 * k, 0.0), (HOME, 0.0, 0.0))
        assert tracker.update(frame)[0] is not None
    for k in range(6):  # the ball is hidden; a bigger orange disc sits elsewhere
        frame, _ = renderer.render(None, (HOME, 0.0, 0.0))
        cv2.circle(frame, (40, 40), 20, (30, 125, 255), -1, lineType=cv2.LINE_AA)
        ball, blocks = tracker.update(frame)
        assert ball is None and len(blocks) == 1
    frame, truth = renderer.render((0.07, 0.01), (HOME, 0.0, 0.0))
    cv2.circle(frame, (40, 40), 20, (30, 125, 255), -1, lineType=cv2.LINE_AA)
    ball, _ = tracker.update(frame)  # back: found again, not the disc
    assert math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]) < 0.3
    gone = BallTracker(params=TrackerParams(max_coast_frames=2))
    gone.update(renderer.render((0.0, 0.0), (HOME, 0.0, 0.0))[0])
    frame, _ = renderer.render(None, (HOME, 0.0, 0.0))
    cv2.circle(frame, (40, 40), 20, (30, 125, 255), -1, lineType=cv2.LINE_AA)
    found = [gone.update(frame)[0] is not None for _ in range(4)]
    assert found == [False, False, False, True]  # after coasting, the disc is a new track


def _circle_fit(x, y, about):
    """The rim fit's least-squares circle (u, v, r) through the points (x, y), taken about the point ``about``
    (the tracker takes them about the enclosing circle's centre)."""
    from ballplate.vision.tracker import _circle_from_moments, _circle_rows

    rows = _circle_rows(np.column_stack((x - about[0], y - about[1])))
    fit = _circle_from_moments(rows.T @ rows)
    return None if fit is None else (about[0] + fit[0], about[1] + fit[1], fit[2])


def test_circle_fit_recovers_an_exact_circle_from_a_short_arc():
    # a quarter arc far from the origin (the frame's coordinates), taken about points a pixel or two off
    # its centre (as an enclosing circle's centre lies): centre and radius to 1e-9
    t = np.linspace(0.2, 0.2 + math.pi / 2, 40)
    for about in ((432.9, 288.1), (430.2, 286.4)):
        u, v, r = _circle_fit(431.7 + 23.4 * np.cos(t), 287.2 + 23.4 * np.sin(t), about)
        assert abs(u - 431.7) < 1e-9 and abs(v - 287.2) < 1e-9 and abs(r - 23.4) < 1e-9


def test_circle_fit_is_the_algebraic_least_squares_solution():
    # noisy points: the same minimiser as a general least-squares solve of x^2 + y^2 = 2ux + 2vy + c
    rng = np.random.default_rng(4)
    t = rng.uniform(0, 4.0, 60)
    x = 120.0 + 15.0 * np.cos(t) + rng.normal(0, 0.4, 60)
    y = 300.0 + 15.0 * np.sin(t) + rng.normal(0, 0.4, 60)
    A = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    (cu, cv_, c), *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    u, v, r = _circle_fit(x, y, (121.0, 299.0))
    assert abs(u - cu) < 1e-8 and abs(v - cv_) < 1e-8 and abs(r - math.sqrt(c + cu * cu + cv_ * cv_)) < 1e-8


def test_circle_fit_refuses_collinear_points():
    x = np.arange(10.0)
    assert _circle_fit(x, 3.0 * x + 2.0, (4.5, 15.5)) is None


def _limb_reference(strong: np.ndarray, weak: np.ndarray) -> np.ndarray:
    """The limb extension by its definition, in NumPy and SciPy: a darker pixel with both a pixel of the
    signature and a pixel outside the darker range among its four in-frame neighbours is fringe; the rest
    joins the signature's pixels, and the 8-connected components holding any of those are kept."""
    from scipy import ndimage

    s, w = strong > 0, weak > 0
    H, W = s.shape

    def any_neighbour(m):
        out = np.zeros_like(m)
        out[1:] |= m[:-1]
        out[:-1] |= m[1:]
        out[:, 1:] |= m[:, :-1]
        out[:, :-1] |= m[:, 1:]
        return out

    fringe = w & ~s & any_neighbour(s) & any_neighbour(~w)
    joined = w & ~fringe
    labels, _ = ndimage.label(joined, structure=np.ones((3, 3)))
    keep = np.unique(labels[s & joined])
    return np.where(np.isin(labels, keep[keep > 0]), 255, 0).astype(np.uint8)


@pytest.mark.parametrize("seed", range(6))
def test_limb_extension_keeps_the_darker_components_that_hold_the_signature_minus_their_fringe(seed):
    rng = np.random.default_rng(seed)
    weak = np.zeros((60, 80), np.uint8)
    for _ in range(8):  # blobs of the darker range, some cut by the frame's edge
        cv2.circle(weak, (int(rng.integers(-5, 85)), int(rng.integers(-5, 65))), int(rng.integers(2, 12)), 255, -1)
    weak[rng.random(weak.shape) < 0.03] = 255  # specks
    strong = np.where((weak > 0) & (rng.random(weak.shape) < 0.2 + 0.1 * seed), 255, 0).astype(np.uint8)
    got = BallTracker()._limb_extend(strong, weak)
    assert np.array_equal(got > 0, _limb_reference(strong, weak) > 0)


@pytest.mark.parametrize("open_px,close_px", [(1, 2), (1, 1), (2, 3), (2, 1)])
def test_clean_up_in_three_passes_is_the_opening_and_closing_where_zeros_lie_all_round(open_px, close_px):
    # blobs, specks and streaks with a margin of zeros one wider than the clean-up reaches: the one
    # dilation by the kernels' sum gives what OpenCV's opening and then closing give, pixel for pixel
    tracker = BallTracker(params=TrackerParams(open_px=open_px, close_px=close_px))
    open_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1,) * 2)
    close_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1,) * 2)
    rng = np.random.default_rng(open_px * 10 + close_px)
    margin = open_px + close_px + 1
    for k in range(40):
        h, w = rng.integers(1, 40, 2)
        inner = (rng.random((h, w)) < rng.uniform(0.2, 0.9)).astype(np.uint8) * 255
        mask = np.pad(inner, margin)
        expected = cv2.morphologyEx(cv2.morphologyEx(mask, cv2.MORPH_OPEN, open_k, borderType=cv2.BORDER_REPLICATE),
                                    cv2.MORPH_CLOSE, close_k, borderType=cv2.BORDER_REPLICATE)
        assert np.array_equal(tracker._clean(mask, margin), expected), k
        assert np.array_equal(tracker._clean(mask), expected), k
    # at a frame edge (no margin) the border matters, and the clean-up stays OpenCV's two steps
    edge = np.zeros((20, 20), np.uint8)
    edge[5:15, 0:3] = 255
    two_steps = cv2.morphologyEx(cv2.morphologyEx(edge, cv2.MORPH_OPEN, open_k, borderType=cv2.BORDER_REPLICATE),
                                 cv2.MORPH_CLOSE, close_k, borderType=cv2.BORDER_REPLICATE)
    assert np.array_equal(tracker._clean(edge, 0), two_steps)
