"""Decoding the network's output into waypoints, and distance suppression (paper, eq. 1 and d_c)."""

from __future__ import annotations

import numpy as np

from ..types import Detections

def decode(output: np.ndarray, k: int, conf_threshold: float) -> Detections:
    """Turn a network output (3, U_h, U_w) = [P, dx, dy] into waypoints.

    Paper eq. 1: y_O = k (y_U + (Delta + 1) / 2), with y_U the integer cell index and
    Delta in [-1, 1]: Delta = -1 is the cell's left/top edge, +1 its right/bottom edge.
    Cells with P > conf_threshold are kept.
    """
    prob, dx, dy = output[0], output[1], output[2]
    rows, cols = np.nonzero(prob > conf_threshold)
    x = k * (cols + (dx[rows, cols] + 1.0) / 2.0)
    y = k * (rows + (dy[rows, cols] + 1.0) / 2.0)
    return Detections(np.stack([x, y], axis=1).astype(float), prob[rows, cols].astype(float))


def suppress(det: Detections, min_dist: float) -> Detections:
    """Greedy suppression: keep the most confident point of every group closer than min_dist.

    (Paper, "Waypoint estimation": couples closer than d_c are reduced to the one with the
    highest P(u).) Vectorised per kept point with a KD-tree-free sweep over a confidence-sorted
    array; O(N * kept), fine for the few thousand detections of a field.
    """
    n = len(det)
    if n == 0 or min_dist <= 0:
        return det
    order = np.argsort(-det.conf, kind="stable")
    xy = det.xy[order]
    alive = np.ones(n, bool)
    keep = []
    d2 = min_dist * min_dist
    for i in range(n):
        if not alive[i]:
            continue
        keep.append(i)
        dist2 = np.sum((xy[i + 1 :] - xy[i]) ** 2, axis=1)
        alive[i + 1 :] &= dist2 >= d2
    idx = order[np.asarray(keep, int)]
    return Detections(det.xy[idx], det.conf[idx])
