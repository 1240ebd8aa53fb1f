"""``ballplate calibrate``: board calibration (intrinsics, plate pose) or the Pixy2 point calibration."""

from __future__ import annotations

from ..errors import CalibrationError


def _pair(text: str) -> tuple[float, float]:
    import math

    parts = text.split(",")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 2 or not all(math.isfinite(v) for v in vals):
        raise CalibrationError(f"--board-offset-mm: expected X,Y in mm, got {text!r}")
    return vals


def register(sub, common) -> None:
    p = sub.add_parser(
        "calibrate", parents=[common],
        help="calibrate the camera and plate from a board, or a Pixy2 from ball marks",
        description="Board mode: --board SPEC with --images/--camera (intrinsics) and/or --plate-images "
                    "(the board lying on the plate at home: camera-to-plate pose). Point mode: --points.")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--board", metavar="SPEC",
                      help="chessboard:COLSxROWS:SQUARE_MM or charuco:SQUARESXxSQUARESY:SQUARE_MM:MARKER_MM:DICT")
    mode.add_argument("--points", action="store_true",
                      help="Pixy2 point calibration: the ball on known marks")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--images", metavar="DIR_OR_VIDEO", help="folder of images (or one video) of the board")
    src.add_argument("--camera", type=int, metavar="N", help="live OpenCV camera index")
    p.add_argument("--views", type=int, default=20, help="views to capture with --camera (default 20)")
    p.add_argument("--plate-images", metavar="DIR_OR_FILE",
                   help="views of the board lying on the plate at the home pose")
    p.add_argument("--board-offset-mm", type=str, default="0,0", metavar="X,Y",
                   help="board centre from the plate centre, plate frame (default 0,0)")
    p.add_argument("--board-thickness-mm", type=float, default=0.0, help="board top above the plate")
    p.add_argument("--board-yaw-deg", type=float, default=0.0,
                   help="board x axis from plate +x about the normal (default 0)")
    p.add_argument("--no-reject", action="store_true", help="keep outlier views")
    p.add_argument("--marks", metavar="FILE", help="--points: CSV of marks name,x_mm,y_mm (default: 9 marks)")
    p.add_argument("--blocks", metavar="FILE",
                   help="--points: recorded blocks (a dataset with a mark column, or CSV frame,t_s,u_px,v_px,mark); "
                        "without it the Pixy2 is read live")
    p.add_argument("--port", default=None, help="--points live: the Pixy2 serial port")
    p.add_argument("--samples", type=int, default=30, help="--points live: blocks averaged per mark")
    p.add_argument("--record", metavar="DIR", help="--points live: also record the blocks as a dataset")
    p.add_argument("--out", metavar="FILE", default=None,
                   help="calibration file (default: see docs/calibration.md)")
    p.add_argument("--force", action="store_true", help="replace the file even if the new result is worse")
    p.add_argument("--report", metavar="DIR", help="write PNGs of detections, errors, coverage, preview")
    p.add_argument("--save", metavar="FILE.rrd", help="log the detections to a Rerun recording")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ..calibration.calibfile import default_path
    from ..config import load_rig

    rig = load_rig(args.rig)
    out = Path(args.out) if args.out else default_path()
    if args.points:
        from ..calibration.points import run_points_command

        return run_points_command(args, rig, out)
    return _run_board(args, rig, out)


def _run_board(args, rig, out) -> int:
    import math
    from pathlib import Path

    from ..calibration.boards import BoardSpec
    from ..calibration.run import format_report, run_board
    from ..calibration.views import camera_views, open_views

    spec = BoardSpec.parse(args.board)
    offset = _pair(args.board_offset_mm)
    for name, val in (("--board-thickness-mm", args.board_thickness_mm), ("--board-yaw-deg", args.board_yaw_deg)):
        if not math.isfinite(val):
            raise CalibrationError(f"{name}: must be finite")
    if args.board_thickness_mm < 0:
        raise CalibrationError("--board-thickness-mm: must not be negative")
    if args.save and not args.save.endswith(".rrd"):
        raise CalibrationError(f"--save {args.save}: expected a .rrd file name")
    views = label = None
    if args.images:
        views, label = open_views(args.images), args.images
    elif args.camera is not None:
        from ..calibration.boards import Detection, detect

        if args.views < 4:
            raise CalibrationError("--views: need at least 4")
        import sys

        from tqdm import tqdm

        frames = camera_views(args.camera, args.views, lambda f: isinstance(detect(spec, f), Detection))
        views = list(tqdm(frames, total=args.views, desc="capturing (move the board)", unit="view",
                          file=sys.stderr, disable=not sys.stderr.isatty(), leave=False))
        label = f"camera {args.camera}"
    plate = plate_label = None
    if args.plate_images:
        plate, plate_label = open_views(args.plate_images), args.plate_images
    result = run_board(spec, views, label or "", plate, plate_label or "", out, args.force,
                       not args.no_reject, offset, args.board_thickness_mm, args.board_yaw_deg,
                       rig.ball.radius, write=False,
                       keep_images=bool(args.report or args.save))
    cam = result.data.camera
    if cam is not None and (cam.width, cam.height) != (rig.camera.width_px, rig.camera.height_px):
        result.notes.append(f"note: this camera is {cam.width}x{cam.height} but the rig's is "
                            f"{rig.camera.width_px}x{rig.camera.height_px}; track/balance will refuse the "
                            "file until camera.width_px/height_px in the rig config match")
    if args.report and Path(args.report).exists() and not Path(args.report).is_dir():
        raise CalibrationError(f"--report {args.report}: exists and is not a folder")
    if args.report or args.save:
        from ..calibration.report import write_report, write_rerun

        if args.report:
            write_report(result, spec, rig, Path(args.report))
        if args.save:
            write_rerun(result, Path(args.save))
    result.wrote = result.data.write(out)
    print(format_report(result))
    return 0
