"""The grid planner's clearance, kept from the source raster's row pixel squares, and its
path straightened where that clearance allows (issue 17).

Clearance: a net px cell is blocked when its centre lies closer than the clearance to the
square of any row pixel of the *source* raster (``SourceRows``: the source mask at its own
resolution, and how net px map onto it). Measured on the net px mask instead, resampling
moves a row's edges by up to a pixel, and the max rule of downsampling thickens rows.

Straightening: an A* path on the pixel grid is a staircase of cell centres: a straight lane
at a slant is hundreds of short steps, which survive any lateral simplification tolerance
below half a pixel (the issue's 5,747 mission items for 35 straight lanes). ``shortcut``
replaces runs of the staircase by single segments wherever the segment keeps the clearance
(string pulling): a straight lane becomes one segment, a curved lane a few, and a headland
turn passes the row ends no closer than the clearance.

Guarantee: a segment is sampled every SAMPLE_PX (net px) along its length, and each sample
is held to the clearance plus half that step from every row square (exact distances to the
squares near it); the distance to the rows is 1-Lipschitz, so the whole segment keeps the
clearance. Where no shortcut fits, the grid path's own steps stay.

Frames: points are (x, y) net px (pixel i's centre at i + 0.5); the source mask's pixel j
spans [j, j + 1) src px, and src = net * ratio (the part's window origin at 0).

Implementation: two small numba kernels (the exact check runs for every net cell near a row
and every sample of every candidate segment).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..jit import njit

SAMPLE_PX = 0.2  # spacing of the clearance samples along a candidate segment, net px
# a net cell whose centre is this many px beyond the clearance from every row pixel centre
# of the net mask (chamfer, times CHAMFER_SLACK) is clear without the exact check: each source
# row pixel lies within about 1.4 net px of a row pixel of the net mask
FAR_SLACK_PX = 2.0
CHAMFER_SLACK = 0.98  # OpenCV's 5x5 chamfer distance is within 2 % of the Euclidean one


@njit
def _near(src, x, y, c2, reach):  # pragma: no cover
    """Whether a True pixel's square of ``src`` lies closer than sqrt(c2) to the point (x, y)
    (src px)."""
    h, w = src.shape
    cx = int(math.floor(x))
    cy = int(math.floor(y))
    for iy in range(max(cy - reach, 0), min(cy + reach + 1, h)):
        dy = max(iy - y, y - (iy + 1), 0.0)
        if dy * dy >= c2 and dy > 0.0:
            continue
        for ix in range(max(cx - reach, 0), min(cx + reach + 1, w)):
            if src[iy, ix]:
                dx = max(ix - x, x - (ix + 1), 0.0)
                d2 = dx * dx + dy * dy
                if d2 < c2 or d2 == 0.0:  # closer than the clearance, or inside the square
                    return True
    return False


# Where a cell's centre is too close to the rows, the search may use another point of the
# cell instead (its vertex, ``SourceRows.blocked``): these offsets (net px), nearest first. A
# lane whose free width exceeds 2 C by less than a cell then has cells on its centre line
# wherever the grid's phase puts their centres (the grid loses lanes the exact vehicle planner
# drives, and a field resampled to another resolution keeps the lanes it had).
_STEPS = (0.0, 0.2, -0.2, 0.4, -0.4)
OFFSETS = np.array(sorted(((dx, dy) for dy in _STEPS for dx in _STEPS), key=lambda o: (o[0] ** 2 + o[1] ** 2, o)),
                   np.float64)  # OFFSETS[0] is (0, 0): the centre


@njit
def _blocked(src, ratio, clearance, far, out, extra, offsets, vertex):  # pragma: no cover
    """out (H, W) bool |= the net cells none of whose points centre + ``offsets`` (net px)
    keeps ``clearance`` (src px) from every True pixel's square of ``src``, and ``clearance /
    ratio`` from every True pixel's square of ``extra`` (net px) when it is not the centre;
    vertex (H, W) int8 = the index of the first point that does (0: the centre). Cells where
    ``far`` is True, or ``out`` already, are skipped."""
    h, w = out.shape
    c2 = clearance * clearance
    reach = int(math.ceil(clearance)) + 1
    cn = clearance / ratio
    cn2 = cn * cn
    reach_n = int(math.ceil(cn)) + 1
    for i in range(h):
        for j in range(w):
            if out[i, j] or far[i, j]:
                continue
            if not _near(src, (j + 0.5) * ratio, (i + 0.5) * ratio, c2, reach):
                continue
            found = False
            for k in range(1, offsets.shape[0]):
                x = j + 0.5 + offsets[k, 0]
                y = i + 0.5 + offsets[k, 1]
                if not _near(src, x * ratio, y * ratio, c2, reach) and not _near(extra, x, y, cn2, reach_n):
                    vertex[i, j] = k
                    found = True
                    break
            if not found:
                out[i, j] = True


@njit
def _segment_ok(src, ratio, ax, ay, bx, by, clearance, step):  # pragma: no cover
    """Whether every sample (every ``step`` net px) of the segment a-b (net px) lies at least
    ``clearance`` (src px) from every True pixel's square of ``src``."""
    n = max(2, int(math.ceil(math.hypot(bx - ax, by - ay) / step)) + 1)
    c2 = clearance * clearance
    reach = int(math.ceil(clearance)) + 1
    for k in range(n):
        t = k / (n - 1)
        if _near(src, (ax + t * (bx - ax)) * ratio, (ay + t * (by - ay)) * ratio, c2, reach):
            return False
    return True


