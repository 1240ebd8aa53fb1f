"""An independent renderer of a ball on a plate, for testing the tracker against what it did not make.

Shares no code and no assumption with ``ballplate.vision.render`` or the tracker:
its own camera (K and OpenCV's five-term lens model, rays through
``cv2.undistortPoints`` iterated to 1e-9), physically minded shading in linear light (a sun
of finite angular size plus a dim sky; Lambert diffuse; a normalised
Blinn-Phong specular lobe), shadows cast by the sun (hard: a point sun; soft:
the visible share of the sun's disk past the ball, in closed form), the
sensor's box integration over each pixel (supersampled), a slight optical blur,
the sRGB transfer curve, noise in 8-bit counts, and PNG or JPEG written by
Pillow (4:2:0 chroma subsampling, as cameras do), not OpenCV.

Truth: the centroid of the ball's silhouette in the (distorted) image, in the
convention that integer coordinates are pixel centres, from the same supersamples
that make the picture; and the projection of the sphere's centre.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

BALL_ALBEDO_RGB = (0.80, 0.22, 0.025)  # an orange ping-pong ball, linear sRGB
PLATE_ALBEDO_RGB = (0.62, 0.62, 0.60)
FLOOR_ALBEDO_RGB = (0.04, 0.04, 0.045)


@dataclass(frozen=True)
class Scene:
    """One frame's world: plate in the x-y plane at z = 0 (before its tilt), camera above it."""

    width: int = 640
    height: int = 480
    hfov_deg: float = 60.0
    dist: tuple = (-0.22, 0.06, 0.0008, -0.0006, 0.0)  # k1 k2 p1 p2 k3
    principal_offset_px: tuple = (3.0, -2.0)
    camera_height_m: float = 0.46
    camera_tilt_deg: tuple = (1.5, -1.0)  # small misalignment of the optical axis
    plate_radius_m: float = 0.2286
    plate_tilt_rad: tuple = (0.0, 0.0)  # roll about x, pitch about y
    ball_radius_m: float = 0.020
    ball_xy_m: tuple = (0.05, -0.03)
    sun_elevation_deg: float = 35.0
    sun_azimuth_deg: float = 20.0
    sun_radius_deg: float = 0.0  # 0: a point sun (hard shadow); else its angular radius (soft)
    sky: float = 0.12  # sky light relative to the sun's
    exposure: float = 0.95  # scales the sun so that a white surface facing it sits near full scale
    specular: float = 0.35
    shininess: float = 60.0
    noise_dn: float = 2.0
    srgb: bool = True  # the camera's transfer curve (False: a linear machine-vision sensor)
    blur_sigma_px: float = 0.5
    supersample: int = 6


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


