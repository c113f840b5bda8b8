"""The paper's red-target detector (§V), made to say "not found" rather than guess.

Paper: BGR → HSV and YCrCb, a red mask in each, morphology, the masks
combined, the largest contour, its centroid. Choices made here:

- The masks are combined with AND: a pixel is red only if both colour spaces
  agree (HSV hue in one of red's two bands with enough saturation and value,
  and a high Cr). Grass, soil, grey pad and dark rover fail both; a false
  centroid costs more than a lost frame, which the estimator bridges.
- Because of the AND, nothing matters outside the Cr mask's patches, so
  every full-resolution step runs on a box round each patch alone (boxes
  that overlap merged: red clutter far from the pad does not stretch one box
  over the ground between them). The patches are found on every third row
  (a third of the work, converted in place through a strided view, no
  resampling copy): a red blob that survives the opening contains the 3×3
  kernel's vertical bar, three rows of red, so one of them is sampled,
  within a pixel of every blob pixel's column; the box (grown by the
  kernel, the sampling gap and a margin) holds the blob whole. The result is
  the same as on the whole frame; it is only faster.
- The largest blob is the target (paper), but it is reported only if it
  passes the rejection rules of ``DetectorConfig``: big enough, not touching
  the image border (a clipped disc has a biased centroid), shaped like a disc
  seen in perspective (an ellipse; heavy occlusion leaves a cap or a crescent
  that is not), and not rivalled by a second valid blob of nearly its size
  (then which is the pad is a guess). A rejected largest blob does not hand
  the win to the next one: that would reward a distractor.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.messages import CameraFrame, Detection

_ROW_STEP = 3  # the red box's search samples every third row (see the module docstring)
_MAX_REGIONS = 24  # more red patches than this are searched in one box


def _disjoint(boxes: list[tuple[int, int, int, int]]) -> list[tuple[int, int, int, int]]:
    """Half-open (x0, y0, x1, y1) boxes with every overlapping pair merged, until none overlap."""
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        out: list[tuple[int, int, int, int]] = []
        for b in boxes:
            for i, a in enumerate(out):
                if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]:
                    out[i] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                    merged = True
                    break
            else:
                out.append(b)
        boxes = out
    return boxes


@dataclass(frozen=True)
class DetectorConfig:
    """Thresholds (OpenCV's 8-bit scales: H 0–180, S, V, Cr 0–255) and rejection rules.

    The colour bounds leave margin for exposure from 0.5× to 1.5× on the
    emulator's red (BGR 40, 35, 195: H ≈ 178, S ≈ 210, Cr ≈ 207) while green
    and brown ground (Cr ≤ 150, H ≥ 15) stay out. ``min_area_px`` = 30 is
    the 0.5 m disc seen from about 25 m with the default camera.
    ``min_ellipse_iou`` is the overlap of the blob with its least-squares
    ellipse: whole discs from 6 px radius up score ≥ 0.95, a disc losing a
    quarter of its diameter to an occluder ≈ 0.85, losing half ≈ 0.77.
    """

    hue_low_max: int = 10
    hue_high_min: int = 170
    min_saturation: int = 100
    min_value: int = 50
    min_cr: int = 155
    kernel_px: int = 3
    min_area_px: float = 30.0
    border_margin_px: int = 2
    min_ellipse_iou: float = 0.85
    max_runner_up_ratio: float = 0.8
    max_candidates: int = 6
    clipped_candidates: bool = True
    """``detect_candidates`` also hands over blobs cut by the frame's edge, marked
    ``clipped``, with the arc of their edge inside the frame (``detect`` never does)."""
    clipped_min_area_px: float = 200.0
    clipped_arc_points: int = 48


class Verdict(enum.Enum):
    """Why a frame did or did not yield a detection (for logs, tests and tuning)."""

    FOUND = "found"
    NO_RED = "no_red"
    TOO_SMALL = "too_small"
    AT_BORDER = "at_border"
    NOT_ELLIPTICAL = "not_elliptical"
    AMBIGUOUS = "ambiguous"


@dataclass(frozen=True)
class _Blob:
    verdict: Verdict
    area_px: float = 0.0
    centroid_xy: tuple[float, float] = (0.0, 0.0)
    outline_px: tuple[float, ...] = ()


OUTLINE_TOLERANCE_PX = 0.5
"""How far the polygon handed to the estimator may stray from the blob's pixel boundary:
a disc of 40 px keeps about 20 vertices (Douglas–Peucker, ``cv2.approxPolyDP``)."""


def outline(contour: np.ndarray) -> tuple[float, ...]:
    """The contour as a short polygon through the boundary pixels (their centres), flat."""
    poly = cv2.approxPolyDP(contour, OUTLINE_TOLERANCE_PX, True).reshape(-1)
    return tuple(float(c) for c in poly)


def _contour_centroid(contour: np.ndarray) -> tuple[float, float]:
    m = cv2.moments(contour)
    if m["m00"] <= 0.0:
        x, y, bw, bh = cv2.boundingRect(contour)
        return x + 0.5 * bw, y + 0.5 * bh
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


class RedTargetDetector:
    """Finds the red disc's centroid in a BGR frame; buffers are kept across frames of one size."""

    def __init__(self, config: DetectorConfig | None = None) -> None:
        self.config = config or DetectorConfig()
        c = self.config
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.kernel_px, c.kernel_px))
        self._pad_px = c.kernel_px + 2
        self._cr_threshold = c.min_cr - 1  # THRESH_BINARY keeps values above it: Cr ≥ min_cr
        # Sampling holds only while the opening keeps blobs at least this many rows tall.
        self._row_step = max(1, min(_ROW_STEP, c.kernel_px))
        self._hsv_low = (0, c.min_saturation, c.min_value)
        self._hsv_low_top = (c.hue_low_max, 255, 255)
        self._hsv_high = (c.hue_high_min, c.min_saturation, c.min_value)
        self._hsv_high_top = (180, 255, 255)
        self._shape: tuple[int, int] = (0, 0)

    def _buffers(self, shape: tuple[int, int]) -> None:
        if shape == self._shape:
            return
        h, w = shape
        self._shape = shape
        self._ycrcb = np.empty((h, w, 3), np.uint8)
        self._hsv = np.empty((h, w, 3), np.uint8)
        self._cr = np.empty((h, w), np.uint8)
        self._cr_mask = np.empty((h, w), np.uint8)
        hs = (h + self._row_step - 1) // self._row_step
        self._rows_ycrcb = np.empty((hs, w, 3), np.uint8)
        self._rows_cr = np.empty((hs, w), np.uint8)
        self._rows_mask = np.empty((hs, w), np.uint8)
        self._band_low = np.empty((h, w), np.uint8)
        self._band_high = np.empty((h, w), np.uint8)
        self._mask = np.empty((h, w), np.uint8)

    def detect(self, frame: CameraFrame) -> Detection:
        return self.detect_with_verdict(frame)[0]

    def detect_candidates(self, frame: CameraFrame) -> list[Detection]:
        """Every red blob that passes the shape rules, largest first (at most ``max_candidates``).

        The paper takes the largest contour; with red clutter about (a car, a
        roof, a sign: SPEC §5.6) the largest is often not the pad, and only
        the caller knows how large the pad should look from where the UAV is
        (``companion.estimation.target_selection``). So the choice is left to
        it: border, size and ellipse rules still apply to each blob.
        """
        contours = self._contours(frame.image_bgr)
        if not contours:
            return []
        h, w = frame.image_bgr.shape[:2]
        areas = [cv2.contourArea(c) for c in contours]
        order = sorted(range(len(contours)), key=areas.__getitem__, reverse=True)
        found = []
        for i in order[: self.config.max_candidates]:
            blob = self._judge(contours[i], (h, w))
            if blob.verdict is Verdict.FOUND:
                found.append(
                    Detection(frame.t_s, True, blob.centroid_xy, blob.area_px, blob.outline_px)
                )
            elif blob.verdict is Verdict.AT_BORDER and self.config.clipped_candidates:
                arc = self._clipped_arc(contours[i], areas[i], (h, w))
                if arc is not None:
                    centroid = _contour_centroid(contours[i])
                    found.append(Detection(frame.t_s, True, centroid, areas[i], arc, clipped=True))
        return found

    def _clipped_arc(
        self, contour: np.ndarray, area_px: float, shape: tuple[int, int]
    ) -> tuple[float, ...] | None:
        """The blob's edge inside the frame, as at most ``clipped_arc_points`` points, flat.

        The contour's run along the frame's edge is the cut, not the disc's edge;
        points within a few pixels of it are dropped too, where the morphology
        rounds the cut's corners.
        """
        c = self.config
        if area_px < c.clipped_min_area_px:
            return None
        h, w = shape
        keep = c.border_margin_px + c.kernel_px + 1
        points = contour.reshape(-1, 2)
        inside = (
            (points[:, 0] >= keep)
            & (points[:, 1] >= keep)
            & (points[:, 0] < w - keep)
            & (points[:, 1] < h - keep)
        )
        arc = points[inside]
        if len(arc) < 8:
            return None
        step = max(1, math.ceil(len(arc) / c.clipped_arc_points))
        return tuple(float(v) for v in arc[::step].reshape(-1))

    def detect_with_verdict(self, frame: CameraFrame) -> tuple[Detection, Verdict]:
        image = frame.image_bgr
        h, w = image.shape[:2]
        contours = self._contours(image)
        if not contours:
            return Detection(frame.t_s, False), Verdict.NO_RED

        areas = [cv2.contourArea(c) for c in contours]
        order = sorted(range(len(contours)), key=areas.__getitem__, reverse=True)
        best = self._judge(contours[order[0]], (h, w))
        if best.verdict is not Verdict.FOUND:
            return Detection(frame.t_s, False), best.verdict
        ratio = self.config.max_runner_up_ratio
        if len(order) > 1 and areas[order[1]] >= ratio * areas[order[0]] * 0.5:
            rival = self._judge(contours[order[1]], (h, w))
            if rival.verdict is Verdict.FOUND and rival.area_px >= ratio * best.area_px:
                return Detection(frame.t_s, False), Verdict.AMBIGUOUS
        return (
            Detection(frame.t_s, True, best.centroid_xy, best.area_px, best.outline_px),
            Verdict.FOUND,
        )

    def _contours(self, image: np.ndarray) -> list[np.ndarray]:
        """The outer contours of the red mask (HSV AND YCrCb, opened and closed), frame coords.

        Listed in the whole frame's order (``cv2.findContours``: by each contour's
        first, topmost-then-leftmost, point, the last found first), which breaks
        ties in area the same way wherever the regions are.
        """
        self._buffers(image.shape[:2])
        regions = self._red_regions(image)
        if len(regions) == 1:
            return self._region_contours(image, regions[0])
        contours = [c for region in regions for c in self._region_contours(image, region)]
        contours.sort(key=lambda c: (int(c[0, 0, 1]), int(c[0, 0, 0])), reverse=True)
        return contours

    def _region_contours(
        self, image: np.ndarray, region: tuple[int, int, int, int]
    ) -> list[np.ndarray]:
        x0, y0, x1, y1 = region
        roi = (slice(y0, y1), slice(x0, x1))
        ycrcb = cv2.cvtColor(image[roi], cv2.COLOR_BGR2YCrCb, dst=self._ycrcb[roi])
        cr = cv2.extractChannel(ycrcb, 1, dst=self._cr[roi])
        cv2.threshold(cr, self._cr_threshold, 255, cv2.THRESH_BINARY, dst=self._cr_mask[roi])
        hsv = cv2.cvtColor(image[roi], cv2.COLOR_BGR2HSV, dst=self._hsv[roi])
        low = cv2.inRange(hsv, self._hsv_low, self._hsv_low_top, dst=self._band_low[roi])
        high = cv2.inRange(hsv, self._hsv_high, self._hsv_high_top, dst=self._band_high[roi])
        mask = cv2.bitwise_or(low, high, dst=self._mask[roi])
        cv2.bitwise_and(mask, self._cr_mask[roi], dst=mask)
        cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel, dst=mask)
        cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._kernel, dst=mask)
        contours, _ = cv2.findContours(
            mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(x0, y0)
        )
        return list(contours)

    def _red_regions(self, image: np.ndarray) -> list[tuple[int, int, int, int]]:
        """Disjoint (x0, y0, x1, y1) boxes holding every pixel that can end up in the mask.

        One box per red patch on the sampled rows (grown as the module docstring
        says), boxes that overlap merged: red clutter far from the pad no longer
        stretches one box over the ground between them (the field's frames had
        2.5× the ideal's red area to search). The mask is exact inside each box:
        a mask pixel is at least three pixels inside the box of the patch whose
        sampled row it comes from, and a box's edges meet no red the opening
        keeps (a run of red three rows tall holds a sampled row, so its own box
        would overlap and be merged). A blob crossing two boxes would make them
        overlap, so each blob lies whole in one.
        """
        h, w = image.shape[:2]
        # Every third row: a view with three times the row step, which OpenCV reads in place.
        cv2.cvtColor(image[:: self._row_step], cv2.COLOR_BGR2YCrCb, dst=self._rows_ycrcb)
        cv2.extractChannel(self._rows_ycrcb, 1, dst=self._rows_cr)
        cv2.threshold(
            self._rows_cr, self._cr_threshold, 255, cv2.THRESH_BINARY, dst=self._rows_mask
        )
        rows = self._rows_mask
        x, y, bw, bh = everything = cv2.boundingRect(rows)
        if bw == 0:
            return []
        # The patches, traced within their bounding box and a ring of zeros round it.
        cx0, cy0 = max(x - 1, 0), max(y - 1, 0)
        crop = rows[cy0 : y + bh + 1, cx0 : x + bw + 1]
        patches, _ = cv2.findContours(
            crop, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE, offset=(cx0, cy0)
        )
        if len(patches) == 1 or len(patches) > _MAX_REGIONS:  # > : speckle, one box (exact too)
            return [self._grown(everything, h, w)]
        return _disjoint([self._grown(cv2.boundingRect(p), h, w) for p in patches])

    def _grown(self, rect: tuple[int, int, int, int], h: int, w: int) -> tuple[int, int, int, int]:
        """A bounding rectangle on the sampled rows → the frame box its mask pixels lie in."""
        x, y, bw, bh = rect
        step, pad = self._row_step, self._pad_px
        x0, y0 = max(x - pad, 0), max(step * y - pad - (step - 1), 0)
        x1, y1 = min(x + bw + pad, w), min(step * (y + bh - 1) + 1 + pad + (step - 1), h)
        return x0, y0, x1, y1

    def _judge(self, contour: np.ndarray, shape: tuple[int, int]) -> _Blob:
        """Apply the rejection rules to one blob; on success, its pixel area and centroid."""
        c = self.config
        h, w = shape
        bx, by, bw, bh = cv2.boundingRect(contour)
        margin = c.border_margin_px
        if bx < margin or by < margin or bx + bw > w - margin or by + bh > h - margin:
            return _Blob(Verdict.AT_BORDER)
        if cv2.contourArea(contour) < 0.5 * c.min_area_px or len(contour) < 5:
            return _Blob(Verdict.TOO_SMALL)

        (ex, ey), (ew, eh), angle = cv2.fitEllipse(contour)
        if not (math.isfinite(ew) and math.isfinite(eh)) or ew * eh <= 0.0:
            return _Blob(Verdict.NOT_ELLIPTICAL)
        # A fit far larger than the blob means the contour is nowhere near an ellipse.
        if math.pi / 4.0 * ew * eh > 4.0 * (bw * bh):
            return _Blob(Verdict.NOT_ELLIPTICAL)
        a, b = ew / 2.0, eh / 2.0
        ca, sa = math.cos(math.radians(angle)), math.sin(math.radians(angle))
        half_x = math.hypot(a * ca, b * sa)
        half_y = math.hypot(a * sa, b * ca)
        rx0 = min(bx, math.floor(ex - half_x)) - 1
        ry0 = min(by, math.floor(ey - half_y)) - 1
        rx1 = max(bx + bw, math.ceil(ex + half_x)) + 2
        ry1 = max(by + bh, math.ceil(ey + half_y)) + 2

        blob = np.zeros((ry1 - ry0, rx1 - rx0), np.uint8)
        cv2.drawContours(blob, [contour], 0, 255, cv2.FILLED, offset=(-rx0, -ry0))
        moments = cv2.moments(blob, binaryImage=True)
        area = moments["m00"]
        if area < c.min_area_px:
            return _Blob(Verdict.TOO_SMALL, area)
        fitted = np.zeros(blob.shape, np.uint8)
        cv2.ellipse(fitted, ((ex - rx0, ey - ry0), (ew, eh), angle), 255, cv2.FILLED)
        inter = cv2.countNonZero(cv2.bitwise_and(blob, fitted))
        union = area + cv2.countNonZero(fitted) - inter  # m00 of a binary image is its count
        if inter < c.min_ellipse_iou * union:
            return _Blob(Verdict.NOT_ELLIPTICAL, area)
        centroid = (moments["m10"] / area + rx0, moments["m01"] / area + ry0)
        return _Blob(Verdict.FOUND, area, centroid, outline(contour))
