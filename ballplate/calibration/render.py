"""Synthetic board views with a known camera: the ground truth calibration is tested against.

Each output pixel is split into ``supersample``^2 sub-pixels; each sub-pixel's
ray is undistorted through the true lens (``camera_model``'s Brown-Conrady
model, the one OpenCV fits), intersected with the board plane and looked up in
a finely drawn board texture; the sub-pixels are then averaged (area
integration, like a real sensor). Noise is added last.

``python -m ballplate.calibration.render DIR`` regenerates ``datasets/board1``.
"""

from __future__ import annotations

import functools
import math
import sys
from pathlib import Path

import numpy as np

from ballplate.calibration.boards import BoardSpec, render_pattern
from ballplate.core.errors import CalibrationError


def render_view(spec: BoardSpec, K: np.ndarray, dist: np.ndarray, size: tuple[int, int],
                R_cb: np.ndarray, t_cb: np.ndarray, supersample: int = 4, texture_px_per_mm: float = 8.0,
                background: int = 150, noise: float = 1.5, rng: np.random.Generator | None = None,
                margin_mm: float | None = None, blur_px: float = 0.7) -> np.ndarray:
    """A greyscale image of the board at camera-from-board pose (R_cb, t_cb [m])."""
    import cv2

    w, h = size
    ss = int(supersample)
    margin = spec.square_mm * 0.6 if margin_mm is None else margin_mm
    tex = render_pattern(spec, texture_px_per_mm, margin).astype(np.float32)
    lens_rays = _sub_pixel_rays(w, h, ss, np.asarray(K, float).tobytes(), np.asarray(dist, float).tobytes())
    rays = lens_rays @ np.asarray(R_cb, float)  # to board frame
    origin = -np.asarray(R_cb, float).T @ np.asarray(t_cb, float).ravel()
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -origin[2] / rays[:, 2]
    hit = origin + rays * s[:, None]
    ox, oy = spec.texture_origin_mm()
    tu = ((hit[:, 0] * 1000.0 + ox + margin) * texture_px_per_mm - 0.5).astype(np.float32)
    tv = ((hit[:, 1] * 1000.0 + oy + margin) * texture_px_per_mm - 0.5).astype(np.float32)
    behind = ~(s > 0)
    tu[behind] = -1e6
    tv[behind] = -1e6
    # Pre-filter the texture over one sub-pixel's footprint, so each sample is that
    # sub-pixel's area average: without it, edges snap to the sub-pixel grid and
    # bias the corners by a phase-dependent few hundredths of a pixel.
    grid_u = tu.reshape(h * ss, w * ss)
    grid_v = tv.reshape(h * ss, w * ss)
    with np.errstate(invalid="ignore"):
        step = np.hypot(np.diff(grid_u, axis=1)[:-1], np.diff(grid_v, axis=1)[:-1])
        step2 = np.hypot(np.diff(grid_u, axis=0)[:, :-1], np.diff(grid_v, axis=0)[:, :-1])
    inside = (step < 1e4) & (step2 < 1e4)
    if np.any(inside):
        footprint = float(np.median(np.sqrt(step[inside] * step2[inside])))
        k = int(round(footprint)) | 1  # odd: a centred box, no half-texel shift
        if k >= 3:
            tex = cv2.blur(tex, (k, k), borderType=cv2.BORDER_REPLICATE)
    fine = cv2.remap(tex, tu.reshape(h * ss, w * ss), tv.reshape(h * ss, w * ss), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=float(background))
    img = fine.reshape(h, ss, w, ss).mean(axis=(1, 3))
    if blur_px > 0:  # the lens's point spread: no real camera delivers a perfect pixel-area step
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    if noise > 0:
        rng = rng or np.random.default_rng(0)
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=2)
def _sub_pixel_rays(w: int, h: int, ss: int, K: bytes, dist: bytes) -> np.ndarray:
    """Each sub-pixel's ray through the true lens, (x, y, 1) in the camera frame: the same for every pose of a
    camera, and most of a view's cost (the lens's inversion), so a series of views computes it once."""
    from ballplate.geometry.camera import PinholeCamera

    K, dist = np.frombuffer(K).reshape(3, 3), np.frombuffer(dist)
    cam = PinholeCamera(w, h, K, dist, np.eye(3), np.zeros(3))
    sub = (np.arange(w * ss) + 0.5) / ss - 0.5, (np.arange(h * ss) + 0.5) / ss - 0.5
    uu, vv = np.meshgrid(*sub)
    pix = np.stack([uu.ravel(), vv.ravel()], -1)
    norm = cam.undistort_normalized(pix)
    rays = np.concatenate([norm, np.ones((norm.shape[0], 1))], 1)
    if np.any(dist):
        err = np.nanmax(np.abs(cam.project(rays) - pix))
        if not err < 1e-3:
            raise CalibrationError(f"distortion too strong to invert for rendering ({err:.2g} px)")
    rays.flags.writeable = False  # shared by every view of this camera
    return rays


def rotation_about(axis, angle: float) -> np.ndarray:
    from ballplate.calibration.calibfile import rodrigues

    a = np.asarray(axis, float)
    return rodrigues(a / np.linalg.norm(a) * angle)


