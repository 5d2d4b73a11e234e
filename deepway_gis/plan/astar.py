"""Stage ``plan``: a collision-free path through the ordered waypoints.

Frames: every point array is in the pixel frame of the mask (``net px`` in the pipeline):
x = column, y = row, continuous, the centre of pixel index i at i + 0.5. ``mask`` is (H, W)
bool, True = crop row.

Search: weighted A* (paper eq. 5, f = g + w h, Euclidean h, w = ``Config.astar_weight``) on
the 8-connected pixel grid, from each waypoint to the next.

- Obstacles: rows grown by the clearance (pixels whose centre lies closer than
  ``clearance_px`` to a row pixel's square, its edges: issue 17), the rows being the mask's
  or, from ``deepway plan``, the source raster's (``clear``, ``plan.smooth.SourceRows``:
  resampling moves a row's edges by up to a pixel). A diagonal move is
  allowed only when both orthogonal cells it passes are free, so the path never squeezes
  between two row pixels that touch at a corner.
- Straightened (``plan.smooth.shortcut``): the staircase of cell centres is replaced by
  segments wherever a segment keeps the clearance from those squares (a straight lane is one
  segment), and every waypoint stays a vertex.
- Centre line (beyond the paper): a step costs its length times
  1 + centre_cost (1 - d / d_max)^2, d the distance to the nearest row (OpenCV's 5x5
  chamfer distance transform, within 2 % of Euclidean) and d_max the largest d within half
  a row spacing (a grey dilation of the distance transform): 1 on a lane's centre line,
  growing towards the rows, so lanes are driven on their centre line, straight or curved;
  in open headland space d is close to d_max and the path is the shortest. Every step costs
  at least its length, so the Euclidean heuristic stays admissible (w = 1 gives optimal
  paths; w > 1 trades optimality for speed, as in the paper), and it is exact along a
  centre line, so the search expands little more than the lane it drives.
- Lanes: with the corridors ``order.order_field`` found, an A -> B segment is searched
  inside its lane's corridor (plus a disc of a row spacing at each end), then inside a band
  of half a spacing either side of the straight line between its ends, then as any other
  segment; so an outer lane is not driven just outside the field, where no row is near, and
  the search costs the lane's area. A lane counts as driven only when its path runs in its
  own corridor: a path that runs mostly along other lanes' corridors (``in_other_lane``: the
  lane is closed, by rows touching or by the clearance, and the search went round through a
  neighbour) is not used, and the lane is left out and reported.
- Window: any other segment (turns, moves between blocks) is searched on the bounding box
  of its two waypoints plus a margin (WINDOW_FRACTION of their distance + MARGIN_PX), so
  its cost grows with the segment, not with the field; the whole grid is searched only when
  the window holds no path. A search gives up after MAX_EXPAND expansions (windowed ones
  after WINDOW_EXPAND_PER_PX per px of the segment).
- Fallbacks: a waypoint inside a grown row is moved to the nearest free pixel. The clearance
  is never reduced (issue 17): a segment with no path at the requested clearance is left
  out (and reported). The pipeline plans with ``vehicle.coverage``, which also measures the
  clearance to the rows' pixel edges; this planner stays for callers of ``plan_path``.

Implementation: the A* is a small function compiled with numba (binary heap, flat arrays;
compiled once and cached on disk). Why not an existing library: scikit-image's MCP is a
Dijkstra (no heuristic, so on open ground it floods a disk around each waypoint, and it is
a large dependency for one call); pyastar2d's C++ A* has no heuristic weight, a Chebyshev
heuristic and diagonal steps as long as straight ones; scipy's csgraph has no A*. numba
keeps the algorithm in readable Python with compiled speed (a few million node expansions
per second on this machine), and no per-node Python loop runs at run time.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from ..jit import in_background, njit, when_asked

from ..config import DEFAULT, Config
from ..rows.direction import DEFAULT_SPACING_PX
from ..order import order_detections
from ..order.lanes import LaneMap
from ..types import Detections, OrderedWaypoints, PlannedPath
from .smooth import OFFSETS, SourceRows, net_rows, shortcut

DEFAULT_CLEARANCE_PX = 1.0  # when the caller knows no ground resolution
MARGIN_PX = 16  # fixed part of the search window's margin around two waypoints
WINDOW_FRACTION = 0.3  # part of the waypoints' distance added as margin (curved lanes bulge)
MAX_EXPAND = 80_000  # node expansions before a search gives up (bounds the worst field)
# A windowed search that needs more than this many expansions per px of its segment is
# lost in a closed-off window (a clearance that shuts a headland): it gives up early and the
# next fallback runs. A headland turn or a transit expands some 20-60 per px.
WINDOW_EXPAND_PER_PX = 100
WINDOW_EXPAND_MIN = 20_000
# All the searches of one grid together expand at most this many nodes per cell of it (and at
# least FIELD_EXPAND_MIN): a field whose lanes the clearance closes asks hundreds of searches
# through a maze of free space, each up to MAX_EXPAND (13.9 s for one satellite field); once
# spent, the lanes still to plan are left out ("the search budget is spent"). A field of open
# lanes uses a fifth to a third of it (the sample field 0.3, satellite_curved_dev img141 0.8).
FIELD_EXPAND_PER_CELL = 1.0
# A whole-grid search between cells A*'s moves connect may expand this many nodes per px of
# their distance (past MAX_EXPAND; ``Grid.segment``). satellite_curved_dev img141 at 0.06 m/px:
# its one headland route, 410 px as the crow flies, took 155 k expansions; img124 at 0.03 m/px
# spent its field's budget on two detours of 230 k between ends 46 and 100 px apart (and then
# left 10 lanes out, against 4 when they fail at MAX_EXPAND).
CONNECTED_EXPAND_PER_PX = 500
FIELD_EXPAND_MIN = 300_000
# A lane's path with more than this share of its cells in other lanes' corridors (and more
# than in its own) drives those lanes, not its own (``in_other_lane``). On satellite_curved_dev
# the shares are bimodal: 0 for 413 of 432 lanes, above 0.9 for 14 (a closed lane driven along
# its neighbour), 0.38 for one whose corridor is cut short (img104, its own share 0.62).
OTHER_LANE_SHARE = 0.25
# A lane's path found outside its corridor and band (the search over the whole window, when
# both hold none) drives the lane only when at least this share of its cells farther than a
# spacing from the ends lie in the lane's own corridor (``lane_share``; the vehicle planner's
# rule too): a corridor the ordering cut in two keeps most of it. Measured on the dev set and 4
# satellite fields: such paths that drive their lane have 0.61-0.93 of their cells in it; the
# others 0 (along other lanes, or a detour through the headland: satellite img26's 11 "lanes"
# went round a block of rows, its plan said 11 of 174 lanes with none driven).
OWN_LANE_SHARE = 0.5
# A lane end whose free space holds fewer cells than this many square row spacings is in a
# pocket (a detection fenced in by rows): "no collision-free path reaches it". A lane from an
# end in the open whose own path fails is closed (a lane is many spacings long, a spacing wide)
POCKET_SPACINGS2 = 2.0
# Half-width of the band along p-q in which a lane is searched when its corridor holds no
# path, in row spacings: 0.5 reaches the lane's rows, not the neighbouring lanes' centres.
BAND_SPACINGS = 0.5

_DY = np.array([-1, -1, -1, 0, 0, 1, 1, 1], np.int64)
_DX = np.array([-1, 0, 1, -1, 1, -1, 0, 1], np.int64)


@njit
def _astar(cost, blocked, forbid, y0, x0, sy, sx, gy, gx, weight, max_expand, g, parent, seen, done, token, used):  # pragma: no cover
    """Cells (K, 2) [row, col] from (sy, sx) to (gy, gx), or (0, 2) when none is found within
    max_expand node expansions.

    cost (H, W) step cost factors; blocked: the search window's obstacles, a (h, w) array
    whose top-left cell is (y0, x0) of the grid; cells are grid indices. g, parent, seen, done
    (H * W) are scratch arrays kept between calls: an entry is valid only where seen / done
    equal ``token``, so a call costs what it explores, not the window's area. used (1,): the
    node expansions this call made are written to used[0]. forbid (H, W) uint8: bit k of a
    cell set forbids the move k from it (a move that passes a row's corner too closely).
    """
    h, w = blocked.shape
    width = cost.shape[1]
    start = sy * width + sx
    goal = gy * width + gx
    g[start] = 0.0
    parent[start] = -1
    seen[start] = token
    heap = [(weight * np.hypot(sy - gy, sx - gx), start)]
    found = False
    expanded = 0
    while len(heap) > 0 and expanded < max_expand:
        _, cur = heapq.heappop(heap)
        if done[cur] == token:
            continue
        if cur == goal:
            found = True
            break
        done[cur] = token
        expanded += 1
        cy = cur // width
        cx = cur - cy * width
        for k in range(8):
            ny = cy + _DY[k]
            nx = cx + _DX[k]
            wy = ny - y0
            wx = nx - x0
            if wy < 0 or wy >= h or wx < 0 or wx >= w or blocked[wy, wx] or (forbid[cy, cx] >> k) & 1:
                continue
            step = 1.0
            if _DY[k] != 0 and _DX[k] != 0:
                if blocked[cy - y0, wx] or blocked[wy, cx - x0]:
                    continue
                step = 1.4142135623730951
            nxt = ny * width + nx
            if done[nxt] == token:
                continue
            cand = g[cur] + step * 0.5 * (cost[cy, cx] + cost[ny, nx])
            if seen[nxt] != token or cand < g[nxt]:
                seen[nxt] = token
                g[nxt] = cand
                parent[nxt] = cur
                heapq.heappush(heap, (cand + weight * np.hypot(ny - gy, nx - gx), nxt))
    used[0] = expanded
    if not found:
        return np.zeros((0, 2), np.int64)
    count = 1
    cur = goal
    while cur != start:
        cur = parent[cur]
        count += 1
    out = np.zeros((count, 2), np.int64)
    cur = goal
    for i in range(count - 1, -1, -1):
        out[i, 0] = cur // width
        out[i, 1] = cur - (cur // width) * width
        cur = parent[cur]
    return out


@njit
def _move_parts(blocked, forbid, out):  # pragma: no cover
    """Label (out, (H, W) int32, 1..n; 0 on blocked cells) the free cells by what ``_astar``
    can walk between: its 8 moves, a diagonal only past two free orthogonal cells, no move
    ``forbid`` refuses (moves are refused both ways: the same segment between two vertices).
    Returns the number of labels."""
    h, w = blocked.shape
    stack = np.empty(h * w, np.int32)  # (a field is at most MAX_NET_PIXELS, 25 M cells: int32 is half the memory)
    n = 0
    for start in range(h * w):
        sy = start // w
        sx = start - sy * w
        if blocked[sy, sx] or out[sy, sx] != 0:
            continue
        n += 1
        out[sy, sx] = n
        stack[0] = np.int32(start)
        top = 1
        while top > 0:
            top -= 1
            cur = stack[top]
            cy = cur // w
            cx = cur - cy * w
            for k in range(8):
                ny = cy + _DY[k]
                nx = cx + _DX[k]
                if ny < 0 or ny >= h or nx < 0 or nx >= w or blocked[ny, nx] or out[ny, nx] != 0:
                    continue
                if (forbid[cy, cx] >> k) & 1:
                    continue
                if _DY[k] != 0 and _DX[k] != 0 and (blocked[cy, nx] or blocked[ny, cx]):
                    continue
                out[ny, nx] = n
                stack[top] = np.int32(ny * w + nx)
                top += 1
    return n


class Grid:
    """Occupancy grid of one mask for the search: distance to rows, step cost, obstacles."""

    def __init__(self, mask: np.ndarray, clearance_px: float, centre_cost: float, spacing: float,
                 clear: SourceRows | None = None, budget: bool = False):
        mask = np.asarray(mask, bool)
        self.shape = mask.shape
        self.rows = mask
        self._centre = (float(centre_cost), spacing)
        # what the clearance is kept from: the mask's row pixels' squares, or (from ``deepway
        # plan``) the source raster's (``plan.smooth.SourceRows``)
        self.clear = net_rows(mask) if clear is None else clear
        self.clearance = float(clearance_px)
        # vertex: where in its cell a free cell's path vertex lies (``plan.smooth.OFFSETS``; 0:
        # the centre); forbid: moves between two free cells' vertices that graze a row's corner
        # closer than the clearance. Below half a px neither (the vehicle planner searches its
        # own drivable cells at 0, and the paper's protocol is a path through free pixels).
        self.vertex = np.zeros(self.shape, np.int8)
        self.forbid = np.zeros(self.shape, np.uint8)
        if self.clearance >= 0.5:
            self.blocked, self.vertex, band = self.clear.blocked(self.clearance, self.dist)
            self.forbid = self.clear.forbidden(self.clearance, self.blocked, self.vertex, band)
        elif clear is None:
            self.blocked = grow_rows(mask, self.clearance)
        else:  # a clearance below half a px: the mask's rows stay obstacles too
            self.blocked = clear.blocked(self.clearance, self.dist, rescue=False)[0] | mask

        # the free space's 4-connected parts: A* moves diagonally only past two free orthogonal
        # cells, so it reaches exactly a start's part; a goal in another part is refused at once
        # instead of after MAX_EXPAND expansions (a noisy mask asks thousands of those)
        self.part = cv2.connectedComponents((~self.blocked).astype(np.uint8), connectivity=4)[1]
        n = mask.size
        self._g = np.empty(n)
        self._parent = np.empty(n, np.int64)
        self._seen = np.zeros(n, np.int64)
        self._done = np.zeros(n, np.int64)
        self._token = 0
        self._used = np.zeros(1, np.int64)
        self.rescues_failed: set = set()  # (walk part, walk part) pairs ``_rescue_segment`` could not join
        # node expansions left for this grid's searches (``FIELD_EXPAND_PER_CELL``; with
        # ``budget`` only: the grid planner's field grid, not the vehicle planner's windows)
        self.budget = max(FIELD_EXPAND_MIN, int(FIELD_EXPAND_PER_CELL * n)) if budget else np.iinfo(np.int64).max
        self.budgeted = bool(budget)

    def set_spacing(self, spacing: float) -> None:
        """The row spacing (px) the step cost's centre line is found over (``cost``), when
        it was not known as the grid was built (``prepare_path``: before the ordering)."""
        self._centre = (self._centre[0], spacing)
        self.__dict__.pop("cost", None)

    @cached_property
    def walk_part(self) -> np.ndarray:
        """(H, W) int32: the free space's parts as A* walks it (``_move_parts``: its moves,
        the refused ones too), 0 on blocked cells."""
        out = np.zeros(self.shape, np.int32)
        _move_parts(np.ascontiguousarray(self.blocked, np.bool_), np.ascontiguousarray(self.forbid, np.uint8), out)
        return out

    @cached_property
    def walk_part_cells(self) -> np.ndarray:
        """The number of cells of each part of ``walk_part``."""
        return np.bincount(self.walk_part.ravel())

    @cached_property
    def part_cells(self) -> np.ndarray:
        """The number of cells of each part of the free space (``part``'s labels)."""
        return np.bincount(self.part.ravel())

    @cached_property
    def dist(self) -> np.ndarray:
        """Distance (px) from each cell to the mask's rows (``_distance``); computed when first
        needed (a grid whose every search is refused by its parts never needs it)."""
        return _distance(self.rows)

    @cached_property
    def cost(self) -> np.ndarray:
        """(H, W) step cost factors: 1 on a lane's centre line (the ridge of ``dist`` over a
        row spacing), up to 1 + centre_cost beside the rows."""
        centre_cost, spacing = self._centre
        size = int(spacing) | 1
        ridge = cv2.dilate(self.dist, np.ones((size, size), np.uint8))
        off_centre = 1.0 - self.dist / np.maximum(ridge, 1e-6)
        return (1.0 + centre_cost * off_centre**2).astype(np.float64)

    def snap(self, cell: np.ndarray, blocked: np.ndarray) -> np.ndarray | None:
        """The free cell [row, col] nearest to ``cell``; None when none lies near."""
        h, w = self.shape
        r0, c0 = min(max(int(cell[0]), 0), h - 1), min(max(int(cell[1]), 0), w - 1)
        if not blocked[r0, c0]:
            return np.array([r0, c0])
        for rad in (4, 16, 64):
            y0, y1 = max(r0 - rad, 0), min(r0 + rad + 1, h)
            x0, x1 = max(c0 - rad, 0), min(c0 + rad + 1, w)
            free = np.argwhere(~blocked[y0:y1, x0:x1])
            if len(free):
                free += (y0, x0)
                return free[np.argmin(np.hypot(free[:, 0] - r0, free[:, 1] - c0))]
        return None

    def _search(self, s, g, blocked, box, weight, allowed=None, max_expand=MAX_EXPAND,
                parts: bool = False, moves_checked: bool = True) -> np.ndarray | None:
        """A* between cells s and g inside box (y0, x0, y1, x1); allowed: (y1-y0, x1-x0) bool
        or None (all). Returns the cells (K, 2) [row, col] or None. parts: first label the
        window's free 4-connected parts (as ``part``, a C pass over the window) and refuse s
        and g in different ones at once (``_lane_path``'s search of a lane whose corridor
        held no path: on satellite img26, img33 and img92, whose lanes the 0.3 m clearance
        closes, 90 of 240 window searches were such, 1.5 of 3.5 s of search, most of them up
        to their window's expansion cap; on other fields a window search almost always finds
        its path, and the labels would cost more than they save)."""
        y0, x0, y1, x1 = box
        if not all(y0 <= c[0] < y1 and x0 <= c[1] < x1 for c in (s, g)):
            return None  # an end outside the window (a snapped end): the caller's wider search follows
        win = blocked[y0:y1, x0:x1]
        if allowed is not None:
            win = win | ~allowed
        if win[s[0] - y0, s[1] - x0] or win[g[0] - y0, g[1] - x0]:
            return None
        if blocked is self.blocked and self.part[s[0], s[1]] != self.part[g[0], g[1]]:
            return None  # no path anywhere, so none in the window
        if (moves_checked and blocked is self.blocked and "walk_part" in self.__dict__
                and self.walk_part[s[0], s[1]] != self.walk_part[g[0], g[1]]):
            return None  # (as the parts, by A*'s own moves: once labelled for a rescue)
        if self.budget <= 0:
            return None
        if parts and win.shape != self.shape:
            label = cv2.connectedComponents((~win).view(np.uint8), connectivity=4)[1]
            if label[s[0] - y0, s[1] - x0] != label[g[0] - y0, g[1] - x0]:
                return None
        self._token += 1
        forbid = self.forbid if moves_checked else np.zeros_like(self.forbid)
        cells = _astar(
            self.cost, win, forbid, y0, x0, s[0], s[1], g[0], g[1], float(weight), min(max_expand, self.budget),
            self._g, self._parent, self._seen, self._done, self._token, self._used,
        )
        self.budget -= int(self._used[0])
        return cells if len(cells) else None

    def snap_point(self, p, blocked: np.ndarray) -> np.ndarray | None:
        """``snap`` of the cell holding the point p (x, y px)."""
        return self.snap(np.floor(np.asarray(p, float)[::-1]).astype(int), blocked)

    def _ends(self, p, q, blocked):
        return self.snap_point(p, blocked), self.snap_point(q, blocked)

    def _obstacles(self) -> tuple[np.ndarray, ...]:
        return (self.blocked,)

    def bridge(self, s: np.ndarray, g: np.ndarray, weight: float) -> np.ndarray | None:
        """Cells (K, 2) [row, col] from cell s to cell g (both free) with the grown rows as
        obstacles, on the whole grid; None when none exists."""
        return self._search(np.asarray(s), np.asarray(g), self.blocked, (0, 0, *self.shape), weight)

    def segment(self, p: np.ndarray, q: np.ndarray, weight: float, whole_grid: bool = True,
                parts: bool = False) -> np.ndarray | None:
        """Cells (K, 2) [row, col] of a path from point p to point q (x, y px), or None.

        Tries the window at the requested clearance, then (with ``whole_grid``) the whole grid.
        parts: the window's search checks its free parts first (``_search``). A search that
        failed is not made again with no larger a cap in the same box (a window that covers
        the whole grid, as the vehicle planner's sub-cell searches of a lane's box: A* is
        deterministic, so it fails again; the sample field at R = 0 asked 11 such).
        """
        failed: dict = {}  # (obstacles, start, goal, box) -> the largest cap that found nothing
        for whole in (False, True) if whole_grid else (False,):
            for k, blocked in enumerate(self._obstacles()):
                s, g = self._ends(p, q, blocked)
                if s is None or g is None:
                    continue
                dist = float(np.hypot(*(g - s)))
                if whole:
                    box, cap = (0, 0, *self.shape), MAX_EXPAND
                    if blocked is self.blocked and self.budgeted:
                        # A*'s moves connect s and g or they do not (``walk_part``, labelled once,
                        # when a window first failed): not, and the search is refused at once;
                        # so, and it may expand up to CONNECTED_EXPAND_PER_PX per px of the way
                        # (at most the part), where the path is sure to lie: a long field's one
                        # headland route round dead-end lanes took more than MAX_EXPAND
                        # (satellite_curved_dev img141 at 0.06 m/px planned 6 of 20 lanes).
                        # The grid planner's field grid only (its searches share a budget): the
                        # vehicle planner's sub-cell windows, unbudgeted, keep MAX_EXPAND (there,
                        # dev img141's plan took 9.5 s against 4.2, and drove 2 lanes fewer)
                        part = int(self.walk_part[s[0], s[1]])
                        if part and part == int(self.walk_part[g[0], g[1]]):
                            cap = max(cap, min(int(self.walk_part_cells[part]), int(CONNECTED_EXPAND_PER_PX * dist)))
                else:
                    margin = int(WINDOW_FRACTION * dist) + MARGIN_PX
                    lo = np.maximum(np.minimum(s, g) - margin, 0)
                    hi = np.minimum(np.maximum(s, g) + margin + 1, self.shape)
                    box = (lo[0], lo[1], hi[0], hi[1])
                    cap = int(min(MAX_EXPAND, max(WINDOW_EXPAND_MIN, WINDOW_EXPAND_PER_PX * dist)))
                key = (k, *s.tolist(), *g.tolist(), *(int(b) for b in box))
                if failed.get(key, -1) >= cap:
                    continue
                cells = self._search(s, g, blocked, box, weight, max_expand=cap, parts=parts)
                failed[key] = max(cap, failed.get(key, -1))
                if cells is not None:
                    return cells
        return None

    def lane(self, p, q, lanes: LaneMap, label: int, weight: float, moves_checked: bool = True,
             band: bool = True) -> np.ndarray | None:
        """Cells of a path from p to q along one lane, or None.

        First inside the corridor of lane ``label`` (when > 0), then inside a band of
        BAND_SPACINGS row spacings either side of the straight line p-q (a corridor cut by
        touching rows, or none); both with discs of a row spacing around p and q, where the lane meets the
        headland. This keeps the path in its lane: without it, the outer lanes of a field
        would be driven just outside the field, where no row is near.
        """
        r = int(np.ceil(lanes.spacing))
        ends = np.clip(np.floor(np.stack([p, q])[:, ::-1]).astype(int), 0, np.array(self.shape) - 1)
        lo, hi = ends.min(axis=0), ends.max(axis=0)
        if label > 0:
            x, y, w, h = lanes.boxes[label]
            lo, hi = np.minimum(lo, (y, x)), np.maximum(hi, (y + h - 1, x + w - 1))
        lo = np.maximum(lo - r - 1, 0)
        hi = np.minimum(hi + r + 2, self.shape)
        box = (lo[0], lo[1], hi[0], hi[1])

        def corridor() -> np.ndarray:
            return lanes.labels[lo[0] : hi[0], lo[1] : hi[1]] == label

        def strip() -> np.ndarray:
            yy, xx = np.ogrid[lo[0] : hi[0], lo[1] : hi[1]]
            d = (ends[1] - ends[0]) / max(float(np.hypot(*(ends[1] - ends[0]))), 1e-9)
            return np.abs((yy - ends[0][0]) * d[1] - (xx - ends[0][1]) * d[0]) <= BAND_SPACINGS * lanes.spacing

        regions = ((corridor, strip) if band else (corridor,)) if label > 0 else (strip,)
        for region in regions:
            allowed = region()
            for ey, ex in ends - lo:  # discs where the lane meets the headland
                ya, yb = max(ey - r, 0), min(ey + r + 1, allowed.shape[0])
                xa, xb = max(ex - r, 0), min(ex + r + 1, allowed.shape[1])
                yy, xx = np.ogrid[ya:yb, xa:xb]
                allowed[ya:yb, xa:xb] |= (yy - ey) ** 2 + (xx - ex) ** 2 <= r * r
            for blocked in self._obstacles():
                s, g = self._ends(p, q, blocked)
                if s is None or g is None:
                    continue
                cells = self._search(s, g, blocked, box, weight, allowed, moves_checked=moves_checked)
                if cells is not None:
                    return cells
        return None


def _distance(rows: np.ndarray) -> np.ndarray:
    """Distance (px, float32) from each pixel centre to the nearest True pixel's centre
    (OpenCV's 5x5 chamfer, within 2 % of Euclidean); the grid's diagonal where none is True."""
    if rows.any():
        return cv2.distanceTransform((~rows).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_5)
    return np.full(rows.shape, np.float32(np.hypot(*rows.shape)), np.float32)


def edge_offsets(clearance: float) -> tuple[np.ndarray, np.ndarray]:
    """The offsets (dy, dx) of the row pixels whose square lies closer than ``clearance`` px
    to a cell's centre: max(|dx| - 1/2, 0)^2 + max(|dy| - 1/2, 0)^2 < clearance^2 (the
    offset (0, 0), the row pixel itself, always)."""
    r = max(int(np.ceil(clearance + 0.5)), 0)
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    gap = np.maximum(np.abs(yy) - 0.5, 0.0) ** 2 + np.maximum(np.abs(xx) - 0.5, 0.0) ** 2
    near = gap < clearance**2
    near[r, r] = True
    return yy[near], xx[near]


def grow_rows(rows: np.ndarray, clearance: float) -> np.ndarray:
    """The cells whose centre lies closer than ``clearance`` px to a True pixel's square (the
    rows themselves included): what a vehicle whose centre line keeps ``clearance`` from every
    row pixel's edges may not enter (a disc of offsets between pixel centres, as before,
    let the path pass 0.7 px from a row pixel's corner at a diagonal step)."""
    rows = np.asarray(rows, bool)
    dy, dx = edge_offsets(clearance)
    if len(dy) == 1:
        return rows.copy()  # a new array, as below (callers mark more cells in it)
    r = int(np.abs(dy).max())
    element = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
    element[dy + r, dx + r] = 1
    return cv2.dilate(rows.astype(np.uint8), element).astype(bool)


def _mid_labels(cells: np.ndarray, lanes: LaneMap, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The corridor labels (``lanes.labels``) of the path ``cells`` (K, 2) [row, col] from p
    to q (x, y px) at its cells farther than a row spacing from both ends."""
    xy = cells[:, ::-1] + 0.5
    r = lanes.spacing
    mid = (np.hypot(*(xy - p).T) > r) & (np.hypot(*(xy - q).T) > r)
    return lanes.labels[cells[mid, 0], cells[mid, 1]]


def lane_share(cells: np.ndarray, lanes: LaneMap, own: int, p: np.ndarray, q: np.ndarray) -> float:
    """The share of the path ``cells`` of lane ``own`` (as ``_mid_labels``) that lies in its
    own corridor (1.0 when no cell is far from the ends)."""
    lab = _mid_labels(cells, lanes, p, q)
    return float(np.count_nonzero(lab == own)) / len(lab) if len(lab) else 1.0


def in_other_lane(cells: np.ndarray, lanes: LaneMap, own: int, p: np.ndarray, q: np.ndarray) -> bool:
    """Whether the path ``cells`` (K, 2) [row, col] of the lane with corridor label ``own``
    (from point p to q, x, y px) runs mostly along other lanes: more than OTHER_LANE_SHARE of its cells farther
    than a row spacing from both ends lie in corridors of other lanes (``lanes.labels``), and
    more of them than in its own. Such a path is the only one when the lane itself is closed
    (rows touching, or the clearance); it drives a neighbour, not the lane. Lanes with no
    corridor (label 0) are never rejected: their corridor is not known."""
    if own <= 0:
        return False
    lab = _mid_labels(cells, lanes, p, q)
    if not len(lab):
        return False
    other = np.count_nonzero((lab != 0) & (lab != own))
    return other > OTHER_LANE_SHARE * len(lab) and other > np.count_nonzero(lab == own)


def _lane_path(grid: Grid, p: np.ndarray, q: np.ndarray, lanes: LaneMap | None, label: int,
               weight: float) -> tuple[np.ndarray | None, str]:
    """A lane's own path from its entry p to its exit q (x, y px): (cells, "ok"), or (None,
    why): "through" (the only path runs along a neighbouring lane: the lane is closed at this
    clearance, and that path would count it as driven), "detour" (it goes round the lane,
    through the headland, outside its corridor) or "none". In the lane's corridor (label >
    0) or its band first, then in the window round its ends (a lane's own path lies near its
    corridor, ``lane_share``; the whole grid only detours round its rows); without a
    corridor over the whole grid."""
    cells = grid.lane(p, q, lanes, label, weight) if lanes is not None else None
    if cells is None and lanes is not None and label > 0:
        cells = _rescue(grid, p, q, lanes, label, weight)
    free_search = cells is None  # a search outside the lane's corridor and band
    if cells is None:
        cells = grid.segment(p, q, weight, whole_grid=label <= 0, parts=lanes is not None)
    if cells is None and label <= 0:  # (no corridor: its path is the free search's, rescued as the headland's)
        cells = _rescue_segment(grid, p, q, weight)
    if cells is None:
        return None, "none"
    if label > 0 and in_other_lane(cells, lanes, label, p, q):
        return None, "through"
    if label > 0 and free_search and lane_share(cells, lanes, label, p, q) < OWN_LANE_SHARE:
        return None, "detour"
    return cells, "ok"


class Rescued(np.ndarray):
    """A lane's cells whose path vertices are not the cells' own (``Grid.vertex``): ``xy``
    (K, 2) net px, one per cell, chosen by ``_rescue``."""

    xy: np.ndarray


RESCUE_REACH = 2  # cells either side of a move the exact checks refused whose points are chosen anew


def _rescue(grid: Grid, p, q, lanes: LaneMap, label: int, weight: float) -> Rescued | None:
    """A lane's own path through its corridor where the search found none only because of
    its moves' exact checks (``Grid.forbid``): each cell has one vertex, and in a lane a
    little wider than twice the clearance consecutive cells' vertices lay on either edge of
    the strip that keeps it, so every move between them grazed a row (the sample's lane 2,
    0.58 m wide at its narrowest, was closed to a 0.5 m robot). The path is searched without those checks; near each move they refuse, the
    cells' points (centre + OFFSETS) are chosen anew by dynamic programming, the shortest
    sequence whose every point and segment keeps the clearance exactly. None when there is
    no such sequence (the lane is closed)."""
    if not isinstance(grid.clear, SourceRows) or grid.clearance <= 0:
        return None
    return _revertex(grid, grid.lane(p, q, lanes, label, weight, moves_checked=False, band=False))


def _rescue_segment(grid: Grid, p, q, weight: float) -> Rescued | None:
    """A headland path from p to q (x, y px) as ``_rescue`` finds a lane's: where their
    cells lie in one part of the free space but A* with its moves' exact checks cannot walk
    between them (``Grid.walk_part``), the path is searched without those checks and its
    points near the refused moves chosen anew. A lane rescued so ends in a pocket of that
    walk (satellite_curved_dev img113 at 0.32 m/px: its first lane's exit), from which
    no plain search led on (1 of 40 lanes planned). None otherwise."""
    if not isinstance(grid.clear, SourceRows) or grid.clearance <= 0:
        return None
    s, g = grid._ends(p, q, grid.blocked)
    if s is None or g is None or grid.part[s[0], s[1]] != grid.part[g[0], g[1]]:
        return None
    key = (int(grid.walk_part[s[0], s[1]]), int(grid.walk_part[g[0], g[1]]))
    if key[0] == key[1]:
        return None  # (the plain search could walk it: not the moves' checks)
    if key in grid.rescues_failed:
        return None  # (its passages refused once: a path stuck in a pocket asks for every lane left)
    cells = _revertex(grid, grid._search(s, g, grid.blocked, (0, 0, *grid.shape), weight, moves_checked=False))
    if cells is None:
        grid.rescues_failed.add(key)
    return cells


def _revertex(grid: Grid, cells: np.ndarray | None) -> Rescued | None:
    """``cells`` (K, 2) [row, col] found without the moves' exact checks, with their points
    near each refused move chosen anew (``_rescue``); None when none keeps the clearance."""
    if cells is None or len(cells) < 2:
        return None
    d = np.diff(cells, axis=0)
    move = np.array([int(np.flatnonzero((_DY == dy) & (_DX == dx))[0]) for dy, dx in d])
    refused = (grid.forbid[cells[:-1, 0], cells[:-1, 1]] >> move.astype(np.uint8)) & 1
    bad = np.flatnonzero(refused)
    if not len(bad):
        return None  # (not the moves' checks: the caller's searches follow)
    own = grid.clear.vertices(cells, grid.vertex)
    free = np.zeros(len(cells), bool)
    for k in bad:
        free[max(1, k - RESCUE_REACH + 1):min(len(cells) - 1, k + RESCUE_REACH + 1)] = True
    # candidates of each cell: its own vertex where it is not free, else every point keeping C
    cand = []
    for i, (row, col) in enumerate(cells):
        if not free[i]:
            cand.append(own[i:i + 1])
            continue
        pts = np.array([col + 0.5, row + 0.5]) + OFFSETS
        keep = grid.clear.points_clear(pts, grid.clearance)
        if not keep.any():
            return None
        cand.append(pts[keep])
    cost = [np.zeros(1)]
    back = [np.zeros(1, int)]
    for i in range(1, len(cells)):
        a, b = cand[i - 1], cand[i]
        fixed = not (free[i - 1] or free[i])
        here = np.full(len(b), np.inf)
        came = np.zeros(len(b), int)
        for jb, pb in enumerate(b):
            for ja, pa in enumerate(a):
                if not np.isfinite(cost[-1][ja]):
                    continue
                c = cost[-1][ja] + float(np.hypot(*(pb - pa)))
                if c < here[jb] and (fixed and not refused[i - 1] or grid.clear.segment_clear(pa, pb, grid.clearance)):
                    here[jb], came[jb] = c, ja
        if not np.isfinite(here).any():
            return None
        cost.append(here)
        back.append(came)
    xy = np.empty((len(cells), 2))
    j = int(np.argmin(cost[-1]))
    for i in range(len(cells) - 1, -1, -1):
        xy[i] = cand[i][j]
        j = int(back[i][j])
    out = cells.view(Rescued)
    out.xy = xy
    return out


def _enclosed(grid: Grid, p: np.ndarray) -> bool:
    """Whether the lane end p (x, y px) lies in a pocket of free space (no free cell near,
    or a part of it smaller than POCKET_SPACINGS2 square row spacings): nothing reaches it,
    where a lane from an end in the open whose own path fails is closed at the clearance."""
    s = grid.snap_point(p, grid.blocked)
    return s is None or grid.part_cells[grid.part[s[0], s[1]]] < POCKET_SPACINGS2 * grid._centre[1] ** 2


def _start(grid: Grid, xy: np.ndarray, lane: np.ndarray) -> int:
    """The waypoint (index in driving order) the path starts at: the first one in the part of
    the free space (``Grid.part``) that holds the most lanes, both ends in it. The path never
    leaves the part it starts in (A* moves within one), so a route whose first lanes lie
    apart from the rest (fenced in by rows grown by the clearance) would drive those and
    reach none of the others. Ties go to the part reached first; 0 when no lane has both
    ends in one part."""
    if len(xy) < 3:
        return 0
    part = np.zeros(len(xy), np.int64)  # 0: no free cell near (the rows' label)
    for i, p in enumerate(xy):
        s = grid.snap_point(p, grid.blocked)
        if s is not None:
            part[i] = grid.part[s[0], s[1]]
    lanes_in: dict[int, tuple[int, int]] = {}  # part -> (its lanes, its first waypoint)
    for k in np.unique(lane):
        ends = np.flatnonzero(lane == k)
        if len(ends) == 2 and part[ends[0]] > 0 and part[ends[0]] == part[ends[1]]:
            q = int(part[ends[0]])
            n, first = lanes_in.get(q, (0, len(xy)))
            lanes_in[q] = (n + 1, min(first, int(ends[0])))
    if not lanes_in:
        return 0
    best = max(lanes_in, key=lambda q: (lanes_in[q][0], -lanes_in[q][1]))
    return int(np.flatnonzero(part == best)[0])


def _compress(cells: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop the vertices (cells, or their points) where the path goes straight on by the same
    step (the polyline is unchanged), except the indices in ``keep`` (the waypoints' cells, so
    each waypoint stays a vertex); also returns where the ``keep`` ones are in the result."""
    if len(cells) < 3:
        return cells, np.minimum(np.asarray(keep, np.int64), max(len(cells) - 1, 0))
    d = np.diff(cells, axis=0)
    turn = np.concatenate([[True], np.any(d[1:] != d[:-1], axis=1), [True]])
    turn[keep] = True
    return cells[turn], (np.cumsum(turn) - 1)[keep]


@dataclass(frozen=True)
class PathPrep:
    """What ``plan_path`` needs before the detections, started in the background
    (``prepare_path``): ``grid`` returns, when it is done, the search's ``Grid``;
    ``corridors`` is the ordering's ``order.corridors.prepare_corridors`` (None: the ordering
    finds its own)."""

    grid: Callable[[], Grid]
    corridors: tuple | None


# Fields of at most this many net px are prepared in background threads (``prepare_path``);
# larger ones in sequence, when first needed: beside the network's buffers, the grid and the
# corridors raised the peak memory of an 18.5 M px one-block field from 1.73 to 2.41 GB
# (/usr/bin/time -v, GeoPackage out), over the 2 GB that MAX_NET_PIXELS is sized for. A
# satellite field is 0.3-0.6 M net px.
BACKGROUND_MAX_PX = 4_000_000


def prepare_path(mask: np.ndarray, config: Config = DEFAULT, clearance_px: float | None = None,
                 clear: SourceRows | None = None, obstacles: np.ndarray | None = None,
                 max_detections: int | None = None) -> PathPrep:
    """Start building, in background threads, what ``plan_path`` (the same mask, config,
    clearance, clear and obstacles) needs of the mask alone: the search grid (the rows grown
    by the clearance, the moves that graze them: ``Grid``) and, with ``max_detections`` (at
    least the number of detections the path will be planned through) and the corridors'
    ordering, the corridors. ``deepway plan`` starts them before the network runs, and they
    run beside it on the other core (the kernels release the GIL). A field over BACKGROUND_MAX_PX
    is built in sequence instead, when ``plan_path`` asks for it."""
    blocked = mask if obstacles is None else (mask | obstacles)
    clearance = DEFAULT_CLEARANCE_PX if clearance_px is None else clearance_px
    args = (Grid, blocked, clearance, config.centre_cost, DEFAULT_SPACING_PX, clear)
    if mask.size > BACKGROUND_MAX_PX:  # in sequence, when asked for (memory)
        return PathPrep(when_asked(*args, budget=True), None)
    grid = in_background(*args, budget=True)
    corridors = None
    if max_detections is not None and config.ordering == "corridors":
        from ..order.corridors import prepare_corridors

        corridors = prepare_corridors(mask, max_detections, start=in_background)
    return PathPrep(grid, corridors)


def plan_path(
    mask: np.ndarray,
    detections: Detections,
    config: Config = DEFAULT,
    clearance_px: float | None = None,
    spacing_px: float | None = None,
    clear: SourceRows | None = None,
    obstacles: np.ndarray | None = None,
    prepared: PathPrep | None = None,
) -> PlannedPath:
    """Order the detections (``config.ordering``: ``order.corridors.order_corridors`` or
    ``order.lanes.order_field``) and plan the path through them.

    mask (H, W) bool, True = row, in the frame of the detections (net px); the lanes are
    found between its rows. obstacles: the ground the path may not enter besides (nodata,
    outside a block), kept clear of like rows but no row of the ordering's (a nodata border
    taken for a row made a lane of the headland along it and split the field's corridors).
    clearance_px:
    rows are grown by this many px (the caller converts ``config.clearance_m`` with the
    field's ground resolution); None: DEFAULT_CLEARANCE_PX. Never raises on a strange
    field: what is missing is listed in ``PlannedPath.left_out``. spacing_px: the row spacing
    in net px when measured already (``order.order_field``). clear: the source raster's rows
    the clearance is kept from instead of the mask's (``plan.smooth.SourceRows``).
    prepared: ``prepare_path`` of the same arguments, started earlier; else the grid is built
    in the background while the detections are ordered.
    """
    if prepared is None:
        prepared = prepare_path(mask, config, clearance_px, clear, obstacles)
    waypoints, lanes = order_detections(mask, detections, config, spacing_px, prepared.corridors)
    grid = None
    if len(waypoints):  # (none: nothing to search, and no grid to wait for or build)
        grid = prepared.grid()
        grid.set_spacing(DEFAULT_SPACING_PX if lanes is None else lanes.spacing)
    blocked = mask if obstacles is None else (mask | obstacles)
    return plan_ordered(blocked, waypoints, config, clearance_px, lanes, clear, grid=grid)


def plan_ordered(
    mask: np.ndarray,
    waypoints: OrderedWaypoints,
    config: Config = DEFAULT,
    clearance_px: float | None = None,
    lanes: LaneMap | None = None,
    clear: SourceRows | None = None,
    grid: Grid | None = None,
) -> PlannedPath:
    """Plan the path through waypoints already in driving order (same frame as the mask).

    lanes: the corridors ``order.order_field`` found; each lane is then driven inside its own
    corridor. Without it (waypoints ordered elsewhere) the search is free.

    A lane whose A -> B segment has no path, or that cannot be reached, is left out: the path
    goes on from where it is to the next waypoint it can reach.
    """
    notes = list(waypoints.left_out)
    lanes_total = len(np.unique(waypoints.lane))
    if len(waypoints) == 0:
        return PlannedPath(np.zeros((0, 2)), waypoints, 0, 0, notes or ["no waypoints"])
    clearance = DEFAULT_CLEARANCE_PX if clearance_px is None else clearance_px
    if grid is None:  # (``plan_path`` builds it in the background)
        grid = Grid(mask, clearance, config.centre_cost, DEFAULT_SPACING_PX if lanes is None else lanes.spacing,
                    clear, budget=True)
    xy = waypoints.xy
    pieces = []
    given = []  # each piece's vertices where they are not its cells' own (``Rescued``), else None
    at = _start(grid, xy, np.asarray(waypoints.lane))  # index of the waypoint the path has reached
    last = None  # the last cell of the path so far
    driven, failed, through, detour, closed = set(), set(), set(), set(), set()
    tried = set()  # the lanes whose own path was searched
    ahead = {}  # lane -> its own path and verdict, searched before the path goes to its entry
    skip = -1  # the exit of a closed lane: not driven to either

    def note(lane: int, cells, verdict: str, ends) -> None:
        """Why a lane's own path failed (``_lane_path``'s verdict): closed at the clearance
        unless one of the points ``ends`` lies in a pocket of free space, or the budget is
        spent (a search may have stopped short)."""
        if verdict == "through":
            through.add(lane)
        elif verdict == "detour":
            detour.add(lane)
        elif cells is None and grid.budget > 0 and not any(_enclosed(grid, e) for e in ends):
            closed.add(lane)

    failed.update(int(lane) for lane in waypoints.lane[:at])  # in parts of the free space the path never enters
    for i in range(at + 1, len(xy)):
        if i == skip:
            continue
        lane = int(waypoints.lane[i])
        inside = at == i - 1 and waypoints.lane[at] == lane
        label = int(lanes.lane_label[lane]) if lanes is not None else 0
        if not inside and i + 1 < len(xy) and int(waypoints.lane[i + 1]) == lane and grid.budget > 0:
            # i is the lane's entry: a lane closed at the clearance is not worth the trip to
            # its entry (nor its exit); an open one's path is kept for when the path gets there
            tried.add(lane)
            ahead[lane] = _lane_path(grid, xy[i], xy[i + 1], lanes, label, config.astar_weight)
            cells, verdict = ahead[lane]
            if cells is None:
                note(lane, cells, verdict, (xy[i], xy[i + 1]))
                failed.add(lane)
                skip = i + 1
                continue
        if inside:
            tried.add(lane)
            if lane in ahead:  # (searched from this entry to this exit already)
                cells, verdict = ahead.pop(lane)
            else:
                cells, verdict = _lane_path(grid, xy[at], xy[i], lanes, label, config.astar_weight)
            # (its entry is asked about only when the path has not reached it)
            note(lane, cells, verdict, (xy[i],) if pieces else (xy[i], xy[at]))
        else:
            cells = grid.segment(xy[at], xy[i], config.astar_weight)
            if cells is None:
                cells = _rescue_segment(grid, xy[at], xy[i], config.astar_weight)
        if cells is None:
            failed.add(lane)
            if not pieces:  # nothing driven yet: the path starts at this waypoint instead (the
                at = i  # first one may lie in a pocket of free space that reaches no other)
            continue
        if last is not None and np.abs(cells[0] - last).max() > 1:
            # the two searches snapped the shared waypoint to different free cells: join them
            # through free cells (the grown rows as obstacles), never by a straight jump
            bridge = grid.bridge(last, cells[0], config.astar_weight)
            if bridge is None:
                failed.add(lane)
                continue
            pieces.append(bridge[1:])
            given.append(None)
        given.append(None if not isinstance(cells, Rescued) else (cells.xy if not pieces else cells.xy[1:]))
        pieces.append(np.asarray(cells) if not pieces else np.asarray(cells)[1:])
        last = cells[-1]
        if inside:
            driven.add(lane)
        at = i
    for lane in sorted(failed - tried):
        # a lane whose entry no path reached: is the lane itself closed? (searched after the
        # path is planned, with the budget left: the reason is told right, the path unchanged)
        ends = np.flatnonzero(waypoints.lane == lane)
        if len(ends) != 2 or grid.budget <= 0:
            continue
        p, q = xy[ends[0]], xy[ends[1]]
        if _enclosed(grid, p) or _enclosed(grid, q):
            continue  # an end in a pocket of free space: nothing reaches it, rightly said
        label = int(lanes.lane_label[lane]) if lanes is not None else 0
        cells, verdict = _lane_path(grid, p, q, lanes, label, config.astar_weight)
        note(lane, cells, verdict, ())
    # (a lane whose entry no path reached before anything was driven is where the path starts:
    # it may be driven after all)
    failed -= driven
    missed = []  # the lanes left out, with their ends, for the left_out layer
    for lane in sorted(failed):
        if lane in through:
            reason = "closed; its only collision-free path runs along another lane"
        elif lane in detour:
            reason = "closed; its only collision-free path goes round it, outside its corridor"
        elif lane in closed:
            reason = "closed; no collision-free path along it keeps the clearance"
        else:
            reason = ("no collision-free path reaches it" if grid.budget > 0 else
                      "no collision-free path reaches it within the field's search budget (most lanes closed?)")
        notes.append(f"lane {lane}: {reason}")
        ends = xy[waypoints.lane == lane]
        if len(ends) >= 2:
            missed.append((lane, np.asarray(ends, float).copy(), reason))
    missed = tuple(missed)
    corridors = () if lanes is None else lanes.lane_lines()
    if not pieces:
        return PlannedPath(np.zeros((0, 2)), waypoints, lanes_total, 0, notes, missed=missed, corridors=corridors)
    ends = np.cumsum([len(piece) for piece in pieces]) - 1
    vertices = np.concatenate([grid.clear.vertices(piece, grid.vertex) if xy is None else xy
                               for piece, xy in zip(pieces, given)])
    path, at_ends = _compress(vertices, np.concatenate([[0], ends]))
    # the staircase straightened where the clearance allows (each waypoint stays a vertex); at
    # clearance 0 (the paper's protocol, a path through free pixels) it stays as searched. (It
    # stayed so below half a px too: a field of rows 11 m apart, whose net px are 0.93 m, had a
    # 0.3 m clearance of 0.32 px, and its path and mission were a staircase of 664 vertices,
    # every leg turning by over 20 degrees: satellite_curved_dev img118)
    if grid.clearance > 0:
        path = path[shortcut(path, at_ends, grid.clear, grid.clearance)]
    return PlannedPath(path, waypoints, lanes_total, len(driven), notes, tuple(sorted(driven)), missed, corridors)

