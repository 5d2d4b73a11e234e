"""Preview pictures of a field: rows, border, A/B waypoints, a path and its order.

Frames: every coordinate is in px of the given mask (continuous: the centre of pixel (i, j) is
(i + 0.5, j + 0.5)), whichever frame that mask is in (net px or src px).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import OutputError

BACKGROUND = (255, 255, 255)
ROW = (40, 40, 40)
BORDER = (0, 150, 60)
PATH = (255, 140, 0)
GROUP_COLOURS = ((220, 30, 40), (30, 90, 230))  # A red, B blue (RGB)
TEXT = (20, 20, 20)
LEFT_OUT = (220, 0, 0)  # lanes left out, dashed (as the left_out layer in QGIS)
DASH_PX = 6.0


def render_preview(
    mask: np.ndarray,
    waypoints: np.ndarray | None = None,
    groups: np.ndarray | None = None,
    path: np.ndarray | None = None,
    order: np.ndarray | None = None,
    border: np.ndarray | None = None,
    left_out: list[np.ndarray] | None = None,
) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of a field.

    mask: (H, W) bool, True = row. waypoints: (N, 2) px; groups: (N,) int, 0 = A, 1 = B
    (None: all drawn in the A colour). path: (M, 2) px polyline. order: (N,) int printed beside
    each waypoint. border: (K, 2) px closed polygon. left_out: the lanes left out, each a (K, 2)
    px polyline (its ends), drawn red and dashed.
    """
    import cv2

    mask = np.asarray(mask, bool)
    h, w = mask.shape
    img = np.empty((h, w, 3), np.uint8)
    img[:] = BACKGROUND
    img[mask] = ROW
    scale = max(1.0, min(h, w) / 800.0)
    line = max(1, int(round(scale)))
    if border is not None and len(border) >= 3:
        cv2.polylines(img, [cv2_fixed_point(border)], True, BORDER, line, cv2.LINE_AA, shift=4)
    if path is not None and len(path) >= 2:
        cv2.polylines(img, [cv2_fixed_point(path)], False, PATH, 2 * line, cv2.LINE_AA, shift=4)
    for lane in left_out or []:
        lane = np.asarray(lane, float).reshape(-1, 2)
        if len(lane) < 2:
            continue
        # dashes of DASH_PX along the whole line (a corridor line has many short segments)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(lane, axis=0).T))])
        ticks = np.arange(0.0, s[-1] + DASH_PX, DASH_PX)
        pts = np.stack([np.interp(ticks, s, lane[:, 0]), np.interp(ticks, s, lane[:, 1])], axis=1)
        for k in range(0, len(pts) - 1, 2):
            cv2.polylines(img, [cv2_fixed_point(pts[k:k + 2])], False, LEFT_OUT, 2 * line, cv2.LINE_AA, shift=4)
    if waypoints is not None and len(waypoints):
        xy = np.asarray(waypoints, float).reshape(-1, 2)
        grp = np.zeros(len(xy), int) if groups is None else np.asarray(groups, int)
        radius = int(round(4 * scale))
        for (x, y), g in zip(cv2_fixed_point(xy).reshape(-1, 2).tolist(), grp.tolist()):
            colour = GROUP_COLOURS[g % 2]
            cv2.circle(img, (x, y), radius * 16, colour, -1, cv2.LINE_AA, shift=4)
            cv2.circle(img, (x, y), radius * 16, (255, 255, 255), 1, cv2.LINE_AA, shift=4)
        if order is not None:
            for (x, y), k in zip(xy.tolist(), np.asarray(order).tolist()):
                org = (int(x + radius + 1), int(y - radius - 1))
                cv2.putText(img, str(k), org, cv2.FONT_HERSHEY_SIMPLEX, 0.35 * scale, TEXT, line, cv2.LINE_AA)
    return img


def save_png(path: Path | str, image: np.ndarray, overwrite: bool = False) -> None:
    """Write an (H, W, 3) RGB uint8 image as PNG, atomically."""
    import cv2

    ok, data = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))
    if not ok:
        raise OutputError(f"cannot encode {path}")
    with atomic_path(path, overwrite) as tmp:
        tmp.write_bytes(data.tobytes())


def cv2_fixed_point(xy: np.ndarray) -> np.ndarray:
    """Continuous px -> OpenCV's 4-bit fixed point pixel indices, shaped for polylines."""
    return np.round((np.asarray(xy, float) - 0.5) * 16).astype(np.int32).reshape(-1, 1, 2)