class SceneCamera:
    """K, lens and pose of the camera: world -> camera rotation and centre."""

    def __init__(self, scene: Scene):
        w, h = scene.width, scene.height
        f = 0.5 * w / math.tan(math.radians(scene.hfov_deg) / 2)
        self.K = np.array([[f, 0, (w - 1) / 2 + scene.principal_offset_px[0]],
                           [0, f * 1.002, (h - 1) / 2 + scene.principal_offset_px[1]], [0, 0, 1.0]])
        self.dist = np.asarray(scene.dist, float)
        # looking straight down: camera x = world x, camera y = -world y, camera z = -world z
        down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
        tilt = _rot_x(math.radians(scene.camera_tilt_deg[0])) @ _rot_y(math.radians(scene.camera_tilt_deg[1]))
        self.R = tilt @ down  # camera <- world
        self.centre = np.array([0.0, 0.0, scene.camera_height_m])

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit world directions of the rays through distorted pixel positions (N, 2)."""
        import cv2

        pts = np.ascontiguousarray(uv, np.float64).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-9)
        xy = cv2.undistortPoints(pts, self.K, self.dist, None, None, criteria=crit).reshape(-1, 2)
        d_cam = np.column_stack([xy, np.ones(len(xy))])
        d = d_cam @ self.R  # R^T d_cam, row-wise
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def project(self, pts: np.ndarray) -> np.ndarray:
        import cv2

        rvec, _ = cv2.Rodrigues(self.R)
        tvec = -self.R @ self.centre
        out, _ = cv2.projectPoints(np.asarray(pts, np.float64).reshape(-1, 1, 3), rvec, tvec, self.K, self.dist)
        return out.reshape(-1, 2)


def _srgb(linear: np.ndarray) -> np.ndarray:
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _disk_overlap(a: np.ndarray, b: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Area shared by two disks of radii a (scalar) and b at centre distance d (small angles as planar)."""
    a = np.broadcast_to(a, d.shape).astype(float)
    b = np.broadcast_to(b, d.shape).astype(float)
    out = np.zeros_like(d)
    inside = d <= np.abs(a - b)
    out[inside] = math.pi * np.minimum(a, b)[inside] ** 2
    part = (~inside) & (d < a + b)
    if np.any(part):
        aa, bb, dd = a[part], b[part], d[part]
        c1 = np.clip((dd ** 2 + aa ** 2 - bb ** 2) / (2 * dd * aa), -1, 1)
        c2 = np.clip((dd ** 2 + bb ** 2 - aa ** 2) / (2 * dd * bb), -1, 1)
        k = (-dd + aa + bb) * (dd + aa - bb) * (dd - aa + bb) * (dd + aa + bb)
        out[part] = aa ** 2 * np.arccos(c1) + bb ** 2 * np.arccos(c2) - 0.5 * np.sqrt(np.maximum(k, 0))
    return out


