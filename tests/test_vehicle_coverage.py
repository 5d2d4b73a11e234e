"""Coverage paths a car of given clearance and turning radius can drive, checked by driving
them with a kinematic car (tests/kinematic.py) (issue 17)."""

import numpy as np
import pytest

from deepway_gis.order.lanes import order_field
from deepway_gis.types import Detections
from deepway_gis.vehicle import coverage, simplify, turns
from kinematic import pieces, drive, lane_passes, row_edge_distance
from rowfields import curved_field, straight_field

TOL = 0.2  # px: the mission's simplification tolerance


def _plan(mask, a, b, clearance, radius, reverse=False, valid=None):
    wps, lanes = order_field(mask, Detections(np.vstack([a, b]), np.ones(2 * len(a))))
    free = turns.drivable(mask, clearance, valid)
    free_c = turns.drivable(mask, clearance + TOL, valid)
    vp = coverage.plan_vehicle_path(free, wps, lanes.spacing, radius, reverse, lanes, free_curved=free_c)
    idx = simplify.simplify_indices(vp.xy, TOL, vp.keep)
    return vp, idx


def _menger(m):
    """Curvature (N - 2,) of the circle through each three consecutive vertices."""
    p, q, r = m[:-2], m[1:-1], m[2:]
    cross = np.abs((q - p)[:, 0] * (r - p)[:, 1] - (q - p)[:, 1] * (r - p)[:, 0])
    sides = np.hypot(*(q - p).T) * np.hypot(*(r - q).T) * np.hypot(*(r - p).T)
    return 2 * cross / np.maximum(sides, 1e-12)


def _check_drive(mask, vp, idx, lines, clearance, radius, spacing=12.0):
    """Drive the mission (the path's vertices ``idx``) with the kinematic car and check it."""
    mission = vp.xy[idx]
    for piece, _ in pieces(mission, vp.reverse[idx]):  # between cusps
        assert (_menger(piece) <= (1 + 1e-6) / radius).all()  # the path never turns tighter than R
    car = drive(mission, radius, vp.reverse[idx])
    assert car.max_tracking_error < 0.1 * spacing  # the car keeps to the mission's legs
    assert row_edge_distance(car.xy, mask).min() >= clearance
    assert (lane_passes(car.xy, lines, spacing) == 1).all()  # every lane driven end to end, once
    return car


def _straight_lines(a, b):
    return [np.array([a[k] + [8, 0], b[k] - [8, 0]]) for k in range(len(a))]


def test_straight_field_lanes_are_two_items_and_turns_respect_r():
    mask, a, b = straight_field()
    vp, idx = _plan(mask, a, b, clearance=2.0, radius=4.0)
    assert vp.lanes_planned == vp.lanes_total == 7 and not vp.left_out
    for _, i, j in vp.lanes:  # a straight lane: its two ends, nothing between
        assert np.count_nonzero((idx >= i) & (idx <= j)) == 2
    assert len(idx) <= 7 * 2 + 6 * 8
    _check_drive(mask, vp, idx, _straight_lines(a, b), 2.0, 4.0)


def test_two_r_above_the_spacing_is_planned_complete():
    mask, a, b = straight_field()
    vp, idx = _plan(mask, a, b, clearance=2.0, radius=8.0)  # 2R = 16 px > spacing 12 px
    assert vp.lanes_planned == 7 and not vp.left_out
    _check_drive(mask, vp, idx, _straight_lines(a, b), 2.0, 8.0)


def test_tight_headland_gives_a_skip_row_order():
    mask, a, b = straight_field()
    valid = np.zeros(mask.shape, bool)
    x0, x1 = int(a[:, 0].min()) - 10, int(b[:, 0].max()) + 10  # 12 px past each row end
    valid[:, x0:x1] = True
    vp, idx = _plan(mask, a, b, clearance=2.0, radius=8.0, valid=valid)
    order = vp.lanes[:, 0]
    assert vp.lanes_planned == 7 and not vp.left_out
    assert (np.abs(np.diff(order)) >= 2).any()  # not the plain serpentine: rows were skipped
    car = _check_drive(mask, vp, idx, _straight_lines(a, b), 2.0, 8.0)
    cells = np.floor(car.xy).astype(int)
    assert valid[cells[:, 1], cells[:, 0]].all()  # never off the mapped area


