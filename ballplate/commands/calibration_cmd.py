"""``ballplate calibration show FILE`` (a summary) and ``calibration nominal`` (the rig's ideal camera)."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("calibration", parents=[common], help="inspect a calibration file")
    action = p.add_subparsers(dest="action", metavar="ACTION")
    show = action.add_parser("show", parents=[common], help="print a summary of a calibration file")
    show.add_argument("file", nargs="?", default=None, help="calibration file (default: the default location)")
    show.set_defaults(func=run_show)
    nominal = action.add_parser(
        "nominal", parents=[common],
        help="write the rig's nominal camera (from its config) as a calibration file",
        description="Write the camera the rig config describes (no lens distortion, the nominal pose) "
                    "as a calibration file: exact for `ballplate sim-rig`, a starting point for a real rig.")
    nominal.add_argument("--out", required=True, metavar="FILE", help="calibration file to write")
    nominal.add_argument("--force", action="store_true", help="replace an existing file")
    nominal.set_defaults(func=run_nominal)
    p.set_defaults(func=run_show, file=None)


def run_nominal(args) -> int:
    from pathlib import Path

    from ballplate.calibration.rig_file import load_rig
    from ballplate.calibration.calibfile import CalibrationData, CameraSection, now_iso
    from ballplate.core.errors import CalibrationError
    from ballplate.geometry.camera import PinholeCamera

    out = Path(args.out)
    if out.exists() and not args.force:
        raise CalibrationError(f"{out}: exists; pass --force to replace it")
    rig = load_rig(args.rig)
    cam = PinholeCamera.nominal(rig)
    data = CalibrationData(board="none (nominal camera of the rig config)", source=f"rig {rig.name}",
                           date=now_iso(), camera=CameraSection(cam.width, cam.height, cam.K, cam.dist, 0.0))
    try:
        data.write(out)
    except OSError as exc:
        raise CalibrationError(f"{out}: cannot write: {exc.strerror}") from None
    print(f"wrote {out}: the nominal {cam.width}x{cam.height} camera of rig '{rig.name}' "
          f"(f = {cam.K[0, 0]:.2f} px, {rig.camera.height_mm:g} mm above the plate)")
    return 0


def run_show(args) -> int:
    from pathlib import Path

    from ballplate.calibration.calibfile import default_path, read_calibration
    from ballplate.calibration.summary import summarize

    from ballplate.calibration.rig_file import load_rig
    from ballplate.core.errors import CalibrationError

    path = Path(args.file) if args.file else default_path()
    data = read_calibration(path)
    rig = load_rig(args.rig)
    cam = getattr(data, "camera", None)
    want = (rig.camera.width_px, rig.camera.height_px)
    if cam is not None and (cam.width, cam.height) != want:
        raise CalibrationError(f"{path}: a calibration for {cam.width}x{cam.height} frames, but the rig's camera "
                               f"is {want[0]}x{want[1]} (give --rig with that camera size)")
    print(summarize(data, path))
    return 0
