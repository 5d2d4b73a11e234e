"""How wide a lane is, for the reason given when the clearance closes it: its typical free
width, and the width of its narrowest passage (the largest clearance at which a path joins
its two ends inside its corridor), measured on the source raster's row pixels."""

from __future__ import annotations

import math

import numpy as np

from .smooth import SourceRows

MAX_WINDOW_PX = 16_000_000  # src px: a lane's window larger than this is not measured
UPSAMPLE = 2  # sub-px per src px side the widths are measured on (when the window allows)
STEPS = 12  # bisection steps of the narrowest passage at most (to 1/4096 of the widest clearance)
TOLERANCE_PX = 0.01  # src px: the bisection stops when the narrowest passage is known to this


def lane_widths(rows: SourceRows, line: np.ndarray, spacing: float, below: float | None = None,
                cache: dict | None = None):
    """(typical, narrowest, where): the free width (net px) of the lane along ``line`` (K >= 2, 2) net px,
    its corridor's centre line from end to end, between rows ``spacing`` net px apart:
    - typical: the median, over points every 1/4 spacing along its inside (10-90 % of its
      length), of twice the largest distance to a row pixel's square within 1/5 spacing;
    - narrowest: twice the largest clearance at which a path of free px joins its two ends
      inside its corridor (the px within half a spacing of the line); 0 when none does;
    - where: the point (x, y) net px of that narrowest passage, None when not found.
    below: the width (net px) the narrowest passage is sought under (the lane is known closed
    at it): a lane typically narrower is not searched (narrowest = typical), and one whose
    passage is wider is told as ``below`` (to a few hundredths of a px).
    Distances are to the source rows' pixel squares and the ``extra`` pixels (the gaps
    bridged, nodata). None when the lane's window holds over MAX_WINDOW_PX src px. cache: a
    dict kept across the lanes of one field (their distance maps)."""
    import cv2

    line = np.asarray(line, float).reshape(-1, 2)
    at = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    if len(line) < 2 or at[-1] <= 0 or not spacing > 0:
        return None
    r = float(rows.ratio)
    margin = spacing + 2.0
    h, w = rows.src.shape
    x0, y0 = (max(0, int((line.min(axis=0)[i] - margin) * r)) for i in (0, 1))
    x1, y1 = (min(n, int(math.ceil((line.max(axis=0)[i] + margin) * r))) for i, n in ((0, w), (1, h)))
    if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) > MAX_WINDOW_PX:
        return None
    f = UPSAMPLE if (x1 - x0) * (y1 - y0) * UPSAMPLE**2 <= MAX_WINDOW_PX else 1
    whole = None if cache is None else cache.get(f)
    if whole is None and cache is not None and f == UPSAMPLE and h * w * f * f <= MAX_WINDOW_PX:
        # the field's closed lanes share one distance map (one per lane cost 0.1 s on satellite img92)
        whole = cache[f] = _distances(rows, 0, 0, w, h, f)
    if whole is not None:
        dist = whole[y0 * f:y1 * f, x0 * f:x1 * f]
    else:
        dist = _distances(rows, x0, y0, x1, y1, f)
    r *= f  # sub-px per net px
    local = (line * r - (x0 * f, y0 * f)).astype(np.float32)

    def largest_near(p: np.ndarray, k: int) -> tuple[float, tuple[int, int]]:
        cx, cy = int(p[0]), int(p[1])
        ya, xa = max(0, cy - k), max(0, cx - k)
        patch = dist[ya:cy + k + 1, xa:cx + k + 1]
        if not patch.size:
            return 0.0, (cy, cx)
        i = int(np.argmax(patch))
        return float(patch.flat[i]), (ya + i // patch.shape[1], xa + i % patch.shape[1])

    k = max(1, int(round(0.2 * spacing * r)))
    u = np.linspace(0.1 * at[-1], 0.9 * at[-1], max(2, int(0.8 * at[-1] / (0.25 * spacing)) + 1))
    inside = np.column_stack([np.interp(u, at, local[:, 0]), np.interp(u, at, local[:, 1])]).astype(int)
    inside = inside[(inside[:, 0] >= 0) & (inside[:, 1] >= 0) & (inside[:, 0] < dist.shape[1])
                    & (inside[:, 1] < dist.shape[0])]
    if not len(inside):
        return None
    near = cv2.dilate(dist, np.ones((2 * k + 1, 2 * k + 1), np.uint8))  # the largest within k (a square)
    typical = float(np.median(near[inside[:, 1], inside[:, 0]]))

    corridor = np.zeros(dist.shape, np.uint8)
    cv2.polylines(corridor, [np.round(local).astype(np.int32)], False, 1, max(1, int(round(spacing * r))))
    # across a gap drawn along the grid, n px wide, the best sub-px centre lies half a sub-px
    # off its middle, so twice its distance reads 1 / f px short: the typical width (a lane's
    # run between its rows) gets that sub-px back; the narrowest does not: at a pinch between
    # two corners the distance is right, and adding it made a 0.58 m pinch read 0.70 m (a
    # narrowest width told is never more than the lane's)
    (da, a), (db, b) = largest_near(local[0], k), largest_near(local[-1], k)
    typical_px = (2.0 * typical + 1.0 / f) * f / r

    def parts(c: float) -> np.ndarray:
        return cv2.connectedComponents(((dist >= c) & (corridor > 0)).astype(np.uint8), connectivity=8)[1]

    if below is not None and typical_px < below:
        return typical_px, typical_px, None
    lo, hi = 0.0, min(da, db)  # clearances (src px) at which the ends join / may not
    if below is not None:
        hi = min(hi, 0.5 * below * r / f + 1.0 / f)
    if hi <= 0 or corridor[a] == 0 or corridor[b] == 0:
        return typical_px, 0.0, None
    free = parts(0.0)
    if free[a] != free[b]:
        return typical_px, 0.0, None
    labels = parts(hi)
    if labels[a] == labels[b]:
        return typical_px, 2.0 * hi * f / r, None
    for _ in range(STEPS):
        if hi - lo < TOLERANCE_PX:
            break
        c = 0.5 * (lo + hi)
        at_c = parts(c)
        if at_c[a] == at_c[b]:
            lo = c
        else:
            hi, labels = c, at_c
    # where: of the px that join the two ends' parts below ``hi``, the one next to the first
    # end's part nearest the second's
    side_a = cv2.dilate((labels == labels[a]).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    joining = side_a & (dist >= lo) & (dist < hi) & (corridor > 0)
    where = None
    if joining.any():
        to_b = cv2.distanceTransform((labels != labels[b]).astype(np.uint8), cv2.DIST_L2, 5)
        ys, xs = np.nonzero(joining)
        i = int(np.argmin(to_b[ys, xs]))
        where = ((xs[i] + 0.5 + x0 * f) / r, (ys[i] + 0.5 + y0 * f) / r)
    return typical_px, 2.0 * lo * f / r, where


def _distances(rows: SourceRows, x0: int, y0: int, x1: int, y1: int, f: int) -> np.ndarray:
    """The distance (src px) from each free sub-px of the src px window [x0, x1) x [y0, y1),
    on sub-px of 1/f src px, to the nearest row pixel's square (and the ``extra`` pixels'); -1
    on them. (A passage an even number of px wide has its centre line between px centres:
    measured at px centres it was 1 px narrower.)"""
    import cv2

    r = float(rows.ratio)
    occupied = rows.src[y0:y1, x0:x1].copy()
    if rows.extra.any():
        ys = np.minimum(((np.arange(y0, y1) + 0.5) / r).astype(int), rows.extra.shape[0] - 1)
        xs = np.minimum(((np.arange(x0, x1) + 0.5) / r).astype(int), rows.extra.shape[1] - 1)
        occupied |= rows.extra[np.ix_(ys, xs)]
    occupied = np.repeat(np.repeat(occupied, f, axis=0), f, axis=1)
    # from each free sub-px's centre to the nearest row sub-px's centre (exact), less half a
    # sub-px: to the row px's square edge (exact across a row drawn along the grid; up to 0.21
    # sub-px more than it towards a corner)
    dist = (cv2.distanceTransform((~occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) - 0.5) / f
    dist[occupied] = -1.0
    return dist