def test_reverse_allows_three_point_turns_where_no_forward_turn_fits():
    mask, a, b = straight_field()
    valid = np.zeros(mask.shape, bool)
    x0, x1 = int(a[:, 0].min()) - 6, int(b[:, 0].max()) + 6  # 8 px past each row end
    valid[:, x0:x1] = True
    forward, _ = _plan(mask, a, b, clearance=2.0, radius=8.0, valid=valid)
    assert forward.lanes_planned < 7 and forward.left_out
    vp, idx = _plan(mask, a, b, clearance=2.0, radius=8.0, reverse=True, valid=valid)
    assert vp.lanes_planned == 7 and not vp.left_out
    assert vp.reverse.any()
    assert np.isin(np.flatnonzero(vp.reverse[1:] != vp.reverse[:-1]), idx).all()  # cusps stay
    _check_drive(mask, vp, idx, _straight_lines(a, b), 2.0, 8.0)


def test_curved_field():
    mask, a, b = curved_field()
    vp, idx = _plan(mask, a, b, clearance=2.0, radius=4.0)
    assert vp.lanes_planned == 7 and not vp.left_out
    centre = np.array([270.0, 270.0])
    t = np.linspace(np.pi, 1.5 * np.pi, 60)
    lines = [centre + (110 + 12 * (k + 0.5)) * np.column_stack([np.cos(t), np.sin(t)]) for k in range(7)]
    _check_drive(mask, vp, idx, lines, 2.0, 4.0)


@pytest.mark.parametrize("radius", [0.0, 4.0])
def test_a_curved_lane_narrow_at_the_clearance_gets_a_centre_line(radius):
    """The curved field at a clearance of 3.25 px: every lane's drivable band is a px or two
    wide, connected from end to end. No straight line fits, the Gaussian-smoothed search
    path leaves the band (it kept 1 of 7 lanes); the middle of the band's cross-sections
    along the search path (``_medial_along``) keeps the clearance, with few vertices."""
    mask, a, b = curved_field()
    vp, idx = _plan(mask, a, b, clearance=3.25, radius=radius)
    assert vp.lanes_planned == 7 and not vp.left_out
    for _, i, j in vp.lanes:  # a quarter arc of 180-300 px: a vertex every 10 px or more
        assert np.count_nonzero((idx >= i) & (idx <= j)) <= 24
    centre = np.array([270.0, 270.0])
    t = np.linspace(np.pi, 1.5 * np.pi, 60)
    lines = [centre + (110 + 12 * (k + 0.5)) * np.column_stack([np.cos(t), np.sin(t)]) for k in range(7)]
    if radius > 0:
        _check_drive(mask, vp, idx, lines, 3.25, radius)
    else:  # every mission vertex and the legs between them keep the clearance
        legs = np.vstack([np.linspace(p, q, 200) for p, q in zip(vp.xy[idx][:-1], vp.xy[idx][1:])])
        assert row_edge_distance(legs, mask).min() >= 3.25
        assert (lane_passes(legs, lines, 12.0) == 1).all()


def test_clearance_too_large_leaves_the_lanes_out():
    mask, a, b = straight_field()
    vp, _ = _plan(mask, a, b, clearance=5.5, radius=4.0)  # rows 12 px apart, 2 px thick
    assert vp.lanes_planned == 0 and len(vp.xy) == 0
    assert sum("keeps the clearance" in n for n in vp.left_out) == 7
    assert sorted(lane for lane, _, _ in vp.missed) == list(range(7))  # the left_out layer's lanes
    for lane, xy, reason in vp.missed:
        assert reason == "no centre line keeps the clearance" and xy.shape == (2, 2)
        np.testing.assert_allclose(sorted(map(tuple, xy)), sorted([tuple(a[lane]), tuple(b[lane])]), atol=1e-9)


