"""Camera-to-plate offsets: where the plate is in the camera frame, from a board lying on it.

The board lies printed face up on the plate at the home pose, its centre at
``offset`` from the plate centre, its top ``thickness`` above the plate surface,
its x axis (along the COLS corners, away from the black corner square) along
plate +x turned by ``yaw`` about the plate normal. Every corner is then known in
the plate frame, and one ``solvePnP`` over all views gives the camera-from-plate
pose directly. From it follow the constants the paper's sketch hard-codes: the
plate centre in pixels, the rotation and axis swap between image and plate, and
the scale at the plate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballplate.calibration.boards import BoardSpec, Detection
from ballplate.core.errors import CalibrationError


@dataclass
class PlatePose:
    rvec: np.ndarray  # camera-from-plate Rodrigues vector, rad
    tvec: np.ndarray  # m
    rms_px: float
    views: int
    corners: int


def board_in_plate(spec: BoardSpec, offset_mm=(0.0, 0.0), thickness_mm: float = 0.0,
                   yaw_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(R_pb, t_pb): plate-from-board rotation and translation for a board lying face up."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = yaw @ np.diag([1.0, -1.0, -1.0])  # face up: board z (into the print) points down
    centre_b = spec.all_object_points().mean(axis=0)
    t = np.array([offset_mm[0] / 1000.0, offset_mm[1] / 1000.0, thickness_mm / 1000.0]) - R @ centre_b
    return R, t


def solve_plate_pose(spec: BoardSpec, detections: list[Detection], K: np.ndarray, dist: np.ndarray,
                     offset_mm=(0.0, 0.0), thickness_mm: float = 0.0, yaw_deg: float = 0.0) -> PlatePose:
    """One PnP over the corners of every view (the board and camera stay put between views)."""
    import cv2

    if not detections:
        raise CalibrationError("no plate view with the board found")
    if spec.symmetric:
        raise CalibrationError(f"board {spec}: a chessboard with COLS+ROWS even looks the same turned "
                               "180 degrees, so its pose on the plate is ambiguous; use e.g. 9x6")
    R_pb, t_pb = board_in_plate(spec, offset_mm, thickness_mm, yaw_deg)
    obj = np.concatenate([d.object_points @ R_pb.T + t_pb for d in detections])
    img = np.concatenate([d.image_points for d in detections])
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("solvePnP failed on the plate views")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    if tvec.ravel()[2] <= 0:
        raise CalibrationError("the plate came out behind the camera; check the board and views")
    return PlatePose(rvec.ravel(), tvec.ravel(), rms, len(detections), int(obj.shape[0]))


def derived_constants(pose_rvec: np.ndarray, pose_tvec: np.ndarray, K: np.ndarray, dist: np.ndarray,
                      lift: float) -> dict:
    """What the sketch hard-codes, measured: centre px, image angle of plate +x, axis swap, mm/px.

    ``lift`` is the ball radius: the camera sees the ball's centre, not its contact point.
    """
    import cv2

    step = 0.01
    pts = np.array([[0, 0, 0], [0, 0, lift], [step, 0, lift], [0, step, lift]], float)
    uv, _ = cv2.projectPoints(pts, pose_rvec, pose_tvec, K, dist)
    uv = uv.reshape(-1, 2)
    ex = (uv[2] - uv[1]) / (step * 1000.0)  # px per mm along plate x
    ey = (uv[3] - uv[1]) / (step * 1000.0)
    det = float(ex[0] * ey[1] - ex[1] * ey[0])
    return {
        "centre_px": [float(uv[0, 0]), float(uv[0, 1])],
        "ball_centre_px": [float(uv[1, 0]), float(uv[1, 1])],
        "plate_x_image_deg": math.degrees(math.atan2(ex[1], ex[0])),
        "plate_y_image_deg": math.degrees(math.atan2(ey[1], ey[0])),
        "axis_swap": bool(det < 0),
        "mm_per_px": 1.0 / math.sqrt(abs(det)) if det else float("inf"),
    }
