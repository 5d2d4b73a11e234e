"""Row direction: the one implementation of the rows' angle, global and local.

Every stage that needs the direction of the rows uses this module: the ordering (global angle,
local directions at waypoints), the placement measurements and the spacing estimator (their
structure tensor). Frames: the pixel frame of the mask given (``net px`` in the pipeline), x =
column, y = row, pixel centres at +0.5; angles are radians from +x towards +y, modulo pi.

1. ``row_angle``: progressive probabilistic Hough transform; the orientations of the segments
   are averaged as doubled angles weighted by length (a mean modulo pi). When it fails (few or
   inconsistent segments, or far from the structure tensor, as on dense rows where Hough
   finds lines across the rows) the structure tensor of the whole mask gives the angle.
2. ``RowDirections``: the direction where each point is, from the same tensor smoothed over a
   few row spacings, so rows that bend are followed.
3. ``tensor_products``, ``normal_angle``, ``tensor_integrals``, ``row_directions``: the
   structure tensor terms, and the direction over a window, for the spacing estimator and the
   placement measurements.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..config import DEFAULT, Config

MIN_COHERENCE = 0.3  # below this resultant length of doubled angles, Hough has failed


MAX_DISAGREE = np.radians(10.0)  # Hough farther than this from a coherent tensor has failed


DEFAULT_SPACING_PX = 10.0  # used only when neither the mask nor the waypoints give a spacing


TENSOR_SIGMA_SPACINGS = 2.0  # smoothing of the local structure tensor, in row spacings


TENSOR_SCALE = 4  # the smoothed tensor is kept at 1/4 resolution


HOUGH_SAMPLE = 0.25  # fraction of the row pixels given to the Hough transform (speed)


def hough_segments(mask: np.ndarray, config: Config = DEFAULT) -> np.ndarray:
    """Line segments of the rows, (K, 4) float [x1, y1, x2, y2] in the mask's pixel frame.

    The transform sees a fixed pseudo-random HOUGH_SAMPLE of the row pixels: the votes of a
    row are still far above the threshold and the gaps this leaves are far below
    ``hough_max_gap_px``, at a quarter of the cost.
    """
    mask = np.asarray(mask, bool)
    keep = np.random.default_rng(0).random(mask.shape) < HOUGH_SAMPLE
    img = (mask & keep).astype(np.uint8) * 255
    diag = float(np.hypot(*img.shape))
    lines = cv2.HoughLinesP(
        img,
        1.0,
        np.pi / 180.0,
        config.hough_threshold,
        minLineLength=config.hough_min_line_frac * diag,
        maxLineGap=config.hough_max_gap_px,
    )
    return as_segments(lines)


def as_segments(lines: np.ndarray | None) -> np.ndarray:
    """Normalise what ``cv2.HoughLinesP`` returns to (K, 4) float.

    OpenCV 4.x returns (K, 1, 4) or None when nothing is found; OpenCV 5 returns (K, 4) and
    (0, 4). Any of these (and (1, K, 4)) gives (K, 4).
    """
    if lines is None:
        return np.zeros((0, 4), float)
    return np.asarray(lines, float).reshape(-1, 4)


def _doubled_mean(angles: np.ndarray, weights: np.ndarray) -> tuple[float, float]:
    """Mean of angles modulo pi, and the resultant length in [0, 1] (1 = all parallel)."""
    total = float(np.sum(weights))
    if total <= 0:
        return 0.0, 0.0
    c = float(np.sum(weights * np.cos(2 * angles)))
    s = float(np.sum(weights * np.sin(2 * angles)))
    return float(np.mod(0.5 * np.arctan2(s, c), np.pi)), float(np.hypot(c, s) / total)


def tensor_products(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel structure tensor terms (jxx, jxy, jyy) = (gx^2, gx gy, gy^2) of a mask, from
    its Sobel gradients (no pre-blur). The structure tensor of every stage starts here."""
    f = np.asarray(mask).astype(np.float32)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1)
    return gx * gx, gx * gy, gy * gy


def normal_angle(jxx, jxy, jyy):
    """Angle across the rows (the dominant gradient direction) from structure tensor terms,
    radians in (-pi/2, pi/2]."""
    return 0.5 * np.arctan2(2 * jxy, jxx - jyy)