@pytest.mark.parametrize("radius", [0.0, 4.0])
def test_a_lane_closed_by_the_clearance_is_not_driven_through_its_neighbour(radius):
    """A lane pinched to 3 px (test_plan's field): open at a clearance of 1 px; at 2 px its
    only line runs along the neighbouring lane (a pivoting vehicle's search found it, and the
    lane counted as driven): left out."""
    from test_plan import _pinched_field

    mask, a, b = _pinched_field()
    vp, _ = _plan(mask, a, b, clearance=1.0, radius=radius)
    assert vp.lanes_planned == len(a) and vp.left_out == []
    vp, _ = _plan(mask, a, b, clearance=2.0, radius=radius)
    assert vp.lanes_planned == len(a) - 1
    assert [lane for lane, _, _ in vp.missed] == [3] and vp.left_out == ["lane 3: no centre line keeps the clearance"]


@pytest.mark.parametrize("radius", [0.0, 4.0])
def test_every_vertex_keeps_the_clearance(radius):
    mask, a, b = straight_field(angle_deg=17.0)
    vp, idx = _plan(mask, a, b, clearance=2.5, radius=radius)
    assert vp.lanes_planned == 7
    dense = np.vstack([np.linspace(p, q, 50) for p, q in zip(vp.xy[idx][:-1], vp.xy[idx][1:])])
    assert row_edge_distance(dense, mask).min() >= 2.5 - 1e-9


def test_headland_band_off_the_raster():
    """Rows that run to 6 px of the raster's edges: no turn fits on the raster; --headland
    (2 m at 0.1 m/px) makes the ground within 20 px of the rows drivable, off the raster too."""
    from deepway_gis.config import DEFAULT
    from deepway_gis.errors import InputError
    from deepway_gis.robot import Robot
    from deepway_gis.types import Detections

    mask, a, b = straight_field(length=228, size=240)
    det = Detections(np.vstack([a, b]), np.ones(2 * len(a)))
    config = DEFAULT.with_(robot=Robot(width_m=0.4, turning_radius_m=0.4))
    without = coverage.plan_field_path(mask, det, config, 0.1, spacing_px=12.0)
    assert without.lanes_planned <= 1 and "no turn at the turning radius" in " ".join(without.left_out)
    vp = coverage.plan_field_path(mask, det, config.with_(headland_m=2.0), 0.1, spacing_px=12.0)
    assert vp.lanes_planned == vp.lanes_total == 7 and not vp.left_out
    idx = simplify.simplify_indices(vp.xy, TOL, vp.keep)
    car = _check_drive(mask, vp, idx, _straight_lines(a, b), 2.0, 4.0)
    assert (car.xy[:, 0] < 0).any() and (car.xy[:, 0] > mask.shape[1]).any()  # turned off the raster
    assert row_edge_distance(car.xy, mask).max() <= 20 + 2  # within the band (and the car's error)
    with pytest.raises(InputError, match="--headland 100 m adds more ground"):
        coverage.plan_field_path(mask, det, config.with_(headland_m=100.0), 0.01, spacing_px=12.0)


def test_a_lane_thinner_than_its_cross_sections_is_found_on_its_sub_cells():
    """``_fine_lane``: drivable sub-cells one wide, a 4-connected staircase across the px grid
    (what is left of a lane pinched by ragged rows at the clearance): an A* path on them,
    in chords drivable all along; cut once, no line."""
    f, n = 4, 40
    fine = np.zeros((n * f, n * f), bool)
    y = 20 * f
    for x in range(5 * f, 35 * f):  # a step up every 8 sub-cells, then along
        fine[y, x] = True
        if x % 8 == 7:
            fine[y - 1, x] = True
            y -= 1
    free = turns.DrivableArea(fine, f)
    planner = coverage.CoveragePlanner(free, 12.0, 0.0, False, 4.0, 1.2)
    p = np.array([5 * f + 0.5, 20 * f + 0.5]) / f
    q = np.array([35 * f - 0.5, y + 0.5]) / f
    line = planner._fine_lane(np.stack([p, q]))
    assert line is not None and np.allclose(line[0], p) and np.allclose(line[-1], q)
    # every chord as the planner checks it (samples 0.25 px apart)
    assert all(turns.collision_free(coverage._dense(line[i : i + 2]), free) for i in range(len(line) - 1))
    assert len(line) <= 40
    fine[:, 20 * f] = False
    assert planner._fine_lane(np.stack([p, q])) is None


