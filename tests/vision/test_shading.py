"""Shading: the ball's centre under hard directional light, its dark limb and cast shadow.

The frames come from a renderer that shares nothing with ours or the tracker
(``tests/scene_render.py``: sRGB camera, sun of finite size, Blinn-Phong, lens
distortion, Pillow's JPEG), and from our renderer's side-lit option.
"""

import math

import numpy as np
import pytest

from ballplate.core.config import load_rig
from ballplate.vision.render import RenderOptions, RigRenderer
from ballplate.vision.tracker import BallTracker, TrackerParams
from scene_render import scene_frames, scene_frames_encoded

RIG = load_rig(None)
# the tracker as it was before the limb hysteresis and the rim check
NO_LIMB = TrackerParams(limb_value=255, whole_arc=0.0)


def _rms(frames, params=None):
    errs, missed = [], 0
    for frame, truth in frames:
        if not truth["visible"]:
            continue
        ball, _ = BallTracker(params=params or TrackerParams()).update(frame)
        if ball is None:
            missed += 1
            continue
        errs.append((ball.x - truth["u_px"], ball.y - truth["v_px"]))
    e = np.asarray(errs)
    return math.sqrt(np.mean(np.sum(e ** 2, axis=1))), missed, len(errs)


@pytest.fixture(scope="module")
def independent():
    """{(shadow, jpeg quality): frames} at the Pixy2's 316x208: the PNG and JPEG frames of a shadow are the
    same 16 scenes, rendered once and written both ways."""
    out = {}
    for k, shadow in enumerate(("soft", "hard")):
        written = scene_frames_encoded(16, seed=40 + k, width=316, height=208, shadow=shadow, qualities=(None, 90))
        out.update({(shadow, quality): frames for quality, frames in written.items()})
    return out


@pytest.mark.parametrize("shadow", ["soft", "hard"])
@pytest.mark.parametrize("quality", [None, 90], ids=["png", "jpeg90"])
def test_independent_renders_hold_the_centre_under_side_light(independent, shadow, quality):
    frames = independent[(shadow, quality)]
    rms, missed, n = _rms(frames)
    assert missed == 0 and n >= 14
    assert rms <= (0.5 if quality is None else 1.0), rms
    # the value floor alone drops the shaded limb and pulls the centre toward the light
    old, _, _ = _rms(frames, NO_LIMB)
    assert old > 0.5 and old > 2 * rms, (old, rms)


def test_the_old_error_points_toward_the_light():
    """The bias the limb hysteresis removes: the centre moves toward the light, not at random."""
    frames = scene_frames(8, seed=7, width=316, height=208, shadow="hard", sun_azimuth_deg=0.0,
                          sun_elevation_deg=30.0)
    old = [BallTracker(params=NO_LIMB).update(f)[0] for f, _ in frames]
    du = [b.x - t["u_px"] for b, (_, t) in zip(old, frames) if b is not None]
    # the sun is toward +u (world +x is image right): every error points that way
    assert len(du) >= 5 and all(d > 0 for d in du) and np.mean(du) > 0.4, du
    du_new = [BallTracker().update(f)[0].x - t["u_px"] for f, t in frames]
    assert max(abs(d) for d in du_new) < 0.4, du_new


@pytest.mark.parametrize("hard", [True, False], ids=["hard-shadow", "soft-shadow"])
def test_our_side_lit_renders(hard):
    rng = np.random.default_rng(11 + hard)
    frames = []
    for k in range(20):
        opts = RenderOptions.side_lit(azimuth_deg=rng.uniform(0, 360), elevation_deg=rng.uniform(25, 55),
                                      hard_shadow=hard, jpeg_quality=90 if k % 2 else None)
        renderer = RigRenderer(RIG, options=opts, seed=k)
        pose = (RIG.geometry.home_height, rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12))
        frames.append(renderer.render((rng.uniform(-0.12, 0.12), rng.uniform(-0.16, 0.16)), pose))
    png = [f for k, f in enumerate(frames) if k % 2 == 0]
    jpg = [f for k, f in enumerate(frames) if k % 2]
    assert _rms(png)[0] <= 0.5 and _rms(jpg)[0] <= 1.0
    _, missed, _ = _rms(png, NO_LIMB)
    assert missed > 0  # most of this ball is too dark for the plain signature


