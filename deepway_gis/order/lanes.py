"""Stage ``order``: row angle, waypoint refinement, A/B groups, lanes and the A-B-B-A order.

Frames: every point array here is in the pixel frame of the mask it is ordered on (``net px``
when called by the pipeline): x = column, y = row, continuous, the centre of pixel index i at
i + 0.5. Angles are radians in that frame (x right, y down); a row direction is taken modulo pi.
``mask`` is (H, W) bool, True = crop row.

The pipeline follows the paper ("Waypoint Refinement and Path Generation", Alg. 1) and adds
what curved, contour-following fields need:

1. ``row_angle``: progressive probabilistic Hough transform; the orientations of the segments
   are averaged as doubled angles weighted by length (a mean modulo pi). When it fails (few or
   inconsistent segments, or far from the structure tensor, as on dense rows where Hough
   finds lines across the rows) the structure tensor of the whole mask gives the angle.
   ``RowDirections`` gives the direction where each waypoint is, from the same tensor
   smoothed over a few row spacings, so rows that bend are followed.
2. ``row_spacing``: median distance between successive rows along the row normal.
3. Groups: a waypoint is in group A when the rows it opens lie ahead of it along the local
   row direction (oriented like the global one), in group B when they lie behind it. This is
   a local test, so it holds on curved fields where one global projection does not.
4. DBSCAN (eps in row spacings) splits each group into clusters of neighbouring lane ends.
   Inside each cluster the waypoints are sorted by projection on the local row normal, and
   the paper's refinement counts the rows crossed between consecutive points: none while
   they are closer than half a spacing along the normal is a duplicate (the more confident
   one stays); k > 1 rows crossed where the points are k spacings apart along the normal
   means k - 1 missing waypoints, inserted evenly between them.
5. Lanes (the free corridor between two adjacent rows): the connected components of the
   free space inside the field (rows with their holes closed along the row direction; the
   field is the rows closed with a disc of two spacings, which shuts the lanes' ends). Each
   waypoint is given the first lane met walking inward from it, and the A and the B of one
   lane are paired; this follows the free space, so it works however the rows bend. A lane
   with one end found gets the other at the far end of its corridor; a waypoint with no lane
   is paired with the B it reaches without crossing a row, nearest along the normal.
6. Blocks: the connected components of the field. The lanes of a block are sorted across
   the field: every cluster of step 4 lists its lane ends in order, and the lanes are sorted
   topologically under those orders (ties: projection on the global normal), so one angle
   error across a long field does not mix lanes. They are driven A-B-B-A; each connection
   between two lanes on the same side is checked for row crossings (more than one, with the
   lanes more than 1.5 spacings apart, means lanes in between have no waypoints: reported).
   Blocks are driven one after the other, each entered at its end nearest to where the
   previous one was left.

Nothing here raises on a strange field: what cannot be ordered is reported in
``OrderedWaypoints.left_out``.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..rows.direction import (DEFAULT_SPACING_PX, RowDirections, _doubled_mean, _spacing_from_points, _unit,
                              gradients, row_angle)
from .cluster import dbscan
from ..config import DEFAULT, Config
from ..rows.geometry import count_crossings
from ..rows.geometry import close_gaps, field_region, inward_sign, sample_at
from ..types import GROUP_A, GROUP_B, Detections, OrderedWaypoints

# Measured (bench, perturbed ground truth): placing the other end of a lane joined to another
# through a hole raises CS on synthetic straight 0.994 -> 1.000 and curved 0.996 -> 0.997, but
# on the 6 px satellite fields (img26, img92) the extra ends are mislabelled neighbours.
MIN_MERGED_SPACING_PX = 8.0
# Bs tried for each A by the chord pairing (the nearest along the normal within half a
# spacing): a clean field has one there, two or three where ends are duplicated.
CHORD_CANDIDATES = 8


def _refine_side(
    xy: np.ndarray, conf: np.ndarray, normal: np.ndarray, rows: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """Refine one cluster of one group: sort along the normal, drop duplicates, insert gaps.

    xy (N, 2) px; normal (2,) unit. Returns the refined (M, 2) xy and (M,) conf (0 for
    inserted points), sorted along the normal.
    """
    order = np.argsort(xy @ normal, kind="stable")
    xy, conf = xy[order], conf[order]
    if len(xy) < 2:
        return xy, conf
    crossed = count_crossings(rows, xy[:-1], xy[1:])
    same_lane = (crossed == 0) & (np.abs(np.diff(xy @ normal)) < 0.5 * spacing)
    chain = np.concatenate([[0], np.cumsum(~same_lane)])  # runs of duplicates share an id
    best = np.lexsort((-conf, chain))  # by chain, most confident first
    keep = np.zeros(len(xy), bool)
    keep[best[np.concatenate([[True], chain[best][1:] != chain[best][:-1]])]] = True
    xy, conf = xy[keep], conf[keep]
    if len(xy) < 2:
        return xy, conf
    crossed = count_crossings(rows, xy[:-1], xy[1:])
    lanes_apart = np.rint(np.abs(np.diff(xy @ normal)) / spacing).astype(int)
    parts_xy, parts_conf = [xy[:1]], [conf[:1]]
    for i in range(len(xy) - 1):
        # The mask and the geometry must agree: ragged rows crossed at a shallow angle give
        # extra edges, and a step in the headland gives a large gap with few rows crossed.
        k = int(lanes_apart[i]) if crossed[i] >= lanes_apart[i] else 1
        if k > 1:
            f = np.arange(1, k)[:, None] / k
            parts_xy.append(xy[i] + f * (xy[i + 1] - xy[i]))
            parts_conf.append(np.zeros(k - 1))
        parts_xy.append(xy[i + 1 : i + 2])
        parts_conf.append(conf[i + 1 : i + 2])
    return np.concatenate(parts_xy), np.concatenate(parts_conf)


class _Field:
    """The mask's geometry the ordering needs: lanes, blocks, directions (pixel frame)."""

    def __init__(self, mask: np.ndarray, angle: float, spacing: float, grads: tuple):
        self.mask = mask
        self.angle = angle
        self.spacing = spacing
        self.u = _unit(angle)
        self.n = _unit(angle + np.pi / 2)
        self.dirs = RowDirections(mask, spacing, grads)
        self.rows = close_gaps(mask, angle, spacing)
        # Share of row pixels in a square of one spacing: sampled on a grid half a spacing
        # apart it still sees every row, however thin.
        size = int(spacing) | 1
        self.density = cv2.blur(self.rows.astype(np.float32), (size, size))
        self.rows_dil = cv2.dilate(self.rows.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        field = field_region(self.rows, spacing)
        self.n_blocks, self.blocks = cv2.connectedComponents(field.astype(np.uint8), connectivity=8)
        free = (field & ~self.rows).astype(np.uint8)
        self.n_lanes, self.lanes, self.lane_stats, _ = cv2.connectedComponentsWithStats(free, connectivity=4)

    def directions(self, xy: np.ndarray) -> np.ndarray:
        """Local row direction (N, 2) unit vectors, oriented like the global one."""
        u = _unit(self.dirs.angles(xy))
        return np.where((u @ self.u)[:, None] < 0, -u, u)

    def lane_of(self, xy: np.ndarray, inward: np.ndarray) -> np.ndarray:
        """Lane label of each point (0 = none): the first lane pixel met walking from the
        point inward (inward (N, 2) unit) for up to three spacings; failing that, the lane
        pixel nearest to the point moved half a spacing inward, within 0.6 spacings."""
        t = np.arange(0.0, 3.0 * self.spacing, 0.5)
        ray = sample_at(self.lanes, xy[:, None, :] + t[None, :, None] * inward[:, None, :])
        hit = ray > 0
        first = ray[np.arange(len(xy)), np.argmax(hit, axis=1)]
        q = xy + 0.5 * self.spacing * inward
        r = max(2, int(round(0.6 * self.spacing)))
        dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
        offs = np.stack([dx.ravel(), dy.ravel()], axis=1).astype(float)
        labels = sample_at(self.lanes, q[:, None, :] + offs[None])
        dist = np.where(labels > 0, np.hypot(offs[:, 0], offs[:, 1])[None], np.inf)
        best = np.argmin(dist, axis=1)
        rows = np.arange(len(q))
        near = np.where(np.isfinite(dist[rows, best]), labels[rows, best], 0)
        return np.where(hit.any(axis=1), first, near)

    def lane_pixels(self, label: int) -> np.ndarray:
        """(P, 2) pixel-centre coordinates of one lane."""
        x, y, w, h, _ = self.lane_stats[label]
        rr, cc = np.nonzero(self.lanes[y : y + h, x : x + w] == label)
        return np.stack([cc + x + 0.5, rr + y + 0.5], axis=1)

    def far_end(self, label: int, p: np.ndarray) -> np.ndarray | None:
        """The end of lane ``label`` away from p (2,): the mean of its pixels within half a
        spacing of the farthest one; None when the lane is shorter than two spacings or the
        rows go on beyond that point (the corridor is a fragment cut off by touching rows)."""
        pix = self.lane_pixels(label)
        d = np.linalg.norm(pix - p, axis=1)
        if d.max() < 2 * self.spacing:
            return None
        end = pix[d >= d.max() - 0.5 * self.spacing].mean(axis=0)
        u = self.directions(end[None])
        out = u if float((end - p) @ u[0]) > 0 else -u  # leaving the lane at this end
        if inward_sign(self.rows_dil, end[None], -out, self.spacing)[0] < 0:
            return None  # rows go on past it: a fragment of a lane, not its end
        return end

    def block_at(self, xy: np.ndarray) -> np.ndarray:
        return sample_at(self.blocks, xy)


def _pt(xy: np.ndarray) -> str:
    """A position in a note, tagged (``types.net_position``) so that the pipeline can give it
    in the raster's CRS and in lon/lat (``pipeline.place_positions``)."""
    from ..types import net_position

    return net_position(xy)


@dataclass(frozen=True)
class Lane:
    """One lane: its A and B ends (px), their confidences (0 = placed by refinement), the
    lane's label in ``LaneMap.labels`` (0 = none) and the refined-waypoint index of each end
    (-1 for an end placed at a lane's far end)."""

    a: np.ndarray
    b: np.ndarray
    conf_a: float
    conf_b: float
    label: int
    ia: int
    ib: int


@dataclass(frozen=True)
class LaneMap:
    """The lanes the ordering found, for the planner.

    labels: (H, W) int32, the lane corridor each pixel belongs to (0 = none: rows, headland,
    outside); boxes: (n_labels, 4) int, [x, y, width, height] of each label's pixels;
    lane_label: (L,) int, the label of each lane in driving order (0 = paired without a
    corridor); spacing: the row spacing in px. lines: the centre line (K >= 2, 2) px of each
    label's corridor, label k at k - 1, traced along it however it bends (the corridors'
    ordering; empty from the clusters', which has none).
    """

    labels: np.ndarray
    boxes: np.ndarray
    lane_label: np.ndarray
    spacing: float
    lines: tuple = ()

    def lane_lines(self) -> tuple:
        """The corridor's centre line of each lane in driving order (None: no corridor)."""
        return tuple(self.lines[k - 1] if 0 < k <= len(self.lines) else None for k in np.asarray(self.lane_label, int))


def order_waypoints(mask: np.ndarray, detections: Detections, config: Config = DEFAULT,
                    spacing_px: float | None = None) -> OrderedWaypoints:
    """Refine, group and order waypoints into the A-B-B-A driving order.

    mask (H, W) bool, True = row, in the frame of ``detections`` (net px). Returns the
    waypoints in driving order, two per lane; what could not be ordered is described in
    ``left_out``. Never raises on a strange field.
    """
    return order_field(mask, detections, config, spacing_px)[0]


def order_field(
    mask: np.ndarray, detections: Detections, config: Config = DEFAULT, spacing_px: float | None = None
) -> tuple[OrderedWaypoints, LaneMap]:
    """``order_waypoints`` and the lane corridors it found (what ``plan`` drives through).

    spacing_px: the field's row spacing in the mask's px, measured once by the pipeline (or
    given with --row-spacing); None measures it here with the same estimator
    (``rows.spacing.estimate_row_spacing``), else from the points."""
    mask = np.asarray(mask, bool)
    xy = np.asarray(detections.xy, float).reshape(-1, 2)
    conf = np.asarray(detections.conf, float).reshape(-1)
    no_lanes = LaneMap(np.zeros(mask.shape, np.int32), np.zeros((1, 4), int), np.zeros(0, int), DEFAULT_SPACING_PX)
    if len(xy) < 2:
        return _empty([f"too few waypoints to order ({len(xy)})"]), no_lanes
    grads = gradients(mask)
    angle = row_angle(mask, config, grads)
    if angle is None:
        return _empty(["the mask holds no rows"]), no_lanes
    from ..rows.spacing import measured_spacing_px  # rasterio: imported when needed

    spacing = spacing_px or measured_spacing_px(mask) or _spacing_from_points(xy) or DEFAULT_SPACING_PX
    fld = _Field(mask, angle, spacing, grads)

    u = fld.directions(xy)
    group = np.where(inward_sign(fld.density, xy, u, spacing) > 0, GROUP_A, GROUP_B)
    xy, conf, group, chain = _refine(fld, xy, conf, group, config)

    u = fld.directions(xy)
    inward = np.where((group == GROUP_A)[:, None], u, -u)
    labels = fld.lane_of(xy, inward)
    lanes, notes, ignored = _pair(fld, xy, conf, group, labels)
    if not lanes:
        # (the detections no lane took stay "ignored", as in a plan with lanes: 47 of them on
        # an inverted mask were listed as lanes left out, with lanes_left_out 0)
        return _empty(notes + ["no lane has both ends"], ignored), no_lanes
    wps, lane_label = _drive(fld, lanes, chain, notes)
    return replace(wps, ignored=ignored), LaneMap(fld.lanes, fld.lane_stats[:, :4], lane_label, spacing)


def _empty(notes: list[str], ignored: list[str] | None = None) -> OrderedWaypoints:
    z = np.zeros(0, int)
    return OrderedWaypoints(np.zeros((0, 2)), np.zeros(0), z, z.copy(), left_out=notes, ignored=list(ignored or []))


def _refine(fld: _Field, xy, conf, group, config: Config):
    """DBSCAN clusters per group, then the edge-count refinement inside each cluster.

    Returns the refined xy, conf, group and chain (the cluster id of each point; the points
    of a chain are consecutive and sorted across the rows).
    """
    out_xy, out_conf, out_group, out_chain = [], [], [], []
    eps = config.dbscan_eps_spacings * fld.spacing
    # One DBSCAN for both groups: the group is a third coordinate far beyond eps.
    clusters = dbscan(np.column_stack([xy, group * 1e6]), eps, config.dbscan_min_samples)
    noise = clusters < 0
    clusters[noise] = clusters.max() + 1 + np.arange(noise.sum())
    u_all = fld.directions(xy)
    for c in np.unique(clusters):
        member = clusters == c
        u = u_all[member]
        ang, _ = _doubled_mean(np.arctan2(u[:, 1], u[:, 0]), np.ones(len(u)))
        normal = _unit(ang + np.pi / 2)
        normal = normal if normal @ fld.n >= 0 else -normal
        r_xy, r_conf = _refine_side(xy[member], conf[member], normal, fld.rows, fld.spacing)
        out_xy.append(r_xy)
        out_conf.append(r_conf)
        out_group.append(np.full(len(r_conf), group[member][0]))
        out_chain.append(np.full(len(r_conf), len(out_chain)))
    return tuple(np.concatenate(a) for a in (out_xy, out_conf, out_group, out_chain))


def match_1d(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost matching of min(len(a), len(b)) pairs under the cost |a_i - b_j| (1-D).

    The same optimum as ``scipy.optimize.linear_sum_assignment`` on that cost matrix (a test
    compares them), without importing scipy.optimize (0.6 s at start-up): on a line some
    optimal matching keeps the order, so a dynamic programme over the two sorted lists finds
    it in O(len(a) len(b)). Returns (ra, rb), indices into a and b, sorted by ra.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) > len(b):
        rb, ra = match_1d(b, a)
        order = np.argsort(ra)
        return ra[order], rb[order]
    m, n = len(a), len(b)
    pa, pb = np.argsort(a, kind="stable"), np.argsort(b, kind="stable")
    sa, sb = a[pa], b[pb]
    cost = np.full((m + 1, n + 1), np.inf)
    cost[0, :] = 0.0
    for i in range(1, m + 1):
        for j in range(i, n + 1):
            cost[i, j] = min(cost[i, j - 1], cost[i - 1, j - 1] + abs(sa[i - 1] - sb[j - 1]))
    ra, rb = [], []
    i, j = m, n
    while i > 0:
        if j > i and cost[i, j] == cost[i, j - 1]:
            j -= 1
            continue
        ra.append(pa[i - 1])
        rb.append(pb[j - 1])
        i, j = i - 1, j - 1
    ra, rb = np.array(ra[::-1], int), np.array(rb[::-1], int)
    order = np.argsort(ra)
    return ra[order], rb[order]


def _pair(fld: _Field, xy, conf, group, labels) -> tuple[list[Lane], list[str], list[str]]:
    """Pair A and B ends into lanes: same lane label first, then by chord (straight rows).
    Returns the lanes, notes on what was left out and notes on the detections ignored."""
    lanes, notes = [], []
    proj = xy @ fld.n
    used = np.zeros(len(xy), bool)
    for lab in np.unique(labels[labels > 0]):
        ia = np.nonzero((labels == lab) & (group == GROUP_A))[0]
        ib = np.nonzero((labels == lab) & (group == GROUP_B))[0]
        used[ia] = True  # ends beyond the pairs are duplicates inside one lane
        used[ib] = True
        if len(ia) and len(ib):
            ra, rb = match_1d(proj[ia], proj[ib])
            pairs = list(zip(ia[ra], ib[rb]))
            for i, j in pairs:
                lanes.append(Lane(xy[i], xy[j], conf[i], conf[j], int(lab), int(i), int(j)))
            lanes += _merged_lanes(fld, xy, conf, group, proj, pairs, np.setdiff1d(np.concatenate([ia, ib]), pairs), lab)
            continue
        known = ia if len(ia) else ib
        i = int(known[np.argmax(conf[known])])
        end = fld.far_end(int(lab), xy[i])
        if end is None:  # a fragment of a lane: let the chord pairing try
            used[known] = False
        elif group[i] == GROUP_A:
            lanes.append(Lane(xy[i], end, conf[i], 0.0, int(lab), i, -1))
        else:
            lanes.append(Lane(end, xy[i], 0.0, conf[i], int(lab), -1, i))
    rest, left = _pair_by_chord(fld, xy, conf, group, used)
    lanes, ignored = _take_inferred_ends(fld, xy, conf, group, lanes + rest, left)
    return lanes, notes, ignored


def _merged_lanes(fld: _Field, xy, conf, group, proj, pairs, rest, lab: int) -> list[Lane]:
    """Lanes for the ends a corridor holds beyond its pairs.

    An end within half a spacing (along the normal) of a paired end of its group is a
    duplicate. One farther away belongs to another lane joined to this corridor through a
    hole in a row: its other end is placed by moving the nearest pair's vector onto it
    (neighbouring lanes run alike), with confidence 0. Not below MIN_MERGED_SPACING_PX,
    where such an end is more often a neighbour's end given the wrong corridor.
    """
    out = []
    if fld.spacing < MIN_MERGED_SPACING_PX:
        return out
    for k in rest:
        side = [(i if group[k] == GROUP_A else j, j if group[k] == GROUP_A else i) for i, j in pairs]
        gap = [abs(proj[k] - proj[mine]) for mine, _ in side]
        mine, other = side[int(np.argmin(gap))]
        if min(gap) < 0.5 * fld.spacing:
            continue
        end = xy[k] + xy[other] - xy[mine]
        if group[k] == GROUP_A:
            out.append(Lane(xy[k], end, conf[k], 0.0, lab, int(k), -1))
        else:
            out.append(Lane(end, xy[k], 0.0, conf[k], lab, -1, int(k)))
    return out


def _pair_by_chord(fld: _Field, xy, conf, group, used) -> tuple[list[Lane], list[int]]:
    """Pair the waypoints no lane label took: an A with the B it reaches crossing no row,
    nearest along the normal (straight rows). Returns the lanes and the waypoints left.

    Only the CHORD_CANDIDATES Bs nearest along the normal, within half a spacing, are tried
    for each A, so the chords checked are O(N_A), not N_A x N_B (a noisy mask gives thousands
    of unpaired ends; every pair used to be sampled at once)."""
    ia = np.nonzero(~used & (group == GROUP_A))[0]
    ib = np.nonzero(~used & (group == GROUP_B))[0]
    lanes, left_a = [], []
    paired_b = np.zeros(len(ib), bool)
    if len(ia) and len(ib):
        cand, dn = _chord_candidates(xy[ia] @ fld.n, xy[ib] @ fld.n, 0.5 * fld.spacing)
        rows, cols = np.nonzero(cand >= 0)
        crossed = count_crossings(fld.rows, xy[ia[rows]], xy[ib[cand[rows, cols]]])
        dn[rows[crossed > 0], cols[crossed > 0]] = np.inf
        for r in range(len(ia)):  # greedy in A order, as the nearest free B along the normal
            ok = (cand[r] >= 0) & np.isfinite(dn[r])
            ok[ok] = ~paired_b[cand[r][ok]]
            if not ok.any():
                left_a.append(int(ia[r]))
                continue
            best = np.flatnonzero(ok)[np.lexsort((cand[r][ok], dn[r][ok]))[0]]
            j = int(cand[r, best])
            paired_b[j] = True
            lanes.append(Lane(xy[ia[r]], xy[ib[j]], conf[ia[r]], conf[ib[j]], 0, int(ia[r]), int(ib[j])))
    else:
        left_a = [int(i) for i in ia]
    return lanes, left_a + [int(i) for i in ib[~paired_b]]


def _chord_candidates(pa: np.ndarray, pb: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """For each A (its position ``pa`` along the normal), the indices into ``pb`` of its at
    most CHORD_CANDIDATES nearest Bs strictly within ``reach``, and their distances; (N_A,
    CHORD_CANDIDATES) each, -1 and inf where there are fewer."""
    k = CHORD_CANDIDATES
    order = np.argsort(pb, kind="stable")
    sorted_b = pb[order]
    centre = np.searchsorted(sorted_b, pa)
    pos = centre[:, None] + np.arange(-k, k)[None, :]  # the k on each side hold the k nearest
    inside = (pos >= 0) & (pos < len(pb))
    pos = np.clip(pos, 0, len(pb) - 1)
    dist = np.where(inside, np.abs(sorted_b[pos] - pa[:, None]), np.inf)
    dist[dist >= reach] = np.inf
    pick = np.argsort(dist, axis=1, kind="stable")[:, :k]
    dn = np.take_along_axis(dist, pick, axis=1)
    cand = np.where(np.isfinite(dn), order[np.take_along_axis(pos, pick, axis=1)], -1)
    return cand, dn


def _take_inferred_ends(fld: _Field, xy, conf, group, lanes: list[Lane], left: list[int]) -> tuple[list[Lane], list[str]]:
    """A waypoint no pairing took that lies within a spacing of a lane end the planner placed
    itself (at the corridor's far end, for a lane with one detected end) becomes that end; the
    rest are reported. Returns the lanes and one note per waypoint still unused."""
    lanes = list(lanes)
    notes = []
    for i in left:
        best, best_d = -1, fld.spacing
        for k, lane in enumerate(lanes):
            inferred = lane.ia < 0 if group[i] == GROUP_A else lane.ib < 0
            if inferred:
                d = float(np.linalg.norm((lane.a if group[i] == GROUP_A else lane.b) - xy[i]))
                if d <= best_d:
                    best, best_d = k, d
        if best < 0:
            side, other = ("A", "B") if group[i] == GROUP_A else ("B", "A")
            notes.append(f"waypoint {_pt(xy[i])} ({side}): no lane and no {other} end to pair with")
            continue
        lane = lanes[best]
        if group[i] == GROUP_A:
            lanes[best] = Lane(xy[i], lane.b, conf[i], lane.conf_b, lane.label, i, lane.ib)
        else:
            lanes[best] = Lane(lane.a, xy[i], lane.conf_a, conf[i], lane.label, lane.ia, i)
    return lanes, notes


def _sort_lanes(idx: np.ndarray, lanes: list[Lane], chain: np.ndarray, key: np.ndarray) -> list[int]:
    """Lanes ``idx`` of one block in order across the field.

    Each refined cluster (chain) lists its lane ends sorted across the rows, near each other,
    so the angle barely matters there; every two consecutive ends of a chain say which lane
    comes first. The lanes are sorted topologically under these constraints, ties and
    conflicts broken by ``key`` (projection on the global normal)."""
    pos = {int(i): k for k, i in enumerate(idx)}
    end_lane = {}
    for li in idx:
        for e in (lanes[li].ia, lanes[li].ib):
            if e >= 0:
                end_lane[e] = int(li)
    succ = {int(i): set() for i in idx}
    indeg = {int(i): 0 for i in idx}
    for c in np.unique(chain):
        seq = [end_lane[e] for e in np.nonzero(chain == c)[0] if e in end_lane]
        for p, q in zip(seq[:-1], seq[1:]):
            if p != q and q not in succ[p]:
                succ[p].add(q)
                indeg[q] += 1
    out: list[int] = []
    ready = [(key[pos[i]], i) for i in indeg if indeg[i] == 0]
    heapq.heapify(ready)
    left = set(indeg)
    while left:
        if not ready:  # a cycle: take the lowest key among what is left
            i = min(left, key=lambda j: key[pos[j]])
            indeg[i] = 0
            ready.append((key[pos[i]], i))
        _, i = heapq.heappop(ready)
        if i not in left:
            continue
        left.discard(i)
        out.append(i)
        for q in succ[i]:
            indeg[q] -= 1
            if indeg[q] == 0 and q in left:
                heapq.heappush(ready, (key[pos[q]], q))
    return out


def _drive(fld: _Field, lanes: list[Lane], chain: np.ndarray, notes: list[str]):
    """Sort lanes across each block and lay them out A-B-B-A, block after block.

    Returns the OrderedWaypoints and the lane label of each driven lane."""
    a = np.array([lane.a for lane in lanes])
    b = np.array([lane.b for lane in lanes])
    mid = 0.5 * (a + b)
    block = np.maximum(fld.block_at(a + 0.5 * fld.spacing * fld.directions(a)), fld.block_at(mid))
    blocks = []
    for blk in np.unique(block):
        idx = np.nonzero(block == blk)[0]
        blocks.append(np.array(_sort_lanes(idx, lanes, chain, mid[idx] @ fld.n), int))
    out_xy, out_conf, out_group, out_lane, lane_label, starts = [], [], [], [], [], []
    pos = None
    while blocks:
        options = []
        for k, idx in enumerate(blocks):
            for seq in (idx, idx[::-1]):
                for start_a in (True, False):
                    first = a[seq[0]] if start_a else b[seq[0]]
                    gap = 0.0 if pos is None else float(np.linalg.norm(first - pos))
                    options.append((gap, -len(seq), k, start_a, seq))
        _, _, k, start_a, seq = min(options, key=lambda o: o[:4])
        blocks.pop(k)
        starts.append(len(out_xy))
        for j, li in enumerate(seq):
            lane = lanes[li]
            ends = [(lane.a, lane.conf_a, GROUP_A), (lane.b, lane.conf_b, GROUP_B)]
            for p, c, g in ends if (j % 2 == 0) == start_a else ends[::-1]:
                out_xy.append(p)
                out_conf.append(c)
                out_group.append(g)
                out_lane.append(len(lane_label))
            lane_label.append(lane.label)
        pos = out_xy[-1]
    xy = np.array(out_xy)
    group = np.array(out_group, int)
    notes = notes + _check_turns(fld, xy, group, starts)
    wps = OrderedWaypoints(xy, np.array(out_conf, float), group, np.array(out_lane, int), left_out=notes)
    return wps, np.array(lane_label, int)


def _check_turns(fld: _Field, xy: np.ndarray, group: np.ndarray, starts: list[int]) -> list[str]:
    """The paper's check of intra-group connections: a turn between two lanes on the same
    side that crosses more than one row skips the lanes in between. ``starts``: index of
    each block's first waypoint (the moves between blocks are not turns)."""
    turn = group[1:] == group[:-1]
    turn[np.asarray(starts[1:], int) - 1] = False
    same = np.nonzero(turn)[0]
    if len(same) == 0:
        return []
    crossed = count_crossings(fld.rows, xy[same], xy[same + 1])
    apart = np.abs((xy[same + 1] - xy[same]) @ fld.n) > 1.5 * fld.spacing
    return [
        f"{crossed[k] - 1} lane(s) between {_pt(xy[i])} and {_pt(xy[i + 1])} have no waypoints and are not driven"
        for k, i in enumerate(same)
        if crossed[k] > 1 and apart[k]
    ]