def test_a_pivoting_vehicle_backs_out_of_a_lane_closed_at_its_far_end():
    """Lane 3 of the straight field closed by a bar across it before the rows' tips, its
    exit end before the bar; at a clearance of 4 px no px cell is drivable all over and the
    lanes' ends are 140 px apart through the lane: no pivot turn leaves the pocket (lane 3
    was left out). The vehicle drives lane 3 back to its entry and turns there."""
    import cv2

    mask, a, b = straight_field()
    m = mask.astype(np.uint8)
    cv2.line(m, (190, 114), (190, 126), 1, 2)  # across lane 3 (rows 3, 4 at y 113-115, 125-127)
    mask = m > 0
    b = b.copy()
    b[3, 0] = 183.0  # its end detected before the bar
    vp, idx = _plan(mask, a, b, clearance=4.0, radius=0.0)
    assert vp.lanes_planned == 7 and not vp.left_out
    assert vp.lanes[:, 0].tolist() == list(range(7))
    (_, i3, j3), (_, i4, _) = vp.lanes[3], vp.lanes[4]
    back = vp.xy[j3:i4 + 1]  # from lane 3's exit to lane 4's entry: back through lane 3
    k = int(np.argmin(back[:, 0]))  # back at lane 3's entry, inside lane 3 all the way
    assert back[k, 0] < vp.xy[i3, 0] + 1 and np.abs(back[: k + 1, 1] - 120).max() < 5
    mission = vp.xy[idx]
    legs = np.vstack([np.linspace(p, q, 100) for p, q in zip(mission[:-1], mission[1:])])
    assert row_edge_distance(legs, mask).min() >= 4.0


def test_a_straight_lane_narrower_than_the_subcells_allow_is_checked_exactly():
    """A lane whose free width exceeds 2 C by less than a drivable sub-cell holds no drivable
    sub-cell, yet its centre line keeps C: given the source rows (``plan.smooth.SourceRows``),
    the vehicle planner checks the straight lane exactly and drives it, still at C or more
    from every row pixel's edge (issue 17's guarantee); without them it leaves it out."""
    from deepway_gis.plan.smooth import net_rows

    mask, a, b = straight_field(n_rows=5, spacing=12.0, length=120.0, size=200)
    gaps = np.diff(np.flatnonzero(mask[:, 100])) - 1
    width = float(np.median(gaps[gaps > 0]))  # the free width of the lanes between rows, px
    clearance = width / 2 - 0.05  # 0.1 px to spare: less than a quarter-px sub-cell
    wps, lanes = order_field(mask, Detections(np.vstack([a, b]), np.ones(2 * len(a))))
    free = turns.drivable(mask, clearance)
    assert free.factor >= 2 and 1.0 / free.factor > width - 2 * clearance
    without = coverage.plan_vehicle_path(free, wps, lanes.spacing, 0.0, False, lanes)
    exact = coverage.plan_vehicle_path(free, wps, lanes.spacing, 0.0, False, lanes,
                                       clear=net_rows(mask), clearance=clearance)
    assert without.lanes_planned < without.lanes_total
    assert exact.lanes_planned == exact.lanes_total == len(a)
    pts = np.concatenate([p + np.linspace(0, 1, 200)[:, None] * (q - p) for p, q in zip(exact.xy[:-1], exact.xy[1:])])
    assert row_edge_distance(pts, mask).min() >= clearance - 1e-9


