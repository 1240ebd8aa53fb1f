"""Height benchmark: the ball's height from its image's size, on frames the tracker was not made on.

The frames come from the independent renderer (``tests/scene_render.py``: its own camera with
lens distortion and a tilted axis, a sun from one side 25-55 deg up with a hard or soft shadow,
sRGB, Pillow's JPEG at quality 90, 4:2:0), the ball lifted 5-80 mm above a plate tilted up to
8 deg. The tracker finds the ball; its size gives the range along the ray
(``ballplate.geometry.ball_range``) and the 3D centre in the plate frame; the error is the
measured minus the true height (mm). Rows:

* size: the tracker's sub-pixel size (second moments of its outline), or its blob's whole-pixel
  box less one (a Pixy2 block's information);
* offset: none; ``rest, any light``: the edge bias measured on frames of the ball resting on the
  plate under other random lights (``vision.height.rest_size_offset``); ``rest, same light``:
  per session of one random light, measured under that light (a rig's lamp stays put).

Prints the table (no assertions; ``tests/vision/test_height_renders.py`` holds a generous bar).

    python benchmarks/bench_height.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "vision"))  # test_height_renders' scenes


def _light(rng) -> dict:
    """One random side light, as random_scene draws it."""
    return dict(sun_elevation_deg=rng.uniform(25, 55), sun_azimuth_deg=rng.uniform(0, 360),
                sun_radius_deg=rng.choice([0.0, rng.uniform(2.0, 6.0)]), sky=rng.uniform(0.06, 0.20))


def figures(width: int, height: int, n: int, sessions: int, seed: int) -> list[tuple]:
    """Rows (size, offset, n, missed, rms, worst, mean, offset px) at one resolution."""
    from scene_render import Scene
    from test_height_renders import SceneMapper, errors_mm, lifted_frames, resting_offset

    mapper = SceneMapper(Scene(width=width, height=height))
    frames = lifted_frames(n, seed, width, height)
    rows = []
    for whole, size in ((False, "sub-pixel"), (True, "whole-pixel box")):
        any_light = resting_offset(mapper, seed + 1, width, height, whole, n=max(8, n // 4))
        for label, offset in (("none", 0.0), ("rest, any light", any_light)):
            errs, missed = errors_mm(frames, mapper, whole, offset)
            rows.append((size, label, errs, missed, offset))
        # one light per session: the offset measured under it, the lifted frames under it
        rng = np.random.default_rng(seed + 2)
        errs, missed, offs = [], 0, []
        for s in range(sessions):
            light = _light(rng)
            off = resting_offset(mapper, seed + 10 + s, width, height, whole, n=4, **light)
            e, m = errors_mm(lifted_frames(max(4, n // sessions), seed + 20 + s, width, height, **light),
                             mapper, whole, off)
            errs.append(e)
            missed += m
            offs.append(off)
        rows.append((size, "rest, same light", np.concatenate(errs), missed, float(np.mean(offs))))
    return rows


def floor_mm(width: int, height: int) -> tuple[float, float]:
    """Height per pixel of width on the axis, ball on the plate and 80 mm above it (the scene's camera)."""
    from scene_render import Scene
    from test_height_renders import scene_camera
    from ballplate.geometry.ball_range import range_per_pixel

    scene = Scene(width=width, height=height)
    cam, r = scene_camera(scene), scene.ball_radius_m
    return tuple(1000.0 * range_per_pixel(cam, r, scene.camera_height_m - r - lift) for lift in (0.0, 0.08))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    args = ap.parse_args(argv)
    n, sessions = (12, 3) if args.quick else (40, 5)
    print("Height from the ball's image size: independent renders, ball 5-80 mm up, side light, JPEG q90")
    print()
    print("| resolution | size | offset (px) | frames | missed | RMS mm | worst mm | mean mm |")
    print("|---|---|---|---|---|---|---|---|")
    for width, height in ((640, 480), (316, 208)):
        tic = time.perf_counter()
        for size, label, errs, missed, offset in figures(width, height, n, sessions, seed=2027):
            rms = math.sqrt(float(np.mean(errs ** 2)))
            print(f"| {width}x{height} | {size} | {label} ({offset:+.2f}) | {len(errs)} | {missed} | "
                  f"{rms:.1f} | {float(np.max(np.abs(errs))):.1f} | {float(np.mean(errs)):+.1f} |")
        lo, hi = floor_mm(width, height)
        print(f"| {width}x{height} | floor: 1 px of width | | | | {lo:.1f} (on the plate) | "
              f"{hi:.1f} (80 mm up) | |  ({time.perf_counter() - tic:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
