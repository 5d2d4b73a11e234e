"""Rows and lanes as geometry (issue 19): each row's centre line and each planned lane's.

Frames: every point array here is in the pixel frame of the mask (``net px`` when called by
the pipeline): x = column, y = row, continuous, the centre of pixel index i at i + 0.5.

- A **row** is a connected component of the mask after its holes are closed along the local
  row direction (``geometry.close_along``, 0.8 row spacings, as the ordering's corridors close
  them), and parted where it holds rows that touch side by side across their lane
  (``_split_touching``: an opening along the rows leaves the touching pixels out). Its
  centre line is the mean of its pixels in slices across its own principal axis,
  ``rowmap_step_spacings`` apart, extended to its tips along the local row direction: exact
  for straight rows, and for arcs bending less than about 150 degrees (the public curved
  fields bend far less). Components shorter than ``row_min_length_spacings`` along their axis
  are specks, not rows. Pieces whose ends face each other across a longer gap, up to
  ``block_gap_along_spacings`` (missing plants, not a headland), are one row. ``gaps``
  counts the holes closed and the gaps joined.
- A **lane** is a planned pair of waypoints (``OrderedWaypoints``: consecutive pairs, the
  first of each pair where the lane is entered). Its centre line starts as the mean of its
  free corridor (the lanes of ``order``) in slices across the chord from entry to exit; the
  corridors are those of the mask the path was planned on, its gaps along the rows shorter
  than the maximum gap bridged (``rows.gaps.bridge_gaps``), so that a row with missing
  plants between two lanes does not merge their corridors (the centre line of the merged
  one lay in the neighbouring lane). Where corridors still join (round a row tip that stops
  short of its neighbours'), a slice holds runs of both: the lane keeps, slice after slice
  from its entry, the run nearest where it is heading. Each
  point is then moved mid-way between the centre lines of the rows on its two sides (found by
  casting rays along the local row normal), which also gives the lane's width.
- **Blocks** are ``order``'s: connected components of ``geometry.field_region`` (the rows
  closed with a disc of two row spacings); their areas come with the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import shapely

from ..config import DEFAULT, Config
from ..types import GROUP_A, OrderedWaypoints
from .direction import DEFAULT_SPACING_PX, RowDirections, row_angle
from .geometry import close_along, field_region, nearest_on_polylines, open_along, oriented_between, sample_at

# deepway info reads the mask at about this many px per row spacing (the network's scale, see
# the model card) and at most this many pixels (a 20,000 px raster is described in seconds)
RESAMPLE_SPACING_PX = 12.0
MAX_DESCRIBE_PX = 16_000_000


@dataclass(frozen=True)
class RowLine:
    """One row: row_id from 1, across the field within each block; block (1 = first; 0 = none);
    xy (M, 2) px centre line, ordered along the field's row direction; length_px along it;
    gaps: holes in the row the closing bridged."""

    row_id: int
    block: int
    xy: np.ndarray
    length_px: float
    gaps: int


@dataclass(frozen=True)
class LaneLine:
    """One planned lane: lane_id as in ``OrderedWaypoints.lane``; order, its place in the
    route (0 first); direction "AB" (entered at its A end) or "BA"; xy (M, 2) px centre line in
    driving order; width_px, centre to centre of its two rows (the row spacing where a side
    has no row); block as in ``RowLine``."""

    lane_id: int
    order: int
    direction: str
    xy: np.ndarray
    width_px: float
    block: int

    @property
    def length_px(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.xy, axis=0), axis=1)))


@dataclass(frozen=True)
class RowMap:
    """Rows, lanes and blocks of one mask. spacing_px and angle: the row spacing and direction
    (radians from +x towards +y, in [-pi/2, pi/2): rows are ordered along it, row ids across it
    towards angle + pi/2) used; block_area_px: (B + 1,) pixel count of each block,
    index 0 unused."""

    rows: list[RowLine]
    lanes: list[LaneLine]
    spacing_px: float
    angle: float
    block_area_px: np.ndarray
    # the lanes left out (``row_map``'s ``left_out``), each a line along its corridor from one
    # end to the other, in the order given; None where no corridor line was found
    left_out_lines: list = field(default_factory=list)


def _unit(angle) -> np.ndarray:
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def _pixel_centres(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P,) labels > 0 and (P, 2) pixel-centre coordinates of the labelled pixels."""
    rr, cc = np.nonzero(labels)
    return labels[rr, cc], np.stack([cc + 0.5, rr + 0.5], axis=1)


def _slice_means(key: np.ndarray, xy: np.ndarray, s: np.ndarray):
    """Mean xy, mean s and count of the points sharing each key (non-negative ints, dense
    enough to count in an array); the keys present, sorted."""
    cnt = np.bincount(key)
    keys = np.nonzero(cnt)[0]
    n = cnt[keys]
    mx = np.bincount(key, xy[:, 0])[keys] / n
    my = np.bincount(key, xy[:, 1])[keys] / n
    ms = np.bincount(key, s)[keys] / n
    return keys, np.stack([mx, my], axis=1), ms, n


