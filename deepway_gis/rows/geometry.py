"""Sampling a mask of rows along points and chords: which side of a point the field lies on,
and how many rows a straight segment crosses. Frames: the mask's own pixel frame (x = column,
y = row, pixel centres at +0.5)."""

from __future__ import annotations

import cv2
import numpy as np

CS_STEP_PX = 0.5  # sampling step along a CS segment: finer than the thinnest row (2 px)
CS_MIN_GAP_PX = 1.5  # free gaps shorter than this along a segment stay inside one row: hand-drawn
# Samples held at once by count_crossings (about 50 bytes each in temporaries: 100 MB); it
# samples its segments in chunks, so S segments of L samples need O(min(S L, this)) memory.
CS_MAX_SAMPLES = 2_000_000
SIDE_REACH_SPACINGS = (0.5, 3.0)  # along the row, where occupancy is compared on both sides

def inward_sign(mask: np.ndarray, xy: np.ndarray, u: np.ndarray, spacing: float) -> np.ndarray:
    """(N,) +1 where the field lies ahead of each point along u (N, 2), else -1.

    mask: the rows (bool) or any map of them (e.g. a local row density), sampled on a grid
    0.5 to 3 spacings ahead (and behind) and 1.5 spacings either side."""
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    t = np.linspace(*SIDE_REACH_SPACINGS, 6) * spacing
    s = np.linspace(-1.5, 1.5, 7) * spacing
    off = t[:, None, None, None] * u[None, None] + s[None, :, None, None] * normal[None, None]
    ahead = sample_at(mask, xy[None, None] + off).sum(axis=(0, 1))
    behind = sample_at(mask, xy[None, None] - off).sum(axis=(0, 1))
    return np.where(ahead >= behind, 1.0, -1.0)


