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
# lanes left out, dashed: magenta, told apart from the A waypoints' red (they looked one colour,
# and a field of many lanes left out was one red carpet; a QA review)
LEFT_OUT = (200, 0, 200)
DASH_PX = 6.0
MIN_SIDE_PX = 800  # a smaller picture is drawn larger (whole px), so its rows and labels read
LEGEND = (("path", PATH), ("A: lane entry", GROUP_COLOURS[0]), ("B: lane exit", GROUP_COLOURS[1]),
          ("lane left out", LEFT_OUT))


def render_preview(
    mask: np.ndarray,
    waypoints: np.ndarray | None = None,
    groups: np.ndarray | None = None,
    path: np.ndarray | None = None,
    order: np.ndarray | None = None,
    border: np.ndarray | None = None,
    left_out: list[np.ndarray] | None = None,
    left_out_ids: list[int] | None = None,
    title: str | None = None,
    min_side: int = 0,
) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of a field.

    mask: (H, W) bool, True = row. waypoints: (N, 2) px; groups: (N,) int, 0 = A, 1 = B
    (None: all drawn in the A colour). path: (M, 2) px polyline. order: (N,) int printed beside
    each waypoint (``deepway plan``: its lane id, as the messages name lanes). border: (K, 2) px
    closed polygon. left_out: the lanes left out, each a (K, 2) px polyline (its ends), drawn
    magenta and dashed, labelled "lane N" with ``left_out_ids``. title: a line above the
    picture (with a legend of the colours) when given. min_side: a mask under this many px a
    side is drawn a whole number of times larger (``deepway plan``: MIN_SIDE_PX); 0: as it is.
    """
    import cv2

    mask = np.asarray(mask, bool)
    k = max(1, int(np.ceil(min_side / max(1, min(mask.shape)))))
    if k > 1:  # every coordinate scaled alike (continuous px: x k)
        mask = mask.repeat(k, axis=0).repeat(k, axis=1)
        waypoints = None if waypoints is None else np.asarray(waypoints, float) * k
        path = None if path is None else np.asarray(path, float) * k
        border = None if border is None else np.asarray(border, float) * k
        left_out = None if left_out is None else [np.asarray(x, float) * k for x in left_out]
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
        for j in range(0, len(pts) - 1, 2):
            cv2.polylines(img, [cv2_fixed_point(pts[j:j + 2])], False, LEFT_OUT, 2 * line, cv2.LINE_AA, shift=4)
    if waypoints is not None and len(waypoints):
        xy = np.asarray(waypoints, float).reshape(-1, 2)
        grp = np.zeros(len(xy), int) if groups is None else np.asarray(groups, int)
        radius = int(round(4 * scale))
        for (x, y), g in zip(cv2_fixed_point(xy).reshape(-1, 2).tolist(), grp.tolist()):
            colour = GROUP_COLOURS[g % 2]
            cv2.circle(img, (x, y), radius * 16, colour, -1, cv2.LINE_AA, shift=4)
            cv2.circle(img, (x, y), radius * 16, (255, 255, 255), 1, cv2.LINE_AA, shift=4)
        if order is not None:
            for (x, y), n in zip(xy.tolist(), np.asarray(order).tolist()):
                org = (int(x + radius + 1), int(y - radius - 1))
                cv2.putText(img, str(n), org, cv2.FONT_HERSHEY_SIMPLEX, 0.35 * scale, TEXT, line, cv2.LINE_AA)
    for lane, n in zip(left_out or [], left_out_ids or []):
        lane = np.asarray(lane, float).reshape(-1, 2)
        if len(lane):
            x, y = lane[len(lane) // 2]
            cv2.putText(img, f"lane {n}", (int(x) + 3, int(y)), cv2.FONT_HERSHEY_SIMPLEX, 0.4 * scale, LEFT_OUT,
                        line, cv2.LINE_AA)
    if title is not None:
        img = _with_legend(img, title, scale, line)
    return img


def _with_legend(img: np.ndarray, title: str, scale: float, line: int) -> np.ndarray:
    """``img`` under a white strip holding ``title`` and the legend of the colours."""
    import cv2

    font, size = cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale
    step = int(round(22 * scale))
    width = img.shape[1]
    places, x, y = [], step // 3, 2 * step  # each legend item's place, on as many lines as it takes
    for name, colour in LEGEND:
        item = step + step // 4 + cv2.getTextSize(name, font, 0.8 * size, line)[0][0]
        if x > step // 3 and x + item > width:
            x, y = step // 3, y + step
        places.append((name, colour, x, y))
        x += item + step
    strip = np.empty((y + step // 2, width, 3), np.uint8)
    strip[:] = BACKGROUND
    cv2.putText(strip, title, (step // 3, step), font, size, TEXT, line, cv2.LINE_AA)
    for name, colour, x, y in places:
        cv2.line(strip, (x, y - step // 4), (x + step, y - step // 4), colour, 3 * line, cv2.LINE_AA)
        cv2.putText(strip, name, (x + step + step // 4, y), font, 0.8 * size, TEXT, line, cv2.LINE_AA)
    return np.vstack([strip, img])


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
