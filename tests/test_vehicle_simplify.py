"""The O(n log n) polyline simplifier (issue 17)."""

import time

import numpy as np
import pytest

from deepway_gis.vehicle.simplify import _segment_distance, simplify_indices, simplify_mask


def max_deviation(points: np.ndarray, kept: np.ndarray) -> float:
    """The largest distance of a removed vertex to the kept segment that replaces it."""
    seg = np.searchsorted(kept, np.arange(len(points)), side="right") - 1
    seg = np.clip(seg, 0, len(kept) - 2)
    a, b = points[kept[seg]], points[kept[seg + 1]]
    return float(_segment_distance(*points.T, *a.T, *b.T).max())


def zigzag(n: int, amplitude: float) -> np.ndarray:
    x = np.arange(n, dtype=float)
    return np.column_stack([x, amplitude * (np.arange(n) % 2)])


def test_straight_line_keeps_its_ends_and_the_forced_vertices():
    pts = np.column_stack([np.linspace(0, 100, 1001), np.zeros(1001)])
    assert simplify_indices(pts, 0.05).tolist() == [0, 1000]
    assert simplify_indices(pts, 0.05, keep=[500, 10]).tolist() == [0, 10, 500, 1000]


def test_small_inputs_and_zero_tolerance():
    assert simplify_indices(np.zeros((0, 2)), 0.1).tolist() == []
    assert simplify_indices(np.zeros((1, 2)), 0.1).tolist() == [0]
    pts = np.random.default_rng(0).normal(size=(50, 2))
    assert simplify_indices(pts, 0.0).tolist() == list(range(50))
    with pytest.raises(ValueError):
        simplify_indices(pts, 0.1, keep=[60])


# timings are CPU seconds of this process (the machine is shared: wall time measures the others)


def test_zigzag_200k_is_fast_and_exact():
    pts = zigzag(200_000, 1.0)
    t0 = time.process_time()
    kept = simplify_indices(pts, 0.05)
    elapsed = time.process_time() - t0
    assert elapsed < 2.0, elapsed
    assert len(kept) == len(pts)  # every corner deviates by 1 > 0.05
    t0 = time.process_time()
    kept = simplify_indices(pts, 1.5)  # within tolerance: the two ends are enough
    assert time.process_time() - t0 < 2.0
    assert kept.tolist() == [0, len(pts) - 1]


@pytest.mark.slow
def test_random_walk_1m_within_tolerance():
    rng = np.random.default_rng(1)
    pts = np.cumsum(rng.normal(size=(1_000_000, 2)), axis=0)
    keep = np.sort(rng.choice(len(pts), 100, replace=False))
    t0 = time.process_time()
    kept = simplify_indices(pts, 2.0, keep)
    assert time.process_time() - t0 < 20.0
    assert np.isin(keep, kept).all() and kept[0] == 0 and kept[-1] == len(pts) - 1
    assert max_deviation(pts, kept) <= 2.0 + 1e-9
    assert len(kept) < len(pts) / 2


def test_spiral_with_growing_deviation_stays_bounded():
    # the adversarial case: the farthest vertex is always next to a range end
    t = np.linspace(0, 400 * np.pi, 100_000)
    pts = np.column_stack([t * np.cos(t), t * np.sin(t)])
    t0 = time.process_time()
    kept = simplify_indices(pts, 0.01)
    assert time.process_time() - t0 < 5.0
    assert max_deviation(pts, kept) <= 0.01 + 1e-9


def test_circle_deviation_and_loop_with_equal_ends():
    t = np.linspace(0, 2 * np.pi, 2001)
    pts = np.column_stack([np.cos(t), np.sin(t)]) * 10
    mask = simplify_mask(pts, 0.05)
    kept = np.flatnonzero(mask)
    assert max_deviation(pts, kept) <= 0.05 + 1e-12
    # a closed loop: the chord is a point; the sagitta rule gives about pi / acos(1 - tol / r) vertices
    assert len(kept) <= 2 * np.pi / (2 * np.arccos(1 - 0.05 / 10)) * 1.6 + 3


def test_greedy_chords_on_arcs():
    """On arcs the greedy pass comes close to the fewest chords (ceil(angle / widest chord)),
    where Douglas-Peucker's halving needs more; every vertex stays within the tolerance;
    a forced vertex stays; 50k vertices of circles (5000 kept) stay fast."""
    r, tol = 6.0, 0.2
    widest = 2 * np.arccos(1 - tol / r)  # the widest inscribed chord's angle
    for sweep in np.radians([100.0, 120.0, 200.0, 260.0]):
        th = np.linspace(0.0, sweep, 2000)
        arc = r * np.column_stack([np.cos(th), np.sin(th)])
        dp, greedy = simplify_indices(arc, tol, greedy=False), simplify_indices(arc, tol)
        assert len(greedy) <= len(dp) and len(greedy) - 1 <= np.ceil(sweep / widest) + 1
        assert max_deviation(arc, greedy) <= tol + 1e-12
        assert 700 in simplify_indices(arc, tol, keep=[700])
    th = np.linspace(0.0, 120.0 * np.pi / 180, 2000)
    arc = r * np.column_stack([np.cos(th), np.sin(th)])
    assert len(simplify_indices(arc, tol)) < len(simplify_indices(arc, tol, greedy=False))
    th = np.linspace(0, 100 * np.pi, 50_000)
    circles = 100 * np.column_stack([np.cos(th), np.sin(th)])
    t0 = time.process_time()
    kept = simplify_indices(circles, 0.05)
    assert time.process_time() - t0 < 5.0
    assert max_deviation(circles, kept) <= 0.05 + 1e-12