def sample_at(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Values of img at points (..., 2) of its pixel frame (x, y continuous px); outside the
    image reads 0 (False for a mask)."""
    h, w = img.shape
    col = np.floor(pts[..., 0]).astype(int)
    row = np.floor(pts[..., 1]).astype(int)
    ok = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.zeros(col.shape, img.dtype)
    out[ok] = img[row[ok], col[ok]]
    return out


def count_crossings(mask: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Number of distinct rows each segment a[i] -> b[i] passes through.

    mask (H, W) bool, True = row; a, b (S, 2) pixel coordinates of the mask. Segments are
    sampled every CS_STEP_PX or finer; a sample reads the pixel that contains it, outside the
    mask is free. A row is a run of occupied samples; runs separated by less than
    CS_MIN_GAP_PX of free samples are one row.
    """
    a = np.asarray(a, float).reshape(-1, 2)
    b = np.asarray(b, float).reshape(-1, 2)
    if len(a) == 0:
        return np.zeros(0, int)
    length = np.linalg.norm(b - a, axis=1)
    n = max(int(np.ceil(length.max() / CS_STEP_PX)) + 1, 2)
    chunk = max(1, CS_MAX_SAMPLES // n)  # segments sampled at once: memory bounded, same result
    if len(a) > chunk:
        return np.concatenate([_crossings(mask, a[s : s + chunk], b[s : s + chunk], length[s : s + chunk], n)
                               for s in range(0, len(a), chunk)])
    return _crossings(mask, a, b, length, n)


def _crossings(mask: np.ndarray, a: np.ndarray, b: np.ndarray, length: np.ndarray, n: int) -> np.ndarray:
    """``count_crossings`` of segments (S, 2) sampled at ``n`` points each."""
    t = np.linspace(0.0, 1.0, n)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    col = np.floor(pts[..., 0]).astype(int)
    row = np.floor(pts[..., 1]).astype(int)
    h, w = mask.shape
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    occ = np.zeros(col.shape, bool)
    occ[inside] = mask[row[inside], col[inside]]
    idx = np.arange(n)
    last_occ = np.maximum.accumulate(np.where(occ, idx, -1), axis=1)  # at or before each sample
    rising = occ[:, 1:] & ~occ[:, :-1]  # a run starts at sample i + 1
    gap_px = (idx[None, 1:] - last_occ[:, :-1] - 1) * (length / (n - 1))[:, None]
    new_row = rising & ((last_occ[:, :-1] < 0) | (gap_px >= CS_MIN_GAP_PX))
    return new_row.sum(axis=1) + occ[:, 0]


NEAREST_CHUNK = 1 << 21  # point-segment pairs per block of ``nearest_on_polyline``


def nearest_on_polyline(points: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each point (P, 2), the nearest point of the polyline ``poly`` (V, 2), same frame,
    and its arc length along ``poly`` from the first vertex: ((P, 2), (P,)). The first nearest
    segment wins a tie (as GEOS's project does)."""
    points = np.asarray(points, float).reshape(-1, 2)
    poly = np.asarray(poly, float).reshape(-1, 2)
    if len(poly) == 1 or len(points) == 0:
        return np.repeat(poly[:1], len(points), axis=0), np.zeros(len(points))
    ax, ay = poly[:-1, 0], poly[:-1, 1]
    bx, by = np.diff(poly[:, 0]), np.diff(poly[:, 1])
    seg_len2 = bx * bx + by * by
    inv = 1.0 / np.maximum(seg_len2, 1e-12)
    s0 = np.concatenate([[0.0], np.cumsum(np.sqrt(seg_len2))])[:-1]
    xy, at = np.empty((len(points), 2)), np.empty(len(points))
    step = max(1, NEAREST_CHUNK // len(ax))
    for i in range(0, len(points), step):
        dx = points[i : i + step, 0, None] - ax
        dy = points[i : i + step, 1, None] - ay
        t = (dx * bx + dy * by) * inv
        np.clip(t, 0.0, 1.0, out=t)
        dx -= t * bx
        dy -= t * by
        best = np.argmin(dx * dx + dy * dy, axis=1)
        tb = t[np.arange(len(best)), best]
        xy[i : i + step, 0] = ax[best] + tb * bx[best]
        xy[i : i + step, 1] = ay[best] + tb * by[best]
        at[i : i + step] = s0[best] + tb * np.sqrt(seg_len2[best])
    return xy, at


def nearest_on_polylines(points: np.ndarray, owner: np.ndarray, polys: list) -> np.ndarray:
    """``nearest_on_polyline(points[i], polys[owner[i]])[0]`` of every point (P, 2) at once:
    (P, 2). Each point is measured against its own polyline's segments only, all pairs in
    one pass (chunks of about NEAREST_CHUNK pairs); the same arithmetic, so the same points."""
    points = np.asarray(points, float).reshape(-1, 2)
    owner = np.asarray(owner, np.int64).reshape(-1)
    out = np.empty((len(points), 2))
    if not len(points):
        return out
    used = np.unique(owner)
    polys = {int(r): np.asarray(polys[r], float).reshape(-1, 2) for r in used}
    single = np.array([len(polys[int(r)]) == 1 for r in used])
    for r in used[single]:  # a one-vertex "line": its vertex
        out[owner == r] = polys[int(r)][0]
    multi = used[~single]
    if not len(multi):
        return out
    a = np.concatenate([polys[int(r)][:-1] for r in multi])
    d = np.concatenate([np.diff(polys[int(r)], axis=0) for r in multi])
    n_seg = np.array([len(polys[int(r)]) - 1 for r in multi])
    first = np.concatenate([[0], np.cumsum(n_seg)[:-1]])
    slot = np.full(int(used.max()) + 1, -1)
    slot[multi] = np.arange(len(multi))
    pts = np.flatnonzero(slot[owner] >= 0)
    seg_len2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    inv = 1.0 / np.maximum(seg_len2, 1e-12)
    per = n_seg[slot[owner[pts]]]  # segments each point is measured against
    bounds = np.concatenate([[0], np.cumsum(per)])
    i0 = 0
    while i0 < len(pts):
        i1 = max(i0 + 1, int(np.searchsorted(bounds, bounds[i0] + NEAREST_CHUNK, side="right")) - 1)
        i1 = min(i1, len(pts))
        chunk, cnt = pts[i0:i1], per[i0:i1]
        pt = np.repeat(np.arange(len(chunk)), cnt)
        start = np.repeat(bounds[i0:i1] - bounds[i0], cnt)
        seg = np.repeat(first[slot[owner[chunk]]], cnt) + (np.arange(len(pt)) - start)
        ax, ay, bx, by = a[seg, 0], a[seg, 1], d[seg, 0], d[seg, 1]
        dx = points[chunk[pt], 0] - ax
        dy = points[chunk[pt], 1] - ay
        t = (dx * bx + dy * by) * inv[seg]
        np.clip(t, 0.0, 1.0, out=t)
        dx -= t * bx
        dy -= t * by
        d2 = dx * dx + dy * dy
        lo = bounds[i0:i1] - bounds[i0]
        is_min = d2 == np.minimum.reduceat(d2, lo)[pt]
        best = np.flatnonzero(is_min)[np.unique(pt[is_min], return_index=True)[1]]  # first minimum
        out[chunk, 0] = ax[best] + t[best] * bx[best]
        out[chunk, 1] = ay[best] + t[best] * by[best]
        i0 = i1
    return out


def oriented_between(line, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The polyline (K, 2) from the lane end p to q: reversed when its ends lie the other way
    round, and cut where p and q project onto it (a waypoint can lie inside the corridor's
    traced ends, up to a spacing along the lane). The row map's lane lines (``rowmap._to_ends``
    prolongs them to p and q) and the vehicle planner's search along a corridor use it."""
    line = np.asarray(line, float).reshape(-1, 2)
    if np.hypot(*(line[-1] - p)) + np.hypot(*(line[0] - q)) < np.hypot(*(line[0] - p)) + np.hypot(*(line[-1] - q)):
        line = line[::-1].copy()
    if len(line) < 2:
        return line
    a, b = (float(v) for v in nearest_on_polyline(np.stack([p, q]), line)[1])
    if b - a < 1e-6:
        return line
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    keep = np.concatenate([[a], s[(s > a) & (s < b)], [b]])
    return np.stack([np.interp(keep, s, line[:, 0]), np.interp(keep, s, line[:, 1])], axis=1)


def _line_kernel(c: int, angle: float) -> np.ndarray:
    """A (2c + 1, 2c + 1) structuring element: a line through its centre at ``angle``."""
    kernel = np.zeros((2 * c + 1, 2 * c + 1), np.uint8)
    d = c * np.array([np.cos(angle), np.sin(angle)])
    cv2.line(kernel, (int(round(c - d[0])), int(round(c - d[1]))), (int(round(c + d[0])), int(round(c + d[1]))), 1, 1)
    return kernel


def close_gaps(mask: np.ndarray, angle: float, spacing: float) -> np.ndarray:
    """Rows with their holes closed along the row direction (a line structuring element
    0.8 row spacings long), so a hole in a row does not join two lanes."""
    length = max(3, int(round(0.8 * spacing)) | 1)
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, _line_kernel(length // 2, angle)).astype(bool)


N_ORIENTATIONS = 8  # orientations of ``close_along``, 22.5 degrees apart: over a gap of 0.6 spacings the
# element strays at most 0.06 spacings from the row's axis


def _along(mask: np.ndarray, angles: np.ndarray, length: int, base: float, op: int) -> np.ndarray:
    """``op`` (a closing or an opening) with a line ``length`` px long per orientation (``base``
    + k pi / N_ORIENTATIONS), each kept where the local direction ``angles`` is nearest to it.
    Only the pixels it can change are looked at (a closing fills within length / 2 of the
    mask, an opening empties mask pixels): each orientation on the box of its own such pixels,
    with the margin its element needs (the result there is the whole image's)."""
    c = length // 2
    src = mask.astype(np.uint8)
    where = mask if op == cv2.MORPH_OPEN else cv2.dilate(src, np.ones((2 * c + 1, 2 * c + 1), np.uint8)) > 0
    out = np.zeros(mask.shape, bool)
    ys, xs = np.nonzero(where)
    if not len(ys):
        return out
    bins = np.rint((angles[ys, xs] - base) / (np.pi / N_ORIENTATIONS)).astype(int) % N_ORIENTATIONS
    h, w = mask.shape
    for k in np.unique(bins):
        at = bins == k
        yk, xk = ys[at], xs[at]
        y0, y1 = max(int(yk.min()) - 2 * c, 0), min(int(yk.max()) + 2 * c + 1, h)
        x0, x1 = max(int(xk.min()) - 2 * c, 0), min(int(xk.max()) + 2 * c + 1, w)
        done = cv2.morphologyEx(src[y0:y1, x0:x1], op, _line_kernel(c, base + k * np.pi / N_ORIENTATIONS),
                                borderType=cv2.BORDER_CONSTANT, borderValue=0)
        hit = done[yk - y0, xk - x0] > 0
        out[yk[hit], xk[hit]] = True
    return out


def close_along(mask: np.ndarray, angles: np.ndarray, length: int, base: float = 0.0) -> np.ndarray:
    """``mask`` with holes shorter than ``length`` px closed along the local row direction
    (``angles``, (H, W) radians modulo pi): a closing with a line element per orientation
    (``base`` + k pi / N_ORIENTATIONS), each kept where the local direction is nearest to it,
    so that where rows bend a row is not joined to its neighbour across the lane (one line
    along the field's mean direction does that on a curved field)."""
    mask = np.asarray(mask, bool)
    if length < 3:
        return mask.copy()
    return mask | _along(mask, angles, length, base, cv2.MORPH_CLOSE)


def open_along(mask: np.ndarray, angles: np.ndarray, length: int, base: float = 0.0) -> np.ndarray:
    """The pixels of ``mask`` on a line ``length`` px long along the local row direction that
    lies in the mask (an opening, oriented as ``close_along``): where two rows touch across
    their lane for less than ``length``, the touching pixels are not kept."""
    mask = np.asarray(mask, bool)
    if length < 3:
        return mask.copy()
    return mask & _along(mask, angles, length, base, cv2.MORPH_OPEN)


def field_region(rows: np.ndarray, spacing: float) -> np.ndarray:
    """The field: the rows closed with a disc two row spacings wide, which fills the lanes and
    shuts their ends along the line of the row tips. Computed at half resolution (the
    closing's cost grows with area times disc size; half a pixel at the tips is of no
    consequence). A half-resolution pixel is a row where any of its 2 x 2 pixels is (a
    maximum: an area average rounded to 0/1 lost rows 1 px wide wherever the image's odd
    size or the rows' phase left them a quarter or less of a pixel, and each row became a
    block of its own; a QA review)."""
    h, w = rows.shape
    even = np.zeros((h + h % 2, w + w % 2), np.uint8)
    even[:h, :w] = rows
    small = even.reshape(even.shape[0] // 2, 2, even.shape[1] // 2, 2).max(axis=(1, 3)) > 0
    size = int(spacing) | 1
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    pad = size
    padded = cv2.copyMakeBorder(small.astype(np.uint8), pad, pad, pad, pad, cv2.BORDER_CONSTANT, 0)
    closed = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, disk)[pad:-pad, pad:-pad]
    return closed.astype(bool).repeat(2, axis=0).repeat(2, axis=1)[:h, :w] | rows
