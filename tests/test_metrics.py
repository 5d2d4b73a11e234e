"""AP and coverage score on small hand-made cases whose answers are worked out here."""

from __future__ import annotations

import numpy as np
import pytest

from deepway_gis.detect.decode import suppress
from deepway_gis.learn.metrics import RADII_PX, THRESHOLDS, average_precision, coverage_score, match_points, rows_between_lanes, voc_ap
from deepway_gis.rows.geometry import count_crossings
from deepway_gis.types import GROUP_A, GROUP_B, Detections

GT = np.array([[10.5, 10.5], [40.5, 10.5], [10.5, 60.5], [40.5, 60.5]])


def test_match_points_greedy_by_distance():
    gt = np.array([[0.0, 0.0], [3.0, 0.0]])
    pred = np.array([[2.0, 0.0]])  # 2 px from gt 0, 1 px from gt 1: the closer pair wins
    assert match_points(pred, gt, 2.5) == (1, 0, 1)
    # at r_c = 1 the only pair closer than 1 px is none (1.0 is not < 1.0): a miss
    assert match_points(pred, gt, 1.0) == (0, 1, 2)
    # one prediction matches at most one gt, and one gt at most one prediction
    assert match_points(np.array([[1.0, 0.0], [1.2, 0.0]]), gt[:1], 3.0) == (1, 1, 0)
    assert match_points(np.zeros((0, 2)), gt, 8) == (0, 0, 2)
    assert match_points(pred, np.zeros((0, 2)), 8) == (0, 1, 0)


def test_perfect_predictions_give_ap_one():
    res = average_precision([(GT, np.full(4, 0.99), GT), (GT[:2], np.ones(2), GT[:2])])
    assert res.ap == {r: 1.0 for r in RADII_PX}
    assert res.ap_voc == {r: 1.0 for r in RADII_PX}
    assert np.all(res.recall == 1.0)
    assert res.tp.shape == (5, 9) and np.all(res.tp == 6)


def test_duplicate_beyond_dc_lowers_precision_by_its_share():
    # A fifth prediction 9 px from gt 0: farther than d_c = 8 (not suppressed) and than
    # every r_c (never a true positive). Its confidence 0.55 keeps it for t_c = 0.1 ... 0.5:
    # precision 4/5 there and 1 at t_c = 0.6 ... 0.9, so AP = (5 * 0.8 + 4 * 1) / 9 = 8/9.
    pred = np.vstack([GT, GT[0] + [9.0, 0.0]])
    conf = np.array([0.95, 0.95, 0.95, 0.95, 0.55])
    res = average_precision([(pred, conf, GT)])
    expected = np.array([0.8] * 5 + [1.0] * 4)
    for r in RADII_PX:
        assert res.ap[r] == pytest.approx(8 / 9)
        np.testing.assert_allclose(res.precision[RADII_PX.index(r)], expected)
        assert np.all(res.recall[RADII_PX.index(r)] == 1.0)


def test_duplicate_within_dc_is_suppressed():
    pred = np.vstack([GT, GT[0] + [5.0, 0.0]])  # 5 px < d_c: the less confident one goes
    conf = np.array([0.95, 0.95, 0.95, 0.95, 0.6])
    assert average_precision([(pred, conf, GT)]).ap == {r: 1.0 for r in RADII_PX}
    # with d_c = 4 it stays: a false positive at t_c = 0.1 ... 0.5 even at r_c = 8, since
    # gt 0 is taken by its exact twin (the closer pair): AP = (5 * 4/5 + 4 * 1) / 9.
    res = average_precision([(pred, conf, GT)], suppression_px=4.0)
    assert res.ap[8] == pytest.approx(8 / 9)


def test_shifted_prediction_beyond_rc_is_a_miss():
    # gt 1 predicted 2.5 px off: outside r_c = 2 (a FP and a FN), inside r_c >= 3.
    pred = GT.copy()
    pred[1] += [2.5, 0.0]
    res = average_precision([(pred, np.ones(4), GT)])
    assert res.ap[2] == pytest.approx(3 / 4)
    assert res.at(2, 0.9) == (pytest.approx(3 / 4), pytest.approx(3 / 4))
    assert res.fp[0, 0] == 1 and res.fn[0, 0] == 1
    for r in (3, 4, 6, 8):
        assert res.ap[r] == 1.0
    # the distance test is strict: 3 px off is a miss at r_c = 3
    pred[1] = GT[1] + [3.0, 0.0]
    assert average_precision([(pred, np.ones(4), GT)]).ap[3] == pytest.approx(3 / 4)


