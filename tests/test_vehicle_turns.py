"""Headland turns at a turning radius: Dubins, Reeds-Shepp, collision checks (issue 17)."""

import numpy as np
import pytest

from deepway_gis.vehicle import turns


def _angle_diff(a, b):
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def _reaches(start, goal, segments, radius):
    t = turns.sample(start, segments, radius, 0.25)
    assert np.allclose(t.xy[0], start[:2])
    step = np.hypot(*np.diff(t.xy, axis=0).T)
    assert step.max() <= 0.25 + 1e-9
    return np.allclose(t.xy[-1], goal[:2], atol=1e-6) and _angle_diff(t.theta[-1], goal[2]) < 1e-6


def test_every_dubins_word_reaches_the_goal():
    rng = np.random.default_rng(0)
    for _ in range(60):
        start = (*rng.uniform(-20, 20, 2), rng.uniform(-np.pi, np.pi))
        goal = (*rng.uniform(-20, 20, 2), rng.uniform(-np.pi, np.pi))
        radius = rng.uniform(0.5, 8)
        words = turns.candidates(start, goal, radius)
        assert 4 <= len(words) <= 6  # the CSC words with both tangents; CCC only when close
        for w in words:
            assert _reaches(start, goal, w, radius)


def test_dubins_known_lengths():
    # straight ahead: the straight line
    (name, lengths), *_ = turns.dubins_words((0, 0, 0), (10, 0, 0), 2.0)
    assert sum(lengths) == pytest.approx(10.0)
    # U-turn to a lane 2R away: a half circle
    (name, lengths), *_ = turns.dubins_words((0, 0, 0), (0, 4, np.pi), 2.0)
    assert sum(lengths) == pytest.approx(np.pi * 2.0)
    # U-turn to a lane closer than 2R: a bulb (omega) turn, longer than the half circle
    (name, lengths), *_ = turns.dubins_words((0, 0, 0), (0, 2, np.pi), 2.0)
    assert name in ("RLR", "LRL") and sum(lengths) > np.pi * 2.0


def test_every_reeds_shepp_path_reaches_the_goal():
    rng = np.random.default_rng(1)
    for _ in range(20):
        start = (*rng.uniform(-10, 10, 2), rng.uniform(-np.pi, np.pi))
        goal = (*rng.uniform(-10, 10, 2), rng.uniform(-np.pi, np.pi))
        words = turns.candidates(start, goal, 3.0, reverse=True)
        reverse = [w for w in words if any(s.direction < 0 for s in w)]
        assert reverse
        for w in words:
            assert _reaches(start, goal, w, 3.0)


def _brute_drivable(rows, clearance):
    """Every point of a cell >= clearance from every row square, sampled densely."""
    h, w = rows.shape
    ry, rx = np.nonzero(rows)
    out = np.zeros(rows.shape, bool)
    for i in range(h):
        for j in range(w):
            if rows[i, j]:
                continue
            # smallest square-square distance
            gx = np.maximum(np.abs(rx - j) - 1, 0)
            gy = np.maximum(np.abs(ry - i) - 1, 0)
            out[i, j] = np.hypot(gx, gy).min() >= clearance
    return out


@pytest.mark.parametrize("clearance", [0.0, 0.7, 1.0, 2.5, 4.2])
def test_drivable_measures_to_row_pixel_edges(clearance):
    rng = np.random.default_rng(2)
    rows = rng.random((30, 40)) < 0.03
    area = turns.drivable(rows, clearance, factor=1)
    assert (area.fine == _brute_drivable(rows, clearance)).all()
    valid = np.ones(rows.shape, bool)
    valid[:, :5] = False
    assert not turns.drivable(rows, clearance, valid).coarse()[:, :5].any()


def _distance_to_squares(xy, rows):
    ry, rx = np.nonzero(rows)
    gx = np.maximum(np.abs(xy[:, :1] - (rx + 0.5)) - 0.5, 0)
    gy = np.maximum(np.abs(xy[:, 1:] - (ry + 0.5)) - 0.5, 0)
    return np.hypot(gx, gy).min(axis=1)


@pytest.mark.parametrize("factor", [2, 4])
def test_sub_cell_drivable_area_is_a_guarantee_and_tight(factor):
    rng = np.random.default_rng(3)
    rows = rng.random((30, 40)) < 0.03
    area = turns.drivable(rows, 2.0, factor=factor)
    pts = rng.uniform([0, 0], [40, 30], (20000, 2))
    ok = np.array([turns.collision_free(p, area) for p in pts])
    d = _distance_to_squares(pts, rows)
    assert (d[ok] >= 2.0).all()  # every drivable point keeps the clearance
    assert ok[d >= 2.0 + np.sqrt(2) / factor].all()  # and the grid loses at most a sub-cell


