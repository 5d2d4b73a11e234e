"""A kinematic car for the tests: it drives a mission polyline with pure pursuit (issue 17).

Frames: px of the mask (x = column, y = row, pixel i's centre at i + 0.5). The car is a point
on its rear axle with heading theta; each step it drives ``step`` px on the arc of the
curvature pure pursuit asks for (2 sin(alpha) / d towards the point ``lookahead`` px ahead on
the path), clipped to 1 / R, so its trajectory is what a car of turning radius R can drive.
Pieces driven in reverse (cusps) are followed with the heading turned round.

Measures: the trajectory's smallest distance to a row pixel's square (its edges), exact; the
largest curvature the path asked for (before clipping: above 1 / R the car cannot follow);
the largest distance from the car to the path; and how often each lane was driven end to end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class Drive:
    xy: np.ndarray  # (K, 2) the car's positions, px
    max_curvature: float  # 1/px, the largest |curvature| pure pursuit asked for
    max_tracking_error: float  # px, the largest distance from the car to the path


def _resample(xy: np.ndarray, step: float) -> np.ndarray:
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.linspace(0.0, s[-1], max(int(np.ceil(s[-1] / step)), 1) + 1)
    return np.column_stack([np.interp(u, s, xy[:, 0]), np.interp(u, s, xy[:, 1])])


def pieces(xy: np.ndarray, reverse: np.ndarray | None):
    """(polyline, driven in reverse) pieces split at the cusps."""
    if reverse is None or len(xy) < 2:
        return [(xy, False)]
    seg_rev = np.asarray(reverse, bool)[1:]  # segment i -> i + 1 driven in reverse
    out, start = [], 0
    for i in range(1, len(seg_rev) + 1):
        if i == len(seg_rev) or seg_rev[i] != seg_rev[start]:
            out.append((xy[start : i + 1], bool(seg_rev[start])))
            start = i
    return out


def drive(path: np.ndarray, radius: float, reverse: np.ndarray | None = None,
          lookahead: float | None = None, step: float = 0.2) -> Drive:
    """Drive the polyline ``path`` (M, 2) px with a car of turning radius ``radius`` px
    (0: it pivots, and drives the polyline itself). reverse (M,) bool: vertex i is reached
    in reverse."""
    path = np.asarray(path, float)
    if radius <= 0:
        return Drive(_resample(path, step), 0.0, 0.0)
    ld = lookahead if lookahead is not None else max(0.5 * radius, 4 * step)
    d0 = path[1] - path[0]
    theta = float(np.arctan2(d0[1], d0[0]))
    pos = path[0].copy()
    traj, kmax, err = [pos.copy()], 0.0, 0.0
    for piece, rev in pieces(path, reverse):
        dense = _resample(piece, step / 2)
        s_at = 0  # index of the car's projection on ``dense``
        heading = theta + np.pi if rev else theta
        for _ in range(int(4 * len(dense)) + 100):
            target_i = min(s_at + int(np.ceil(ld / (step / 2))), len(dense) - 1)
            to = dense[target_i] - pos
            dist = float(np.hypot(*to))
            ahead = to[0] * np.cos(heading) + to[1] * np.sin(heading)
            if target_i == len(dense) - 1 and (dist <= step or ahead <= 0):
                break  # at the piece's end, or past it
            alpha = np.arctan2(to[1], to[0]) - heading
            kappa = 2 * np.sin(alpha) / max(dist, 1e-9)
            kmax = max(kmax, abs(kappa))
            kappa = float(np.clip(kappa, -1 / radius, 1 / radius))
            dphi = kappa * step
            if abs(dphi) < 1e-12:
                pos = pos + step * np.array([np.cos(heading), np.sin(heading)])
            else:
                r = 1 / kappa
                pos = pos + r * np.array([np.sin(heading + dphi) - np.sin(heading),
                                          -np.cos(heading + dphi) + np.cos(heading)])
            heading += dphi
            window = dense[s_at : target_i + 1]
            d = np.hypot(*(window - pos).T)
            s_at += int(np.argmin(d))
            err = max(err, float(d.min()))
            traj.append(pos.copy())
        theta = heading - np.pi if rev else heading
    return Drive(np.array(traj), kmax, err)


def row_edge_distance(xy: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Exact distance (K,) px from each point to the nearest row pixel's square."""
    ry, rx = np.nonzero(rows)
    centres = np.column_stack([rx + 0.5, ry + 0.5])
    tree = cKDTree(centres)
    k = min(32, len(centres))
    dc, idx = tree.query(xy, k=k)
    dc, idx = dc.reshape(len(xy), k), idx.reshape(len(xy), k)
    g = np.maximum(np.abs(xy[:, None, :] - centres[idx]) - 0.5, 0.0)
    best = np.hypot(g[..., 0], g[..., 1]).min(axis=1)
    # a square's distance is at least its centre's minus sqrt(2)/2: the k nearest suffice
    assert k == len(centres) or (dc[:, -1] - np.sqrt(0.5) > best).all()
    return best


def lane_passes(traj: np.ndarray, centre_lines: list[np.ndarray], spacing: float) -> np.ndarray:
    """For each lane (its centre line, (K, 2) px), how many times the trajectory drove it
    end to end: every sample of the lane's centre line within a quarter spacing of the
    trajectory, and the number of separate visits to the lane's middle; 0 when some of
    the lane was missed."""
    tree = cKDTree(traj)
    out = []
    for line in centre_lines:
        dense = _resample(line, 1.0)
        d, _ = tree.query(dense)
        if d.max() > spacing / 4:
            out.append(0)
            continue
        mid = dense[len(dense) // 2]
        near = np.hypot(*(traj - mid).T) <= spacing / 4
        out.append(int(np.count_nonzero(near[1:] & ~near[:-1]) + near[0]))
    return np.array(out)
