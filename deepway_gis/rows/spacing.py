"""Stage ``scale``: row spacing from the mask, resampling to the network's scale, tiles.

Frames: masks given here are in ``src px`` (or any grid, the functions do not care);
``resample_mask(mask, factor)`` returns a mask in ``net px`` with, in continuous coordinates
(pixel centre at index + 0.5), ``net = src * factor`` exactly (``georef.NetGrid`` with
``scale = factor``). Tiles and merged detections are in the frame of the grid they cut.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from rasterio.windows import Window

from ..field import raster as field
from ..config import Config
from ..errors import InputError
from .direction import normal_angle, tensor_products
from ..types import FieldInfo, RowSpacing
from .scale import resample_mask

MIN_SPACING_PX = 2.5  # below this the rows touch: nothing periodic is left to measure
MIN_GAPS = 3  # a row spacing needs a few neighbouring rows
# Smoothing of the local row direction on curved rows, in spacings; the public curved test
# set's accuracy is the same from 0.75 to 3 (measured).
CURVE_SIGMA_SPACINGS = 1.5
# Rows farther apart than MEASURE_MAX_PX are measured again at MEASURE_PX (about the public
# sets' and the training fields' median spacing, 11-16 px), ``estimate_row_spacing``
MEASURE_PX = 16.0
MEASURE_MAX_PX = 24.0
# A larger mask is measured first on a copy shrunk to this side, when its rows are still this
# far apart there (the shrink would merge finer rows)
PRESHRINK_PX = 2048
PRESHRINK_MIN_SPACING_PX = 8.0


def _crop_window(occ: np.ndarray, side: int) -> tuple[slice, slice]:
    """The bounding box of the occupied pixels, or the ``side`` x ``side`` window in it that
    holds the most occupied pixels (searched on a grid of stride side / 4)."""
    rows = np.flatnonzero(occ.any(axis=1))
    cols = np.flatnonzero(occ.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    if r1 - r0 <= side and c1 - c0 <= side:
        return slice(r0, r1), slice(c0, c1)
    sub = occ[r0:r1, c0:c1]
    # OpenCV's integral image (its zero row and column first): on a 2048 px mask 2 ms against
    # numpy's cumulative sums' 108; int32 counts while they fit
    depth = cv2.CV_32S if sub.size < 2**31 else cv2.CV_64F
    integral = cv2.integral(np.ascontiguousarray(sub, np.uint8), sdepth=depth)
    hs, ws = min(side, sub.shape[0]), min(side, sub.shape[1])
    step = max(1, side // 4)
    ys = np.unique(np.r_[np.arange(0, sub.shape[0] - hs + 1, step), sub.shape[0] - hs])
    xs = np.unique(np.r_[np.arange(0, sub.shape[1] - ws + 1, step), sub.shape[1] - ws])
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    counts = integral[yy + hs, xx + ws] - integral[yy, xx + ws] - integral[yy + hs, xx] + integral[yy, xx]
    iy, ix = np.unravel_index(np.argmax(counts), counts.shape)
    y0, x0 = r0 + ys[iy], c0 + xs[ix]
    return slice(y0, y0 + hs), slice(x0, x0 + ws)


def _scan_gaps(
    occ: np.ndarray, normal: np.ndarray, step: float = 0.5, line_every: float = 4.0
) -> tuple[np.ndarray, np.ndarray]:
    """Distances between consecutive row crossings along scan lines across the rows.

    Lines run along ``normal`` through the whole window, one every ``line_every`` px along
    the rows; each line is sampled every ``step`` px (nearest pixel) and every run of
    occupied samples is one row crossing, at the run's centre. Returns the distances (px)
    and the (x, y) window px of the middle of each.
    """
    h, w = occ.shape
    d = np.array([-normal[1], normal[0]])
    half = 0.5 * math.hypot(h, w)
    centre = np.array([w / 2.0, h / 2.0])
    s = np.arange(-half, half, line_every)
    t = np.arange(-half, half, step)
    # cv2.remap's nearest sampling takes pixel index round(x - 0.5) = floor(x): the pixel
    # holding the continuous coordinate x.
    x = (centre[0] - 0.5 + s[:, None] * d[0] + t[None, :] * normal[0]).astype(np.float32)
    y = (centre[1] - 0.5 + s[:, None] * d[1] + t[None, :] * normal[1]).astype(np.float32)
    v = cv2.remap(occ.view(np.uint8), x, y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    # where each line enters (up) and leaves (down) a run of row samples: one pass over the
    # changes, which alternate up, down along a line (both ends are background)
    n_t = v.shape[1] + 1
    padded = np.zeros((v.shape[0], n_t + 1), np.uint8)
    padded[:, 1:-1] = v
    changes = np.flatnonzero(padded[:, 1:] != padded[:, :-1])
    line_up, t_up = np.divmod(changes[0::2], n_t)
    t_down = changes[1::2] % n_t
    tc = -half + 0.5 * (t_up + t_down - 1) * step
    same_line = line_up[1:] == line_up[:-1]
    gaps = np.diff(tc)[same_line]
    tm = 0.5 * (tc[1:] + tc[:-1])[same_line]
    sm = s[line_up[1:][same_line]]
    mid = centre + sm[:, None] * d + tm[:, None] * normal
    return gaps, mid


def _local_normal_angle(products, sigma: float, xy: np.ndarray) -> np.ndarray:
    """Angle across the rows at window px ``xy`` (N, 2), from the structure tensor smoothed
    with a Gaussian of ``sigma`` px (computed on blocks of sigma / 3 px to stay cheap)."""
    h, w = products[0].shape
    block = max(1, int(sigma / 3))
    sw, sh = max(1, w // block), max(1, h // block)
    smooth = [cv2.GaussianBlur(cv2.resize(g, (sw, sh), interpolation=cv2.INTER_AREA), (0, 0), sigma / block)
              for g in products]
    bx = np.clip((xy[:, 0] * sw / w).astype(int), 0, sw - 1)
    by = np.clip((xy[:, 1] * sh / h).astype(int), 0, sh - 1)
    return normal_angle(*(g[by, bx] for g in smooth))


def _spectral_normal_angle(win: np.ndarray, spacing: float, guess: float) -> float:
    """Angle across the rows from the power spectrum, near the frequency 1 / spacing.

    The structure tensor of thin digital lines leans towards the axes by a few degrees; the
    spectrum's peak does not. Power-weighted mean of the doubled angle over the bins within
    +-15 % of 1 / spacing holding at least half the peak power; ``guess`` when none does.
    """
    h, w = win.shape
    f = win.astype(np.float32)
    f -= f.mean()
    f *= np.outer(np.hanning(h), np.hanning(w)).astype(np.float32)
    ph, pw = cv2.getOptimalDFTSize(h), cv2.getOptimalDFTSize(w)
    f = cv2.copyMakeBorder(f, 0, ph - h, 0, pw - w, cv2.BORDER_CONSTANT, value=0)
    spec = cv2.dft(f, flags=cv2.DFT_COMPLEX_OUTPUT)[:, : pw // 2 + 1]
    # only the bins that can lie in the ring (|fx|, |fy| <= 1.15 / spacing): the same bins,
    # in the same order, as over the whole spectrum (3-4 ms less on an 800 px window)
    reach = 1.15 / spacing * (1.0 + 1e-9)
    fy_all, fx_all = np.fft.fftfreq(ph), np.fft.rfftfreq(pw)
    rows, cols = np.flatnonzero(np.abs(fy_all) <= reach), np.flatnonzero(fx_all <= reach)
    fy, fx = fy_all[rows][:, None], fx_all[cols][None, :]
    ring = np.abs(np.hypot(fx, fy) * spacing - 1.0) <= 0.15
    if not ring.any():
        return guess
    sub = spec[rows][:, cols]
    power = sub[..., 0] ** 2 + sub[..., 1] ** 2
    p_ring = np.where(ring, power, 0.0)
    if p_ring.max() == 0.0:  # every bin of the spectrum "strong", all of weight 0: atan2(0, 0)
        return 0.0
    strong = p_ring >= 0.5 * p_ring.max()
    yy, xx = np.nonzero(strong)
    ang2 = 2.0 * np.arctan2(fy[yy, 0], fx[0, xx])
    wgt = p_ring[yy, xx]
    return float(0.5 * math.atan2(np.sum(wgt * np.sin(ang2)), np.sum(wgt * np.cos(ang2))))


def estimate_row_spacing(mask: np.ndarray, max_px: int = 1024) -> RowSpacing:
    """Row spacing and direction of an occupancy mask, from the mask alone, the same in
    metres whatever the mask's resolution (issue 15).

    mask: (H, W) bool, True = occupied (rows), in any pixel grid; the result is in that grid.
    max_px: the largest window side analysed (``measure_row_spacing``).

    Rows found more than MEASURE_MAX_PX apart are measured again on the mask shrunk (max
    rule, ``resample_mask``) so they are MEASURE_PX apart: a fine mask is then measured in
    the same detail, and over the same ground, as a coarse one (at full resolution the
    ``max_px`` window of a 0.03 m/px mask holds a corner of the field; a curved field's
    spacing changes across it). A mask larger than PRESHRINK_PX a side is first shrunk to it
    (max rule) and measured there when its rows stay at least PRESHRINK_MIN_SPACING_PX apart,
    so a 0.03 m/px mask costs about what its 0.24 m/px version costs.
    """
    occ = np.asarray(mask, bool)
    pre = 1.0
    first = None
    if max(occ.shape) > PRESHRINK_PX:
        pre = PRESHRINK_PX / max(occ.shape)
        small = resample_mask(occ, pre)
        try:
            first = measure_row_spacing(small, max_px)
        except InputError:
            first = None
        if first is not None and first.spacing_px >= PRESHRINK_MIN_SPACING_PX:
            occ = small
        else:
            pre, first = 1.0, None
    first = first or measure_row_spacing(occ, max_px)
    if first.spacing_px > MEASURE_MAX_PX:
        factor = MEASURE_PX / first.spacing_px
        try:
            first = measure_row_spacing(resample_mask(occ, factor), max_px)
        except InputError:
            factor = 1.0
        first = RowSpacing(first.spacing_px / factor, first.angle, first.quality)
    return RowSpacing(first.spacing_px / pre, first.angle, first.quality)


def measure_row_spacing(mask: np.ndarray, max_px: int = 1024) -> RowSpacing:
    """Row spacing and direction of an occupancy mask at its own resolution.

    mask: (H, W) bool, True = occupied (rows), in any pixel grid; the result is in that grid.
    max_px: the largest window side analysed; a larger mask is analysed on the ``max_px``
    square window with the most occupied pixels (spacing is a local property).

    Method: the structure tensor of the mask gives the direction across the rows (the rows'
    long edges dominate the gradients). Scan lines across the rows find every row crossing;
    the distance between consecutive crossings on a line is one spacing (two or more where a
    row has a hole or the field has a gap: the median ignores those). On curved rows each
    distance is corrected to the local normal (the tensor smoothed over a few spacings):
    d * cos(local normal - scan direction). The estimate is the mean of the distances within
    +-20 % of their median. The rows' angle is then refined on the power spectrum near the
    frequency 1 / spacing. ``quality`` is the share of distances within +-15 % of the
    estimate (1 = perfectly regular rows). Measured on 100 masks of each public dataset
    against waypoint ground truth: median error 2.2 % (satellite), 1.7 % (straight), 3.7 %
    (curved); 92 %, 92 %, 70 % of the masks within 5 %.
    """
    occ = np.asarray(mask, bool)
    if occ.ndim != 2 or not occ.any():
        raise InputError("cannot estimate the row spacing: the mask has no occupied pixels")
    rs, cs = _crop_window(occ, max_px)
    win = occ[rs, cs]
    h, w = win.shape
    if max(h, w) < 4 * MIN_SPACING_PX:
        raise InputError(f"cannot estimate the row spacing: the occupied area is only {w} x {h} px")
    products = tensor_products(win)
    theta = float(normal_angle(*(float(g.sum()) for g in products)))
    normal = np.array([math.cos(theta), math.sin(theta)])
    gaps, mid = _scan_gaps(win, normal)
    keep = gaps >= MIN_SPACING_PX
    gaps, mid = gaps[keep], mid[keep]
    if len(gaps) < MIN_GAPS:
        # (MIN_GAPS lanes crossed over all scan lines: it said "fewer than 4 parallel rows",
        # while 2 rows are measured; a QA review)
        raise InputError("cannot estimate the row spacing: the mask shows fewer than two parallel rows "
                         "to measure between (deepway plan takes it as --row-spacing M)")
    coarse = float(np.median(gaps))
    local = _local_normal_angle(products, CURVE_SIGMA_SPACINGS * coarse, mid)
    gaps = gaps * np.abs(np.cos(local - theta))
    med = float(np.median(gaps))
    near = np.abs(gaps - med) <= 0.2 * med
    spacing = float(gaps[near].mean())
    theta = _spectral_normal_angle(win, spacing, theta)
    quality = float(np.mean(np.abs(gaps - spacing) <= 0.15 * spacing))
    # Rows run perpendicular to the normal; angle in [-pi/2, pi/2), image frame (y down).
    angle = (theta + math.pi) % math.pi - math.pi / 2
    return RowSpacing(spacing_px=spacing, angle=float(angle), quality=quality)


def row_spacing_m(info: FieldInfo, spacing: RowSpacing) -> float:
    """A row spacing measured in src px, in metres on the ground (across the rows)."""
    return spacing.spacing_px * info.metres_per_px(spacing.angle + math.pi / 2)


def given_row_spacing(info: FieldInfo, estimated: RowSpacing, config: Config) -> RowSpacing:
    """The row spacing every stage uses (src px): ``--row-spacing`` (config.row_spacing_m,
    metres across the estimated direction) when given, else the estimate."""
    if config.row_spacing_m is None:
        return estimated
    across = info.metres_per_px(estimated.angle + math.pi / 2)
    return RowSpacing(config.row_spacing_m / across, estimated.angle, 1.0)


def estimate_field_row_spacing(info: FieldInfo, max_px: int = 1024) -> RowSpacing:
    """Row spacing of a whole field, in src px, with bounded reads.

    A field up to ``max_px`` a side is read whole. A larger one is first read decimated
    (max rule) to find where the rows are densest, then the ``max_px`` square around that
    place is read at full resolution and measured (spacing is a local property). If that
    window holds too few rows (very coarse rows), the decimated read is measured instead
    and scaled back to src px. Rows more than MEASURE_MAX_PX apart are then measured again
    on the whole field read decimated so they are MEASURE_PX apart (as
    ``estimate_row_spacing``).
    """
    est = _field_row_spacing(info, max_px)
    if est.spacing_px <= MEASURE_MAX_PX:
        return est
    # rows far apart in src px (a fine raster): the whole field read decimated (max rule,
    # as the pipeline reads it) so they are MEASURE_PX apart, measured over the same ground
    ratio = est.spacing_px / MEASURE_PX
    occ, valid = field.read_mask(info, ratio=ratio)
    try:
        again = measure_row_spacing(occ & valid, max_px=max_px)
    except InputError:
        return est
    return RowSpacing(again.spacing_px * ratio, again.angle, again.quality)


def _field_row_spacing(info: FieldInfo, max_px: int) -> RowSpacing:
    """``estimate_field_row_spacing``'s first measure, at the raster's resolution."""
    if max(info.width, info.height) <= max_px:
        occ, _ = field.read_mask(info)
        return measure_row_spacing(occ, max_px=max_px)
    shape = field.sample_shape(info, max_px)
    coarse, _ = field.read_mask(info, out_shape=shape)
    if not coarse.any():
        raise InputError(f"{info.path}: has no occupied pixels")
    ratio = info.width / shape[1]
    rs, cs = _crop_window(coarse, max(1, int(max_px / ratio)))
    cx = int(((cs.start + cs.stop) / 2) * ratio)
    cy = int(((rs.start + rs.stop) / 2) * info.height / shape[0])
    ww, wh = min(max_px, info.width), min(max_px, info.height)
    c0 = min(max(0, cx - ww // 2), info.width - ww)
    r0 = min(max(0, cy - wh // 2), info.height - wh)
    occ, _ = field.read_mask(info, window=Window(c0, r0, ww, wh))
    try:
        return measure_row_spacing(occ, max_px=max_px)
    except InputError:
        est = measure_row_spacing(coarse, max_px=max_px)
        return RowSpacing(est.spacing_px * ratio, est.angle, est.quality)


def measured_spacing_px(mask: np.ndarray) -> float | None:
    """The row spacing (px) of ``mask`` by ``estimate_row_spacing``, None when it has too few
    rows to measure (the ordering and the row map fall back on their own defaults then)."""
    try:
        return estimate_row_spacing(mask).spacing_px
    except InputError:
        return None
