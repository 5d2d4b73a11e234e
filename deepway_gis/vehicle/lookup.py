"""The vehicle planner's lookups of points in its drivable sub-cells, compiled (issue 17's speed).

The planner checks millions of points a field against its sub-cell grids: the samples of
every candidate turn (a turn of radius R > 0 is tried with up to 64 extensions, each with
six Dubins words), and the cross-sections of lanes. numpy spent most of that time making
index arrays and calling small functions; these loops compute the same points with the
same arithmetic and stop at a turn's first blocked sample.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import njit


@njit
def cell_flags(xs, ys, grid, cells_per_px, out):  # pragma: no cover
    """out[k] = the value of the cell of the (H, W) bool ``grid`` holding the point (xs[k],
    ys[k]) px, ``cells_per_px`` cells a px along each axis; False off the grid (and for NaN):
    ``turns.cell_flags`` in one pass, without its index arrays (the vehicle planner looks up
    millions of points a field)."""
    for k in range(len(xs)):
        out[k] = _in_cell(grid, cells_per_px, xs[k], ys[k])


@njit
def section_flags(base, normal, s, fine, factor, maybe, exact, labels, label, near_end, ok, cand):  # pragma: no cover
    """The points base[i] + s[j] * normal[i] (px) of a lane's cross-sections: ok[i, j] =
    whether the point lies in a drivable cell of ``fine`` (``factor`` cells a px) and, for
    ``label`` > 0 and stations i not ``near_end``, in that corridor of ``labels`` (its px
    clipped to the grid); the indices i * S + j of the points refused by ``fine`` alone go
    to ``cand`` (to be checked exactly): with ``exact`` 1 those in a cell of ``maybe``, with 2
    all of them, with 0 none. Returns how many did. The same arithmetic as numpy's broadcast
    of the points."""
    t_n, s_n = ok.shape
    lh, lw = labels.shape
    n = 0
    for i in range(t_n):
        for j in range(s_n):
            x = base[i, 0] + s[j] * normal[i, 0]
            y = base[i, 1] + s[j] * normal[i, 1]
            ok[i, j] = False
            if label > 0 and not near_end[i]:
                c = min(max(int(np.floor(x)), 0), lw - 1)
                r = min(max(int(np.floor(y)), 0), lh - 1)
                if labels[r, c] != label:
                    continue
            if _in_cell(fine, factor, x, y):
                ok[i, j] = True
            elif exact == 2 or (exact == 1 and _in_cell(maybe, factor, x, y)):
                cand[n] = i * s_n + j
                n += 1
    return n


@njit(inline=True)
def _in_cell(grid, cells_per_px, x, y):  # pragma: no cover
    c = np.floor(x * cells_per_px)  # float: NaN and infinities compare False
    r = np.floor(y * cells_per_px)
    h, w = grid.shape
    return 0.0 <= r < h and 0.0 <= c < w and grid[int(r), int(c)]


@njit
def first_free_turn(x0, y0, th0, kinds, directions, lengths, offsets, radius, steps, grid, cells_per_px):  # pragma: no cover
    """The index of the first turn from the pose (x0, y0, th0) whose samples, at most each of
    ``steps`` px apart in turn (``turns.sample``'s stations: the segment ends and an even
    spacing), all lie in True cells of ``grid`` (``cells_per_px`` a px), or -1. Turn k is
    the segments offsets[k] .. offsets[k + 1] - 1 of ``kinds``, ``directions`` and
    ``lengths``. Each turn stops at its first blocked sample."""
    r = radius if radius > 0 else 1.0
    for k in range(len(offsets) - 1):
        a, b = offsets[k], offsets[k + 1]
        nseg = b - a
        if nseg == 0:
            continue
        # the pose at each segment's start (``turns._advance_one``)
        sx = np.empty(nseg)
        sy = np.empty(nseg)
        sth = np.empty(nseg)
        ends = np.empty(nseg)
        x, y, th, total = x0, y0, th0, 0.0
        for i in range(nseg):
            sx[i], sy[i], sth[i] = x, y, th
            kind, d, u = kinds[a + i], directions[a + i], lengths[a + i]
            if kind == 0:
                x, y = x + d * u * math.cos(th), y + d * u * math.sin(th)
            else:
                dphi = kind * d * u / r
                cx, cy = x - kind * r * math.sin(th), y + kind * r * math.cos(th)
                x, y, th = cx + kind * r * math.sin(th + dphi), cy - kind * r * math.cos(th + dphi), th + dphi
            total += u
            ends[i] = total
        free = True
        for step in steps:
            n = max(int(np.ceil(total / step)), 1)
            delta = total / n
            i_lin, i_end, seg = 0, 0, 0
            last = -1.0
            while free and (i_lin <= n or i_end < nseg):
                # the next station: the smaller of the even spacing's and the segment ends'
                if i_lin <= n:
                    v = total if i_lin == n else (i_lin * delta if delta != 0 else (i_lin / n) * total)
                else:
                    v = np.inf
                e = ends[i_end] if i_end < nseg else np.inf
                if e < v:
                    u, i_end = e, i_end + 1
                else:
                    u = v
                    i_lin += 1
                    if e == v:
                        i_end += 1
                if u == last:
                    continue
                last = u
                while seg < nseg - 1 and ends[seg] < u:
                    seg += 1
                local = u - (ends[seg] - lengths[a + seg])
                kind, d = kinds[a + seg], directions[a + seg]
                px, py, pth = sx[seg], sy[seg], sth[seg]
                if kind == 0:
                    qx, qy = px + d * local * np.cos(pth), py + d * local * np.sin(pth)
                else:
                    dphi = kind * d * local / r
                    cx, cy = px - kind * r * np.sin(pth), py + kind * r * np.cos(pth)
                    qx, qy = cx + kind * r * np.sin(pth + dphi), cy - kind * r * np.cos(pth + dphi)
                if not _in_cell(grid, cells_per_px, qx, qy):
                    free = False
            if not free:
                break
        if free:
            return k
    return -1


@njit
def chords_free(a, b, t, grid, cells_per_px, out):  # pragma: no cover
    """out[k] = whether every point a[k] + t[j] * (b[k] - a[k]) (px; a, b (K, 2)) lies in a
    True cell of ``grid`` (``cells_per_px`` a px), stopping at the first that does not."""
    for k in range(a.shape[0]):
        dx, dy = b[k, 0] - a[k, 0], b[k, 1] - a[k, 1]
        free = True
        for j in range(len(t)):
            if not _in_cell(grid, cells_per_px, a[k, 0] + t[j] * dx, a[k, 1] + t[j] * dy):
                free = False
                break
        out[k] = free


@njit
def polyline_free(xy, s, step, grid, cells_per_px):  # pragma: no cover
    """Whether the polyline xy (K >= 2, 2) px, resampled at ``step`` px of arc length
    (``coverage._arc_resample``: s (K,) its cumulative arc length, > 0 at the end; the samples
    numpy's linspace and interp give), lies in True cells of ``grid`` (``cells_per_px`` a
    px) at every sample; stops at the first that does not."""
    k_n = len(s)
    total = s[k_n - 1]
    n = max(int(np.ceil(total / step)), 1)
    delta = total / n
    j = 0
    for i in range(n + 1):
        u = total if i == n else i * delta
        while j < k_n - 1 and s[j + 1] <= u:  # the last vertex at or before u
            j += 1
        if j == k_n - 1 or s[j] == u:
            x, y = xy[j, 0], xy[j, 1]
        else:
            x = (xy[j + 1, 0] - xy[j, 0]) / (s[j + 1] - s[j]) * (u - s[j]) + xy[j, 0]
            y = (xy[j + 1, 1] - xy[j, 1]) / (s[j + 1] - s[j]) * (u - s[j]) + xy[j, 1]
        if not _in_cell(grid, cells_per_px, x, y):
            return False
    return True
