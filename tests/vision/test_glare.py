"""The tracker on the real clip through glare, against a plain threshold-and-contour pass.

The clip's ball is in view in every frame: a plain HSV threshold + largest
contour "finds" it wherever anything of its colour shows, so its count is the
ceiling the tracker must reach; the hand, the stick and the plate's edge are
the things of that colour the tracker must go on refusing. The whole-frame
search works out the darker shades only around blobs that can be a ball: it
must give the blocks the whole-frame pipeline gives.
"""

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.core.config import load_rig
from ballplate.vision.render import RigRenderer
from ballplate.vision.signatures import parse_signature
from ballplate.vision.tracker import BallTracker
from ballplate.vision.tracker_params import TrackerParams

FOOTAGE = Path(__file__).resolve().parents[2] / "datasets" / "real-footage"


@pytest.fixture(scope="module")
def clip():
    cap = cv2.VideoCapture(str(FOOTAGE / "clip_3200-4299.mp4"))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    assert len(frames) == 394
    return frames


def plain_pass_finds(signature, frame) -> bool:
    """The tutorial tracker: threshold, and the largest outer contour is the ball (if there is one)."""
    mask = signature.mask(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return bool(contours) and cv2.moments(max(contours, key=cv2.contourArea))["m00"] > 0


def test_clip_detections_at_least_the_plain_pass(clip):
    sig = parse_signature("green")
    tracker = BallTracker(sig)
    found = sum(tracker.update(f)[0] is not None for f in clip)
    plain = sum(plain_pass_finds(sig, f) for f in clip)
    assert plain > 0.9 * len(clip)  # the clip shows the ball throughout
    assert found >= plain


def test_clip_non_ball_objects_of_the_ball_colour_stay_refused(clip):
    # every blob of the ball's colour of at least 150 px (a ball of radius 7) well away from the
    # tracked ball: the hand, the stick, the plate's green edge at the top of the view
    sig = parse_signature("green")
    tracker = BallTracker(sig)
    search = BallTracker(sig)
    distractors = taken = 0
    for frame in clip:
        ball, _ = tracker.update(frame)
        assert ball is not None
        blocks = search.detect(frame)
        contours, _ = cv2.findContours(search.mask(frame), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        for c in contours:
            x, y, w, h = cv2.boundingRect(c)
            if cv2.contourArea(c) < 150 or math.hypot(x + w / 2 - ball.x, y + h / 2 - ball.y) < 60:
                continue
            distractors += 1
            taken += any(x <= b.x <= x + w and y <= b.y <= y + h for b in blocks)
    assert distractors >= 90  # they are there to be refused
    assert taken == 0


def _same_blocks(tracker, frame):
    """The region-limited whole-frame search against the whole-frame pipeline on one frame."""
    fast = tracker.detect(frame)
    whole = tracker.detect(frame, raw=tracker._colour_mask(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)))
    assert len(fast) == len(whole)
    for a, b in zip(fast, whole):
        assert (a.width, a.height) == (b.width, b.height)
        assert math.hypot(a.x - b.x, a.y - b.y) < 1e-3
        if b.size_u is not None:
            assert abs(a.size_u - b.size_u) < 1e-3 and abs(a.size_v - b.size_v) < 1e-3
    return len(whole)


@pytest.mark.parametrize("colour", ["green", "red", "yellow", "orange"])
def test_whole_frame_search_gives_the_whole_frame_pipelines_blocks_on_real_frames(clip, colour):
    tracker = BallTracker(parse_signature(colour))
    frames = clip[::7] + [cv2.imread(str(p)) for p in sorted(FOOTAGE.glob("*.jpg"))]
    assert sum(_same_blocks(tracker, f) for f in frames) > 0


def test_whole_frame_search_gives_the_whole_frame_pipelines_blocks_on_rendered_frames():
    rig = load_rig(None)
    renderer = RigRenderer(rig, seed=11)
    rng = np.random.default_rng(5)
    tracker = BallTracker()
    blocks = 0
    for k in range(12):
        xy = None if k % 6 == 5 else (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2))
        frame, _ = renderer.render(xy, (rig.geometry.home_height, rng.uniform(-0.1, 0.1), 0.0))
        cv2.circle(frame, (40 + 20 * k, 40), 3 + k, (30, 125, 255), -1, lineType=cv2.LINE_AA)
        cv2.line(frame, (0, 300 - k), (60, 300 - 2 * k), (20, 70, 140), 3)  # a dark stroke of the hue
        blocks += _same_blocks(tracker, frame)
    assert blocks >= 12


