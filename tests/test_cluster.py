"""Our DBSCAN and 1-D matching against scikit-learn's and scipy's (the references)."""

import numpy as np
import pytest

from deepway_gis.order.cluster import dbscan
from deepway_gis.order.lanes import match_1d


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
def test_dbscan_labels_equal_scikit_learns(seed):
    sklearn_cluster = pytest.importorskip("sklearn.cluster")
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    centres = rng.uniform(0, 500, (int(rng.integers(1, 12)), 2))
    pts = centres[rng.integers(0, len(centres), n)] + rng.normal(0, rng.uniform(2, 30), (n, 2))
    pts = np.round(pts, int(rng.integers(0, 3)))  # ties in x and in distance too
    if seed % 2:
        pts = np.column_stack([pts, rng.integers(0, 2, n) * 1e6])  # the group as a far coordinate
    eps, min_samples = float(rng.uniform(3, 40)), int(rng.integers(1, 6))
    ref = sklearn_cluster.DBSCAN(eps=eps, min_samples=min_samples).fit_predict(pts)
    assert np.array_equal(dbscan(pts, eps, min_samples), ref)


def test_dbscan_edge_cases():
    assert dbscan(np.zeros((0, 2)), 1.0, 2).shape == (0,)
    assert dbscan(np.zeros((1, 2)), 1.0, 2).tolist() == [-1]
    assert dbscan(np.zeros((1, 2)), 1.0, 1).tolist() == [0]
    # exactly eps apart counts as a neighbour, as in scikit-learn
    assert dbscan(np.array([[0.0, 0.0], [3.0, 4.0]]), 5.0, 2).tolist() == [0, 0]


@pytest.mark.parametrize("seed", range(30))
def test_match_1d_is_an_optimal_assignment(seed):
    optimize = pytest.importorskip("scipy.optimize")
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 100, int(rng.integers(1, 7)))
    b = rng.uniform(0, 100, int(rng.integers(1, 7)))
    if seed % 3 == 0:
        a, b = np.round(a / 10), np.round(b / 10)  # ties
    cost = np.abs(a[:, None] - b[None])
    ra, rb = match_1d(a, b)
    sa, sb = optimize.linear_sum_assignment(cost)
    assert len(ra) == len(sa) == min(len(a), len(b))
    assert len(set(ra)) == len(ra) and len(set(rb)) == len(rb)
    assert list(ra) == sorted(ra)
    assert cost[ra, rb].sum() == pytest.approx(cost[sa, sb].sum(), abs=1e-9)
