"""A coverage path a vehicle of given clearance and turning radius can drive (issue 17).

Frames: every point is in the planner's pixel frame (``net px`` in the pipeline): x =
column, y = row, continuous, pixel i's centre at i + 0.5. Lengths (clearance, radius,
tolerance) are px of that frame; the caller converts metres with the field's one scale
value (issue 10).

The drivable area is ``turns.drivable``: cells whose every point keeps the clearance from
every row pixel's edges, inside the mapped area. Nothing here ever searches with a smaller
clearance: a lane or turn that does not fit is left out and reported.

- Lanes: each lane (two ordered waypoints of one lane id) gets a centre line: the straight
  segment between its ends when it is drivable (2 vertices), else an A* path through free
  cells of the lane's corridor (``plan.Grid`` built on the non-drivable cells, its cost
  pulling the path to the middle of the free space) smoothed by a Gaussian along its arc
  length (sigma one row spacing, halved until the smoothed line is drivable). An end inside
  the grown rows (the clearance reaches past a row's tip) is moved outwards along the lane
  until it is drivable, by at most one row spacing.
- Turns: ``turns.plan_turn`` from the pose leaving one lane to the pose entering the next
  (Dubins forward; Reeds-Shepp when reversing is allowed; with radius 0, the straight line
  or an A* path, since the vehicle pivots on the spot).
- Order: the lanes are taken in the order ``order`` gave (A-B-B-A), each entered at the end
  nearer the vehicle. When the turn to the next lane does not fit (2R above the spacing and
  no room for a bulb turn), the following lanes are tried, nearest first, then the lanes
  skipped behind, nearest first: a skip-row pattern (0, 2, 4, 6, 3, 5, 1 for seven lanes
  and one skipped row) that comes back for the skipped lanes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..order.lanes import LaneMap
from ..rows.geometry import oriented_between
from ..types import OrderedWaypoints, PlannedPath
from . import turns
from .lookup import chords_free, polyline_free, section_flags
from .simplify import DEVIATION_SHARE, legs_and_turns, simplify_indices

STRAIGHT_SHIFT_SPACINGS = 0.125  # a straight lane's centre line may shift this much across
FIT_TRIM = 0.1  # share of a search path left out at each end when fitting a straight lane
SAMPLE_STEP_PX = 0.25  # spacing of the collision-check samples along lanes and turns
# a lane line's corners may need this much more of their legs than exact arcs of R take (a
# line resampled every px and smoothed: its discrete corners over-state the curvature a bit)
RADIUS_SLACK = 1.05
# headland turns are planned on arcs this much wider than the turning radius: the missions'
# items lie on their tangent polygon (``export.mission.write_missions``), where arcs of the
# radius itself then fit every corner with this margin, not exactly (a follower that checks
# each corner's arc against its legs, in floating point, would refuse half of them)
TURN_RADIUS_SLACK = 1.02
RADIUS_SMOOTH = (0.25, 0.5, 1.0, 2.0)  # a lane line too sharp for R: Gaussian sigmas tried, in R
RADIUS_EXACT_TOLERANCE_PX = 0.25  # ... its chords, where they are kept exactly at the clearance
STRAIGHT_BATCH = 16  # shifted straight lines checked at once
STRAIGHT_PRECHECK = 8  # shifted straight lines are first checked every this many samples
# a pivot turn searched on sub-cells (when the px cells drivable all over hold no path):
# only between ends at most 6 spacings apart, in their box grown by 2 spacings
PIVOT_FINE_SPACINGS = 6.0
PIVOT_MARGIN_SPACINGS = 2.0
# lanes tried from where the vehicle is before the rest are left out (each try costs searches)
LANE_TRIES = 8
MAX_BACKTRACKS = 64  # lanes taken back, in all, when the vehicle reaches no further lane
INSERT_TRIES = 4  # a lane the sequence left out is tried after the steps nearest its ends
HEADING_REACH_SPACINGS = 1.0  # a lane end's heading: its chord over this many spacings
# straight runs out of / into a lane around a turn, in R: up to 8 R (a lane beside a short
# row, or rows of ragged length; the sample field's need up to ~6 R)
EXTEND_RADII = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0)
EXTEND_MIN_SPACINGS = 0.125  # ... whose unit is at least this many row spacings
# a lane's medial polyline (where no straight line fits): cross-sections this far apart (px)
# and this far either side of the line between its ends (spacings)
MEDIAL_STEP_PX = 1.0
MEDIAL_HALF_SPACINGS = 0.5
MEDIAL_MAX_VERTICES = 10  # more: the lane is too tight to drive smoothly (each is a mission item)
# a curved lane's medial polyline (``_medial_along``): its search path, smoothed over this many
# spacings (sigma), is the reference the cross-sections are taken along
MEDIAL_REF_SPACINGS = 0.25
# a lane too thin for cross-sections (``_fine_lane``): its sub-cells' own path, searched within
# this many spacings of its search path
FINE_TUBE_SPACINGS = 0.5
EXACT_SKEW_PX = 1.0  # ``_straight_near``'s exact check: end shifts this close to each other
# ``_medial`` checked exactly: stations without a drivable run may be skipped over at most
# this many row spacings in a row (a pinch); longer, the lane is closed
MEDIAL_SKIP_SPACINGS = 0.5
EXACT_ACROSS_SUBSTEPS = 4  # ``_medial`` checked exactly: cross-section points per sub-cell
# a point that keeps the clearance C exactly from the source rows' squares lies in a sub-cell
# that keeps C - 2 sqrt(2) sub-cells from the covered rows (the sub-cell's diagonal, and a
# covered row sub-cell's: it overlaps a row pixel); one more for the covering's rounding.
# The sub-cells at that clearance (``CoveragePlanner.maybe``) are the only ones whose points
# are worth checking exactly (``_ok``)
MAYBE_SLACK_SUBCELLS = 2 * np.sqrt(2) + 1


@dataclass(frozen=True)
class VehiclePath:
    """A drivable coverage path, px.

    xy (M, 2): the polyline; keep: vertex indices that must stay vertices (lane ends, cusps);
    lanes (K, 3) int: [lane id, first vertex, last vertex] of each lane driven, in order;
    reverse (M,) bool: vertex i is reached driving in reverse (from vertex i - 1);
    waypoints: the ordered waypoints of the lanes driven, in driving order (each lane's entry
    end, then its exit end);
    lanes_total, lanes_planned, left_out, missed: as in ``PlannedPath``.
    """

    xy: np.ndarray
    keep: np.ndarray
    lanes: np.ndarray
    reverse: np.ndarray
    waypoints: OrderedWaypoints
    lanes_total: int
    lanes_planned: int
    left_out: list[str] = field(default_factory=list)
    missed: tuple[tuple[int, np.ndarray, str], ...] = ()
    corridors: tuple = ()
    ordered: OrderedWaypoints | None = None  # the ordering's waypoints of every lane (``PlannedPath.ordered``)

    def planned(self) -> PlannedPath:
        return PlannedPath(self.xy, self.waypoints, self.lanes_total, self.lanes_planned, list(self.left_out),
                           tuple(sorted({int(lane) for lane in self.lanes[:, 0]})), self.missed, self.corridors,
                           self.ordered)


def _arclength(xy: np.ndarray) -> np.ndarray:
    """(K,) the cumulative arc length of the polyline xy (K, 2) at each vertex."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def _arc_resample(xy: np.ndarray, step: float) -> np.ndarray:
    """The polyline resampled at ``step`` px of arc length (ends kept)."""
    s = _arclength(xy)
    if s[-1] == 0:
        return xy[:1]
    u = np.linspace(0.0, s[-1], max(int(np.ceil(s[-1] / step)), 1) + 1)
    return np.column_stack([np.interp(u, s, xy[:, 0]), np.interp(u, s, xy[:, 1])])


