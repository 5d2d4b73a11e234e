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
   Pieces shorter than ``min_length_spacings`` are not lanes (junction artefacts); a lane
   twice as wide as its neighbours (a row missing) is still one.
4. Blocks: corridors sharing a row are neighbours; the connected groups are blocks.

``match_detections`` gives every corridor end the nearest detection within a radius (or one
from the geometry, flagged ``inferred``) and counts the detections that match no end.
``route`` orders the corridors: across each block lane by neighbouring lane, the senses by
a dynamic programme, blocks nearest first (see its docstring).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from ..jit import njit, when_asked
from ..rows.geometry import close_along
from ..rows.trace import trace_pieces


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
    # Components smaller than this (px, as a share of spacing x row width) are specks, not rows:
    # half a spacing of row. Measured: at 2.0 (two spacings of row) the shortest rows of a
    # block's tapering end were dropped with their lanes (satellite_curved_dev img118, rows
    # 0.8-1 spacing long after the scale rule's 0.26x); 0.5 keeps them, and no satellite field
    # is worse (img75 0.964 -> 1.0).
    min_row_area_spacings: float = 0.5
    # Pieces of centre line shorter than this are junction artefacts, not lanes. Measured on
    # satellite_curved_dev (lanes whose both ends match a label, of 436): 1.0 finds 425 with
    # 433 corridors, 2.0 finds 424 (img118's last lanes are 1.2 spacings long).
    min_length_spacings: float = 1.0
    # Centre lines inside one row component (rows touching) must be at least this many typical
    # half widths from the rows: a fan's narrowest lanes are half the typical width, notches
    # in a ragged row edge a pixel or two.
    min_half_ratio: float = 0.3
    # Centre-line pixels farther than this from both rows (in typical half widths) are open
    # headland, whatever the angle test says. Measured on satellite_curved_dev: its labels
    # count lanes twice as wide as their neighbours (a row missing, img104, img120); 3 lost
    # 12 of its 436 lanes, 6 none of those.
    max_half_width_ratio: float = 6.0
    # Breaks in a centre line up to this many typical half widths are bridged.
    bridge_half_widths: float = 1.0
    # Polyline vertices every this many px along a centre line (a spacing holds 2-4 of them).
    vertex_step_px: float = 4.0
    # The centre line's test ends a little past the shorter row's tip (see opposite_cos); the
    # lane's entrance is this far inside. Measured on satellite_curved_dev: its labels lie a
    # median 0.32 spacings inside the untrimmed ends (quartiles 0.19-0.45), 0.05 across.
    end_inset_spacings: float = 0.3
    # An end is against rows (not open to the headland) when a row other than the corridor's
    # own lies in a disc of this many half free widths just ahead of it (past the end inset).
    end_reach_widths: float = 1.0
    # A detection matches a corridor end within this many local spacings (neighbouring ends
    # are one spacing apart, so half of it keeps them apart).
    match_radius_spacings: float = 0.5
    # ... and within this many along the lane (nothing else is there; the public sets'
    # placements differ by 0.3-0.5 spacings along the lane, see the README of the datasets).
    match_along_spacings: float = 1.0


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


TENSOR_SCALE = 4  # the smoothed structure tensor varies slowly: kept at 1/4 resolution


def _ridge_half_width(mask: np.ndarray, max_half: float) -> float | None:
    """A first look at the lanes' half width, before the rows are labelled: the median of
    the free space's distance to the rows on its ridges (local maxima), ignoring open
    ground farther than ``max_half``. Within 0.6 px of the centre lines' own median on every
    satellite_curved_dev field (measured), and it sets only the scale of the clean-ups."""
    d = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5)
    ridge = (d >= cv2.dilate(d, np.ones((3, 3), np.uint8))) & (d > 0) & (d < max_half)
    return float(np.median(d[ridge])) if ridge.any() else None