def gradients(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sobel gradients (x, y) of the mask blurred by a 1 px Gaussian (structure tensor input)."""
    img = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 1.0)
    return cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)


def _tensor_angle(jxx, jxy, jyy) -> np.ndarray:
    """Row direction from structure tensor components: normal to the dominant gradient."""
    return np.mod(normal_angle(jxx, jxy, jyy) + np.pi / 2, np.pi)


def row_angle(mask: np.ndarray, config: Config = DEFAULT, grads: tuple | None = None) -> float | None:
    """Global row direction in radians [0, pi), or None when the mask holds no rows.

    Hough segments averaged as doubled angles, weighted by length (paper). The structure
    tensor of the whole mask (summed gradient products, no tuning) checks it: Hough has failed
    when it finds fewer than three segments, when they disagree (resultant length below
    MIN_COHERENCE), or when it is more than MAX_DISAGREE from a coherent tensor (dense rows
    give Hough long lines across the rows); the tensor's angle is used then. grads: the
    mask's ``gradients`` when already computed.
    """
    mask = np.asarray(mask, bool)
    if not mask.any():
        return None
    gx, gy = grads if grads is not None else gradients(mask)
    jxx, jxy, jyy = float(np.sum(gx * gx)), float(np.sum(gx * gy)), float(np.sum(gy * gy))
    tensor = float(_tensor_angle(jxx, jxy, jyy))
    tensor_coherence = np.hypot(jxx - jyy, 2 * jxy) / max(jxx + jyy, 1e-12)
    seg = hough_segments(mask, config)
    if len(seg) >= 3:
        d = seg[:, 2:] - seg[:, :2]
        angle, coherence = _doubled_mean(np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1]))
        off = abs(np.mod(angle - tensor + np.pi / 2, np.pi) - np.pi / 2)
        if coherence >= MIN_COHERENCE and (tensor_coherence < MIN_COHERENCE or off <= MAX_DISAGREE):
            return angle
    return tensor


class RowDirections:
    """Local row direction anywhere on a mask, from its structure tensor smoothed with a
    Gaussian of TENSOR_SIGMA_SPACINGS row spacings (so each point sees a few rows around it
    and bending rows are followed). The smoothed tensor is kept at 1/TENSOR_SCALE of the
    resolution: it varies slowly, and the blur is then cheap."""

    def __init__(self, mask: np.ndarray, spacing: float, grads: tuple | None = None):
        mask = np.asarray(mask, bool)
        gx, gy = grads if grads is not None else gradients(mask)
        h, w = mask.shape
        size = (max(1, w // TENSOR_SCALE), max(1, h // TENSOR_SCALE))
        sigma = max(TENSOR_SIGMA_SPACINGS * spacing / TENSOR_SCALE, 1.0)
        self.scale = (size[0] / w, size[1] / h)
        self.comps = [
            cv2.GaussianBlur(cv2.resize(a, size, interpolation=cv2.INTER_AREA), (0, 0), sigma)
            for a in (gx * gx, gx * gy, gy * gy)
        ]

    def angles(self, xy: np.ndarray) -> np.ndarray:
        """Row direction (radians, modulo pi) at each point xy (N, 2) of the mask's frame."""
        small = np.asarray(xy, float).reshape(-1, 2) * self.scale
        col, row = _cells(self.comps[0].shape, small)
        return _tensor_angle(*(c[row, col] for c in self.comps))

    def image(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) float32 row direction (radians, modulo pi) of every pixel of the mask's
        frame (its nearest pixel of the kept tensor, as ``angles`` reads it)."""
        cached = getattr(self, "_image", None)  # (the rows' closing and the lanes' both read it)
        if cached is not None and cached.shape == tuple(shape):
            return cached
        h, w = shape
        small = _tensor_angle(*self.comps).astype(np.float32)
        rr = np.minimum((np.arange(h) + 0.5) * self.scale[1], small.shape[0] - 1).astype(int)
        cc = np.minimum((np.arange(w) + 0.5) * self.scale[0], small.shape[1] - 1).astype(int)
        self._image = small[rr[:, None], cc[None, :]]
        self._image.flags.writeable = False
        return self._image


def _cells(shape: tuple[int, int], xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(col, row) integer indices of the pixels containing xy, clipped into the image."""
    h, w = shape
    col = np.clip(np.floor(xy[:, 0]).astype(int), 0, w - 1)
    row = np.clip(np.floor(xy[:, 1]).astype(int), 0, h - 1)
    return col, row


def _unit(angle) -> np.ndarray:
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def _spacing_from_points(xy: np.ndarray) -> float | None:
    if len(xy) < 3:
        return None
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def tensor_integrals(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integral images (H+1, W+1) of the structure tensor's gx*gx, gx*gy, gy*gy of a mask."""
    return tuple(cv2.integral(g, sdepth=cv2.CV_64F) for g in tensor_products(mask))


def row_directions(integrals, xy: np.ndarray, half_window: float) -> np.ndarray:
    """(N, 2) unit row directions (sign arbitrary) at points xy (N, 2) px of the mask.

    integrals: ``tensor_integrals(mask)``; the tensor is summed over the square of half side
    ``half_window`` px around each point (the cost does not grow with the window).
    """
    h, w = integrals[0].shape[0] - 1, integrals[0].shape[1] - 1
    r = max(int(round(half_window)), 1)
    col = np.floor(xy[:, 0]).astype(int)
    row = np.floor(xy[:, 1]).astype(int)
    c0, c1 = np.clip(col - r, 0, w), np.clip(col + r + 1, 0, w)
    r0, r1 = np.clip(row - r, 0, h), np.clip(row + r + 1, 0, h)
    jxx, jxy, jyy = (ii[r1, c1] - ii[r0, c1] - ii[r1, c0] + ii[r0, c0] for ii in integrals)
    across = normal_angle(jxx, jxy, jyy)
    return np.stack([-np.sin(across), np.cos(across)], axis=1)
