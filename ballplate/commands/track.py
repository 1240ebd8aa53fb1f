"""``ballplate track``: run a source through the ball tracker (and the pixel-to-plate mapping).

For offline tuning every tracker knob is a flag, and the summary (detection
rate, dropouts, jitter at rest, accuracy against truth) is what two runs are
compared by.
"""

from __future__ import annotations

# flag -> (TrackerParams field, type, help); defaults live in TrackerParams
TRACKER_FLAGS = {
    "--min-radius-px": ("min_radius_px", float, "smallest ball radius accepted"),
    "--max-radius-px": ("max_radius_px", float, "largest ball radius accepted"),
    "--min-fill": ("min_fill", float, "blob area / enclosing-circle area, below = not a ball (0.5 = half disk)"),
    "--min-arc": ("min_arc", float, "share of the enclosing circle the outline must follow"),
    "--max-aspect": ("max_aspect", float, "longest / shortest bounding-box side"),
    "--full-disk-fill": ("full_disk_fill", float, "fill at which the centroid is used instead of a rim fit"),
    "--open-px": ("open_px", int, "opening kernel radius (speckle), 0 = off"),
    "--close-px": ("close_px", int, "closing kernel radius (glare holes), 0 = off"),
    "--window-scale": ("window_scale", float, "search window half-size in ball radii"),
    "--window-margin-px": ("window_margin_px", int, "search window extra margin"),
    "--wide-factor": ("wide_factor", float, "second search window, times the first, before the full frame"),
    "--max-blocks": ("max_blocks", int, "blocks kept per frame"),
    "--max-coast-frames": ("max_coast_frames", int, "frames a lost ball is looked for where it was"),
    "--size-ratio": ("size_ratio", float, "while tracking, a full-frame find must be within this size factor"),
}


def register(sub, common) -> None:
    p = sub.add_parser("track", parents=[common], help="track the ball in frames, a video, a dataset or a camera",
                       description="Track the ball and print detection rate, dropouts, jitter and accuracy.")
    src = p.add_argument_group("source (one of)")
    one = src.add_mutually_exclusive_group(required=True)
    one.add_argument("--replay", metavar="PATH", help="a dataset directory, a folder of PNG/JPEG images or a video")
    one.add_argument("--camera", type=int, metavar="N", help="a live OpenCV camera")
    one.add_argument("--pixy2", metavar="PORT", help="a Pixy2 on this serial port ('usb' for the vendor binding)")
    src.add_argument("--baud", type=int, default=19200, help="Pixy2 UART baud rate (default 19200)")
    src.add_argument("--frames", type=int, metavar="N", help="stop after N frames")
    src.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of source time")
    src.add_argument("--fps", type=float, help="frame rate of an image folder (default 30) or to ask of a camera")
    src.add_argument("--realtime", action="store_true", help="pace a replay at its recorded rate")
    tr = p.add_argument_group("tracker")
    tr.add_argument("--signature", metavar="SPEC",
                    help="orange (default), green, red, yellow, blue, H,S,V:H,S,V or a file from 'ballplate teach'")
    from ..vision.tracker import TrackerParams  # light: numpy and our own modules only

    defaults = TrackerParams()
    for flag, (field, typ, text) in TRACKER_FLAGS.items():
        tr.add_argument(flag, type=typ, default=None, metavar=typ.__name__.upper(),
                        help=f"{text} (default {getattr(defaults, field)})")
    tr.add_argument("--no-window", action="store_true", help="search the full frame every time")
    tr.add_argument("--no-fast-path", action="store_true",
                    help="always clean the mask up, even when the window holds one clean disk")
    mp = p.add_argument_group("mapping")
    mp.add_argument("--calibration", metavar="FILE", help="calibration file for the pixel -> plate mapping")
    mp.add_argument("--mapping", choices=("paper-linear", "camera", "none"), default="paper-linear",
                    help="without --calibration: the sketch's linear mapping (default), the rig's nominal "
                         "camera, or none")
    mp.add_argument("--no-silhouette-correction", action="store_true",
                    help="feed a camera mapping the blob centre as is, not the sphere centre behind it")
    es = p.add_argument_group("estimator (the Kalman filter balance uses; needs a mapping)")
    es.add_argument("--estimator-param", action="append", metavar="KEY=VALUE",
                    help="estimator parameter (repeatable): meas_noise_mm, process_accel, init_speed, "
                         "gate, max_rejects, coast_limit_s")
    es.add_argument("--no-estimator", action="store_true", help="do not run the estimator")
    out = p.add_argument_group("outputs")
    out.add_argument("--out", metavar="FILE.csv", help="per-frame table: frame,t_s,detected,u_px,v_px,x_mm,y_mm")
    out.add_argument("--save", metavar="FILE.rrd", help="Rerun recording: frames, masks, blocks, trajectory")
    out.add_argument("--no-images", action="store_true", help="with --save: leave frames and masks out")
    out.add_argument("--record", metavar="DIR", help="record what was tracked as a dataset")
    out.add_argument("--record-frames", choices=("jpg", "png", "none"), default="jpg",
                     help="with --record: store frames as (default jpg)")
    out.add_argument("--summary-json", metavar="FILE", help="write the summary figures as JSON")
    out.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _tracker(args):
    from ..vision.tracker import tracker_from_options

    params = {field: getattr(args, flag[2:].replace("-", "_")) for flag, (field, _, _) in TRACKER_FLAGS.items()}
    if args.no_window:
        params["use_window"] = False
    if args.no_fast_path:
        params["fast_path"] = False
    return tracker_from_options(args.signature, **params)