class SceneRenderer:
    def __init__(self, scene: Scene):
        self.s = scene
        self.cam = SceneCamera(scene)
        el, az = math.radians(scene.sun_elevation_deg), math.radians(scene.sun_azimuth_deg)
        self.sun = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        self.Rp = _rot_x(scene.plate_tilt_rad[0]) @ _rot_y(scene.plate_tilt_rad[1])  # world <- plate
        self.normal = self.Rp[:, 2]
        r = scene.ball_radius_m
        self.ball = self.Rp @ np.array([scene.ball_xy_m[0], scene.ball_xy_m[1], r])

    # ------------------------------------------------------------ radiance
    def _sun_visible(self, p: np.ndarray) -> np.ndarray:
        """Share of the sun seen from points p (N, 3) past the ball."""
        s = self.s
        w = self.ball[None, :] - p
        dist = np.linalg.norm(w, axis=1)
        wd = w / dist[:, None]
        sep = np.arccos(np.clip(wd @ self.sun, -1, 1))
        ang = np.arcsin(np.clip(s.ball_radius_m / dist, 0, 1))
        if s.sun_radius_deg <= 0:
            return (sep > ang).astype(float)
        a = math.radians(s.sun_radius_deg)
        return 1.0 - _disk_overlap(np.array(a), ang, sep) / (math.pi * a * a)

    def _shade(self, rays: np.ndarray):
        """Linear RGB (N, 3) and ball-hit flags of rays from the camera centre."""
        s = self.s
        c = self.cam.centre
        n = len(rays)
        rgb = np.empty((n, 3))
        # plate plane through the origin with normal self.normal
        denom = rays @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -(c @ self.normal) / denom
        p = c + rays * t[:, None]
        local = p @ self.Rp
        on_plate = (t > 0) & (local[:, 0] ** 2 + local[:, 1] ** 2 <= s.plate_radius_m ** 2)
        cos_sun = max(0.0, float(self.normal @ self.sun))
        light = s.exposure * (s.sky + cos_sun * self._sun_visible(p))
        rgb[:] = np.asarray(FLOOR_ALBEDO_RGB) * s.exposure * (s.sky + cos_sun)
        rgb[on_plate] = np.asarray(PLATE_ALBEDO_RGB)[None, :] * light[on_plate, None]
        # the ball
        oc = c - self.ball
        b = rays @ oc
        disc = b * b - (oc @ oc - s.ball_radius_m ** 2)
        hit = disc > 0
        if np.any(hit):
            tb = -b[hit] - np.sqrt(disc[hit])
            q = c + rays[hit] * tb[:, None]
            nrm = (q - self.ball) / s.ball_radius_m
            ndl = np.clip(nrm @ self.sun, 0, None)
            view = -rays[hit]
            half = view + self.sun
            half /= np.linalg.norm(half, axis=1, keepdims=True)
            ndh = np.clip(np.einsum("ij,ij->i", nrm, half), 0, None)
            lobe = s.specular * (s.shininess + 8) / (8 * math.pi) * ndh ** s.shininess * ndl
            rgb[hit] = s.exposure * (np.asarray(BALL_ALBEDO_RGB)[None, :] * (s.sky + ndl)[:, None] + lobe[:, None])
        return rgb, hit

    # ---------------------------------------------------------------- frame
    _ray_cache: dict = {}

    def _frame_rays(self) -> np.ndarray:
        """One ray per pixel centre (cached per camera: only the scene changes between frames)."""
        s = self.s
        key = (s.width, s.height, s.hfov_deg, tuple(s.dist), tuple(s.principal_offset_px),
               tuple(s.camera_tilt_deg), s.camera_height_m)
        if key not in self._ray_cache:
            vv, uu = np.mgrid[0:s.height, 0:s.width].astype(float)
            self._ray_cache[key] = self.cam.rays(np.column_stack([uu.ravel(), vv.ravel()]))
        return self._ray_cache[key]

    def _paint(self, img: np.ndarray, lo, hi, S: int):
        """Re-render the pixels of the box lo..hi (u, v) with S x S samples each, box-averaged.

        Returns the sample positions and which of them hit the ball.
        """
        H, W = img.shape[:2]
        u0, v0 = max(0, int(math.floor(lo[0]))), max(0, int(math.floor(lo[1])))
        u1, v1 = min(W, int(math.ceil(hi[0])) + 1), min(H, int(math.ceil(hi[1])) + 1)
        if u1 <= u0 or v1 <= v0:
            return np.zeros(0), np.zeros(0), np.zeros(0, bool)
        off = (np.arange(S) + 0.5) / S - 0.5
        su = (np.arange(u0, u1)[:, None] + off[None, :]).ravel()
        sv = (np.arange(v0, v1)[:, None] + off[None, :]).ravel()
        gu, gv = np.meshgrid(su, sv)
        sub, hit = self._shade(self.cam.rays(np.column_stack([gu.ravel(), gv.ravel()])))
        img[v0:v1, u0:u1] = sub.reshape(v1 - v0, S, u1 - u0, S, 3).mean(axis=(1, 3))
        return gu.ravel(), gv.ravel(), hit

    def render(self, rng: np.random.Generator, jpeg_quality: int | None = None):
        """(BGR uint8 frame as written and read back, truth dict)."""
        return self.render_encodings(rng, (jpeg_quality,))[0]

    def render_encodings(self, rng: np.random.Generator, qualities):
        """[(frame, truth)] of one rendered image written in each of ``qualities`` (None: PNG, else JPEG).

        The picture and its noise are drawn once: the frames differ only by how the camera wrote them,
        each exactly what ``render`` gives for that quality from the same ``rng`` state."""
        rgb8, truth = self._picture(rng)
        return [self._written(rgb8, truth, quality) for quality in qualities]

    def _picture(self, rng: np.random.Generator):
        """(RGB uint8 image before encoding, truth dict without the encoded bytes)."""
        import cv2

        s = self.s
        W, H = s.width, s.height
        rgb, _ = self._shade(self._frame_rays())
        img = rgb.reshape(H, W, 3)
        centre = self.cam.project(self.ball[None, :])[0]
        r_px = self.cam.K[0, 0] * s.ball_radius_m / (s.camera_height_m - self.ball[2])
        foot = self.ball - self.sun * (self.ball @ self.normal) / max(self.sun @ self.normal, 0.2)
        shadow = self.cam.project(foot[None, :])[0]
        # the shadow's neighbourhood at 2x2 samples a pixel, then the ball's at S x S
        self._paint(img, np.minimum(centre, shadow) - 2 * r_px - 6, np.maximum(centre, shadow) + 2 * r_px + 6, 2)
        gu, gv, hit = self._paint(img, centre - 1.4 * r_px - 4, centre + 1.4 * r_px + 4, s.supersample)
        truth_u = float(gu[hit].mean()) if np.any(hit) else math.nan
        truth_v = float(gv[hit].mean()) if np.any(hit) else math.nan
        # optics, the transfer curve, noise, 8 bits
        if s.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), s.blur_sigma_px)
        enc = (_srgb(img) if s.srgb else np.clip(img, 0, 1)) * 255.0 + s.noise_dn * rng.standard_normal(img.shape)
        rgb8 = np.clip(np.rint(enc), 0, 255).astype(np.uint8)
        inside = 2 * r_px < min(W, H) and (r_px + 2 < truth_u < W - r_px - 3) and (r_px + 2 < truth_v < H - r_px - 3)
        truth = {"u_px": truth_u, "v_px": truth_v, "centre_u_px": float(centre[0]),
                 "centre_v_px": float(centre[1]), "radius_px": float(r_px), "visible": bool(inside), "ball": True}
        return rgb8, truth

    @staticmethod
    def _written(rgb8: np.ndarray, truth: dict, jpeg_quality: int | None):
        """(BGR frame read back from the PNG or JPEG Pillow writes of ``rgb8``, truth with those bytes)."""
        from PIL import Image

        buf = io.BytesIO()
        if jpeg_quality is None:
            Image.fromarray(rgb8, "RGB").save(buf, format="PNG")
        else:
            Image.fromarray(rgb8, "RGB").save(buf, format="JPEG", quality=int(jpeg_quality), subsampling=2)
        data = buf.getvalue()
        back = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
        return np.ascontiguousarray(back[:, :, ::-1]), {**truth, "encoded": data}