def _end_directions(line: np.ndarray, dirs: RowDirections) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions leaving a polyline (M >= 2, px) at its start and at its end: the local
    row direction there (steps between slice means are too noisy to extrapolate from),
    pointing away from the line."""
    u = _unit(dirs.angles(line[[0, -1]]))
    out = line[[0, -1]] - line[[1, -2]]
    return tuple(np.where((np.einsum("ij,ij->i", u, out) < 0)[:, None], -u, u))


def _extend(line: np.ndarray, s: np.ndarray, s_lo: float, s_hi: float, axis: np.ndarray,
            dirs: RowDirections) -> np.ndarray:
    """Prolong a centre line (slice means at axis positions s) to the tips s_lo and s_hi."""
    if len(line) == 1:  # one full slice: the row's axis through it
        return np.stack([line[0] + axis * (s_lo - s[0]), line[0] + axis * (s_hi - s[0])])
    out = [line]
    d_start, d_end = _end_directions(line, dirs)
    for end, d, reach in ((0, d_start, s[0] - s_lo), (-1, d_end, s_hi - s[-1])):
        along = abs(float(d @ axis))
        tip = line[end] + d * (reach / max(along, 0.5))
        out.insert(0 if end == 0 else len(out), tip[None])
    return np.concatenate(out)


def _close_rows(mask: np.ndarray, angle: float, spacing: float, dirs: RowDirections) -> np.ndarray:
    """The rows with their holes closed along the local row direction (a line 0.8 row spacings
    long, ``geometry.close_along``; its orientations from the field's mean direction ``angle``,
    so that straight rows are closed along it exactly). One line along ``angle`` joined
    neighbouring rows across their lanes where the rows bend: 14 of the 20 satellite_curved_dev
    fields had half their rows or fewer in the rows layer (img105: 3 for 20 lanes)."""
    length = max(3, int(round(0.8 * spacing)) | 1)
    return close_along(mask, dirs.image(mask.shape), length, base=angle) | mask


def _principal_axes(lab: np.ndarray, xy: np.ndarray, n: int, towards: float | None = None):
    """Of each label (0..n-1) of the pixels ``xy`` (labels ``lab``): (centroid (n, 2), each
    pixel's offset from its centroid (P, 2), unit principal axis (n, 2), each pixel's position
    along its label's axis (P,), that axis's first and last pixel edges (n,): inf / -inf for a
    label without pixels). towards: an angle the axes are turned to point along, or None."""
    cnt = np.maximum(np.bincount(lab, minlength=n), 1).astype(float)
    c = np.stack([np.bincount(lab, xy[:, 0], n), np.bincount(lab, xy[:, 1], n)], axis=1) / cnt[:, None]
    d = xy - c[lab]
    sxx, sxy, syy = (np.bincount(lab, v, n) for v in (d[:, 0] ** 2, d[:, 0] * d[:, 1], d[:, 1] ** 2))
    axis = _unit(0.5 * np.arctan2(2 * sxy, sxx - syy))
    if towards is not None:
        axis = np.where((axis @ _unit(towards) < 0)[:, None], -axis, axis)
    s = np.einsum("ij,ij->i", d, axis[lab])
    lo, hi = np.full(n, np.inf), np.full(n, -np.inf)
    np.minimum.at(lo, lab, s - 0.5)
    np.maximum.at(hi, lab, s + 0.5)
    return c, d, axis, s, lo, hi


def _axis_extents(labels: np.ndarray, n: int) -> np.ndarray:
    """(n,) the extent (px) of each label's pixels along its own principal axis (0 for none)."""
    *_, lo, hi = _principal_axes(*_pixel_centres(labels), n)
    return np.where(hi >= lo, hi - lo, 0.0)


# Rows touching side by side (canopies that meet across a lane) are parted where the pieces
# of their component left by an opening along the rows (``_split_touching``) span at least
# this many times the component's own extent: pieces of one row, end to end, span about its
# extent (``_join_pieces`` chains them again), two rows side by side twice it
SIDE_BY_SIDE_EXTENT = 1.4
# The opening's line, in row spacings (``_split_touching``)
OPEN_SPACINGS = 0.8


def _split_touching(rows: np.ndarray, comp: np.ndarray, n_comp: int, angles: np.ndarray, angle: float,
                    spacing: float, min_length: float) -> tuple[int, np.ndarray]:
    """(n, labels): ``comp`` (the connected components of ``rows``) with each component that
    holds rows touching side by side parted into them. An opening along the local row
    direction (a line 0.8 row spacings long, ``geometry.open_along``) leaves the touching
    pixels out; a component whose pieces at least ``min_length`` long span SIDE_BY_SIDE_EXTENT
    times its extent gets each of its pixels labelled as the nearest such piece."""
    length = max(3, int(round(OPEN_SPACINGS * spacing)) | 1)
    n_sub, sub = cv2.connectedComponents(open_along(rows, angles, length, base=angle).astype(np.uint8),
                                         connectivity=8)
    if n_sub <= 2:
        return n_comp, comp
    parent = np.zeros(n_sub, np.int64)
    parent[sub[sub > 0]] = comp[sub > 0]
    ext_sub, ext_comp = _axis_extents(sub, n_sub), _axis_extents(comp, n_comp)
    big = (ext_sub >= min_length) & (np.arange(n_sub) > 0)
    span = np.bincount(parent[big], ext_sub[big], n_comp)
    count = np.bincount(parent[big], minlength=n_comp)
    split = (count >= 2) & (span >= SIDE_BY_SIDE_EXTENT * ext_comp)
    split[0] = False
    for c in np.flatnonzero(split):  # (a few components a field)
        split[c] = _touches_side_by_side(comp, sub, c, np.flatnonzero(big & (parent == c)), spacing)
    if not split.any():
        return n_comp, comp
    keep = big & split[parent]
    seeds = keep[sub]
    # each pixel's nearest seed pixel (OpenCV labels every zero pixel of its input apart)
    _, nearest = cv2.distanceTransformWithLabels((~seeds).astype(np.uint8), cv2.DIST_L2, 5,
                                                 labelType=cv2.DIST_LABEL_PIXEL)
    lut = np.zeros(int(nearest.max()) + 1, np.int64)
    lut[nearest[seeds]] = sub[seeds]
    new_id = np.zeros(n_sub, np.int64)
    new_id[keep] = n_comp + np.arange(int(keep.sum()))
    out = comp.astype(np.int64)
    at = split[comp]
    to = lut[nearest[at]]
    out[at] = np.where(parent[to] == comp[at], new_id[to], comp[at])
    return n_comp + int(keep.sum()), out.astype(np.int32)


# Where the pieces of a component meet within this many row spacings of a piece's end, they
# join end to end (a row that turns through a hairpin, which the opening parts at its bend),
# not side by side
END_SPACINGS = 0.75


