"""Gaps in rows are not row ends: bridge short gaps along the rows before detection (issue 15).

Missing plants leave gaps of 1-4 m in a row; the network reads each gap's two sides as row
ends and the ordering splits the lane there. ``bridge_gaps`` closes every gap shorter than
``max_gap_px`` along the local row direction (a morphological closing with a line as long as
the gap, oriented along the rows around each pixel), so detection and ordering see whole
rows. It only adds occupied pixels: a path planned on the bridged mask never enters a real
row pixel (nor a bridged one, so it never cuts through a gap between two lanes). Longer gaps
(cross-row passages, headlands between blocks) stay as they are: real row ends.

Frames: everything in the px of the mask given (net px in the pipeline).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

# The local row direction is quantised into this many angles, and each pixel takes the
# closings of its own angle and its two neighbours' (so a bridge is not cut where the local
# direction flickers between two angles): the line is within 180 / N = 5 deg of the rows, and
# over a gap of 1.5 spacings it strays 0.13 spacings across, a thin row's width. With 12
# angles (15 deg apart) the drone sample's rows, 7.8 deg off the nearest angle and 2 px thick,
# kept 15 of their gaps as row ends (47 lanes for 32); with 36, none (32 lanes). Smoothed
# over this many row spacings (scale.CURVE_SIGMA_SPACINGS)
ANGLES = 36
DIRECTION_SIGMA_SPACINGS = 1.5


def line_kernel(length: float, angle: float) -> np.ndarray:
    """uint8 structuring element: a 1 px line of ``length`` px centred on the kernel, at
    ``angle`` (radians from +x towards +y)."""
    r = max(1, math.ceil(length / 2))
    k = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
    dx, dy = 0.5 * length * math.cos(angle), 0.5 * length * math.sin(angle)
    cv2.line(k, (round(r - dx), round(r - dy)), (round(r + dx), round(r + dy)), 1, 1, cv2.LINE_8)
    return k


def row_direction(mask: np.ndarray, spacing_px: float) -> np.ndarray:
    """(H, W) float: the rows' direction around each pixel, radians in [0, pi), from the
    mask's structure tensor smoothed over DIRECTION_SIGMA_SPACINGS row spacings (computed on
    blocks of a third of the smoothing, then expanded)."""
    return _RowDirection(mask, spacing_px).at(slice(None)).reshape(mask.shape)


class _RowDirection:
    """``row_direction`` at the pixels asked for only (flat indices): the doubled-angle
    vectors are expanded to every pixel, the angle taken where it is needed (the rows and
    what the closings add: an arctan2 over a whole 800 x 800 mask was 4 ms of a field's 16)."""

    def __init__(self, mask: np.ndarray, spacing_px: float):
        self.c, self.s = _direction_vectors(mask, spacing_px)

    def at(self, flat) -> np.ndarray:
        return (0.5 * np.arctan2(self.s.ravel()[flat], self.c.ravel()[flat])) % math.pi


def _direction_vectors(mask: np.ndarray, spacing_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(cos, sin) of twice ``row_direction`` at every pixel, float32 (H, W) each."""
    h, w = mask.shape
    f = mask.astype(np.float32)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1)
    sigma = DIRECTION_SIGMA_SPACINGS * spacing_px
    block = max(1, int(sigma / 3))
    sw, sh = max(1, w // block), max(1, h // block)
    jxx, jyy, jxy = (cv2.GaussianBlur(cv2.resize(g, (sw, sh), interpolation=cv2.INTER_AREA), (0, 0), sigma / block)
                     for g in (gx * gx, gy * gy, gx * gy))
    normal = 0.5 * np.arctan2(2 * jxy, jxx - jyy)
    along = (normal + math.pi / 2) % math.pi
    # doubled-angle vectors resize without the wrap-around at 0 / pi
    c = cv2.resize(np.cos(2 * along).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    s = cv2.resize(np.sin(2 * along).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    return c, s


def bridge_gaps(mask: np.ndarray, max_gap_px: float, spacing_px: float) -> np.ndarray:
    """The mask with every gap along a row shorter than ``max_gap_px`` filled (bool, same
    shape; a superset of ``mask``). spacing_px: the row spacing (for the local direction).

    For each of ANGLES directions present in the field (and their neighbours), the mask is
    closed with a line of max_gap_px + 2 px at that angle; a pixel takes the closings of its
    own local direction and of the two next to it. Of what the closings add, only the
    pieces that join two row pieces at their tips are kept (``_bridges``)."""
    occ = np.asarray(mask, bool)
    if max_gap_px <= 0 or not occ.any():
        return occ.copy()
    # no gap is longer than the mask's diagonal: a longer line kernel bridges nothing more, and
    # its size (and OpenCV's buffers) grew with the option (--max-gap 40000: 27 GB, exit 3)
    max_gap_px = min(float(max_gap_px), math.hypot(*occ.shape))
    direction = _RowDirection(occ, spacing_px)

    def bins(flat) -> np.ndarray:
        return np.round(direction.at(flat) / (math.pi / ANGLES)).astype(np.int64) % ANGLES

    flat_occ = occ.ravel()
    added = np.zeros(occ.size, bool)
    src = occ.view(np.uint8)
    present = np.flatnonzero(np.bincount(bins(np.flatnonzero(flat_occ)), minlength=ANGLES))  # the rows' own angles
    for b in np.unique(np.concatenate([present - 1, present, present + 1]) % ANGLES):
        kernel = line_kernel(max_gap_px + 2, b * math.pi / ANGLES)
        closed = cv2.morphologyEx(src, cv2.MORPH_CLOSE, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        new = np.flatnonzero((closed.ravel() > 0) & ~flat_occ & ~added)  # few: what this closing adds
        off = np.abs(bins(new) - b) % ANGLES
        added[new[np.minimum(off, ANGLES - off) <= 1]] = True  # where its own angle, or a neighbour's, is b
    return occ | _bridges(occ, added.reshape(occ.shape), max(spacing_px, 4.0), direction)


def _bridges(occ: np.ndarray, added: np.ndarray, reach: float, direction: _RowDirection) -> np.ndarray:
    """The pieces of ``added`` (8-connected) that bridge a gap: each faces the rows, along
    the local row direction, in two or more separate places, at a row's tip in two of them.

    The closing also fills every notch of a ragged row edge and the inside of every bend (a
    straight line along a curved row): pieces beside one row, not between two tips. Kept,
    they thickened the rows by a pixel or two and closed narrow lanes at the robot's
    clearance (satellite_curved_dev img106: 14 of 19 lanes planned, 19 without them). And
    where rows converge, the line from one row's tip reaches its neighbour's side: a piece
    that closes a lane's end, not a gap.

    A place is a run of the row pixels the piece touches along the row direction (a row
    pixel one step along or against the direction from a piece pixel): the end faces of the
    rows it joins, not the strips beside them that a neighbouring angle's closing fills too.
    A row is met at its tip when, within ``reach`` px (a row spacing) of the place, the row's
    part there (the row pixels connected to the place within that disc, and within
    TIP_BAND_SPACINGS of a spacing across the rows, so a neighbour the row touches is left out)
    lies, all but MAX_BEHIND_SHARE of it, beyond the place along the rows, away from the
    other place. The pairs of places are tried nearest first, each pair lying along the rows
    (``_along_the_rows``), until one is two tips (a piece along a row of separate plants joins
    many), at most MAX_TIP_TESTS tip tests a piece. Two rows that nearly touch, with a sliver of
    lane between them, are no gap (satellite_curved_dev img124: a fan's lane shut at its end)."""
    out = np.zeros_like(added)
    if not added.any():
        return out
    n_add, alab, stats, cent = cv2.connectedComponentsWithStats(added.view(np.uint8), connectivity=8)
    h, w = occ.shape
    r = math.ceil(reach)
    ring = np.ones((3, 3), np.uint8)
    # first, all pieces at once: the separate places (8-connected runs of row pixels next to
    # the added ones) each piece meets; most (notches) meet one, and are not looked at again
    contact = (cv2.dilate(added.view(np.uint8), ring) > 0) & occ
    n_c, clab = cv2.connectedComponents(contact.view(np.uint8), connectivity=8)
    ys, xs = np.nonzero(added)
    pad_c = np.pad(clab, 1)
    own = alab[ys, xs].astype(np.int64) * n_c
    keys = np.concatenate([own + pad_c[ys + 1 + dy, xs + 1 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx])
    keys = np.unique(keys[keys % n_c > 0])
    places = np.bincount(keys // n_c, minlength=n_add)
    disc = np.hypot(*np.mgrid[-r : r + 1, -r : r + 1]) <= reach
    for k in np.flatnonzero(places >= 2):
        x0, y0, bw, bh = stats[k, :4]
        ya, yb, xa, xb = max(y0 - 1, 0), min(y0 + bh + 1, h), max(x0 - 1, 0), min(x0 + bw + 1, w)
        mine = alab[ya:yb, xa:xb] == k
        t = float(direction.at(int(cent[k][1]) * w + int(cent[k][0])))
        sx, sy = round(math.cos(t)), round(math.sin(t))  # one step along the rows
        hh, ww = mine.shape
        pm = np.pad(mine, 1)
        facing = (pm[1 + sy : 1 + sy + hh, 1 + sx : 1 + sx + ww] | pm[1 - sy : 1 - sy + hh, 1 - sx : 1 - sx + ww])
        facing &= occ[ya:yb, xa:xb]
        n_f, flab = cv2.connectedComponents(facing.view(np.uint8), connectivity=8)
        if n_f < 3:  # one place faced (or none): a notch or a bend filled, or a row's side
            continue
        fy, fx = np.nonzero(flab)
        flat = flab[fy, fx]
        cnt = np.bincount(flat, minlength=n_f)[1:]
        at_all = np.stack([np.bincount(flat, fx, n_f)[1:] / cnt + xa, np.bincount(flat, fy, n_f)[1:] / cnt + ya], axis=1)
        s_dir = np.array([math.cos(t), math.sin(t)])
        # pairs (a, b) of places, b farther along the rows than a, a gap apart, nearest first
        v = at_all[None, :, :] - at_all[:, None, :]  # v[a, b] = at[b] - at[a]
        pa, pb = np.nonzero(_along_the_rows(v, s_dir))
        if len(pa) == 0:
            continue  # no two places a gap apart along the rows
        by = np.argsort(v[pa, pb] @ s_dir, kind="stable")
        tip: dict = {}
        tests = 0
        for a, b in zip(pa[by], pb[by]):
            # the gap: a row ends at a (it lies before a, against the rows' direction) and one
            # starts at b (it lies beyond b)
            for c, sign in ((a, -1.0), (b, 1.0)):
                if (c, sign) not in tip:
                    tip[(c, sign)] = _is_tip(occ, at_all[c], fy[flat == c + 1] + ya, fx[flat == c + 1] + xa,
                                             sign * s_dir, reach, disc)
                    tests += 1
            if tip[(a, -1.0)] and tip[(b, 1.0)]:
                if _in_a_rows_line(occ, mine, ya, xa, s_dir, reach):
                    out[ya:yb, xa:xb] |= mine
                break
            if tests >= MAX_TIP_TESTS:
                break
    return out


def _in_a_rows_line(occ: np.ndarray, mine: np.ndarray, ya: int, xa: int, s_dir: np.ndarray, reach: float) -> bool:
    """Whether the piece ``mine`` (a bool window of the mask at row ya, column xa) lies in a
    row's line: at least one of its px has free ground across the rows (along the normal to
    ``s_dir``) for IN_LINE_FREE_SPACINGS of a spacing (``reach``) on both sides, as a gap
    between two row tips has, its neighbouring rows a spacing away. A piece beside a row, or
    in a lane between two (a bend's inside joined to a notch of the next row: dev img130 at
    0.03 m/px, one L-shaped lane split in two), has a row nearer across on one side."""
    h, w = occ.shape
    ys, xs = np.nonzero(mine)
    ys, xs = ys + ya, xs + xa  # (the piece's px are not in ``occ``: what the closing added)
    nx, ny = -s_dir[1], s_dir[0]
    need = IN_LINE_FREE_SPACINGS * reach
    ok = np.ones(len(ys), bool)
    for sign in (1.0, -1.0):
        for d in range(1, math.floor(need) + 1):  # the row px nearer than ``need`` across
            yy = np.round(ys + sign * d * ny).astype(np.int64)
            xx = np.round(xs + sign * d * nx).astype(np.int64)
            inside = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
            yc, xc = np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)
            ok &= ~(inside & occ[yc, xc])
            if not ok.any():
                return False
    return True


def _is_tip(occ: np.ndarray, at: np.ndarray, cy: np.ndarray, cx: np.ndarray, u: np.ndarray, reach: float,
            disc: np.ndarray) -> bool:
    """Whether the row pixels (cy, cx) (a place, mean ``at``, x y px) are a row's tip with the row
    beyond them along u (unit, x y): within ``reach`` px, the row's part connected to them (in
    a band of TIP_BAND_SPACINGS of a spacing across u, so a neighbour the row touches is left
    out) lies behind the place by more than 1.5 px for at most MAX_BEHIND_SHARE of it.

    Compiled (``gaps_kernels.tip_kernel``: a flood fill from the place over the row px in the disc, 8-
    connected, as OpenCV's labels of them; satellite img26 asks 5,089 of these tests, 0.4-0.8 s
    in numpy); ``_is_tip_numpy`` is the same test, for a place outside the disc's window."""
    from .gaps_kernels import tip_kernel

    found = tip_kernel(occ, float(at[0]), float(at[1]), cy.astype(np.int64, copy=False), cx.astype(np.int64, copy=False),
                       float(u[0]), float(u[1]), TIP_BAND_SPACINGS * reach, MAX_BEHIND_SHARE, disc)
    return _is_tip_numpy(occ, at, cy, cx, u, reach, disc) if found < 0 else bool(found)


def _is_tip_numpy(occ: np.ndarray, at: np.ndarray, cy: np.ndarray, cx: np.ndarray, u: np.ndarray, reach: float,
                  disc: np.ndarray) -> bool:
    """``_is_tip`` in numpy and OpenCV (the reference the kernel is tested against)."""
    h, w = occ.shape
    r = (disc.shape[0] - 1) // 2
    iy, ix = int(at[1]), int(at[0])
    wa, wb, va, vb = max(iy - r, 0), min(iy + r + 1, h), max(ix - r, 0), min(ix + r + 1, w)
    local = occ[wa:wb, va:vb] & disc[wa - iy + r : wb - iy + r, va - ix + r : vb - ix + r]
    local[cy - wa, cx - va] = True
    n, plab = cv2.connectedComponents(local.view(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[plab[cy - wa, cx - va]] = True
    py, px = np.nonzero(keep[plab])
    dx, dy = px + va - at[0], py + wa - at[1]
    own = np.abs(-dx * u[1] + dy * u[0]) <= TIP_BAND_SPACINGS * reach
    along = dx[own] * u[0] + dy[own] * u[1]
    return bool(np.count_nonzero(along < -1.5) <= MAX_BEHIND_SHARE * len(along))


def _along_the_rows(v: np.ndarray, s_dir: np.ndarray) -> np.ndarray:
    """Whether each vector v (..., 2) x y px from one place to another is a gap along rows of
    unit direction s_dir: at least MIN_GAP_PX forward along them, leaning off them by
    MAX_GAP_SLANT_DEG (and a pixel) at most."""
    along = v @ s_dir
    across = np.abs(v @ np.array([-s_dir[1], s_dir[0]]))
    return (along >= MIN_GAP_PX - 1e-6) & (across <= along * math.tan(math.radians(MAX_GAP_SLANT_DEG)) + 1.0)


# A gap's two tips are this far apart along the rows at least (px), and the line between them
# leans off the local row direction by this much at most (the closing's own tolerance, 5 deg
# between angles plus a neighbour's, and a pixel)
MIN_GAP_PX = 3.0
# Tip tests per piece at most (a piece beside many plants of a row finds its gap in the first few)
MAX_TIP_TESTS = 24
# The part of a row a tip is judged on lies within this share of a spacing across the rows
TIP_BAND_SPACINGS = 0.35
MAX_GAP_SLANT_DEG = 12.0
# A row's tip may have this share of the row near it behind the place it is met (``_is_tip``):
# a tip cut square, or ragged, has a few.
MAX_BEHIND_SHARE = 0.15
# A bridge lies in a row's line: some px of it has no row nearer across the rows than this
# share of a spacing, on either side (``_in_a_rows_line``; a lane is about 0.6-0.8 of one)
IN_LINE_FREE_SPACINGS = 0.3