# the 8 moves of the grid search, in ``plan.astar``'s order
MOVE_DY = np.array([-1, -1, -1, 0, 0, 1, 1, 1], np.int64)
MOVE_DX = np.array([-1, 0, 1, -1, 1, -1, 0, 1], np.int64)


@njit
def _point_square_d2(x, y, x0, y0):  # pragma: no cover
    """Squared distance from (x, y) to the unit square [x0, x0 + 1] x [y0, y0 + 1]."""
    dx = max(x0 - x, x - (x0 + 1.0), 0.0)
    dy = max(y0 - y, y - (y0 + 1.0), 0.0)
    return dx * dx + dy * dy


@njit
def _point_segment_d2(px, py, ax, ay, bx, by):  # pragma: no cover
    """Squared distance from (px, py) to the segment a-b."""
    ux, uy = bx - ax, by - ay
    n = ux * ux + uy * uy
    t = 0.0 if n == 0.0 else min(max(((px - ax) * ux + (py - ay) * uy) / n, 0.0), 1.0)
    dx, dy = ax + t * ux - px, ay + t * uy - py
    return dx * dx + dy * dy


@njit
def _slab(a, d, s0, lo, hi):  # pragma: no cover
    """Clip the parameter range [lo, hi] of a + t d to the slab [s0, s0 + 1]; hi < lo: empty."""
    if d == 0.0:
        if a < s0 or a > s0 + 1.0:
            return 1.0, 0.0
        return lo, hi
    t0 = (s0 - a) / d
    t1 = (s0 + 1.0 - a) / d
    if t0 > t1:
        t0, t1 = t1, t0
    return max(lo, t0), min(hi, t1)


@njit
def _segment_hits_square(ax, ay, bx, by, x0, y0):  # pragma: no cover
    """Whether the segment a-b meets the unit square at (x0, y0) (slab clipping)."""
    lo, hi = _slab(ax, bx - ax, x0, 0.0, 1.0)
    if lo > hi:
        return False
    lo, hi = _slab(ay, by - ay, y0, lo, hi)
    return lo <= hi