def test_plan_turn_avoids_obstacles_and_fails_when_boxed_in():
    free = np.ones((60, 60), bool)
    start, goal = (20.0, 20.0, 0.0), (20.0, 30.0, np.pi)
    turn = turns.plan_turn(start, goal, 5.0, free)
    assert turn is not None and turn.cusps == 0
    assert turn.length == pytest.approx(np.pi * 5.0)
    # a wall where the half circle would go: a longer word that avoids it, or none
    blocked = free.copy()
    blocked[:, 24:] = False
    assert turns.plan_turn(start, goal, 5.0, blocked) is None
    turn = turns.plan_turn(start, goal, 5.0, blocked, reverse=True)
    assert turn is None or turns.collision_free(turn.xy, blocked)


def test_reverse_gives_a_k_turn_in_a_tight_headland():
    # rows along x ending at x = 30, 6 px apart; the mapped area ends 6 px past them; R = 5 px
    rows = np.zeros((80, 80), bool)
    rows[[30, 36, 42], 5:30] = True
    valid = np.zeros(rows.shape, bool)
    valid[:, :36] = True
    free = turns.drivable(rows, 1.0, valid)
    start, goal = (31.0, 33.0, 0.0), (31.0, 39.0, np.pi)
    assert turns.plan_turn(start, goal, 5.0, free) is None  # no bulb fits
    turn = turns.plan_turn(start, goal, 5.0, free, reverse=True)
    assert turn is not None and turn.cusps == 2  # forward, reverse, forward: a three-point turn
    assert turns.collision_free(turn.xy, free)


def test_pivot_turn_is_the_straight_line():
    free = np.ones((40, 40), bool)
    turn = turns.plan_turn((5.0, 5.0, 0.0), (5.0, 25.0, np.pi), 0.0, free)
    assert turn.length == pytest.approx(20.0)
    assert np.allclose(turn.xy[:, 0], 5.0)


