"""Conversion between the two waypoint placement conventions (see ``deepway_gis.learn.synth``).

Both are built from the ends of the two rows beside a lane, on one side of the field. With s
the lane's width across the rows, delta >= 0 how far one row end lies beyond the other along
the rows, and u the row direction pointing into the field:

- ``"followup"``: mid-lane, level with the end of the shorter row (the lane's entrance).
- ``"paper"`` (DeepWay's text and Fig. 2): the point of the circle of radius d / 2 around the
  midpoint of the two ends, d = sqrt(s^2 + delta^2), in the rows' direction; that is
  (sqrt(s^2 + delta^2) - delta) / 2 past the shorter row's end: s / 2 where the ends are level,
  less where one row sticks out.

``convert_placement`` moves each waypoint by that depth along u (forward for followup ->
paper, back for paper -> followup), with s and delta measured on the mask at the point. It is
the same geometric step for every field, derived from the two definitions, never fitted to a
test set.

Measured on the 100 satellite masks, which carry both public annotations: the median distance
from each paper label to the nearest follow-up label is 5.0 px; after converting the paper
labels to the follow-up placement it is 0.80 px (0.81 px the other way round): ``python -m
deepway_gis.learn.placement ../shared/datasets/satellite waypoints_deepway_paper.csv waypoints.csv
paper followup``.

The local row direction is the structure tensor of the mask (its gradients run across the
rows), summed over a window of ``TENSOR_WINDOW_SPACINGS`` row spacings so curved rows are followed; the
side into the field is the side with more occupied pixels within a few spacings. A row's end
is its outermost occupied pixel along u, 0.2 to 0.8 spacings to one side of the point.

Frames: xy and the result are continuous px of ``mask`` (the centre of pixel (i, j) is
(i + 0.5, j + 0.5)), whichever grid the mask is in.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..rows.direction import row_directions, tensor_integrals
from ..rows.geometry import inward_sign, sample_at
from .synth import PLACEMENTS

END_SEARCH_SPACINGS = (-3.0, 6.0)  # along u from the point, where a row's end is looked for
END_BAND_SPACINGS = (0.2, 0.8)  # across the rows, to each side: the row beside the lane
TENSOR_WINDOW_SPACINGS = 1.5  # half side of the tensor window: a few rows around the point
MIN_SPACING_PX = 2.0


def convert_placement(
    xy: np.ndarray, mask: np.ndarray, src: str, dst: str, row_spacing_px: float | None = None
) -> np.ndarray:
    """Move waypoints (N, 2) px from the ``src`` convention to ``dst`` along the rows.

    row_spacing_px: the row spacing in px of ``mask``; None estimates it from the waypoints
    themselves (distance to the nearest other waypoint, measured across the rows). Each point
    moves along the rows by (sqrt(s^2 + delta^2) - delta) / 2 (module docstring): s its lane's
    width (``lane_widths``, half a spacing past the shorter row's end), delta the step between
    the two row ends beside it (``row_ends``).
    Returns a new (N, 2) float array; unchanged when src == dst or there are no points.
    """
    for name in (src, dst):
        if name not in PLACEMENTS:
            raise ValueError(f"placement must be one of {PLACEMENTS}, not {name!r}")
    xy = np.asarray(xy, float).reshape(-1, 2)
    if src == dst or len(xy) < 1 or not np.any(mask):
        return xy.copy()
    mask = np.asarray(mask, bool)
    integrals = tensor_integrals(mask)
    spacing = row_spacing_px
    if spacing is None:
        nearest = _nearest_offsets(xy)
        if nearest is None:
            return xy.copy()
        coarse = float(np.median(np.linalg.norm(nearest, axis=1)))  # >= the spacing
        u = row_directions(integrals, xy, TENSOR_WINDOW_SPACINGS * coarse)
        spacing = spacing_from_waypoints(xy, u)
        if spacing is None:
            return xy.copy()
    u = inward_directions(mask, integrals, xy, spacing)
    ends = row_ends(mask, xy, u, spacing)
    delta = np.abs(ends[:, 0] - ends[:, 1])
    delta = np.where(np.isfinite(delta), delta, 0.0)  # a lane at the field's edge: level ends
    sign = 1.0 if dst == "paper" else -1.0
    probe = xy + (0.5 * spacing * u if dst == "paper" else 0.0)  # the lane, past the shorter end
    lane = lane_widths(mask, probe, u, spacing)
    depth = (np.sqrt(lane**2 + delta**2) - delta) / 2
    return xy + sign * depth[:, None] * u


def inward_directions(mask: np.ndarray, integrals, xy: np.ndarray, spacing: float) -> np.ndarray:
    """(N, 2) unit row directions at points xy pointing into the field (``row_directions`` over
    TENSOR_WINDOW_SPACINGS spacings, signed by ``inward_sign``)."""
    u = row_directions(integrals, xy, TENSOR_WINDOW_SPACINGS * spacing)
    return u * inward_sign(mask, xy, u, spacing)[:, None]


def row_ends(mask: np.ndarray, xy: np.ndarray, u: np.ndarray, spacing: float) -> np.ndarray:
    """(N, 2) position along u (px, from each point) of the end of the row on each side of it:
    its outermost occupied pixel within END_BAND_SPACINGS across and END_SEARCH_SPACINGS
    along; NaN where a side has no row. u: (N, 2) unit directions into the field."""
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    t = np.arange(END_SEARCH_SPACINGS[0] * spacing, END_SEARCH_SPACINGS[1] * spacing, 0.5)
    across = np.linspace(*END_BAND_SPACINGS, max(3, int(np.ceil(0.6 * spacing / 0.5)))) * spacing
    out = np.full((len(xy), 2), np.nan)
    for k, sign in enumerate((1.0, -1.0)):
        pts = (xy[:, None, None, :] + t[None, :, None, None] * u[:, None, None, :]
               + sign * across[None, None, :, None] * normal[:, None, None, :])
        hit = sample_at(mask, pts).any(axis=2)  # (N, T)
        out[:, k] = np.where(hit.any(axis=1), t[np.argmax(hit, axis=1)], np.nan)
    return out


def lane_widths(mask: np.ndarray, xy: np.ndarray, u: np.ndarray, spacing: float) -> np.ndarray:
    """(N,) centre-to-centre width (px) of the lane at each point, measured across the rows.

    The free gap to the first occupied pixel on each side (up to 1.5 spacings, 0.5 px steps)
    plus the row width, taken as spacing - median gap; ``spacing`` where a side has no row.
    """
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    steps = np.arange(0.5, 1.5 * spacing, 0.5)
    gaps = []
    for sign in (1.0, -1.0):
        pts = xy[:, None, :] + sign * steps[None, :, None] * normal[:, None, :]
        hit = sample_at(mask, pts)
        first = np.where(hit.any(axis=1), steps[np.argmax(hit, axis=1)], np.nan)
        gaps.append(first)
    gap = gaps[0] + gaps[1]
    ok = np.isfinite(gap)
    if not ok.any():
        return np.full(len(xy), spacing)
    width = spacing - float(np.median(gap[ok]))
    return np.where(ok, gap + width, spacing)


def _nearest_offsets(xy: np.ndarray) -> np.ndarray | None:
    """(N, 2) offset from each point to its nearest other point; None for fewer than 3."""
    if len(xy) < 3:
        return None
    diff = xy[None, :, :] - xy[:, None, :]
    dist = np.linalg.norm(diff, axis=2)
    np.fill_diagonal(dist, np.inf)
    return diff[np.arange(len(xy)), np.argmin(dist, axis=1)]


def spacing_from_waypoints(xy: np.ndarray, u: np.ndarray) -> float | None:
    """Row spacing (px) from waypoints: nearest-neighbour offsets measured across the rows
    (u: (N, 2) unit row directions at the points)."""
    nearest = _nearest_offsets(xy)
    if nearest is None:
        return None
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    across = np.abs(np.sum(nearest * normal, axis=1))
    across = across[across >= MIN_SPACING_PX]
    return float(np.median(across)) if len(across) else None


def annotation_gap(directory, src_csv: str, dst_csv: str, src: str, dst: str) -> tuple[np.ndarray, np.ndarray]:
    """Distances (px) from each ``src_csv`` label to the nearest ``dst_csv`` label of the same
    image of a dataset, as annotated and after ``convert_placement(src -> dst)``."""
    from .dataset import read_dataset, read_waypoints_csv

    other, _ = read_waypoints_csv(Path(directory) / dst_csv)
    raw, converted = [], []
    for rec in read_dataset(directory, src_csv):
        target = other.get(rec.name)
        if target is None or len(target) == 0 or len(rec.xy) == 0:
            continue
        moved = convert_placement(rec.xy, rec.mask, src, dst)
        for pts, out in ((rec.xy, raw), (moved, converted)):
            out.append(np.min(np.linalg.norm(pts[:, None] - target[None], axis=2), axis=1))
    return np.concatenate(raw), np.concatenate(converted)


def _label_geometry(mask: np.ndarray, xy: np.ndarray):
    """(xy, spacing, u, ends) at labels xy from the mask: the labels as (N, 2) floats, row
    spacing (px), inward row directions (N, 2) and ``row_ends`` (N, 2); None for fewer than 4
    labels or no measurable spacing."""
    mask = np.asarray(mask, bool)
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy) < 4 or not mask.any():
        return None
    integrals = tensor_integrals(mask)
    spacing = spacing_from_waypoints(xy, row_directions(integrals, xy, 30.0))
    if spacing is None:
        return None
    u = inward_directions(mask, integrals, xy, spacing)
    return xy, spacing, u, row_ends(mask, xy, u, spacing)


def label_depths(mask: np.ndarray, xy: np.ndarray) -> np.ndarray | None:
    """(N, 2) depth of each label past the drawn ends of its two adjacent rows, in row spacings
    along the local row direction into the field: (past the shorter row's end, past the
    longer's); NaN where a side has no row. None for fewer than 4 labels.

    Measured from the mask alone (``row_ends``), so any annotation can be compared with any
    generator.
    """
    geometry = _label_geometry(mask, xy)
    if geometry is None:
        return None
    _, spacing, _, ends = geometry
    return np.stack([-np.max(ends, axis=1), -np.min(ends, axis=1)], axis=1) / spacing


def single_row_steps(mask: np.ndarray, xy: np.ndarray) -> np.ndarray | None:
    """(P,) for each pair of neighbouring labels at one end of the field (the next lane across,
    0.6 to 1.6 spacings away), the step of the row between them against the rows beyond, in
    spacings: positive where that row ends inside both neighbours' ends (a single short row),
    by the smaller of its two steps; negative where it sticks out past both (a single long
    row); 0 otherwise. None for fewer than 4 labels.

    Measured from the mask alone, like ``label_depths``: it compares how often single rows
    are cut short in a dataset and in a generator."""
    geometry = _label_geometry(mask, xy)
    if geometry is None:
        return None
    xy, spacing, u, ends = geometry
    normal = np.stack([-u[:, 1], u[:, 0]], axis=1)
    d = xy[None, :, :] - xy[:, None, :]  # d[i, j] = xy_j - xy_i
    across = np.einsum("ijk,ik->ij", d, normal) / spacing
    along = np.einsum("ijk,ik->ij", d, u) / spacing
    near = ((u @ u.T) > 0.5) & (across > 0.6) & (across < 1.6) & (np.abs(along) < 4.0)
    out = []
    for i in range(len(xy)):
        cand = np.flatnonzero(near[i])
        if len(cand) == 0:
            continue
        j = cand[np.argmin(np.abs(across[i, cand] - 1.0))]
        if not (np.isfinite(ends[i]).all() and np.isfinite(ends[j]).all()):
            continue
        # the row between i and j is on i's +normal side (ends[i, 0]) and j's -normal side
        step_i = (ends[i, 0] - ends[i, 1]) / spacing
        step_j = (ends[j, 1] - ends[j, 0]) / spacing
        if step_i > 0 and step_j > 0:
            out.append(min(step_i, step_j))
        elif step_i < 0 and step_j < 0:
            out.append(max(step_i, step_j))
        else:
            out.append(0.0)
    return np.array(out)


def _dataset_stack(measure, directory, csv: str, limit: int | None) -> np.ndarray:
    from .dataset import read_dataset

    parts = []
    for k, rec in enumerate(read_dataset(directory, csv)):
        if limit is not None and k >= limit:
            break
        value = measure(rec.mask, rec.xy)
        if value is not None and len(value):
            parts.append(value)
    return np.concatenate(parts) if parts else np.zeros(0)


def dataset_label_depths(directory, csv: str = "waypoints.csv", limit: int | None = None) -> np.ndarray:
    """``label_depths`` of every label of a dataset, stacked (rows with NaN dropped)."""
    out = _dataset_stack(label_depths, directory, csv, limit).reshape(-1, 2)
    return out[np.isfinite(out).all(axis=1)]


def dataset_single_row_steps(directory, csv: str = "waypoints.csv", limit: int | None = None) -> np.ndarray:
    """``single_row_steps`` of every field of a dataset, stacked."""
    return _dataset_stack(single_row_steps, directory, csv, limit)


def _main(argv: list[str]) -> None:
    import sys

    if argv[:1] == ["depth"] and len(argv) in (2, 3):
        depth = dataset_label_depths(*argv[1:])
        if len(depth) == 0:
            sys.exit("no labels to measure")
        print(f"{len(depth)} labels; depth past the shorter row's end: median {np.median(depth[:, 0]):.3f}"
              f" spacings; past the longer row's end: median {np.median(depth[:, 1]):.3f}")
        return
    if argv[:1] == ["steps"] and len(argv) in (2, 3, 4):
        limit = int(argv[3]) if len(argv) == 4 else None
        steps = dataset_single_row_steps(argv[1], argv[2] if len(argv) > 2 else "waypoints.csv", limit)
        if len(steps) == 0:
            sys.exit("no labels to measure")
        shares = ", ".join(f"> {t:g}: {100 * np.mean(steps > t):.2f} % short, {100 * np.mean(steps < -t):.2f} % long"
                           for t in (0.5, 1.0, 1.5, 2.5))
        print(f"{len(steps)} pairs of neighbouring lane ends; single rows stepped by more than (spacings) {shares}")
        return
    if len(argv) != 5:
        sys.exit("usage: python -m deepway_gis.learn.placement DATASET SRC.csv DST.csv SRC DST\n"
                 "       python -m deepway_gis.learn.placement depth DATASET [CSV]\n"
                 "       python -m deepway_gis.learn.placement steps DATASET [CSV [LIMIT]]")
    gap_raw, gap_conv = annotation_gap(*argv)
    for label, gap in (("as annotated", gap_raw), ("converted", gap_conv)):
        print(f"{label:13s} median {np.median(gap):.2f} px, 90th percentile {np.percentile(gap, 90):.2f} px")


if __name__ == "__main__":
    import sys

    _main(sys.argv[1:])