@njit
def _segment_near(src, ax, ay, bx, by, c2, reach):  # pragma: no cover
    """Whether a True pixel's square of ``src`` lies closer than sqrt(c2) to the segment a-b
    (src px; exact: the segment's ends, the squares' corners, and crossing)."""
    h, w = src.shape
    for iy in range(max(int(math.floor(min(ay, by))) - reach, 0), min(int(math.floor(max(ay, by))) + reach + 1, h)):
        for ix in range(max(int(math.floor(min(ax, bx))) - reach, 0), min(int(math.floor(max(ax, bx))) + reach + 1, w)):
            if not src[iy, ix]:
                continue
            x0, y0 = float(ix), float(iy)
            if (_point_square_d2(ax, ay, x0, y0) < c2 or _point_square_d2(bx, by, x0, y0) < c2
                    or _segment_hits_square(ax, ay, bx, by, x0, y0)):
                return True
            for cy in (y0, y0 + 1.0):
                for cx in (x0, x0 + 1.0):
                    if _point_segment_d2(cx, cy, ax, ay, bx, by) < c2:
                        return True
    return False


@njit
def _forbid(src, ratio, clearance, blocked, band, vertex, offsets, dys, dxs, out):  # pragma: no cover
    """out (H, W) uint8 |= bit k where the move k (dys[k], dxs[k]) between two free net cells,
    one of them in ``band``, passes closer than ``clearance`` (src px) to a True pixel's square
    of ``src`` (exactly), from vertex to vertex (centre + offsets[vertex]). Moves between
    cells outside the band keep it by construction."""
    h, w = blocked.shape
    c2 = clearance * clearance
    reach = int(math.ceil(clearance)) + 1
    for i in range(h):
        for j in range(w):
            if blocked[i, j]:
                continue
            ax = (j + 0.5 + offsets[vertex[i, j], 0]) * ratio
            ay = (i + 0.5 + offsets[vertex[i, j], 1]) * ratio
            for k in range(8):
                ni = i + dys[k]
                nj = j + dxs[k]
                if ni < 0 or ni >= h or nj < 0 or nj >= w or blocked[ni, nj]:
                    continue
                if not (band[i, j] or band[ni, nj]):
                    continue
                bx = (nj + 0.5 + offsets[vertex[ni, nj], 0]) * ratio
                by = (ni + 0.5 + offsets[vertex[ni, nj], 1]) * ratio
                if _segment_near(src, ax, ay, bx, by, c2, reach):
                    out[i, j] |= np.uint8(1 << k)