def _drivable_by_distance_transform(rows, clearances, valid, factor, headland):
    """The definition ``turns.drivable_areas`` computes without a distance transform: the exact
    Euclidean distance of each sub-cell's centre to the rows grown by one sub-cell."""
    import cv2

    fine = np.repeat(np.repeat(rows, factor, axis=0), factor, axis=1)
    valid_f = None if valid is None else np.repeat(np.repeat(valid, factor, axis=0), factor, axis=1)
    grown = cv2.dilate(fine.astype(np.uint8), np.ones((3, 3), np.uint8))
    gap = cv2.distanceTransform(1 - grown, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    if valid_f is not None and headland > 0:
        valid_f = valid_f | (gap <= headland * factor)
    free = ~fine if valid_f is None else ~fine & valid_f
    return [free & (gap >= c * factor) for c in clearances]


def _anywhere_by_distance_transform(rows, clearances, factor):
    """``drivable_areas``' ``anywhere_px`` areas by their definition: mapped or not."""
    import cv2

    fine = np.repeat(np.repeat(rows, factor, axis=0), factor, axis=1)
    grown = cv2.dilate(fine.astype(np.uint8), np.ones((3, 3), np.uint8))
    gap = cv2.distanceTransform(1 - grown, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return [~fine & (gap >= c * factor) for c in clearances]


def test_drivable_areas_equal_the_exact_distance_transform():
    rng = np.random.default_rng(7)
    for case in range(150):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        rows = rng.random((h, w)) < rng.choice([0.002, 0.02, 0.1, 0.4])
        if not rows.any():
            rows[h // 2, w // 2] = True
        valid = None if case % 3 == 0 else rng.random((h, w)) > 0.1
        factor = int(rng.integers(1, 5))
        # radii on integer distances and their squares' neighbours, where float32 rounding decides
        clearances = [float(rng.choice([0.0, 0.5, 1.0, np.sqrt(2), 2.5, 5.0, np.sqrt(50)])), float(rng.random() * 8)]
        headland = float(rng.choice([0.0, 0.5, 1.0, 3.0]))
        anywhere = [float(rng.random() * 6)] if case % 2 else []
        got = turns.drivable_areas(rows, clearances, valid, factor, headland_px=headland, anywhere_px=anywhere)
        want = (_drivable_by_distance_transform(rows, clearances, valid, factor, headland)
                + _anywhere_by_distance_transform(rows, anywhere, factor))
        assert len(got) == len(want)
        for a, b in zip(got, want):
            assert np.array_equal(a.fine, b), (case, h, w, factor, clearances, headland)


def test_compiled_cell_lookup_is_numpys():
    """``turns.cell_flags`` (compiled, ``vehicle.lookup``) against numpy's index arrays, with
    points off the grid, on cell edges, NaN and infinite."""
    rng = np.random.default_rng(3)
    for case in range(60):
        h, w = (int(v) for v in rng.integers(1, 30, 2))
        grid = rng.random((h, w)) < 0.5
        per_px = float(rng.choice([1.0, 4.0, 8.0, 2.5]))
        xy = rng.uniform(-3, max(h, w) / per_px + 3, (500, 2))
        xy[::7] = np.round(xy[::7] * per_px) / per_px  # on cell edges
        xy[1::50, 0] = np.nan
        xy[2::50, 1] = np.inf
        xy[3::50, 0] = -np.inf
        with np.errstate(invalid="ignore"):
            col = np.floor(xy[:, 0] * per_px).astype(np.int64)
            row = np.floor(xy[:, 1] * per_px).astype(np.int64)
        finite = np.isfinite(xy).all(axis=1)
        inside = finite & (row >= 0) & (row < h) & (col >= 0) & (col < w)
        want = np.zeros(len(xy), bool)
        want[inside] = grid[row[inside], col[inside]]
        assert np.array_equal(turns.cell_flags(xy, grid, per_px), want), case


def _first_free_by_sampling(start, options, radius, steps, free):
    """The first option whose ``turns.sample`` at every one of ``steps`` lies in drivable
    cells: what the compiled ``lookup.first_free_turn`` finds."""
    for k, option in enumerate(options):
        if all(turns.collision_free(turns.sample(start, option, radius, step).xy, free) for step in steps):
            return k
    return None


@pytest.mark.parametrize("reverse", [False, True])
def test_compiled_turn_check_is_the_sampled_turns(reverse):
    """``turns._first_free`` (compiled: every candidate's samples computed in the kernel)
    picks the turn that sampling each candidate with numpy picks, between rows."""
    rng = np.random.default_rng(11 if reverse else 5)
    found = 0
    for case in range(80):
        grid = np.ones((60, 60), bool)
        for _ in range(int(rng.integers(0, 6))):
            x0, y0 = (int(v) for v in rng.integers(0, 55, 2))
            grid[y0 : y0 + int(rng.integers(1, 30)), x0 : x0 + int(rng.integers(1, 4))] = False
        free = turns.DrivableArea(np.repeat(np.repeat(grid, 4, axis=0), 4, axis=1), 4) if case % 2 else grid
        start = (float(rng.uniform(10, 50)), float(rng.uniform(10, 50)), float(rng.uniform(-np.pi, np.pi)))
        goal = (float(rng.uniform(10, 50)), float(rng.uniform(10, 50)), float(rng.uniform(-np.pi, np.pi)))
        radius = float(rng.choice([0.0, 2.0, 5.0]))
        options = turns.candidates(start, goal, radius, reverse)
        steps = (2.0, 0.25)
        want = _first_free_by_sampling(start, options, radius, steps, free)
        assert turns._first_free(start, options, radius, steps, free) == want, case
        found += want is not None
    assert 10 < found < 80  # some turns blocked, some found


def test_compiled_polyline_check_is_the_resampled_polylines():
    """``coverage._dense_free`` (compiled: ``lookup.polyline_free``) decides as checking
    every point of ``coverage._dense`` (numpy's linspace and interp) does, on polylines with
    repeated vertices, zero-length ones and single points, between random obstacles."""
    from deepway_gis.vehicle.coverage import _dense, _dense_free

    rng = np.random.default_rng(17)
    agree = blocked = 0
    for case in range(400):
        grid = rng.random((30, 30)) > 0.02
        free = turns.DrivableArea(np.repeat(np.repeat(grid, 4, axis=0), 4, axis=1), 4)
        k = int(rng.integers(1, 8))
        xy = rng.uniform(1, 29, (k, 2))
        if case % 5 == 0 and k > 2:
            xy[1] = xy[0]  # a repeated vertex
        if case % 17 == 0:
            xy[:] = xy[0]  # no length at all
        want = turns.collision_free(_dense(xy), free)
        assert _dense_free(xy, free) == want, case
        agree += 1
        blocked += not want
    assert 50 < blocked < agree