def test_thresholds_are_strict_and_empty_thresholds_have_precision_zero():
    # One exact prediction with confidence 0.35: kept at t_c = 0.1, 0.2, 0.3 only. At the
    # six other thresholds there is no prediction but there is ground truth: precision 0
    # (our definition), recall 0. AP = 3/9. The VOC envelope carries precision 1 down to
    # recall 0, so the VOC AP is 1.
    res = average_precision([(GT[:1], np.array([0.35]), GT[:1])])
    np.testing.assert_allclose(res.precision[0], [1, 1, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(res.recall[0], [1, 1, 1, 0, 0, 0, 0, 0, 0])
    assert res.ap[8] == pytest.approx(3 / 9)
    assert res.ap_voc[8] == pytest.approx(1.0)
    # confidence exactly 0.5 is not above t_c = 0.5
    res = average_precision([(GT[:1], np.array([0.5]), GT[:1])])
    assert res.tp[0].tolist() == [1, 1, 1, 1, 0, 0, 0, 0, 0]


def test_nothing_to_find_and_nothing_found_is_perfect():
    res = average_precision([(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)))])
    assert res.ap[8] == 1.0 and np.all(res.recall == 1.0)


def test_counts_are_summed_over_the_dataset_not_averaged():
    # image 1: 1 gt, found; image 2: 3 gt, nothing predicted. Precision 1/1, recall 1/4.
    res = average_precision([(GT[:1], np.ones(1), GT[:1]), (np.zeros((0, 2)), np.zeros(0), GT[1:])])
    assert res.ap[8] == 1.0
    assert np.allclose(res.recall, 0.25)


def test_suppress_once_equals_threshold_then_suppress():
    rng = np.random.default_rng(0)
    for _ in range(20):
        gt = rng.uniform(0, 100, (15, 2))
        pred = np.vstack([gt + rng.normal(0, 2, gt.shape), rng.uniform(0, 100, (10, 2))])
        conf = rng.uniform(0.1, 1.0, len(pred))
        res = average_precision([(pred, conf, gt)])
        for j, t in enumerate(THRESHOLDS):
            keep = conf > t
            det = suppress(Detections(pred[keep], conf[keep]), 8.0)
            for i, r in enumerate(RADII_PX):
                tp, fp, fn = match_points(det.xy, gt, r)
                assert (res.tp[i, j], res.fp[i, j], res.fn[i, j]) == (tp, fp, fn)


def test_voc_ap_all_point_interpolation():
    # points (recall, precision): (0.5, 1.0), (1.0, 0.5) -> 0.5 * 1 + 0.5 * 0.5 = 0.75
    assert voc_ap(np.array([1.0, 0.5]), np.array([0.5, 1.0])) == pytest.approx(0.75)
    # a dip is filled by the best precision at a higher recall
    assert voc_ap(np.array([0.25, 0.5, 1.0]), np.array([0.4, 1.0, 1.0])) == pytest.approx(1.0)
    # precision is zero beyond the largest recall reached
    assert voc_ap(np.array([0.5]), np.array([1.0])) == pytest.approx(0.5)


# --- coverage score ----------------------------------------------------------------------
# A 100 x 100 field of six vertical rows, 3 px wide, centred on x = 10, 25, ..., 85 and
# spanning y = 20 ... 80. Five lanes between them, centred on x = 17.5, 32.5, ..., 77.5, so
# the rows between consecutive lanes (CS's total) are the four inner rows.
ROW_X = np.arange(10, 90, 15)
LANE_X = (ROW_X[:-1] + ROW_X[1:]) / 2
Y_A, Y_B = 15.0, 85.0  # lane ends, in the headlands


def _field() -> np.ndarray:
    mask = np.zeros((100, 100), bool)
    for x in ROW_X:
        mask[20:81, x - 1 : x + 2] = True
    return mask