@dataclass(frozen=True)
class SourceRows:
    """The rows the grid planner keeps its clearance from: ``src`` (h, w) bool, the source
    raster's row pixels (of the part planned, nodata not included), ``ratio`` src px per net
    px; ``extra`` (H, W) bool on the net grid: more obstacles kept clear of on that grid (the
    gaps bridged, nodata, ground outside the part)."""

    src: np.ndarray
    ratio: float
    extra: np.ndarray

    def blocked(self, clearance: float, near_dist: np.ndarray, rescue: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(blocked, vertex): blocked (H, W) bool, the net cells no point of which (centre +
        OFFSETS, with ``rescue``; else the centre only) keeps ``clearance`` net px from the
        source rows' squares and from the ``extra`` pixels' squares; vertex (H, W) int8, the
        OFFSETS index of the point a free cell's path vertex is at (0: its centre). near_dist:
        distance (net px) from each cell to the net mask's rows (``plan.astar._distance``),
        which lie near every source row."""
        from .astar import grow_rows

        out = grow_rows(self.extra, clearance)
        far = CHAMFER_SLACK * near_dist - FAR_SLACK_PX >= clearance
        vertex = np.zeros(out.shape, np.int8)
        _blocked(np.ascontiguousarray(self.src, np.bool_), float(self.ratio), float(clearance * self.ratio),
                 far, out, np.ascontiguousarray(self.extra, np.bool_), OFFSETS if rescue else OFFSETS[:1], vertex)
        return out, vertex

    def forbidden(self, clearance: float, blocked: np.ndarray, vertex: np.ndarray,
                  near_dist: np.ndarray) -> np.ndarray:
        """(H, W) uint8: bit k of a cell set where the grid search's move k (MOVE_DY, MOVE_DX)
        from it, between the vertices (``vertex``) of two free cells that both keep
        ``clearance`` net px (``blocked``: the cells that do not), passes closer to a source row
        pixel's square, or to an ``extra`` pixel's (a move that grazes a corner). Only moves
        touching a cell closer than sqrt(C^2 + 1/2) to the squares at its centre, or whose vertex
        is not its centre, are checked (exactly): a segment of length L whose ends are
        sqrt(C^2 + L^2 / 4) from a convex square keeps C from it all along."""
        out = np.zeros(blocked.shape, np.uint8)
        band = (self.blocked(math.sqrt(clearance**2 + 0.5), near_dist, rescue=False)[0] | (vertex > 0)) & ~blocked
        if not band.any():
            return out
        blocked = np.ascontiguousarray(blocked, np.bool_)
        _forbid(np.ascontiguousarray(self.src, np.bool_), float(self.ratio), float(clearance * self.ratio),
                blocked, band, vertex, OFFSETS, MOVE_DY, MOVE_DX, out)
        if self.extra.any():
            _forbid(np.ascontiguousarray(self.extra, np.bool_), 1.0, float(clearance), blocked, band, vertex, OFFSETS,
                    MOVE_DY, MOVE_DX, out)
        return out

    def vertices(self, cells: np.ndarray, vertex: np.ndarray) -> np.ndarray:
        """(K, 2) x, y net px of the path vertices of ``cells`` (K, 2) [row, col]."""
        return cells[:, ::-1] + 0.5 + OFFSETS[vertex[cells[:, 0], cells[:, 1]]]

    def segment_ok(self, a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
        """Whether the whole segment a-b (net px) keeps ``clearance`` net px from the source
        rows (the samples held to clearance + SAMPLE_PX / 2)."""
        return bool(_segment_ok(self.src, float(self.ratio), float(a[0]), float(a[1]), float(b[0]), float(b[1]),
                                float((clearance + SAMPLE_PX / 2) * self.ratio), SAMPLE_PX))


def net_rows(rows: np.ndarray) -> SourceRows:
    """The net px mask itself as the rows to keep clear of (no source raster: ratio 1)."""
    rows = np.ascontiguousarray(rows, np.bool_)
    return SourceRows(rows, 1.0, np.zeros(rows.shape, bool))


def shortcut(xy: np.ndarray, keep: np.ndarray, rows: SourceRows, clearance: float) -> np.ndarray:
    """Indices of the vertices of ``xy`` (M, 2) that stay when runs between them are replaced
    by straight segments keeping ``clearance`` net px from ``rows`` (and from its ``extra``
    pixels, checked on the net grid); every index in ``keep`` stays (the waypoints), and so
    do the first and the last. Between two kept vertices the farthest vertex a segment reaches
    is found by doubling, then bisection (O(log n) checks a vertex kept); a step of the path
    itself is always allowed (the search made only moves that keep the clearance,
    ``SourceRows.forbidden``)."""
    m = len(xy)
    if m <= 2:
        return np.arange(m)
    extra = net_rows(rows.extra) if rows.extra.any() else None

    def ok(i: int, j: int) -> bool:
        return rows.segment_ok(xy[i], xy[j], clearance) and (extra is None or extra.segment_ok(xy[i], xy[j], clearance))

    stops = np.unique(np.concatenate([[0, m - 1], np.asarray(keep, np.int64).ravel()]))
    out = [0]
    for a, b in zip(stops[:-1], stops[1:]):
        i = int(a)
        while i < b:
            good, step, bad = i + 1, 2, None
            while good < b:  # doubling: the farthest reachable vertex lies in [good, bad)
                cand = min(i + step, int(b))
                if ok(i, cand):
                    good, step = cand, step * 2
                else:
                    bad = cand
                    break
            if bad is not None:
                while bad - good > 1:
                    mid = (good + bad) // 2
                    if ok(i, mid):
                        good = mid
                    else:
                        bad = mid
            out.append(good)
            i = good
    return np.asarray(out, np.int64)
