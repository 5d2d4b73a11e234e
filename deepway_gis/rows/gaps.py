"""Gaps in rows are not row ends: bridge short gaps along the rows before detection (issue 15).

Missing plants leave gaps of 1-4 m in a row; the network reads each gap's two sides as row
ends and the ordering splits the lane there. ``bridge_gaps`` closes every gap shorter than
``max_gap_px`` along the local row direction (a morphological closing with a line as long as
the gap, oriented along the rows around each pixel), so detection and ordering see whole
rows. It only adds occupied pixels: a path planned on the bridged mask never enters a real
row pixel (nor a bridged one, so it never cuts through a gap between two lanes). Longer gaps
(cross-row passages, headlands between blocks) stay as they are: real row ends.

Frames: everything in the px of the mask given (net px in the pipeline).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

# The local row direction is quantised into this many angles (the closing line of each is
# within 180 / 2N = 7.5 deg of the rows: over a 4 m gap that strays 0.5 m across, inside the
# lane of a 1.5 m vineyard); smoothed over this many row spacings (scale.CURVE_SIGMA_SPACINGS)
ANGLES = 12
DIRECTION_SIGMA_SPACINGS = 1.5


def line_kernel(length: float, angle: float) -> np.ndarray:
    """uint8 structuring element: a 1 px line of ``length`` px centred on the kernel, at
    ``angle`` (radians from +x towards +y)."""
    r = max(1, math.ceil(length / 2))
    k = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
    dx, dy = 0.5 * length * math.cos(angle), 0.5 * length * math.sin(angle)
    cv2.line(k, (round(r - dx), round(r - dy)), (round(r + dx), round(r + dy)), 1, 1, cv2.LINE_8)
    return k


def row_direction(mask: np.ndarray, spacing_px: float) -> np.ndarray:
    """(H, W) float: the rows' direction around each pixel, radians in [0, pi), from the
    mask's structure tensor smoothed over DIRECTION_SIGMA_SPACINGS row spacings (computed on
    blocks of a third of the smoothing, then expanded)."""
    h, w = mask.shape
    f = mask.astype(np.float32)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1)
    sigma = DIRECTION_SIGMA_SPACINGS * spacing_px
    block = max(1, int(sigma / 3))
    sw, sh = max(1, w // block), max(1, h // block)
    jxx, jyy, jxy = (cv2.GaussianBlur(cv2.resize(g, (sw, sh), interpolation=cv2.INTER_AREA), (0, 0), sigma / block)
                     for g in (gx * gx, gy * gy, gx * gy))
    normal = 0.5 * np.arctan2(2 * jxy, jxx - jyy)
    along = (normal + math.pi / 2) % math.pi
    # doubled-angle vectors resize without the wrap-around at 0 / pi
    c = cv2.resize(np.cos(2 * along).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    s = cv2.resize(np.sin(2 * along).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    return (0.5 * np.arctan2(s, c)) % math.pi


def bridge_gaps(mask: np.ndarray, max_gap_px: float, spacing_px: float) -> np.ndarray:
    """The mask with every gap along a row shorter than ``max_gap_px`` filled (bool, same
    shape; a superset of ``mask``). spacing_px: the row spacing (for the local direction).

    For each of ANGLES directions present in the field, the mask is closed with a line of
    max_gap_px + 2 px at that angle; a pixel takes the closing of its own local direction."""
    occ = np.asarray(mask, bool)
    if max_gap_px <= 0 or not occ.any():
        return occ.copy()
    # no gap is longer than the mask's diagonal: a longer line kernel bridges nothing more, and
    # its size (and OpenCV's buffers) grew with the option (--max-gap 40000: 27 GB, exit 3)
    max_gap_px = min(float(max_gap_px), math.hypot(*occ.shape))
    direction = row_direction(occ, spacing_px)
    bins = np.round(direction / (math.pi / ANGLES)).astype(np.int64) % ANGLES
    # only where a bridge can be: free pixels within half a gap of a row
    reach = cv2.dilate(occ.view(np.uint8), np.ones((3, 3), np.uint8), iterations=max(1, math.ceil(max_gap_px / 2)))
    candidate = (reach > 0) & ~occ
    out = occ.copy()
    src = occ.view(np.uint8)
    for b in np.unique(bins[candidate]):
        kernel = line_kernel(max_gap_px + 2, b * math.pi / ANGLES)
        closed = cv2.morphologyEx(src, cv2.MORPH_CLOSE, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        sel = candidate & (bins == b)
        out[sel] |= closed[sel] > 0
    return out
