"""Row and lane centre lines (``rowmap``) on fields drawn in the test."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rowfields import curved_field, straight_field

from deepway_gis.rows.rowmap import row_map
from deepway_gis.types import GROUP_A, GROUP_B, OrderedWaypoints

SPACING_M = 2.5  # the generated rows stand for a vineyard 2.5 m apart (sample fields: 2.6-2.9 m)
TOL_M = 0.1  # issue 19: lane centre lines within 0.1 m of mid-way between their rows


def abba(a: np.ndarray, b: np.ndarray) -> OrderedWaypoints:
    """Lanes driven in order, A-B then B-A, as ``order`` gives them."""
    n = len(a)
    first = np.where((np.arange(n) % 2 == 0)[:, None], a, b)
    second = np.where((np.arange(n) % 2 == 0)[:, None], b, a)
    xy = np.stack([first, second], axis=1).reshape(-1, 2)
    even = np.arange(n) % 2 == 0
    group = np.stack([np.where(even, GROUP_A, GROUP_B), np.where(even, GROUP_B, GROUP_A)], axis=1).ravel()
    return OrderedWaypoints(xy, np.ones(2 * n), group, np.repeat(np.arange(n), 2))


def drawn_rows(mask: np.ndarray, key) -> np.ndarray:
    """Each drawn row's mean of ``key`` (a function of (P, 2) pixel centres), sorted: where the
    mask really puts the row (OpenCV's thick lines are not centred on their end points)."""
    _, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    rr, cc = np.nonzero(lab)
    v = key(np.stack([cc + 0.5, rr + 0.5], axis=1))
    return np.sort(np.bincount(lab[rr, cc], v)[1:] / np.bincount(lab[rr, cc])[1:])


@pytest.mark.parametrize("angle", [0.0, 20.0, 63.0, 135.0])
@pytest.mark.parametrize("spacing", [10.0, 12.0])
def test_straight_lanes_lie_mid_way_between_their_rows(angle, spacing):
    mask, a, b = straight_field(angle_deg=angle, spacing=spacing)
    t = np.radians(angle)
    n, centre = np.array([-np.sin(t), np.cos(t)]), np.array([120.0, 120.0])
    offsets = drawn_rows(mask, lambda p: (p - centre) @ n)
    rm = row_map(mask, abba(a, b))
    assert len(rm.rows) == 8 and len(rm.lanes) == 7
    tol_px = TOL_M / (SPACING_M / spacing)
    for lane in rm.lanes:
        mid = 0.5 * (offsets[lane.lane_id] + offsets[lane.lane_id + 1])
        # the first and last vertices run out past the row tips to the waypoints: no rows there
        assert np.abs((lane.xy[1:-1] - centre) @ n - mid).max() < tol_px
        assert abs(lane.width_px - abs(offsets[lane.lane_id + 1] - offsets[lane.lane_id])) < tol_px
    for row in rm.rows:
        d = (row.xy - centre) @ n
        assert np.abs(d - offsets[np.argmin(np.abs(offsets - d.mean()))]).max() < tol_px
        assert row.length_px == pytest.approx(150.0, abs=4.0)  # drawn 150 px, plus line caps


def test_curved_lanes_lie_mid_way_between_their_rows():
    mask, a, b = curved_field()
    centre = np.array([270.0, 270.0])
    radii = drawn_rows(mask, lambda p: np.linalg.norm(p - centre, axis=1))
    rm = row_map(mask, abba(a, b))
    assert len(rm.rows) == 8 and len(rm.lanes) == 7
    tol_px = TOL_M / (SPACING_M / 12.0)
    for lane in rm.lanes:
        mid = 0.5 * (radii[lane.lane_id] + radii[lane.lane_id + 1])
        assert np.abs(np.linalg.norm(lane.xy[1:-1] - centre, axis=1) - mid).max() < tol_px
    arc = [np.pi / 2 * r for r in radii]  # quarter circles
    assert sorted(r.length_px for r in rm.rows) == pytest.approx(arc, abs=4.0)


def test_lanes_follow_the_route():
    mask, a, b = straight_field(angle_deg=30)
    wps = abba(a, b)
    rm = row_map(mask, wps)
    assert [ln.order for ln in rm.lanes] == list(range(7))
    assert [ln.lane_id for ln in rm.lanes] == list(range(7))
    assert [ln.direction for ln in rm.lanes] == ["AB", "BA"] * 3 + ["AB"]
    for k, lane in enumerate(rm.lanes):  # each drawn from where it is entered to where it is left
        assert np.linalg.norm(lane.xy[0] - wps.xy[2 * k]) < 1.5
        assert np.linalg.norm(lane.xy[-1] - wps.xy[2 * k + 1]) < 1.5
    assert {ln.block for ln in rm.lanes} == {1} and {r.block for r in rm.rows} == {1}
    assert rm.block_area_px[1] > 0.8 * 150 * 7 * 12


def test_row_ids_run_across_the_field_and_rows_along_it():
    mask, _, _ = straight_field(angle_deg=0)
    rm = row_map(mask, abba(np.zeros((0, 2)), np.zeros((0, 2))))
    assert [r.row_id for r in rm.rows] == list(range(1, 9))
    ys = [r.xy[:, 1].mean() for r in rm.rows]
    assert ys == sorted(ys)
    assert all(r.xy[-1, 0] > r.xy[0, 0] for r in rm.rows)  # along +x, the field's direction
    assert rm.lanes == []


def test_holes_in_a_row_are_counted_as_gaps_not_rows():
    mask, a, b = straight_field(angle_deg=0)
    holed = mask.copy()
    holed[:, 100:104] = False  # 4 px: missing plants, shorter than the 0.8 spacing closing
    holed[:, 150:152] = False
    rm = row_map(holed, abba(a, b))
    assert len(rm.rows) == 8
    assert [r.gaps for r in rm.rows] == [2] * 8
    whole = row_map(mask, abba(a, b))
    assert [r.length_px for r in rm.rows] == pytest.approx([r.length_px for r in whole.rows], abs=1.0)


def test_specks_are_not_rows_and_an_empty_mask_has_none():
    mask, a, b = straight_field(angle_deg=0)
    speckled = mask.copy()
    speckled[5:8, 5:8] = True
    assert len(row_map(speckled, abba(a, b)).rows) == 8
    empty = row_map(np.zeros((50, 50), bool), abba(a[:0], b[:0]))
    assert empty.rows == [] and empty.lanes == []


@pytest.mark.parametrize("angle", [0.0, 30.0])
def test_a_longer_gap_joins_the_pieces_of_one_row(angle):
    mask, a, b = straight_field(angle_deg=angle, spacing=12.0)
    t = np.radians(angle)
    u = np.array([np.cos(t), np.sin(t)])
    rr, cc = np.nonzero(mask)
    along = (np.stack([cc + 0.5, rr + 0.5], axis=1) - 120.0) @ u
    holed = mask.copy()
    holed[rr[np.abs(along - 20) < 7], cc[np.abs(along - 20) < 7]] = False  # 14 px: more than the closing
    rm = row_map(holed, abba(a, b))
    assert len(rm.rows) == 8 and [r.gaps for r in rm.rows] == [1] * 8
    assert all(r.length_px == pytest.approx(153.0, abs=4.0) for r in rm.rows)
    beyond = holed.copy()
    beyond[rr[np.abs(along + 40) < 12], cc[np.abs(along + 40) < 12]] = False  # 24 px: a headland, not a gap
    assert len(row_map(beyond, abba(a, b)).rows) == 16  # each row in two, the gap still bridged


def test_a_thin_row_beside_thick_ones_keeps_its_centre_line():
    """Each row's slices are judged against its own (a 1 px line among 4 px rows once had
    none left, and crashed the noisy JPEG mask of tests/test_reliability_memory.py)."""
    mask, a, b = straight_field(angle_deg=0, thickness=4, size=260)
    mask[230, 40:200] = True  # a thin row, apart from the others
    rm = row_map(mask, abba(a, b))
    thin = [r for r in rm.rows if abs(r.xy[:, 1].mean() - 230.5) < 1]
    assert len(thin) == 1 and len(thin[0].xy) >= 2
    assert thin[0].length_px == pytest.approx(160, abs=3)


@pytest.mark.parametrize("angle", [0.0, 30.0])
def test_lanes_beside_a_row_with_missing_plants_keep_their_own_corridor(angle):
    """A gap in every other row, longer than the rows' closing (0.8 spacings) but shorter than
    the maximum gap the planner bridges (1.5 spacings), joins the corridors on its two sides:
    each lane still lies mid-way between its own rows (it lay in its neighbour's, or on a
    row, before the corridors were taken from the mask with its gaps bridged)."""
    mask, a, b = straight_field(angle_deg=angle, spacing=12.0)
    t = np.radians(angle)
    u, n, centre = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)]), np.array([120.0, 120.0])
    offsets = drawn_rows(mask, lambda p: (p - centre) @ n)
    rr, cc = np.nonzero(mask)
    pts = np.stack([cc + 0.5, rr + 0.5], axis=1) - centre
    row = np.argmin(np.abs((pts @ n)[:, None] - offsets[None]), axis=1)
    hole = (np.abs(pts @ u - 20) < 7) & (row % 2 == 1)  # 14 px of every other row
    holed = mask.copy()
    holed[rr[hole], cc[hole]] = False
    rm = row_map(holed, abba(a, b))
    assert len(rm.lanes) == 7 and [r.gaps for r in rm.rows] == [0, 1] * 4
    tol_px = TOL_M / (SPACING_M / 12.0)
    for lane in rm.lanes:
        mid = 0.5 * (offsets[lane.lane_id] + offsets[lane.lane_id + 1])
        assert np.abs((lane.xy[1:-1] - centre) @ n - mid).max() < tol_px, lane.lane_id



