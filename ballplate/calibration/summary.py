"""A human summary of a calibration file (``ballplate calibration show``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ballplate.calibration.calibfile import CalibrationData, rodrigues


def summarize(data: CalibrationData, path: Path | None = None) -> str:
    lines = [f"calibration {path}" if path else "calibration"]
    lines.append(f"  board {data.board or '-'}, source {data.source or '-'}, date {data.date or '-'}")
    c = data.camera
    if c is None:
        lines.append("  camera: none (points only)")
    else:
        K = c.K
        hfov = 2 * math.degrees(math.atan2(c.width / 2, K[0, 0]))
        lines.append(f"  camera {c.width}x{c.height}: fx {K[0, 0]:.3f} fy {K[1, 1]:.3f} cx {K[0, 2]:.3f} "
                     f"cy {K[1, 2]:.3f} px (hfov {hfov:.1f} deg), RMS {c.rms_px:.4f} px")
        lines.append("    distortion k1 {:.5f} k2 {:.5f} p1 {:.6f} p2 {:.6f} k3 {:.5f}".format(*c.dist))
    p = data.plate
    if p is None:
        lines.append("  plate pose: none (the rig's nominal camera pose is used)")
    else:
        R = rodrigues(p.rvec)
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, -R[2, 2]))))  # optical axis vs plate normal
        lines.append(f"  plate pose: camera-from-plate tvec {np.round(p.tvec * 1000, 2).tolist()} mm, "
                     f"optical axis {tilt:.2f} deg off the plate normal, RMS {p.rms_px:.4f} px, "
                     f"{p.views} view(s)")
        dv = p.derived
        if "centre_px" in dv:
            lines.append(f"    plate centre ({dv['centre_px'][0]:.2f}, {dv['centre_px'][1]:.2f}) px, "
                         f"plate +x at {dv.get('plate_x_image_deg', float('nan')):.2f} deg in the image, "
                         f"axis swap {'yes' if dv.get('axis_swap') else 'no'}, "
                         f"{dv.get('mm_per_px', float('nan')):.4f} mm/px at the ball centre")
            lines.append("    (the paper's sketch hard-codes the centre (158, 104) px, ball x = Pixy y, and "
                         f"{2 * 240 / 208:.3f} / {2 * 240 / 316:.3f} mm/px along x / y)")
    q = data.points
    if q is None:
        lines.append("  point calibration: none")
    else:
        lines.append(f"  point calibration ({q.model}) from {q.marks} marks: residual RMS {q.rms_mm:.2f} mm, "
                     f"max {q.max_mm:.2f} mm")
    return "\n".join(lines)