@pytest.mark.parametrize("height", [480, 479, 478])
def test_whole_frame_search_finds_balls_cut_by_every_edge_and_dithered_ones(height):
    # the search looks at every third row first: balls cut by the frame's edges at every phase of
    # those rows, one with every other pixel missing on exactly those rows (the closing heals it),
    # and a streak between them must give what the whole-frame pipeline gives
    tracker = BallTracker()
    colour = (30, 125, 255)
    blocks = 0
    for k in range(3):
        frame = np.full((height, 640, 3), (200, 200, 200), np.uint8)
        cv2.circle(frame, (100 + k, height - 4 + k), 12, colour, -1)  # cut by the bottom edge
        cv2.circle(frame, (300, 3 - k), 10 + k, colour, -1)  # cut by the top edge
        cv2.circle(frame, (2 - k, 200 + k), 14, colour, -1)  # cut by the left edge
        cv2.circle(frame, (637 + k, 300), 11, colour, -1)  # cut by the right edge
        disk = np.zeros((height, 640), np.uint8)
        cv2.circle(disk, (450, 150 + k), 15, 255, -1)
        disk[::3, ::2] = 0
        frame[disk > 0] = colour
        frame[250 + k:252 + k, 400:420] = colour  # a two-row streak: the opening removes it
        blocks += _same_blocks(tracker, frame)
    assert blocks >= 3 * 4


@pytest.mark.parametrize("period", [4, 5, 6])
def test_a_ball_missing_one_row_in_every_few_is_kept_whichever_rows_those_are(period):
    # the closing heals a ball striped by one empty row in every `period` (an interlaced or dithered
    # sensor): the whole-frame pipeline keeps it at every phase of the stripes, though at one phase no
    # pixel of it lies on any row of a grid of that pitch; so the search's rows can be no sparser than
    # the opening's guarantee (every third row for its three-row kernel), and it must find the ball at all
    tracker = BallTracker()
    for phase in range(period):
        frame = np.full((480, 640, 3), 200, np.uint8)
        disk = np.zeros((480, 640), np.uint8)
        cv2.circle(disk, (320, 200), 14, 255, -1)
        disk[phase::period] = 0
        frame[disk > 0] = (30, 125, 255)
        assert _same_blocks(tracker, frame) == 1
        (ball,) = tracker.detect(frame)
        assert math.hypot(ball.x - 320, ball.y - 200) < 1.0


def test_whole_frame_search_follows_a_component_past_the_rows_it_looks_at():
    # a disk in the ball's shaded colour only (no pixel of the full signature) joined to a bright
    # ball by a dark streak on two rows that the search does not look at first: the hysteresis
    # keeps it (the component holds the bright ball's pixels), so the search must follow the streak
    tracker = BallTracker()
    frame = np.full((480, 640, 3), 200, np.uint8)
    cv2.circle(frame, (200, 152), 12, (30, 125, 255), -1)
    cv2.circle(frame, (300, 152), 12, (6, 25, 50), -1)  # value 50: below orange's floor of 90
    frame[151:153, 200:300] = (6, 25, 50)
    assert _same_blocks(tracker, frame) == 2
    assert sorted(round(b.x) for b in tracker.detect(frame)) == [200, 300]


def test_whole_frame_search_looks_at_the_last_row():
    # with a smaller least radius a 4x2 speck on the frame's last two rows is a ball cut by the
    # edge (the clean-up replicates the border); no third row holds it
    tracker = BallTracker(params=TrackerParams(min_radius_px=2.0))
    frame = np.full((480, 640, 3), 200, np.uint8)
    frame[478:480, 100:104] = (30, 125, 255)
    assert _same_blocks(tracker, frame) == 1


def test_whole_frame_search_keeps_the_smallest_balls_in_the_open_and_at_every_edge():
    # the search drops a region whose opening's box cannot hold the smallest ball (radius 3 by default);
    # blobs around that size, in the open and within the closing's reach of each edge (where the
    # replicated border lets the closing grow them to the edge), must give the whole-frame pipeline's blocks
    tracker = BallTracker()
    colour = (30, 125, 255)
    blocks = 0
    for k, (w, h) in enumerate([(4, 4), (4, 5), (5, 5), (5, 6), (6, 6)]):
        frame = np.full((480, 640, 3), (200, 200, 200), np.uint8)
        for x, y in [(100 + 40 * k, 200), (1 + k % 3, 300), (640 - w - 1 - k % 3, 100),
                     (300, 1 + k % 3), (400, 480 - h - 1 - k % 3)]:
            frame[y:y + h, x:x + w] = colour
        blocks += _same_blocks(tracker, frame)
    assert blocks >= 10


def _speck(frame, row, col, columns, colour=(30, 125, 255)):
    """The most of the ball's colour a seed of ``columns`` pixels on sampled row ``row`` can hold and keep
    through the opening: those pixels, as many on the second rows either way, and one column more each
    side on the rows next to it (the unsampled rows in between)."""
    frame[row - 2:row + 3, col:col + columns] = colour
    frame[row - 1:row + 2:2, col - 1:col + columns + 1] = colour


def _whole_pipeline(tracker, frame):
    return tracker.detect(frame, raw=tracker._colour_mask(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)))


def test_a_lone_speck_the_search_passes_over_cannot_leave_a_ball_and_one_column_more_can():
    tracker = BallTracker()
    run = tracker._speck_run
    assert run >= 1
    for columns, balls in [(run, 0), (run + 1, 1)]:
        frame = np.full((480, 640, 3), 200, np.uint8)
        _speck(frame, 240, 320, columns)
        assert len(_whole_pipeline(tracker, frame)) == balls, columns
        assert _same_blocks(tracker, frame) == balls