def test_a_lane_entered_beside_a_row_that_starts_late_keeps_its_own_corridor():
    """A row that starts two spacings after its neighbours: the corridors on its two sides
    join before its tip, and a lane entered there (its end as far out as its other row's)
    follows its own rows where they stand, not its neighbour's (it did when the first
    corridor met from its entry was taken whole)."""
    mask, a, b = straight_field(angle_deg=0.0, spacing=12.0)
    offsets = drawn_rows(mask, lambda p: p[:, 1])
    late = mask.copy()
    ys, xs = np.arange(late.shape[0]) + 0.5, np.arange(late.shape[1]) + 0.5
    late[np.ix_(np.abs(ys - offsets[3]) < 2, xs < 69)] = False  # the row starts 24 px after the others (x = 45)
    rm = row_map(late, abba(a, b))
    assert len(rm.rows) == 8 and len(rm.lanes) == 7
    tol_px = TOL_M / (SPACING_M / 12.0)
    for lane in rm.lanes:
        mid = 0.5 * (offsets[lane.lane_id] + offsets[lane.lane_id + 1])
        beside = lane.xy[1:-1][lane.xy[1:-1, 0] > 69 + 12]  # where both its rows stand
        assert len(beside) and np.abs(beside[:, 1] - mid).max() < tol_px, lane.lane_id
        assert np.abs(lane.xy[:, 1] - mid).max() < tol_px, lane.lane_id  # and it runs on to its ends there


