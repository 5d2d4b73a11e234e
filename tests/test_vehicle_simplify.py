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
