"""``ballplate ik``: the bring-up tool, one pose to leg lengths, motor angles and steps."""

from __future__ import annotations


def register(sub, common) -> None:
    p = sub.add_parser("ik", parents=[common], help="inverse kinematics for one plate pose")
    p.add_argument("--height-mm", type=float, default=None,
                   help="the sketch's hz (default: the rig's home height)")
    p.add_argument("--roll-deg", type=float, default=0.0,
                   help="plate roll about plate x, degrees (default 0; the loop limits it to 10)")
    p.add_argument("--pitch-deg", type=float, default=0.0,
                   help="plate pitch about plate y, degrees (default 0)")
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    import json
    import math

    from ballplate.calibration.rig_file import load_rig
    from ballplate.geometry.kinematics import LEG_NAMES, Kinematics

    from ballplate.core.errors import BallplateError

    for flag, value in (("--roll-deg", args.roll_deg), ("--pitch-deg", args.pitch_deg)):
        if not (math.isfinite(value) and abs(value) <= 90.0):
            raise BallplateError(f"{flag} {value:.6g}: must be a finite angle within +-90 deg "
                                 "(the plate reaches about 20-35 deg)")
    rig = load_rig(args.rig)
    kin = Kinematics(rig)
    height_mm = rig.geometry.home_height_mm if args.height_mm is None else args.height_mm
    sol = kin.solve(height_mm / 1000.0, math.radians(args.roll_deg), math.radians(args.pitch_deg))
    if args.json:
        print(json.dumps({
            "height_mm": height_mm, "roll_deg": args.roll_deg, "pitch_deg": args.pitch_deg,
            "leg_mm": [round(float(v) * 1000.0, 6) for v in sol.leg_lengths],
            "motor_deg": [float(v) for v in sol.motor_deg],
            "steps": [int(v) for v in sol.steps],
        }))
        return 0
    print(f"pose: height {height_mm:.2f} mm, roll {args.roll_deg:.3f} deg, pitch {args.pitch_deg:.3f} deg")
    print(f"{'leg':<4}{'length mm':>12}{'motor deg':>12}{'steps':>8}")
    for i, name in enumerate(LEG_NAMES):
        print(f"{name:<4}{sol.leg_lengths[i] * 1000:>12.4f}{sol.motor_deg[i]:>12.4f}{int(sol.steps[i]):>8d}")
    return 0
