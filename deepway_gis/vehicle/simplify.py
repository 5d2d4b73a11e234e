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

``greedy_mask`` (what ``simplify_indices`` runs) then takes each chord as long as it can be
from the start of every stretch between vertices that must stay, which comes close to the
fewest chords on arcs (Douglas-Peucker's halving needs up to twice as many); it leaves
zigzags to Douglas-Peucker. O(n log n) distances as well.

Frames: the points are in any metric frame (metres east/north, ``en``, for missions); the
tolerance is in the same unit.
"""

from __future__ import annotations

import numpy as np

TIE_REL = 1e-9  # distances this close (relative) to a range's maximum count as ties
# the greedy pass (``greedy_mask``) leaves a stretch alone where Douglas-Peucker keeps more
# than this share of its vertices (a zigzag: nothing to gain, and a Python step per vertex)
GREEDY_MAX_SHARE = 0.25
GREEDY_MAX_KEPT = 100_000  # nor a polyline whose Douglas-Peucker result is longer (~100 us a vertex)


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


def _chord_ok(x: np.ndarray, y: np.ndarray, i: int, j: int, tolerance: float) -> bool:
    """Whether every vertex strictly between i and j is within tolerance of the chord i-j."""
    if j - i < 2:
        return True
    d = _segment_distance(x[i + 1 : j].copy(), y[i + 1 : j].copy(), x[i], y[i], x[j], y[j])
    return bool(d.max() <= tolerance)


def _farthest(x: np.ndarray, y: np.ndarray, i: int, end: int, tolerance: float) -> int:
    """A vertex j > i, as far towards ``end`` as an exponential then binary search finds,
    whose chord from i keeps every vertex between within the tolerance (i + 1 always does).
    Costs O(k log k) distances for a chord of k vertices, whatever is left up to ``end``."""
    good, step = i + 1, 1
    while good < end and _chord_ok(x, y, i, min(good + step, end), tolerance):
        good, step = min(good + step, end), step * 2
    if good == end:
        return end
    bad = min(good + step, end)
    while bad - good > 1:
        m = (good + bad) // 2
        if _chord_ok(x, y, i, m, tolerance):
            good = m
        else:
            bad = m
    return good


def greedy_mask(points: np.ndarray, tolerance: float, keep: np.ndarray | None = None,
                dense_share: float = GREEDY_MAX_SHARE) -> np.ndarray:
    """``simplify_mask``, then each stretch between two vertices that must stay simplified
    again from its start, each chord as long as it can be (the farthest vertex whose chord
    keeps the ones between within the tolerance): an arc at the tolerance then gets close
    to the fewest chords, where Douglas-Peucker's halving can need up to twice as many
    (a 120-degree arc that needs a chord per 30 degrees: 8 of 15 degrees, then 5). A
    stretch where Douglas-Peucker keeps more than ``dense_share`` of the vertices (a
    zigzag) keeps its result, so the pass costs O(kept x log n) vertex checks; every
    removed vertex is still within the tolerance of its chord. The greedy result is taken
    only where it keeps fewer vertices."""
    mask = simplify_mask(points, tolerance, keep)
    points = np.asarray(points, float)
    n = len(points)
    if n <= 2 or not tolerance > 0 or mask.sum() > GREEDY_MAX_KEPT:
        return mask
    x, y = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    cuts = np.unique(np.concatenate([[0, n - 1], np.asarray(keep if keep is not None else [], int)]))
    for a, b in zip(cuts[:-1], cuts[1:]):
        kept = int(mask[a : b + 1].sum())
        if kept <= 2 or kept > dense_share * (b - a + 1):
            continue
        chosen = [int(a)]
        while chosen[-1] < b and len(chosen) < kept:
            chosen.append(_farthest(x, y, chosen[-1], int(b), tolerance))
        if chosen[-1] == b and len(chosen) < kept:
            mask[a + 1 : b] = False
            mask[chosen] = True
    return mask


def simplify_indices(points: np.ndarray, tolerance: float, keep: np.ndarray | None = None,
                     greedy: bool = True) -> np.ndarray:
    """Indices (sorted, int) of the vertices ``greedy_mask`` keeps (``simplify_mask``'s
    without ``greedy``)."""
    return np.flatnonzero((greedy_mask if greedy else simplify_mask)(points, tolerance, keep))
