"""Headland turns that respect the vehicle's turning radius (issue 17).

Frames: every pose and point is in the planner's pixel frame (``net px`` in the pipeline):
x = column, y = row, continuous, pixel i's centre at i + 0.5. A pose is (x, y, theta),
theta in radians from +x towards +y; "left" (L) means theta increasing. The same formulas
hold in any Cartesian frame, so the y-down image only mirrors what a map shows.

- Forward only: Dubins' shortest paths (Dubins 1957), the six words LSL, RSR, LSR, RSL,
  RLR, LRL in closed form (Shkel & Lumelsky 2001, as in A. Walker's ``dubins.c``), all six
  computed at once with numpy. When two turns' spacing is below 2R the CCC words and the
  CSC words with a loop are the bulb (omega) turns; no special case is needed, but the
  turn must fit the drivable area, which ``plan_turn`` checks.
- With reverse: Reeds-Shepp paths (Reeds & Shepp 1990: 48 words in 12 formulas with
  reflections and time flips, cusps between forward and reverse) from ``rsplan`` (MIT, pure
  Python over numpy, its public ``curves`` functions), which is the piece that would be
  long and error-prone to write again; they are tried only when no forward turn fits,
  since a farm vehicle reverses slowly and blind, and a three-point turn is one of them.
- Radius 0 (pivot turns allowed): the straight line between the two positions.

A turn is a tuple of ``Segment`` (kind L/R/S, direction +1 forward / -1 reverse, length
px), sampled by ``sample`` in closed form (vectorised over all samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

LEFT, STRAIGHT, RIGHT = 1, 0, -1
TWO_PI = 2 * np.pi
# Dubins words: the kind of each of the three segments
DUBINS_WORDS = {
    "LSL": (LEFT, STRAIGHT, LEFT),
    "RSR": (RIGHT, STRAIGHT, RIGHT),
    "LSR": (LEFT, STRAIGHT, RIGHT),
    "RSL": (RIGHT, STRAIGHT, LEFT),
    "RLR": (RIGHT, LEFT, RIGHT),
    "LRL": (LEFT, RIGHT, LEFT),
}
_RSPLAN_KIND = {"left": LEFT, "straight": STRAIGHT, "right": RIGHT}
# The drivable area is built on sub-cells (``fine_factor`` per px and axis; a sub-cell of
# 1 / f px loses at most sqrt(2) / f px of clearance to the grid), at most DRIVABLE_MAX_CELLS
# of them (a byte each per area, two areas, and the rows and mapped sub-cells read: ~4 bytes). A sub-cell of 1 / BASE_FACTOR px; finer where that is over SUBCELL_M on the ground (the
# clearance a lane loses to the grid: on the sample field, 0.24 m/px, 4 per px drove 18 of
# its lanes for a 1 m car, 5 per px 22), up to MAX_FACTOR
BASE_FACTOR = 4
MAX_FACTOR = 8
SUBCELL_M = 0.03
DRIVABLE_MAX_CELLS = 40_000_000
PRECHECK_STEPS = 8  # a turn is first checked at this many sample steps apart


class Segment(NamedTuple):
    """One piece of a turn (a named tuple: thousands of candidate turns are made a field)."""

    kind: int  # LEFT, STRAIGHT or RIGHT
    direction: int  # +1 forward, -1 reverse
    length: float  # px driven (arc length for a turn)


@dataclass(frozen=True)
class Turn:
    """A sampled turn: ``xy`` (K, 2) px and ``theta`` (K,) headings, ``reverse`` (K,) bool
    (the sample is driven in reverse), from the start pose to the goal pose."""

    segments: tuple[Segment, ...]
    radius: float
    xy: np.ndarray
    theta: np.ndarray
    reverse: np.ndarray

    @property
    def length(self) -> float:
        return float(sum(s.length for s in self.segments))

    @property
    def cusps(self) -> int:
        """Changes of direction, counting from and back to driving forward (the lanes)."""
        drive = np.concatenate([[False], self.reverse, [False]])
        return int(np.count_nonzero(drive[1:] != drive[:-1]))


def _m2(a: float) -> float:
    """a mod 2 pi, in [0, 2 pi) (Python's % gives numpy's mod's value)."""
    return a % TWO_PI


def _sqrt_or_nan(v: float) -> float:
    return math.sqrt(v) if v >= 0 else math.nan


def _atan2(y: float, x: float) -> float:
    # numpy's arctan2, hypot and arccos differ from the C library's in the last bit for some
    # arguments: these three stay numpy's, so that the words are what they always were
    return float(np.arctan2(y, x))


def dubins_words(start, goal, radius: float) -> list[tuple[str, tuple[float, float, float]]]:
    """The feasible Dubins words from pose ``start`` to pose ``goal`` with turning radius
    ``radius`` (> 0), shortest first: (name, segment lengths in px). Scalar arithmetic
    (thousands of turns a field are asked for; numpy's per-call cost was most of it)."""
    x0, y0, th0 = map(float, start)
    x1, y1, th1 = map(float, goal)
    dx, dy = x1 - x0, y1 - y0
    d = float(np.hypot(dx, dy)) / radius
    phi = _atan2(dy, dx) if d > 0 else 0.0
    a, b = _m2(th0 - phi), _m2(th1 - phi)
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    # squared straight lengths (CSC) or cosine of the middle arc (CCC); NaN = infeasible
    p_csc = [_sqrt_or_nan(v) for v in (
        2 + d * d - 2 * cab + 2 * d * (sa - sb),  # LSL
        2 + d * d - 2 * cab + 2 * d * (sb - sa),  # RSR
        -2 + d * d + 2 * cab + 2 * d * (sa + sb),  # LSR
        -2 + d * d + 2 * cab - 2 * d * (sa + sb),  # RSL
    )]
    c_ccc = (
        (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8,  # RLR
        (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8,  # LRL
    )
    p_ccc = [_m2(TWO_PI - float(np.arccos(c))) if abs(c) <= 1 else math.nan for c in c_ccc]
    t = [0.0] * 6
    q = [0.0] * 6
    tmp = _atan2(cb - ca, d + sa - sb)
    t[0], q[0] = _m2(tmp - a), _m2(b - tmp)
    tmp = _atan2(ca - cb, d - sa + sb)
    t[1], q[1] = _m2(a - tmp), _m2(tmp - b)
    tmp = _atan2(-ca - cb, d + sa + sb) - _atan2(-2.0, p_csc[2])
    t[2], q[2] = _m2(tmp - a), _m2(tmp - b)
    tmp = _atan2(ca + cb, d - sa - sb) - _atan2(2.0, p_csc[3])
    t[3], q[3] = _m2(a - tmp), _m2(b - tmp)
    t[4] = _m2(a - _atan2(ca - cb, d - sa + sb) + p_ccc[0] / 2)
    q[4] = _m2(a - b - t[4] + p_ccc[0])
    t[5] = _m2(-a - _atan2(ca - cb, d + sa - sb) + p_ccc[1] / 2)
    q[5] = _m2(b - a - t[5] + p_ccc[1])
    p = p_csc + p_ccc
    lengths = [(t[i] * radius, p[i] * radius, q[i] * radius) for i in range(6)]
    total = [u + v + w for u, v, w in lengths]
    names = list(DUBINS_WORDS)
    # (numpy's argsort: its order of equal totals, e.g. LSR and RSL of a turn in place)
    order = [int(i) for i in np.argsort(np.array(total)) if math.isfinite(total[i])]
    return [(names[i], lengths[i]) for i in order]


def sample(start, segments: tuple[Segment, ...], radius: float, step: float) -> Turn:
    """Poses along ``segments`` from pose ``start``, at most ``step`` px apart (segment
    ends included), in closed form."""
    sx, sy, sth, kind, direction, local = _stations(start, segments, radius, step)
    x, y, th = _advance(sx, sy, sth, kind, direction, local, radius)
    return Turn(tuple(segments), float(radius), np.column_stack([x, y]), th, direction < 0)


def _stations(start, segments: tuple[Segment, ...], radius: float, step: float):
    """Where ``sample`` evaluates a turn: per sample, its segment's start pose (x, y, theta),
    kind, direction and the distance along that segment (arrays)."""
    x0, y0, th0 = map(float, start)
    starts = []
    for s in segments:  # the pose at each segment's start (a handful of segments: scalars)
        starts.append((x0, y0, th0))
        x0, y0, th0 = _advance_one(x0, y0, th0, s.kind, s.direction, s.length, radius)
    lengths = np.array([s.length for s in segments])
    ends = np.cumsum(lengths)
    total = float(ends[-1]) if len(ends) else 0.0
    n = max(int(np.ceil(total / step)), 1)
    u = np.unique(np.concatenate([np.linspace(0.0, total, n + 1), ends]))
    k = np.minimum(np.searchsorted(ends, u, side="left"), len(segments) - 1)
    local = u - (ends[k] - lengths[k])
    sx, sy, sth = (np.array(v)[k] for v in zip(*starts))
    kind = np.array([s.kind for s in segments])[k]
    direction = np.array([s.direction for s in segments])[k]
    return sx, sy, sth, kind, direction, local


def _first_free(start, options: list, radius: float, steps, free) -> int | None:
    """The index of the first of ``options`` (segment tuples from ``start``) whose samples
    at most each of ``steps`` px apart (``sample``'s stations) all lie in drivable cells of
    ``free``, or None."""
    from .lookup import first_free_turn

    segments = np.array([s for option in options for s in option], np.float64).reshape(-1, 3)
    offsets = np.concatenate([[0], np.cumsum([len(option) for option in options])]).astype(np.int64)
    grid, per_px = _cells(free)
    x0, y0, th0 = map(float, start)
    k = first_free_turn(x0, y0, th0, segments[:, 0].astype(np.int64), segments[:, 1].astype(np.int64),
                        np.ascontiguousarray(segments[:, 2]), offsets, float(radius),
                        np.asarray(steps, np.float64), np.ascontiguousarray(grid, dtype=np.bool_), float(per_px))
    return None if k < 0 else int(k)


def _advance_one(x: float, y: float, th: float, kind: int, direction: int, u: float, radius: float):
    """``_advance`` of one pose, in floats (the same formulas)."""
    if kind == STRAIGHT:
        return x + direction * u * math.cos(th), y + direction * u * math.sin(th), th
    r = radius if radius > 0 else 1.0
    dphi = kind * direction * u / r
    cx, cy = x - kind * r * math.sin(th), y + kind * r * math.cos(th)
    return cx + kind * r * math.sin(th + dphi), cy - kind * r * math.cos(th + dphi), th + dphi


def _advance(x, y, th, kind, direction, u, radius):
    """Poses after driving ``u`` px on a segment of ``kind`` in ``direction`` (arrays)."""
    kind = np.broadcast_to(kind, np.shape(u))
    direction = np.broadcast_to(direction, np.shape(u))
    arc = kind != STRAIGHT
    r = radius if radius > 0 else 1.0
    dphi = np.where(arc, kind * direction * u / r, 0.0)
    # arc: the centre is at kind * R to the left of the heading
    cx, cy = x - kind * r * np.sin(th), y + kind * r * np.cos(th)
    ax = cx + kind * r * np.sin(th + dphi)
    ay = cy - kind * r * np.cos(th + dphi)
    lx, ly = x + direction * u * np.cos(th), y + direction * u * np.sin(th)
    return np.where(arc, ax, lx), np.where(arc, ay, ly), np.where(arc, th + dphi, th)


def candidates(start, goal, radius: float, reverse: bool = False) -> list[tuple[Segment, ...]]:
    """Turns from ``start`` to ``goal`` (poses, px) in the order they are tried: the Dubins
    words shortest first, then (``reverse``) the Reeds-Shepp paths shortest first."""
    if radius <= 0:
        dist = float(np.hypot(goal[0] - start[0], goal[1] - start[1]))
        return [(Segment(STRAIGHT, 1, dist),)]
    out = [
        tuple(Segment(k, 1, v) for k, v in zip(DUBINS_WORDS[name], lengths))
        for name, lengths in dubins_words(start, goal, radius)
    ]
    if reverse:
        out += _reeds_shepp(start, goal, radius)
    return out


def _reeds_shepp(start, goal, radius: float) -> list[tuple[Segment, ...]]:
    from rsplan import curves, helpers

    start, goal = tuple(map(float, start)), tuple(map(float, goal))
    x, y, phi = helpers.change_base(start, goal)
    paths = []
    for family in (curves.csc, curves.ccc, curves.cccc, curves.ccsc, curves.cscc, curves.ccscc):
        paths += family(start, goal, radius, x, y, phi, radius)
    words = [
        tuple(Segment(_RSPLAN_KIND[s.type], int(s.direction), abs(float(s.length)))
              for s in p.segments if abs(s.length) > 0)
        for p in paths
    ]
    return sorted((w for w in words if w), key=lambda w: sum(s.length for s in w))


@dataclass(frozen=True)
class DrivableArea:
    """Where the vehicle's centre may be: ``fine`` (H * factor, W * factor) bool, True where
    every point of the sub-cell keeps the clearance (see ``drivable``); px of the (H, W)
    grid it was built on."""

    fine: np.ndarray
    factor: int

    @property
    def shape(self) -> tuple[int, int]:
        return self.fine.shape[0] // self.factor, self.fine.shape[1] // self.factor

    def coarse(self) -> np.ndarray:
        """(H, W) bool: the px cells holding a drivable sub-cell (where a search on the px
        grid may pass; what it finds is then checked on the sub-cells)."""
        f = self.factor
        h, w = self.shape
        # rows of sub-cells first, then columns: contiguous reductions (5x faster at f = 8)
        return self.fine.reshape(h, f, w * f).any(axis=1).reshape(h, w, f).any(axis=2)

    def whole(self) -> np.ndarray:
        """(H, W) bool: the px cells drivable all over (a path through their centres, with
        diagonal steps only past free corners, is drivable)."""
        f = self.factor
        h, w = self.shape
        return self.fine.reshape(h, f, w * f).all(axis=1).reshape(h, w, f).all(axis=2)


def fine_factor(shape: tuple[int, int], m_per_px: float | None = None) -> int:
    """Sub-cells per px and axis of the drivable area of an (H, W) grid: BASE_FACTOR, or
    more (up to MAX_FACTOR) where a sub-cell would be wider than SUBCELL_M on the ground
    (``m_per_px`` given), and at most DRIVABLE_MAX_CELLS sub-cells in all."""
    h, w = shape
    want = BASE_FACTOR if m_per_px is None else max(BASE_FACTOR, int(np.ceil(m_per_px / SUBCELL_M - 1e-9)))
    return int(max(1, min(want, MAX_FACTOR, np.sqrt(DRIVABLE_MAX_CELLS / max(h * w, 1)))))


@dataclass(frozen=True)
class FineRows:
    """The rows and the mapped area on the drivable area's sub-cells, read from the source
    raster (``field.raster.read_mask_cover``): ``rows`` (H * factor, W * factor) bool, True
    where a sub-cell overlaps a row pixel of the source raster (or a bridged gap), so that
    every row pixel's square lies inside the True sub-cells; ``valid`` the same shape, True
    where every source pixel the sub-cell overlaps is mapped, or None (all mapped).

    Why: the (H, W) grid the planner works on resamples the source raster by pixel centres
    (nearest neighbour when it grows, a max rule when it shrinks), which moves a row's edges
    by up to a pixel; on the sample field a lane 1.25 m wide in the source became 0.96 m. The
    clearance is a guarantee to the source raster's row pixel edges (issue 17), so it is
    measured against these sub-cells, which cover those edges and add at most one sub-cell."""

    rows: np.ndarray
    valid: np.ndarray | None
    factor: int


def drivable(rows: np.ndarray, clearance_px: float, valid: np.ndarray | None = None,
             factor: int | None = None) -> DrivableArea:
    """The drivable area of a mask at a clearance: sub-cells (``factor`` per px and axis)
    whose every point is at least ``clearance_px`` from every row pixel's square (its edges,
    not its centre) and that are mapped.

    rows (H, W) bool, True = row; valid (H, W) bool, True = mapped (not nodata), or None.
    factor None: the finest of 1..MAX_FACTOR within DRIVABLE_MAX_CELLS sub-cells; a sub-cell
    is at most sqrt(2) / factor px wide, all the clearance ever loses to the grid.
    Exact: the smallest distance between the squares of two cells (dy, dx) apart is
    hypot(max(|dx| - 1, 0), max(|dy| - 1, 0)), which is the centre distance to the nearest
    cell of the rows grown by one cell (a 3 x 3 dilation), so one exact Euclidean distance
    transform of that grown mask measures it (OpenCV's DIST_MASK_PRECISE). ``clearance``
    makes the same comparisons without computing the distances (5x faster on the sample
    field's 34 M sub-cells, identical sub-cells); OpenCV's transform remains for radii past
    ``clearance.MAX_RADIUS``.
    """
    return drivable_areas(rows, [clearance_px], valid, factor)[0]


def drivable_areas(rows: np.ndarray, clearances_px, valid: np.ndarray | None = None,
                   factor: int | None = None, fine_rows: FineRows | None = None,
                   headland_px: float = 0.0, anywhere_px=()) -> list[DrivableArea]:
    """``drivable`` at several clearances, from one distance transform.

    fine_rows: the rows and mapped area on the sub-cells (see ``FineRows``; its factor is
    the sub-cells'); then ``rows`` gives only the grid's shape and ``valid`` is not used.
    headland_px: unmapped ground within this distance of a row pixel's square counts as
    mapped (``--headland``: the user says the headland there is free). anywhere_px: more
    clearances, whose areas (after those of ``clearances_px``) hold the sub-cells keeping
    them from the rows, mapped or not."""
    clearances_px, anywhere_px = list(clearances_px), list(anywhere_px)
    rows = np.asarray(rows, bool)
    h, w = rows.shape
    if fine_rows is not None:
        f = int(fine_rows.factor)
        rows_f = np.asarray(fine_rows.rows, bool)
        if rows_f.shape != (h * f, w * f):
            raise ValueError(f"fine rows of shape {rows_f.shape}, expected {(h * f, w * f)}")
        valid_f = None if fine_rows.valid is None else np.asarray(fine_rows.valid, bool)
        rows = rows_f
    else:
        f = fine_factor((h, w)) if factor is None else int(factor)

        def fine(a: np.ndarray) -> np.ndarray:
            return np.repeat(np.repeat(a, f, axis=0), f, axis=1) if f > 1 else a

        rows_f = fine(rows)
        valid_f = None if valid is None else fine(np.asarray(valid, bool))
    if not rows.any():
        free = ~rows_f if valid_f is None else ~rows_f & valid_f
        return [DrivableArea(free, f) for _ in clearances_px] + [DrivableArea(~rows_f, f) for _ in anywhere_px]
    from .clearance import MAX_RADIUS, free_cells

    # the same comparisons with the exact distance, without computing it (``clearance``), up to
    # its MAX_RADIUS (beyond it free_cells returns None, and its float32 thresholds of far larger
    # radii failed with an IndexError: a 23 km --robot-width was exit 3); else the distance below
    radii = [c * f for c in clearances_px] + [headland_px * f if headland_px > 0 else 0.0]
    plain = [c * f for c in anywhere_px]
    out = (free_cells(rows_f, radii[:-1], valid_f, radii[-1], plain)
           if max(radii + plain) <= MAX_RADIUS else None)
    if out is not None:
        return [DrivableArea(a, f) for a in out]
    grown = cv2.dilate(rows_f.astype(np.uint8), np.ones((3, 3), np.uint8))
    gap = cv2.distanceTransform(1 - grown, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)  # exact Euclidean
    if valid_f is not None and headland_px > 0:
        valid_f = valid_f | (gap <= headland_px * f)
    free = ~rows_f if valid_f is None else ~rows_f & valid_f
    return ([DrivableArea(free & (gap >= c * f), f) for c in clearances_px]
            + [DrivableArea(~rows_f & (gap >= c * f), f) for c in anywhere_px])


def collision_free(xy: np.ndarray, free: DrivableArea | np.ndarray) -> bool:
    """Whether every point (K, 2) px lies in a drivable cell (off the grid: not).

    free: a ``DrivableArea`` or an (H, W) bool grid of px cells."""
    return bool(drivable_flags(xy, free).all())


def drivable_flags(xy: np.ndarray, free: DrivableArea | np.ndarray) -> np.ndarray:
    """(K,) bool: whether each point (K, 2) px lies in a drivable cell (``collision_free``)."""
    return cell_flags(xy, *_cells(free))


def _cells(free: DrivableArea | np.ndarray) -> tuple[np.ndarray, float]:
    """The cell grid of a drivable area or of an (H, W) bool grid of px cells, and its cells
    per px."""
    if isinstance(free, DrivableArea):
        return free.fine, free.factor
    return free, 1.0


def cell_flags(xy: np.ndarray, grid: np.ndarray, cells_per_px: float = 1.0) -> np.ndarray:
    """(K,) bool: the value of the cell of the (H, W) bool ``grid`` holding each point (K, 2)
    px, ``cells_per_px`` cells a px along each axis; False off the grid."""
    from .lookup import cell_flags as kernel

    xy = np.asarray(xy, float).reshape(-1, 2)
    ok = np.empty(len(xy), bool)
    if len(xy):
        kernel(np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]),
               np.ascontiguousarray(grid, dtype=np.bool_), float(cells_per_px), ok)
    return ok


def plan_turn(start_pose, goal_pose, radius_px: float, free: DrivableArea | np.ndarray, step: float = 0.25,
              reverse: bool = False) -> Turn | None:
    """The first collision-free turn from ``start_pose`` to ``goal_pose`` (x, y, theta px,
    rad) at turning radius ``radius_px`` (0: pivot turns), every sample (at most ``step`` px
    apart) in a drivable cell of ``free`` (a ``drivable`` area or an (H, W) bool grid,
    True = drivable); None when none is."""
    if radius_px <= 0:  # pivot on the spot, then drive straight
        heading = np.arctan2(goal_pose[1] - start_pose[1], goal_pose[0] - start_pose[0])
        start_pose = (start_pose[0], start_pose[1], heading)
    options = candidates(start_pose, goal_pose, radius_px, reverse)
    while options:
        # most candidates hit a row: each is checked at a sparse sampling first, then in full,
        # stopping at its first blocked sample (compiled: ``lookup.first_free_turn``)
        first = _first_free(start_pose, options, radius_px, (PRECHECK_STEPS * step, step), free)
        if first is None:
            return None
        turn = sample(start_pose, options[first], radius_px, step)
        if collision_free(turn.xy, free):  # (the same samples, as numpy computes them)
            return turn
        options = options[first + 1 :]
    return None
