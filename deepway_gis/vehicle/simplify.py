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

import math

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


# ``tangent_corners``: consecutive chords turning by less than this are treated as one line
# (their intersection is ill-conditioned); the vertex moves by the mean of their offsets
PARALLEL_SIN = math.sin(math.radians(0.5))
# a chord's dense points all lie on one side of it (a curve bending one way) when none is
# farther than this share of the tolerance on the other side
ONE_SIDE_SHARE = 0.02
# a vertex moves only where its new place stays this close (x the tolerance) to the curve
DEVIATION_SHARE = 1.05
# nor farther from where it was than this many of its longer chord (no item jumps along a lane)
MAX_MOVE_CHORDS = 0.5
ARC_OFFSET_MAX = 1.5  # the circle's offset is used only up to this many times the farthest sample's


def tangent_corners(points: np.ndarray, kept: np.ndarray, tolerance: float,
                    fixed: np.ndarray | None = None, whole: np.ndarray | None = None,
                    chords_as_they_are: np.ndarray | None = None,
                    not_back: np.ndarray | None = None,
                    not_forward: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The vertices kept of a simplified polyline moved onto the curve's tangent polygon:
    ((K', 2) positions, (K',) int: the place in ``kept`` each comes from), ``kept`` being
    sorted indices into ``points`` (n, 2), the dense polyline, first and last included.

    A chord between two kept vertices whose dense points between all lie on one side of it
    (a stretch of curve bending one way) is replaced by the line parallel to it that touches
    the curve: at the offset of the circle through the chord's ends and its farthest point
    (on an arc, its tangent at the middle of the chord's arc, however coarse the samples).
    Each kept vertex moves to where the lines of its two chords meet. On an arc of radius r
    the result is the arc's circumscribed polygon: arcs of radius r tangent to every two
    legs meet exactly at the tangent points, so a vehicle that drives the legs and joins
    them by arcs of r drives the arc itself. (The vertices on the arc, as the chords have
    them, need arcs of r / cos(a / 2) at a corner of a: a few per cent tighter than the
    curve, for every corner.) Where the curve turns by at most 1/r a unit length, arcs of r
    fit every corner (the tangent points lie between the corners). A chord with points on
    both sides keeps its line. A vertex between chords that bend opposite ways (an
    inflection) becomes two: where each chord's line meets the curve's tangent at the
    vertex (K' > K).

    Each vertex moves outwards of the curve (and along a straight where one meets a curve),
    by the chord's sagitta / cos(a / 2) at a corner of a. ``fixed`` (indices into
    ``points``) and the two ends do not move; nor does a vertex whose lines meet farther
    than DEVIATION_SHARE x the tolerance from the curve between its two neighbours, or
    farther from it than MAX_MOVE_CHORDS x its longer chord, or where a leg to or from it
    would run against its chord (the vertex then stays where it is). ``whole`` (indices into
    ``points``: lane ends, where a mission's commands go) may move but never become two.
    ``chords_as_they_are`` (K - 1,) bool: chords whose line stays through their two
    vertices (a lane's, whose gentle bends arcs of the radius fit on the chords: moved out,
    the first one's line runs off the lane's direction at its entry, and leaves the turn
    into it a leg of a few cm). ``not_back`` (indices into ``points``: lane exits) never
    move back along the chord that reaches them (the implement, switched off there, would
    stop short of the lane's end); they stay instead.
    ``not_forward`` (lane entries) likewise never move on along the chord that leaves them."""
    points = np.asarray(points, float)
    kept = np.asarray(kept, int)
    out = points[kept].copy()
    owner = np.arange(len(kept))
    if len(kept) < 3 or not tolerance > 0:
        return out, owner
    a, b = points[kept[:-1]], points[kept[1:]]
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    ok = length > 0
    u = np.zeros_like(d)
    u[ok] = d[ok] / length[ok, None]
    normal = np.column_stack([-u[:, 1], u[:, 0]])
    # signed offsets of every dense point from its chord (the chord's end points: 0)
    inner = np.diff(kept) + 1  # points of each chord, both ends included
    starts = np.concatenate([[0], np.cumsum(inner)[:-1]])
    idx = np.arange(inner.sum()) - np.repeat(starts, inner) + np.repeat(kept[:-1], inner)
    chord = np.repeat(np.arange(len(a)), inner)
    off = np.einsum("ij,ij->i", points[idx] - a[chord], normal[chord])
    hi, lo = np.maximum.reduceat(off, starts), np.minimum.reduceat(off, starts)
    eps = ONE_SIDE_SHARE * tolerance
    shift = np.where(lo >= -eps, hi, np.where(hi <= eps, lo, 0.0))
    shift[~ok] = 0.0
    # the farthest point is a sample, up to half a sample step from where the curve is
    # farthest: the circle through it and the chord's ends gives the curve's own offset
    # (exact on an arc, however coarse its samples)
    sign = np.where(shift >= 0, 1.0, -1.0)
    side = off * sign[chord]
    best = np.maximum.reduceat(side, starts)
    first = np.flatnonzero(side >= best[chord])
    first = first[np.concatenate([[True], chord[first][1:] != chord[first][:-1]])]
    o = np.abs(shift)
    x = np.einsum("ij,ij->i", points[idx[first]] - 0.5 * (a + b)[chord[first]], u[chord[first]])
    half = 0.5 * length
    with np.errstate(divide="ignore", invalid="ignore"):
        yc = (x * x + o * o - half * half) / (2 * o)
        h = yc + np.sqrt(half * half + yc * yc)
    good = (o > 0) & np.isfinite(h) & (h >= o) & (h <= ARC_OFFSET_MAX * o)
    shift = np.where(good, sign * h, shift)
    if chords_as_they_are is not None:
        shift[np.asarray(chords_as_they_are, bool)] = 0.0
    c = np.einsum("ij,ij->i", a, normal) + shift  # line j: normal_j . x = c_j
    moves = np.ones(len(kept), bool)
    moves[[0, -1]] = False
    if fixed is not None and len(fixed):
        moves &= ~np.isin(kept, np.asarray(fixed, int))
    moves[1:-1] &= ok[:-1] & ok[1:]
    split_not = np.zeros(len(kept), bool) if whole is None or not len(whole) else np.isin(kept, np.asarray(whole, int))
    back_not = (np.zeros(len(kept), bool) if not_back is None or not len(not_back)
                else np.isin(kept, np.asarray(not_back, int)))
    forward_not = (np.zeros(len(kept), bool) if not_forward is None or not len(not_forward)
                   else np.isin(kept, np.asarray(not_forward, int)))

    def meet(n0, c0, n1, c1):
        det = n0[0] * n1[1] - n0[1] * n1[0]
        if abs(det) < PARALLEL_SIN:
            return None
        return np.array([c0 * n1[1] - c1 * n0[1], n0[0] * c1 - n1[0] * c0]) / det

    def near(p, k) -> bool:  # p within the tolerance's share of the curve around kept vertex k
        if np.hypot(*(p - points[kept[k]])) > MAX_MOVE_CHORDS * max(length[k - 1], length[k]):
            return False  # (MAX_MOVE_CHORDS)
        seg = points[kept[k - 1] : kept[k + 1] + 1]
        dist = _segment_distance(np.full(len(seg) - 1, p[0]), np.full(len(seg) - 1, p[1]), seg[:-1, 0],
                                 seg[:-1, 1], seg[1:, 0], seg[1:, 1])
        return bool(dist.min() <= DEVIATION_SHARE * tolerance)

    extra: dict[int, np.ndarray] = {}  # k -> the second vertex an inflection at kept[k] becomes

    def last(k: int) -> np.ndarray:  # the last item kept vertex k became
        return extra.get(k, out[k])

    def forwards(p, q, direction) -> bool:  # the leg p -> q runs along its chord, not back
        return float((q - p) @ direction) > 0
    for k in np.flatnonzero(moves):
        n0, n1 = normal[k - 1], normal[k]
        # an inflection: the curve's tangent at the vertex (without the split, arcs of R did not
        # fit 181 corners of the R = 3 m sample mission, against 39)
        if shift[k - 1] * shift[k] < 0 and not split_not[k]:
            i = int(kept[k])
            t = points[min(i + 1, len(points) - 1)] - points[max(i - 1, 0)]
            if np.hypot(*t) > 0:
                t = t / np.hypot(*t)
                nv = np.array([-t[1], t[0]])
                cv = float(nv @ points[i])
                pa, pb = meet(n0, c[k - 1], nv, cv), meet(nv, cv, n1, c[k])
                if (pa is not None and pb is not None and near(pa, k) and near(pb, k)
                        and forwards(last(k - 1), pa, u[k - 1]) and forwards(pa, pb, t)
                        and forwards(pb, points[kept[k + 1]], u[k])):
                    out[k] = pa
                    extra[k] = pb
                    continue
        p = meet(n0, c[k - 1], n1, c[k])
        if p is None:
            p = out[k] + 0.5 * (shift[k - 1] * n0 + shift[k] * n1)
        if (near(p, k) and forwards(last(k - 1), p, u[k - 1]) and forwards(p, points[kept[k + 1]], u[k])
                and not (back_not[k] and float((p - points[kept[k]]) @ u[k - 1]) < 0)
                and not (forward_not[k] and float((p - points[kept[k]]) @ u[k]) > 0)):
            out[k] = p
    if extra:
        at = np.array(sorted(extra)) + 1
        out = np.insert(out, at, np.array([extra[k] for k in sorted(extra)]), axis=0)
        owner = np.insert(owner, at, np.array(sorted(extra)))
    return out, owner


STRAIGHT_RAD = 1e-5  # a dense vertex turning by less is on a straight (arcs' samples turn by 1e-3 or more)
LONG_SEGMENT_STEPS = 4.0  # a segment this many times the median one is a straight of its own


def curve_joints(points: np.ndarray, straight_rad: float = STRAIGHT_RAD) -> np.ndarray:
    """Indices (sorted) of the vertices of a dense polyline (n, 2) where a straight meets a
    curve, and where a curve's bend changes side (an inflection): the vertices a
    simplification for ``tangent_corners`` keeps, so that none of its chords holds a
    straight and a curve (whose farthest point lies at the joint, where the curve's tangent
    is not the chord's direction) or both sides of an inflection; and both ends of every
    segment over LONG_SEGMENT_STEPS x the median one (a straight drawn as one segment).
    Zero-length segments are skipped; a polyline of fewer than four distinct points has none."""
    points = np.asarray(points, float)
    if len(points) < 4:
        return np.zeros(0, int)
    step = np.diff(points, axis=0)
    distinct = np.concatenate([[True], np.hypot(step[:, 0], step[:, 1]) > 0])
    at = np.flatnonzero(distinct)  # the first of each run of coincident points
    if len(at) < 4:
        return np.zeros(0, int)
    v = np.diff(points[at], axis=0)
    heading = np.arctan2(v[:, 1], v[:, 0])
    turn = (np.diff(heading) + np.pi) % (2 * np.pi) - np.pi  # at vertices at[1:-1]
    curved = np.abs(turn) >= straight_rad
    side = np.sign(turn)
    inner = at[1:-1]
    joints = []
    # a curve's last (or first) vertex beside a straight: the straight's line runs through it
    change = np.flatnonzero(curved[1:] != curved[:-1])
    joints.append(inner[np.where(curved[change], change, change + 1)])
    # a curved vertex whose next curved vertex bends the other way
    both = curved[1:] & curved[:-1] & (side[1:] != side[:-1])
    joints.append(inner[np.flatnonzero(both) + 1])
    # both ends of a segment much longer than the path's usual step (a straight in one piece,
    # as a lane line often is, between two curves' samples)
    seg = np.hypot(v[:, 0], v[:, 1])
    long_ = np.flatnonzero(seg > LONG_SEGMENT_STEPS * np.median(seg))
    joints += [at[long_], at[long_ + 1]]
    return np.unique(np.concatenate(joints)).astype(int)


def legs_and_turns(legs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For the legs (L, 2) of a polyline (each one's vector, ``np.diff`` of its points): (L,)
    their lengths and (L - 1,) the turn (rad, 0 to pi) at each corner between two (a leg of
    no length heads along +x)."""
    heading = np.arctan2(legs[:, 1], legs[:, 0])
    return np.hypot(legs[:, 0], legs[:, 1]), np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)


def leg_fit(items: np.ndarray, radius: float) -> np.ndarray:
    """(K - 1,) for each leg of a polyline (K, 2): the length that arcs of ``radius`` tangent
    to the legs at its two corners take from it, over its length (> 1: they do not fit; a
    leg of no length: inf where a corner at it turns)."""
    length, turn = legs_and_turns(np.diff(np.asarray(items, float), axis=0))
    need = radius * np.tan(np.minimum(turn, np.pi * 0.999) / 2)
    need = np.concatenate([[0.0], need, [0.0]])
    take = need[:-1] + need[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(length > 0, take / np.where(length > 0, length, 1.0), np.where(take > 0, np.inf, 0.0))


def _corner_need(p0, p1, p2, radius: float) -> float:
    """``leg_fit``'s need at one corner p1 (of p0 -> p1 -> p2) in scalars: what an arc of
    ``radius`` there takes from each leg. (``drop_tight_corners`` weighs one corner at a
    time; numpy on 3-4 points made it 40 % slower on a path of 300 U-turns.)"""
    h0 = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
    h1 = math.atan2(p2[1] - p1[1], p2[0] - p1[0])
    turn = abs((h1 - h0 + math.pi) % (2 * math.pi) - math.pi)
    return radius * math.tan(min(turn, math.pi * 0.999) / 2)


def drop_tight_corners(points: np.ndarray, items: np.ndarray, kept: np.ndarray, movable: np.ndarray,
                       radius: float, tolerance: float) -> np.ndarray:
    """Which items (K,) bool stay after removing, where arcs of ``radius`` do not fit a leg
    (``leg_fit`` > 1: a short leg between two corners, as tangent polygons leave near lane
    ends), one of its two items when that makes the worst fit of the legs around it better
    and the leg replacing them keeps every dense point between (``points`` (n, 2), ``kept``
    (K,) the index of each item's vertex) within DEVIATION_SHARE x the tolerance. Only
    ``movable`` (K,) bool items go. The removal that improves most goes first (a heap; after
    each, only the removals around it are weighed again), so the cost is O(K log K)."""
    import heapq

    items = np.asarray(items, float)
    n = len(items)
    alive = np.ones(n, bool)
    if n < 4:
        return alive
    nxt = np.arange(1, n + 1)
    prv = np.arange(-1, n - 1)

    def fit(i: int) -> float:  # ``leg_fit`` of the leg from alive item i to the next alive one
        j = nxt[i]
        length = float(np.hypot(*(items[j] - items[i])))
        need = _corner_need(items[prv[i]], items[i], items[j], radius) if i > 0 else 0.0
        need += _corner_need(items[i], items[j], items[nxt[j]], radius) if j < n - 1 else 0.0
        return need / length if length > 0 else (np.inf if need > 0 else 0.0)

    def worst(legs) -> float:
        return max((fit(k) for k in legs if 0 <= k < n - 1), default=0.0)

    def gain(c: int) -> float | None:  # how much removing item c improves the legs around it
        if c <= 0 or c >= n - 1 or not movable[c] or not alive[c]:
            return None
        a, b = prv[c], nxt[c]
        before = worst((prv[a], a, c, b))
        if before <= 1.0:
            return None
        seg = points[kept[a] : kept[b] + 1]
        dist = _segment_distance(seg[:, 0].copy(), seg[:, 1].copy(), items[a][0], items[a][1], items[b][0],
                                 items[b][1])
        if dist.max() > DEVIATION_SHARE * tolerance:
            return None
        nxt[a], prv[b] = b, a
        try:
            after = worst((prv[a], a, b))
        finally:
            nxt[a], prv[b] = c, c
        return before - after if after < before else None

    bad = np.flatnonzero(leg_fit(items, radius) > 1.0)
    heap = []
    stamp = np.zeros(n, int)
    for c in np.unique(np.concatenate([bad, bad + 1])):
        g = gain(int(c))
        if g is not None:
            heap.append((-g, int(c), 0))
    heapq.heapify(heap)
    while heap:
        g, c, st = heapq.heappop(heap)
        if not alive[c] or st != stamp[c]:
            continue
        a, b = prv[c], nxt[c]
        nxt[a], prv[b] = b, a
        alive[c] = False
        # the removals around it are weighed again
        around, k = [], a
        for _ in range(3):
            if k <= 0:
                break
            around.append(k)
            k = prv[k]
        k = b
        for _ in range(3):
            if k >= n - 1:
                break
            around.append(k)
            k = nxt[k]
        for k in around:
            stamp[k] += 1
            g2 = gain(k)
            if g2 is not None:
                heapq.heappush(heap, (-g2, k, int(stamp[k])))
    return alive
