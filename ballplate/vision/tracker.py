"""The OpenCV colour tracker: frames in, Pixy2-style blocks and one ball out.

Per frame: HSV threshold by the colour signature, a morphological open (speckle)
and close (glare holes, seams), the outer contours of the connected components,
then gating by size and shape, and a sub-pixel centre. Between frames it
searches a small window around the position predicted from the last two
detections, then a wider one, then the full frame, so it is fast and a second
ball-coloured object elsewhere in view is not even looked at while tracking
(the full frame costs a threshold of every third row, and the rest of the work
only on the regions that can hold a ball);
when the ball is hidden it keeps looking where it was for a few frames and
takes nothing of another size meanwhile.

Centre: the centroid of the filled outline (a glare spot inside the ball must
not pull it); when the blob is visibly not a whole disk (occluded by a hand,
cut by the image border) an ellipse or circle fitted to the outline points on
the rim, which stays on the true centre while enough of the rim is visible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ballplate.core.errors import ConfigError
from ballplate.core.types import Block, Observation
from ballplate.vision.locate import select_ball
from ballplate.vision.signatures import ColourSignature, parse_signature
from ballplate.vision.tracker_params import TrackerParams


@dataclass
class TrackerStats:
    frames: int = 0
    detected: int = 0
    window_searches: int = 0  # frames searched in the small window first
    wide_searches: int = 0  # ... that needed the wider window
    full_searches: int = 0  # frames that needed the full frame


# a pixelated disk fills at most 0.94 of its bounding box (radius 3 px; pi/4 in the
# limit), a square all of it
_MAX_BOX_FILL = 0.95


def _kernel(radius: int):
    """An elliptical structuring element of this radius."""
    import cv2

    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


@dataclass
class BallTracker:
    """Stateful tracker for one ball of one colour signature (signature id 1)."""

    signature: ColourSignature = field(default_factory=lambda: parse_signature(None))
    params: TrackerParams = field(default_factory=TrackerParams)
    signature_id: int = 1

    def __post_init__(self):
        self._open = _kernel(self.params.open_px) if self.params.open_px else None
        self._close = _kernel(self.params.close_px) if self.params.close_px else None
        # the opening's dilation and the closing's in one: dilating by one kernel and then the other is
        # dilating by their (Minkowski) sum
        self._open_close = (None if self._open is None or self._close is None
                            else _kernel_sum(self._open, self._close))
        limb = self.params.limb_value
        self._limb = self.signature.with_value_floor(limb) if limb < self.signature.lower[2] else None
        self._limb_kernel = _kernel(1) if self._limb is not None else None
        self._row_step = _column_run(self._open) if self._open is not None else 1
        if self._limb is not None:  # the whole-frame search's seed joins and its lone specks
            import cv2

            # the seed join: seeds within the padding of one another either way; across, on cells of _CELL
            # columns, it takes every two cells as far apart as two such pixels can lie
            reach, cells = -(-self.search_pad // self._row_step), (2 * self.search_pad + _CELL) // _CELL
            self._cell_reach = cells // 2
            self._seed_join = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * self._cell_reach + 1, 2 * reach + 1))
            self._sample_shape = None  # the frame size the sampled rows' buffers are for
            self._speck_verdicts: dict = {}  # (run, room left, right, up, down) -> whether it leaves no ball
            self._speck_run = 0  # the longest lone speck in the open that leaves no ball
            while self._open is not None and self._speck_leaves_no_ball(self._speck_run + 1, *4 * [self._speck_room]):
                self._speck_run += 1
        self.stats = TrackerStats()
        self.reset()

    def reset(self) -> None:
        """Forget the track (next frame searches the full frame)."""
        self._last: tuple[float, float] | None = None
        self._velocity = (0.0, 0.0)
        self._radius = 0.0
        self._age = 0
        self._missed = 0

    # --------------------------------------------------------------- masks
    def mask(self, bgr: np.ndarray) -> np.ndarray:
        """The cleaned-up signature mask of a whole frame (for display and tuning)."""
        import cv2

        return self._clean(self._colour_mask(cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)))

    def _colour_mask(self, hsv: np.ndarray, strong: np.ndarray | None = None) -> np.ndarray:
        """The ball's pixels: the signature, and its darker shades where they join it.

        A ball lit from one side has a limb in its own shade far darker than the
        signature's value floor (which is there so that a dark brown thing is
        not an orange ball); dropping the limb pulls the centre toward the light.
        So the value floor is a hysteresis: a blob must hold pixels of the full
        signature, and then takes every pixel of the ball's hue and saturation
        down to ``limb_value`` that is connected to them.
        """
        import cv2

        if strong is None:
            strong = self.signature.mask(hsv)
        if self._limb is None:
            return strong
        return self._limb_extend(strong, self._limb.mask(hsv))

    def _limb_extend(self, strong: np.ndarray, weak: np.ndarray, strong_count: int | None = None) -> np.ndarray:
        """The components of the darker range ``weak`` that hold pixels of ``strong`` (its subset; its pixel count
        if known)."""
        import cv2

        if strong_count is None:
            strong_count = cv2.countNonZero(strong)
        if cv2.countNonZero(weak) <= strong_count:  # nothing darker of the ball's colour
            return strong
        # Against a dark background the ball's anti-aliased edge pixels keep its hue and
        # saturation at a low value: a one-pixel fringe that touches both the bright ball and
        # the background would widen the ball on that side, so it is left out (a real limb
        # lies between the two, wider than a pixel).
        # (binary masks: a - b is a and not b; next to a pixel outside the range is outside the erosion)
        fringe = cv2.subtract(cv2.dilate(strong, self._limb_kernel), cv2.erode(weak, self._limb_kernel))
        weak = cv2.subtract(weak, cv2.subtract(fringe, strong))  # the darker pixels off the fringe, and the strong
        # 16-bit labels where they cannot run out (8-connected blobs are a pixel apart at least): half the cost
        h, w = weak.shape
        ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S
        n, labels = cv2.connectedComponents(weak, connectivity=8, ltype=ltype)
        if n <= 2:  # one blob or none: it holds the strong pixels, if there are any
            return weak if n == 2 and strong_count else strong
        lowest, highest, _, _ = cv2.minMaxLoc(labels, mask=strong)
        if lowest == highest:  # the usual case: the strong pixels lie in one component, picked out in one pass
            return cv2.compare(labels, int(lowest), cv2.CMP_EQ)
        keep = np.zeros(n, np.uint8)
        keep[labels[strong > 0]] = 255  # (repeated labels: no need to sort them out)
        keep[0] = 0
        return keep[labels]

    def _clean(self, m: np.ndarray, zero_margin: int = 0) -> np.ndarray:
        """The mask opened and closed; ``zero_margin``: rows and columns of zeros known to lie all round its pixels.

        With more zeros all round than the clean-up reaches, the image's
        border cannot matter, and the opening's dilation and the closing's
        are one dilation by their kernels' sum (three passes instead of four).
        """
        import cv2

        if self._open_close is not None and zero_margin > self.params.open_px + self.params.close_px:
            m = cv2.dilate(cv2.erode(m, self._open), self._open_close)
            return cv2.erode(m, self._close)
        # replicate the border: OpenCV's default lets a closing grow a blob
        # that merely comes near the image edge until it touches it
        if self._open is not None:
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, self._open, borderType=cv2.BORDER_REPLICATE)
        if self._close is not None:
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, self._close, borderType=cv2.BORDER_REPLICATE)
        return m

    # ----------------------------------------------------------- detection
    def _fast(self, bgr: np.ndarray, window) -> tuple[Block | None, np.ndarray]:
        """The clean-frame path: one whole disk clear of the window's edges in the raw mask.

        Returns (block or None, the raw mask, which the general path reuses).
        """
        import cv2

        x0, y0, x1, y1 = window
        hsv = _hsv(bgr, x0, y0, x1, y1)
        if self._limb is None:
            raw = self.signature.mask(hsv)
        else:
            # the signature's pixels are the darker range's with the full value: one box test and
            # a value comparison instead of two box tests
            weak = self._limb.mask(hsv)
            raw = cv2.bitwise_and(weak, cv2.compare(cv2.extractChannel(hsv, 2), self.signature.lower[2],
                                                    cv2.CMP_GE))
            if cv2.countNonZero(weak) > cv2.countNonZero(raw):  # darker shades of the ball: decide there
                return None, self._colour_mask(hsv, raw)

        def general():  # the mask the general path starts from
            return self._colour_mask(hsv, raw) if self._limb is not None else raw

        contours, _ = cv2.findContours(raw, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if len(contours) != 1 or len(contours[0]) < 4:
            return None, general()
        contour = contours[0]
        bx, by, bw, bh = cv2.boundingRect(contour)
        p = self.params
        if (bx <= 0 or by <= 0 or bx + bw >= x1 - x0 or by + bh >= y1 - y0
                or max(bw, bh) > p.max_aspect * min(bw, bh)):
            return None, general()
        m = cv2.moments(contour)
        if m["m00"] <= 0:
            return None, general()
        area = m["m00"] + 0.5 * cv2.arcLength(contour, True) + 1.0
        # A whole disk's bounding box is its diameter square and it fills pi/4 of it:
        # cheaper than the enclosing circle, and as strict (a square fills 1, an
        # ellipse longer than ~1.3:1 falls short of full-disk-fill of the long side).
        er = 0.5 * max(bw, bh)
        if (not p.min_radius_px <= er <= p.max_radius_px or area < p.min_fill * math.pi * p.min_radius_px ** 2
                or area < p.full_disk_fill * math.pi * er * er or area > _MAX_BOX_FILL * bw * bh):
            return None, general()
        cu, cv_ = m["m10"] / m["m00"], m["m01"] / m["m00"]
        # A whole disk's centroid is its box's centre; one whose shaded side cannot be seen
        # has a box cut short on that side, which moves the box's centre more than the
        # centroid: with the rim fit on, that one goes the general way.
        if p.whole_arc > 0 and math.hypot(cu - (bx + 0.5 * (bw - 1)), cv_ - (by + 0.5 * (bh - 1))) > 0.3 + 0.01 * er:
            return None, general()
        su, sv = _moment_extent(m)
        return Block(self.signature_id, cu + x0, cv_ + y0, float(bw), float(bh), size_u=su, size_v=sv), raw

    def detect(self, bgr: np.ndarray, window: tuple[int, int, int, int] | None = None,
               drop_cut: bool = False, raw: np.ndarray | None = None) -> list[Block]:
        """All ball-like blobs in ``window`` = (x0, y0, x1, y1) (default: full frame).

        Blocks are in full-frame pixel coordinates, largest first. With
        ``drop_cut`` a blob reaching a window edge that is not the frame edge is
        left out: it may be a ball the window cuts, so a wider search decides.
        """
        import cv2

        if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3:
            raise ConfigError("tracker: expected a BGR colour frame")
        H, W = bgr.shape[:2]
        if window is None and raw is None and self._limb is not None:
            found = self._search_frame(bgr)
            found.sort(key=lambda item: -item[0])
            return [b for _, b in found[:self.params.max_blocks]]
        x0, y0, x1, y1 = window if window is not None else (0, 0, W, H)
        if raw is None:
            raw = self._colour_mask(_hsv(bgr, x0, y0, x1, y1))
        p = self.params
        found = self._blocks(self._clean(raw), x0, y0, x1, y1, W, H, drop_cut)
        if not found and self._limb is not None and window is None:
            # the darker shades may have joined the ball to something dark of its hue (JPEG's
            # chroma spread into a dark floor) so that it no longer looks round: try without them
            # (on the full frame only: in a window the blob may just be cut, and a wider one decides)
            strong = self.signature.mask(_hsv(bgr, x0, y0, x1, y1))
            found = self._blocks(self._clean(strong), x0, y0, x1, y1, W, H, drop_cut)
        found.sort(key=lambda item: -item[0])
        return [b for _, b in found[:p.max_blocks]]

    def _search_frame(self, bgr: np.ndarray) -> list[tuple[float, Block]]:
        """The whole-frame search: every row of the frame looked at only where a ball can be.

        Whatever the opening leaves holds a whole copy of its kernel, and so a
        vertical run of the kernel's height; a run that long crosses one of
        every ``_row_step``-th rows (and a run cut by the frame's edge, where the
        clean-up replicates the border, crosses the first or the last row). So
        the darker range on those rows alone (a third of the frame's pixels for
        the default opening) seeds every region that can give a blob; each seed
        grows at full resolution until no pixel of the darker range lies on an
        edge of its box that is not the frame's (its components are then whole),
        and the hysteresis, the clean-up and the gating run on each such box
        alone, masked to its own pixels and padded past the kernels' reach.
        Regions whose padded boxes overlap (which the closing could join) are
        worked out together, so the result is the whole-frame pipeline's.
        """
        H, W = bgr.shape[:2]
        pad = self.search_pad
        found: list[tuple[float, Block]] = []
        gated: list[tuple] = []  # each region's box and masks, for the try without the darker shades
        for bare, weak, hsv in self._search_regions(bgr, pad):
            masks = self._region_masks(bare, weak, hsv, pad, W, H)
            if masks is None:
                continue
            found += self._worked_out(bare, masks, W, H)
            gated.append((bare, masks))
        if not found:
            # as in the general path: the darker shades may have joined the ball to something dark of
            # its hue so that it no longer looks round: try without them
            for bare, masks in gated:
                found += self._worked_out(bare, masks, W, H, shades=False)
        return found

    def _worked_out(self, bare, masks: tuple, W: int, H: int, shades: bool = True) -> list[tuple[float, Block]]:
        """The blocks of one region that passed the gates: its hysteresis, clean-up and shape checks.

        ``masks`` is what :meth:`_region_masks` gives for the region whose
        pixels' box is ``bare``; the zeros between the two boxes let the
        clean-up take its three-pass form (:meth:`_clean`). ``shades`` False:
        the signature's pixels alone, without the darker shades joined to them.
        """
        roi_strong, roi_weak, (x0, y0, x1, y1), count = masks
        margin = min(bare[0] - x0, bare[1] - y0, x1 - bare[2], y1 - bare[3])
        mask = self._limb_extend(roi_strong, roi_weak, count) if shades else roi_strong
        return self._blocks(self._clean(mask, margin), x0, y0, x1, y1, W, H, False)

    def _search_regions(self, bgr: np.ndarray, pad: int) -> list:
        """The regions of the whole-frame search: its seeds grown, and the lone specks that lie near one.

        A speck (see ``_seed_boxes``) cannot leave a ball alone, nor change
        what a region further than the padding both ways leaves; so only the
        specks near a region are grown (into it), the rest are never looked at.
        """
        boxes, specks = self._seed_boxes(bgr, pad)
        regions = self._regions(bgr, boxes, pad)
        while specks:
            near = [k for k, (_, speck) in enumerate(specks) if any(_meet(speck, r[0], pad) for r in regions)]
            if not near:
                break
            regions = self._regions(bgr, [specks[k][0] for k in near], pad, regions)
            specks = [s for k, s in enumerate(specks) if k not in near]
        return regions

    @property
    def search_pad(self) -> int:
        """How far past a region's pixels the whole-frame search works it out: beyond the clean-up's reach."""
        return 2 * (self.params.open_px + self.params.close_px) + 2

    def _sampled_mask(self, bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The darker range on every ``_row_step``-th row and the last, and its cells (1 where any pixel of one is).

        Converted and thresholded (:meth:`ColourSignature.mask_bytewise`)
        into buffers kept for frames of one size, whose rows are whole cells
        (the cells are the mask read as 64-bit words).
        """
        import cv2

        H, W = bgr.shape[:2]
        step = self._row_step
        rows = -(-H // step)
        n = rows + (1 if (H - 1) % step else 0)
        if self._sample_shape != (H, W):
            self._sample_hsv = np.empty((n, W, 3), np.uint8)
            self._sample_bits = np.zeros((n, -(-W // _CELL) * _CELL), np.uint8)
            self._sample_scratch = np.empty((n, W, 3), np.uint8)
            self._sample_shape = (H, W)
        hsv, bits = self._sample_hsv, self._sample_bits
        cv2.cvtColor(bgr[::step], cv2.COLOR_BGR2HSV, dst=hsv[:rows])
        if n > rows:
            cv2.cvtColor(bgr[H - 1:], cv2.COLOR_BGR2HSV, dst=hsv[rows:])
        sampled = self._limb.mask_bytewise(hsv, bits[:, :W], self._sample_scratch)
        return sampled, (bits.view(np.uint64) != 0).view(np.uint8)

    def _seed_boxes(self, bgr: np.ndarray, pad: int) -> tuple[list, list]:
        """Boxes (x0, y0, x1, y1) around the darker range's pixels on every ``_row_step``-th row and the last.

        Seeds closer than ``pad`` (either way) are worked out together anyway,
        so they are joined here (on cells of ``_CELL`` columns, which joins
        some a little further apart too); each box takes a sampled row more above and
        below (the component goes on between the sampled rows). Returns the
        boxes, and apart from them the lone specks as (box, the box that holds
        whatever the clean-up can leave of them): seeds with pixels on one
        sampled row only, over so few columns that alone they cannot leave a
        ball (``_speck_box``).
        """
        import cv2

        H, W = bgr.shape[:2]
        step, gx = self._row_step, self._cell_reach
        sampled, cells = self._sampled_mask(bgr)
        if not cells.any():
            return [], []
        reach = -(-pad // step)  # sampled rows within the padding
        contours, _ = cv2.findContours(cv2.dilate(cells, self._seed_join), cv2.RETR_EXTERNAL,
                                       cv2.CHAIN_APPROX_SIMPLE)
        boxes, specks = [], []
        n, columns = cells.shape
        for contour in contours:
            cx, cy, cw, ch = cv2.boundingRect(contour)
            # the seeds' columns widened by the padding, their sampled rows and one more either way;
            # sampled row i is frame row i * step (the last one may be the frame's last row)
            x0 = max(0, _CELL * (cx + gx) - pad) if cx > 0 else 0  # (the dilation stops at the edges)
            x1 = min(W, _CELL * (cx + cw - gx) + pad) if cx + cw < columns else W
            first = cy + reach - 1 if cy > 0 else 0
            last = cy + ch - reach if cy + ch < n else n - 1
            box = (x0, min(first * step, H - 1), x1, min(last * step, H - 1) + 1)
            # (joined, a seed on one sampled row is at most this many sampled rows tall)
            speck = self._speck_box(sampled, x0, x1, cy, ch, W, H) if ch <= 2 * reach + 1 else None
            (boxes if speck is None else specks).append(box if speck is None else (box, speck))
        return boxes, specks

    @property
    def _speck_room(self) -> int:
        """How far from a frame edge a lone speck's clean-up cannot tell the edge from more zeros."""
        return 2 * self.params.open_px + self.params.close_px + 2

    def _speck_box(self, sampled: np.ndarray, x0: int, x1: int, cy: int, ch: int, W: int, H: int) -> tuple | None:
        """The box that holds whatever the clean-up can leave of the seed in sampled rows cy-(cy+ch), columns x0-x1,
        if that seed is a lone speck that cannot leave a ball (see ``_speck_band_leaves_no_ball``), or None.

        (The box holds that seed's pixels alone: a seed on one sampled row
        joins everything within it.)
        """
        import cv2

        bx, by, bw, bh = cv2.boundingRect(sampled[cy:cy + ch, x0:x1])
        if bh != 1 or bw > self._speck_run + 2 * self.params.open_px + 1 or self._open is None:
            return None
        o, c, room = self.params.open_px, self.params.close_px, self._speck_room
        a, row = x0 + bx, min((cy + by) * self._row_step, H - 1)  # (the last sampled row may be the frame's last)
        if not self._speck_leaves_no_ball(bw, min(a, room), min(W - a - bw, room), min(row, room),
                                          min(H - 1 - row, room)):
            return None
        # (the opening keeps at most the band dilated by its kernel; the closing reaches its kernel further)
        return max(0, a - o - c), max(0, row - 2 * o - c), min(W, a + bw + o + c), min(H, row + 2 * o + c + 1)

    def _speck_leaves_no_ball(self, run: int, left: int, right: int, up: int, down: int) -> bool:
        """Whether a lone speck of ``run`` columns with this much room to the frame's edges leaves no ball (cached)."""
        key = (run, left, right, up, down)
        if key not in self._speck_verdicts:
            self._speck_verdicts[key] = _speck_band_leaves_no_ball(
                self._open, self._close, self.params.min_radius_px, run, (left, right, up, down))
        return self._speck_verdicts[key]

    def _regions(self, bgr: np.ndarray, boxes: list, pad: int, regions: list | None = None) -> list:
        """(bare box, its darker-range mask, its HSV pixels) of whole components, padded boxes apart.

        Regions whose padded boxes meet (which the closing could join) are
        grown into one; ``regions`` are ones grown before, which the boxes join.
        """
        regions = list(regions or [])
        for box in boxes:
            for r in regions:
                if _inside(box, r[0]):
                    break
            else:
                regions.append(self._grown_region(bgr, box, regions, pad))
        return regions

    def _grown_region(self, bgr: np.ndarray, box, regions: list, pad: int) -> tuple:
        """The region grown from ``box``, taking (out of ``regions``) those its padded box meets."""
        bare, weak, hsv = self._grow(bgr, box)
        while True:
            near = [r for r in regions if _meet(r[0], bare, pad)]
            if not near:
                return bare, weak, hsv
            for r in near:
                regions.remove(r)
            union = (min([bare[0]] + [r[0][0] for r in near]), min([bare[1]] + [r[0][1] for r in near]),
                     max([bare[2]] + [r[0][2] for r in near]), max([bare[3]] + [r[0][3] for r in near]))
            bare, weak, hsv = self._grow(bgr, union)

    def _region_masks(self, bare, weak, hsv, pad: int, W: int, H: int):
        """(signature mask, darker-range mask, padded box, signature pixel count) of a region, or None if it can
        give no ball.

        The masks cover the region's box padded past the kernels' reach (or
        cut by the frame), zero outside the region's own pixels.
        """
        import cv2

        p = self.params
        u0, v0, u1, v1 = bare
        narrowest = 2 * p.open_px + 1 if p.open_px else 0
        if max(u1 - u0, v1 - v0) < 2.0 * p.min_radius_px - 1.0 or (
                narrowest and min(u1 - u0, v1 - v0) < narrowest and u0 > 0 and v0 > 0 and u1 < W and v1 < H):
            return None  # too small to hold a ball, or too narrow for the opening to leave anything
        # (the signature's test first: cheaper on the large dark regions it refuses than the opening's)
        strong = self.signature.mask(hsv)  # (the darker range's pixels of the full value)
        count = cv2.countNonZero(strong)
        if not count:
            return None  # only darker shades: the hysteresis keeps none of them
        x0, y0, x1, y1 = max(0, u0 - pad), max(0, v0 - pad), min(W, u1 + pad), min(H, v1 + pad)
        inner = (slice(v0 - y0, v1 - y0), slice(u0 - x0, u1 - x0))
        if u0 > 0 and v0 > 0 and u1 < W and v1 < H:  # zeros all round: the box alone, with a border of zeros
            if not self._opening_can_hold_ball(weak, u0, v0, W, H, cv2.BORDER_CONSTANT):
                return None
        elif not self._opening_can_hold_ball(_padded(weak, inner, y1 - y0, x1 - x0), x0, y0, W, H,
                                             cv2.BORDER_REPLICATE):
            return None
        h, w = y1 - y0, x1 - x0
        return _padded(strong, inner, h, w), _padded(weak, inner, h, w), (x0, y0, x1, y1), count

    def _opening_can_hold_ball(self, roi_weak: np.ndarray, x0: int, y0: int, W: int, H: int, border: int) -> bool:
        """Whether what the clean-up can leave of a region's darker range (from (x0, y0), that ``border`` beyond
        it: zeros, or the frame's edge replicated) is large enough for a ball.

        The hysteresis keeps a subset of the darker range, so the opening keeps
        at most its opening: the eroded pixels' box widened by the kernel's
        radius. The closing stays in that box (toward a frame edge within its
        radius the replicated border lets it reach the edge), and an outline
        in a box has an enclosing circle at most half the box's diagonal.
        """
        import cv2

        p = self.params
        if self._open is not None:
            bx, by, bw, bh = cv2.boundingRect(cv2.erode(roi_weak, self._open, borderType=border, borderValue=0))
            if not bw:
                return False  # the opening leaves nothing of it
        else:
            bx, by, bw, bh = cv2.boundingRect(roi_weak)
        g0, h0 = x0 + bx - p.open_px, y0 + by - p.open_px  # first and last column and row it can reach
        g1, h1 = x0 + bx + bw - 1 + p.open_px, y0 + by + bh - 1 + p.open_px
        g0, h0 = (0 if g0 <= p.close_px else g0), (0 if h0 <= p.close_px else h0)
        g1, h1 = (W - 1 if g1 >= W - 1 - p.close_px else g1), (H - 1 if h1 >= H - 1 - p.close_px else h1)
        # (a hundredth of a pixel spare for the enclosing circle's float rounding)
        return 0.5 * math.hypot(g1 - g0, h1 - h0) + 0.5 >= p.min_radius_px - 0.01

    def _grow(self, bgr: np.ndarray, box) -> tuple[tuple[int, int, int, int], np.ndarray, np.ndarray]:
        """The box grown until its pixels of the darker range make whole components.

        Returns the tightest box around those pixels, the darker range's mask
        and the HSV pixels in it.
        """
        import cv2

        H, W = bgr.shape[:2]
        x0, y0, x1, y1 = box
        while True:
            hsv = (cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2HSV) if x1 - x0 >= _HSV_MIN_WIDTH
                   else _hsv(bgr, x0, y0, x1, y1))
            weak = self._limb.mask(hsv)
            # the pixels' box tells which edges of the box they reach (one call instead of four)
            bx, by, bw, bh = cv2.boundingRect(weak)
            top = bw and y0 > 0 and by == 0
            bottom = bw and y1 < H and by + bh == y1 - y0
            left = bw and x0 > 0 and bx == 0
            right = bw and x1 < W and bx + bw == x1 - x0
            if not (top or bottom or left or right):
                break
            gx, gy = max(8, (x1 - x0) // 2), max(8, (y1 - y0) // 2)  # grow by half: a few rounds at most
            x0, x1 = (max(0, x0 - gx) if left else x0), (min(W, x1 + gx) if right else x1)
            y0, y1 = (max(0, y0 - gy) if top else y0), (min(H, y1 + gy) if bottom else y1)
        inner = (slice(by, by + bh), slice(bx, bx + bw))
        return (x0 + bx, y0 + by, x0 + bx + bw, y0 + by + bh), weak[inner], hsv[inner]

    def _blocks(self, mask, x0, y0, x1, y1, W, H, drop_cut) -> list[tuple[float, Block]]:
        """(area, block) for every ball-like component of a window's mask."""
        import cv2

        # The outer contours are the boundaries of the 8-connected components;
        # walking them is much cheaper than labelling every pixel.
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        p = self.params
        min_area = max(3.0, p.min_fill * math.pi * p.min_radius_px ** 2)
        blocks: list[tuple[float, Block]] = []
        for contour in contours:
            if len(contour) < 4:
                continue
            bx, by, bw, bh = cv2.boundingRect(contour)
            if drop_cut and ((bx <= 0 < x0) or (by <= 0 < y0) or (bx + bw >= x1 - x0 and x1 < W)
                             or (by + bh >= y1 - y0 and y1 < H)):
                continue
            on_border = (bx + x0 <= 0 or by + y0 <= 0 or bx + x0 + bw >= W or by + y0 + bh >= H)
            if not on_border and max(bw, bh) > p.max_aspect * min(bw, bh):
                continue
            found = self._measure(contour, on_border, min_area,
                                  (x0, y0, W, H) if on_border else None)
            if found is None:
                continue
            cu, cv_, area, (su, sv) = found
            blocks.append((area, Block(self.signature_id, cu + x0, cv_ + y0, float(bw), float(bh),
                                       size_u=su, size_v=sv)))
        return blocks

    def _measure(self, contour: np.ndarray, on_border: bool, min_area: float, frame_box=None):
        """(u, v, area, (size_u, size_v)) of one component's outer contour, or None if not ball-shaped.

        The contour runs through the centres of the boundary pixels, so the
        blob's area is the polygon's plus half a pixel along the perimeter; holes
        (glare) do not count because only the outer boundary is used.
        """
        import cv2

        m = cv2.moments(contour)
        if m["m00"] <= 0:
            return None
        area = m["m00"] + 0.5 * cv2.arcLength(contour, True) + 1.0
        p = self.params
        if area < min_area:
            return None
        (eu, ev), er = cv2.minEnclosingCircle(contour)
        er += 0.5
        if not p.min_radius_px <= er <= p.max_radius_px:
            return None
        fill = area / (math.pi * er * er)
        if fill < p.min_fill:
            return None
        cu, cv_ = m["m10"] / m["m00"], m["m01"] / m["m00"]
        arc = None if p.whole_arc <= 0 else _arc_share(contour, (eu, ev), er)
        # An outline off its enclosing circle is an off-axis ellipse (symmetric: the centroid
        # stays on the circle's centre) or a disk with a side missing (the centroid moves off it)
        whole = arc is None or arc >= p.whole_arc or math.hypot(cu - eu, cv_ - ev) <= 0.3 + 0.03 * er
        if fill >= p.full_disk_fill and not on_border and whole:
            return cu, cv_, area, _moment_extent(m)  # a whole disk (or round enough)
        if (arc if arc is not None else _arc_share(contour, (eu, ev), er)) < p.min_arc:
            return None
        if fill >= p.full_disk_fill and whole and _border_chord(contour, frame_box) <= er / 4:
            # whole disk (or one grazing the image edge: a chord of r/4 cuts off
            # a segment r/128 deep, far below a pixel): the centroid is best
            return m["m10"] / m["m00"], m["m01"] / m["m00"], area, _moment_extent(m)
        centre = _rim_circle(contour, (eu, ev), er, frame_box)
        # partial disk: the circle through the remaining rim; its size is the enclosing circle's
        return centre[0], centre[1], area, (2.0 * er, 2.0 * er)

    # ------------------------------------------------------------- tracking
    def predicted(self) -> tuple[float, float] | None:
        if self._last is None:
            return None
        return self._last[0] + self._velocity[0], self._last[1] + self._velocity[1]

    def _window(self, shape, factor: float = 1.0) -> tuple[int, int, int, int] | None:
        pred = self.predicted()
        if pred is None or not self.params.use_window:
            return None
        H, W = shape[:2]
        speed = math.hypot(*self._velocity)
        # the prediction already moves with the ball; the margin covers its error
        half = factor * (self.params.window_scale * self._radius + self.params.window_margin_px + 0.5 * speed)
        x0, y0 = max(0, int(pred[0] - half)), max(0, int(pred[1] - half))
        x1, y1 = min(W, int(math.ceil(pred[0] + half)) + 1), min(H, int(math.ceil(pred[1] + half)) + 1)
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None
        return x0, y0, x1, y1

    def update(self, bgr: np.ndarray) -> tuple[Block | None, list[Block]]:
        """Track one frame: (the ball or None, every gated block)."""
        if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3:
            raise ConfigError("tracker: expected a BGR colour frame")
        self.stats.frames += 1
        window = self._window(bgr.shape)
        blocks: list[Block] = []
        if window is not None:
            self.stats.window_searches += 1
            raw = None
            if self.params.fast_path:
                # a clean frame needs no clean-up: one whole disk alone in the window
                # is taken as it is; anything else goes the general way, cleaned
                fast, raw = self._fast(bgr, window)
                if fast is not None:
                    return self._accept(fast, [fast])
            blocks = self.detect(bgr, window, drop_cut=True, raw=raw)
            if not blocks and self.params.wide_factor > 1:
                wide = self._window(bgr.shape, self.params.wide_factor)
                if wide is not None:
                    self.stats.wide_searches += 1
                    blocks = self.detect(bgr, wide, drop_cut=True)
        candidates = blocks
        if not blocks:
            self.stats.full_searches += 1
            blocks = self.detect(bgr)
            candidates = blocks
            if self._last is not None and self._radius > 0:
                # still tracking: something of another size elsewhere is not our ball
                ratio = self.params.size_ratio
                candidates = [b for b in blocks
                              if self._radius / ratio <= max(b.width, b.height) / 2.0 <= self._radius * ratio]
        ball = select_ball(candidates, self.signature_id, self.predicted())
        if ball is None:
            if self._last is not None and self._missed < self.params.max_coast_frames:
                self._missed += 1  # keep looking where it was (hidden by a hand, a dropped frame)
                self._velocity = (0.0, 0.0)
            else:
                self.reset()
            return None, blocks
        return self._accept(ball, blocks)

    def _accept(self, ball: Block, blocks: list[Block]) -> tuple[Block, list[Block]]:
        self._missed = 0
        if self._last is not None:
            self._velocity = (ball.x - self._last[0], ball.y - self._last[1])
        self._last = (ball.x, ball.y)
        self._radius = max(ball.width, ball.height) / 2.0
        self._age += 1
        ball = Block(ball.signature, ball.x, ball.y, ball.width, ball.height, 0.0, 1, self._age,
                     ball.size_u, ball.size_v)
        blocks = [ball if (b.x, b.y) == (ball.x, ball.y) else b for b in blocks]
        self.stats.detected += 1
        return ball, blocks

    def process(self, obs: Observation) -> Observation:
        """Fill an observation that carries a frame with its blocks and ball pixel."""
        if obs.frame is None:
            return obs
        ball, blocks = self.update(obs.frame)
        obs.blocks = blocks
        obs.pixel = (ball.x, ball.y) if ball is not None else None
        obs.size = (ball.size_u, ball.size_v) if ball is not None and ball.size_u is not None else None
        return obs


# columns of the sampled rows' mask that the whole-frame search's seed join treats as one (a 64-bit word)
_CELL = 8

# OpenCV's vectorised BGR->HSV conversion needs rows this long; a narrower box takes a scalar path that
# costs 10-20x as much a pixel (the same values)
_HSV_MIN_WIDTH = 64


def _hsv(bgr: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """The HSV pixels of a box of the frame, converted at least ``_HSV_MIN_WIDTH`` wide for speed."""
    import cv2

    W = bgr.shape[1]
    if x1 - x0 >= _HSV_MIN_WIDTH:
        return cv2.cvtColor(bgr[y0:y1, x0:x1], cv2.COLOR_BGR2HSV)
    a = max(0, min(x0, W - _HSV_MIN_WIDTH))
    return cv2.cvtColor(bgr[y0:y1, a:a + _HSV_MIN_WIDTH], cv2.COLOR_BGR2HSV)[:, x0 - a:x1 - a]


def _kernel_sum(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """The Minkowski sum of two centred structuring elements: dilating by it is dilating by one, then the other."""
    import cv2

    r, c = first.shape[0] // 2, first.shape[1] // 2
    return cv2.dilate(np.pad(second, ((r, r), (c, c))), first, borderType=cv2.BORDER_CONSTANT, borderValue=0)


def _padded(mask: np.ndarray, inner: tuple, h: int, w: int) -> np.ndarray:
    """An h x w mask of zeros holding ``mask`` at ``inner`` (a pair of slices)."""
    out = np.zeros((h, w), np.uint8)
    out[inner] = mask
    return out


def _speck_band_leaves_no_ball(open_kernel: np.ndarray, close_kernel: np.ndarray | None, min_radius: float,
                               run: int, room: tuple[int, int, int, int]) -> bool:
    """Whether a seed of ``run`` pixels on one sampled row with ``room`` (left, right, up, down) to the frame's
    edges (the speck room or more: far from them), alone, cannot leave a ball of ``min_radius``.

    A pixel that the opening's erosion keeps has the kernel's centre column
    in the darker range, as tall as the row step, so that column holds a
    pixel of a sampled row within the kernel's radius (beyond the frame the
    border replicates its first and last rows, both sampled). So all the
    erosion can keep of such a seed is in a band over its columns, the
    kernel's radius above and below its row; opening and closing only grow
    with their input, so whatever the clean-up leaves of it lies in that band
    dilated and closed, worked out here with the frame's edges where they are
    (the replicated border lets the closing reach them). If even that has
    too small an enclosing circle, nothing of the seed can be a ball.
    """
    import cv2

    o = open_kernel.shape[0] // 2
    left, right, up, down = room
    band = np.zeros((up + 1 + down, left + run + right), np.uint8)
    band[max(0, up - o):up + o + 1, left:left + run] = 255
    blob = cv2.dilate(band, open_kernel, borderType=cv2.BORDER_REPLICATE)
    if close_kernel is not None:
        blob = cv2.morphologyEx(blob, cv2.MORPH_CLOSE, close_kernel, borderType=cv2.BORDER_REPLICATE)
    _, radius = cv2.minEnclosingCircle(cv2.findNonZero(blob))
    # (the blocks' enclosing circle reaches the pixels' outer edge; a hundredth spare for rounding)
    return radius + 0.5 < min_radius - 0.01


def _column_run(kernel: np.ndarray) -> int:
    """The length of the kernel's vertical run through its centre: every placement of it crosses one row in so many."""
    r, c = kernel.shape[0] // 2, kernel.shape[1] // 2
    column = kernel[:, c] > 0
    top = r
    while top > 0 and column[top - 1]:
        top -= 1
    bottom = r
    while bottom < len(column) - 1 and column[bottom + 1]:
        bottom += 1
    return bottom - top + 1


def _meet(a, b, pad: int) -> bool:
    """Whether boxes (x0, y0, x1, y1) ``a`` and ``b``, each widened by ``pad``, overlap."""
    return a[0] < b[2] + 2 * pad and b[0] < a[2] + 2 * pad and a[1] < b[3] + 2 * pad and b[1] < a[3] + 2 * pad


def _inside(a, b) -> bool:
    """Whether box ``a`` lies within box ``b``."""
    return b[0] <= a[0] and b[1] <= a[1] and a[2] <= b[2] and a[3] <= b[3]


def _arc_share(contour: np.ndarray, centre, radius: float) -> float:
    """The share of its enclosing circle (centre, ``radius`` to the pixels' outer edge) that the outline follows."""
    pts = contour[:, 0, :]
    on_rim = np.abs(np.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1]) - (radius - 0.5)) < max(1.0, 0.1 * radius)
    # 8-connected outline points are ~1.08 px apart on a circle's arc
    return 1.08 * np.count_nonzero(on_rim) / (2 * math.pi * (radius - 0.5))


def _moment_extent(m: dict) -> tuple[float, float]:
    """Sub-pixel width and height of a whole blob's ellipse, from its outline's second moments.

    A filled ellipse's bounding box is twice its standard deviation each way,
    twice over (half-width = 2 sqrt(mu20 / m00)); the outline runs through the
    centres of the boundary pixels, half a pixel inside the blob's edge, which
    adds one pixel to each extent.
    """
    return (4.0 * math.sqrt(max(m["mu20"], 0.0) / m["m00"]) + 1.0,
            4.0 * math.sqrt(max(m["mu02"], 0.0) / m["m00"]) + 1.0)


def _border_chord(contour: np.ndarray, frame_box) -> int:
    """How many contour points lie on the image border (the length of the cut)."""
    if frame_box is None:
        return 0
    x0, y0, W, H = frame_box
    gu = contour[:, 0, 0] + x0
    gv = contour[:, 0, 1] + y0
    return int(np.count_nonzero((gu <= 0) | (gv <= 0) | (gu >= W - 1) | (gv >= H - 1)))


def _rim_circle(contour: np.ndarray, centre, radius: float, frame_box) -> tuple[float, float]:
    """The circle through the part of the outline that is the ball's rim.

    What is not rim: an occluder's edge, the image border, and the terminator
    of a ball lit from one side whose shaded part is too dark to see: all of
    them lie inside the ball's circle. Starting from the points on the
    enclosing circle, a least-squares circle is fitted and refitted to the
    points that lie on it (a few rounds), so the fit settles on the longest
    circular arc; an ellipse (the off-axis silhouette) is fitted to that arc when
    it is long enough to fix one. The points are taken about the enclosing
    circle's centre (:func:`_circle_rows`), so that a round is two matrix
    products: the kept points' moments, and every point's squared distance.
    """
    pts = contour[:, 0, :]
    if frame_box is not None:  # the points on the image border are no rim
        x0, y0, W, H = frame_box
        frame = pts + (x0, y0)
        pts = pts[((frame > 0) & (frame < (W - 1, H - 1))).all(axis=1)]
    eu, ev = float(centre[0]), float(centre[1])
    rows = _circle_rows(pts - (eu, ev))
    a, b, r = 0.0, 0.0, radius - 0.5
    keep = _near_circle(rows, (a, b, r), 1.5)
    for _ in range(4):
        if np.count_nonzero(keep) < 8:
            return eu + a, ev + b
        kept = rows[keep]
        fit = _circle_from_moments(kept.T @ kept)
        if fit is None or math.hypot(fit[0], fit[1]) > radius or not 0.5 * radius < fit[2] < 1.5 * radius:
            return eu, ev
        a, b, r = fit
        new = _near_circle(rows, fit, max(0.8, 0.05 * r))
        if not (new != keep).any():
            break
        keep = new
    cu, cv_ = eu + a, ev + b
    n = np.count_nonzero(keep)
    if n >= 12 and 1.08 * n >= 1.2 * math.pi * r:
        import cv2

        # off-axis the silhouette is an ellipse; fit one where there is rim enough
        (fu, fv), (da, db), _ = cv2.fitEllipse(pts[keep].astype(np.float32))
        if (math.hypot(fu - cu, fv - cv_) < 0.1 * r + 0.5
                and 0.85 * r < min(da, db) / 2 and max(da, db) / 2 < 1.15 * r + 1):
            return float(fu), float(fv)
    return cu, cv_


def _circle_rows(uv: np.ndarray) -> np.ndarray:
    """Each point (u, v) (an n x 2 array) as the row (u, v, u^2 + v^2, 1): the circle fit's moments are these rows'
    products."""
    rows = np.empty((len(uv), 4))
    rows[:, :2] = uv
    rows[:, 2] = np.einsum("ij,ij->i", rows[:, :2], rows[:, :2])
    rows[:, 3] = 1.0
    return rows


def _near_circle(rows: np.ndarray, circle, tol: float) -> np.ndarray:
    """Which points (rows of :func:`_circle_rows`) lie within ``tol`` of the circle (u, v, r): their squared
    distances from its centre, one product of the rows, between (r -+ tol)^2."""
    a, b, r = circle
    squared = rows @ np.array([-2.0 * a, -2.0 * b, 1.0, a * a + b * b])
    near = squared < (r + tol) ** 2
    if r > tol:
        near &= squared > (r - tol) ** 2
    return near


def _circle_from_moments(moments: np.ndarray) -> tuple[float, float, float] | None:
    """The least-squares circle (u, v, r) (Kasa's algebraic fit) from the 4x4 moments of points' rows
    (:func:`_circle_rows`), or None if the points are collinear.

    The fit x^2 + y^2 + D x + E y + F = 0 has 3x3 normal equations; taking F
    out leaves a 2x2 system in the points' moments about their mean, which is
    solved in closed form (the centre is (-D/2, -E/2)).
    """
    (suu, suv, suz, su), (_, svv, svz, sv), (_, _, _, sz), (_, _, _, n) = moments.tolist()
    cuu, cuv, cvv = suu - su * su / n, suv - su * sv / n, svv - sv * sv / n
    det = cuu * cvv - cuv * cuv
    if det <= 1e-12 * (cuu + cvv) ** 2:
        return None
    ruz, rvz = suz - su * sz / n, svz - sv * sz / n
    a = 0.5 * (ruz * cvv - rvz * cuv) / det
    b = 0.5 * (rvz * cuu - ruz * cuv) / det
    return a, b, math.sqrt(max(0.0, a * a + b * b + (sz - 2.0 * a * su - 2.0 * b * sv) / n))


def tracker_from_options(signature: str | None = None, **params) -> BallTracker:
    """Build a tracker from a signature spec and any TrackerParams overrides (None = default)."""
    given = {k: v for k, v in params.items() if v is not None}
    unknown = set(given) - set(TrackerParams.names())
    if unknown:
        raise ConfigError(f"tracker: unknown parameter(s) {', '.join(sorted(unknown))}")
    return BallTracker(parse_signature(signature), TrackerParams(**given))
