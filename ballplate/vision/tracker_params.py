"""The OpenCV tracker's tuning knobs, apart from the tracker so that ``track --help`` needs no numpy."""

from __future__ import annotations

from dataclasses import dataclass, fields

from ballplate.core.errors import ConfigError


@dataclass
class TrackerParams:
    """Tuning knobs (pixels); every one is a ``track`` command-line flag."""

    min_radius_px: float = 3.0  # smallest ball accepted (enclosing-circle radius)
    max_radius_px: float = 120.0  # largest
    min_fill: float = 0.5  # blob area / enclosing-circle area (1 = disk, 0.5 = half disk)
    min_arc: float = 0.3  # share of the enclosing circle the outline follows (a square: ~0.2)
    max_aspect: float = 2.2  # bounding box long / short side, for blobs clear of the border
    full_disk_fill: float = 0.78  # at or above this the blob is a whole disk: use the centroid
    whole_arc: float = 0.0  # > 0: a blob whose outline follows less of its circle (and is lopsided) gets the rim fit
    limb_value: int = 16  # pixels of the ball's hue and saturation this dark join a blob the signature finds
    open_px: int = 1  # radius of the opening kernel (0 = off)
    close_px: int = 2  # radius of the closing kernel (0 = off)
    window_scale: float = 1.2  # search half-size in ball radii around the prediction
    window_margin_px: int = 4  # plus this and half the last frame-to-frame motion
    wide_factor: float = 3.0  # second try: a window this many times larger, then the full frame
    use_window: bool = True  # False: always search the full frame
    max_coast_frames: int = 10  # a lost ball is looked for where it was this long before any blob will do
    size_ratio: float = 1.6  # while tracking, a full-frame find must be within this factor of the ball's size
    fast_path: bool = True  # in the window, skip the clean-up when the raw mask is one clean disk
    max_blocks: int = 8  # blocks kept per frame, largest first (as Pixy2's max blocks)

    def __post_init__(self):
        if not 0 < self.min_radius_px <= self.max_radius_px:
            raise ConfigError("tracker: need 0 < min-radius-px <= max-radius-px")
        if not (0 < self.min_fill <= 1 and 0 < self.full_disk_fill <= 1 and 0 <= self.min_arc <= 1
                and 0 <= self.whole_arc <= 1):
            raise ConfigError("tracker: min-fill, full-disk-fill, min-arc and whole-arc must be in (0, 1]")
        if self.max_aspect < 1:
            raise ConfigError("tracker: max-aspect must be at least 1")
        if not 0 <= self.limb_value <= 255:
            raise ConfigError("tracker: limb-value must be 0-255 (OpenCV's value scale)")
        if self.open_px < 0 or self.close_px < 0 or self.max_blocks < 1:
            raise ConfigError("tracker: open-px and close-px must be >= 0, max-blocks >= 1")
        if self.max_coast_frames < 0 or self.size_ratio < 1:
            raise ConfigError("tracker: max-coast-frames must be >= 0 and size-ratio >= 1")
        if self.window_scale < 1 or self.wide_factor < 1:
            raise ConfigError("tracker: window-scale (ball radii) and wide-factor must be at least 1")

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]
