"""Lanes of any shape from the mask's free space (issue 16): corridors, their ends, a route.

Frames: every point array here is in the pixel frame of the mask (``net px`` when called by
the pipeline): x = column, y = row, continuous, the centre of pixel index i at i + 0.5.
``mask`` is (H, W) bool, True = crop row.

A lane is the free corridor between two neighbouring rows. Nothing here assumes a global row
direction, so straight, curved, S-shaped, L-shaped rows, fans and several blocks are alike:

1. Rows: the connected components of the mask (8-connected), with holes in a row closed
   along the local row direction first (so a gap in a row does not cut a lane in two), and
   specks too small to be a row dropped.
2. Centre lines: the feature transform of the free space (OpenCV's distance transform with
   the nearest row pixel of every free pixel) splits it into the zones of the rows, a
   Voronoi diagram of the rows. The border between the zones of rows i and j is the centre
   line between them where the nearest points on the two rows lie on opposite sides
   (the vectors to them point apart, cosine below ``CorridorConfig.opposite_cos``). Beyond
   the row tips both nearest points lie behind and the border is no longer a centre line:
   that is where the corridor opens into the headland, its two ends.
3. Each border piece (8-connected pixels of one pair of rows) is ordered along its length
   by two breadth-first searches (the farthest pixel from any pixel is an end; hops from it
   give the order; compiled with numba) and averaged into a polyline every few pixels.
   Pieces shorter than ``min_length_spacings`` and borders far wider than their neighbours
   (the track between two blocks facing each other) are not lanes.
4. Blocks: corridors sharing a row are neighbours; the connected groups are blocks.

``match_detections`` gives every corridor end the nearest detection within a radius (or one
from the geometry, flagged ``inferred``) and counts the detections that match no end.
``route`` orders the corridors for the least headland travel (see its docstring).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit


@dataclass(frozen=True)
class CorridorConfig:
    """Tunables of the corridor stage, with where each default comes from. Lengths in row
    spacings are relative to the field's typical spacing (free width + row width, measured
    from the mask)."""

    # Nearest points on the two rows must lie on opposite sides of a centre-line pixel: the
    # cosine of the angle between the vectors to them below this (-0.7: 134 degrees). Beyond
    # a row tip staggered by d from its neighbour's, the cosine is -h / sqrt(d^2 + h^2) (h the
    # half width): the corridor ends about one half width past the shorter row's tip.
    opposite_cos: float = -0.7
    # Holes in a row shorter than this are closed along the local row direction; measured on
    # satellite_curved_dev: hand-drawn rows have gaps of 2-6 px at spacings of 10-20 px.
    gap_close_spacings: float = 0.6
    # Components smaller than this (px, as a share of spacing x row width x 2) are specks, not rows.
    min_row_area_spacings: float = 2.0
    # Pieces of centre line shorter than this are junction artefacts, not lanes: two spacings
    # (the shortest real lanes on satellite_curved_dev, img104's, are longer than 3).
    min_length_spacings: float = 2.0
    # A corridor more than this many times wider than the widest neighbour sharing one of its
    # rows is the track between two blocks, not a lane; a fan's neighbours differ by < 10 %.
    max_width_ratio: float = 1.6
    # Centre-line pixels farther than this from both rows (in typical half widths) are open
    # headland, whatever the angle test says.
    max_half_width_ratio: float = 3.0
    # Breaks in a centre line up to this many typical half widths are bridged.
    bridge_half_widths: float = 0.5
    # Polyline vertices every this many px along a centre line (a spacing holds 2-4 of them).
    vertex_step_px: float = 4.0
    # A detection matches a corridor end within this many local spacings (neighbouring ends
    # are one spacing apart, so half of it keeps them apart).
    match_radius_spacings: float = 0.5
    # 2-opt passes of the route: each applies the best improving reversal; a serpentine of
    # n lanes from a greedy tour needs far fewer than n.
    max_route_passes: int = 1000


DEFAULT_CORRIDORS = CorridorConfig()


@dataclass(frozen=True)
class Corridor:
    """One lane: the free corridor between two neighbouring rows.

    xy: (K, 2) float, net px, the centre line from end_a to end_b. width_px: free width
    between the rows (twice the median distance from the centre line to the nearest row
    pixel). row_left / row_right: labels of the rows (``Corridors.rows``) on the left and
    the right when driving from end_a to end_b (as seen on the image, y down). block: the
    group of corridors joined through shared rows.
    """

    id: int
    xy: np.ndarray
    width_px: float
    end_a: np.ndarray
    end_b: np.ndarray
    row_left: int
    row_right: int
    block: int

    @property
    def length_px(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1)))


@dataclass(frozen=True)
class Corridors:
    """The corridors of one mask and the rows they lie between.

    rows: (H, W) int32, the row label of each pixel (0 = free). spacing_px: the field's
    typical row spacing (free width + row width). row_width_px: the rows' typical width.
    """

    corridors: list[Corridor]
    rows: np.ndarray
    spacing_px: float
    row_width_px: float

    def __len__(self) -> int:
        return len(self.corridors)

    def ends(self) -> np.ndarray:
        """(2 L, 2) net px: end_a of corridor k at 2 k, end_b at 2 k + 1."""
        if not self.corridors:
            return np.zeros((0, 2))
        return np.array([e for c in self.corridors for e in (c.end_a, c.end_b)], float)


# --------------------------------------------------------------------------------- rows


def _row_width(rows: np.ndarray) -> float:
    """Typical row width: a strip of width w has a mean inner distance to its border of w / 4
    (OpenCV's distance counts a pixel on the border as 1, hence the half pixel)."""
    if not rows.any():
        return 1.0
    inner = cv2.distanceTransform(rows.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5)
    return max(1.0, 4.0 * (float(inner[rows].mean()) - 0.5))


def _directions(rows: np.ndarray, sigma: float) -> np.ndarray:
    """Local row direction (H, W) in radians modulo pi: the structure tensor of the rows
    smoothed by a Gaussian of ``sigma`` px (normal to the dominant gradient)."""
    img = cv2.GaussianBlur(rows.astype(np.float32), (0, 0), 1.0)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    jxx, jxy, jyy = (cv2.GaussianBlur(a, (0, 0), sigma) for a in (gx * gx, gx * gy, gy * gy))
    return np.mod(0.5 * np.arctan2(2 * jxy, jxx - jyy) + np.pi / 2, np.pi)


N_ORIENTATIONS = 12  # orientations of the line closing: 15 degrees apart, finer than any bend over a gap


def _close_along(rows: np.ndarray, length: int, sigma: float) -> np.ndarray:
    """Rows with holes shorter than ``length`` px closed along the local row direction: a
    closing with a line element per orientation, each kept where the local direction is
    nearest to it (so a row is never joined to its neighbour across the lane)."""
    if length < 3:
        return rows
    angle = _directions(rows, sigma)
    bins = np.rint(angle / (np.pi / N_ORIENTATIONS)).astype(int) % N_ORIENTATIONS
    src = rows.astype(np.uint8)
    out = rows.copy()
    c = length // 2
    for k in range(N_ORIENTATIONS):
        t = k * np.pi / N_ORIENTATIONS
        kernel = np.zeros((2 * c + 1, 2 * c + 1), np.uint8)
        d = c * np.array([np.cos(t), np.sin(t)])
        cv2.line(kernel, (int(round(c - d[0])), int(round(c - d[1]))), (int(round(c + d[0])), int(round(c + d[1]))), 1, 1)
        closed = cv2.morphologyEx(src, cv2.MORPH_CLOSE, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        out |= (closed > 0) & (bins == k)
    return out


# --------------------------------------------------------------------- centre-line tracing


@njit(cache=True)
def _trace(ids, reach):  # pragma: no cover - compiled
    """Pieces of pixels sharing an id (> 0), pixels up to ``reach`` px apart (Chebyshev)
    being neighbours, and each pixel's hop count from one end of its piece (breadth-first
    twice: the pixel farthest from a seed is an end; a hop spans up to ``reach`` px).

    Returns (piece (H, W) int32, 0 = none; hops (H, W) int32)."""
    h, w = ids.shape
    piece = np.zeros((h, w), np.int32)
    hops = np.full((h, w), -1, np.int32)
    queue = np.empty(h * w, np.int64)
    mark = np.zeros((h, w), np.int32)  # BFS generation that last visited a pixel
    gen = 0
    n_piece = 0
    for sy in range(h):
        for sx in range(w):
            if ids[sy, sx] == 0 or piece[sy, sx] != 0:
                continue
            n_piece += 1
            target = ids[sy, sx]
            start = sy * w + sx
            for rnd in range(2):
                gen += 1
                head, tail = 0, 1
                queue[0] = start
                mark[start // w, start % w] = gen
                if rnd == 1:
                    hops[start // w, start % w] = 0
                last = start
                while head < tail:
                    cur = queue[head]
                    head += 1
                    last = cur
                    cy, cx = cur // w, cur % w
                    if rnd == 0:
                        piece[cy, cx] = n_piece
                    for dy in range(-reach, reach + 1):
                        for dx in range(-reach, reach + 1):
                            ny, nx = cy + dy, cx + dx
                            if ny < 0 or ny >= h or nx < 0 or nx >= w:
                                continue
                            if ids[ny, nx] != target or mark[ny, nx] == gen:
                                continue
                            mark[ny, nx] = gen
                            if rnd == 1:
                                hops[ny, nx] = hops[cy, cx] + 1
                            queue[tail] = ny * w + nx
                            tail += 1
                start = last
    return piece, hops


def _medial(rows_lab: np.ndarray, opposite_cos: float):
    """Centre-line pixels between pairs of rows.

    Returns (flat pixel index (P,), pair key (P,) int64 = i * (n + 1) + j with row labels
    i < j, half width (P,) float px: distance to the nearest row pixel)."""
    h, w = rows_lab.shape
    free = rows_lab == 0
    _, lab = cv2.distanceTransformWithLabels(
        free.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL
    )
    row_pix = np.flatnonzero(~free.ravel())  # OpenCV numbers the zero pixels in raster order
    near = row_pix[np.maximum(lab.ravel(), 1) - 1]
    near_lab = rows_lab.ravel()[near].reshape(h, w)
    yy, xx = np.divmod(np.arange(h * w), w)
    vx = (near % w - xx).reshape(h, w).astype(np.float32)
    vy = (near // w - yy).reshape(h, w).astype(np.float32)
    norm = np.hypot(vx, vy)
    n = int(rows_lab.max()) + 1
    idx, keys, half = [], [], []
    for (sy, sx) in ((0, 1), (1, 0)):
        p = (slice(0, h - sy), slice(0, w - sx))
        q = (slice(sy, h), slice(sx, w))
        lp, lq = near_lab[p], near_lab[q]
        ok = free[p] & free[q] & (lp != lq)
        dot = vx[p] * vx[q] + vy[p] * vy[q]
        ok &= dot < opposite_cos * norm[p] * norm[q]
        ry, rx = np.nonzero(ok)
        key = np.minimum(lp[ok], lq[ok]).astype(np.int64) * n + np.maximum(lp[ok], lq[ok])
        for oy, ox in ((0, 0), (sy, sx)):
            idx.append((ry + oy) * w + rx + ox)
            keys.append(key)
            half.append(norm[ry + oy, rx + ox])
    return np.concatenate(idx), np.concatenate(keys), np.concatenate(half)


def find_corridors(mask: np.ndarray, config: CorridorConfig = DEFAULT_CORRIDORS) -> Corridors:
    """The corridors (lanes) between neighbouring rows of a mask, in the mask's pixel frame.

    mask (H, W) bool, True = row. Never raises: a mask without two rows side by side has no
    corridors.
    """
    mask = np.asarray(mask, bool)
    h, w = mask.shape
    empty = Corridors([], np.zeros((h, w), np.int32), 0.0, 0.0)
    if mask.sum() < 4 or mask.all():
        return empty
    row_width = _row_width(mask)
    # A first look at the free width (before closing, with a provisional spacing) sets the
    # scale of everything else: the median half width of the centre lines.
    n0, lab0 = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    _, _, half0 = _medial(lab0, config.opposite_cos)
    if len(half0) == 0:
        return empty
    spacing = 2.0 * float(np.median(half0)) + row_width
    rows = _close_along(mask, int(round(config.gap_close_spacings * spacing)) | 1, spacing)
    n_rows, rows_lab, stats, _ = cv2.connectedComponentsWithStats(rows.astype(np.uint8), connectivity=8)
    small = stats[:, cv2.CC_STAT_AREA] < config.min_row_area_spacings * spacing * row_width
    small[0] = False
    if small.any():
        keep = np.concatenate([[0], np.cumsum(~small[1:])]) * ~small
        rows_lab = keep[rows_lab].astype(np.int32)
    idx, keys, half = _medial(rows_lab, config.opposite_cos)
    if len(idx) == 0:
        return Corridors([], rows_lab, spacing, row_width)
    h0 = float(np.median(half))
    spacing = 2.0 * h0 + row_width
    near = half <= config.max_half_width_ratio * h0
    idx, keys, half = idx[near], keys[near], half[near]
    ukeys, pair = np.unique(keys, return_inverse=True)
    ids = np.zeros(h * w, np.int32)
    ids[idx] = pair + 1
    halfimg = np.zeros(h * w, np.float32)
    halfimg[idx] = half
    ids = ids.reshape(h, w)
    # breaks of a few px in a centre line (ragged rows make the angle test flicker) are
    # bridged: pixels of one pair of rows this close are neighbours
    reach = max(1, int(round(config.bridge_half_widths * h0)))
    piece, hops = _trace(ids, reach)
    step = max(1, int(round(config.vertex_step_px / reach)))  # hops per polyline vertex
    corridors = _polylines(piece.ravel(), hops.ravel(), ids.ravel(), halfimg, ukeys, int(rows_lab.max()) + 1, w, spacing, step, config)
    corridors = _drop_tracks(corridors, config)
    corridors = _orient_rows(corridors, rows_lab)
    return Corridors(_blocks(corridors), rows_lab, spacing, row_width)


def _polylines(piece, hops, ids, halfimg, ukeys, n_lab, w, spacing, step, config) -> list[Corridor]:
    """One provisional Corridor per long enough piece (rows in pair order, block 0)."""
    sel = np.flatnonzero(piece)
    if len(sel) == 0:
        return []
    pc, hp = piece[sel], hops[sel]
    # vertices: the mean of the pixels in each bin of hops, per piece
    n_piece = int(pc.max())
    max_hops = np.zeros(n_piece + 1, np.int64)
    np.maximum.at(max_hops, pc, hp)
    n_bins = (max_hops // step).astype(np.int64) + 1
    offset = np.concatenate([[0], np.cumsum(n_bins[1:])])  # bins of piece p start at offset[p - 1]
    b = offset[pc - 1] + (hp // step).astype(np.int64)
    total = int(offset[-1])
    cnt = np.bincount(b, minlength=total).astype(float)
    x = np.bincount(b, weights=sel % w + 0.5, minlength=total)
    y = np.bincount(b, weights=sel // w + 0.5, minlength=total)
    out = []
    for p in range(1, n_piece + 1):
        lo, hi = offset[p - 1], offset[p]
        c = cnt[lo:hi]
        ok = c > 0
        xy = np.stack([x[lo:hi][ok] / c[ok], y[lo:hi][ok] / c[ok]], axis=1)
        if len(xy) < 2:
            continue
        length = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
        if length < config.min_length_spacings * spacing:
            continue
        member = sel[pc == p]
        key = int(ukeys[ids[member[0]] - 1])
        half = halfimg[member]
        width = 2.0 * float(np.median(half[half > 0]))
        out.append(Corridor(len(out), xy, width, xy[0], xy[-1], key // n_lab, key % n_lab, 0))
    return out


def _drop_tracks(corridors: list[Corridor], config: CorridorConfig) -> list[Corridor]:
    """Drop corridors far wider than every neighbour sharing a row with them (the track
    between two blocks facing each other); a corridor with no neighbour stays."""
    if len(corridors) < 2:
        return corridors
    left = np.array([c.row_left for c in corridors])
    right = np.array([c.row_right for c in corridors])
    width = np.array([c.width_px for c in corridors])
    share = (left[:, None] == left[None]) | (left[:, None] == right[None]) | (right[:, None] == left[None]) | (right[:, None] == right[None])
    np.fill_diagonal(share, False)
    widest = np.where(share, width[None], 0.0).max(axis=1)
    keep = (widest == 0) | (width <= config.max_width_ratio * widest)
    return [_renumber(c, k) for k, c in enumerate(c for c, ok in zip(corridors, keep) if ok)]


def _renumber(c: Corridor, new_id: int, **changes) -> Corridor:
    fields = dict(id=new_id, xy=c.xy, width_px=c.width_px, end_a=c.end_a, end_b=c.end_b,
                  row_left=c.row_left, row_right=c.row_right, block=c.block)
    fields.update(changes)
    return Corridor(**fields)


def _orient_rows(corridors: list[Corridor], rows_lab: np.ndarray) -> list[Corridor]:
    """Put each corridor's rows on its left and right (driving end_a -> end_b, y down):
    the row met a quarter of the width to the left of the middle vertex is row_left."""
    out = []
    h, w = rows_lab.shape
    for c in corridors:
        k = len(c.xy) // 2
        t = c.xy[min(k + 1, len(c.xy) - 1)] - c.xy[max(k - 1, 0)]
        t = t / max(np.linalg.norm(t), 1e-9)
        left_dir = np.array([t[1], -t[0]])  # y down: (1, 0) has its left at (0, -1)
        steps = np.arange(1.0, c.width_px + 2.0)
        pts = c.xy[k] + steps[:, None] * left_dir
        col = np.clip(pts[:, 0].astype(int), 0, w - 1)
        row = np.clip(pts[:, 1].astype(int), 0, h - 1)
        hit = rows_lab[row, col]
        first = hit[hit > 0][:1]
        if len(first) and first[0] == c.row_right:
            c = _renumber(c, c.id, row_left=c.row_right, row_right=c.row_left)
        out.append(c)
    return out


def _blocks(corridors: list[Corridor]) -> list[Corridor]:
    """Blocks: connected groups of corridors joined through shared rows (label propagation
    over the rows; a few passes for any field)."""
    if not corridors:
        return corridors
    pairs = np.array([[c.row_left, c.row_right] for c in corridors])
    n = int(pairs.max()) + 1
    root = np.arange(n)
    while True:
        m = np.minimum(root[pairs[:, 0]], root[pairs[:, 1]])
        new = root.copy()
        np.minimum.at(new, pairs[:, 0], m)
        np.minimum.at(new, pairs[:, 1], m)
        new = new[new]
        if np.array_equal(new, root):
            break
        root = new
    block_of = root[pairs[:, 0]]
    _, block = np.unique(block_of, return_inverse=True)
    return [_renumber(c, c.id, block=int(b)) for c, b in zip(corridors, block)]
