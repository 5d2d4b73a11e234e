"""Polyline simplification to a lateral tolerance, keeping given vertices (issue 17).

Douglas-Peucker, run breadth-first: every open index range of one level of the recursion is
handled by one set of numpy calls over all its interior vertices (distances to the range's
chord, the farthest vertex per range by ``reduceat``), so the Python work is one loop per
level, not per range. A range is accepted when none of its interior vertices is farther
than the tolerance from the chord (the segment between its end vertices); otherwise it is
split at its farthest vertex, ties broken towards the range's middle (a regular zigzag, the
classic quadratic case, then halves every time).

Cost: each level is O(n). Douglas-Peucker's depth is O(log n) on paths met in practice;
after ``2 log2(n) + 16`` levels (an adversarial path, e.g. a spiral whose farthest vertex is
always next to a range end) the remaining ranges are split at their middle instead, which
bounds the depth by about ``3 log2(n) + 16`` and the whole run by O(n log n). Every removed
vertex is within the tolerance of the segment that replaces it, whatever the split rule.

Frames: the points are in any metric frame (metres east/north, ``en``, for missions); the
tolerance is in the same unit.
"""

from __future__ import annotations

import numpy as np

TIE_REL = 1e-9  # distances this close (relative) to a range's maximum count as ties


def _segment_distance(px, py, ax, ay, bx, by) -> np.ndarray:
    """Distance of each point (px, py) to the segment (ax, ay)-(bx, by), all (K,) arrays;
    the distance to the point a where a = b."""
    abx, aby = bx - ax, by - ay
    apx, apy = px - ax, py - ay
    len2 = abx * abx + aby * aby
    t = apx * abx + apy * aby
    np.divide(t, len2, out=t, where=len2 > 0)
    t[len2 == 0] = 0.0
    np.clip(t, 0.0, 1.0, out=t)
    return np.hypot(apx - t * abx, apy - t * aby)


def simplify_mask(points: np.ndarray, tolerance: float, keep: np.ndarray | None = None) -> np.ndarray:
    """Which vertices of the polyline ``points`` (n, 2) stay: a bool mask (n,).

    The first and last vertex and every index in ``keep`` always stay (the polyline is cut
    there); every removed vertex lies within ``tolerance`` of the segment between the two
    kept vertices around it.
    """
    points = np.asarray(points, float)
    n = len(points)
    mask = np.zeros(n, bool)
    if n == 0:
        return mask
    if n <= 2 or not tolerance > 0:
        mask[:] = True
        return mask
    cuts = np.unique(np.concatenate([[0, n - 1], np.asarray(keep if keep is not None else [], int)]))
    if cuts[0] < 0 or cuts[-1] > n - 1:
        raise ValueError(f"keep indices outside 0..{n - 1}")
    x, y = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    mask[cuts] = True
    lo, hi = cuts[:-1], cuts[1:]
    balanced_after = 2 * int(np.ceil(np.log2(n))) + 16
    level = 0
    while True:
        open_ = hi - lo > 1
        lo, hi = lo[open_], hi[open_]
        if len(lo) == 0:
            return mask
        inner = hi - lo - 1
        starts = np.cumsum(inner) - inner
        # interior vertex indices of every open range, range after range
        idx = np.arange(inner.sum()) + np.repeat(lo + 1 - starts, inner)
        dist = _segment_distance(
            x[idx], y[idx], np.repeat(x[lo], inner), np.repeat(y[lo], inner),
            np.repeat(x[hi], inner), np.repeat(y[hi], inner),
        )
        dmax = np.maximum.reduceat(dist, starts)
        split = dmax > tolerance
        if level >= balanced_after:
            mid = (lo + hi) // 2
        else:
            # the farthest vertex, ties towards the middle of the range
            off_mid = np.abs(2 * idx - np.repeat(lo + hi, inner)).astype(float)
            off_mid[dist < np.repeat(dmax * (1 - TIE_REL), inner)] = np.inf
            best = np.minimum.reduceat(off_mid, starts)
            hit = np.flatnonzero(off_mid == np.repeat(best, inner))
            seg = np.searchsorted(starts, hit, side="right") - 1
            first = np.concatenate([[True], seg[1:] != seg[:-1]])
            mid = idx[hit[first]]  # one per range, in range order
        lo, hi, mid = lo[split], hi[split], mid[split]
        mask[mid] = True
        lo, hi = np.concatenate([lo, mid]), np.concatenate([mid, hi])
        level += 1


def simplify_indices(points: np.ndarray, tolerance: float, keep: np.ndarray | None = None) -> np.ndarray:
    """Indices (sorted, int) of the vertices ``simplify_mask`` keeps."""
    return np.flatnonzero(simplify_mask(points, tolerance, keep))