def _touches_side_by_side(comp: np.ndarray, sub: np.ndarray, c: int, pieces: np.ndarray, spacing: float) -> bool:
    """Whether component ``c``'s ``pieces`` (labels of ``sub``, the opening's components) touch
    side by side: some group of the pixels the opening left out joins two pieces away from the
    end of one of them. A U-shaped row's arms meet at both their ends (its bend), two rows
    whose canopies touch meet along their length."""
    rr, cc = np.nonzero(comp == c)
    y0, y1, x0, x1 = rr.min(), rr.max() + 1, cc.min(), cc.max() + 1
    own = comp[y0:y1, x0:x1] == c
    lab = sub[y0:y1, x0:x1]
    is_piece = np.isin(lab, pieces)
    n_gap, gaps = cv2.connectedComponents((own & ~is_piece).astype(np.uint8), connectivity=8)
    if n_gap <= 1:
        return True
    near = cv2.dilate(gaps.astype(np.float32), np.ones((3, 3), np.uint8))  # each gap grown by a px
    # each piece's centroid, principal axis and extent along it (its pixels' centres)
    order = np.sort(pieces)
    piece_lab, xy = _pixel_centres(np.where(is_piece, lab, 0))
    centre, _, axis, _, lo, hi = _principal_axes(np.searchsorted(order, piece_lab), xy, len(order))
    lo, hi = lo + 0.5, hi - 0.5  # (the first and last pixel centres, not edges)
    reach = END_SPACINGS * spacing
    for g in range(1, n_gap):
        gy, gx = np.nonzero(gaps == g)
        touched = np.unique(lab[(near.astype(np.int64) == g) & is_piece])
        if len(touched) < 2:
            continue
        at = np.array([gx.mean(), gy.mean()]) + 0.5
        for k in np.searchsorted(order, touched):
            a = float((at - centre[k]) @ axis[k])
            if min(a - lo[k], hi[k] - a) > reach:
                return True  # it meets this piece along its length
    return False


# A slice across a row's axis whose pixels are parted by more than this share of a row spacing
# (at least BENT_GAP_PX) holds two arms of the row: a row that turns through a corner
BENT_GAP_SPACINGS = 0.25
BENT_GAP_PX = 3.0


