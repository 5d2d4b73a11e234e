"""Stage ``order`` on hand-made fields: angle, refinement, groups, lanes, A-B-B-A."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rowfields import curved_field, straight_field

from deepway_gis.config import DEFAULT
from deepway_gis.rows.direction import as_segments, hough_segments, row_angle
from deepway_gis.rows.spacing import estimate_row_spacing
from deepway_gis.order.lanes import order_field, order_waypoints
from deepway_gis.types import GROUP_A, GROUP_B, Detections


def _det(*parts: np.ndarray) -> Detections:
    xy = np.concatenate(parts)
    return Detections(xy, np.full(len(xy), 0.95))


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + np.pi / 2) % np.pi - np.pi / 2)


def assert_abba(wps, n_lanes: int) -> None:
    """Two waypoints per lane, lanes 0..n-1 in order, groups A-B-B-A (or B-A-A-B)."""
    assert len(wps) == 2 * n_lanes
    assert wps.lane.tolist() == [k // 2 for k in range(2 * n_lanes)]
    g = wps.group
    assert np.all(g[0::2] != g[1::2])  # each lane goes from one side to the other
    assert np.all(g[1:-1:2] == g[2::2])  # each turn stays on one side


def assert_lanes_match(wps, a: np.ndarray, b: np.ndarray, tol: float) -> None:
    """Each driven lane joins the two ends of one true lane, and lanes are adjacent in turn."""
    ends = np.stack([a, b], axis=1)  # (L, 2, 2)
    true_lane = []
    for k in range(0, len(wps), 2):
        p, q = wps.xy[k], wps.xy[k + 1]
        d = np.minimum(
            np.linalg.norm(ends[:, 0] - p, axis=1) + np.linalg.norm(ends[:, 1] - q, axis=1),
            np.linalg.norm(ends[:, 1] - p, axis=1) + np.linalg.norm(ends[:, 0] - q, axis=1),
        )
        assert d.min() < 2 * tol
        true_lane.append(int(np.argmin(d)))
    assert sorted(true_lane) == list(range(len(a)))  # each lane exactly once
    assert np.all(np.abs(np.diff(true_lane)) == 1)  # neighbour after neighbour


@pytest.mark.parametrize(
    "lines",
    [None, np.zeros((0, 4), np.int32), np.arange(12).reshape(3, 1, 4), np.arange(12).reshape(3, 4), np.arange(12).reshape(1, 3, 4)],
)
def test_as_segments_accepts_opencv_4_and_5_shapes(lines):
    seg = as_segments(lines)
    assert seg.shape == (0 if lines is None else np.asarray(lines).size // 4, 4)
    if lines is not None and np.asarray(lines).size:
        assert seg[1].tolist() == [4, 5, 6, 7]


def test_hough_segments_with_the_installed_opencv():
    mask, _, _ = straight_field(angle_deg=20)
    seg = hough_segments(mask)
    assert seg.ndim == 2 and seg.shape[1] == 4 and len(seg) > 0
    assert hough_segments(np.zeros((50, 50), bool)).shape == (0, 4)


@pytest.mark.parametrize("angle", [0.0, 30.0, 90.0, 135.0, 172.0])
def test_row_angle_straight(angle):
    mask, _, _ = straight_field(angle_deg=angle)
    assert _angle_diff(row_angle(mask), np.radians(angle)) < np.radians(1.5)


def test_row_angle_falls_back_to_the_structure_tensor():
    mask, _, _ = straight_field(angle_deg=63)
    no_hough = DEFAULT.with_(hough_threshold=10**6)
    assert _angle_diff(row_angle(mask, no_hough), np.radians(63)) < np.radians(2)
    assert row_angle(np.zeros((40, 40), bool)) is None


def test_row_spacing():
    mask, _, _ = straight_field(spacing=14.0, angle_deg=25)
    assert estimate_row_spacing(mask).spacing_px == pytest.approx(14.0, abs=1.0)


FIELDS = {
    "straight": lambda: straight_field(angle_deg=0),
    "rotated 37": lambda: straight_field(angle_deg=37),
    "rotated 90": lambda: straight_field(angle_deg=90),
    "rotated 148": lambda: straight_field(angle_deg=148),
    "short rows": lambda: straight_field(n_rows=9, lengths=[150, 150, 150, 70, 70, 150, 150, 110, 110], angle_deg=5),
    "curved": curved_field,
}


@pytest.mark.parametrize("name", FIELDS)
def test_complete_fields_are_ordered(name):
    mask, a, b = FIELDS[name]()
    rng = np.random.default_rng(1)
    det = _det(a, b)
    det = Detections(det.xy[rng.permutation(len(det))], det.conf)  # input order is irrelevant
    wps = order_waypoints(mask, det)
    assert wps.left_out == []
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=1.0)


def test_groups_are_the_two_sides():
    mask, a, b = straight_field(angle_deg=10)
    wps = order_waypoints(mask, _det(a, b))
    side_a = wps.xy[wps.group == GROUP_A]
    side_b = wps.xy[wps.group == GROUP_B]
    assert len(side_a) == len(side_b) == len(a)
    # every point of one group is at one end: all of a's or all of b's
    da = np.linalg.norm(side_a[:, None] - a[None], axis=2).min(axis=1)
    db = np.linalg.norm(side_a[:, None] - b[None], axis=2).min(axis=1)
    assert np.all(da < 1) or np.all(db < 1)


def test_missing_waypoint_is_inserted():
    mask, a, b = straight_field(angle_deg=15)
    wps = order_waypoints(mask, _det(np.delete(a, 3, axis=0), b))
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=4.0)
    assert np.sum(wps.conf == 0) == 1  # the inserted one


def test_missing_waypoint_at_the_field_edge_comes_from_the_lane():
    mask, a, b = straight_field(angle_deg=15)
    wps = order_waypoints(mask, _det(a[:-1], b))  # no A on the last lane: no neighbour beyond it
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=6.0)


def test_duplicate_is_removed():
    mask, a, b = straight_field(angle_deg=-20)
    u = np.array([np.cos(np.radians(-20)), np.sin(np.radians(-20))])
    dup = a[2:3] - 5 * u  # the same lane end detected twice, deeper in the headland
    xy = np.concatenate([a, b, dup])
    conf = np.concatenate([np.full(len(a) + len(b), 0.95), [0.91]])
    wps = order_waypoints(mask, Detections(xy, conf))
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=1.0)


def test_curved_rows_with_a_missing_end():
    mask, a, b = curved_field()
    wps = order_waypoints(mask, _det(a, np.delete(b, 0, axis=0)))
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=8.0)


def test_too_few_or_no_rows_is_reported_not_raised():
    mask, a, b = straight_field()
    wps = order_waypoints(mask, _det(a[:1]))
    assert len(wps) == 0 and wps.left_out
    wps = order_waypoints(np.zeros_like(mask), _det(a, b))
    assert len(wps) == 0 and "no rows" in wps.left_out[0]
    assert len(order_waypoints(mask, Detections.empty())) == 0


def test_one_side_only_is_completed_from_the_lanes():
    mask, a, b = straight_field(angle_deg=30)
    wps = order_waypoints(mask, _det(a))
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=6.0)


def test_two_blocks_are_both_ordered():
    left, a1, b1 = straight_field(n_rows=5, length=80, size=240)
    mask = np.zeros((240, 480), bool)
    mask[:, :240] = left
    mask[:, 240:] = left
    a2, b2 = a1 + (240, 0), b1 + (240, 0)
    wps, lanes = order_field(mask, _det(a1, b1, a2, b2))
    assert len(wps) == 2 * (len(a1) + len(a2))
    assert len(lanes.lane_label) == len(a1) + len(a2)
    first = wps.lane < len(a1)
    assert np.all(wps.xy[first, 0] < 240) or np.all(wps.xy[first, 0] > 240)  # one block, then the other


def test_holes_in_rows_do_not_join_lanes():
    mask, a, b = straight_field(angle_deg=0)
    mask = mask.copy()
    mask[:, 100:104] = False  # a gap across every row
    wps = order_waypoints(mask, _det(a, b))
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=1.0)


def test_thin_rows_drawn_diagonally():
    mask, a, b = straight_field(angle_deg=45, thickness=1, spacing=10)
    assert cv2.countNonZero(mask.astype(np.uint8)) > 0
    wps = order_waypoints(mask, _det(a, b))
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=1.0)


def test_lane_joined_to_its_neighbour_through_a_long_gap():
    mask, a, b = straight_field(angle_deg=0, spacing=14.0)
    mask = mask.copy()
    rows_y = np.unique(np.nonzero(mask)[0])
    row6 = rows_y[(rows_y > 150) & (rows_y < 160)]  # the row between the last two lanes
    mask[row6.min() : row6.max() + 1, 100:130] = False  # too long to close: two lanes, one corridor
    wps = order_waypoints(mask, _det(a[:-1], b))  # and the last lane's A is missing
    assert_abba(wps, len(a))
    assert_lanes_match(wps, a, b, tol=6.0)


def test_unpaired_waypoint_replaces_the_lane_end_the_planner_placed():
    from types import SimpleNamespace

    from deepway_gis.order.lanes import Lane, _take_inferred_ends

    fld = SimpleNamespace(spacing=10.0)
    xy = np.array([[0.0, 100.0], [3.0, 4.0], [50.0, 50.0]])
    conf = np.array([0.9, 0.8, 0.7])
    group = np.array([GROUP_B, GROUP_A, GROUP_A])
    inferred = Lane(np.array([0.0, 0.0]), xy[0], 0.0, 0.9, 1, -1, 0)  # A end placed by the planner
    lanes, notes = _take_inferred_ends(fld, xy, conf, group, [inferred], [1, 2])
    assert lanes[0].ia == 1 and np.array_equal(lanes[0].a, xy[1]) and lanes[0].conf_a == 0.8
    assert lanes[0].ib == 0
    assert len(notes) == 1 and "[net 50.0 50.0] (A)" in notes[0]  # too far from any placed end (net px, placed by the pipeline)


def test_spurious_detection_is_ignored_not_a_lane_left_out():
    mask, a, b = straight_field(angle_deg=10)
    far = np.array([[5.0, 5.0]])  # a detection in the image corner, off every lane
    wps = order_waypoints(mask, _det(a, b, far))
    assert_abba(wps, len(a))
    assert wps.left_out == []
    assert len(wps.ignored) == 1 and "[net 5.0 5.0]" in wps.ignored[0]
