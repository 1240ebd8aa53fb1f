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
    "--whole-arc": ("whole_arc", float, "rim fit for a lopsided disk whose outline follows less than this share "
                                         "of its circle (a side too dark to see; e.g. 0.75; 0 = off)"),
    "--limb-value": ("limb_value", int, "darkest value (0-255) of the ball's colour that joins a blob the "
                                        "signature finds (the shaded limb); 255 = off"),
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
    src.add_argument("--baud", type=int, default=None, help="Pixy2 UART baud rate (default 19200)")
    src.add_argument("--frames", type=int, metavar="N", help="stop after N frames")
    src.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of source time")
    src.add_argument("--fps", type=float, help="frame rate of an image folder (default 30) or to ask of a camera")
    src.add_argument("--realtime", action="store_true", help="pace a replay at its recorded rate")
    tr = p.add_argument_group("tracker")
    tr.add_argument("--signature", metavar="SPEC",
                    help="orange (default), green, red, yellow, blue, H,S,V:H,S,V or a file from 'ballplate teach'")
    from ballplate.vision.tracker_params import TrackerParams  # light: no numpy

    defaults = TrackerParams()
    for flag, (field, typ, text) in TRACKER_FLAGS.items():
        tr.add_argument(flag, type=typ, default=None, metavar=typ.__name__.upper(),
                        help=f"{text} (default {getattr(defaults, field)})")
    tr.add_argument("--no-window", action="store_true", help="search the full frame every time")
    tr.add_argument("--no-fast-path", action="store_true",
                    help="always clean the mask up, even when the window holds one clean disk")
    mp = p.add_argument_group("mapping")
    mp.add_argument("--calibration", metavar="FILE", help="calibration file for the pixel -> plate mapping")
    mp.add_argument("--mapping", choices=("camera", "paper-linear", "none"), default=None,
                    help="without --calibration: the rig's nominal camera (the default when no calibration "
                         "file is found), the sketch's linear mapping, or none")
    mp.add_argument("--no-silhouette-correction", action="store_true",
                    help="feed a camera mapping the blob centre as is, not the sphere centre behind it")
    mp.add_argument("--height", action="store_true",
                    help="measure the ball's height above the plate from its apparent size (a z_mm column "
                         "in --out); needs a camera mapping and frames or Pixy2 blocks")
    es = p.add_argument_group("estimator (the Kalman filter balance uses; needs a mapping)")
    es.add_argument("--estimator-param", action="append", metavar="KEY=VALUE",
                    help="estimator parameter (repeatable): meas_noise_mm, process_accel, init_speed, "
                         "gate, max_rejects, coast_limit_s")
    es.add_argument("--no-estimator", action="store_true", help="do not run the estimator")
    out = p.add_argument_group("outputs")
    out.add_argument("--out", metavar="FILE.csv",
                     help="per-frame table: frame,t_s,detected,u_px,v_px,x_mm,y_mm (and z_mm with --height), "
                          "rejected (why the health stage refused the pixel: outside_frame, off_plate)")
    out.add_argument("--save", metavar="FILE.rrd", help="Rerun recording: frames, masks, blocks, trajectory")
    out.add_argument("--no-images", action="store_true", help="with --save: leave frames and masks out")
    out.add_argument("--record", metavar="DIR", help="record what was tracked as a dataset")
    out.add_argument("--record-frames", choices=("jpg", "png", "none"), default="jpg",
                     help="with --record: store frames as (default jpg)")
    out.add_argument("--summary-json", metavar="FILE", help="write the summary figures as JSON")
    out.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def options_from(args):
    """The flags as :class:`ballplate.app.track.TrackOptions`."""
    from ballplate.app.track import TrackOptions
    from ballplate.commands.balance import parse_params

    params = {field: getattr(args, flag[2:].replace("-", "_")) for flag, (field, _, _) in TRACKER_FLAGS.items()}
    if args.no_window:
        params["use_window"] = False
    if args.no_fast_path:
        params["fast_path"] = False
    return TrackOptions(
        rig=args.rig, replay=args.replay, camera=args.camera, pixy2=args.pixy2, baud=args.baud,
        frames=args.frames, duration_s=args.duration, fps=args.fps, realtime=args.realtime,
        signature=args.signature, tracker_params={k: v for k, v in params.items() if v is not None},
        calibration=args.calibration, mapping=args.mapping,
        silhouette_correction=not args.no_silhouette_correction, height=args.height, estimator=not args.no_estimator,
        estimator_params=parse_params(args.estimator_param, "--estimator-param"), out=args.out, save=args.save,
        images=not args.no_images, record=args.record, record_frames=args.record_frames,
        summary_json=args.summary_json, progress=not args.no_progress)


def run(args) -> int:
    from ballplate.app.track import track

    report = track(options_from(args))
    for line in report.lines:
        print(line)
    return report.exit_code