def _dense_curve(kappa, ds=0.02):
    """A polyline sampled every ds along a curve of curvature kappa (per sample)."""
    h = np.concatenate([[0.0], np.cumsum(kappa) * ds])
    return np.column_stack([np.concatenate([[0.0], np.cumsum(np.cos(h[:-1]))]) * ds,
                            np.concatenate([[0.0], np.cumsum(np.sin(h[:-1]))]) * ds])


def _tangent_mission(points, tol=0.05, radius=1.5):
    """``export.mission._tangent_items`` of a polyline in metres (placed near 8 E 45 N), its
    ends forced: (kept, the items and the polyline in metres of one local frame, the items
    and the polyline as lonlat)."""
    from deepway_gis.export.mission import _tangent_items, local_frame

    lonlat = np.column_stack([8 + points[:, 0] / (111_320 * np.cos(np.radians(45))), 45 + points[:, 1] / 111_320])
    simple, kept = _tangent_items(lonlat, tol, [0, len(points) - 1], np.zeros(0, int), radius)
    frame = local_frame(lonlat)
    items, pts = (np.column_stack(frame.transform(ll[:, 0], ll[:, 1])) for ll in (simple, lonlat))
    return kept, items, pts, simple, lonlat


def test_tangent_polygon_fits_arcs_of_the_radius():
    """Straight, U-turn of radius 1.5, straight: on the arc's tangent polygon arcs of 1.5 tangent
    to each two legs fit every corner; on the chords' own vertices (on the arc) they do not."""
    import shapely

    from deepway_gis.vehicle.simplify import leg_fit

    r = 1.5
    ds = 0.02
    n_arc = int(np.pi * r / ds)
    kept, items, pts, simple, lonlat = _tangent_mission(
        _dense_curve(np.concatenate([np.zeros(250), np.full(n_arc, 1 / r), np.zeros(250)]), ds))
    assert leg_fit(pts[kept], r).max() > 1.02  # inscribed: a few per cent too tight at every corner
    assert leg_fit(items, r).max() <= 1.005  # (exact but for the sampling where the arc meets a straight)
    assert shapely.LineString(items).hausdorff_distance(shapely.LineString(pts)) <= 1.1 * 0.05
    assert np.array_equal(simple[[0, -1]], lonlat[[0, -1]])  # the ends do not move


def test_tangent_polygon_at_an_inflection_and_straight_between():
    """An S bend (left arc, right arc) and an LSR turn: corners fit arcs of R within 2 % (the
    margin headland turns are planned with, ``coverage.TURN_RADIUS_SLACK``; these arcs are of R
    itself, and a chord's last samples before a joint err by about 1.5 %), and the vertex at
    the inflection became two items standing for it."""
    from deepway_gis.vehicle.simplify import leg_fit

    r, ds = 1.5, 0.02
    q = int(np.pi / 2 * r / ds)
    s_bend = _dense_curve(np.concatenate([np.zeros(200), np.full(q, 1 / r), np.full(q, -1 / r), np.zeros(200)]), ds)
    kept, items, *_ = _tangent_mission(s_bend)
    assert len(np.unique(kept)) < len(kept) and np.all(np.diff(kept) >= 0)  # (one item became two)
    assert leg_fit(items, r).max() <= 1.02
    lsr = _dense_curve(np.concatenate([np.zeros(200), np.full(2 * q, 1 / r), np.zeros(60), np.full(2 * q, -1 / r),
                                       np.zeros(100)]), ds)
    _, items, *_ = _tangent_mission(lsr)
    assert leg_fit(items, r).max() <= 1.02


def test_drop_tight_corners_removes_a_short_leg():
    """Two items 4 mm apart on a bend: one goes, the polyline stays within the tolerance."""
    from deepway_gis.vehicle.simplify import drop_tight_corners, leg_fit

    pts = _dense_curve(np.concatenate([np.zeros(100), np.full(60, 1 / 1.5), np.zeros(100)]))
    kept = np.array([0, 100, 102, 160, len(pts) - 1])
    items = pts[kept]
    assert leg_fit(items, 1.5).max() > 1
    stay = drop_tight_corners(pts, items, kept, np.array([False, True, True, True, False]), 1.5, 0.05)
    assert stay.sum() == 4 and stay[0] and stay[-1]


def test_tangent_missions_of_many_turns_fit_and_stay_fast(tmp_path):
    """300 lanes of 50 m joined by U-turns of R = 1.5 m sampled every 6 cm (23,400 points):
    the mission at R = 1.5 m fits arcs of R within 2 % at every corner (exact but for the
    sampling where an arc meets a lane) and is written in seconds (removing tight corners
    one by one, each time weighing all of them, took 16 s)."""
    import time

    from deepway_gis.export.mission import to_en, write_missions
    from deepway_gis.vehicle.simplify import leg_fit

    r, ds = 1.5, 0.06
    parts, x = [], 0.0
    for i in range(300):
        y0, y1 = (0.0, 50.0) if i % 2 == 0 else (50.0, 0.0)
        parts.append(np.column_stack([np.full(2, x), [y0, y1]]))
        t = np.linspace(np.pi, 0, int(np.pi * r / ds)) * (1 if i % 2 == 0 else -1)
        parts.append(np.column_stack([x + r + r * np.cos(t), y1 + r * np.sin(t)])[1:-1])
        x += 2 * r
    xy = np.vstack(parts)
    lonlat = np.column_stack([8 + xy[:, 0] / (111_320 * np.cos(np.radians(45))), 45 + xy[:, 1] / 111_320])
    t0 = time.perf_counter()
    m = write_missions(lonlat, None, mavlink=tmp_path / "m.waypoints", simplify_m=0.05, turning_radius_m=r)
    assert time.perf_counter() - t0 < 8.0
    assert leg_fit(to_en(m.simple), r).max() <= 1.02
    assert 2 * 300 <= len(m.simple) <= 10 * 300
