"""Stage ``plan``: collision-free A* through the ordered waypoints, lanes on their centre line."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rowfields import curved_field, straight_field

from deepway_gis.config import DEFAULT
from deepway_gis.learn.metrics import coverage_score
from deepway_gis.plan.astar import Grid, plan_ordered, plan_path
from deepway_gis.types import GROUP_A, GROUP_B, Detections, OrderedWaypoints


def _det(*parts: np.ndarray) -> Detections:
    xy = np.concatenate(parts)
    return Detections(xy, np.full(len(xy), 0.95))


def grown(mask: np.ndarray, clearance: float) -> np.ndarray:
    """Rows grown by ``clearance`` px, computed independently of the planner (dilation by a
    disc of pixel centres)."""
    r = int(np.floor(clearance))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = ((yy**2 + xx**2) <= clearance**2).astype(np.uint8)
    return cv2.dilate(mask.astype(np.uint8), disc).astype(bool)


def path_cells(path_xy: np.ndarray, step: float = 0.05) -> np.ndarray:
    """(K, 2) [row, col] of every pixel the polyline passes, sampled every ``step`` px."""
    pts = [path_xy[:1]]
    for p, q in zip(path_xy[:-1], path_xy[1:]):
        n = max(int(np.ceil(np.linalg.norm(q - p) / step)), 1)
        pts.append(p + np.linspace(0, 1, n + 1)[1:, None] * (q - p))
    pts = np.concatenate(pts)
    return np.unique(np.floor(pts[:, ::-1]).astype(int), axis=0)


def assert_collision_free(mask: np.ndarray, path_xy: np.ndarray, clearance: float) -> None:
    cells = path_cells(path_xy)
    h, w = mask.shape
    assert np.all((cells >= 0) & (cells < (h, w)))
    assert not grown(mask, clearance)[cells[:, 0], cells[:, 1]].any()


FIELDS = {
    "straight": lambda: straight_field(angle_deg=0),
    "rotated": lambda: straight_field(angle_deg=33),
    "short rows": lambda: straight_field(n_rows=9, lengths=[150, 150, 80, 80, 150, 150, 150, 120, 120], angle_deg=100),
    "curved": curved_field,
}


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("clearance", [1.0, 2.0])
def test_path_is_collision_free_and_drives_every_lane_once(name, clearance):
    mask, a, b = FIELDS[name]()
    path = plan_path(mask, _det(a, b), clearance_px=clearance)
    assert path.left_out == []
    assert path.complete
    assert path.lanes_total == path.lanes_planned == len(a)
    assert_collision_free(mask, path.xy, clearance)
    w = path.waypoints
    cs = coverage_score(mask, path.xy, w.xy, w.group, n_rows=len(a) - 1)
    assert cs.score == 1.0


def test_path_passes_every_waypoint():
    mask, a, b = straight_field(angle_deg=12)
    path = plan_path(mask, _det(a, b))
    d = np.linalg.norm(path.xy[:, None] - path.waypoints.xy[None], axis=2).min(axis=0)
    assert np.all(d < 1.0)


def test_lanes_are_driven_on_their_centre_line():
    mask, a, b = straight_field(angle_deg=0, spacing=16.0)
    path = plan_path(mask, _det(a, b), clearance_px=1.0)
    rows_y = np.unique(np.nonzero(mask)[0])
    cells = path_cells(path.xy)
    cells = cells[(cells[:, 1] > 60) & (cells[:, 1] < 180)]  # well inside the lanes
    assert len(cells)
    centre_y = cells[:, 0] + 0.5
    dist = np.abs(centre_y[:, None] - (rows_y[None] + 0.5)).min(axis=1)
    assert dist.min() >= 6.0  # rows 16 px apart, 2 px thick: the centre is 7.5 px from both


def test_diagonal_squeeze_is_forbidden():
    mask = np.zeros((40, 40), bool)
    mask[:20, 19] = True  # a wall with a gap only a diagonal move could pass
    mask[20:, 20] = True
    start, goal = np.array([10.5, 30.5]), np.array([30.5, 10.5])
    assert Grid(mask, 0.0, 0.0, 10.0).segment(start, goal, 1.0) is None
    mask[39, 20] = False  # a real opening at the bottom
    cells = Grid(mask, 0.0, 0.0, 10.0).segment(start, goal, 1.0)
    assert cells is not None and (39, 20) in map(tuple, cells)
    assert not mask[cells[:, 0], cells[:, 1]].any()


def test_a_route_that_exists_is_found_past_the_expansion_cap(monkeypatch):
    """A search of the grid planner's field grid whose ends A*'s moves connect (``walk_part``)
    may expand past MAX_EXPAND (CONNECTED_EXPAND_PER_PX per px, at most their part): a long
    field's one headland route round dead-end lanes took more than MAX_EXPAND expansions
    (satellite_curved_dev img141 at 0.06 m/px planned 6 of 20 lanes). Ends that are not
    connected are refused without a search."""
    from deepway_gis.plan import astar

    mask = np.zeros((60, 200), bool)
    for x in range(10, 190, 6):  # a comb: dead-end slots open to the top, the way round at the bottom
        mask[0:50, x] = True
    start, goal = np.array([5.5, 2.5]), np.array([195.5, 2.5])
    monkeypatch.setattr(astar, "MAX_EXPAND", 300)
    monkeypatch.setattr(astar, "WINDOW_EXPAND_MIN", 300)
    grid = Grid(mask, 0.0, 0.0, 6.0, budget=True)  # the grid planner's field grid
    cells = grid.segment(start, goal, 1.0)
    assert cells is not None and int(grid._used[0]) > 300 and not mask[cells[:, 0], cells[:, 1]].any()
    assert Grid(mask, 0.0, 0.0, 6.0).segment(start, goal, 1.0) is None  # a vehicle planner's window: capped
    mask[50:, 100] = True  # a wall across the way round: no route
    grid = Grid(mask, 0.0, 0.0, 6.0, budget=True)
    assert grid.segment(start, goal, 1.0) is None


def test_a_clearance_under_half_a_px_is_straightened_too():
    """Rows far apart for their px (11 m at 0.93 m a net px) give the 0.3 m clearance 0.32 px:
    the path was left as A* searched it, a staircase whose every leg turned (satellite_curved_dev
    img118's mission: 664 items). It is straightened as at any clearance but 0, and keeps it."""
    from kinematic import row_edge_distance

    mask, a, b = straight_field(n_rows=5, spacing=12.0, angle_deg=23.0)
    clearance = 0.32
    path = plan_path(mask, _det(a, b), clearance_px=clearance)
    assert path.complete
    assert len(path.xy) <= 2 * path.lanes_planned + 4, len(path.xy)  # straight lanes: their two ends
    pts = np.concatenate([p + np.linspace(0, 1, 50)[:, None] * (q - p) for p, q in zip(path.xy[:-1], path.xy[1:])])
    assert row_edge_distance(pts, mask).min() >= clearance - 1e-9
    staircase = plan_path(mask, _det(a, b), clearance_px=0.0)  # the paper's protocol: as searched
    assert len(staircase.xy) > 3 * len(path.xy)


def test_waypoint_inside_a_row_is_moved_out():
    mask, a, b = straight_field(angle_deg=0, spacing=12.0)
    rows_y = np.unique(np.nonzero(mask)[0])
    on_row = np.array([a[0, 0] + 10.0, rows_y[0] + 0.5])
    assert mask[int(on_row[1]), int(on_row[0])]
    waypoints = OrderedWaypoints(np.array([on_row, b[0]]), np.ones(2), np.array([GROUP_A, GROUP_B]), np.zeros(2, int))
    path = plan_ordered(mask, waypoints, clearance_px=1.0)
    assert path.lanes_planned == 1 and path.left_out == []
    assert_collision_free(mask, path.xy, 1.0)


def test_clearance_that_closes_a_lane_falls_back_to_the_rows():
    mask, a, b = straight_field(angle_deg=0, spacing=8.0, thickness=2)
    path = plan_path(mask, _det(a, b), clearance_px=2.5)  # 6 px free, minus 2 x 2.5: closed
    assert path.left_out == []
    assert path.lanes_planned == len(a)
    cells = path_cells(path.xy)
    assert not mask[cells[:, 0], cells[:, 1]].any()  # still never on a row


def fenced(mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``mask`` with a square fence of row pixels round the point xy (a lane end)."""
    box = np.zeros_like(mask)
    c = np.floor(xy).astype(int)
    cv2.rectangle(box.view(np.uint8), (c[0] - 4, c[1] - 4), (c[0] + 4, c[1] + 4), 1, 1)
    return mask | box


def _pinched_field():
    """straight_field with lane 3 (between rows 3 and 4) pinched to a 3 px gap half-way:
    open at a clearance of 1 px, closed at 2 px, while its neighbours stay open."""
    mask, a, b = straight_field(angle_deg=0)
    rows = np.unique(np.nonzero(mask)[0]).reshape(-1, 3)  # 3 px thick rows
    mask = mask.copy()
    x = int(a[3][0] + 60)
    mask[rows[3, -1] + 1 : rows[4, 0] - 3, x : x + 6] = True
    return mask, a, b


def test_a_lane_closed_by_the_clearance_is_not_driven_through_its_neighbour():
    """The only path between a closed lane's ends runs along the open lane beside it: that
    drives the neighbour, not the lane, which is left out and reported (it counted as driven)."""
    mask, a, b = _pinched_field()
    det = _det(a, b)
    open_ = plan_path(mask, det, clearance_px=1.0)
    assert open_.complete and open_.lanes_planned == len(a)
    closed = plan_path(mask, det, clearance_px=2.0)
    assert closed.lanes_total == len(a) and closed.lanes_planned == len(a) - 1 and not closed.complete
    (lane,) = set(range(len(a))) - set(closed.driven)
    wp = closed.waypoints.xy[closed.waypoints.lane == lane]
    assert np.all(np.abs(wp[:, 1] - a[3][1]) < 2)  # the pinched one
    assert closed.left_out == [f"lane {lane}: closed; its only collision-free path runs along another lane"]
    ((m_lane, m_ends, m_reason),) = closed.missed  # the left_out layer's feature
    assert m_lane == lane and m_reason == "closed; its only collision-free path runs along another lane"
    np.testing.assert_allclose(m_ends, wp)
    assert_collision_free(mask, closed.xy, 2.0)


def test_the_path_does_not_go_to_a_closed_lanes_ends():
    """A lane the clearance closes is found closed before the path goes to its entry: the
    path goes on from the lane before it to the lane after it (before, it drove to the closed
    lane's entry and from there round the field: satellite_curved_dev img141's path went
    round the outside of its block to the mouth of a closed lane and back)."""
    mask, a, b = _pinched_field()
    path = plan_path(mask, _det(a, b), clearance_px=2.0)
    (lane,) = set(range(len(a))) - set(path.driven)
    closed = path.missed[0][1]  # the closed lane's two ends
    gap = np.hypot(*(path.xy[:, None, :] - closed[None, :, :]).transpose(2, 0, 1)).min()
    assert gap > 6.0, gap  # half a spacing: it passes them by at most in the headland
    assert path.lanes_planned == len(a) - 1
    assert_collision_free(mask, path.xy, 2.0)


def test_a_closed_lane_is_not_driven_by_a_detour_round_its_rows():
    """A lane closed half-way by the clearance whose two ends are joined only round the outside
    of its rows, through the headland: that path drives no lane (satellite img26 said 11 of 174
    lanes, with none driven); the lane is left out, with the reason."""
    mask, a, b = straight_field(n_rows=2, angle_deg=0)
    rows = np.unique(np.nonzero(mask)[0]).reshape(-1, 3)  # 3 px thick rows
    mask = mask.copy()
    x = int(a[0][0] + 60)
    mask[rows[0, -1] + 1 : rows[1, 0] - 3, x : x + 6] = True  # a 3 px gap: open at 1 px, closed at 2
    assert plan_path(mask, _det(a, b), clearance_px=1.0).complete
    path = plan_path(mask, _det(a, b), clearance_px=2.0)
    assert path.lanes_total == 1 and path.lanes_planned == 0 and not path.complete
    reason = "closed; its only collision-free path goes round it, outside its corridor"
    assert path.left_out == [f"lane 0: {reason}"]
    ((lane, _, m_reason),) = path.missed
    assert lane == 0 and m_reason == reason


def test_in_other_lane_measures_the_path_against_the_corridors():
    from deepway_gis.order.lanes import LaneMap
    from deepway_gis.plan.astar import in_other_lane

    labels = np.zeros((40, 100), np.int32)
    labels[5:15] = 1
    labels[25:35] = 2
    lanes = LaneMap(labels, np.zeros((3, 4), int), np.array([1, 2]), 10.0)
    along = lambda y: np.column_stack([np.full(100, y), np.arange(100)])  # noqa: E731
    p, q = np.array([0.5, 10.5]), np.array([99.5, 10.5])
    assert not in_other_lane(along(10), lanes, 1, p, q)  # its own corridor
    assert in_other_lane(along(30), lanes, 1, p, q)  # the neighbour's
    assert not in_other_lane(along(20), lanes, 1, p, q)  # between (no corridor): not another lane's
    assert not in_other_lane(along(30), lanes, 0, p, q)  # a lane without a corridor is never rejected
    near_ends = np.concatenate([along(30)[:8], along(10)[8:92], along(30)[92:]])
    assert not in_other_lane(near_ends, lanes, 1, p, q)  # cells within a spacing of the ends do not count


def test_unreachable_lane_is_reported():
    mask, a, b = straight_field(angle_deg=0)
    waypoints = OrderedWaypoints(
        np.array([a[2], b[2], b[3], a[3]]),
        np.ones(4),
        np.array([GROUP_A, GROUP_B, GROUP_B, GROUP_A]),
        np.array([0, 0, 1, 1]),
    )
    path = plan_ordered(fenced(mask, a[3]), waypoints, clearance_px=0.5)
    assert path.lanes_total == 2 and path.lanes_planned == 1
    assert path.left_out and "lane 1" in path.left_out[0]


def test_a_closed_lane_is_reported_closed_not_unreached():
    """A lane the clearance closes is left out as closed, whether or not the path reached its
    entry: "no collision-free path reaches it" is kept for an entry in a pocket of free space
    the path never enters (before, every lane whose entry or own path failed was "unreached",
    although the lane itself had no path: satellite_curved_dev img120, img124, img141)."""
    mask, a, b = straight_field(angle_deg=0)
    wall = mask.copy()
    wall[:, 119:122] = True  # across every lane and beyond the rows: each lane is cut in two
    waypoints = OrderedWaypoints(
        np.array([a[1], b[1], b[2], a[2]]), np.ones(4),
        np.array([GROUP_A, GROUP_B, GROUP_B, GROUP_A]), np.array([0, 0, 1, 1]),
    )
    path = plan_ordered(wall, waypoints, clearance_px=0.5)
    assert path.lanes_planned == 0
    # lane 0's own path was searched; lane 1's entry (across the wall) was never reached
    assert path.left_out == [f"lane {k}: closed; no collision-free path along it keeps the clearance"
                             for k in (0, 1)]


@pytest.mark.parametrize("end", ["entry", "exit"])
def test_a_lane_with_an_end_fenced_in_is_unreached_not_closed(end):
    """A lane whose entry or exit lies in a pocket of free space (fenced in by rows) is left
    out as unreached: its own path fails, but the lane is not closed by the clearance (a
    review found the exit's pocket reported as closed)."""
    mask, a, b = straight_field(angle_deg=0)
    order = [p for k in range(len(a)) for p in ((a[k], b[k]) if k % 2 == 0 else (b[k], a[k]))]
    waypoints = OrderedWaypoints(np.array(order), np.ones(len(order)),
                                 np.array([GROUP_A, GROUP_B] * len(a)), np.repeat(np.arange(len(a)), 2))
    pocket = order[6] if end == "entry" else order[7]  # lane 3, driven b -> a
    path = plan_ordered(fenced(mask, pocket), waypoints, clearance_px=1.0)
    assert path.left_out == ["lane 3: no collision-free path reaches it"]
    assert sorted(path.driven) == [k for k in range(len(a)) if k != 3]


def test_a_first_waypoint_fenced_in_does_not_stop_the_path():
    """A path whose first waypoint lies in a pocket of free space that reaches no other (a
    detection inside a fence of rows) starts at the next waypoint: the other lanes are driven
    (it stopped there, and every lane was left out: satellite_curved_dev img120 at --resample 2)."""
    mask, a, b = straight_field(angle_deg=0)
    waypoints = OrderedWaypoints(
        np.array([a[1], b[1], b[2], a[2], a[3], b[3]]),
        np.ones(6),
        np.array([GROUP_A, GROUP_B, GROUP_B, GROUP_A, GROUP_A, GROUP_B]),
        np.array([0, 0, 1, 1, 2, 2]),
    )
    path = plan_ordered(fenced(mask, a[1]), waypoints, clearance_px=0.5)
    assert path.lanes_total == 3 and path.lanes_planned == 2 and path.driven == (1, 2)
    assert path.left_out == ["lane 0: no collision-free path reaches it"]


def test_too_few_detections_give_an_empty_incomplete_path_with_clusters():
    mask, a, _ = straight_field()
    path = plan_path(mask, _det(a[:1]), DEFAULT.with_(ordering="clusters"))
    assert len(path.xy) == 0 and not path.complete


def test_corridors_plan_lanes_without_detections_from_the_geometry():
    # issue 16: the lanes come from the mask; ends without a detection are inferred (conf 0)
    mask, a, _ = straight_field()
    path = plan_path(mask, _det(a[:1]))
    assert path.complete and path.lanes_total == path.lanes_planned == len(a)
    assert np.count_nonzero(path.waypoints.conf == 0) == 2 * len(a) - 1


def test_search_cost_follows_the_segment_not_the_field():
    mask, a, b = straight_field(angle_deg=0, size=240)
    big = np.zeros((1200, 1200), bool)
    big[:240, :240] = mask
    small_path = plan_path(mask, _det(a, b))
    big_path = plan_path(big, _det(a, b))
    assert np.allclose(small_path.xy, big_path.xy)


def test_window_parts_refuse_only_searches_that_find_nothing():
    """``Grid._search(parts=True)`` labels the window's free parts first: it refuses exactly
    the searches whose ends lie in different parts, which A* could not join either (same
    paths where one exists), and a refused search spends none of the field's budget."""
    rng = np.random.default_rng(5)
    refused = 0
    for trial in range(12):
        mask = rng.random((90, 120)) < 0.08
        mask = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        grid = Grid(mask, 1.0, DEFAULT.centre_cost, 10.0, budget=True)
        free = np.argwhere(~grid.blocked)
        for _ in range(10):
            s, g = free[rng.integers(len(free), size=2)]
            lo = np.maximum(np.minimum(s, g) - 8, 0)
            hi = np.minimum(np.maximum(s, g) + 9, grid.shape)
            box = (lo[0], lo[1], hi[0], hi[1])
            before = grid.budget
            with_parts = grid._search(s, g, grid.blocked, box, 1.2, parts=True)
            spent = before - grid.budget
            without = grid._search(s, g, grid.blocked, box, 1.2)
            assert (with_parts is None) == (without is None)
            if with_parts is not None:
                assert np.array_equal(with_parts, without)
            elif spent == 0:
                refused += 1
    assert refused > 0  # (the random windows do cut some ends apart)


def test_a_window_cut_in_two_is_refused_without_a_search():
    """Two points joined only far round a wall (outside their search window): the window's
    search with ``parts`` is refused at once and spends none of the field's budget; without,
    A* runs to the window's cap and fails the same way."""
    mask = np.zeros((200, 200), bool)
    mask[20:200, 100:103] = True  # a wall open only at the top
    for parts, spends in ((True, False), (False, True)):
        grid = Grid(mask, 1.0, DEFAULT.centre_cost, 10.0, budget=True)
        before = grid.budget
        p, q = np.array([60.5, 180.5]), np.array([140.5, 180.5])
        assert grid.segment(p, q, 1.2, whole_grid=False, parts=parts) is None
        assert (grid.budget < before) == spends
        assert grid.segment(p, q, 1.2, whole_grid=True, parts=parts) is not None  # round the wall


def test_a_failed_search_is_not_repeated_in_the_same_box(monkeypatch):
    """``Grid.segment`` tries its window, then the whole grid: where the window is the whole
    grid and its cap no smaller, the second search would fail the same way and is not run
    (the vehicle planner's sub-cell searches of a lane's box asked it for every closed lane)."""
    import deepway_gis.plan.astar as astar

    calls = []
    kernel = astar._astar

    def counted(*args):
        calls.append(args[10])  # its expansion cap
        return kernel(*args)

    monkeypatch.setattr(astar, "_astar", counted)
    monkeypatch.setattr(astar, "MAX_EXPAND", 10)
    monkeypatch.setattr(astar, "WINDOW_EXPAND_MIN", 10)
    grid = Grid(np.zeros((40, 40), bool), 0.0, DEFAULT.centre_cost, 10.0)
    assert grid.segment(np.array([1.5, 1.5]), np.array([38.5, 38.5]), 1.2) is None  # capped
    assert calls == [10]
    # the grid planner's field grid (budgeted): ends A*'s moves connect may expand more
    calls.clear()
    field = Grid(np.zeros((40, 40), bool), 0.0, DEFAULT.centre_cost, 10.0, budget=True)
    assert field.segment(np.array([1.5, 1.5]), np.array([38.5, 38.5]), 1.2) is not None
    assert calls == [10, 40 * 40]  # the window's cap, then the whole part
    monkeypatch.setattr(astar, "MAX_EXPAND", 100_000)
    calls.clear()
    assert grid.segment(np.array([1.5, 1.5]), np.array([38.5, 38.5]), 1.2) is not None


def _walled_rooms(width=2.809, angle=0.939, offset=0.499, factor=1.472):
    """Two rooms (src px, 40 x 40) parted by a wall of row pixels 4 px thick, with a passage
    ``width`` px wide at ``angle`` through it; the net grid ``factor`` times finer (nearest),
    as a coarse raster is planned. Found by a random search for a passage that is 4-connected
    at the clearance, but that A* with its moves' exact checks cannot walk, and that the
    rescue's points can pass."""
    from deepway_gis.plan.smooth import SourceRows

    yy, xx = np.mgrid[0:40, 0:40] + 0.5
    src = np.zeros((40, 40), bool)
    src[:, 18:22] = True
    n = np.array([-np.sin(angle), np.cos(angle)])
    src[np.abs((xx - 20) * n[0] + (yy - 20 - offset) * n[1]) < width / 2] = False
    size = int(round(40 * factor))
    net = cv2.resize(src.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)
    return src, net, SourceRows(np.ascontiguousarray(src), 40 / size, np.zeros(net.shape, bool))


def test_a_headland_passage_only_the_rescue_passes_is_driven_keeping_the_clearance():
    """A passage whose cells are 4-connected at the clearance but whose moves the exact checks
    all refuse (each cell's one vertex lies off the strip that keeps the clearance) stopped the
    path: satellite_curved_dev img113 at 0.32 m/px drove its first lane, whose exit lay past
    such a passage, then reached none of the 39 others. The headland's path is now searched
    without the moves' checks there and its points chosen anew (``plan.astar._rescue_segment``),
    as a lane's are, and keeps the clearance exactly."""
    from kinematic import row_edge_distance

    from deepway_gis.plan.astar import _rescue_segment

    clearance = 1.624
    src, net, clear = _walled_rooms()
    size = net.shape[0]
    grid = Grid(net, clearance, 0.0, 10.0, clear=clear)
    p, q = np.array([5.5, size / 2]), np.array([size - 5.5, size / 2])
    assert grid.segment(p, q, 1.0) is None
    s, g = grid._ends(p, q, grid.blocked)
    assert grid.part[s[0], s[1]] == grid.part[g[0], g[1]] != 0
    assert grid.walk_part[s[0], s[1]] != grid.walk_part[g[0], g[1]]
    cells = _rescue_segment(grid, p, q, 1.0)
    assert cells is not None
    legs = np.vstack([np.linspace(a, b, 50) for a, b in zip(cells.xy[:-1], cells.xy[1:])])
    assert row_edge_distance(legs * clear.ratio, src).min() >= clearance * clear.ratio - 1e-6

    # in a plan: a lane in each room, the second reached through the passage
    ends = np.array([[8.0, 10.0], [8.0, size - 10.0], [size - 8.0, size - 10.0], [size - 8.0, 10.0]])
    waypoints = OrderedWaypoints(ends, np.ones(4), np.array([GROUP_A, GROUP_B, GROUP_B, GROUP_A]),
                                 np.array([0, 0, 1, 1]))
    path = plan_ordered(net, waypoints, clearance_px=clearance, clear=clear)
    assert path.driven == (0, 1) and path.left_out == []
    legs = np.vstack([np.linspace(a, b, 50) for a, b in zip(path.xy[:-1], path.xy[1:])])
    assert row_edge_distance(legs * clear.ratio, src).min() >= clearance * clear.ratio - 1e-6


def test_the_path_starts_in_the_part_of_the_free_space_with_most_lanes():
    """A route whose first lane lies fenced in, apart from the others, drove that lane and
    reached none of the rest: the path now starts at the first waypoint of the part of the
    free space that holds the most lanes, and the fenced lane is left out as unreached."""
    mask, a, b = straight_field(angle_deg=0)
    fence = mask.copy()
    rows = np.unique(np.nonzero(mask)[0]).reshape(-1, 3)
    x0, x1 = int(a[0][0]) - 6, int(b[0][0]) + 6
    # lane 0 boxed in: its rows, joined at both ends beyond its waypoints
    cv2.rectangle(fence.view(np.uint8), (x0, int(rows[0, 0])), (x1, int(rows[1, -1])), 1, 2)
    order = [p for k in range(len(a)) for p in ((a[k], b[k]) if k % 2 == 0 else (b[k], a[k]))]
    waypoints = OrderedWaypoints(np.array(order), np.ones(len(order)),
                                 np.array([GROUP_A, GROUP_B] * len(a)), np.repeat(np.arange(len(a)), 2))
    path = plan_ordered(fence, waypoints, clearance_px=1.0)
    assert sorted(path.driven) == list(range(1, len(a)))
    assert path.left_out == ["lane 0: no collision-free path reaches it"]
    assert_collision_free(fence, path.xy, 1.0)


def test_a_lane_without_a_corridor_through_such_a_passage_is_driven():
    """A lane with no corridor (waypoints ordered elsewhere) whose ends only the rescued
    search joins was left out as closed, while the same two points as a headland move were
    driven (a review): its free search is rescued too."""
    clearance = 1.624
    _, net, clear = _walled_rooms()
    size = net.shape[0]
    p, q = np.array([5.5, size / 2]), np.array([size - 5.5, size / 2])
    waypoints = OrderedWaypoints(np.array([p, q]), np.ones(2), np.array([GROUP_A, GROUP_B]), np.array([0, 0]))
    path = plan_ordered(net, waypoints, clearance_px=clearance, clear=clear)
    assert path.driven == (0,) and path.left_out == []
