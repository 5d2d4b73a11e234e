"""Tiling: a net px mask of any size in overlapping tiles, detections merged across seams."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..config import Config
from ..types import Detections, TileWindow
from .decode import suppress

# The network was trained on rows 3 or 5 px wide (``learn.synth``: radius 1 or 2) at every
# spacing. A field brought down to the network's spacing (rows.scale, max rule) keeps rows of
# 1-2 px where its source rows were thin against their spacing (satellite_curved_dev img105,
# img118: 3 px rows 27-47 px apart, 1 px at 12 px spacing): such rows are widened by one
# pixel on each side before detection, to the training rows' width. The planner keeps the
# mask as it is.
MIN_ROW_WIDTH_PX = 2.5


def row_width_px(mask: np.ndarray) -> float | None:
    """The median width of a mask's rows (px): twice the rows' distance transform along its
    ridge, less one (a row of n pixels across has its centre n / 2 + 1/2 from the background)."""
    import cv2

    m = mask.astype(np.uint8)
    if not m.any():
        return None
    dt = cv2.distanceTransform(np.pad(m, 1), cv2.DIST_L2, 5)[1:-1, 1:-1]
    ridge = (dt >= cv2.dilate(dt, np.ones((3, 3), np.uint8)) - 1e-6) & (m > 0)
    return 2.0 * float(np.median(dt[ridge])) - 1.0


def widen_thin_rows(mask: np.ndarray) -> np.ndarray:
    """The detection input: ``mask``, its rows widened by a pixel on each side when they are
    narrower than MIN_ROW_WIDTH_PX."""
    import cv2

    width = row_width_px(mask)
    if width is None or width >= MIN_ROW_WIDTH_PX:
        return mask
    return cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)


def tile_windows(height: int, width: int, tile: int, overlap: int) -> list[TileWindow]:
    """Tiles of ``tile`` x ``tile`` px covering a height x width grid, neighbours overlapping
    by at least ``overlap`` px; a side no longer than ``tile`` is one tile of that length.
    Offsets are spread evenly, so every tile but a short side's has the full size."""
    if tile <= overlap:
        raise ValueError(f"tile ({tile}) must be larger than the overlap ({overlap})")

    def offsets(n: int) -> list[int]:
        if n <= tile:
            return [0]
        count = math.ceil((n - overlap) / (tile - overlap))
        return [round(i * (n - tile) / (count - 1)) for i in range(count)]

    return [
        TileWindow(c, r, min(tile, width), min(tile, height))
        for r in offsets(height)
        for c in offsets(width)
    ]


def merge_tile_detections(
    tiles: Sequence[tuple[Detections, TileWindow]], suppression_px: float
) -> Detections:
    """Detections of overlapping tiles -> one set in the whole grid's frame.

    Each tile's detections are in that tile's px (0 at its top-left corner); they are shifted
    by the tile's offset. A detection is kept only from the tile that covers its place best:
    the one where it lies deepest inside (largest distance to the tile's nearest edge), so the
    unreliable outer margin of a tile gives way to its neighbour's centre. Then greedy
    suppression (``detect.suppress``, d_c = ``suppression_px``) runs across the seams.
    """
    if not tiles:
        return Detections.empty()
    boxes = np.array([[t.col_off, t.row_off, t.col_off + t.width, t.row_off + t.height] for _, t in tiles], float)
    xy_all, conf_all = [], []
    for i, (det, t) in enumerate(tiles):
        if len(det) == 0:
            continue
        xy = np.asarray(det.xy, float) + [t.col_off, t.row_off]
        depth = np.minimum.reduce([
            xy[:, None, 0] - boxes[None, :, 0], boxes[None, :, 2] - xy[:, None, 0],
            xy[:, None, 1] - boxes[None, :, 1], boxes[None, :, 3] - xy[:, None, 1],
        ])
        own = depth[:, i]
        best = depth.max(axis=1)
        first_best = np.argmax(depth >= best[:, None], axis=1)
        keep = (own >= best) & (first_best == i)
        xy_all.append(xy[keep])
        conf_all.append(np.asarray(det.conf, float)[keep])
    if not xy_all:
        return Detections.empty()
    merged = Detections(np.concatenate(xy_all), np.concatenate(conf_all))
    return suppress(merged, suppression_px)


def detect_tiled(detector, mask: np.ndarray, config: Config, progress=None) -> Detections:
    """Detections on a net px mask of any size: overlapping tiles, merged across seams; thin
    rows are first widened to the training rows' width (``widen_thin_rows``)."""
    mask = widen_thin_rows(mask)
    tiles = tile_windows(mask.shape[0], mask.shape[1], config.tile_px, config.tile_overlap_px)
    found = []
    for i, t in enumerate(tiles):
        sub = mask[t.row_off : t.row_off + t.height, t.col_off : t.col_off + t.width]
        det = detector.detect(sub, config.conf_threshold, config.suppression_px) if sub.any() else Detections.empty()
        found.append((det, t))
        if progress:
            progress("detect", i + 1, len(tiles))
    return merge_tile_detections(found, config.suppression_px)