def test_the_exact_straight_check_keeps_clear_of_the_extra_pixels():
    """The exact check of a straight lane keeps its clearance from the ``extra`` pixels too
    (gaps bridged, nodata: obstacles on the net grid), as the grid planner's shortcuts do: a
    lane with a nodata spot in its middle is not driven through it."""
    from deepway_gis.plan.smooth import SourceRows

    mask, a, b = straight_field(n_rows=5, spacing=12.0, length=120.0, size=200)
    gaps = np.diff(np.flatnonzero(mask[:, 100])) - 1
    width = float(np.median(gaps[gaps > 0]))
    clearance = width / 2 - 0.05
    wps, lanes = order_field(mask, Detections(np.vstack([a, b]), np.ones(2 * len(a))))
    free = turns.drivable(mask, clearance)
    extra = np.zeros(mask.shape, bool)
    mid = 0.5 * (a[1] + b[1])  # the middle of the second lane
    extra[int(mid[1]), int(mid[0])] = True
    clear = SourceRows(mask, 1.0, extra)
    vp = coverage.plan_vehicle_path(free, wps, lanes.spacing, 0.0, False, lanes, clear=clear, clearance=clearance)
    assert vp.lanes_planned == len(a) - 1
    pts = np.concatenate([p + np.linspace(0, 1, 200)[:, None] * (q - p) for p, q in zip(vp.xy[:-1], vp.xy[1:])])
    assert row_edge_distance(pts, mask | extra).min() >= clearance - 1e-9


def test_curved_lanes_the_subcells_close_are_tried_again_exactly():
    """Curved lanes whose free width exceeds 2 C by less than the sub-cells' margin: the lane
    is tried again with the points the sub-cells refuse checked exactly against the source
    rows (``CoveragePlanner._exact_points``), and every lane is driven, C or more from every
    row pixel's edge all along the path (issue 17's guarantee)."""
    from deepway_gis.plan.smooth import net_rows

    mask, a, b = curved_field()
    clearance = 3.6  # px: the sub-cells drive 2 of the 7 lanes at it (measured)
    wps, lanes = order_field(mask, Detections(np.vstack([a, b]), np.ones(2 * len(a))))
    free = turns.drivable(mask, clearance)
    without = coverage.plan_vehicle_path(free, wps, lanes.spacing, 0.0, False, lanes)
    exact = coverage.plan_vehicle_path(free, wps, lanes.spacing, 0.0, False, lanes,
                                       clear=net_rows(mask), clearance=clearance)
    assert without.lanes_planned < exact.lanes_planned == exact.lanes_total == len(a)
    pts = np.concatenate([p + np.linspace(0, 1, 100)[:, None] * (q - p) for p, q in zip(exact.xy[:-1], exact.xy[1:])])
    assert row_edge_distance(pts, mask).min() >= clearance - 1e-9


def test_every_point_keeping_the_clearance_exactly_lies_in_the_maybe_sub_cells():
    """``CoveragePlanner.maybe`` (the sub-cells at the clearance less MAYBE_SLACK_SUBCELLS,
    mapped or not) holds every point that keeps C exactly from the source rows' squares and
    the bridged gaps: the exact checks skip the points outside it, so it must."""
    from deepway_gis.field.raster import mask_cover
    from deepway_gis.plan.smooth import SourceRows
    from deepway_gis.vehicle import turns
    from deepway_gis.vehicle.coverage import MAYBE_SLACK_SUBCELLS

    rng = np.random.default_rng(21)
    checked = 0
    for case in range(40):
        h, w = (int(v) for v in rng.integers(8, 24, 2))
        ratio = float(rng.choice([1.0, 2.0, 3.0, 2.7]))  # src px per net px
        src = rng.random((int(h * ratio), int(w * ratio))) < rng.choice([0.01, 0.05, 0.2])
        valid = rng.random(src.shape) > 0.05
        extra = rng.random((h, w)) < 0.02  # bridged gaps, on the net grid
        f = int(rng.choice([4, 5, 8]))
        rows_f, valid_f = mask_cover(src & valid, valid, (h * f, w * f), ratio / f)
        rows_f |= np.repeat(np.repeat(extra, f, axis=0), f, axis=1)
        clearance = float(rng.uniform(0.7, 3.0))  # net px
        low = clearance * f - MAYBE_SLACK_SUBCELLS
        if low <= 1:
            continue
        fine = turns.FineRows(rows_f, valid_f, f)
        _, maybe = turns.drivable_areas(np.zeros((h, w), bool), [clearance], None, f, fine, 0.0, [low / f])
        clear = SourceRows(src & valid, ratio, extra)
        pts = rng.uniform(0, [w, h], (4000, 2))
        keeps = clear.points_clear(pts, clearance)
        assert turns.drivable_flags(pts[keeps], maybe).all(), case
        checked += int(keeps.sum())
    assert checked > 10_000