def random_scene(rng: np.random.Generator, width: int = 640, height: int = 480, shadow: str = "soft",
                 **overrides) -> Scene:
    """A scene drawn at random: ball anywhere well inside the view, plate tilt up to 8 deg, sun
    from any side 25-55 deg above the horizon, sky 6-20 % of the sun."""
    hfov = 60.0
    reach = 0.46 * math.tan(math.radians(hfov / 2)) * 0.78
    kw = dict(width=width, height=height, hfov_deg=hfov,
              ball_xy_m=(rng.uniform(-reach, reach), rng.uniform(-reach, reach) * height / width),
              plate_tilt_rad=(rng.uniform(-0.14, 0.14), rng.uniform(-0.14, 0.14)),
              sun_elevation_deg=rng.uniform(25, 55), sun_azimuth_deg=rng.uniform(0, 360),
              sun_radius_deg=0.0 if shadow == "hard" else rng.uniform(2.0, 6.0),
              sky=rng.uniform(0.06, 0.20), specular=rng.uniform(0.2, 0.5), shininess=rng.uniform(30, 120),
              supersample=6 if width <= 400 else 4)
    kw.update(overrides)
    return Scene(**kw)


def scene_frames(n: int, seed: int, width: int = 640, height: int = 480, shadow: str = "soft",
                 jpeg_quality: int | None = None, **overrides):
    """n independent (frame, truth) pairs."""
    return scene_frames_encoded(n, seed, width, height, shadow, (jpeg_quality,), **overrides)[jpeg_quality]


def scene_frames_encoded(n: int, seed: int, width: int = 640, height: int = 480, shadow: str = "soft",
                         qualities=(None,), **overrides) -> dict:
    """{quality: n (frame, truth) pairs}: the frames ``scene_frames`` gives for each quality, each scene
    rendered once and written once per quality (rendering is most of the cost)."""
    rng = np.random.default_rng(seed)
    out = {quality: [] for quality in qualities}
    for _ in range(n):
        scene = random_scene(rng, width, height, shadow, **overrides)
        for quality, pair in zip(qualities, SceneRenderer(scene).render_encodings(rng, qualities)):
            out[quality].append(pair)
    return out
