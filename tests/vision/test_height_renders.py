"""The ball's height from frames the tracker was not made on: a lifted ball, side light, JPEG.

The frames come from the independent renderer (``tests/scene_render.py``: its own camera,
lens distortion, a sun from one side, sRGB, Pillow's JPEG) with the ball lifted off the
plate. The bar here is generous (it catches a height that is badly wrong); the figures are
measured by ``benchmarks/bench_height.py``.
"""

from __future__ import annotations

import math

import numpy as np

from ballplate.core.errors import BallplateError
from ballplate.core.types import Block, Observation
from ballplate.geometry.ball_range import ball_centre_plate
from ballplate.geometry.camera import PinholeCamera
from ballplate.vision.height import BallHeight, rest_size_offset
from ballplate.vision.locate import BallLocator
from ballplate.vision.tracker import BallTracker
from scene_render import Scene, SceneCamera, SceneRenderer, random_scene


def scene_camera(scene: Scene) -> PinholeCamera:
    """The scene's camera as ours: the world frame is the level plate's, its top surface at z = 0."""
    cam = SceneCamera(scene)
    return PinholeCamera(scene.width, scene.height, cam.K.copy(), cam.dist.copy(), cam.R.T.copy(),
                         cam.centre.copy())


class SceneMapper:
    """The scene's camera as a height mapping; the pose is the plate's rotation (world <- plate)."""

    def __init__(self, scene: Scene):
        self.camera = scene_camera(scene)
        self.radius = scene.ball_radius_m

    def to_plate_3d(self, u, v, size, pose):
        if size is None:
            raise BallplateError("height: no ball size")
        return ball_centre_plate(self.camera, pose, np.zeros(3), self.radius, u, v, float(size[0]), float(size[1]))


def lifted_frames(n: int, seed: int, width: int, height: int, jpeg_quality: int | None = 90,
                  lift_mm: tuple[float, float] = (5.0, 80.0), **light):
    """n (frame, plate rotation, lift m): the ball lifted uniformly in ``lift_mm`` above the plate, side light.

    The ball is drawn where its image stays in view (closer to the lens, it images farther out);
    ``lift_mm = (0, 0)`` gives the ball resting on the plate. ``light`` fixes scene keys
    (``sun_azimuth_deg`` ...) that are otherwise drawn at random for every frame.
    """
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        lift = rng.uniform(*lift_mm) / 1000.0
        scene = random_scene(rng, width, height, shadow="hard" if len(out) % 2 else "soft", **light)
        r = scene.ball_radius_m
        shrink = (scene.camera_height_m - r - lift) / (scene.camera_height_m - r)
        scene = Scene(**{**scene.__dict__, "ball_xy_m": (scene.ball_xy_m[0] * shrink, scene.ball_xy_m[1] * shrink)})
        renderer = SceneRenderer(scene)
        renderer.ball = renderer.Rp @ np.array([scene.ball_xy_m[0], scene.ball_xy_m[1], r + lift])
        frame, truth = renderer.render(rng, jpeg_quality)
        if truth["visible"]:
            out.append((frame, renderer.Rp, lift))
    return out


def located(frames, whole_pixels: bool = False) -> list[Observation]:
    """The frames through the tracker; ``whole_pixels`` keeps only the blob's whole-pixel box,
    as a Pixy2's block gives it."""
    locator = BallLocator()
    out = []
    for k, (frame, _, _) in enumerate(frames):
        ball, _ = BallTracker().update(frame)
        if ball is not None and whole_pixels:
            ball = Block(ball.signature, round(ball.x), round(ball.y), ball.width, ball.height)
        out.append(locator.locate(Observation(t=0.0, frame_index=k, pixel=None, blocks=[ball] if ball else [])))
    return out


def errors_mm(frames, mapper: SceneMapper, whole_pixels: bool = False, offset_px: float = 0.0):
    """Height errors (mm) over the frames the tracker found, and how many it missed."""
    stage = BallHeight(mapper, size_offset_px=offset_px)
    errs, missed = [], 0
    for obs, (_, Rp, lift) in zip(located(frames, whole_pixels), frames):
        if obs.pixel is None:
            missed += 1
        else:
            errs.append(stage.measure(obs, Rp)[2] * 1000.0 - 1000.0 * (mapper.radius + lift))
    return np.asarray(errs), missed


def resting_offset(mapper: SceneMapper, seed: int, width: int, height: int, whole_pixels: bool = False,
                   n: int = 8, **light) -> float:
    """The size offset measured on frames of the ball resting on the plate (other scenes, same camera)."""
    rest = lifted_frames(n, seed, width, height, lift_mm=(0.0, 0.0), **light)
    return rest_size_offset(mapper, located(rest, whole_pixels), mapper.radius, [Rp for _, Rp, _ in rest])


def _figures(width, height, seed, resting=8):
    mapper = SceneMapper(Scene(width=width, height=height))
    offset = resting_offset(mapper, seed + 100, width, height, n=resting)
    errs, missed = errors_mm(lifted_frames(8, seed, width, height), mapper, offset_px=offset)
    return errs, missed, offset


def test_height_on_independent_side_lit_jpeg_renders_at_640x480():
    # the offset from 4 resting frames: 0.771 px against 0.775 from 8 (rms 4.16 against 4.15 mm); at the Pixy2's
    # size 4 frames move it (0.59 against 0.74 px, rms 9.7 against 7.6 mm), so that test keeps 8
    errs, missed, offset = _figures(640, 480, seed=5, resting=4)
    assert missed == 0 and -2.0 < offset < 2.0
    rms = math.sqrt(float(np.mean(errs ** 2)))
    # a pixel of width is ~7-9 mm of height here; badly wrong (a lost size, the wrong radius, no lens) is far more
    assert rms < 6.0 and np.max(np.abs(errs)) < 12.0, errs


def test_height_on_independent_side_lit_jpeg_renders_at_pixy2_resolution():
    errs, missed, offset = _figures(316, 208, seed=6)
    assert missed == 0 and -2.0 < offset < 2.0
    rms = math.sqrt(float(np.mean(errs ** 2)))
    # a pixel of width is ~13-18 mm of height here
    assert rms < 10.0 and np.max(np.abs(errs)) < 20.0, errs