def _serpentine(lanes: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Waypoints (A-B-B-A...) and their groups for driving the given lanes in order; the
    path is the straight polyline through them (turns run in the headlands)."""
    xy, group = [], []
    for k, lane in enumerate(lanes):
        ends = [(LANE_X[lane], Y_A, GROUP_A), (LANE_X[lane], Y_B, GROUP_B)]
        for x, y, g in ends if k % 2 == 0 else ends[::-1]:
            xy.append((x, y))
            group.append(g)
    return np.array(xy), np.array(group)


N_GT = 10  # one A and one B waypoint per lane


def test_rows_between_lanes():
    assert rows_between_lanes(N_GT) == 4
    assert rows_between_lanes(2) == 0
    assert rows_between_lanes(0) == 0


def test_count_crossings():
    mask = _field()
    a = np.array([[17.5, 50.0], [0.0, 50.0], [10.0, 50.0], [17.5, 10.0], [-20.0, 50.0]])
    b = np.array([[32.5, 50.0], [99.0, 50.0], [17.5, 50.0], [32.5, 90.0], [5.0, 50.0]])
    # one row; all six; starting on a row counts it; a diagonal across row x=25; outside
    assert count_crossings(mask, a, b).tolist() == [1, 6, 1, 1, 0]


def test_count_crossings_of_a_dotted_row_and_of_a_narrow_lane():
    mask = np.zeros((100, 100), bool)
    mask[:, 50:53] = True
    mask[[46, 48, 50, 52], 50:53] = False  # a dotted row (plants drawn one by one)
    # crossed obliquely, direction (13, 20): a one-pixel hole is 1.19 px < CS_MIN_GAP_PX long
    # along the segment, so the runs "##.##.##" are one row
    assert count_crossings(mask, np.array([[45.0, 40.0]]), np.array([[58.0, 60.0]])).tolist() == [1]
    mask[:, 55:58] = True  # a second row beyond a 2 px lane: two rows
    assert count_crossings(mask, np.array([[40.0, 20.5]]), np.array([[70.0, 20.5]])).tolist() == [2]


def test_cs_is_one_for_a_serpentine_path():
    wp, group = _serpentine([0, 1, 2, 3, 4])
    res = coverage_score(_field(), wp, wp, group, n_rows=rows_between_lanes(N_GT))
    assert (res.score, res.covered, res.total) == (1.0, 4, 4)
    assert np.all(res.crossings == 1)
    # without the ground truth, the total is the lane pairs the path drives
    assert coverage_score(_field(), wp, wp, group).total == 4


def test_cs_of_a_densely_sampled_path_equals_the_polyline():
    wp, group = _serpentine([0, 1, 2, 3, 4])
    t = np.linspace(0, 1, 50)[:-1, None]
    dense = np.vstack([wp[i] + t * (wp[i + 1] - wp[i]) for i in range(len(wp) - 1)] + [wp[-1:]])
    assert coverage_score(_field(), dense, wp, group, n_rows=4).score == 1.0


def test_skipping_an_outer_row_lowers_cs_by_one_over_rows():
    # lane 4 left out: lane pairs (0,1), (1,2), (2,3) each cross one row; the fourth inner
    # row (between lanes 3 and 4) is not covered: CS = 3/4 = 1 - 1/rows.
    wp, group = _serpentine([0, 1, 2, 3])
    res = coverage_score(_field(), wp, wp, group, n_rows=rows_between_lanes(N_GT))
    assert res.score == pytest.approx(1 - 1 / 4)
    assert res.row_ok.tolist() == [True, True, True]


def test_skipping_an_inner_lane_uncovers_both_rows_beside_it():
    # lane 2 left out: pair (1,3) crosses two rows -> neither is covered; (0,1), (3,4) are.
    wp, group = _serpentine([0, 1, 3, 4])
    res = coverage_score(_field(), wp, wp, group, n_rows=4)
    assert res.score == pytest.approx(2 / 4)
    assert res.row_ok.tolist() == [True, False, True]
    assert res.crossings[1].tolist() == [2, 2, 2, 2]
    # the original code's rule counts the two-row crossing as covered: 3/4
    assert res.score_lenient == pytest.approx(3 / 4)


def test_driving_a_lane_twice_covers_nothing():
    wp, group = _serpentine([0, 1, 1, 2, 3, 4])
    res = coverage_score(_field(), wp, wp, group, n_rows=4)
    assert res.row_ok.tolist() == [True, False, True, True, True]
    assert res.score == 1.0  # the four rows are still each covered once


def test_a_path_crossing_a_row_lowers_cs():
    # Lane 2 is driven through the row at x = 55: A2 (47.5, 15) -> (47.5, 22) -> (62.5, 22)
    # -> (62.5, 78) -> (47.5, 78) -> B2 (47.5, 85), 100 px long; the straight lanes are 70.
    # Pair (2, 3): the points of lane 3 (the shorter), x = 62.5, y = 29, 43, 57, 71, lie on
    # the detour itself: zero crossings, the row at x = 55 is not covered. Pair (1, 2): the
    # point of lane 2 nearest to each lane-1 point is the corner (47.5, 22), one row between:
    # covered (the paper asks for at least one segment). CS = 3/4.
    wp, group = _serpentine([0, 1, 2, 3, 4])
    detour = np.array([[47.5, 22.0], [62.5, 22.0], [62.5, 78.0], [47.5, 78.0]])
    i = 4  # wp[4] = A2, wp[5] = B2
    path = np.vstack([wp[: i + 1], detour, wp[i + 1 :]])
    res = coverage_score(_field(), path, wp, group, n_rows=4)
    assert res.crossings[1].tolist() == [1, 1, 1, 1]
    assert res.crossings[2].tolist() == [0, 0, 0, 0]
    assert res.score == pytest.approx(3 / 4)


def test_lanes_of_different_lengths_are_joined_straight_across():
    # Lane 1 only half as long as lane 0 (its row ends at y = 50): the points of lane 1 are
    # joined to the nearest points of lane 0, straight across one row, not to points at the
    # same fraction of lane 0 (which would run down along the row at x = 25).
    mask = _field()
    mask[51:, 24:27] = False
    wp = np.array([[17.5, 15.0], [17.5, 85.0], [32.5, 55.0], [32.5, 15.0]])
    group = np.array([GROUP_A, GROUP_B, GROUP_B, GROUP_A])
    res = coverage_score(mask, wp, wp, group, n_rows=1)
    assert res.crossings.tolist() == [[1, 1, 1, 1]] and res.score == 1.0


def test_cs_of_an_empty_path():
    res = coverage_score(_field(), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, int), n_rows=4)
    assert (res.score, res.covered, res.total) == (0.0, 0, 4)