def test_a_lane_left_out_is_drawn_along_its_corridor():
    """The left_out layer's line of a curved lane follows the lane between its rows (a straight
    line between its ends would cut across them), as the planned lanes' lines do."""
    mask, a, b = curved_field()
    centre = np.array([270.0, 270.0])
    radii = drawn_rows(mask, lambda p: np.linalg.norm(p - centre, axis=1))
    k = 3  # this lane is left out: the plan drives the others
    keep = [i for i in range(len(a)) if i != k]
    rm = row_map(mask, abba(a[keep], b[keep]), left_out=[np.stack([a[k], b[k]])])
    (line,) = rm.left_out_lines
    assert line is not None and len(line) > 4
    mid = 0.5 * (radii[k] + radii[k + 1])
    assert np.abs(np.linalg.norm(line[1:-1] - centre, axis=1) - mid).max() < 0.25 * (radii[k + 1] - radii[k])
    straight = np.linspace(a[k], b[k], 50)
    assert np.abs(np.linalg.norm(straight - centre, axis=1) - mid).max() > 0.5 * (radii[k + 1] - radii[k])


def test_a_lane_left_out_follows_its_corridor_without_the_row_map_too():
    """With no row map (a GeoJSON or Shapefile plan, its preview and ``--left-out``), a lane
    left out is drawn along the corridor the ordering traced, from its first end to its
    second; straight between its ends only where no corridor passes them."""
    from deepway_gis.pipeline import corridor_between

    angle = np.linspace(0.0, np.pi / 2, 60)
    arc = np.stack([100 + 80 * np.cos(angle), 100 + 80 * np.sin(angle)], axis=1)  # a quarter circle
    a, b = arc[-1] + (0.0, 3.0), arc[0] + (3.0, 0.0)  # the ends, a little past the corridor's
    line = corridor_between(np.stack([a, b]), arc, reach=12.0)
    assert len(line) > 10 and (line[0] == a).all() and (line[-1] == b).all()
    assert np.abs(np.hypot(*(line[1:-1] - 100).T) - 80).max() < 1e-6  # on the arc, not across it
    assert corridor_between(np.stack([a, b]), None, 12.0).shape == (2, 2)
    far = np.stack([a + (0.0, 40.0), b])  # an end the corridor does not reach
    assert (corridor_between(far, arc, 12.0) == far).all()