def test_fits_radius_is_the_exact_fillet_rule():
    """A corner turning by d takes R tan(d / 2) of each leg; a leg holds what its two corners
    take (``coverage.fits_radius``, with RADIUS_SLACK)."""
    square = np.array([[0, 0], [10, 0], [10, 10]], float)  # one 90 deg corner: 4 px of each leg at R 4
    assert coverage.fits_radius(square, 4.0 / coverage.RADIUS_SLACK)
    assert coverage.fits_radius(square, 10.0) and not coverage.fits_radius(square, 11.0)
    zig = np.array([[0, 0], [1, 0.3], [2, 0], [3, 0.3], [4, 0]], float)  # 33 deg every px
    assert coverage.fits_radius(zig, 0.5) and not coverage.fits_radius(zig, 3.0)
    assert not coverage.fits_radius(np.array([[0, 0], [5, 0], [0, 0.01]], float), 0.1)  # a reversal
    assert coverage.fits_radius(np.array([[0, 0], [5, 0]], float), 100.0)


def test_a_zig_zag_lane_line_is_smoothed_to_the_radius_or_left_out():
    """The middle of a narrow lane's sub-cells, in the fewest chords, zig-zagged by 28-44 deg
    every 0.25-1.2 m, and a car of R = 3 m could not follow it (an independent audit): a
    lane line whose corners do not fit arcs of R is smoothed until they do, in the drivable
    area; where no smoothing stays in it the lane gets no line."""
    mask = np.zeros((60, 200), bool)
    mask[5, :] = mask[55, :] = True  # rows far away: the whole band between them is drivable
    free = turns.drivable(mask, 2.0)
    planner = coverage.CoveragePlanner(free, 12.0, 12.0, False, 4.0, 1.2)
    x = np.arange(20.0, 181.0, 4.0)
    zig = np.column_stack([x, 30.0 + 1.5 * (np.arange(len(x)) % 2)])
    assert not coverage.fits_radius(zig, 12.0)
    line = planner._within_radius(zig)
    assert line is not None and coverage.fits_radius(line, 12.0)
    assert np.abs(line[:, 1] - 30.75).max() < 1.0  # still along the lane
    tight = np.ones_like(mask)  # drivable only on the zig-zag itself
    for p, q in zip(zig[:-1], zig[1:]):
        for t in np.linspace(0, 1, 20):
            r, c = np.floor(p + t * (q - p))[::-1].astype(int)
            tight[r, c] = False
    planner = coverage.CoveragePlanner(turns.drivable(tight, 0.0), 12.0, 12.0, False, 4.0, 1.2)
    assert planner._within_radius(zig) is None


def test_a_turning_radius_far_under_the_spacing_plans_as_pivot_turns_do(monkeypatch):
    """A vehicle drives out of a lane before turning by multiples of R, at least an eighth of
    the row spacing: with 8 R of a radius far under the spacing it never left the lane, and
    every lane but the first was "no turn at the turning radius reaches it" (an orchard of
    rows 8 m apart at R = 0.1 m planned 1 of 9 lanes; R = 0 and R = 0.3 m plan all 9)."""
    mask, a, b = straight_field(n_rows=6, spacing=12.0, thickness=4)
    wps, lanes = order_field(mask, Detections(np.vstack([a, b]), np.ones(2 * len(a))))
    clearance = 2.0
    free = turns.drivable(mask, clearance)
    path = coverage.plan_vehicle_path(free, wps, lanes.spacing, 0.15, False, lanes)
    assert path.lanes_planned == path.lanes_total == len(a)
    pts = np.concatenate([p + np.linspace(0, 1, 50)[:, None] * (q - p) for p, q in zip(path.xy[:-1], path.xy[1:])])
    assert row_edge_distance(pts, mask).min() >= clearance - 0.05  # the drivable sub-cells' margin
    monkeypatch.setattr(coverage, "EXTEND_MIN_SPACINGS", 0.0)  # extensions in R only: the lanes are left out
    assert coverage.plan_vehicle_path(free, wps, lanes.spacing, 0.15, False, lanes).lanes_planned < len(a)