def _mapper(args, rig):
    """(mapper or None, the frame size it expects or None, a description)."""
    if args.calibration:
        # the calibration issue's loader: a tilt-aware camera mapping or a point fit
        from ..calibration.calibfile import load_calibration

        cal = load_calibration(args.calibration, rig)
        return _silhouette(args, cal.mapper()), None, f"calibration {args.calibration}"
    if args.mapping == "none":
        return None, None, "none"
    from ..calibration.mapping import CameraMapper, PaperLinearMapper

    size = (rig.camera.width_px, rig.camera.height_px)
    if args.mapping == "camera":
        return _silhouette(args, CameraMapper(rig)), size, "nominal camera of the rig"
    return PaperLinearMapper(rig), size, "paper-linear (the sketch's convertToMillimeters)"


def _silhouette(args, mapper):
    """A camera mapping fed the blob centre needs the perspective correction (vision/perspective.py)."""
    if args.no_silhouette_correction:
        return mapper
    from ..vision.perspective import corrected

    return corrected(mapper)


def _source(args, warn):
    from ..errors import DatasetError
    from ..vision.sources import WrappedSource, open_source

    if args.frames is not None and args.frames < 0:
        raise DatasetError(f"--frames {args.frames}: must not be negative")
    if args.duration is not None and args.duration < 0:
        raise DatasetError(f"--duration {args.duration}: must not be negative")
    if args.pixy2:
        from ..vision.pixy2_source import make_pixy2_source

        return WrappedSource(make_pixy2_source(args.pixy2, args.baud), kind="pixy2",
                             frames=args.frames, duration=args.duration, warn=warn)
    return open_source(replay=args.replay, camera=args.camera, frames=args.frames,
                       duration=args.duration, fps=args.fps, warn=warn)


def _estimator(args, rig, mapper):
    """The loop's Kalman filter, for offline tuning: filtered positions at capture time (no prediction)."""
    from ..commands.balance import parse_params
    from ..control.estimator import KalmanEstimator

    params = parse_params(args.estimator_param)
    if args.no_estimator or mapper is None:
        if params:
            from ..errors import BallplateError

            raise BallplateError("--estimator-param needs a mapping (--calibration or --mapping) and no --no-estimator")
        return None
    return KalmanEstimator(rig, rig.camera.frame_period, latency_s=0.0, **params)


def run(args) -> int:
    import json
    import sys

    from ..config import load_rig
    from ..errors import DatasetError
    from ..record import write_json_atomic
    from ..vision.track_run import CsvOut, TrackRun

    def warn(message: str) -> None:
        print(f"warning: {message}", file=sys.stderr)

    rig = load_rig(args.rig)
    tracker = _tracker(args)
    mapper, size, mapping_text = _mapper(args, rig)
    estimator = _estimator(args, rig, mapper)
    source = _source(args, warn)
    source.open()
    csv_out = rerun_log = writer = None
    try:
        if args.out:
            csv_out = CsvOut(args.out)
        meta = {"source": {**source.describe(), "replayed_by": "ballplate track"},
                "fps": source.fps, "width_px": source.width, "height_px": source.height,
                "signature": tracker.signature.to_dict(), "mapping": mapping_text,
                "calibration": args.calibration}
        if args.save:
            from ..vision.track_rerun import TrackRerunLog

            rerun_log = TrackRerunLog(args.save, log_images=not args.no_images, log_masks=not args.no_images,
                                      meta={k: v for k, v in meta.items() if not isinstance(v, dict)})
        if args.record:
            from ..record import DatasetWriter

            synthetic = bool(getattr(source, "meta", {}).get("synthetic")) if args.replay else False
            writer = DatasetWriter(args.record, {**meta, "synthetic": synthetic, "rig": rig.to_dict()},
                                   save_frames=None if args.record_frames == "none" else args.record_frames)
    except BaseException:
        for out in (csv_out, rerun_log):
            if out is not None:
                out.abort()
        source.close()
        raise
    runner = TrackRun(source, tracker, mapper, rig.geometry.home_height, csv_out, rerun_log, writer,
                      realtime=args.realtime, progress=not args.no_progress and args.camera is None,
                      expect_size=size, warn=warn, estimator=estimator)
    summary = runner.run()
    if summary.frames == 0:
        raise DatasetError("no frames were read from the source")
    summary.extra["tracker_ms_per_frame"] = (runner.track_s / summary.frames * 1000.0) if runner.tracker else None
    print(f"track: {source.describe().get('path', source.kind)} ({source.kind}), "
          f"signature {tracker.signature.name} {tracker.signature.spec()}, mapping {mapping_text}")
    for line in summary.lines():
        print("  " + line)
    if runner.interrupted:
        print("  stopped by Ctrl-C; outputs hold every frame up to then")
    for label, path in (("csv", args.out), ("rerun", args.save), ("dataset", args.record)):
        if path:
            print(f"  {label}: {path}")
    if args.summary_json:
        write_json_atomic(__import__("pathlib").Path(args.summary_json),
                          json.loads(json.dumps(summary.to_dict(), default=float)))
    return 0
