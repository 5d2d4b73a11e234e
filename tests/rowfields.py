"""Small row-crop fields drawn with OpenCV for the order / plan tests.

Every point is in the mask's pixel frame: x = column, y = row, continuous, the centre of pixel
index i at i + 0.5. Each field returns (mask, a_xy, b_xy): mask (H, W) bool, True = row;
a_xy / b_xy (L, 2) the two ends of each lane (between rows k and k + 1), lane k on row k.
"""

from __future__ import annotations

import cv2
import numpy as np

SHIFT = 4  # cv2 sub-pixel bits


def _pt(xy: np.ndarray) -> tuple[int, int]:
    """Continuous px -> cv2's fixed-point pixel coordinates (cv2 puts pixel i's centre at i)."""
    return tuple(int(v) for v in np.round((np.asarray(xy) - 0.5) * (1 << SHIFT)))


def straight_field(
    n_rows: int = 8,
    spacing: float = 12.0,
    length: float = 150.0,
    angle_deg: float = 0.0,
    size: int = 240,
    lengths: list[float] | None = None,
    out_px: float = 3.0,
    thickness: int = 2,
):
    """Parallel rows through the image centre at ``angle_deg``; ``lengths`` (one per row)
    shortens rows, which keep their start (so the A side stays aligned)."""
    mask = np.zeros((size, size), np.uint8)
    c = np.array([size / 2, size / 2])
    t = np.radians(angle_deg)
    u, n = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
    lengths = lengths or [length] * n_rows
    offs = (np.arange(n_rows) - (n_rows - 1) / 2) * spacing
    starts = [c + o * n - length / 2 * u for o in offs]
    ends = [s + lk * u for s, lk in zip(starts, lengths)]
    for s, e in zip(starts, ends):
        cv2.line(mask, _pt(s), _pt(e), 255, thickness, cv2.LINE_8, SHIFT)
    a, b = [], []
    for k in range(n_rows - 1):
        mid = c + 0.5 * (offs[k] + offs[k + 1]) * n
        a.append(mid - (length / 2 + out_px) * u)
        b.append(mid + (-length / 2 + min(lengths[k], lengths[k + 1]) + out_px) * u)
    return mask > 0, np.array(a), np.array(b)


def curved_field(
    n_rows: int = 8,
    spacing: float = 12.0,
    r0: float = 110.0,
    span_deg: tuple[float, float] = (180.0, 270.0),
    size: int = 300,
    out_px: float = 3.0,
):
    """Concentric arcs (contour-following rows: a quarter turn) around (size - 30, size - 30)."""
    mask = np.zeros((size, size), np.uint8)
    centre = np.array([size - 30.0, size - 30.0])
    radii = r0 + spacing * np.arange(n_rows)
    for r in radii:
        cv2.ellipse(mask, _pt(centre), (int(round(r * (1 << SHIFT))),) * 2, 0, span_deg[0], span_deg[1], 255, 2, cv2.LINE_8, SHIFT)
    a, b = [], []
    for k in range(n_rows - 1):
        r = 0.5 * (radii[k] + radii[k + 1])
        t0 = np.radians(span_deg[0]) - out_px / r
        t1 = np.radians(span_deg[1]) + out_px / r
        a.append(centre + r * np.array([np.cos(t0), np.sin(t0)]))
        b.append(centre + r * np.array([np.cos(t1), np.sin(t1)]))
    return mask > 0, np.array(a), np.array(b)


# Lanes the default plan drives on sample_fields/straight_utm32n.tif, of its 35: the others
# narrow to under the default 0.6 m robot (0.3 m from its centre line to the source rows'
# pixel edges on either side) and are left out (session 6).
SAMPLE_PLANNED = 33
SAMPLE_LEFT_OUT = 35 - SAMPLE_PLANNED