def test_the_search_passes_over_lone_specks_only():
    tracker = BallTracker()
    frame = np.full((480, 640, 3), 200, np.uint8)
    cv2.circle(frame, (300, 240), 12, (30, 125, 255), -1)
    for k in range(1, tracker._speck_run + 2):  # one too long to pass over
        _speck(frame, 60, 60 * k, k)
    frame[120:124, 500] = (30, 125, 255)  # a speck of one column on two sampled rows
    frame[3, 400] = (30, 125, 255)  # one near the frame's edge (where the clean-up replicates the border)
    boxes, specks = tracker._seed_boxes(frame, tracker.search_pad)
    assert len(specks) == tracker._speck_run
    assert len(boxes) == 4  # the ball, the longer speck, the one on two rows, the one at the edge
    assert _same_blocks(tracker, frame) == 2


@pytest.mark.parametrize("gap", [1, 2, 3, 4, 5, 6, 8, 12, 16, 20])
def test_whole_frame_search_grows_the_specks_near_a_ball_with_it(gap):
    # specks of every length it passes over beside a ball, from within the closing's reach (which
    # joins them to it) to past the padding, on the ball's row and off it
    tracker = BallTracker()
    frame = np.full((480, 640, 3), 200, np.uint8)
    for k in range(1, tracker._speck_run + 1):
        x, y = 120 * k, 150
        cv2.circle(frame, (x, y), 12, (30, 125, 255), -1)
        _speck(frame, y, x + 12 + gap + 1, k)
        _speck(frame, 3 * -(-(y + 12 + gap + 3) // 3), x - k // 2, k)  # below it, on a sampled row
        cv2.circle(frame, (x, 330), 12, (30, 125, 255), -1)
        frame[330 - 1, x - 12 - gap - 1] = (30, 125, 255)  # a speck of one pixel off the sampled rows
    assert _same_blocks(tracker, frame) >= tracker._speck_run  # the balls on row 330 at least


@pytest.mark.parametrize("room", [0, 1, 2, 3, 4, 5, 6, 8])
def test_whole_frame_search_judges_specks_by_the_frame_edges_near_them(room):
    # the replicated border lets the closing reach an edge: specks of one to five columns at every
    # distance from the left and right edges, alone and beside a ball, give the whole-frame pipeline's blocks
    tracker = BallTracker()
    frame = np.full((480, 640, 3), 200, np.uint8)
    for k in range(1, 6):
        y = 60 + 75 * k
        _speck(frame, y, room + 1, k)  # (the band's widest rows reach a column further)
        _speck(frame, y, 640 - room - 1 - k, k)
        if k % 2:
            cv2.circle(frame, (room + k + 16, y + 30), 9, (30, 125, 255), -1)
    _, specks = tracker._seed_boxes(frame, tracker.search_pad)
    assert _same_blocks(tracker, frame) >= 3
    if room >= tracker._speck_room:  # in the open: those on the right (on the left the balls' seeds take some)
        assert len(specks) >= tracker._speck_run


@pytest.mark.parametrize("height", [480, 479, 478])
def test_whole_frame_search_judges_specks_by_the_top_and_bottom_edges_too(height):
    # specks on the first sampled rows and the last (the frame's last row is sampled too), some in a corner
    tracker = BallTracker()
    colour = (30, 125, 255)
    for row in [0, 1, 3, 6, height - 1, height - 2, height - 3, height - 4]:
        frame = np.full((height, 640, 3), 200, np.uint8)
        for k in range(1, 6):
            frame[row, 100 * k:100 * k + k] = colour
            frame[max(0, row - 1):row + 2, 100 * k + 40:100 * k + 40 + k] = colour
        frame[row, 0:2] = colour  # in a corner
        frame[row, 637:640] = colour
        _same_blocks(tracker, frame)
    cv2.circle(frame, (300, height - 5), 8, colour, -1)
    assert _same_blocks(tracker, frame) >= 1


def test_every_speck_passed_over_at_an_edge_leaves_no_ball_in_the_whole_frame_pipeline():
    # the most a lone speck can hold, at every distance from each edge: where the search passes over
    # it, the whole-frame pipeline must find no ball in it
    tracker = BallTracker()
    passed = 0
    for k in range(1, 6):
        for room in range(7):
            for where in ["left", "right", "top", "bottom"]:
                frame = np.full((480, 640, 3), 200, np.uint8)
                row, col = {"left": (240, room), "right": (240, 640 - room - k), "top": (3 * (room // 3), 300),
                            "bottom": (477 - 3 * (room // 3), 300)}[where]
                _speck(frame, row, col, k)
                _, specks = tracker._seed_boxes(frame, tracker.search_pad)
                if specks:
                    passed += 1
                    assert not _whole_pipeline(tracker, frame), (k, room, where)
    assert passed >= 40
