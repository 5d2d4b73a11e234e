"""DBSCAN (Ester et al. 1996) for the few hundred to few thousand waypoints of a field.

The same algorithm and the same labels as scikit-learn's ``DBSCAN(eps, min_samples)`` with the
Euclidean metric (a test compares them on random point sets): a point is a core point when at
least ``min_samples`` points (itself included) lie within ``eps``; clusters are the connected
groups of core points within ``eps`` of each other, numbered in the order of their first core
point; a non-core point within ``eps`` of a core point joins the first such cluster reached, and
the rest are noise (-1).

Why our own: importing scikit-learn costs about 1.3 s (it pulls in scipy.stats and
scipy.optimize), most of a single-field ``deepway plan`` run on this 2-core machine, for one
call on a few hundred points. The neighbour search sweeps the points sorted along x (cost about
n times the neighbours within eps across x); compiled with numba and cached on disk like the
planner's A*.
"""

from __future__ import annotations

import numpy as np
from ..jit import njit


def dbscan(points: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """(N,) int cluster labels of points (N, D); -1 = noise."""
    pts = np.asarray(points, np.float64)
    if len(pts) == 0:
        return np.zeros(0, np.int64)
    pts = np.ascontiguousarray(pts.reshape(len(pts), -1))
    order = np.argsort(pts[:, 0], kind="stable")
    return _dbscan(pts, order, float(eps), int(min_samples))


@njit
def _neighbours(pts, order, rank, i, eps2, eps, out):  # pragma: no cover (compiled)
    """Fill out with the indices of the points within eps of point i; returns their count."""
    n, d = pts.shape
    count = 0
    for step in (-1, 1):
        k = rank[i] if step == 1 else rank[i] - 1
        while 0 <= k < n:
            j = order[k]
            if abs(pts[j, 0] - pts[i, 0]) > eps:
                break
            dist2 = 0.0
            for c in range(d):
                diff = pts[j, c] - pts[i, c]
                dist2 += diff * diff
            if dist2 <= eps2:
                out[count] = j
                count += 1
            k += step
    return count


@njit
def _dbscan(pts, order, eps, min_samples):  # pragma: no cover (compiled)
    n = pts.shape[0]
    rank = np.empty(n, np.int64)
    for k in range(n):
        rank[order[k]] = k
    eps2 = eps * eps
    buf = np.empty(n, np.int64)
    core = np.zeros(n, np.bool_)
    for i in range(n):
        core[i] = _neighbours(pts, order, rank, i, eps2, eps, buf) >= min_samples
    labels = np.full(n, -1, np.int64)
    stack = np.empty(n + 1, np.int64)
    label = 0
    for i in range(n):
        if labels[i] != -1 or not core[i]:
            continue
        top = 0
        stack[top] = i
        top += 1
        while top > 0:
            top -= 1
            p = stack[top]
            if labels[p] != -1:
                continue
            labels[p] = label
            if not core[p]:
                continue
            m = _neighbours(pts, order, rank, p, eps2, eps, buf)
            for q in range(m):
                v = buf[q]
                if labels[v] == -1:
                    if top >= len(stack):
                        grown = np.empty(2 * len(stack), np.int64)
                        grown[:top] = stack[:top]
                        stack = grown
                    stack[top] = v
                    top += 1
        label += 1
    return labels
