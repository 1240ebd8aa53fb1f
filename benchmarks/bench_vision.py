"""Vision benchmark: tracker accuracy on rendered frames, throughput vs a HoughCircles baseline, replay speed.

Prints figures and ratios side by side from one run (no assertions; the
targets are printed next to the measurements). One core: OpenCV's own threads
are switched off so the figures are per core.

    python benchmarks/bench_vision.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def rig_for(width: int, height: int):
    from ballplate.core.config import from_dict

    return from_dict({"camera": {"width_px": width, "height_px": height}}, name=f"{width}x{height}")


def random_frames(rig, n: int, seed: int, blur: bool):
    """Frames at random ball positions and tilts; a tenth with no ball."""
    from ballplate.vision.render import RenderOptions, RigRenderer

    opts = RenderOptions(exposure_s=1 / 120 if blur else 0.0, jpeg_quality=90)
    renderer = RigRenderer(rig, options=opts, seed=seed)
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(n):
        pose = (rig.geometry.home_height, rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12))
        if k % 10 == 9:
            frames.append(renderer.render(None, pose))
            continue
        xy = (rng.uniform(-0.15, 0.15), rng.uniform(-0.2, 0.2))
        vel = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)) if blur else None
        frames.append(renderer.render(xy, pose, vel))
    return frames


def trajectory_frames(rig, n: int, seed: int):
    """Consecutive 60 fps frames of a ball on half a 100 mm circle at 0.31 m/s (2 s period).

    Played back and forth, so the ball also reverses abruptly at each end.
    """
    from ballplate.vision.render import RigRenderer

    renderer = RigRenderer(rig, seed=seed)
    out = []
    for k in range(n):
        a = 2 * math.pi * k / 120
        out.append(renderer.render((0.10 * math.cos(a), 0.10 * math.sin(a)),
                                   (rig.geometry.home_height, 0.03 * math.sin(a), 0.03 * math.cos(a)))[0])
    return out


def hough(frame, r_px: float, blur: bool = False):
    """The baseline: grey, optionally the textbook 5x5 median blur, HOUGH_GRADIENT in the radius band.

    On these frames the blur makes Hough slower and less accurate, so both are shown.
    """
    import cv2

    gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if blur:
        gray = cv2.medianBlur(gray, 5)
    circles = cv2.HoughCircles(gray, cv2.HOUGH_GRADIENT, dp=1, minDist=gray.shape[0],
                               param1=100, param2=18, minRadius=int(0.7 * r_px), maxRadius=int(1.4 * r_px) + 1)
    if circles is None:
        return None
    return float(circles[0, 0, 0]), float(circles[0, 0, 1])


def accuracy(frames, detect):
    """RMS centre error on visible balls, detection rate, false detections, RMS vs the projected centre."""
    err, err_c, vis, hits, empty, false = [], [], 0, 0, 0, 0
    for frame, truth in frames:
        got = detect(frame)
        if truth["visible"]:
            vis += 1
            if got is not None:
                hits += 1
                err.append(math.hypot(got[0] - truth["u_px"], got[1] - truth["v_px"]))
                err_c.append(math.hypot(got[0] - truth["centre_u_px"], got[1] - truth["centre_v_px"]))
        elif not truth["ball"]:
            empty += 1
            false += got is not None
    rms = math.sqrt(np.mean(np.square(err))) if err else float("nan")
    rms_c = math.sqrt(np.mean(np.square(err_c))) if err_c else float("nan")
    return {"rms": rms, "max": max(err) if err else float("nan"), "rate": hits / max(vis, 1),
            "visible": vis, "empty": empty, "false": false, "rms_centre": rms_c}


def fresh_tracker_detect():
    from ballplate.vision.tracker import BallTracker

    tracker = BallTracker()

    def detect(frame):
        tracker.reset()  # independent frames: no window
        ball, _ = tracker.update(frame)
        return None if ball is None else (ball.x, ball.y)

    return detect


def throughput(frames, fn, min_time: float):
    n = 0
    t0 = time.perf_counter()
    seq = frames + frames[::-1]  # back and forth keeps the motion continuous
    while True:
        for f in seq:
            fn(f)
        n += len(seq)
        dt = time.perf_counter() - t0
        if dt >= min_time:
            return n / dt


def tracker_rate(frames, use_window: bool, min_time: float):
    from ballplate.vision.tracker import BallTracker, TrackerParams

    tracker = BallTracker(params=TrackerParams(use_window=use_window))
    rate = throughput(frames, tracker.update, min_time)
    return rate, tracker.stats


def replay_speed(tmp: Path, quick: bool):
    """Replay run1 (frames) and a block copy of it through the pipeline, Rerun logging to a file."""
    from ballplate.calibration.rig_file import load_rig
    from ballplate.geometry.mapping import PaperLinearMapper
    from ballplate.pipeline.loop import Pipeline
    from ballplate.pipeline.track_rerun_sink import TrackRerunSink
    from ballplate.sources.dataset import DatasetSource
    from ballplate.sources.dataset_format import DatasetWriter
    from ballplate.vision.locate import BallLocator
    from ballplate.vision.tracker import BallTracker

    rig = load_rig(None)
    run1 = ROOT / "datasets" / "run1"
    results = {}
    # a block dataset: run1's detections without images, repeated to about 60 s of data
    blocks = tmp / "blocks"
    src = DatasetSource(run1, load_frames=False)
    rows = list(src)
    period = 1 / 60
    copies = 3 if quick else 9
    with DatasetWriter(blocks, {"fps": 60.0, "synthetic": True, "source": {"kind": "bench"}}) as w:
        k = 0
        for _ in range(copies):
            for obs in rows:
                obs.frame_index, obs.t = k, k * period
                w.write_frame(obs)
                k += 1
    cases = (("block dataset", blocks, False, False), ("frames, images+masks in rrd", run1, True, True),
             ("frames, no images in rrd", run1, True, False))
    for name, path, load, images in cases:
        source = DatasetSource(path, load_frames=load, warn=lambda m: None)
        decode = [0.0]
        read = source.read

        def timed_read(read=read, decode=decode):
            t0 = time.perf_counter()
            obs = read()
            decode[0] += time.perf_counter() - t0
            return obs

        source.read = timed_read
        tracker = BallTracker() if load else None
        sink = TrackRerunSink(tmp / f"{len(results)}.rrd", log_images=images, log_masks=images, tracker=tracker)
        locator = BallLocator(tracker)
        loop = Pipeline(rig, source, locator, PaperLinearMapper(rig), sinks=[sink])
        t0 = time.perf_counter()
        result = loop.run()
        wall = time.perf_counter() - t0
        frames = len(result.records)
        results[name] = {"frames": frames, "wall_s": wall, "x_realtime": frames / 60.0 / wall,
                         "decode_share": decode[0] / wall, "track_share": locator.seconds / wall}
    return results


def main(argv=None) -> int:
    import cv2

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer frames, shorter timing (CI smoke)")
    ap.add_argument("--section", choices=("all", "accuracy", "shading", "throughput", "replay"), default="all")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    n_acc = 60 if args.quick else 200
    min_time = 0.5 if args.quick else 2.0

    want = (lambda name: args.section in ("all", name))
    cases = {}
    if want("accuracy") or want("throughput"):
        accuracy_section(args, n_acc, cases, show=want("accuracy"))
    if want("shading"):
        shading_section(args)
    if want("throughput"):
        throughput_section(args, cases, min_time)
    if want("replay"):
        replay_section(args)
    return 0


def accuracy_section(args, n_acc, cases, show=True):
    def say(text):
        if show:
            print(text)

    say("== accuracy on rendered frames (silhouette-centroid truth; target rms < 0.3 px, "
          ">= 99.5% detected, 0 false) ==")
    say(f"{'case':<34}{'frames':>7}{'rms px':>9}{'max px':>9}{'detected':>10}{'false':>7}"
          f"{'rms vs proj. centre':>21}")
    for (w, h) in ((316, 208), (640, 480)):
        rig = rig_for(w, h)
        for blur in (False, True):
            if not show and blur:
                continue
            n = n_acc if w == 316 else n_acc // 2
            frames = random_frames(rig, n, seed=5 + blur, blur=blur)
            name = f"{w}x{h} {'blur 1/120 s' if blur else 'sharp'} jpeg90"
            acc = accuracy(frames, fresh_tracker_detect())
            cases[(w, blur)] = (frames, acc)
            say(f"{name:<34}{len(frames):>7}{acc['rms']:>9.3f}{acc['max']:>9.3f}{acc['rate'] * 100:>9.2f}%"
                  f"{acc['false']:>4}/{acc['empty']:<3}{acc['rms_centre']:>17.3f}")


def shading_section(args):
    """Side light on frames we did not render (tests/scene_render.py) and on our own side-lit renders.

    Targets: <= 0.5 px RMS on PNG, <= 1.0 px on JPEG. Each row also gives the
    tracker without the limb hysteresis and the rim check (value floor only).
    """
    sys.path.insert(0, str(ROOT / "tests"))
    from scene_render import scene_frames

    from ballplate.vision.render import RenderOptions, RigRenderer
    from ballplate.vision.tracker import BallTracker, TrackerParams

    plain = TrackerParams(limb_value=255, whole_arc=0.0)

    def detect_with(params):
        def detect(frame):
            ball, _ = BallTracker(params=params).update(frame)
            return None if ball is None else (ball.x, ball.y)
        return detect

    print("\n== shading: hard directional light from one side (target rms <= 0.5 px PNG, <= 1.0 px JPEG) ==")
    print(f"{'case':<52}{'frames':>7}{'rms px':>9}{'max px':>9}{'detected':>10}"
          f"{'value floor only: rms':>24}{'detected':>10}")

    def row(name, frames):
        new = accuracy(frames, detect_with(TrackerParams()))
        old = accuracy(frames, detect_with(plain))
        print(f"{name:<52}{new['visible']:>7}{new['rms']:>9.3f}{new['max']:>9.3f}{new['rate'] * 100:>9.1f}%"
              f"{old['rms']:>24.3f}{old['rate'] * 100:>9.1f}%")

    n = 16 if args.quick else 60
    for (w, h) in ((316, 208), (640, 480)):
        for shadow in ("soft", "hard"):
            for quality in (None, 90):
                frames = scene_frames(n if w == 316 else n // 2, seed=100 + w + (shadow == "hard"), width=w,
                                      height=h, shadow=shadow, jpeg_quality=quality)
                row(f"independent {w}x{h} {shadow} shadow {'PNG' if quality is None else 'JPEG 90'}", frames)
    for label, kw in (("sky 3 %", dict(sky=0.03)), ("linear sensor, sky 12 %", dict(srgb=False, sky=0.12)),
                      ("linear sensor, sky 4 % (limb at noise level)", dict(srgb=False, sky=0.04))):
        for quality in (None, 90):
            frames = scene_frames(n // 2, seed=7, width=316, height=208, shadow="hard", jpeg_quality=quality, **kw)
            row(f"independent 316x208 hard, {label} {'PNG' if quality is None else 'JPEG'}", frames)
    rng = np.random.default_rng(11)
    for hard in (True, False):
        for quality in (None, 90):
            rig = rig_for(316, 208)
            frames = []
            for k in range(n):
                opts = RenderOptions.side_lit(azimuth_deg=rng.uniform(0, 360), elevation_deg=rng.uniform(25, 55),
                                              hard_shadow=hard, jpeg_quality=quality)
                renderer = RigRenderer(rig, options=opts, seed=k)
                pose = (rig.geometry.home_height, rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12))
                frames.append(renderer.render((rng.uniform(-0.12, 0.12), rng.uniform(-0.16, 0.16)), pose))
            row(f"ours side_lit 316x208 {'hard' if hard else 'soft'} shadow "
                f"{'PNG' if quality is None else 'JPEG 90'}", frames)


def throughput_section(args, cases, min_time):
    print("\n== throughput, one core (target 640x480: >= 2000 frames/s with the window, "
          ">= 20x HoughCircles at equal or better accuracy) ==")
    for (w, h) in ((640, 480), (316, 208)):
        rig = rig_for(w, h)
        seq = trajectory_frames(rig, 30 if args.quick else 60, seed=9)  # quick: a quarter circle
        win, st = tracker_rate(seq, True, min_time)
        full, _ = tracker_rate(seq, False, min_time)
        frames, acc = cases[(w, False)]
        r_px = np.median([t["radius_px"] for _, t in frames if t["visible"]])
        print(f"{w}x{h}: tracker with window {win:8.0f} frames/s ({st.wide_searches} wider and {st.full_searches} "
              f"full-frame searches in {st.frames} frames), full frame every time {full:7.0f} frames/s; "
              f"tracker rms {acc['rms']:.3f} px, {acc['rate'] * 100:.1f}% found, {acc['false']} false")
        for blur in (True, False):
            hough_rate = throughput(seq, lambda f: hough(f, r_px, blur), min_time / 2)
            hacc = accuracy(frames, lambda f: hough(f, r_px, blur))
            label = "HoughCircles, median blur" if blur else "HoughCircles, no blur  "
            print(f"{'':9}{label} {hough_rate:6.0f} frames/s, rms {hacc['rms']:.3f} px "
                  f"({hacc['rate'] * 100:.1f}% found, {hacc['false']} false of {hacc['empty']} empty): "
                  f"tracker window/Hough {win / hough_rate:5.1f}x, full/Hough {full / hough_rate:4.1f}x")


def replay_section(args):
    print("\n== replay with Rerun logging to a file (target: block dataset >= 200x real time) ==")
    tmp = Path(tempfile.mkdtemp(prefix="bench-vision-"))
    try:
        for name, r in replay_speed(tmp, args.quick).items():
            print(f"{name:<30}{r['frames']:>6} frames in {r['wall_s']:6.2f} s = {r['x_realtime']:7.1f}x real time; "
                  f"source read+decode {r['decode_share'] * 100:4.1f}% of the time, tracker {r['track_share'] * 100:4.1f}%")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
