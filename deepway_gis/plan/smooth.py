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

Guarantee: a segment is checked exactly (segment-to-square distances to the squares near
each piece of it, PIECE_PX long); the search's own moves are checked the same way
(``SourceRows.forbidden``). Where no shortcut fits, the grid path's own steps stay.

Frames: points are (x, y) net px (pixel i's centre at i + 0.5); the source mask's pixel j
spans [j, j + 1) src px, and src = net * ratio (the part's window origin at 0).

Implementation: small numba kernels (the exact check runs for every net cell near a row
and every sample of every candidate segment). A source much finer than the net px grid (a
drone raster: 17 src px per net px at 0.03 m) is read along each src px row's runs of row
pixels (``_runs``: a run's squares make one rectangle, and bisection finds a row's nearest
run), so a check costs the rows it looks at, not their pixels; a coarser one pixel by pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..jit import njit

PIECE_PX = 2.0  # a candidate segment is checked exactly in pieces this long (net px)
# a net cell whose centre is this many px beyond the clearance from every row pixel centre
# of the net mask (chamfer, times CHAMFER_SLACK) is clear without the exact check: each source
# row pixel lies within about 1.4 net px of a row pixel of the net mask
FAR_SLACK_PX = 2.0
CHAMFER_SLACK = 0.98  # OpenCV's 5x5 chamfer distance is within 2 % of the Euclidean one
# a source this many src px per net px or finer is checked along its row runs (``_runs``),
# a coarser one pixel by pixel: at 1 src px per net px the pixel scan is faster (satellite
# img1: moves' checks 5.4 against 6.8 ms), at 17 (a 0.03 m raster) the runs (35 against 14 ms)
RUNS_MIN_RATIO = 2.0


def _runs(mask: np.ndarray):
    """The runs of True pixels of each row of ``mask`` (h, w) bool: (ptr (h + 1,), starts,
    ends) int64; row i's runs are ptr[i]:ptr[i + 1], each the pixels [start, end) of the row,
    in order. A run's squares make one rectangle, [start, end] x [i, i + 1]: the distance to
    it is the distance to the nearest of its squares, and each row's nearest run to a point
    is found by bisection, so the exact checks below cost the rows they look at, not the
    pixels (a fine source raster: at 17 src px per net px, 35 rows against 1,000 px)."""
    mask = np.ascontiguousarray(mask, np.bool_)
    # bit-packed (8 px a byte, first px in the high bit, the row's last byte padded with 0):
    # a byte of 8 row or 8 free px is skipped whole (a 6,400 px square mask: 12 against 35 ms)
    packed = np.packbits(mask, axis=1)
    h = mask.shape[0]
    none = np.zeros(0, np.int64)
    n = _scan_runs(packed, mask.shape[1], False, none, none, none)
    ptr = np.zeros(h + 1, np.int64)
    starts = np.empty(n, np.int64)
    ends = np.empty(n, np.int64)
    _scan_runs(packed, mask.shape[1], True, ptr, starts, ends)
    return ptr, starts, ends


@njit
def _scan_runs(packed, w, fill, ptr, starts, ends):  # pragma: no cover
    """The number of runs of the bit-packed rows ``packed`` (h, ceil(w / 8)) uint8 (``_runs``);
    with ``fill``, also written: ptr (h + 1,), starts and ends (the number, int64)."""
    h, nb = packed.shape
    k = 0
    for i in range(h):
        if fill:
            ptr[i] = k
        prev = 0
        for byte in range(nb):
            b = packed[i, byte]
            if b == 0:
                if prev:
                    if fill:
                        ends[k] = byte * 8
                    k += 1
                    prev = 0
            elif b == 255:
                if not prev:
                    if fill:
                        starts[k] = byte * 8
                    prev = 1
            else:
                for bit in range(8):
                    v = (b >> (7 - bit)) & 1
                    if v != prev:
                        if v:
                            if fill:
                                starts[k] = byte * 8 + bit
                        else:
                            if fill:
                                ends[k] = byte * 8 + bit
                            k += 1
                        prev = v
        if prev:
            if fill:
                ends[k] = w
            k += 1
    if fill:
        ptr[h] = k
    return k


@njit
def _first_ending_after(ends, a, b, x):  # pragma: no cover
    """The first run k in [a, b) with ends[k] > x (b when none), by bisection: runs are
    disjoint and in order, so their ends are sorted."""
    lo, hi = a, b
    while lo < hi:
        mid = (lo + hi) // 2
        if ends[mid] > x:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit
def _near_runs(ptr, starts, ends, x, y, c2):  # pragma: no cover
    """``_near_px`` of the True pixels whose row runs are (ptr, starts, ends) (``_runs``)."""
    h = len(ptr) - 1
    c = math.sqrt(c2)
    best = c2
    for iy in range(max(int(math.floor(y - c)), 0), min(int(math.floor(y + c)) + 1, h)):
        dy = max(iy - y, y - (iy + 1), 0.0)
        if best - dy * dy <= 0.0 and dy > 0.0:
            continue
        a, b = ptr[iy], ptr[iy + 1]
        if a == b:
            continue
        k = _first_ending_after(ends, a, b, x)
        dx = math.inf
        if k < b:
            dx = max(starts[k] - x, 0.0)  # the run at or right of x
        if k > a:
            dx = min(dx, x - ends[k - 1])  # the run left of x (its end <= x)
        d2 = dx * dx + dy * dy
        if d2 < best:
            best = d2
            if d2 == 0.0:
                return 0.0
    return best


@njit
def _near_px(src, x, y, c2):  # pragma: no cover
    """The squared distance from (x, y) to the nearest True pixel's square of ``src`` (src px),
    or c2 when none lies closer than sqrt(c2); 0 inside or on a square."""
    h, w = src.shape
    c = math.sqrt(c2)
    best = c2
    for iy in range(max(int(math.floor(y - c)), 0), min(int(math.floor(y + c)) + 1, h)):
        dy = max(iy - y, y - (iy + 1), 0.0)
        rest = best - dy * dy
        if rest <= 0.0 and dy > 0.0:
            continue
        rx = math.sqrt(max(rest, 0.0))
        for ix in range(max(int(math.floor(x - rx)), 0), min(int(math.floor(x + rx)) + 1, w)):
            if src[iy, ix]:
                dx = max(ix - x, x - (ix + 1), 0.0)
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best = d2
                    if d2 == 0.0:
                        return 0.0
    return best


# Where a cell's centre is too close to the rows, the search may use another point of the
# cell instead (its vertex, ``SourceRows.blocked``): these offsets (net px), nearest first. A
# lane whose free width exceeds 2 C by less than a cell then has cells on its centre line
# wherever the grid's phase puts their centres (the grid loses lanes the exact vehicle planner
# drives, and a field resampled to another resolution keeps the lanes it had).
_STEPS = (0.0, 0.2, -0.2, 0.4, -0.4)
OFFSETS = np.array(sorted(((dx, dy) for dy in _STEPS for dx in _STEPS), key=lambda o: (o[0] ** 2 + o[1] ** 2, o)),
                   np.float64)  # OFFSETS[0] is (0, 0): the centre


@njit
def _blocked(rows, ratio, clearance, band_clearance, far, out, band, extra, offsets, vertex):  # pragma: no cover
    """out (H, W) bool |= the net cells none of whose points centre + ``offsets`` (net px)
    keeps ``clearance`` (src px) from every True pixel's square of the source rows, and
    ``clearance / ratio`` from every True pixel's square of ``extra`` (net px) when it is not
    the centre (both as ``SourceRows.kernel_rows``);
    vertex (H, W) int8 = the index of the first point that does (0: the centre); band (H, W)
    bool = the free cells whose centre is closer than ``band_clearance`` (src px) to a square
    of ``src``, or whose vertex is not their centre. Cells where ``far`` is True, or ``out``
    already, are skipped."""
    h, w = out.shape
    src, ptr, starts, ends, use_runs = rows
    extra_src = extra[0]  # on the net grid: pixel by pixel
    c2 = clearance * clearance
    b2 = band_clearance * band_clearance
    cn = clearance / ratio
    cn2 = cn * cn
    # no point of the cell lies farther than this from its centre (src px): a centre closer
    # to the rows than the clearance by more than it blocks the cell without trying the points
    # (the distance to the rows changes by at most the distance moved); most such cells lie in
    # the rows themselves
    reach = 0.0
    norms = np.empty(offsets.shape[0])  # each point's distance from the centre (src px)
    for k in range(offsets.shape[0]):
        norms[k] = math.sqrt(offsets[k, 0] ** 2 + offsets[k, 1] ** 2) * ratio
        reach = max(reach, norms[k])
    sh, sw = src.shape
    for i in range(h):
        for j in range(w):
            if out[i, j] or far[i, j]:
                continue
            y, x = (i + 0.5) * ratio, (j + 0.5) * ratio
            if reach < clearance and 0.0 <= y < sh and 0.0 <= x < sw and src[int(y), int(x)]:
                out[i, j] = True  # the centre in a row pixel (distance 0): blocked, as below
                continue
            d2 = _near_d2(src, ptr, starts, ends, use_runs, x, y, b2)
            if d2 >= b2:
                continue
            band[i, j] = True
            if d2 >= c2 and d2 > 0.0:
                continue
            if math.sqrt(d2) + reach < clearance:
                out[i, j] = True
                band[i, j] = False
                continue
            found = False
            d = math.sqrt(d2)
            for k in range(1, offsets.shape[0]):
                if d + norms[k] < clearance - 1e-9:
                    continue  # a point this near the centre lies closer than the clearance too
                xk = j + 0.5 + offsets[k, 0]
                yk = i + 0.5 + offsets[k, 1]
                if (_near_d2(src, ptr, starts, ends, use_runs, xk * ratio, yk * ratio, c2) >= c2
                        and _near_px(extra_src, xk, yk, cn2) >= cn2):
                    vertex[i, j] = k
                    found = True
                    break
            if not found:
                out[i, j] = True
                band[i, j] = False


@njit
def _segment_ok(rows, ratio, ax, ay, bx, by, clearance, step):  # pragma: no cover
    """Whether the whole segment a-b (net px) keeps ``clearance`` (src px) from every True
    pixel's square of ``rows`` (``SourceRows.kernel_rows``): exactly (``_segment_near``), in
    pieces of ``step`` net px at most (each piece looks only at the squares near it)."""
    n = max(1, int(math.ceil(math.hypot(bx - ax, by - ay) / step)))
    c2 = clearance * clearance
    src, ptr, starts, ends, use_runs = rows
    for k in range(n):
        t0 = k / n
        t1 = (k + 1) / n
        if _segment_near(src, ptr, starts, ends, use_runs,
                         (ax + t0 * (bx - ax)) * ratio, (ay + t0 * (by - ay)) * ratio,
                         (ax + t1 * (bx - ax)) * ratio, (ay + t1 * (by - ay)) * ratio, c2):
            return False
    return True


# the 8 moves of the grid search, in ``plan.astar``'s order
MOVE_DY = np.array([-1, -1, -1, 0, 0, 1, 1, 1], np.int64)
MOVE_DX = np.array([-1, 0, 1, -1, 1, -1, 0, 1], np.int64)


@njit
def _point_rect_d2(x, y, x0, y0, x1, y1):  # pragma: no cover
    """Squared distance from (x, y) to the rectangle [x0, x1] x [y0, y1]."""
    dx = max(x0 - x, x - x1, 0.0)
    dy = max(y0 - y, y - y1, 0.0)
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
def _slab(a, d, s0, s1, lo, hi):  # pragma: no cover
    """Clip the parameter range [lo, hi] of a + t d to the slab [s0, s1]; hi < lo: empty."""
    if d == 0.0:
        if a < s0 or a > s1:
            return 1.0, 0.0
        return lo, hi
    t0 = (s0 - a) / d
    t1 = (s1 - a) / d
    if t0 > t1:
        t0, t1 = t1, t0
    return max(lo, t0), min(hi, t1)


@njit
def _segment_hits_rect(ax, ay, bx, by, x0, y0, x1, y1):  # pragma: no cover
    """Whether the segment a-b meets the rectangle [x0, x1] x [y0, y1] (slab clipping)."""
    lo, hi = _slab(ax, bx - ax, x0, x1, 0.0, 1.0)
    if lo > hi:
        return False
    lo, hi = _slab(ay, by - ay, y0, y1, lo, hi)
    return lo <= hi


@njit(inline=True)
def _rect_near(ax, ay, bx, by, x0, y0, x1, y1, c2):  # pragma: no cover
    """Whether the rectangle [x0, x1] x [y0, y1] lies closer than sqrt(c2) to the segment a-b,
    exactly: the segment's ends, the rectangle's corners, and crossing."""
    if (_point_rect_d2(ax, ay, x0, y0, x1, y1) < c2 or _point_rect_d2(bx, by, x0, y0, x1, y1) < c2
            or _segment_hits_rect(ax, ay, bx, by, x0, y0, x1, y1)):
        return True
    for cy in (y0, y1):
        for cx in (x0, x1):
            if _point_segment_d2(cx, cy, ax, ay, bx, by) < c2:
                return True
    return False


@njit
def _segment_near_runs(ptr, starts, ends, w, ax, ay, bx, by, c2):  # pragma: no cover
    """``_segment_near_px`` of the True pixels of a mask of width ``w`` whose row runs are
    (ptr, starts, ends) (``_runs``): the squares a segment's c-neighbourhood can meet,
    as the rectangles their runs make there."""
    h = len(ptr) - 1
    c = math.sqrt(c2)
    ix0 = max(int(math.floor(min(ax, bx) - c)), 0)
    ix1 = min(int(math.floor(max(ax, bx) + c)) + 1, w)  # the squares [ix0, ix1) of each row
    for iy in range(max(int(math.floor(min(ay, by) - c)), 0), min(int(math.floor(max(ay, by) + c)) + 1, h)):
        b = ptr[iy + 1]
        k = _first_ending_after(ends, ptr[iy], b, ix0)
        y0, y1 = float(iy), iy + 1.0
        while k < b and starts[k] < ix1:
            x0, x1 = float(max(starts[k], ix0)), float(min(ends[k], ix1))
            k += 1
            if _rect_near(ax, ay, bx, by, x0, y0, x1, y1, c2):
                return True
    return False


@njit
def _segment_near_px(src, ax, ay, bx, by, c2):  # pragma: no cover
    """Whether a True pixel's square of ``src`` lies closer than sqrt(c2) to the segment a-b
    (src px; exact: the segment's ends, the squares' corners, and crossing)."""
    h, w = src.shape
    c = math.sqrt(c2)  # the squares a segment's c-neighbourhood can meet
    for iy in range(max(int(math.floor(min(ay, by) - c)), 0), min(int(math.floor(max(ay, by) + c)) + 1, h)):
        for ix in range(max(int(math.floor(min(ax, bx) - c)), 0), min(int(math.floor(max(ax, bx) + c)) + 1, w)):
            if not src[iy, ix]:
                continue
            if _rect_near(ax, ay, bx, by, float(ix), float(iy), ix + 1.0, iy + 1.0, c2):
                return True
    return False


@njit(inline=True)
def _near_d2(src, ptr, starts, ends, use_runs, x, y, c2):  # pragma: no cover
    """``_near_px`` of the rows (``SourceRows.kernel_rows``, unpacked)."""
    if use_runs:
        return _near_runs(ptr, starts, ends, x, y, c2)
    return _near_px(src, x, y, c2)


@njit(inline=True)
def _segment_near(src, ptr, starts, ends, use_runs, ax, ay, bx, by, c2):  # pragma: no cover
    """``_segment_near_px`` of the rows (``SourceRows.kernel_rows``, unpacked)."""
    if use_runs:
        return _segment_near_runs(ptr, starts, ends, src.shape[1], ax, ay, bx, by, c2)
    return _segment_near_px(src, ax, ay, bx, by, c2)


@njit
def _points_clear(rows, extra, has_extra, ratio, xs, ys, clearance, out):  # pragma: no cover
    """out[k] = whether the point (xs[k], ys[k]) net px lies on the net grid (``extra``'s
    shape) and keeps ``clearance`` net px from the source rows' squares (``rows``) and, with
    ``has_extra``, from the ``extra`` pixels' (both as ``SourceRows.kernel_rows``)."""
    src, ptr, starts, ends, use_runs = rows
    extra_src = extra[0]
    h, w = extra_src.shape
    c = clearance * ratio
    c2 = c * c
    cn2 = clearance * clearance
    for k in range(len(xs)):
        x, y = xs[k], ys[k]
        if not (0.0 <= x < w and 0.0 <= y < h):
            out[k] = False
            continue
        d2 = _near_d2(src, ptr, starts, ends, use_runs, x * ratio, y * ratio, c2)
        ok = d2 >= c2 and d2 > 0.0
        if ok and has_extra:
            e2 = _near_px(extra_src, x, y, cn2)
            ok = e2 >= cn2 and e2 > 0.0
        out[k] = ok


@njit
def _forbid(rows, ratio, clearance, extra, has_extra, blocked, band, vertex, offsets, dys, dxs,
            out):  # pragma: no cover
    """out (H, W) uint8 |= bit k where the move k (dys[k], dxs[k]) between two free net cells,
    one of them in ``band``, passes closer than ``clearance`` (src px) to a True pixel's square
    of the source ``rows``, or closer than ``clearance / ratio`` to one of the ``extra``
    pixels' (net px; both as ``SourceRows.kernel_rows``), exactly,
    from vertex to vertex (centre + offsets[vertex]); the move back (7 - k) is marked on the
    other cell. Moves between cells outside the band keep it by construction."""
    h, nw = blocked.shape
    src, ptr, starts, ends, use_runs = rows
    extra_src = extra[0]
    c2 = clearance * clearance
    cn = clearance / ratio
    cn2 = cn * cn
    for i in range(h):
        for j in range(nw):
            if blocked[i, j]:
                continue
            ax = j + 0.5 + offsets[vertex[i, j], 0]
            ay = i + 0.5 + offsets[vertex[i, j], 1]
            for k in range(4, 8):  # the other four are the same moves, from the other cell
                ni = i + dys[k]
                nj = j + dxs[k]
                if ni < 0 or ni >= h or nj < 0 or nj >= nw or blocked[ni, nj]:
                    continue
                if not (band[i, j] or band[ni, nj]):
                    continue
                bx = nj + 0.5 + offsets[vertex[ni, nj], 0]
                by = ni + 0.5 + offsets[vertex[ni, nj], 1]
                if (_segment_near(src, ptr, starts, ends, use_runs,
                                  ax * ratio, ay * ratio, bx * ratio, by * ratio, c2)
                        or (has_extra and _segment_near_px(extra_src, ax, ay, bx, by, cn2))):
                    out[i, j] |= np.uint8(1 << k)
                    out[ni, nj] |= np.uint8(1 << (7 - k))


def _kernel_rows(mask: np.ndarray, use_runs: bool) -> tuple:
    """``SourceRows.kernel_rows`` of a mask (H, W) bool."""
    mask = np.ascontiguousarray(mask, np.bool_)
    if use_runs:
        return (mask, *_runs(mask), True)
    none = np.zeros(0, np.int64)
    return mask, np.zeros(mask.shape[0] + 1, np.int64), none, none, False


@dataclass(frozen=True)
class SourceRows:
    """The rows the grid planner keeps its clearance from: ``src`` (h, w) bool, the source
    raster's row pixels (of the part planned, nodata not included), ``ratio`` src px per net
    px; ``extra`` (H, W) bool on the net grid: more obstacles kept clear of on that grid (the
    gaps bridged, nodata, ground outside the part)."""

    src: np.ndarray
    ratio: float
    extra: np.ndarray

    @cached_property
    def kernel_rows(self) -> tuple:
        """The source rows as the exact checks read them: (src, ptr, starts, ends, use_runs):
        the mask, and its row runs (``_runs``) where the source is finer than the net px grid
        by RUNS_MIN_RATIO or more (empty arrays otherwise, and use_runs False)."""
        return _kernel_rows(self.src, self.ratio >= RUNS_MIN_RATIO)

    @cached_property
    def kernel_extra(self) -> tuple:
        """The ``extra`` pixels (net px) as the exact checks read them (``kernel_rows``)."""
        return _kernel_rows(self.extra, False)

    def blocked(self, clearance: float, near_dist: np.ndarray, rescue: bool = True):
        """(blocked, vertex, band): blocked (H, W) bool, the net cells no point of which (centre
        + OFFSETS, with ``rescue``; else the centre only) keeps ``clearance`` net px from the
        source rows' squares and from the ``extra`` pixels' squares; vertex (H, W) int8, the
        OFFSETS index of the point a free cell's path vertex is at (0: its centre); band (H, W)
        bool, the free cells whose moves ``forbidden`` checks: centre closer than sqrt(C^2 +
        1/2) to the squares, or vertex off the centre. near_dist: distance (net px) from each
        cell to the net mask's rows (``plan.astar._distance``), which lie near every source
        row."""
        from .astar import grow_rows

        out = grow_rows(self.extra, clearance)
        far = CHAMFER_SLACK * near_dist - FAR_SLACK_PX >= math.sqrt(clearance**2 + 0.5)
        vertex = np.zeros(out.shape, np.int8)
        band = np.zeros(out.shape, np.bool_)
        _blocked(self.kernel_rows, float(self.ratio), float(clearance * self.ratio),
                 float(math.sqrt(clearance**2 + 0.5) * self.ratio), far, out, band,
                 self.kernel_extra, OFFSETS if rescue else OFFSETS[:1], vertex)
        return out, vertex, band

    def forbidden(self, clearance: float, blocked: np.ndarray, vertex: np.ndarray, band: np.ndarray) -> np.ndarray:
        """(H, W) uint8: bit k of a cell set where the grid search's move k (MOVE_DY, MOVE_DX)
        from it, between the vertices (``vertex``) of two free cells that both keep
        ``clearance`` net px (``blocked``: the cells that do not), passes closer to a source row
        pixel's square, or to an ``extra`` pixel's (a move that grazes a corner). Only moves
        touching a ``band`` cell are checked (exactly): a segment of length L whose ends are
        sqrt(C^2 + L^2 / 4) from a convex square keeps C from it all along."""
        out = np.zeros(blocked.shape, np.uint8)
        if not band.any():
            return out
        _forbid(self.kernel_rows, float(self.ratio), float(clearance * self.ratio),
                self.kernel_extra, bool(self.extra.any()),
                np.ascontiguousarray(blocked, np.bool_), band, vertex, OFFSETS, MOVE_DY, MOVE_DX, out)
        return out

    def vertices(self, cells: np.ndarray, vertex: np.ndarray) -> np.ndarray:
        """(K, 2) x, y net px of the path vertices of ``cells`` (K, 2) [row, col]."""
        return cells[:, ::-1] + 0.5 + OFFSETS[vertex[cells[:, 0], cells[:, 1]]]

    def segment_ok(self, a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
        """Whether the whole segment a-b (net px) keeps ``clearance`` net px from the source
        rows' squares (exactly, in pieces of PIECE_PX)."""
        return bool(_segment_ok(self.kernel_rows, float(self.ratio), float(a[0]), float(a[1]), float(b[0]), float(b[1]),
                                float(clearance * self.ratio), PIECE_PX))

    def points_clear(self, pts: np.ndarray, clearance: float) -> np.ndarray:
        """(K,) bool: whether each point (K, 2) net px lies on the net grid and keeps
        ``clearance`` net px from the source rows' squares and the ``extra`` pixels' (exactly)."""
        pts = np.asarray(pts, float).reshape(-1, 2)
        out = np.zeros(len(pts), np.bool_)
        _points_clear(self.kernel_rows, self.kernel_extra, bool(self.extra.any()), float(self.ratio),
                      np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), float(clearance), out)
        return out

    @cached_property
    def extra_rows(self) -> SourceRows | None:
        """The ``extra`` pixels as rows of their own (net px, ratio 1), None when there are none."""
        return net_rows(self.extra) if self.extra.any() else None

    def segment_clear(self, a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
        """``segment_ok`` against the source rows and the ``extra`` pixels both: what a path
        segment must keep (the grid planner's shortcuts, the vehicle planner's exact lanes)."""
        extra = self.extra_rows
        return self.segment_ok(a, b, clearance) and (extra is None or extra.segment_ok(a, b, clearance))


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
    def ok(i: int, j: int) -> bool:
        return rows.segment_clear(xy[i], xy[j], clearance)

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
    # the doubling assumes that a vertex beyond one out of reach is out of reach too, which a
    # path that narrows and widens again breaks: drop each vertex whose two neighbours see each
    # other (a jog the search kept in the sample field's narrowest lanes)
    fixed = set(stops.tolist())
    k = 1
    while k < len(out) - 1:
        if out[k] not in fixed and ok(out[k - 1], out[k + 1]):
            del out[k]
            k = max(k - 1, 1)
        else:
            k += 1
    return np.asarray(out, np.int64)