def _smooth(xy: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing (sigma in samples) with both ends pinned: odd reflection about
    each end keeps the ends and any straight stretch unchanged."""
    r = int(np.ceil(3 * sigma))
    if r < 1 or len(xy) < 3:
        return xy
    r = min(r, len(xy) - 1)
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    head = 2 * xy[0] - xy[r:0:-1]
    tail = 2 * xy[-1] - xy[-2 : -r - 2 : -1]
    padded = np.concatenate([head, xy, tail])
    out = np.column_stack([np.convolve(padded[:, i], k, mode="valid") for i in range(2)])
    out[0], out[-1] = xy[0], xy[-1]
    return out


def _straight_fit(xy: np.ndarray) -> np.ndarray:
    """The segment (2, 2) along the principal axis of the middle of the points (FIT_TRIM
    of them left out at each end), from the projection of the first point to that of the
    last: a straight lane's centre line from its search path (trimmed: a lane end detected
    beside the lane makes the path hook round a row's tip)."""
    k = int(FIT_TRIM * len(xy))
    mid = xy[k : len(xy) - k] if len(xy) - 2 * k >= 2 else xy
    c = mid.mean(axis=0)
    _, _, vt = np.linalg.svd(mid - c, full_matrices=False)
    u = vt[0]
    return c + np.outer([(xy[0] - c) @ u, (xy[-1] - c) @ u], u)


def fits_radius(line: np.ndarray, radius: float) -> bool:
    """Whether a car of turning radius ``radius`` (px) can drive the polyline (K, 2) as
    straight legs joined by arcs of that radius tangent to both legs at each corner: a
    corner turning by d needs R tan(d / 2) of each of its legs, and a leg must hold what its
    two corners need (RADIUS_SLACK of it). A corner of 170 deg or more (a reversal) never fits."""
    v = np.diff(np.asarray(line, float).reshape(-1, 2), axis=0)
    length = np.hypot(v[:, 0], v[:, 1])
    v = v[length > 1e-9]
    if len(v) < 2:
        return True
    length, turn = legs_and_turns(v)
    if np.any(turn >= np.radians(170.0)):
        return False
    need = radius * np.tan(turn / 2)
    return bool(np.all(np.concatenate([[0.0], need]) + np.concatenate([need, [0.0]]) <= RADIUS_SLACK * length + 1e-6))


def _dense(xy: np.ndarray) -> np.ndarray:
    return _arc_resample(xy, SAMPLE_STEP_PX) if len(xy) > 1 else xy


def _dense_free(xy: np.ndarray, free: turns.DrivableArea) -> bool:
    """``turns.collision_free(_dense(xy), free)``: the same samples, compiled
    (``lookup.polyline_free``), stopping at the first blocked one."""
    xy = np.ascontiguousarray(xy, float).reshape(-1, 2)
    if len(xy) > 1:
        s = _arclength(xy)  # (the samples of ``_arc_resample``)
        if s[-1] > 0:
            return bool(polyline_free(xy, s, float(SAMPLE_STEP_PX), free.fine, float(free.factor)))
        xy = xy[:1]
    return turns.collision_free(xy, free)


def _end_heading(line: np.ndarray, reach: float) -> tuple[float, float]:
    """Headings (rad) of the polyline at its start and at its end, from chords of ``reach``."""
    seg = np.hypot(*np.diff(line, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    reach = min(reach, s[-1])
    i = min(int(np.searchsorted(s, reach)), len(line) - 1)
    j = max(int(np.searchsorted(s, s[-1] - reach)) - 1, 0)
    d0, d1 = line[i] - line[0], line[-1] - line[j]
    return float(np.arctan2(d0[1], d0[0])), float(np.arctan2(d1[1], d1[0]))


def _chords_free(a: np.ndarray, b: np.ndarray, t: np.ndarray, free: turns.DrivableArea) -> np.ndarray:
    """(K,) bool: whether every point a[k] + t * (b[k] - a[k]) (a, b (K, 2) px; t (S,)) lies
    in a drivable sub-cell of ``free`` (``lookup.chords_free``)."""
    out = np.empty(len(a), bool)
    if len(a):
        chords_free(np.ascontiguousarray(a, float), np.ascontiguousarray(b, float), np.ascontiguousarray(t, float),
                    free.fine, float(free.factor), out)
    return out


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of each run of True in a 1-D bool array."""
    return _row_runs(np.asarray(flags, bool)[None, :])[0]


def _row_runs(flags: np.ndarray) -> list[list[tuple[int, int]]]:
    """``_runs`` of each row of a 2-D bool array, from the rows' runs the grid's exact
    clearance reads (``plan.smooth._runs``: [start, end) each)."""
    from ..plan.smooth import _runs as row_runs

    ptr, starts, ends = (v.tolist() for v in row_runs(flags))
    last = [e - 1 for e in ends]
    return [list(zip(starts[a:b], last[a:b])) for a, b in zip(ptr[:-1], ptr[1:])]


def _runs_as(entry: np.ndarray, line: np.ndarray) -> bool:
    """Whether ``entry`` is ``line`` driven the way it runs (not reversed)."""
    return bool(np.array_equal(entry[0], line[0]))


def _exit_distance(line: np.ndarray, other: np.ndarray) -> float:
    """How far the end of ``line`` is from the nearer end of ``other`` (px)."""
    return float(min(np.hypot(*(other[0] - line[-1])), np.hypot(*(other[-1] - line[-1]))))


def _free_at(p: np.ndarray, free: np.ndarray) -> bool:
    return turns.collision_free(np.asarray(p, float).reshape(1, 2), free)


def _outwards(p: np.ndarray, away: np.ndarray, free: turns.DrivableArea, reach: float) -> np.ndarray | None:
    """``p`` moved along the unit vector ``away`` to the first drivable point within
    ``reach`` px (the clearance covers a row's tip); else the drivable sub-cell centre
    nearest to p within reach / 2 (a lane end detected beside the lane's axis); or None."""
    for t in np.arange(0.0, reach + 1e-9, 0.5):
        q = p + t * away
        if _free_at(q, free):
            return q
    f = free.factor
    r = int(np.ceil(reach / 2 * f))
    cy, cx = int(np.floor(p[1] * f)), int(np.floor(p[0] * f))
    y0, x0 = max(cy - r, 0), max(cx - r, 0)
    win = free.fine[y0 : cy + r + 1, x0 : cx + r + 1]
    ys, xs = np.nonzero(win)
    if len(ys) == 0:
        return None
    pts = np.column_stack([(xs + x0 + 0.5) / f, (ys + y0 + 0.5) / f])
    d = np.hypot(*(pts - p).T)
    k = int(np.argmin(d))
    return pts[k] if d[k] <= reach / 2 else None


def _line_cells(xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(K, 2) [row, col] of the pixels the polyline xy (net px) passes, sampled every
    quarter px, in order, inside ``shape``."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    d = np.diff(xy, axis=0)
    n = np.maximum(1, np.ceil(4 * np.hypot(d[:, 0], d[:, 1])).astype(np.int64))
    seg = np.repeat(np.arange(len(d)), n)
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + 1  # 1 .. n of each segment
    t = k * np.repeat(1.0 / n, n)  # as np.linspace(0, 1, n + 1)[1:] computes it, the end exact
    t[k == n[seg]] = 1.0
    cells = np.floor(np.vstack([xy[:1], xy[:-1][seg] + t[:, None] * d[seg]])[:, ::-1]).astype(int)
    cells = np.clip(cells, 0, np.array(shape) - 1)
    keep = np.concatenate([[True], np.any(np.diff(cells, axis=0) != 0, axis=1)])
    return cells[keep]


class CoveragePlanner:
    """Plans lanes and turns on one drivable grid (see the module docstring)."""

    def __init__(self, free: turns.DrivableArea, spacing: float, radius: float, reverse: bool,
                 centre_cost: float, weight: float, free_curved: turns.DrivableArea | None = None,
                 clear=None, clearance: float = 0.0, maybe: turns.DrivableArea | None = None):
        from ..plan.astar import Grid

        self.exact = free  # for straight pieces: the mission keeps them exactly
        # the source raster's rows (``plan.smooth.SourceRows``, net px frame) and the clearance
        # (px): a lane no drivable sub-cells hold may still keep the clearance exactly from
        # them and from their ``extra`` pixels (gaps bridged, nodata): a straight one's chord
        # (``_straight_near``), any lane tried again point by point (``lane_line``); None: the
        # sub-cells decide alone
        self.clear = clear
        self.clearance = float(clearance)
        # the sub-cells that may hold a point keeping the clearance exactly (mapped or not,
        # MAYBE_SLACK_SUBCELLS closer to the rows than ``free``): a point outside them is
        # not checked exactly (``_ok``); None: every point the sub-cells refuse outside the
        # source rows is
        self.maybe = maybe
        # while a lane the sub-cells refuse is tried again (``lane_line``): the points they
        # refuse are checked exactly against ``clear`` (``_ok``)
        self._exact_points = False
        self._searches: dict = {}  # ``_searched``
        self.free = free if free_curved is None else free_curved  # curves, simplified later
        self.spacing = float(spacing)
        self.radius = float(radius)
        self.reverse = bool(reverse)
        self.weight = float(weight)
        # the A* grid's obstacles are the non-drivable cells, and only them: no fallback
        # with a smaller clearance exists
        self.grid = Grid(~free.coarse(), 0.0, centre_cost, self.spacing)
        self._grid_args = (centre_cost, self.spacing)
        self._strict = None
        self.lane_reason = "no centre line keeps the clearance"  # (``lane_line``)
        # the turns planned, by their two poses: the lane sequence asks for the same turn again
        # after each backtrack and in its second pass (img113 of satellite_curved_dev: 555
        # turns asked, 279 different, 2.8 of its 10.6 s in the repeats); a turn depends on the
        # poses and the drivable area only
        self._turns: dict = {}
        # ids of the lane lines checked against the exact area (``_medial_line``): every
        # vertex of them is a mission vertex (a simplification would move them)
        self.exact_lines: set[int] = set()
        # the turns that drive an exact lane line back (``_back_out``), by id (held, so that no
        # id is reused): their first this many body points (that line's vertices) are mission
        # vertices too
        self.kept_heads: dict[int, tuple[turns.Turn, int]] = {}

    def fine_search(self, p: np.ndarray, q: np.ndarray, margin: float) -> np.ndarray | None:
        """An A* path (K, 2) px from point p to point q through drivable sub-cells of the
        curves' area, inside the box around p and q grown by ``margin`` px, or None: drivable
        as it is by a vehicle that pivots (radius 0). The search runs on the sub-cells of
        that box only, so it costs the box, not the field."""
        from ..plan.astar import Grid

        f = self.free.factor
        h, w = self.free.fine.shape
        lo = np.floor((np.minimum(p, q) - margin) * f).astype(int).clip(0, [w, h])
        hi = np.ceil((np.maximum(p, q) + margin) * f).astype(int).clip(0, [w, h])
        win = self.free.fine[lo[1] : hi[1], lo[0] : hi[0]]
        if win.size == 0:
            return None
        grid = Grid(~win, 0.0, self._grid_args[0], self._grid_args[1] * f)
        origin = lo / f
        cells = grid.segment((p - origin) * f, (q - origin) * f, self.weight)
        if cells is None:
            return None
        xy = np.vstack([p, (cells[:, ::-1] + 0.5) / f + origin, q])
        return xy if _dense_free(xy, self.free) else None

    def lane_line(self, p, q, lanes, label: int) -> np.ndarray | None:
        """A drivable centre line (K, 2) px from lane end p to lane end q, or None; None too
        for a line that runs mostly along other lanes' corridors (``plan.astar.in_other_lane``:
        the lane is closed and the line drives a neighbour, not the lane). For a vehicle
        of turning radius R > 0 the line's corners also fit arcs of R (``fits_radius``),
        else it is smoothed until they do (``_within_radius``); ``lane_reason`` says why a
        lane got no line."""
        self.lane_reason = "no centre line keeps the clearance"
        line = self._lane_line_any(p, q, lanes, label)
        if line is not None and self.radius > 0 and not fits_radius(line, self.radius):
            # (the middle of a lane's drivable sub-cells, in the fewest chords, zig-zagged by
            # 28-44 deg every 0.25-1.2 m where a lane narrows: no car of R = 3 m follows that;
            # an independent simulator's audit)
            line = self._within_radius(line)
            if line is None:
                self.lane_reason = "no centre line within the turning radius keeps the clearance"
        return line

    def _within_radius(self, line: np.ndarray) -> np.ndarray | None:
        """``line`` smoothed (Gaussian along it, sigma R/4 to 2R) until its corners fit arcs
        of R and it stays in the drivable area of curves (simplified to the tolerance later),
        or None."""
        dense = _arc_resample(line, 1.0)
        smoothed = [_smooth(dense, k * self.radius) for k in RADIUS_SMOOTH]
        for smooth in smoothed:
            if fits_radius(smooth, self.radius) and _dense_free(smooth, self.free):
                return smooth
        # a lane too tight for the area of curves (the clearance plus the tolerance): the
        # smoothed line simplified here, its chords kept exactly at the clearance, every
        # vertex a mission vertex (as the medial lines': ``exact_lines``)
        for smooth in smoothed:
            chords = smooth[simplify_indices(smooth, RADIUS_EXACT_TOLERANCE_PX)]
            if fits_radius(chords, self.radius) and _dense_free(chords, self.exact):
                self.exact_lines.add(id(chords))
                return chords
        return None

    def _lane_line_any(self, p, q, lanes, label: int) -> np.ndarray | None:
        line = self._own_lane_line(p, q, lanes, label)
        if line is None and self.clear is not None:
            # the drivable sub-cells lose up to about two sub-cells to covering the rows and
            # to being whole: the lane is tried again with the points they refuse checked
            # exactly (a lane the sub-cells hold keeps its line as before); the searches on
            # the px grid and the sub-cells are not made again (``_searched``)
            self._exact_points = True
            try:
                line = self._own_lane_line(p, q, lanes, label)
            finally:
                self._exact_points = False
        return line

    def _own_lane_line(self, p, q, lanes, label: int) -> np.ndarray | None:
        from ..plan.astar import in_other_lane

        line = self._lane_line(p, q, lanes, label)
        if line is None or lanes is None or label <= 0:
            return line
        cells = _line_cells(line, lanes.labels.shape)
        return None if in_other_lane(cells, lanes, label, np.asarray(p, float), np.asarray(q, float)) else line

    def _lane_line(self, p, q, lanes, label: int) -> np.ndarray | None:
        p, q = np.asarray(p, float), np.asarray(q, float)
        d = q - p
        norm = float(np.hypot(*d))
        if norm == 0:
            return None
        u = d / norm
        # the ends are where turns start and end: in the curves' area
        p2 = _outwards(p, -u, self.free, self.spacing)
        q2 = _outwards(q, u, self.free, self.spacing)
        if p2 is None or q2 is None:
            return None
        straight = self._straight_near(np.stack([p2, q2]))
        if straight is not None:
            return straight
        polyline = self._medial_line(p2, q2, lanes, label)
        if polyline is not None:
            self.exact_lines.add(id(polyline))
            return polyline
        # only inside the lane (its corridor, else a band along p-q): a search through the
        # whole grid would drive a neighbouring lane
        if lanes is None:  # no corridors: the band along p-q alone
            lanes, label = LaneMap(np.zeros(self.free.shape, np.int32), np.zeros((1, 4), int),
                                   np.zeros(0, int), self.spacing), 0
        # the lane's corridor, then the band along p-q (a waypoint's corridor label can be
        # the neighbouring lane's: its path would drive that lane)
        searched = []  # (search path, the corridor label it was kept in)
        for lab in (label, 0) if label > 0 else (0,):
            cells = self._searched(("lane", *p2, *q2, lab), lambda: self.grid.lane(p2, q2, lanes, lab, self.weight))
            if cells is None:
                continue
            raw = np.vstack([p2, cells[:, ::-1] + 0.5, q2])
            line = self._centre_line(raw)
            if line is not None:
                return line
            searched.append((raw, lab))
        if not searched:
            # as the grid planner: a search through the whole grid (a corridor cut in two by the
            # ordering, a lane bending out of the band); ``lane_line`` then refuses a line that
            # runs mostly along other lanes' corridors
            from ..plan.astar import OWN_LANE_SHARE, lane_share

            # (in the window round the ends only, for a lane with a corridor: a path beyond it
            # goes round the lane's rows, which the share refuses)
            cells = self._searched(("segment", *p2, *q2, label > 0),
                                   lambda: self.grid.segment(p2, q2, self.weight, whole_grid=label <= 0))
            if cells is not None and (label <= 0 or lane_share(cells, lanes, label, p2, q2) >= OWN_LANE_SHARE):
                searched.append((np.vstack([p2, cells[:, ::-1] + 0.5, q2]), 0))
        if not searched and self._exact_points and 0 < label <= len(lanes.lines):
            # no search on the px grid found a way along the corridor (a pinch where its drivable
            # px touch only at a corner): the corridor's own centre line, as the ordering traced
            # it, guides the cross-sections and the sub-cells' search below
            along = oriented_between(lanes.lines[label - 1], p2, q2)
            if len(along) >= 2:
                searched.append((np.vstack([p2, along, q2]), label))
        # the middle of the drivable sub-cells across the lane, along its search path: a
        # curved lane or one too tight for a smoothed path at the clearance plus the tolerance
        for raw, lab in searched:
            line = self._medial_along(raw, lanes, lab)
            if line is not None:
                self.exact_lines.add(id(line))
                return line
        # a lane whose drivable sub-cells are connected but too thin for any cross-section
        # to find them all along: their own A* path, in a tube round the search path
        for raw, _ in searched:
            line = self._fine_lane(raw)
            if line is not None:
                self.exact_lines.add(id(line))
                return line
        if self.radius <= 0:
            # a pivoting vehicle may drive a search path itself (also between ends the
            # ordering paired across lanes, as the A* planner drove them)
            return self._searched(("fine", *p2, *q2), lambda: self.fine_search(p2, q2, self.spacing))
        return None

    def _searched(self, key: tuple, search):
        """``search()``'s result, kept by ``key``: a lane tried again exactly (``lane_line``)
        asks the px grid's and the sub-cells' searches again, which do not depend on it."""
        if key not in self._searches:
            self._searches[key] = search()
        return self._searches[key]

    def _medial_line(self, p: np.ndarray, q: np.ndarray, lanes, label: int) -> np.ndarray | None:
        """A drivable polyline (K, 2) px from p to q with few vertices, or None: the middle of
        the drivable sub-cells across the lane (every MEDIAL_STEP_PX along p-q, within
        MEDIAL_HALF_SPACINGS of it, in the lane's corridor), then its Douglas-Peucker
        vertices, split only where a chord is not drivable in the exact area (the mission
        keeps every vertex). For a lane with a slight bend, or ragged rows, where no
        straight line keeps the clearance but the lane is wide enough all along."""
        d = q - p
        length = float(np.hypot(*d))
        if length < 2 * MEDIAL_STEP_PX:
            return None
        u = d / length
        t = np.append(np.arange(0.0, length, MEDIAL_STEP_PX), length)
        base = p + t[:, None] * u
        normal = np.broadcast_to(np.array([-u[1], u[0]]), base.shape)
        return self._medial(base, normal, t, lanes, label, MEDIAL_MAX_VERTICES)

    def _medial_along(self, raw: np.ndarray, lanes, label: int) -> np.ndarray | None:
        """``_medial_line`` with cross-sections along a search path (K, 2) px from one lane
        end to the other (smoothed over MEDIAL_REF_SPACINGS as a reference only: it need not
        be drivable) instead of the straight line between the ends: a curved lane, whose
        middle leaves any straight band, or a lane whose search path bends round a pinch.
        Every chord of the result is drivable in the exact area and every vertex stays; its
        vertex count is what the chords need (the longest drivable chord from each vertex)."""
        ref = _arc_resample(raw, MEDIAL_STEP_PX)
        if len(ref) < 3:
            return None
        ref = _smooth(ref, MEDIAL_REF_SPACINGS * self.spacing / MEDIAL_STEP_PX)
        seg = np.hypot(*np.diff(ref, axis=0).T)
        t = np.concatenate([[0.0], np.cumsum(seg)])
        tangent = np.gradient(ref, axis=0)
        norm = np.hypot(*tangent.T)
        if not (norm > 1e-9).all():
            return None
        tangent /= norm[:, None]
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        return self._medial(ref, normal, t, lanes, label, len(ref))

    def _fine_lane(self, raw: np.ndarray) -> np.ndarray | None:
        """A polyline (K, 2) px from the first to the last point of the search path ``raw``
        through drivable sub-cells of the exact area within FINE_TUBE_SPACINGS of that path
        (an A* path on those sub-cells, pulled to the middle of them), as few chords as
        drivable (``_split`` over the path smoothed over half a spacing and the path itself);
        None when the sub-cells do not connect the ends. Every chord is drivable in the exact
        area: the mission keeps every vertex."""
        path = self._searched(("fine lane", raw.tobytes()), lambda: self._fine_path(raw))
        if path is None or not self._ok(_dense(path)).all():
            return None
        path = _arc_resample(path, 1.0 / self.exact.factor)
        options = [_smooth(path, 0.5 * self.spacing * self.exact.factor), path]
        return self._split(options)

    def _fine_path(self, raw: np.ndarray) -> np.ndarray | None:
        """``_fine_lane``'s A* path (K, 2) px on the sub-cells, or None (it does not depend on
        ``_exact_points``: a lane tried again exactly asks for it again)."""
        from ..plan.astar import Grid

        f = self.exact.factor
        h, w = self.exact.fine.shape
        r = FINE_TUBE_SPACINGS * self.spacing
        lo = np.floor((raw.min(axis=0) - r) * f).astype(int).clip(0, [w, h])
        hi = np.ceil((raw.max(axis=0) + r) * f).astype(int).clip(0, [w, h])
        win = self.exact.fine[lo[1] : hi[1], lo[0] : hi[0]]
        if win.size == 0:
            return None
        # the tube: sub-cells within r of the search path (its dense samples, as a mask)
        tube = np.zeros(win.shape, np.uint8)
        pts = np.round((_arc_resample(raw, 0.5) * f - lo)).astype(np.int32)
        cv2.polylines(tube, [pts.reshape(-1, 1, 2)], False, 1, thickness=max(1, int(2 * r * f)))
        allowed = win & (tube > 0)
        origin = lo / f
        p, q = raw[0], raw[-1]
        s_cell = np.floor((p - origin) * f).astype(int)[::-1]
        g_cell = np.floor((q - origin) * f).astype(int)[::-1]
        shape = np.array(allowed.shape)
        if not ((0 <= s_cell).all() and (s_cell < shape).all() and (0 <= g_cell).all() and (g_cell < shape).all()):
            return None
        if not (allowed[tuple(s_cell)] and allowed[tuple(g_cell)]):
            return None
        # the start's 4-connected part (a flood fill costs the tube, not the window)
        part = allowed.astype(np.uint8)
        cv2.floodFill(part, None, (int(s_cell[1]), int(s_cell[0])), 2, 0, 0, 4)
        if part[tuple(g_cell)] != 2:
            return None  # not connected: no search
        grid = Grid(~allowed, 0.0, self._grid_args[0], self._grid_args[1] * f)
        cells = grid.segment((p - origin) * f, (q - origin) * f, self.weight)
        if cells is None:
            return None
        return np.vstack([p, (cells[:, ::-1] + 0.5) / f + origin, q])

    def _medial(self, base: np.ndarray, normal: np.ndarray, t: np.ndarray, lanes, label: int,
                max_vertices: int) -> np.ndarray | None:
        """The medial polyline of ``_medial_line`` on stations ``base`` (T, 2) px with unit
        cross-section directions ``normal`` (T, 2) at arc lengths ``t`` (T,) along the lane;
        None when a station's drivable run is lost, or the line needs over ``max_vertices``."""
        f = self.exact.factor
        length = float(t[-1])
        half = MEDIAL_HALF_SPACINGS * self.spacing
        # across, a sub-cell apart (checked exactly: a quarter of one, the drivable part of a
        # pinch being narrower than a sub-cell)
        fa = f * (EXACT_ACROSS_SUBSTEPS if self._exact_points else 1)
        s = np.arange(-np.floor(half * fa), np.floor(half * fa) + 1) / fa
        # the points base + s * normal (T, S) drivable (``_ok``), and for a lane with a
        # corridor in it or (where the lane meets the headland) near an end: in one pass
        ok = np.empty((len(t), len(s)), bool)
        near_end = (t < self.spacing) | (t > length - self.spacing)
        exact = 0 if not self._exact_points else (1 if self.maybe is not None else 2)
        maybe = self.exact if self.maybe is None else self.maybe
        cand = np.empty(ok.size if exact else 0, np.int64)
        labels = lanes.labels if label > 0 else np.zeros((1, 1), np.int32)
        n = section_flags(np.ascontiguousarray(base, float), np.ascontiguousarray(normal, float), s,
                          self.exact.fine, float(f), maybe.fine, exact, labels, int(label), near_end, ok, cand)
        if n:  # the points the sub-cells refuse that may keep the clearance: exactly
            i, j = np.divmod(cand[:n], len(s))
            pts = base[i] + s[j, None] * normal[i]
            if self.maybe is None:
                keep = ~self._in_source_rows(pts)
                i, j, pts = i[keep], j[keep], pts[keep]
            ok[i, j] = self.clear.points_clear(pts, self.clearance)
        centre = len(s) // 2
        if not (ok[0, centre] and ok[-1, centre]):
            return None
        mid = np.empty(len(t))
        lo_run, hi_run = np.empty(len(t)), np.empty(len(t))
        lo_prev = hi_prev = centre
        gap = max(1, fa // 2)  # cross-section steps: half a px
        station_runs = _row_runs(ok)
        for i in range(len(t)):
            all_runs = station_runs[i]
            # the run overlapping the previous station's, the widest if several; else one
            # within half a px of it (a lane narrower than a px running across the stations
            # diagonally; ``_split`` checks every chord)
            runs = [(a, b) for a, b in all_runs if a <= hi_prev and b >= lo_prev]
            if not runs:
                runs = [(a, b) for a, b in all_runs if a <= hi_prev + gap and b >= lo_prev - gap]
            if not runs:
                if not self._exact_points:
                    return None
                # checked exactly, a pinch can be narrower than the cross-section's sub-cell
                # step: the station is skipped (its middle taken from its neighbours') when
                # its neighbours keep their runs; ``_split`` checks every chord exactly
                mid[i] = lo_run[i] = hi_run[i] = np.nan
                continue
            a, b = max(runs, key=lambda r: r[1] - r[0])
            mid[i] = s[(a + b) // 2] if (a + b) % 2 == 0 else 0.5 * (s[(a + b) // 2] + s[(a + b) // 2 + 1])
            lo_prev, hi_prev = a, b
            lo_run[i], hi_run[i] = s[a], s[b]
        lost = np.isnan(mid)
        if lost.any():
            longest = max(b - a for a, b in _runs(lost))
            if longest * MEDIAL_STEP_PX > MEDIAL_SKIP_SPACINGS * self.spacing:
                return None
            mid[lost] = np.interp(t[lost], t[~lost], mid[~lost])
            lo_run[lost] = hi_run[lost] = mid[lost]
        mid[0] = mid[-1] = 0.0  # the ends are the first and last stations
        # smoothed along the lane (over one spacing), inside each station's run: fewer
        # vertices; else the middles themselves
        options = []
        for width in (2.0, 0.5, 0.0):  # smoothed over this many spacings; 0: the middles
            k = int(width * self.spacing / MEDIAL_STEP_PX)
            across = mid
            if k > 0:
                kernel = np.ones(2 * k + 1) / (2 * k + 1)
                across = np.clip(np.convolve(np.pad(mid, k, mode="edge"), kernel, mode="valid"), lo_run, hi_run)
                across[0] = across[-1] = 0.0
            options.append(base + across[:, None] * normal)
        # mixing the options can lead to a vertex from which no station is reachable: then
        # each option alone, the middles last
        for opts in (options, *([o] for o in options)):
            line = self._split(opts)
            if line is not None and len(line) <= max_vertices:
                return line
        return None  # too tight for a line of few vertices: left out, not a zigzag mission

    def _split(self, options: list[np.ndarray]) -> np.ndarray | None:
        """A polyline (K, 2) from the first to the last station of ``options`` (each (T, 2):
        one candidate point per station, the first and last points shared), every chord
        drivable in the exact area: from each vertex, the farthest station a drivable chord
        reaches in any option (doubling, then bisecting; the earlier option on a tie); None
        when no option's next station is reachable."""
        last = len(options[0]) - 1

        def reaches(v: np.ndarray, xy: np.ndarray, j: int) -> bool:
            if self._exact_points:  # the chord itself, exactly
                return self.clear.segment_clear(v, xy[j], self.clearance)
            return _dense_free(np.stack([v, xy[j]]), self.exact)

        def farthest(v: np.ndarray, xy: np.ndarray, i: int) -> int:
            if reaches(v, xy, last):
                return last
            if not reaches(v, xy, i + 1):
                return i
            good, step = i + 1, 1
            while good + step < last and reaches(v, xy, good + step):
                good, step = good + step, step * 2
            bad = min(good + step, last)
            while bad - good > 1:
                m = (good + bad) // 2
                good, bad = (m, bad) if reaches(v, xy, m) else (good, m)
            return good

        out, i = [options[0][0]], 0
        while i < last:
            j, k = max((farthest(out[-1], xy, i), -k) for k, xy in enumerate(options))
            if j == i:
                return None
            out.append(options[-k][j])
            i = j
        return np.array(out)

    def _centre_line(self, raw: np.ndarray) -> np.ndarray | None:
        """A drivable centre line from a search path (K, 2) px: the straight segment along it
        when one fits, else the path smoothed (sigma one spacing, halved down to 1 px)."""
        dense = _arc_resample(raw, 1.0)
        fitted = self._straight_near(_straight_fit(dense))
        if fitted is not None:
            return fitted
        sigma = self.spacing
        while sigma >= 1.0:
            smooth = _smooth(dense, sigma)
            if _dense_free(smooth, self.free):
                return smooth
            sigma /= 2
        return None

    def _straight_near(self, seg: np.ndarray) -> np.ndarray | None:
        """A drivable segment whose ends lie within STRAIGHT_SHIFT_SPACINGS of the ends of
        ``seg`` (2, 2), across it; None when none is. Of the drivable ones (every pair of
        shifts on a quarter-px lattice is checked, vectorised), the one in the middle of
        them: the centre of the free lane, not the line that grazes a row, so that the
        vehicle can also drive on straight out of the lane, past the rows' tips, to turn."""
        d = seg[1] - seg[0]
        length = float(np.hypot(*d))
        if length == 0:
            return None
        n = np.array([-d[1], d[0]]) / length
        off = np.arange(-STRAIGHT_SHIFT_SPACINGS * self.spacing, STRAIGHT_SHIFT_SPACINGS * self.spacing + 1e-9, 0.25)
        o0, o1 = (a.ravel() for a in np.meshgrid(off, off))
        t = np.linspace(0.0, 1.0, int(np.ceil(length / SAMPLE_STEP_PX)) + 1)
        # most pairs of a lane that is not straight hit a row: a sparse sampling rejects
        # them first, for a fraction of the cost (the survivors are checked in full)
        sparse = t[:: STRAIGHT_PRECHECK]
        a, b = seg[0] + o0[:, None] * n, seg[1] + o1[:, None] * n
        if self._exact_points:
            sparse_pts = a[:, None, :] + sparse[None, :, None] * (b - a)[:, None, :]
            ok = self._ok(sparse_pts.reshape(-1, 2)).reshape(len(o0), len(sparse)).all(axis=1)
            survivors = np.flatnonzero(ok)
            for batch in np.array_split(survivors, max(1, len(survivors) // STRAIGHT_BATCH)) if len(survivors) else ():
                pts = a[batch, None, :] + t[None, :, None] * (b[batch] - a[batch])[:, None, :]  # (C, K, 2)
                ok[batch] = self._ok(pts.reshape(-1, 2)).reshape(len(batch), len(t)).all(axis=1)
        else:  # the same samples, compiled, each pair stopping at its first blocked one
            ok = _chords_free(a, b, sparse, self.exact)
            survivors = np.flatnonzero(ok)
            ok[survivors] = _chords_free(a[survivors], b[survivors], t, self.exact)
        if not ok.any() and self.clear is not None:
            # the sub-cells hold the rows covered and the clearance to whole sub-cells: up to
            # about two sub-cells more than the clearance itself. Checked exactly against the
            # source rows' squares instead, the pairs that shift the ends by at most
            # EXACT_SKEW_PX from each other (a straight lane's centre line runs along its rows)
            near = np.flatnonzero(np.abs(o0 - o1) <= EXACT_SKEW_PX)
            # a chord with a sparse sample in a source row pixel, or outside the sub-cells that
            # may keep C (``maybe``), cannot keep C (most chords of a curved lane): only the
            # others are checked
            if self.maybe is not None:
                near = near[_chords_free(a[near], b[near], sparse, self.maybe)]
            else:
                sparse_pts = a[near, None, :] + sparse[None, :, None] * (b[near] - a[near])[:, None, :]
                near = near[~self._in_source_rows(sparse_pts.reshape(-1, 2)).reshape(len(near), -1).any(axis=1)]
            for k in near:
                ok[k] = self.clear.segment_clear(a[k], b[k], self.clearance)
        # its ends start and end turns: in the curves' area
        idx = np.flatnonzero(ok)
        ok[idx] = turns.drivable_flags(a[idx], self.free) & turns.drivable_flags(b[idx], self.free)
        if not ok.any():
            return None
        # the drivable pair nearest the middle of the drivable pairs
        c0, c1 = o0[ok].mean(), o1[ok].mean()
        k = np.flatnonzero(ok)[int(np.argmin(np.hypot(o0[ok] - c0, o1[ok] - c1)))]
        return np.stack([seg[0] + o0[k] * n, seg[1] + o1[k] * n])

    def _in_source_rows(self, pts: np.ndarray) -> np.ndarray:
        """(K,) bool: whether each point (K, 2) net px lies in a source row pixel (``clear``)."""
        return turns.cell_flags(pts, self.clear.src, self.clear.ratio)

    def _reach(self, p: np.ndarray, u: np.ndarray, limit: float) -> float:
        """How far (px, at most ``limit``) the vehicle can drive straight from p along u."""
        t = np.arange(0.0, limit + 1e-9, SAMPLE_STEP_PX)
        pts = p + t[:, None] * u
        ok = self._ok(pts)
        bad = np.flatnonzero(~ok)
        return float(t[bad[0] - 1]) if len(bad) and bad[0] > 0 else (0.0 if len(bad) else float(t[-1]))

    def _ok(self, pts: np.ndarray, margin: float = 0.5 * SAMPLE_STEP_PX) -> np.ndarray:
        """Drivable flags (K,) of points (K, 2) px. margin: while points are checked exactly
        (``_exact_points``), the clearance is kept with this much more (px): half the step
        of samples along a line keeps the whole line clear; 0 for points that only place a
        line (the cross-sections of ``_medial``, whose chords are checked exactly)."""
        ok = turns.drivable_flags(pts, self.exact)
        if self._exact_points:
            # the points refused that lie in no source row pixel, exactly, at the clearance
            # plus half a sample step (the samples of a line are SAMPLE_STEP_PX apart at most:
            # between two of them it comes no closer than that)
            idx = np.flatnonzero(~ok)
            if self.maybe is not None:  # (a point in a source row pixel lies outside them)
                idx = idx[turns.drivable_flags(pts[idx], self.maybe)]
            else:
                idx = idx[~self._in_source_rows(pts[idx])]
            if len(idx):
                ok[idx] = self.clear.points_clear(pts[idx], self.clearance + margin)
        return ok

    def turn(self, start_pose, goal_pose) -> turns.Turn | None:
        """A drivable turn between two poses, or None.

        The vehicle may drive on straight out of the lane before turning and into the next
        lane after it (by multiples of R in EXTEND_RADII, R at least EXTEND_MIN_SPACINGS row
        spacings there, as far as that is drivable): a lane
        beside a short row ends before its other row does, and a turn starting at a row's
        tip would sweep the neighbouring row's grown tip. Shortest extensions first."""
        key = (*map(float, start_pose), *map(float, goal_pose))
        if key not in self._turns:
            self._turns[key] = self._turn(start_pose, goal_pose)
        return self._turns[key]

    def _turn(self, start_pose, goal_pose) -> turns.Turn | None:
        if self.radius <= 0:
            return self._pivot(start_pose, goal_pose)
        x0, y0, h0 = start_pose
        x1, y1, h1 = goal_pose
        p0, p1 = np.array([x0, y0], float), np.array([x1, y1], float)
        u0, u1 = np.array([np.cos(h0), np.sin(h0)]), np.array([np.cos(h1), np.sin(h1)])
        # (in R, or in EXTEND_MIN_SPACINGS row spacings where R is smaller: 8 R of a 0.1 m radius
        # never left the lane, and every lane but the first was "no turn at the turning radius
        # reaches it" on an orchard of rows 8 m apart, which R = 0 and R = 0.3 m plan whole)
        unit = max(self.radius, EXTEND_MIN_SPACINGS * self.spacing)
        limit = max(EXTEND_RADII) * unit
        r0, r1 = self._reach(p0, u0, limit), self._reach(p1, -u1, limit)
        ext = np.array(EXTEND_RADII) * unit
        combos = sorted(((e0, e1) for e0 in ext[ext <= r0] for e1 in ext[ext <= r1]), key=sum)
        for e0, e1 in combos:
            a, b = p0 + e0 * u0, p1 - e1 * u1
            turn = turns.plan_turn((a[0], a[1], h0), (b[0], b[1], h1), TURN_RADIUS_SLACK * self.radius, self.free,
                                   SAMPLE_STEP_PX, self.reverse)
            if turn is None:
                continue
            if e0 == 0 and e1 == 0:
                return turn
            return turns.Turn(turn.segments, turn.radius, np.vstack([p0, turn.xy, p1]),
                              np.concatenate([[h0], turn.theta, [h1]]),
                              np.concatenate([[False], turn.reverse, [False]]))
        return None

    @property
    def strict(self):
        """The A* grid on the px cells drivable all over (the curves' area), built when first
        needed: a path through their centres is drivable by a vehicle that pivots."""
        if self._strict is None:
            from ..plan.astar import Grid

            self._strict = Grid(~self.free.whole(), 0.0, *self._grid_args)
        return self._strict

    def _pivot(self, start_pose, goal_pose) -> turns.Turn | None:
        """Radius 0: the straight line when drivable, else an A* path through the cells
        drivable all over, joined to the two poses through drivable sub-cells."""
        turn = turns.plan_turn(start_pose, goal_pose, 0.0, self.free, SAMPLE_STEP_PX)
        if turn is not None:
            return turn
        p, q = np.asarray(start_pose[:2], float), np.asarray(goal_pose[:2], float)
        xy = None
        cells = self.strict.segment(p, q, self.weight)
        if cells is not None:
            centres = cells[:, ::-1] + 0.5
            head = self._join(p, centres[0])
            tail = self._join(centres[-1], q)
            if head is not None and tail is not None:
                xy = np.vstack([head[:-1], centres, tail[1:]])
        if xy is None and np.hypot(*(q - p)) <= PIVOT_FINE_SPACINGS * self.spacing:
            xy = self.fine_search(p, q, PIVOT_MARGIN_SPACINGS * self.spacing)
        if xy is None or not _dense_free(xy, self.free):
            return None
        return turns.Turn((), 0.0, xy, np.zeros(len(xy)), np.zeros(len(xy), bool))

    def _join(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """A drivable polyline from a to b, two points apart by a cell or so."""
        line = np.stack([a, b])
        if _dense_free(line, self.free):
            return line
        return self.fine_search(a, b, 2.0)


def plan_vehicle_path(
    free: turns.DrivableArea,
    waypoints: OrderedWaypoints,
    spacing: float,
    radius: float = 0.0,
    reverse: bool = False,
    lanes=None,
    centre_cost: float = 4.0,
    weight: float = 1.2,
    free_curved: turns.DrivableArea | None = None,
    clear=None,
    clearance: float = 0.0,
    maybe: turns.DrivableArea | None = None,
) -> VehiclePath:
    """The coverage path through the lanes of ``waypoints`` (ordered, two per lane, net px)
    on the drivable grid ``free`` (``turns.drivable``), for a vehicle of turning radius
    ``radius`` px that may reverse in the headland when ``reverse``.

    lanes: the ``order.LaneMap`` (corridors) or None. free_curved: the drivable area at the
    clearance plus the mission's simplification tolerance, for every piece that is not
    straight (a simplified curve moves by up to the tolerance; a straight piece does not);
    None: ``free`` for all. clear, clearance: the source rows (``plan.smooth.SourceRows``) and
    the clearance (px) a straight lane is checked against exactly when no drivable sub-cells
    hold it (``CoveragePlanner``); maybe: the sub-cells that may hold a point keeping the
    clearance exactly (``CoveragePlanner``). Never raises on a strange field: lanes
    and turns that do not fit are listed in ``left_out``.
    """
    notes = list(waypoints.left_out)
    lane_ids = np.asarray(waypoints.lane, int)
    missed: list[tuple[int, np.ndarray, str]] = []

    def leave_out(lane: int, reason: str) -> None:
        notes.append(f"lane {lane}: {reason}")
        ends = waypoints.xy[lane_ids == lane]
        if len(ends) >= 2:
            missed.append((int(lane), np.asarray(ends, float).copy(), reason))
    order = list(dict.fromkeys(lane_ids.tolist()))  # lanes in driving order
    lanes_total = len(order)
    planner = CoveragePlanner(free, spacing, radius, reverse, centre_cost, weight, free_curved, clear, clearance,
                              maybe)
    reach = HEADING_REACH_SPACINGS * spacing

    lines: dict[int, np.ndarray] = {}
    for lane in order:
        idx = np.flatnonzero(lane_ids == lane)
        if len(idx) != 2:
            leave_out(lane, f"{len(idx)} ends, not 2")
            continue
        label = int(lanes.lane_label[lane]) if lanes is not None and lane < len(lanes.lane_label) else 0
        a, b = waypoints.xy[idx[0]], waypoints.xy[idx[1]]
        line = planner.lane_line(a, b, lanes, label)
        if line is None:
            leave_out(lane, planner.lane_reason)
            continue
        lines[lane] = line

    # the lanes in driving order: (lane, its line as driven, the turn into it, its exit heading);
    # when no lane can be reached from where the vehicle is, the last lane is taken back and
    # that way of driving it is not tried again (a lane can end where no turn leaves it)
    position = {lane: k for k, lane in enumerate(order)}

    def sequence(back_out: bool) -> list:
        """The sequence of (lane, line as driven, turn into it, exit heading) that drives
        the most lanes; back_out: a pivoting vehicle may drive a lane closed at its far end
        back to its entry (``_back_out``) when no lane is reached from its exit."""
        steps: list[tuple[int, np.ndarray, turns.Turn | None, float]] = []
        dead: set[tuple[int, bool]] = set()  # (lane, driven as its line runs) that led nowhere
        backtracks = 0
        best: list = []
        pending = [lane for lane in order if lane in lines]
        while pending:
            pose = None if not steps else (steps[-1][1][-1, 0], steps[-1][1][-1, 1], steps[-1][3])
            chosen = None
            # the lanes ahead in the order first, nearest first, then those skipped behind
            at = position[steps[-1][0]] if steps else -1
            ranked = sorted(pending, key=lambda ln: (position[ln] < at, abs(position[ln] - at)))
            for lane in ranked[:LANE_TRIES]:
                line = lines[lane]
                if pose is None:
                    # the first lane: driven towards the lane after it (its exit is where the
                    # first turn starts; leaving at the far end can be a dead end)
                    after = [ln for ln in ranked if ln != lane][:1]
                    if after and _exit_distance(line[::-1], lines[after[0]]) < _exit_distance(line, lines[after[0]]):
                        line = line[::-1]
                    for entry in (line, line[::-1]):
                        if (lane, _runs_as(entry, lines[lane])) not in dead:
                            chosen = (lane, entry, None, _end_heading(entry, reach)[1])
                            break
                else:
                    entered = _enter(planner, pose, lane, line, dead, reach)
                    if entered is not None:
                        chosen = (lane, *entered)
                if chosen is not None:
                    break
            if chosen is None and steps and back_out:
                # a lane closed at its far end (a row across it, a pocket): a vehicle that pivots
                # drives back through it and turns from its entry
                chosen = _back_out(planner, steps[-1][1], ranked[:LANE_TRIES], lines, dead, reach)
            if chosen is None:
                if steps and backtracks < MAX_BACKTRACKS:
                    lane, entry, _, _ = steps.pop()
                    dead.add((lane, _runs_as(entry, lines[lane])))
                    pending.append(lane)
                    backtracks += 1
                    continue
                break
            steps.append(chosen)
            pending.remove(chosen[0])
            if len(steps) > len(best):
                best = list(steps)
        return best

    # without backing out first (the backtracking finds an order that avoids a dead end);
    # backing out only where that leaves lanes out, and only when it drives more
    best = sequence(False)
    if len(best) < len(lines) and planner.radius <= 0:
        other = sequence(True)
        if len(other) > len(best):
            best = other
    steps = _insert_left_out(planner, list(best), lines, position, reach)  # the sequence that drove the most lanes
    in_steps = {st[0] for st in steps}
    for lane in lines:
        if lane not in in_steps:
            leave_out(lane, "no turn at the turning radius reaches it")

    pieces: list[np.ndarray] = []
    rev_pieces: list[np.ndarray] = []
    keep: list[int] = []
    driven: list[tuple[int, int, int]] = []
    wp_idx: list[int] = []  # the waypoints in driving order
    count = 0  # vertices so far
    for lane, line, turn, _ in steps:
        lane_rev = np.zeros(len(line), bool)
        if turn is not None:
            body = turn.xy[1:-1]
            pieces.append(body)
            rev_pieces.append(turn.reverse[1:-1])
            # a cusp: the last sample of a segment driven the other way than the next one
            cusp = np.flatnonzero(turn.reverse[1:] != turn.reverse[:-1])
            keep += [count + int(c) - 1 for c in cusp if 1 <= c <= len(body)]
            held, head = planner.kept_heads.get(id(turn), (None, 0))
            if held is turn:
                keep += list(range(count, count + min(head, len(body))))
            count += len(body)
            lane_rev[0] = turn.reverse[-1]
        start = count
        pieces.append(line)
        rev_pieces.append(lane_rev)
        count += len(line)
        keep += list(range(start, count)) if id(lines[lane]) in planner.exact_lines else [start, count - 1]
        driven.append((lane, start, count - 1))
        # the lane's two waypoints (as ordered and detected), the one nearer its entry first
        idx = np.flatnonzero(lane_ids == lane)
        if np.hypot(*(line[0] - waypoints.xy[idx[1]])) < np.hypot(*(line[0] - waypoints.xy[idx[0]])):
            idx = idx[::-1]
        wp_idx += [int(idx[0]), int(idx[1])]

    if pieces:
        xy = np.concatenate(pieces)
        reverse_flags = np.concatenate(rev_pieces)
    else:
        xy, reverse_flags = np.zeros((0, 2)), np.zeros(0, bool)
    w = np.array(wp_idx, int)
    wps = OrderedWaypoints(
        waypoints.xy[w].reshape(-1, 2), np.asarray(waypoints.conf)[w], np.asarray(waypoints.group)[w],
        lane_ids[w], left_out=notes, ignored=list(waypoints.ignored),
    )
    return VehiclePath(
        xy, np.unique(np.array(keep, int)), np.array(driven, int).reshape(-1, 3), reverse_flags,
        wps, lanes_total, len(driven), notes, tuple(missed), () if lanes is None else lanes.lane_lines(),
        waypoints,
    )


def _back_out(planner: CoveragePlanner, last: np.ndarray, candidates: list[int], lines: dict[int, np.ndarray],
              dead: set, reach: float):
    """(lane, entry, turn, exit heading) of the first of ``candidates`` reached by driving the
    lane just driven (``last``, as driven) back to its entry, pivoting at both ends, then a
    pivot turn; None when none is. The way back lies in the curves' area (the mission
    simplifies a turn to the tolerance), or is an exact lane line whose vertices all stay
    (``CoveragePlanner.kept_heads``)."""
    back = last[::-1]
    # in the curves' area (simplified with the turn), else an exact line driven back as it is
    # (every vertex kept: its chords keep C)
    exact = not _dense_free(back, planner.free)
    if exact and not any(id(ln) in planner.exact_lines and (np.array_equal(ln, last) or np.array_equal(ln, back))
                         for ln in lines.values()):
        return None  # (an exact line keeps C along every chord, checked exactly: either way)
    h = _end_heading(back, reach)[1]
    pose = (back[-1, 0], back[-1, 1], h)
    for lane in candidates:
        entered = _enter(planner, pose, lane, lines[lane], dead, reach)
        if entered is None:
            continue
        entry, turn, h1 = entered
        xy = np.vstack([back, turn.xy[1:]])
        out = turns.Turn((), 0.0, xy, np.zeros(len(xy)), np.zeros(len(xy), bool))
        if exact:  # body point k is back[k + 1]: the line's vertices, its entry included
            planner.kept_heads[id(out)] = (out, len(back) - 1)
        return lane, entry, out, h1
    return None


def _insert_left_out(planner, steps: list, lines: dict, position: dict, reach: float) -> list:
    """``steps`` (lane, line as driven, turn into it, exit heading) with the lanes that have a
    line but that the sequence left out put in where turns join them: after the step whose exit
    is nearest one of the lane's ends (of the INSERT_TRIES nearest, then the last step), when a
    turn leads from that exit into the lane and another from the lane's exit into the next step
    (or the lane comes last: one that ends where no turn leaves it), or, for a vehicle that
    pivots, the lane driven back to its entry first (``_back_out``). The backtracking sequence
    can leave a lane behind that it entered once and took back (satellite img87: two lanes the
    grid planner drives)."""
    if not steps:
        return steps
    done = {st[0] for st in steps}
    for lane in sorted((ln for ln in lines if ln not in done), key=lambda ln: position[ln]):
        line = lines[lane]
        exits = np.array([st[1][-1] for st in steps])
        d = np.minimum(np.hypot(*(exits - line[0]).T), np.hypot(*(exits - line[-1]).T))
        nearest = [int(k) for k in np.argsort(d, kind="stable")[:INSERT_TRIES]]
        for k in nearest + ([len(steps) - 1] if len(steps) - 1 not in nearest else []):
            pose = (steps[k][1][-1, 0], steps[k][1][-1, 1], steps[k][3])
            entered = _enter(planner, pose, lane, line, set(), reach)
            if entered is None:
                continue
            entry, turn, heading = entered
            if k + 1 < len(steps):
                nxt_lane, nxt_line, _, nxt_heading = steps[k + 1]
                as_before = {(nxt_lane, False)}  # the next step's lane entered the way it was
                again = _enter(planner, (entry[-1, 0], entry[-1, 1], heading), nxt_lane, nxt_line, as_before, reach)
                if again is None and planner.radius <= 0:
                    # a lane closed at its far end: driven back to its entry, then a pivot turn
                    again = _back_out(planner, entry, [nxt_lane], {lane: line, nxt_lane: nxt_line}, as_before, reach)
                if again is None:
                    continue
                steps[k + 1] = (nxt_lane, nxt_line, again[-2], nxt_heading)
            steps.insert(k + 1, (lane, entry, turn, heading))
            break
    return steps


def _enter(planner, pose, lane: int, line: np.ndarray, dead: set, reach: float):
    """(entry, turn, exit heading) of a turn from ``pose`` into ``lane`` (its line ``line``),
    entered at the end nearer the vehicle, else (no turn fits there) at the other, neither
    way in ``dead`` (which records the way relative to ``line`` as given)."""
    first = line[::-1] if np.hypot(*(line[-1] - np.asarray(pose[:2]))) < np.hypot(*(line[0] - np.asarray(pose[:2]))) else line
    for entry in (first, first[::-1]):
        if (lane, _runs_as(entry, line)) in dead:
            continue
        h0, h1 = _end_heading(entry, reach)
        turn = planner.turn(pose, (entry[0, 0], entry[0, 1], h0))
        if turn is not None:
            return entry, turn, h1
    return None


def _check_band(pad: int, shape: tuple[int, int], factor: int, headland_m: float) -> None:
    """InputError when a band of ``pad`` px around an (H, W) grid would make the drivable
    area more than twice its sub-cells (and over ``turns.DRIVABLE_MAX_CELLS``): the band
    costs memory like the field itself."""
    from ..errors import InputError

    h, w = shape
    bound = max(2 * h * w * factor**2, turns.DRIVABLE_MAX_CELLS)
    if (h + 2 * pad) * (w + 2 * pad) * factor**2 <= bound:
        return
    # the widest band within the bound: (h + 2p)(w + 2p) f^2 = bound
    most = (-(h + w) + np.sqrt((h - w) ** 2 + 4 * bound / factor**2)) / 4
    raise InputError(f"--headland {headland_m:g} m adds more ground around this field than the field holds "
                     f"itself: give at most {headland_m * max(most, 0) / pad:.1f} m")


def _padded(pad: int, mask: np.ndarray, valid: np.ndarray | None, fine_rows: turns.FineRows | None,
            waypoints: OrderedWaypoints, lanes: LaneMap):
    """The field grown by ``pad`` px of unmapped ground on every side (``--headland``): mask,
    valid (never None), fine rows, waypoints and lane map in the grown frame (x, y + pad)."""
    valid = np.ones(mask.shape, bool) if valid is None else valid
    mask_p, valid_p = np.pad(mask, pad), np.pad(valid, pad)
    if fine_rows is not None:
        f, fp = fine_rows.factor, pad * fine_rows.factor
        fine_valid = np.ones(fine_rows.rows.shape, bool) if fine_rows.valid is None else fine_rows.valid
        fine_rows = turns.FineRows(np.pad(fine_rows.rows, fp), np.pad(fine_valid, fp), f)
    wps = OrderedWaypoints(waypoints.xy + pad, waypoints.conf, waypoints.group, waypoints.lane,
                           list(waypoints.left_out), list(waypoints.ignored))
    boxes = np.array(lanes.boxes, copy=True)
    if boxes.size:
        boxes[:, :2] += pad
    lanes = LaneMap(np.pad(lanes.labels, pad), boxes, lanes.lane_label, lanes.spacing,
                    tuple(line + pad for line in lanes.lines))
    return mask_p, valid_p, fine_rows, wps, lanes


def _shifted(path: VehiclePath, by: float) -> VehiclePath:
    """``path`` with every point moved by ``by`` px on both axes."""
    def moved(wp: OrderedWaypoints) -> OrderedWaypoints:
        return OrderedWaypoints(wp.xy + by, wp.conf, wp.group, wp.lane, list(wp.left_out), list(wp.ignored))

    return VehiclePath(path.xy + by, path.keep, path.lanes, path.reverse, moved(path.waypoints), path.lanes_total,
                       path.lanes_planned, list(path.left_out),
                       tuple((lane, xy + by, reason) for lane, xy, reason in path.missed),
                       tuple(None if line is None else line + by for line in path.corridors),
                       None if path.ordered is None else moved(path.ordered))


def plan_field_path(mask: np.ndarray, detections, config, metres_per_px: float,
                    valid: np.ndarray | None = None, spacing_px: float | None = None,
                    fine_rows: turns.FineRows | None = None, clear=None) -> VehiclePath:
    """Order the detections and plan the drivable coverage path of one field (net px).

    mask (H, W) bool, True = row; valid (H, W) bool, True = mapped, or None; metres_per_px:
    the field's one scale value (issue 10), which converts ``config.robot``,
    ``config.mission_tolerance_m`` and ``config.headland_m`` to px; spacing_px: the row
    spacing in net px, measured once by the pipeline (None: the ordering measures it);
    fine_rows: the source raster's rows and mapped area on the drivable sub-cells
    (``turns.FineRows``), which the clearance is measured against (None: the rows of
    ``mask`` and ``valid``); clear: the source raster's rows as the grid planner keeps its
    clearance from them (``plan.smooth.SourceRows``, net px), which a straight lane is
    checked against exactly when no drivable sub-cells hold it (None, or with a headland
    band: the sub-cells alone).

    ``config.headland_m`` > 0: the grid is grown by that band on every side (off the raster
    is unmapped) and unmapped ground within the band of a row is drivable; the path may then
    leave the grid (coordinates below 0 or past its size)."""
    from ..order import order_detections

    robot = config.robot
    waypoints, lanes = order_detections(mask, detections, config, spacing_px)
    clearance = robot.clearance / metres_per_px
    tolerance = config.mission_tolerance_m / metres_per_px
    headland = config.headland_m / metres_per_px
    factor = turns.fine_factor(mask.shape, metres_per_px) if fine_rows is None else fine_rows.factor
    pad = int(np.ceil(headland)) if headland > 0 else 0
    if pad:
        _check_band(pad, mask.shape, factor, config.headland_m)
        mask, valid, fine_rows, waypoints, lanes = _padded(pad, mask, valid, fine_rows, waypoints, lanes)
    clear = None if pad else clear
    # the sub-cells worth checking exactly (``CoveragePlanner.maybe``), when points are
    low = clearance * factor - MAYBE_SLACK_SUBCELLS
    anywhere = [low / factor] if clear is not None and low > 1 else []
    # curves keep C + the items' largest offset from them: a mission at R > 0 puts its items
    # on the curves' tangent polygon, up to DEVIATION_SHARE x the tolerance outside them
    # (``export.mission.write_missions``); at R = 0 on chords inside them
    margin = DEVIATION_SHARE * tolerance if robot.turning_radius_m > 0 else tolerance
    free, free_curved, *maybe = turns.drivable_areas(mask, [clearance, clearance + margin], valid, factor,
                                                     fine_rows, headland, anywhere)
    path = plan_vehicle_path(free, waypoints, lanes.spacing, robot.turning_radius_m / metres_per_px,
                             robot.reverse, lanes, config.centre_cost, config.astar_weight, free_curved,
                             clear, clearance, maybe[0] if maybe else None)
    return _shifted(path, -pad) if pad else path