def random_board_poses(spec: BoardSpec, K, dist, size, count: int, rng: np.random.Generator,
                       distance_m=(0.28, 0.55), max_tilt_deg: float = 45.0, edge_px: float = 4.0):
    """Camera-from-board poses with the whole board in view, spread over the image and tilts."""
    import cv2

    w, h = size
    centre_b = spec.all_object_points().mean(axis=0)
    corners = spec.all_object_points()
    out = []
    tries = 0
    while len(out) < count:
        tries += 1
        if tries > 20000:
            raise CalibrationError("could not place the board in view; board too large for the camera")
        z = rng.uniform(*distance_m)
        u, v = rng.uniform(0.15 * w, 0.85 * w), rng.uniform(0.15 * h, 0.85 * h)
        centre_c = np.array([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
        tilt = math.radians(rng.uniform(10.0, max_tilt_deg))
        phi = rng.uniform(0, 2 * math.pi)
        spin = rng.uniform(-0.5, 0.5)
        R = rotation_about([math.cos(phi), math.sin(phi), 0.0], tilt) @ rotation_about([0, 0, 1], spin)
        t = centre_c - R @ centre_b
        rvec = cv2.Rodrigues(R)[0]
        uv, _ = cv2.projectPoints(corners, rvec, t, np.asarray(K, float), np.asarray(dist, float))
        uv = uv.reshape(-1, 2)
        if (uv[:, 0].min() < edge_px + spec.square_mm * K[0, 0] / z / 1000 or
                uv[:, 1].min() < edge_px + spec.square_mm * K[0, 0] / z / 1000 or
                uv[:, 0].max() > w - 1 - edge_px - spec.square_mm * K[0, 0] / z / 1000 or
                uv[:, 1].max() > h - 1 - edge_px - spec.square_mm * K[0, 0] / z / 1000):
            continue
        out.append((R, t))
    return out


# ------------------------------------------------------------- the board1 set
BOARD1_SPEC = "chessboard:9x6:30"
BOARD1_SIZE = (316, 208)  # a PixyMon frame
BOARD1_K = np.array([[276.0, 0.0, 160.3], [0.0, 275.2, 101.6], [0.0, 0.0, 1.0]])
BOARD1_DIST = np.array([-0.21, 0.09, 0.0007, -0.0005, -0.02])
BOARD1_OFFSET_MM = (15.0, -10.0)
BOARD1_THICKNESS_MM = 3.0
BOARD1_VIEWS = 30
BOARD1_PLATE_VIEWS = 2


def board1_camera(rig):
    """The true camera of board1 in the base frame: the nominal Pixy2, shifted and turned a little."""
    from ballplate.geometry.camera import PinholeCamera

    nom = PinholeCamera.nominal(rig)
    R_bc = rotation_about([0.3, -1.0, 0.2], math.radians(1.5)) @ rotation_about([0, 0, 1], math.radians(4.0)) @ nom.R_bc
    c_b = nom.c_b + np.array([0.012, -0.007, -0.015])
    return PinholeCamera(BOARD1_SIZE[0], BOARD1_SIZE[1], BOARD1_K.copy(), BOARD1_DIST.copy(), R_bc, c_b)


def make_board1(outdir: str | Path, seed: int = 5) -> Path:
    """Render the board1 set and its truth.toml into ``outdir``."""
    import cv2

    from ballplate.calibration.plate_pose import board_in_plate
    from ballplate.core.config import RigConfig, dict_to_toml
    from ballplate.geometry.camera import plate_frame

    out = Path(outdir)
    (out / "intrinsics").mkdir(parents=True, exist_ok=True)
    (out / "plate").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    spec = BoardSpec.parse(BOARD1_SPEC)
    rig = RigConfig()
    poses = random_board_poses(spec, BOARD1_K, BOARD1_DIST, BOARD1_SIZE, BOARD1_VIEWS, rng,
                               distance_m=(0.33, 0.75), max_tilt_deg=55.0)
    for i, (R, t) in enumerate(poses):
        img = render_view(spec, BOARD1_K, BOARD1_DIST, BOARD1_SIZE, R, t, rng=rng)
        cv2.imwrite(str(out / "intrinsics" / f"view{i:02d}.png"), img)
    cam = board1_camera(rig)
    R_bp, o_b = plate_frame(rig, (rig.geometry.home_height, 0.0, 0.0))
    R_cp = cam.R_bc.T @ R_bp  # camera-from-plate
    t_cp = cam.R_bc.T @ (o_b - cam.c_b)
    R_pb, t_pb = board_in_plate(spec, BOARD1_OFFSET_MM, BOARD1_THICKNESS_MM)
    R_cb, t_cb = R_cp @ R_pb, R_cp @ t_pb + t_cp
    for i in range(BOARD1_PLATE_VIEWS):
        img = render_view(spec, BOARD1_K, BOARD1_DIST, BOARD1_SIZE, R_cb, t_cb, rng=rng,
                          margin_mm=40.0, background=200)
        cv2.imwrite(str(out / "plate" / f"plate{i:02d}.png"), img)
    truth = {
        "board": BOARD1_SPEC, "seed": seed,
        "board_offset_mm": list(BOARD1_OFFSET_MM), "board_thickness_mm": BOARD1_THICKNESS_MM,
        "camera": {"width": BOARD1_SIZE[0], "height": BOARD1_SIZE[1],
                   "matrix": BOARD1_K.tolist(), "distortion": BOARD1_DIST.tolist()},
        "plate": {"rvec": cv2.Rodrigues(R_cp)[0].ravel().tolist(), "tvec_mm": (t_cp * 1000).tolist()},
        "camera_base": {"R_bc": cam.R_bc.tolist(), "c_b_mm": (cam.c_b * 1000).tolist()},
        "views": {f"view{i:02d}": {"rvec": cv2.Rodrigues(R)[0].ravel().tolist(), "tvec_mm": (t * 1000).tolist()}
                  for i, (R, t) in enumerate(poses)},
    }
    (out / "truth.toml").write_text("# ground truth of the rendered board1 set (ballplate.calibration.render)\n"
                                    + dict_to_toml(truth) + "\n", encoding="utf-8")
    return out


if __name__ == "__main__":  # pragma: no cover - the dataset generator
    make_board1(sys.argv[1] if len(sys.argv) > 1 else "datasets/board1")