def _bent_rows(lab: np.ndarray, d: np.ndarray, axis: np.ndarray, s: np.ndarray, n: int, step: float,
               spacing: float) -> np.ndarray:
    """(n,) bool: the rows (labels of ``lab``, pixels at ``d`` from their centroid, ``s`` along
    their ``axis`` from its start) some slice of which, ``step`` px along the axis, holds
    pixels parted across the axis by more than BENT_GAP_SPACINGS row spacings: slices across
    its axis cut both arms of a row that turns through a corner (img105's hairpins; the mean
    of such a slice lies between the arms, and the centre line cut across the corner)."""
    out = np.zeros(n, bool)
    if not len(lab):
        return out
    across = d[:, 0] * -axis[lab, 1] + d[:, 1] * axis[lab, 0]
    key = lab.astype(np.int64) * (int(np.max(s) // step) + 2) + (s // step).astype(np.int64)
    order = np.lexsort((across, key))
    k, v = key[order], across[order]
    parted = (k[1:] == k[:-1]) & (np.diff(v) > max(BENT_GAP_PX, BENT_GAP_SPACINGS * spacing))
    out[lab[order][1:][parted]] = True
    out[0] = False
    return out


# A row's slices along it (``_hop_line``) are kept when this share of them is compact, their
# pixels within HOP_RMS_SPACINGS row spacings (root mean square) of their mean: slices of one
# row are (a band across it), those of rows merged side by side where they touch are not (a
# breadth-first front past the touch runs along both rows)
HOP_COMPACT_SHARE = 0.9
HOP_RMS_SPACINGS = 0.35


def _hop_line(xy: np.ndarray, hops: np.ndarray, step: float, dirs: RowDirections, spacing: float,
              fallback: np.ndarray) -> np.ndarray:
    """A row's centre line along the row itself: the mean of its pixels ``xy`` in slices of
    ``step`` breadth-first hops from one of its ends (``trace.trace_pieces``), extended to its
    two tips along the local row direction; ``fallback`` when fewer than two slices remain or
    the slices are not compact (HOP_COMPACT_SHARE, HOP_RMS_SPACINGS)."""
    ok = hops >= 0
    xy, hops = xy[ok], hops[ok].astype(float)
    if not len(hops):
        return fallback
    key = np.floor(hops / step).astype(np.int64)
    keys, means, mh, cnt = _slice_means(key, xy, hops)
    at = np.searchsorted(keys, key)
    rms = np.sqrt(np.bincount(at, np.sum((xy - means[at]) ** 2, axis=1), len(keys)) / cnt)
    if np.mean(rms <= HOP_RMS_SPACINGS * spacing) < HOP_COMPACT_SHARE:
        return fallback
    full = cnt >= 0.5 * cnt.mean()
    means, mh = means[full], mh[full]
    if len(means) < 2:
        return fallback
    d_start, d_end = _end_directions(means, dirs)
    # a hop spans one px along an axis, sqrt(2) along a diagonal: px = hops / max(|dx|, |dy|)
    to_start = mh[0] / max(np.abs(d_start).max(), 1e-9)
    to_end = (hops.max() - mh[-1]) / max(np.abs(d_end).max(), 1e-9)
    return np.concatenate([[means[0] + d_start * to_start], means, [means[-1] + d_end * to_end]])


def row_lines(mask: np.ndarray, angle: float, spacing: float, dirs: RowDirections, config: Config = DEFAULT):
    """The rows of a mask: (rows, row label image, block label image, block areas).

    dirs: the mask's local row directions. The row label image holds each pixel's row_id (0 =
    not a row); blocks as ``RowMap``."""
    mask = np.asarray(mask, bool)
    angles = dirs.image(mask.shape)
    rows = _close_rows(mask, angle, spacing, dirs)
    n_comp, comp = cv2.connectedComponents(rows.astype(np.uint8), connectivity=8)
    n_comp, comp = _split_touching(rows, comp, n_comp, angles, angle, spacing,
                                   config.row_min_length_spacings * spacing)
    field = field_region(rows, spacing)
    n_blocks, blocks = cv2.connectedComponents(field.astype(np.uint8), connectivity=8)
    block_area = np.bincount(blocks.ravel(), minlength=n_blocks).astype(float)
    block_area[0] = 0.0
    if n_comp <= 1:
        return [], np.zeros(mask.shape, np.int32), blocks, block_area

    # holes closed: pieces of the original mask inside each closed component, less one
    n_pieces, pieces = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    first = np.zeros(n_pieces, np.int64)
    first[pieces[mask]] = comp[mask]  # each piece lies in one closed component (closing is extensive here)
    gaps = np.maximum(np.bincount(first[1:], minlength=n_comp) - 1, 0)

    lab, xy = _pixel_centres(np.where(mask, comp, 0))  # the closing's pixels are not the row's
    # (a component of closing pixels only has none); axes along the field's direction
    c, d, axis, s, s_lo, s_hi = _principal_axes(lab, xy, n_comp, towards=angle)

    step = max(1.0, config.rowmap_step_spacings * spacing)
    nbin = int(np.ceil(np.max(s_hi[1:] - s_lo[1:]) / step)) + 1
    keys, means, ms, cnt = _slice_means(lab * nbin + np.floor((s - s_lo[lab]) / step).astype(np.int64), xy, s)
    owner = keys // nbin
    # a thin slice (a tip, a ragged edge) is off-centre: keep those of at least half the mean
    # count of their row (each row keeps its fullest slice)
    mean_cnt = np.bincount(owner, cnt, n_comp) / np.maximum(np.bincount(owner, minlength=n_comp), 1)
    full = cnt >= 0.5 * mean_cnt[owner]
    keys, means, ms, owner = keys[full], means[full], ms[full], owner[full]
    starts = np.searchsorted(owner, np.arange(n_comp + 1))

    first_px = np.full(n_comp, -1)
    first_px[lab[::-1]] = np.arange(len(lab))[::-1]  # any pixel of each component
    keep = np.nonzero((first_px >= 0) & (s_hi - s_lo >= config.row_min_length_spacings * spacing))[0]
    keep = keep[keep > 0]
    pieces = [_extend(means[starts[k] : starts[k + 1]], ms[starts[k] : starts[k + 1]], s_lo[k], s_hi[k], axis[k], dirs)
              for k in keep]  # fmt: skip
    # a row whose slices across its axis hold two arms (a hairpin or L corner): along it instead
    bent = _bent_rows(lab, d, axis, s - s_lo[lab], n_comp, step, spacing)
    if bent[keep].any():
        from .trace import trace_pieces

        _, hops = trace_pieces(np.where(rows, comp, 0).astype(np.int32), 1)
        px_hops = hops[(xy[:, 1] - 0.5).astype(int), (xy[:, 0] - 0.5).astype(int)]
        for i, k in enumerate(keep):
            if bent[k]:
                at = lab == k
                pieces[i] = _hop_line(xy[at], px_hops[at], step, dirs, spacing, pieces[i])
    chains = _join_pieces(pieces, dirs, spacing, config.block_gap_along_spacings * spacing)
    block_px = xy[first_px[keep]]
    block_of = blocks[block_px[:, 1].astype(int), block_px[:, 0].astype(int)]
    normal = _unit(angle + np.pi / 2)
    key = [(int(block_of[ch[0][0]]), float(np.mean([c[keep[i]] @ normal for i, _ in ch]))) for ch in chains]
    out, row_id_of = [], np.zeros(n_comp, np.int32)
    for rid, ci in enumerate(sorted(range(len(chains)), key=key.__getitem__), start=1):
        chain = chains[ci]
        line = np.concatenate([pieces[i][::-1] if flip else pieces[i] for i, flip in chain])
        if (line[-1] - line[0]) @ _unit(angle) < 0:
            line = line[::-1]
        length = float(np.sum(np.linalg.norm(np.diff(line, axis=0), axis=1)))
        n_gaps = int(sum(gaps[keep[i]] for i, _ in chain)) + len(chain) - 1
        out.append(RowLine(rid, int(block_of[chain[0][0]]), line, length, n_gaps))
        row_id_of[keep[[i for i, _ in chain]]] = rid
    return out, row_id_of[comp], blocks, block_area


def _join_pieces(pieces: list[np.ndarray], dirs: RowDirections, spacing: float,
                 reach: float) -> list[list[tuple[int, bool]]]:
    """Pieces of one row split by a gap longer than the closing (missing plants): the pieces
    whose ends face each other across at most ``reach`` px, less than 0.3 spacings aside.
    Returns chains of (piece index, reversed), each one row in order along it."""
    n = len(pieces)
    if n == 0:
        return []
    ends = np.array([[p[0], p[-1]] for p in pieces]).reshape(-1, 2)  # end 2i: start of i, 2i + 1: its end
    out = np.array([_end_directions(p, dirs) if len(p) > 1 else (np.zeros(2), np.zeros(2))
                    for p in pieces]).reshape(-1, 2)  # fmt: skip
    # candidate pairs: ends in the same or a neighbouring cell of a reach-sized grid
    cell = np.floor(ends / max(reach, 1.0)).astype(np.int64)
    code = (cell[:, 0] << 32) + cell[:, 1]
    order = np.argsort(code, kind="stable")
    sorted_code = code[order]
    ii, jj = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            target = ((cell[:, 0] + dx) << 32) + cell[:, 1] + dy
            lo, hi = np.searchsorted(sorted_code, target, "left"), np.searchsorted(sorted_code, target, "right")
            cnt = hi - lo
            ii.append(np.repeat(np.arange(len(ends)), cnt))
            jj.append(order[np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(lo, cnt)])
    i, j = np.concatenate(ii), np.concatenate(jj)
    g = ends[j] - ends[i]
    along = np.einsum("ij,ij->i", g, out[i])
    aside = np.abs(g[:, 0] * out[i][:, 1] - g[:, 1] * out[i][:, 0])
    ok = ((i // 2) != (j // 2)) & (i < j) & (along > 0) & (along <= reach) & (aside <= 0.3 * spacing)
    ok &= (np.einsum("ij,ij->i", g, out[j]) < 0) & (np.einsum("ij,ij->i", out[i], out[j]) < -0.9)
    partner = np.full(len(ends), -1)
    for k in np.nonzero(ok)[0][np.argsort(np.hypot(g[ok, 0], g[ok, 1]), kind="stable")]:  # nearest first
        if partner[i[k]] < 0 and partner[j[k]] < 0:
            partner[i[k]], partner[j[k]] = j[k], i[k]
    chains, seen = [], np.zeros(n, bool)
    for start in range(n):  # walk each chain from a piece with a free end
        if seen[start] or (partner[2 * start] >= 0 and partner[2 * start + 1] >= 0):
            continue
        flip = partner[2 * start] >= 0  # enter through the free end
        chain, p = [], start
        while p >= 0 and not seen[p]:
            seen[p] = True
            chain.append((p, flip))
            nxt = partner[2 * p + (0 if flip else 1)]  # the end it leaves by
            p, flip = (nxt // 2, nxt % 2 == 1) if nxt >= 0 else (-1, False)
        chains.append(chain)
    chains += [[(p, False)] for p in np.nonzero(~seen)[0]]  # a closed loop of pieces: each alone
    return chains


def _first_hit(img: np.ndarray, xy: np.ndarray, direction: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Along rays from xy (N, 2) in direction (N, 2), the first non-zero value of img within
    reach px, and the distance to it: ((N,) value, 0 for none; (N,) distance)."""
    t = np.arange(0.0, reach, 0.5)
    ray = sample_at(img, xy[:, None, :] + t[None, :, None] * direction[:, None, :])
    hit = ray > 0
    first = np.argmax(hit, axis=1)
    rows = np.arange(len(xy))
    return np.where(hit.any(axis=1), ray[rows, first], 0), t[first]


def _split_slices(key: np.ndarray, v: np.ndarray) -> bool:
    """Whether some slice (points of one key) may be parted across the chord by more than
    1.5 px (two corridors and the row between): a cheap test on 0.75 px bins of v, which
    finds every such slice and a few more."""
    col = np.floor((v - v.min()) / 0.75).astype(np.int64)
    grid = np.zeros((int(key.max()) + 1, int(col.max()) + 1), bool)
    grid[key, col] = True
    filled = grid.sum(axis=1)
    lo, hi = np.argmax(grid, axis=1), grid.shape[1] - 1 - np.argmax(grid[:, ::-1], axis=1)
    return bool(np.any((filled > 0) & (hi - lo + 1 > filled)))


def _corridor_guide(lanes_img, boxes, p, q, u_p, u_q, spacing, step) -> np.ndarray:
    """Points along the free corridor entered at p towards q (slice means across the chord
    p -> q), without p and q; empty when no corridor is found. The corridor is the one met
    from p along u_p and the one met from q along u_q (the same one, unless a row tip that
    stops short leaves an end of the lane in its neighbour's: then both, and the runs that
    continue the lane from p are kept)."""
    chord = q - p
    length = float(np.linalg.norm(chord))
    if length < 1e-6:
        return np.zeros((0, 2))
    t = chord / length
    labels, _ = _first_hit(lanes_img, np.stack([p, q]), np.stack([u_p, u_q]), 3.0 * spacing)
    parts = []
    for lab in sorted({int(v) for v in labels} - {0}):
        x, y, w, h = boxes[lab]
        rr, cc = np.nonzero(lanes_img[y : y + h, x : x + w] == lab)
        parts.append(np.stack([cc + x + 0.5, rr + y + 0.5], axis=1))
    if not parts:
        return np.zeros((0, 2))
    pix = np.concatenate(parts)
    s = (pix - p) @ t
    inside = (s > 0) & (s < length)
    if not inside.any():
        return np.zeros((0, 2))
    pix, s = pix[inside], s[inside]
    key = np.floor(s / step).astype(np.int64)
    # a slice of one corridor is one run of pixels across the chord; where the corridor
    # joins a neighbour's (around a row whose tip stops short of its neighbours', or through
    # a gap in a row) a slice holds runs of both, parted by the row, or one run as wide as
    # both: keep the run that continues the lane from p (nearest the run kept before), and
    # leave out a run much wider than a corridor (its mean lies between two lanes)
    v = (pix - p) @ np.array([-t[1], t[0]])
    split = _split_slices(key, v)
    if split:
        by = np.argsort(key * (np.ptp(v) + 4.0) + (v - v.min()))  # by slice, then across the chord
        key, v, pix, s = key[by], v[by], pix[by], s[by]
        first = np.concatenate([[True], (key[1:] != key[:-1]) | (np.diff(v) > 1.5)])
        starts = np.nonzero(first)[0]
        split = len(starts) > int(np.count_nonzero(key[1:] != key[:-1])) + 1
    if split:
        run = np.cumsum(first) - 1
        run_key = key[starts]
        lo, hi = v[starts], np.maximum.reduceat(v, starts)
        wide = (hi - lo) > 1.6 * np.median(hi - lo)
        run_v = (np.bincount(run, v) / np.bincount(run)).tolist()
        # follow the lane from p: in each slice the run nearest where the lane is heading
        # (its last position and drift across the chord); none when that is half a row spacing
        # away or more (a sliver of the neighbour's corridor reaching round a row tip that
        # stops short, or no corridor of this lane there)
        kept, at, drift, at_k = [], 0.0, 0.0, -0.5
        slices, wide = run_key.tolist(), wide.tolist()
        for r, k in enumerate(slices):
            if r > 0 and slices[r - 1] == k:
                continue  # at the first run of each slice, pick among the slice's runs
            best, miss, ahead = None, 0.5 * spacing, at + drift * (k - at_k)
            for rr in range(r, len(slices)):
                if slices[rr] != k:
                    break
                if not wide[rr] and abs(run_v[rr] - ahead) < miss:
                    best, miss = rr, abs(run_v[rr] - ahead)
            if best is not None:
                if kept:
                    drift = 0.5 * drift + 0.5 * (run_v[best] - at) / (k - at_k)
                kept.append(best)
                at, at_k = run_v[best], k
        keep_run = np.zeros(len(starts), bool)
        keep_run[kept] = True
        keep = keep_run[run]
        key, pix, s = key[keep], pix[keep], s[keep]
        if not len(key):
            return np.zeros((0, 2))
    _, means, ms, cnt = _slice_means(key, pix, s)
    full = cnt >= 0.5 * np.median(cnt)  # a thin slice (a tip of the corridor) is off-centre
    return means[full][np.argsort(ms[full])]


def _mid_way(guide: np.ndarray, row_ids: np.ndarray, lines: list[np.ndarray], dirs: RowDirections, spacing: float):
    """Each guide point (N, 2) moved mid-way between the centre lines of the rows on its two
    sides: (points, width (N,) centre to centre, NaN where a side has no row within one
    spacing, and the point is left where it was)."""
    if len(guide) == 0:
        return guide, np.zeros(0)
    n = _unit(dirs.angles(guide) + np.pi / 2)
    left, _ = _first_hit(row_ids, guide, -n, spacing)
    right, _ = _first_hit(row_ids, guide, n, spacing)
    both = (left > 0) & (right > 0) & (left != right)
    out = guide.copy()
    width = np.full(len(guide), np.nan)
    if both.any():
        pts = guide[both]
        ends = [nearest_on_polylines(pts, ids - 1, lines) for ids in (left[both], right[both])]
        out[both] = 0.5 * (ends[0] + ends[1])
        width[both] = np.linalg.norm(ends[0] - ends[1], axis=1)
    return out, width


def _to_ends(line: np.ndarray, p: np.ndarray, q: np.ndarray, dirs: RowDirections) -> np.ndarray:
    """A centre line (without its ends) prolonged to the projections of the lane ends p and q."""
    if len(line) == 0:
        return np.stack([p, q])
    if len(line) == 1:
        t = (q - p) / max(np.linalg.norm(q - p), 1e-9)
        return np.stack([line[0] + ((p - line[0]) @ t) * t, line[0], line[0] + ((q - line[0]) @ t) * t])
    out = [line]
    d_start, d_end = _end_directions(line, dirs)
    for end, d, tip in ((0, d_start, p), (-1, d_end, q)):
        reach = float((tip - line[end]) @ d)
        if reach > 0:
            out.insert(0 if end == 0 else len(out), (line[end] + reach * d)[None])
    return np.concatenate(out)


# A corridor's centre-line point is moved mid-way between its rows' centre lines only when
# that is this many row spacings away or less (``lane_lines``)
MAX_MOVE_SPACINGS = 0.25
END_TRIM_SPACINGS = 1.0  # ... unmoved points this near an end of the line are left to ``_to_ends``


def lane_corridors(mask: np.ndarray, angle: float, spacing: float, dirs: RowDirections,
                   config: Config = DEFAULT, corridors: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The free corridors ``lane_lines`` traces lanes along: (labels (H, W) int32, 4-connected
    parts of the field's free space between the rows closed along their direction; their
    boxes (N, 4) x, y, w, h)."""
    if corridors is None:
        from .gaps import bridge_gaps

        corridors = bridge_gaps(mask, config.max_gap_spacings * spacing, spacing)
    corridors = np.asarray(corridors, bool) | np.asarray(mask, bool)
    closed = _close_rows(corridors, angle, spacing, dirs)
    free = (field_region(closed, spacing) & ~closed).astype(np.uint8)
    _, lanes_img, stats, _ = cv2.connectedComponentsWithStats(free, connectivity=4)
    return lanes_img, stats


def lane_lines(mask: np.ndarray, waypoints: OrderedWaypoints, angle: float, spacing: float,
               dirs: RowDirections, rows: list[RowLine], row_ids: np.ndarray, blocks: np.ndarray,
               config: Config = DEFAULT, corridors: np.ndarray | None = None,
               given: list | None = None, labelled: tuple | None = None) -> list[LaneLine]:
    """The centre line of each planned lane (see the module docstring). corridors: the mask
    the path was planned on (see ``row_map``). given: per lane (consecutive pair), its
    corridor's centre line (K >= 2, 2) as the ordering traced it, or None: a given line is
    the lane's, prolonged to its ends, instead of slices across the chord (which cut across
    the rows of a lane that bends far from its chord: an L, a hairpin). labelled:
    ``lane_corridors`` of the same arguments, when already computed."""
    wp_xy = np.asarray(waypoints.xy, float).reshape(-1, 2)
    n_pairs = len(wp_xy) // 2
    if n_pairs == 0:
        return []
    lanes_img, stats = labelled or lane_corridors(mask, angle, spacing, dirs, config, corridors)
    p, q = wp_xy[0 : 2 * n_pairs : 2], wp_xy[1 : 2 * n_pairs : 2]
    u = _unit(dirs.angles(p))
    u = np.where((np.einsum("ij,ij->i", q - p, u) < 0)[:, None], -u, u)
    u_q = _unit(dirs.angles(q))  # from q back towards p
    u_q = np.where((np.einsum("ij,ij->i", p - q, u_q) < 0)[:, None], -u_q, u_q)
    step = max(1.0, config.rowmap_step_spacings * spacing)
    given = list(given or []) + [None] * max(0, n_pairs - len(given or []))
    guides = [_corridor_guide(lanes_img, stats[:, :4], p[i], q[i], u[i], u_q[i], spacing, step)
              if given[i] is None else oriented_between(given[i], p[i], q[i]) for i in range(n_pairs)]
    sizes = np.array([len(g) for g in guides])
    lines = [np.asarray(r.xy, float).reshape(-1, 2) for r in rows]
    mids, widths = _mid_way(np.concatenate(guides) if sizes.sum() else np.zeros((0, 2)), row_ids, lines, dirs, spacing)
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    out = []
    for i in range(n_pairs):
        line, w = mids[bounds[i] : bounds[i + 1]], widths[bounds[i] : bounds[i + 1]]
        if given[i] is not None:
            # the corridor's own centre line (mid-way between the rows' pixel edges), each
            # point moved mid-way between the rows' centre lines where that is near: where
            # rows bend, their centre lines (slices across their own axis) can be far off
            # (an unmoved point at either end, past the rows beside it, is left to _to_ends)
            moved = np.isfinite(w) & (np.hypot(*(line - guides[i]).T) <= MAX_MOVE_SPACINGS * spacing)
            line = np.where(moved[:, None], line, guides[i])
            if moved.any():
                # only the unmoved points within END_TRIM_SPACINGS of either end go: a longer
                # unmoved run is the corridor's own line (the second leg of an L whose rows'
                # centre lines are far off), and cutting it left _to_ends a straight line
                # across the rows to the lane's far end (dev img104 lanes 6 and 8 ended 70-85 m
                # from their other waypoint, across 3-4 rows; a QA review)
                at = np.flatnonzero(moved)
                s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
                lo = at[0] if s[at[0]] <= END_TRIM_SPACINGS * spacing else 0
                hi = at[-1] if s[-1] - s[at[-1]] <= END_TRIM_SPACINGS * spacing else len(line) - 1
                line, w = line[lo : hi + 1], w[lo : hi + 1]
        elif np.isfinite(w).any():  # points with a row on one side only are off-centre
            line, w = line[np.isfinite(w)], w[np.isfinite(w)]
        line = _to_ends(line, p[i], q[i], dirs)
        mid = line[len(line) // 2]
        block = int(sample_at(blocks, mid[None])[0])
        first = 2 * i
        out.append(LaneLine(
            lane_id=int(waypoints.lane[first]), order=i,
            direction="AB" if int(waypoints.group[first]) == GROUP_A else "BA",
            xy=line, width_px=float(np.median(w[np.isfinite(w)])) if np.isfinite(w).any() else float(spacing),
            block=block,
        ))  # fmt: skip
    return out


def map_rows(mask: np.ndarray, config: Config = DEFAULT, spacing_px: float | None = None) -> tuple | None:
    """The part of ``row_map`` that needs the mask alone (``deepway plan`` builds it in the
    background while the path is planned): (angle, spacing, directions, rows, row ids,
    blocks, block areas), or None for a mask without a row direction."""
    mask = np.asarray(mask, bool)
    angle = row_angle(mask, config)
    if angle is None:
        return None
    angle = (angle + np.pi / 2) % np.pi - np.pi / 2  # rows run towards +x (up when vertical)
    from .spacing import measured_spacing_px  # rasterio: imported when needed

    spacing = float(spacing_px or measured_spacing_px(mask) or DEFAULT_SPACING_PX)
    dirs = RowDirections(mask, spacing)
    rows, row_ids, blocks, block_area = row_lines(without_specks(mask, spacing), angle, spacing, dirs, config)
    return angle, spacing, dirs, rows, row_ids, blocks, block_area


# A part of the mask of fewer pixels than this many row spacings (and at most 3 px) is a speck,
# not a piece of row: the rows' closing along their direction strung a noisy mask's specks
# into rows (2 % salt noise between 40 rows: 377 rows; a QA review)
SPECK_SPACINGS = 0.25


def without_specks(mask: np.ndarray, spacing: float) -> np.ndarray:
    """``mask`` without its 8-connected parts of fewer than max(4, SPECK_SPACINGS x spacing)
    pixels (the mask itself when it has none)."""
    limit = max(4.0, SPECK_SPACINGS * spacing)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(np.asarray(mask, np.uint8), connectivity=8)
    small = stats[:, cv2.CC_STAT_AREA] < limit
    small[0] = False
    if not small.any():
        return mask
    return np.asarray(mask, bool) & ~small[labels]


def row_map(mask: np.ndarray, waypoints: OrderedWaypoints, config: Config = DEFAULT,
            spacing_px: float | None = None, corridors: np.ndarray | None = None,
            left_out: list | None = None, given: list | None = None,
            left_out_given: list | None = None, rows_mapped=None) -> RowMap:
    """Rows, planned lanes and blocks of a mask (bool, True = row), all in its pixel frame.

    waypoints: the ordered waypoints the plan drives (consecutive pairs are lanes).
    spacing_px: the row spacing when known (the pipeline's; default: measured on the mask,
    ``rows.spacing.estimate_row_spacing``, as ``order`` does). corridors: the mask the path
    was planned on, its gaps bridged (the pipeline's ``bridge_gaps`` of ``--max-gap``), whose
    free corridors are the lanes; None: ``mask`` with its gaps shorter than
    ``config.max_gap_spacings`` row spacings bridged. The rows (and their gaps) are ``mask``'s.
    left_out: the two ends (2, 2) of each lane left out: their lines are traced along their
    corridors as the planned lanes' are (``RowMap.left_out_lines``; None where the line does not
    reach both ends within a row spacing). given, left_out_given: the corridors' centre lines
    of the lanes planned (per consecutive pair of ``waypoints``) and of those left out, or
    None (``lane_lines``). rows_mapped: a function returning ``map_rows`` of the same mask,
    config and spacing_px (started earlier), or None: mapped here."""
    mask = np.asarray(mask, bool)
    mapped = map_rows(mask, config, spacing_px) if rows_mapped is None else rows_mapped()
    if mapped is None:
        return RowMap([], [], float(spacing_px or DEFAULT_SPACING_PX), 0.0, np.zeros(1))
    angle, spacing, dirs, rows, row_ids, blocks, block_area = mapped
    labelled = lane_corridors(mask, angle, spacing, dirs, config, corridors)  # traced once for both calls
    lanes = lane_lines(mask, waypoints, angle, spacing, dirs, rows, row_ids, blocks, config, corridors, given,
                       labelled)
    out_lines = []
    if left_out:
        ends = np.concatenate([np.asarray(e, float).reshape(2, 2) for e in left_out])
        n = len(left_out)
        pairs = OrderedWaypoints(ends, np.ones(2 * n), np.tile([GROUP_A, 1 - GROUP_A], n), np.repeat(np.arange(n), 2))
        for k, lane in enumerate(lane_lines(mask, pairs, angle, spacing, dirs, rows, row_ids, blocks, config,
                                            corridors, left_out_given, labelled)):
            a, b = ends[2 * k], ends[2 * k + 1]
            xy = np.asarray(lane.xy, float)
            ok = (len(xy) >= 2 and np.isfinite(xy).all()
                  and max(np.hypot(*(xy[0] - a)), np.hypot(*(xy[-1] - b))) <= spacing)
            out_lines.append(xy if ok else None)
    return RowMap(rows, lanes, spacing, float(angle), block_area, out_lines)


def neighbour_spacings(rm: RowMap) -> np.ndarray:
    """Centre-to-centre distance (px) between each row and the next one across the field in
    the same block: the median distance from one's vertices to the other's line."""
    out = []
    for a, b in zip(rm.rows[:-1], rm.rows[1:]):
        if a.block != b.block or a.block == 0:
            continue
        pts, line = shapely.points(a.xy), shapely.LineString(b.xy)
        at = shapely.line_locate_point(line, pts)
        beside = (at > 0) & (at < line.length)  # where the rows run side by side, not past an end
        if beside.any():
            out.append(float(np.median(shapely.distance(pts[beside], line))))
    return np.array(out)


@dataclass(frozen=True)
class RowStats:
    """The row map of a whole raster in metres: rows, their total length, the spacing between
    neighbouring rows (mean and standard deviation) and the area of each block (m2)."""

    rows: int
    row_length_m: float
    spacing_mean_m: float | None
    spacing_std_m: float | None
    block_areas_m2: list[float]
    _spacings: tuple[float, ...] = ()  # each neighbouring pair's spacing (m), for adding windows up


def describe_rows(info, spacing_px: float, config: Config = DEFAULT, windows=None) -> RowStats:
    """``RowStats`` of a field raster (``types.FieldInfo``; its row spacing in src px), or of
    its ``windows`` (src px (col, row, width, height) each: its blocks, ``rows.blocks``), the
    rows of all added up. Each is read with about RESAMPLE_SPACING_PX px per spacing (never
    finer than the raster) and at most MAX_DESCRIBE_PX pixels, so large rasters stay quick
    (a small field in a 16,000 px raster read whole at that size had 4 rows for 36)."""
    if windows is not None and len(windows) and tuple(windows[0]) != (0, 0, info.width, info.height):
        stats = [_describe_window(info, spacing_px, config, w) for w in windows]
        gaps = [g for st in stats for g in st._spacings]
        return RowStats(rows=sum(st.rows for st in stats), row_length_m=sum(st.row_length_m for st in stats),
                        spacing_mean_m=float(np.mean(gaps)) if gaps else None,
                        spacing_std_m=float(np.std(gaps)) if gaps else None,
                        block_areas_m2=[a for st in stats for a in st.block_areas_m2])
    return _describe_window(info, spacing_px, config, None)


def _describe_window(info, spacing_px: float, config: Config, window) -> RowStats:
    from rasterio.windows import Window

    from ..field.raster import read_mask

    w, h = (info.width, info.height) if window is None else (window[2], window[3])
    ratio = max(1.0, spacing_px / RESAMPLE_SPACING_PX, math.sqrt(w * h / MAX_DESCRIBE_PX))
    occ, valid = read_mask(info, None if window is None else Window(*window), ratio=ratio)
    mask = occ & valid
    rm = row_map(mask, OrderedWaypoints(np.zeros((0, 2)), np.zeros(0), np.zeros(0, int), np.zeros(0, int)),
                 config, spacing_px=spacing_px / ratio)  # fmt: skip
    (ex, ey), (nx, ny) = info.ground_jacobian
    px_m2 = abs(ex * ny - ey * nx) * ratio * ratio  # ground area of one mask pixel

    def along_m(line: RowLine) -> float:
        d = np.diff(line.xy, axis=0)
        metres = np.hypot(ex * d[:, 0] + ey * d[:, 1], nx * d[:, 0] + ny * d[:, 1]) * ratio
        return float(metres.sum())

    across = info.metres_per_px(rm.angle + np.pi / 2) * ratio
    spacings = neighbour_spacings(rm) * across
    with_rows = {r.block for r in rm.rows if r.block > 0}
    return RowStats(
        rows=len(rm.rows),
        row_length_m=float(sum(along_m(r) for r in rm.rows)),
        spacing_mean_m=float(spacings.mean()) if len(spacings) else None,
        spacing_std_m=float(spacings.std()) if len(spacings) else None,
        # the blocks that hold a row (a speck's own closing is no block: a noisy mask listed
        # 48 blocks of 1-3 m2 beside its one; a QA review)
        block_areas_m2=[float(a * px_m2) for b, a in enumerate(rm.block_area_px) if b in with_rows],
        _spacings=tuple(float(v) for v in spacings),
    )
