"""Colour signatures: the HSV range that says which pixels belong to the ball.

A signature plays the role of a Pixy2 colour signature. It is given by name
(``orange`` is the default: a ping-pong ball), as an explicit range
``H,S,V:H,S,V`` on OpenCV's scale (hue 0-179, saturation and value 0-255), or
as a JSON file written by ``ballplate teach``, which learns the range from a
region of a frame the way the Pixy2's teach button does. A range whose lower
hue is above its upper hue wraps through 0 (red).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ballplate.core.errors import ConfigError
from ballplate.core.files import check_regular, write_json_atomic

SIGNATURE_FORMAT = "ballplate-signature"
SIGNATURE_VERSION = 1


@dataclass(frozen=True)
class ColourSignature:
    """An HSV box on OpenCV's scale; ``lower[0] > upper[0]`` wraps the hue through 0."""

    lower: tuple[int, int, int]
    upper: tuple[int, int, int]
    name: str = "custom"
    # the bounds as OpenCV reads them without converting a tuple on every call (the same values)
    _bounds: tuple = field(init=False, repr=False, compare=False)
    # (255 - lower, upper) as per-channel scalars for :meth:`mask_bytewise`, and its two-pass form's
    # (centre, limits) where there is one
    _saturating: tuple = field(init=False, repr=False, compare=False)
    _folded: tuple | None = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for label, hsv in (("lower", self.lower), ("upper", self.upper)):
            if len(hsv) != 3:
                raise ConfigError(f"signature {label}: expected H,S,V, got {hsv!r}")
            h, s, v = hsv
            if not (0 <= h <= 179 and 0 <= s <= 255 and 0 <= v <= 255):
                raise ConfigError(
                    f"signature {label} {h},{s},{v}: hue must be 0-179, saturation and value 0-255")
        if self.lower[1] > self.upper[1] or self.lower[2] > self.upper[2]:
            raise ConfigError(f"signature {self.spec()}: lower S,V above upper S,V")
        ranges = [(self.lower, self.upper)] if not self.wraps else [
            ((0, self.lower[1], self.lower[2]), self.upper), (self.lower, (179, self.upper[1], self.upper[2]))]
        object.__setattr__(self, "_bounds", tuple((np.array(lo, np.uint8), np.array(hi, np.uint8)) for lo, hi in ranges))
        object.__setattr__(self, "_saturating", (tuple(255 - b for b in self.lower), tuple(self.upper)))
        (h0, s0, v0), (h1, s1, v1) = self.lower, self.upper
        folds = not self.wraps and s1 == 255 and v1 == 255 and (h1 - h0) % 2 == 0
        folded = (((h0 + h1) // 2, 255, 255), ((h1 - h0) // 2, 255 - s0, 255 - v0)) if folds else None
        object.__setattr__(self, "_folded", folded)

    @property
    def wraps(self) -> bool:
        return self.lower[0] > self.upper[0]

    def spec(self) -> str:
        """The ``H,S,V:H,S,V`` form, which parses back to this signature."""
        return ",".join(map(str, self.lower)) + ":" + ",".join(map(str, self.upper))

    def mask(self, hsv: np.ndarray, dst: np.ndarray | None = None) -> np.ndarray:
        """uint8 mask (255 = ball colour) of an HSV image (written into ``dst`` if given)."""
        import cv2

        if not self.wraps:
            return cv2.inRange(hsv, *self._bounds[0], dst=dst)
        out = cv2.bitwise_or(cv2.inRange(hsv, *self._bounds[0]), cv2.inRange(hsv, *self._bounds[1]))
        if dst is None:
            return out
        dst[...] = out
        return dst

    def mask_bytewise(self, hsv: np.ndarray, dst: np.ndarray, scratch: np.ndarray | None = None) -> np.ndarray:
        """The same mask as :meth:`mask`, written into ``dst``, by byte-wise arithmetic: faster on large images.

        OpenCV's three-channel ``inRange`` runs a scalar loop; saturating
        arithmetic by per-channel scalars runs vectorised. Each byte becomes 0
        or 255 by whether it is in its range, and the three bytes of a pixel
        are combined by the gray conversion, whose weights sum to one: 255
        where all three are 255, at most 226 where any is 0
        (:func:`gray_combines_bytes` checks this build; where it does not
        hold, :meth:`mask` is taken). ``hsv`` may be overwritten. With saturation
        and value open up to 255 and a hue range of odd length (a whole
        centre) two passes test all three bytes (:meth:`_in_range_folded`);
        otherwise three, with ``scratch`` (a uint8 image of ``hsv``'s shape,
        allocated when not given). A hue range that wraps takes :meth:`mask`.
        """
        import cv2

        if self.wraps or not gray_combines_bytes():
            return self.mask(hsv, dst=dst)
        if self._folded is not None:
            flags = self._in_range_folded(hsv)
        else:
            to_saturate, upper = self._saturating
            scratch = cv2.subtract(hsv, upper, dst=scratch)  # 0 where at or below the upper bounds
            cv2.add(hsv, to_saturate, dst=hsv)  # 255 where at or above the lower bounds
            cv2.subtract(hsv, scratch, dst=hsv)  # 255 where both
            h, w = hsv.shape[:2]
            flags = cv2.compare(hsv.reshape(h, 3 * w), 255, cv2.CMP_EQ, dst=hsv.reshape(h, 3 * w))
        gray = cv2.cvtColor(flags.reshape(hsv.shape), cv2.COLOR_BGR2GRAY, dst=dst)
        return cv2.compare(gray, _GRAY_ALL_SET, cv2.CMP_GT, dst=gray)

    def _in_range_folded(self, hsv: np.ndarray) -> np.ndarray:
        """Each byte of ``hsv`` (overwritten) 255 where in its range, else 0, for a signature with ``_folded``.

        The hue's distance from its range's centre, and 255 minus the
        saturation and the value (one absolute difference from (centre, 255,
        255)), are each at most a limit exactly in range: minus that limit
        they are 0 there and only there.
        """
        import cv2

        centre, limits = self._folded
        cv2.absdiff(hsv, centre, dst=hsv)
        cv2.subtract(hsv, limits, dst=hsv)
        h, w = hsv.shape[:2]
        flat = hsv.reshape(h, 3 * w)
        return cv2.compare(flat, 0, cv2.CMP_EQ, dst=flat)

    def with_value_floor(self, value: int) -> "ColourSignature":
        """The same hue and saturation box down to ``value`` (the ball's shaded limb)."""
        value = int(max(0, min(value, self.lower[2])))
        return ColourSignature((self.lower[0], self.lower[1], value), self.upper, self.name)

    def to_dict(self) -> dict:
        return {"name": self.name, "hsv_lower": list(self.lower), "hsv_upper": list(self.upper)}


# the gray conversion of a pixel whose three bytes are each 0 or 255 is above this only when all three are 255
_GRAY_ALL_SET = 240


@functools.cache
def gray_combines_bytes() -> bool:
    """Whether this OpenCV build's gray conversion tells a pixel of three 255 bytes from every other pixel of 0 or
    255 bytes by :data:`_GRAY_ALL_SET` (what :meth:`ColourSignature.mask_bytewise` relies on; checked once)."""
    import cv2

    combos = np.array([[[255 * ((k >> c) & 1) for c in range(3)] for k in range(8)]], np.uint8)
    gray = cv2.cvtColor(combos, cv2.COLOR_BGR2GRAY)[0]
    return bool(gray[7] > _GRAY_ALL_SET and (gray[:7] <= _GRAY_ALL_SET).all())


NAMED: dict[str, ColourSignature] = {
    "orange": ColourSignature((4, 120, 90), (22, 255, 255), "orange"),
    "green": ColourSignature((40, 80, 40), (90, 255, 255), "green"),
    "red": ColourSignature((165, 90, 60), (4, 255, 255), "red"),
    "yellow": ColourSignature((20, 70, 70), (45, 255, 255), "yellow"),
    "blue": ColourSignature((95, 100, 40), (130, 255, 255), "blue"),
}
DEFAULT_SIGNATURE = "orange"


def _parse_triplet(text: str, spec: str) -> tuple[int, int, int]:
    parts = text.split(",")
    if len(parts) != 3:
        raise ConfigError(f"--signature {spec}: expected H,S,V:H,S,V")
    try:
        return tuple(int(p.strip()) for p in parts)  # type: ignore[return-value]
    except ValueError:
        raise ConfigError(f"--signature {spec}: H,S,V values must be integers") from None


def parse_signature(spec: str | None) -> ColourSignature:
    """A named colour, ``H,S,V:H,S,V``, or a signature file; None means orange."""
    if spec is None or spec == "":
        return NAMED[DEFAULT_SIGNATURE]
    key = spec.strip().lower()
    if key in NAMED:
        return NAMED[key]
    if ":" in spec and "," in spec and not Path(spec).exists():
        lo, _, hi = spec.partition(":")
        return ColourSignature(_parse_triplet(lo, spec), _parse_triplet(hi, spec), "custom")
    path = Path(spec)
    if path.is_file():
        return load_signature(path)
    raise ConfigError(
        f"--signature {spec}: not a colour ({', '.join(NAMED)}), an H,S,V:H,S,V range or a file")


MAX_SIGNATURE_BYTES = 1 << 20  # a signature file is a few hundred bytes


def _hsv_triplet(value, key: str, path: Path) -> tuple[int, int, int]:
    """Three integers (JSON numbers without a fraction), checked by type; ranges by ColourSignature."""
    if not isinstance(value, list) or len(value) != 3:
        raise ConfigError(f"{path}: {key} must be a list of three integers H, S, V, got {value!r}")
    out = []
    for v in value:
        if isinstance(v, float) and math.isfinite(v) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{path}: {key} must be a list of three integers H, S, V, got {value!r}")
        out.append(v)
    return out[0], out[1], out[2]


def load_signature(path: str | Path) -> ColourSignature:
    """Read a signature file written by ``ballplate teach``; every field checked, one ConfigError line."""
    path = Path(path)
    check_regular(path, "--signature")
    try:
        if path.stat().st_size > MAX_SIGNATURE_BYTES:
            raise ConfigError(f"{path}: {path.stat().st_size} bytes is not a signature file")
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ConfigError(f"{path}: not a readable signature file: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != SIGNATURE_FORMAT:
        raise ConfigError(f"{path}: not a ballplate signature file (no format '{SIGNATURE_FORMAT}')")
    if data.get("version") != SIGNATURE_VERSION:
        raise ConfigError(f"{path}: signature version {data.get('version')!r} not supported "
                          f"(this build reads version {SIGNATURE_VERSION})")
    lower = _hsv_triplet(data.get("hsv_lower"), "hsv_lower", path)
    upper = _hsv_triplet(data.get("hsv_upper"), "hsv_upper", path)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or len(name) > 200:
        raise ConfigError(f"{path}: name must be a short string, got {name!r}")
    try:
        return ColourSignature(lower, upper, name)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def save_signature(sig: ColourSignature, path: str | Path, extra: dict | None = None) -> None:
    """Write a signature file atomically (:func:`ballplate.core.files.write_json_atomic`)."""
    data = {"format": SIGNATURE_FORMAT, "version": SIGNATURE_VERSION, **sig.to_dict(), **(extra or {})}
    write_json_atomic(path, data)


def learn_signature(frame_bgr: np.ndarray, roi: tuple[int, int, int, int],
                    name: str = "taught", min_saturation: int = 50) -> ColourSignature:
    """Learn an HSV range from the coloured pixels inside ``roi`` = (x, y, w, h).

    Like Pixy2's teach mode, the user frames the ball; pixels too grey to carry
    a hue (glare, plate showing at the corners) are left out. The hue range is
    taken around the circular mean so a red ball straddling 0 works, and the
    range is widened by a margin so the same ball under slightly other light
    still matches.
    """
    import cv2

    if frame_bgr is None or frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
        raise ConfigError("teach: the frame must be a colour image")
    x, y, w, h = roi
    H, W = frame_bgr.shape[:2]
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > W or y + h > H:
        raise ConfigError(f"--roi {x},{y},{w},{h}: outside the {W}x{H} frame")
    hsv = cv2.cvtColor(frame_bgr[y:y + h, x:x + w], cv2.COLOR_BGR2HSV).reshape(-1, 3).astype(float)
    coloured = hsv[(hsv[:, 1] >= min_saturation) & (hsv[:, 2] >= 30)]
    if len(coloured) < max(12, 0.1 * w * h):
        raise ConfigError(f"--roi {x},{y},{w},{h}: too few coloured pixels to learn from "
                          f"({len(coloured)} of {w * h}); frame the ball more tightly")
    # The ball fills the middle of the ROI; its corners may hold a coloured plate. The
    # hue is centred on the middle's, and pixels far from it (another colour) are left out.
    yy, xx = np.mgrid[0:h, 0:w]
    middle = ((((xx - (w - 1) / 2) / (0.6 * w / 2)) ** 2 + ((yy - (h - 1) / 2) / (0.6 * h / 2)) ** 2) <= 1).ravel()
    hsv_all = cv2.cvtColor(frame_bgr[y:y + h, x:x + w], cv2.COLOR_BGR2HSV).reshape(-1, 3).astype(float)
    keep = (hsv_all[:, 1] >= min_saturation) & (hsv_all[:, 2] >= 30)
    core = hsv_all[keep & middle]
    if len(core) < 6:
        core = coloured
    angle = core[:, 0] * (2 * math.pi / 180.0)
    mean = math.atan2(np.sin(angle).mean(), np.cos(angle).mean()) * 180.0 / (2 * math.pi)
    offset = (coloured[:, 0] - mean + 90.0) % 180.0 - 90.0  # hue relative to the middle's, -90..90
    same = np.abs(offset) <= 20.0
    coloured, offset = coloured[same], offset[same]
    lo_off, hi_off = np.percentile(offset, [2, 98])
    margin = 4.0
    h_lo = int(math.floor(mean + lo_off - margin)) % 180
    h_hi = int(math.ceil(mean + hi_off + margin)) % 180
    if hi_off - lo_off + 2 * margin >= 179:
        h_lo, h_hi = 0, 179
    s_lo = int(max(min_saturation - 10, np.percentile(coloured[:, 1], 2) * 0.7))
    v_lo = int(max(20, np.percentile(coloured[:, 2], 2) * 0.6))
    return ColourSignature((h_lo, s_lo, v_lo), (h_hi, 255, 255), name)