def test_hard_shadow_has_a_sharp_edge_and_soft_one_a_penumbra():
    def profile(softness):
        opts = RenderOptions.side_lit(azimuth_deg=0.0, elevation_deg=30.0, shadow_softness=softness,
                                      noise_std=0.0)
        renderer = RigRenderer(RIG, options=opts)
        frame, truth = renderer.render((0.0, 0.0))
        # along image v through the shadow: the light is toward plate +x, the shadow toward -x
        row = frame[:, int(round(truth["u_px"])), 1].astype(float)
        return row

    hard, soft = profile(0.0), profile(0.6)
    steps_hard = np.abs(np.diff(hard))
    steps_soft = np.abs(np.diff(soft))
    # the hard edge drops in one pixel what the soft one spreads over several
    assert steps_hard.max() > 1.8 * steps_soft.max()
    assert hard.min() < soft.min() + 1.0


def test_tracking_a_moving_side_lit_ball_through_the_window_path():
    """Frame to frame (search window, fast path) as well as from a fresh start: the ball circles under
    a sun from one side whose shaded side faces where the window is tightest."""
    from scene_render import Scene, SceneRenderer

    rng = np.random.default_rng(3)
    tracker = BallTracker()
    errs = []
    for k in range(30):
        a = 2 * math.pi * k / 30
        scene = Scene(width=316, height=208, ball_xy_m=(0.08 * math.cos(a), 0.05 * math.sin(a)),
                      sun_azimuth_deg=240.0, sun_elevation_deg=35.0, sun_radius_deg=0.0, sky=0.08, supersample=5)
        frame, truth = SceneRenderer(scene).render(rng, 90 if k % 2 else None)
        ball, _ = tracker.update(frame)
        assert ball is not None, k
        errs.append(math.hypot(ball.x - truth["u_px"], ball.y - truth["v_px"]))
    assert tracker.stats.window_searches >= 28  # it did track in the window
    assert math.sqrt(np.mean(np.square(errs))) < 0.3 and max(errs) < 0.6, errs


def _hsv_frame(discs, size=(316, 208), background=(0, 0, 70)):
    """A BGR frame of flat HSV discs ``(x, y, r, (h, s, v))`` drawn in order on a grey background."""
    import cv2

    w, h = size
    hsv = np.zeros((h, w, 3), np.uint8)
    hsv[:] = background
    for x, y, r, colour in discs:
        cv2.circle(hsv, (x, y), r, colour, -1)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def test_the_limb_step_keeps_the_dark_pixels_joined_to_the_ball_and_no_other():
    """An orange ball whose far half is in shade (value 45: under the signature's floor of 90, over the
    limb floor of 16), and a small disc of that same dark orange 8 px beside it: the ball is found whole,
    centred on its true centre, and the dark disc, joined to no bright pixel, is no blob at all."""
    bright, dark = (12, 200, 230), (12, 200, 45)
    frame = _hsv_frame([(100, 104, 16, dark), (130, 104, 6, dark)])
    import cv2

    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    lit = _hsv_frame([(100, 104, 16, bright)])
    half = np.zeros(frame.shape[:2], bool)
    half[:, :100] = True  # the lit half, left of the centre
    disc = cv2.cvtColor(lit, cv2.COLOR_BGR2HSV)[:, :, 2] > 200
    frame[half & disc] = lit[half & disc]
    assert hsv[104, 130, 2] < 90 and hsv[104, 110, 2] < 90  # the dark parts are under the signature's floor
    blocks = BallTracker().detect(frame)
    assert blocks, "no ball"
    assert abs(blocks[0].x - 100) < 1.0 and abs(blocks[0].y - 104) < 1.0, (blocks[0].x, blocks[0].y)
    assert blocks[0].width >= 30  # the shaded half belongs to it
    assert all(abs(b.x - 130) > 5 for b in blocks), [(b.x, b.y) for b in blocks]