def _directions(rows: np.ndarray, sigma: float) -> np.ndarray:
    """Local row direction (H, W) in radians modulo pi: the structure tensor of the rows
    smoothed by a Gaussian of ``sigma`` px (normal to the dominant gradient), computed at
    1/TENSOR_SCALE resolution and read back at the nearest small pixel."""
    h, w = rows.shape
    img = cv2.GaussianBlur(rows.astype(np.float32), (0, 0), 1.0)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    size = (max(1, w // TENSOR_SCALE), max(1, h // TENSOR_SCALE))
    small_sigma = max(sigma / TENSOR_SCALE, 1.0)
    jxx, jxy, jyy = (
        cv2.GaussianBlur(cv2.resize(a, size, interpolation=cv2.INTER_AREA), (0, 0), small_sigma)
        for a in (gx * gx, gx * gy, gy * gy)
    )
    angle = np.mod(0.5 * np.arctan2(2 * jxy, jxx - jyy) + np.pi / 2, np.pi).astype(np.float32)
    return cv2.resize(angle, (w, h), interpolation=cv2.INTER_NEAREST)


# The first look at the free width ignores ground farther than this share of the image
# side from every row (open ground; the widest lanes of the public sets are 1/16 of it).
FIRST_MAX_HALF_FRACTION = 1 / 16
MIN_REACH_PX = 2  # centre-line pixels this close are always neighbours (a one-pixel break)


def _close_along(rows: np.ndarray, length: int, sigma: float) -> np.ndarray:
    """Rows with holes shorter than ``length`` px closed along the local row direction
    (``rows.geometry.close_along`` on the structure tensor smoothed by ``sigma`` px)."""
    if length < 3:
        return rows
    return close_along(rows, _directions(rows, sigma), length)


# --------------------------------------------------------------------- centre-line tracing


@njit
def _medial_kernel(rows_lab, dist, lab, row_pix, opposite_cos, min_half, max_half):  # pragma: no cover - compiled
    """The centre-line test on every pair of 4-neighbouring free pixels (see ``_medial``);
    pixels farther than ``max_half`` from every row are skipped.

    Returns (key (H, W) int64, 0 = not a centre-line pixel; half (H, W) float32, the
    distance to the nearest row pixel on centre-line pixels, 0 elsewhere)."""
    h, w = rows_lab.shape
    n = np.int64(rows_lab.max()) + 1
    key = np.zeros((h, w), np.int64)
    half = np.zeros((h, w), np.float32)
    for y in range(h):
        for x in range(w):
            if rows_lab[y, x] != 0 or dist[y, x] > max_half:
                continue
            p = row_pix[lab[y, x] - 1]
            py, px = p // w, p % w
            lp = rows_lab[py, px]
            vx, vy = px - x, py - y
            hp = np.sqrt(vx * vx + vy * vy)
            for k in range(2):
                qy, qx = y + k, x + 1 - k
                if qy >= h or qx >= w or rows_lab[qy, qx] != 0 or dist[qy, qx] > max_half:
                    continue
                q = row_pix[lab[qy, qx] - 1]
                ry, rx = q // w, q % w
                lq = rows_lab[ry, rx]
                ux, uy = rx - qx, ry - qy
                hq = np.sqrt(ux * ux + uy * uy)
                if lp == lq and (min_half < 0 or min(hp, hq) < min_half):
                    continue
                if vx * ux + vy * uy >= opposite_cos * hp * hq:
                    continue
                kk = min(lp, lq) * n + max(lp, lq)
                key[y, x] = kk
                key[qy, qx] = kk
                half[y, x] = hp
                half[qy, qx] = hq
    return key, half


def _medial(rows_lab: np.ndarray, opposite_cos: float, min_half: float | None, max_half: float):
    """Centre-line pixels between pairs of rows.

    Every free pixel gets its nearest row pixel from OpenCV's distance transform (5x5 mask,
    labels per pixel). Two 4-neighbouring free pixels lie on the centre line between rows i
    and j when their nearest row pixels are on rows i != j and in opposite directions (the
    cosine of the angle between the two vectors below ``opposite_cos``). min_half: None,
    only borders between two different rows; else also centre lines between two parts of one
    row component (rows that touch somewhere, or a comb of rows joined at their ends), where
    both nearest points are at least ``min_half`` px away (the notches of a ragged row edge
    are closer).

    Returns (key (H, W) int64: i * n + j for rows i <= j (n = labels + 1), 0 elsewhere;
    half (H, W) float32: a centre-line pixel's distance to its nearest row pixel). Pixels
    farther than ``max_half`` from every row are open ground, skipped."""
    free = (rows_lab == 0).astype(np.uint8)
    dist, lab = cv2.distanceTransformWithLabels(free, cv2.DIST_L2, cv2.DIST_MASK_5, labelType=cv2.DIST_LABEL_PIXEL)
    row_pix = np.flatnonzero(free.ravel() == 0)  # OpenCV numbers the zero pixels in raster order
    return _medial_kernel(rows_lab.astype(np.int32), dist, lab, row_pix.astype(np.int64), opposite_cos,
                          -1.0 if min_half is None else float(min_half), float(max_half))


def find_corridors(mask: np.ndarray, config: CorridorConfig = DEFAULT_CORRIDORS) -> Corridors:
    """The corridors (lanes) between neighbouring rows of a mask, in the mask's pixel frame.

    mask (H, W) bool, True = row. Never raises: a mask without two rows side by side has no
    corridors.
    """
    mask = np.asarray(mask, bool)
    full = np.zeros(mask.shape, np.int32)
    if mask.sum() < 4 or mask.all():
        return Corridors([], full, 0.0, 0.0)
    # work on the rows' bounding box (plus a margin): nothing outside it is between two rows
    ys, xs = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    y0, x0 = max(ys[0] - CROP_MARGIN_PX, 0), max(xs[0] - CROP_MARGIN_PX, 0)
    y1, x1 = min(ys[-1] + CROP_MARGIN_PX + 1, mask.shape[0]), min(xs[-1] + CROP_MARGIN_PX + 1, mask.shape[1])
    found = _find_in(mask[y0:y1, x0:x1], config)
    full[y0:y1, x0:x1] = found.rows
    shift = np.array([x0, y0], float)
    moved = [_renumber(c, c.id, xy=c.xy + shift, end_a=c.end_a + shift, end_b=c.end_b + shift) for c in found.corridors]
    return Corridors(moved, full, found.spacing_px, found.row_width_px)


CROP_MARGIN_PX = 4  # free pixels kept around the rows' bounding box


def _find_in(mask: np.ndarray, config: CorridorConfig) -> Corridors:
    """``find_corridors`` on a mask cropped to its rows."""
    h, w = mask.shape
    empty = Corridors([], np.zeros((h, w), np.int32), 0.0, 0.0)
    row_width = _row_width(mask)
    h_first = _ridge_half_width(mask, FIRST_MAX_HALF_FRACTION * max(h, w))
    if h_first is None:
        return empty
    spacing = 2.0 * h_first + row_width
    rows = _close_along(mask, int(round(config.gap_close_spacings * spacing)) | 1, spacing)
    n_rows, rows_lab, stats, _ = cv2.connectedComponentsWithStats(rows.astype(np.uint8), connectivity=8)
    small = stats[:, cv2.CC_STAT_AREA] < config.min_row_area_spacings * spacing * row_width
    small[0] = False
    if small.any():
        keep = np.concatenate([[0], np.cumsum(~small[1:])]) * ~small
        rows_lab = keep[rows_lab].astype(np.int32)
    keyimg, halfimg = _medial(rows_lab, config.opposite_cos, config.min_half_ratio * h_first,
                              config.max_half_width_ratio * h_first)
    idx = np.flatnonzero(keyimg)
    if len(idx) == 0:
        return Corridors([], rows_lab, spacing, row_width)
    keys, half = keyimg.ravel()[idx], halfimg.ravel()[idx]
    h0 = float(np.median(half))
    spacing = 2.0 * h0 + row_width
    ukeys, pair = np.unique(keys, return_inverse=True)
    ids = np.zeros(h * w, np.int32)
    ids[idx] = pair + 1
    halfimg = halfimg.ravel()
    ids = ids.reshape(h, w)
    # breaks of a few px in a centre line (ragged rows make the angle test flicker) are
    # bridged: pixels of one pair of rows this close are neighbours
    reach = max(MIN_REACH_PX, int(round(config.bridge_half_widths * h0)))
    piece, hops = trace_pieces(ids, reach)
    step = max(1, int(round(config.vertex_step_px / reach)))  # hops per polyline vertex
    corridors = _polylines(piece.ravel(), hops.ravel(), ids.ravel(), halfimg, ukeys, int(rows_lab.max()) + 1, w, spacing, step, reach, config)
    corridors = _drop_continuations(corridors, rows_lab, spacing, config)
    corridors = _orient_ends(_blocks(corridors))
    return Corridors(_orient_rows(corridors, rows_lab), rows_lab, spacing, row_width)


def _polylines(piece, hops, ids, halfimg, ukeys, n_lab, w, spacing, step, reach, config) -> list[Corridor]:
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
    by_piece = np.argsort(pc, kind="stable")
    starts = np.searchsorted(pc[by_piece], np.arange(n_piece + 2))
    long_enough = np.flatnonzero(max_hops * reach >= config.min_length_spacings * spacing)
    for p in long_enough[long_enough > 0]:
        lo, hi = offset[p - 1], offset[p]
        c = cnt[lo:hi]
        ok = c > 0
        xy = np.stack([x[lo:hi][ok] / c[ok], y[lo:hi][ok] / c[ok]], axis=1)
        if len(xy) < 2:
            continue
        length = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
        if length < config.min_length_spacings * spacing:
            continue
        member = sel[by_piece[starts[p] : starts[p + 1]]]
        key = int(ukeys[ids[member[0]] - 1])
        half = halfimg[member]
        width = 2.0 * float(np.median(half[half > 0]))
        xy = _trim(xy, config.end_inset_spacings * spacing)
        out.append(Corridor(len(out), xy, width, xy[0], xy[-1], key // n_lab, key % n_lab, 0))
    return out


def _trim(xy: np.ndarray, inset: float) -> np.ndarray:
    """The polyline xy (K, 2) without its first and last ``inset`` px of arc length (never
    shorter than a third of it)."""
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    inset = min(inset, s[-1] / 3)
    keep = np.concatenate([[inset], s[(s > inset) & (s < s[-1] - inset)], [s[-1] - inset]])
    return np.stack([np.interp(keep, s, xy[:, 0]), np.interp(keep, s, xy[:, 1])], axis=1)


def _blocked_ends(corridors: list[Corridor], rows_lab: np.ndarray, spacing: float, reach: float) -> np.ndarray:
    """(L, 2) bool: ahead of the end (end_a, end_b) of each corridor, in a disc of radius
    ``reach`` half free widths just beyond the end inset, lies a row other than its own two:
    the corridor does not open into the headland there but into the tips of rows between
    its rows. All ends at once: one disc of the largest radius, masked per end."""
    h, w = rows_lab.shape
    tmp = Corridors(corridors, rows_lab, spacing, 0.0)
    tips, out_dir = tmp.ends(), _end_directions(tmp)
    # the half width at the end itself where the lane narrows there (a fan's rows converging
    # to its ends): a disc of the lane's median width reaches past its own rows there
    dist = cv2.distanceTransform((rows_lab == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5)
    tc = np.floor(tips).astype(int)
    at_end = dist[tc[:, 1].clip(0, h - 1), tc[:, 0].clip(0, w - 1)]
    r = np.maximum(1.0, reach * np.minimum(0.5 * np.repeat([c.width_px for c in corridors], 2), at_end))
    g = np.arange(-np.ceil(r.max()), np.ceil(r.max()) + 1)
    disc = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    disc = disc[np.hypot(disc[:, 0], disc[:, 1]) <= r.max()]
    inside = np.hypot(disc[:, 0], disc[:, 1])[None, :] <= r[:, None]  # (E, D)
    pts = (tips + (r + 0.3 * spacing)[:, None] * out_dir)[:, None, :] + disc[None]
    col, row = np.floor(pts[..., 0]).astype(int), np.floor(pts[..., 1]).astype(int)
    ok = inside & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    lab = np.where(ok, rows_lab[row.clip(0, h - 1), col.clip(0, w - 1)], 0)
    own = np.repeat([[c.row_left, c.row_right] for c in corridors], 2, axis=0)
    other = (lab != 0) & (lab != own[:, :1]) & (lab != own[:, 1:])
    return other.any(axis=1).reshape(-1, 2)


def _drop_continuations(corridors, rows_lab, spacing, config: CorridorConfig) -> list[Corridor]:
    """Drop the corridors that end against the tips of rows between their own two rows (the
    wide strip beyond shorter rows, or before a row that starts inside the field): it is
    headland inside the block, entered from the lanes that end there, not a lane."""
    if not corridors:
        return corridors
    blocked = _blocked_ends(corridors, rows_lab, spacing, config.end_reach_widths).any(axis=1)
    return [_renumber(c, k) for k, c in enumerate(c for c, b in zip(corridors, blocked) if not b)]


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


def _neighbours(corridors: list[Corridor]) -> np.ndarray:
    """(L, L) bool: corridors sharing a row (never a corridor with itself)."""
    pairs = np.array([[c.row_left, c.row_right] for c in corridors]).reshape(-1, 2)
    share = (pairs[:, None, :, None] == pairs[None, :, None, :]).any(axis=(2, 3))
    np.fill_diagonal(share, False)
    return share


def _orient_ends(corridors: list[Corridor]) -> list[Corridor]:
    """Give neighbouring corridors the same sense: end_a of each on the side where its
    neighbour's end_a is (so end_a is one side of a block, the A group, however the rows
    bend). Breadth-first over the neighbours from the first corridor of each block."""
    if not corridors:
        return corridors
    share = _neighbours(corridors)
    a = np.array([c.end_a for c in corridors])
    b = np.array([c.end_b for c in corridors])
    flip = np.zeros(len(corridors), bool)
    seen = np.zeros(len(corridors), bool)
    for start in range(len(corridors)):
        if seen[start]:
            continue
        seen[start] = True
        queue = [start]
        while queue:
            k = queue.pop(0)
            ak, bk = (b[k], a[k]) if flip[k] else (a[k], b[k])
            new = np.flatnonzero(share[k] & ~seen)
            same = np.linalg.norm(a[new] - ak, axis=1) + np.linalg.norm(b[new] - bk, axis=1)
            swapped = np.linalg.norm(b[new] - ak, axis=1) + np.linalg.norm(a[new] - bk, axis=1)
            flip[new] = swapped < same
            seen[new] = True
            queue.extend(new.tolist())
    return [
        _renumber(c, c.id, xy=c.xy[::-1].copy(), end_a=c.end_b, end_b=c.end_a) if f else c
        for c, f in zip(corridors, flip)
    ]


# ------------------------------------------------------------------------------- matching


@dataclass(frozen=True)
class LaneEnds:
    """The two ends of every corridor, from the detections where they match.

    xy: (L, 2, 2) float, net px: xy[k, 0] the end at corridor k's end_a, xy[k, 1] at end_b:
    the matched detection's position, or the corridor's own end where none matched.
    conf: (L, 2) the detection's confidence, 0 where inferred. detection: (L, 2) int, index
    of the matched detection, -1 where inferred. inferred: (L, 2) bool, the end comes from
    the geometry (where the corridor opens into the headland). spurious: (S,) int, indices of
    the detections that match no corridor end.
    """

    xy: np.ndarray
    conf: np.ndarray
    detection: np.ndarray
    inferred: np.ndarray
    spurious: np.ndarray

    @property
    def n_spurious(self) -> int:
        return len(self.spurious)


def _end_directions(corridors: Corridors) -> np.ndarray:
    """(2 L, 2) unit vectors leaving each corridor at its ends (the order of ``ends``)."""
    out = []
    for c in corridors.corridors:
        out.append(c.xy[0] - c.xy[min(2, len(c.xy) - 1)])
        out.append(c.xy[-1] - c.xy[max(-3, -len(c.xy))])
    out = np.array(out, float)
    return out / np.maximum(np.linalg.norm(out, axis=1), 1e-9)[:, None]


def match_detections(corridors: Corridors, detections, config: CorridorConfig = DEFAULT_CORRIDORS) -> LaneEnds:
    """Assign detections (``types.Detections``, net px) to corridor ends, one to one.

    A detection can match an end inside an ellipse around it: ``match_radius_spacings``
    local spacings (the corridor's free width plus the row width) across the lane, where the
    neighbouring ends are, and ``match_along_spacings`` along it (placements differ: some put
    the waypoint at the row tips, some beyond them). Pairs are taken by increasing distance
    in those units (the greedy matching, found as rounds of mutual nearest pairs, vectorised). An end with no
    detection is inferred from the geometry and flagged; a detection matching no end is
    spurious.
    """
    ends = corridors.ends()
    n_ends = len(ends)
    xy = np.asarray(detections.xy, float).reshape(-1, 2)
    conf = np.asarray(detections.conf, float).reshape(-1)
    local = np.repeat([c.width_px + corridors.row_width_px for c in corridors.corridors], 2)
    det_of_end = np.full(n_ends, -1)
    if n_ends and len(xy):
        out = _end_directions(corridors)
        v = xy[:, None, :] - ends[None, :, :]
        along = np.einsum("dek,ek->de", v, out)
        across = np.abs(v[..., 0] * out[None, :, 1] - v[..., 1] * out[None, :, 0])
        # distance in units of each end's radius: an ellipse, longer along the lane
        d = np.hypot(along / (config.match_along_spacings * local), across / (config.match_radius_spacings * local))
        d[d >= 1.0] = np.inf
        while np.isfinite(d).any():
            best_end = np.argmin(d, axis=1)
            best_det = np.argmin(d, axis=0)
            dets = np.flatnonzero(np.isfinite(d[np.arange(len(xy)), best_end]))
            mutual = dets[best_det[best_end[dets]] == dets]
            det_of_end[best_end[mutual]] = mutual
            d[mutual, :] = np.inf
            d[:, best_end[mutual]] = np.inf
    matched = det_of_end >= 0
    out_xy = ends.copy()
    out_xy[matched] = xy[det_of_end[matched]]
    out_conf = np.where(matched, conf[np.maximum(det_of_end, 0)] if len(conf) else 0.0, 0.0)
    used = np.zeros(len(xy), bool)
    used[det_of_end[matched]] = True
    shape = (len(corridors), 2)
    return LaneEnds(
        out_xy.reshape(shape + (2,)), out_conf.reshape(shape), det_of_end.reshape(shape),
        ~matched.reshape(shape), np.flatnonzero(~used),
    )


# ---------------------------------------------------------------------------------- route


@dataclass(frozen=True)
class Route:
    """The order the corridors are driven in.

    order: (L,) int, corridor indices in driving order; forward: (L,) bool, driven from
    end_a to end_b (else b to a); headland_px: the straight-line length of the moves
    between lanes (turns and moves between blocks), net px.
    """

    order: np.ndarray
    forward: np.ndarray
    headland_px: float


def _levels(adj: np.ndarray, start: int) -> np.ndarray:
    """Breadth-first levels (hops) from ``start`` over a boolean adjacency matrix (-1 where
    unreachable); one vectorised step per level."""
    level = np.full(len(adj), -1)
    level[start] = 0
    frontier = np.zeros(len(adj), bool)
    frontier[start] = True
    k = 0
    while frontier.any():
        k += 1
        frontier = adj[frontier].any(axis=0) & (level < 0)
        level[frontier] = k
    return level


def _chain(adj: np.ndarray, mid: np.ndarray) -> np.ndarray:
    """The lanes of one block in order across it: breadth-first levels from an outermost
    lane (the farthest, in hops, from any lane: the double sweep), ties (a lane that splits
    in two) broken by the distance of the lanes' middles from that outermost one."""
    far = int(np.argmax(_levels(adj, 0)))
    level = _levels(adj, far)
    return np.lexsort((np.linalg.norm(mid - mid[far], axis=1), level))


def _walk(adj: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """The lanes of one block in an order where each lane is, wherever it can be, a
    neighbour (sharing a row) of the one before: from an outermost lane (``_chain``'s
    first), the next is the unvisited neighbour with an end nearest to where the last lane
    was left; when every neighbour is driven, the nearest unvisited lane (a move through
    the headland). Where lanes split in two (a hole in the block, an interior headland, a
    row starting inside the field) the levels of ``_chain`` alternate between the two
    branches, and every move between them skips rows; this drives one branch, then the
    other. On a block without splits it is ``_chain``'s order. ends (C, 2, 2) net px.
    O(C^2) vectorised steps of O(C)."""
    n = len(adj)
    order = _chain(adj, ends.mean(axis=1))
    if n <= 2:
        return order
    rank = np.empty(n, int)
    rank[order] = np.arange(n)
    first = int(order[0])
    seen = np.zeros(n, bool)
    seen[first] = True
    out = [first]
    # leave the first lane at the end nearer to its neighbours (the DP picks the senses later)
    nb = np.flatnonzero(adj[first])
    if len(nb):
        d = np.linalg.norm(ends[nb][:, :, None, :] - ends[first][None, None, :, :], axis=3).min(axis=(0, 1))
        pos = ends[first][int(np.argmin(d))]
    else:
        pos = ends[first][1]
    cur = first
    for _ in range(n - 1):
        cand = np.flatnonzero(adj[cur] & ~seen)
        if len(cand) == 0:
            cand = np.flatnonzero(~seen)
        dist = np.linalg.norm(ends[cand] - pos, axis=2)  # (K, 2)
        best = dist.min(axis=1)
        # ties (equal distances, exact on generated fields) go to the chain's order
        k = int(np.lexsort((rank[cand], np.round(best, 6)))[0])
        nxt = int(cand[k])
        entry = int(np.argmin(dist[k]))
        pos = ends[nxt][1 - entry]
        seen[nxt] = True
        out.append(nxt)
        cur = nxt
    return np.array(out, int)


def _block_order(adj: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """The lanes of one block in driving order: ``_chain``'s or ``_walk``'s, whichever has
    fewer moves across the block (from one end side, a / b, to the other: such a move
    passes lanes by, and a serpentine has none), then the shorter headland travel in its
    best senses (``_senses``); ``_chain`` on a tie. (Counting moves to lanes that share no
    row misleads where rows touch: on the densest satellite field one row component holds
    many rows, and the walk that had fewer such moves covered 0.37 of it, the chain 0.81.)
    ends (C, 2, 2) net px."""
    chain = _chain(adj, ends.mean(axis=1))
    if len(chain) <= 2:
        return chain
    walk = _walk(adj, ends)

    def score(order: np.ndarray) -> tuple[int, float]:
        fwd, travel = _senses(ends, order, None)
        exit_side, entry_side = np.where(fwd, 1, 0), np.where(fwd, 0, 1)
        return int((exit_side[:-1] != entry_side[1:]).sum()), travel

    return walk if score(walk) < score(chain) else chain


def _senses(ends: np.ndarray, chain: np.ndarray, pos: np.ndarray | None) -> tuple[np.ndarray, float]:
    """The sense of each lane of a chain with the least turning, exactly: a dynamic
    programme over the chain with two states per lane (entered at a or at b).

    ends (L, 2, 2); pos: where the vehicle is before the first lane (None: anywhere).
    Returns (forward (C,) bool, the length of the moves including the one from pos)."""
    e = ends[chain]  # (C, 2, 2): [lane, end a / end b]
    entry = e  # entry[k, s]: entered at end s
    leave = e[:, ::-1]  # leave[k, s]: left at the other end
    cost = np.zeros(2) if pos is None else np.linalg.norm(entry[0] - pos, axis=1)
    back = np.zeros((len(chain), 2), int)
    for k in range(1, len(chain)):
        step = np.linalg.norm(leave[k - 1][:, None, :] - entry[k][None, :, :], axis=2)  # [s_prev, s]
        total = cost[:, None] + step
        back[k] = np.argmin(total, axis=0)
        cost = total[back[k], [0, 1]]
    s = int(np.argmin(cost))
    best = float(cost[s])
    sides = np.zeros(len(chain), int)
    for k in range(len(chain) - 1, -1, -1):
        sides[k] = s
        s = back[k, s]
    return sides == 0, best


def route(corridors: Corridors, ends: np.ndarray | None = None) -> Route:
    """The order of lanes with the least headland travel that never crosses a row.

    Inside a block the lanes are driven in order across it (``_chain``: each lane is a
    neighbour, sharing a row, of the one before, so every turn goes round the tip of the row
    between them), in the senses a dynamic programme makes cheapest (``_senses``: exact for
    that order; where neighbours share an end side it is the serpentine, and where their ends
    are staggered it still takes the shorter turn). Blocks are driven one after the other:
    next is the block, and the end of its chain, nearest to where the last one was left (a
    straight move through the headland). O(L^2) for the neighbour matrix, O(L) for the
    programme: a few hundred lanes in milliseconds.

    ends: (L, 2, 2) net px, the two ends of each lane (``LaneEnds.xy``); default the
    corridors' own ends.
    """
    n = len(corridors)
    if n == 0:
        return Route(np.zeros(0, int), np.zeros(0, bool), 0.0)
    ends = corridors.ends().reshape(-1, 2, 2) if ends is None else np.asarray(ends, float).reshape(-1, 2, 2)
    share = _neighbours(corridors.corridors)
    block = np.array([c.block for c in corridors.corridors])
    chains = []
    for b in np.unique(block):
        idx = np.flatnonzero(block == b)
        chains.append(idx[_block_order(share[np.ix_(idx, idx)], ends[idx])])
    centre = ends.reshape(-1, 2).mean(axis=0)
    pos = None
    order, forward, headland = [], [], 0.0
    while chains:
        if pos is None:  # start at the chain end with the lane end farthest from the centre
            reach = [-np.linalg.norm(ends[[c[0], c[-1]]] - centre, axis=2).max(axis=1) for c in chains]
        else:
            reach = [np.linalg.norm(ends[[c[0], c[-1]]] - pos, axis=2).min(axis=1) for c in chains]
        k, flip = divmod(int(np.argmin(np.concatenate(reach))), 2)
        chain = chains.pop(k)
        chain = chain[::-1] if flip else chain
        fwd, moved = _senses(ends, chain, pos)
        headland += moved
        order.append(chain)
        forward.append(fwd)
        last = ends[chain[-1]]
        pos = last[1] if fwd[-1] else last[0]
    return Route(np.concatenate(order), np.concatenate(forward), headland)


# ------------------------------------------------------------------- the ordering stage


# A lane has two ends, each opened by about one detection: a real field has about half as
# many corridors as detections (satellite: 3,683 corridors for about 7,000 labels); beyond
# twice as many, the mask is noise rather than rows.
MAX_CORRIDORS_PER_DETECTION = 2.0
# The same for the rows' connected pieces (a row with holes is a few pieces), checked before
# the corridors are traced: the noisy mask above has 17,960 pieces for 1,800 detections.
MAX_PIECES_PER_DETECTION = 8.0
# Corridors are found in the background (``prepare_corridors``, before the detections are
# known) only for up to this many pieces per detection the field may have (its cap) and 256:
# a speckled mask (5,555 pieces, cap 715, 250 detections) falls back to the clusters' ordering,
# and its corridors, traced for nothing beside the planning, slowed it 0.26 -> 0.99 s. Real
# fields (183: satellite, dev, sample, generated with gaps) have at most 243 pieces.
BACKGROUND_PIECES_PER_DETECTION = 1.0


def prepare_corridors(mask: np.ndarray, max_detections: int, corridor_config: CorridorConfig = DEFAULT_CORRIDORS,
                      start: Callable | None = None) -> tuple[int, Callable | None]:
    """What ``order_corridors`` finds on the mask alone, before the detections: the rows'
    connected pieces (8-connected, counted here) and a function that returns the corridors
    (``find_corridors``, started by ``start``, e.g. ``jit.in_background``; by default found
    when first asked for); None when the pieces are too many for even ``max_detections``
    detections (noise: the ordering falls back to the clusters' without them). More pieces
    than BACKGROUND_PIECES_PER_DETECTION per detection are not started in the background."""
    import cv2

    mask = np.asarray(mask, bool)
    n_pieces = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)[0] - 1
    if n_pieces > MAX_PIECES_PER_DETECTION * max_detections + 256:
        return n_pieces, None
    if start is None or n_pieces > BACKGROUND_PIECES_PER_DETECTION * max_detections + 256:
        start = when_asked
    return n_pieces, start(find_corridors, mask, corridor_config)


def order_corridors(mask: np.ndarray, detections, config=None, corridor_config: CorridorConfig = DEFAULT_CORRIDORS,
                    spacing_px: float | None = None, prepared: tuple[int, Callable | None] | None = None):
    """The ordering stage by corridors: lanes from the mask, ends from the detections (or
    the geometry), the route; what ``plan.astar.plan_ordered`` drives.

    mask (H, W) bool, True = row, in the frame of ``detections`` (net px). Returns
    (``types.OrderedWaypoints``, ``order.lanes.LaneMap``): two waypoints per corridor in
    driving order (conf 0 for an inferred end, group A at a corridor's end_a, lane = the
    position in the route) and the corridors rasterised as lane labels (label k + 1 for
    corridor k, the width of its free strip). A mask with no corridor, or where no detection
    matches any corridor end (the network sees no lane), falls back to the clusters'
    ordering (``order.lanes.order_field``), which reports what it cannot order. Spurious detections are one note in
    ``ignored`` (a count, no positions). spacing_px: the pipeline's row spacing (net px),
    for the fallback only (the corridors measure their own, locally). prepared: this mask's
    ``prepare_corridors``, started already (in the background, while the network ran). Never
    raises on a strange field.
    """
    from ..config import DEFAULT
    from ..types import GROUP_A, GROUP_B, OrderedWaypoints
    from .lanes import LaneMap, order_field

    config = DEFAULT if config is None else config
    mask = np.asarray(mask, bool)
    n_pieces, corridors = prepare_corridors(mask, len(detections), corridor_config) if prepared is None else prepared
    if n_pieces > MAX_PIECES_PER_DETECTION * len(detections) + 256:  # noise, not rows: see below
        return order_field(mask, detections, config, spacing_px)  # (not waiting for prepared corridors)
    cs = find_corridors(mask, corridor_config) if corridors is None else corridors()
    if len(cs) == 0 or len(cs) > MAX_CORRIDORS_PER_DETECTION * len(detections) + 64:
        # no corridor, or far more than the detections' lane ends could open (a noisy mask:
        # a JPEG-compressed 2000 px mask gives 6,228 corridors for 1,800 detections, and
        # planning them all takes many minutes): the clusters' ordering, bounded by design
        return order_field(mask, detections, config, spacing_px)
    ends = match_detections(cs, detections, corridor_config)
    if ends.inferred.all():
        # not one detection at a lane end: the network does not see this mask as a field of
        # lanes, and the corridors alone are not trusted
        return order_field(mask, detections, config, spacing_px)
    rt = route(cs, ends.xy)
    side = np.where(rt.forward[:, None], [0, 1], [1, 0])  # entry side, then exit side
    lane = rt.order[:, None]
    xy = ends.xy[lane, side].reshape(-1, 2)
    conf = ends.conf[lane, side].reshape(-1)
    group = np.where(side == 0, GROUP_A, GROUP_B).reshape(-1)
    position = np.repeat(np.arange(len(rt.order)), 2)
    ignored = [f"{ends.n_spurious} detection(s) matched no lane end (spurious)"] if ends.n_spurious else []
    wps = OrderedWaypoints(xy, conf, group, position, left_out=[], ignored=ignored)
    labels, boxes = _lane_labels(cs, mask)
    return wps, LaneMap(labels, boxes, rt.order + 1, cs.spacing_px, tuple(c.xy for c in cs.corridors))


def _lane_labels(cs: Corridors, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corridor k drawn as label k + 1 along its centre line, as wide as its free strip, on
    the free pixels; and (L + 1, 4) [x, y, width, height] boxes of each label."""
    h, w = mask.shape
    labels = np.zeros((h, w), np.int32)
    boxes = np.zeros((len(cs) + 1, 4), int)
    for k, c in enumerate(cs.corridors):
        thick = max(1, int(round(c.width_px)))
        pts = np.round((c.xy - 0.5) * (1 << DRAW_SHIFT)).astype(np.int32)
        cv2.polylines(labels, [pts], False, k + 1, thick, cv2.LINE_8, DRAW_SHIFT)
        lo = np.floor(c.xy.min(axis=0) - thick).astype(int).clip(0)
        hi = np.minimum(np.ceil(c.xy.max(axis=0) + thick).astype(int), (w, h))
        boxes[k + 1] = (lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1])
    labels[mask] = 0
    return labels, boxes


DRAW_SHIFT = 4  # cv2 sub-pixel bits when drawing corridors