def test_nearest_on_polyline_matches_geos(monkeypatch):
    """``rows.geometry.nearest_on_polyline`` (the row map's and the coverage score's nearest
    point on a polyline, in numpy) gives GEOS's projection: the same points and arc lengths,
    also past the ends, at a vertex, on a single-vertex line and in blocks."""
    import shapely

    from deepway_gis.rows import geometry
    from deepway_gis.rows.geometry import nearest_on_polyline

    rng = np.random.default_rng(3)
    poly = np.cumsum(rng.normal(size=(60, 2)), axis=0)
    pts = np.concatenate([rng.uniform(poly.min() - 5, poly.max() + 5, size=(500, 2)), poly[[0, 7, -1]]])
    line = shapely.LineString(poly)
    at = shapely.line_locate_point(line, shapely.points(pts))
    xy = shapely.get_coordinates(shapely.line_interpolate_point(line, at))
    for chunk in (geometry.NEAREST_CHUNK, 100):
        monkeypatch.setattr(geometry, "NEAREST_CHUNK", chunk)
        got_xy, got_at = nearest_on_polyline(pts, poly)
        np.testing.assert_allclose(got_xy, xy, atol=1e-9)
        np.testing.assert_allclose(got_at, at, atol=1e-9)
    one_xy, one_at = nearest_on_polyline(pts[:3], poly[:1])
    assert (one_xy == poly[0]).all() and (one_at == 0).all()


def test_nearest_on_polylines_matches_one_line_at_a_time(monkeypatch):
    """``rows.geometry.nearest_on_polylines`` (each point against its own row's line, all in
    one pass) gives exactly ``nearest_on_polyline`` of each point and its line, in any chunking,
    with one-vertex lines and lines no point uses."""
    from deepway_gis.rows import geometry
    from deepway_gis.rows.geometry import nearest_on_polyline, nearest_on_polylines

    rng = np.random.default_rng(5)
    polys = [np.cumsum(rng.normal(size=(int(rng.integers(1, 40)), 2)), axis=0) for _ in range(30)]
    polys.append(np.array([[1.0, 1.0], [1.0, 1.0], [2.0, 3.0]]))  # a repeated vertex
    pts = rng.uniform(-20, 20, size=(800, 2))
    owner = rng.integers(0, len(polys) - 5, size=len(pts))  # the last five unused
    owner[:3] = len(polys) - 6
    want = np.array([nearest_on_polyline(p[None], polys[o])[0][0] for p, o in zip(pts, owner)])
    for chunk in (geometry.NEAREST_CHUNK, 64, 1):
        monkeypatch.setattr(geometry, "NEAREST_CHUNK", chunk)
        assert np.array_equal(nearest_on_polylines(pts, owner, polys), want)
    assert nearest_on_polylines(np.zeros((0, 2)), np.zeros(0, int), polys).shape == (0, 2)


@pytest.mark.parametrize("width, phase", [(400, 0), (400, 1), (401, 0), (401, 1)])
def test_rows_one_px_wide_make_one_block_at_any_phase(width, phase):
    """``geometry.field_region`` works at half resolution: an area average rounded to 0/1
    lost rows 1 px wide where the image's odd size or the rows' phase left them a quarter of
    a pixel or less, and each row became a block of its own (``deepway info``: 20 blocks of
    0.00 ha; a QA review). Any row pixel now keeps its half-resolution pixel."""
    import cv2

    from deepway_gis.rows.geometry import field_region
    from deepway_gis.rows.rowmap import map_rows

    mask = np.zeros((400, width), bool)
    for i in range(20):
        mask[100:300, phase + 10 + 12 * i] = True
    region = field_region(mask, 12.0)
    assert cv2.connectedComponents(region.astype(np.uint8))[0] - 1 == 1
    assert region[110:290, phase + 10 : phase + 10 + 12 * 19].all()  # the lanes filled
    _, _, _, rows, _, blocks, _ = map_rows(mask)
    assert len(rows) == 20 and {r.block for r in rows} == {1}


def test_specks_of_a_noisy_mask_are_no_rows():
    """2 % salt noise between 40 rows: the rows' closing along their direction strung the
    specks into rows (377 rows; deepway info 556, and 48 blocks of a few m2; a QA review).
    Parts of fewer than max(4, 0.25 spacings) px are specks (``rowmap.without_specks``)."""
    from deepway_gis.rows.rowmap import map_rows, without_specks

    rng = np.random.default_rng(0)
    mask = np.zeros((500, 500), bool)
    for i in range(20):
        mask[50:450, 50 + 20 * i : 53 + 20 * i] = True
    noisy = mask | (rng.random(mask.shape) < 0.02)
    _, _, _, rows, _, _, _ = map_rows(noisy, spacing_px=20.0)
    assert 20 <= len(rows) <= 22
    assert without_specks(mask, 20.0) is mask  # nothing to remove: the mask itself
