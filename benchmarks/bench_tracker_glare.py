"""Tracker on the real clip through glare: detections and whole-frame search speed vs a plain pass.

The plain pass is what any tutorial does: HSV threshold by the same
signature, then the largest outer contour (no shape checks). It has no notion
of roundness, so it is the detection ceiling on a clip whose ball is always in
view, and the speed floor a whole-frame search should match. One core
(OpenCV's threads off) so the figures are per core, in the process's CPU
time; ratios from one run.

    python benchmarks/bench_tracker_glare.py [--repeats N]
    python benchmarks/bench_tracker_glare.py --footage VIDEO   # detections only, on a whole source video

``--footage`` reads a video whose container repeats frames (the clip's source
holds about 11 fps of content at 250 fps) and keeps each frame that differs
from the last one kept by more than 8 in some pixel, as the clip was cut.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
CLIP = ROOT / "datasets" / "real-footage" / "clip_3200-4299.mp4"


def read_clip(path: Path) -> list:
    import cv2

    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    return frames


def distinct_frames(path: Path, threshold: int = 8):
    """Yield (index, frame) for each frame of ``path`` that differs from the last one kept by more than ``threshold``
    somewhere: one frame in memory at a time, as a whole source video is about 2 GB decoded."""
    import cv2
    import numpy as np

    cap = cv2.VideoCapture(str(path))
    last, k = None, 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        wide = frame.astype(np.int16)
        if last is None or int(np.abs(wide - last).max()) > threshold:
            yield k, frame
            last = wide
        k += 1


def detection_report(sig, frames, name: str) -> None:
    """Print the tracker's and the plain pass's detections on ``frames``, (index, frame) pairs taken in one pass."""
    from ballplate.vision.tracker import BallTracker

    tracker = BallTracker(sig)
    hits, plain_hits, indices, apart, shape = [], [], [], 0, None
    for k, frame in frames:
        ball, plain = tracker.update(frame)[0], plain_pass(sig, frame)
        indices.append(k)
        hits.append(ball is not None)
        plain_hits.append(plain is not None)
        shape = frame.shape
        # where both found something: the plain pass's largest blob away from the tracker's ball (the hand, the stick)
        if ball is not None and plain is not None and \
                math.hypot(ball.x - plain[0], ball.y - plain[1]) > 0.5 * max(ball.width, ball.height):
            apart += 1
    n = len(hits)
    if n == 0:
        raise SystemExit(f"bench_tracker_glare: error: no frames read from {name}")
    runs = [(indices[k], length) for k, length in missed_runs(hits)]
    st = tracker.stats
    print(f"{name}, {n} frames, {shape[1]}x{shape[0]}, signature green")
    print(f"default tracker: {sum(hits)}/{n} detected ({100 * sum(hits) / n:.1f} %), "
          f"window {st.window_searches}, wide {st.wide_searches}, full {st.full_searches}")
    print(f"plain threshold + largest contour: {sum(plain_hits)}/{n} ({100 * sum(plain_hits) / n:.1f} %)")
    print(f"frames where the plain pass's largest blob is not the tracker's ball (over a radius apart): {apart}")
    print(f"missed runs (first frame, length): {runs if runs else 'none'}")


def plain_pass(signature, frame):
    """(u, v) of the largest outer contour of the signature's threshold, or None."""
    import cv2

    mask = signature.mask(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    m = cv2.moments(max(contours, key=cv2.contourArea))
    return None if m["m00"] <= 0 else (m["m10"] / m["m00"], m["m01"] / m["m00"])


def missed_runs(hits: list[bool]) -> list[tuple[int, int]]:
    """(first frame, length) of every run of frames without a detection."""
    runs, start = [], None
    for k, hit in enumerate(hits + [True]):
        if not hit and start is None:
            start = k
        elif hit and start is not None:
            runs.append((start, k - start))
            start = None
    return runs


def paired_times(fns: dict, frames, repeats: int) -> dict:
    """CPU seconds per frame of each pass, the fastest of ``repeats`` rounds that run them in turn.

    Interleaved so that a shared machine's load falls on all of them alike,
    and in this process's CPU time, which leaves out the time other jobs hold
    the cores (every pass runs on one thread).
    """
    best = {name: float("inf") for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            tic = time.process_time()
            for f in frames:
                fn(f)
            best[name] = min(best[name], time.process_time() - tic)
    return {name: t / len(frames) for name, t in best.items()}


def search_split(tracker, frames, repeats: int) -> dict:
    """Milliseconds per frame of the whole-frame search up to each of its stages, and of the plain pass's threshold.

    Each stage runs the search from the start up to its end, so the figures
    add up: the differences are what each stage costs.
    """
    import cv2

    pad = tracker.search_pad

    def regions(f):
        return tracker._search_regions(f, pad)

    def gated(f):
        H, W = f.shape[:2]
        return [tracker._region_masks(*region, pad, W, H) for region in regions(f)]

    stages = {
        "sampled rows": tracker._sampled_mask,
        "seed boxes": lambda f: tracker._seed_boxes(f, pad),
        "grown regions": regions,
        "region gates": gated,
        "whole search": tracker.detect,
        "plain threshold": lambda f: tracker.signature.mask(cv2.cvtColor(f, cv2.COLOR_BGR2HSV)),
    }
    return {name: 1e3 * t for name, t in paired_times(stages, frames, repeats).items()}


def region_census(tracker, frames, repeats: int) -> dict:
    """What the whole-frame search does with its regions on these frames: how many a frame end where, and what
    each costs.

    A region ends refused by the gates (too small, too narrow, what its
    opening can leave too small for a ball, no pixel of the full signature),
    worked out (hysteresis, clean-up, shape checks) without a ball-like block,
    or worked out with one. Costs are microseconds a region from its gates on
    (its growing is in ``search_split``'s), the fastest of ``repeats``
    rounds, in the process's CPU time.
    """
    H, W = frames[0].shape[:2]
    pad = tracker.search_pad
    outcome: dict[str, list] = {"refused": [], "no block": [], "block": []}
    seeds = specks = 0

    def gates(region):
        return tracker._region_masks(*region, pad, W, H)

    def worked_out(region):
        return tracker._worked_out(region[0], gates(region), W, H)

    for f in frames:
        boxes, lone = tracker._seed_boxes(f, pad)
        seeds, specks = seeds + len(boxes), specks + len(lone)
        for region in tracker._search_regions(f, pad):
            if gates(region) is None:
                outcome["refused"].append(region)
            else:
                outcome["block" if worked_out(region) else "no block"].append(region)

    n = len(frames)
    census = {"seeds": seeds / n, "lone specks passed over": specks / n}
    for name, regions in outcome.items():
        work = gates if name == "refused" else worked_out
        per = paired_times({name: lambda r, work=work: [work(x) for x in r]}, [regions], repeats)[name]
        census[name] = (len(regions) / n, 1e6 * per / max(1, len(regions)))
    return census


def print_rendered(repeats: int) -> None:
    """The whole-frame search against the plain pass on bench_vision's rendered 640x480 frames (a tenth without a ball)."""
    from bench_vision import random_frames, rig_for

    from ballplate.vision.tracker import BallTracker

    rendered = [frame for frame, _ in random_frames(rig_for(640, 480), 60, seed=3, blur=False)]
    orange = BallTracker()
    t = paired_times({"search": orange.detect, "plain": lambda f: plain_pass(orange.signature, f)},
                     rendered, repeats)
    print(f"rendered 640x480 ({len(rendered)} frames, signature orange): whole-frame search "
          f"{1e3 * t['search']:.2f} ms/frame, plain {1e3 * t['plain']:.2f} ms/frame, "
          f"speed ratio {t['plain'] / t['search']:.2f}x the plain pass (target >= 1.0)")


def main(argv=None) -> int:
    import cv2

    from ballplate.vision.signatures import parse_signature
    from ballplate.vision.tracker import BallTracker

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="timing rounds (the fastest counts)")
    ap.add_argument("--footage", type=Path, metavar="VIDEO",
                    help="only the detections, on every distinct frame of this video (e.g. the clip's source)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    sig = parse_signature("green")
    if args.footage is not None:
        if not args.footage.is_file():
            raise SystemExit(f"bench_tracker_glare: error: no such video: {args.footage}")
        detection_report(sig, distinct_frames(args.footage), f"footage: {args.footage.name}, distinct frames")
        return 0
    frames = read_clip(CLIP)

    detection_report(sig, enumerate(frames), f"clip: {CLIP.name}")

    search = BallTracker(sig)

    def whole_pipeline(frame):  # the whole-frame pipeline: the darker shades worked out over the whole frame
        return search.detect(frame, raw=search._colour_mask(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)))

    t = paired_times({"search": search.detect, "pipeline": whole_pipeline,
                      "plain": lambda f: plain_pass(sig, f)}, frames, args.repeats)
    print(f"whole-frame search: tracker {1e3 * t['search']:.2f} ms/frame, plain {1e3 * t['plain']:.2f} ms/frame, "
          f"speed ratio {t['plain'] / t['search']:.2f}x the plain pass (target >= 1.0)")
    print(f"  (the limb hysteresis over the whole frame instead: {1e3 * t['pipeline']:.2f} ms/frame, "
          f"{t['plain'] / t['pipeline']:.2f}x the plain pass)")
    split = search_split(search, frames, args.repeats)
    print("  the search up to each stage (ms/frame): " + ", ".join(f"{k} {v:.2f}" for k, v in split.items()
                                                                  if k != "plain threshold")
          + f"; the plain pass's conversion and threshold alone {split['plain threshold']:.2f}")
    census = region_census(search, frames, args.repeats)
    print(f"  regions a frame: {census['seeds']:.2f} seeds grown, {census['lone specks passed over']:.2f} lone specks "
          "passed over; " + ", ".join(f"{census[k][0]:.2f} {label} ({census[k][1]:.1f} us a region)" for k, label in
                                      (("refused", "refused by the gates"), ("no block", "worked out, no ball"),
                                       ("block", "worked out, a ball"))))

    print_rendered(args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
