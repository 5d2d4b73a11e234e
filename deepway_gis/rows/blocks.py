"""Stage ``blocks``: one raster -> the fields planned on their own (blocks of rows, or parcels).

A raster may hold several separate blocks of rows (an orthomosaic over a farm), or the user
gives field boundaries (a parcel layer). Each becomes a ``FieldPart``: a window of the raster
and a polygon; the pipeline reads only that window and treats pixels outside the polygon as
background (``read_part``). A raster that is one block is one part covering it all, with no
polygon, planned exactly like a raster without parts.

Blocks are found on a decimated max-rule read (``sample px``: src = sample * (dx, dy), so
rows never vanish): a morphological closing with a rectangle oriented along the rows (the
field's estimated row direction) merges the rows of a block into one region, connected
components give the blocks, and components smaller than ``Config.block_min_area_m2`` on the
ground are dropped.

Frames: ``FieldPart.window`` is src px (col_off, row_off, width, height), integers;
``FieldPart.polygon`` is a shapely geometry in continuous src px (pixel centre at index
+ 0.5); parcel files are in any CRS and are reprojected to the raster's ``crs``, then to src
px with the raster's affine transform.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .. import georef
from ..config import DEFAULT, Config
from ..errors import InputError
from ..field.parcels import FieldPart, _parcel_id, parcel_attrs, read_part, whole_raster
from ..types import FieldInfo, RowSpacing

BLOCK_SAMPLE_MAX_SIDE = 4096  # decimated read for block finding: at most 16 M px (16 MB)
BLOCK_SAMPLE_SPACING_PX = 4.0  # rows at least this many sample px apart, so gaps between blocks survive
PART_SPACING_PX = 1024  # side of the full-resolution read that measures a part's row spacing


# A raster of one block is planned whole, unless it holds over CROP_MIN_PX px and the block's
# window (with its margin) at most CROP_MAX_SHARE of them: then in that window. (The public
# sets' 800 x 800 masks and the samples are planned whole, as before.)
CROP_MIN_PX = 4_000_000
CROP_MAX_SHARE = 0.25


def split_field(path, config: Config = DEFAULT, invert: bool = False,
                parcels=None) -> tuple[FieldInfo, list[FieldPart]]:
    """Open and check a raster as ``pipeline.plan_field`` does (same errors, same order),
    then split it into the parcels of ``parcels`` (``parcel_parts``) when given, else into
    its blocks (``find_blocks``)."""
    from ..field.raster import check_occupancy, open_field

    from .scale import check_given_spacing

    info = open_field(path, invert=invert, threshold=config.mask_threshold, rows_value=config.rows_value)
    check_occupancy(info, config)
    check_given_spacing(info, config)
    if parcels is not None:
        return info, parcel_parts(info, parcels, config)
    return info, find_blocks(info, config)


def _oriented_kernel(angle: float, along: float, across: float) -> np.ndarray:
    """uint8 structuring element: a rectangle ``along`` x ``across`` px, its long side at
    ``angle`` (radians from +x towards +y, the rows' direction)."""
    u = np.array([math.cos(angle), math.sin(angle)])
    half = 0.5 * math.hypot(along, across)
    r = math.ceil(half)
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    a = np.abs(xx * u[0] + yy * u[1])
    c = np.abs(-xx * u[1] + yy * u[0])
    return ((a <= along / 2) & (c <= across / 2)).astype(np.uint8)


def _component_polygon(component: np.ndarray, x0: int, y0: int, dx: float, dy: float):
    """Shapely geometry (src px) of one component's crop (uint8, sample px; its top-left at
    sample px (x0, y0)), holes included, grown by 1.5 sample px so that every src pixel of
    the component is inside (cv2 traces the centres of the boundary pixels)."""
    import cv2
    import shapely
    from shapely.geometry import Polygon

    contours, hierarchy = cv2.findContours(component, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    parent = hierarchy[0][:, 3]

    def ring(c: np.ndarray) -> np.ndarray:
        return (c.reshape(-1, 2).astype(float) + 0.5 + [x0, y0]) * [dx, dy]

    pieces = []
    for i in np.flatnonzero(parent == -1):
        shell = ring(contours[i])
        holes = [ring(contours[j]) for j in np.flatnonzero(parent == i) if len(contours[j]) >= 3]
        geom = Polygon(shell, holes) if len(shell) >= 3 else shapely.MultiPoint(shell)
        pieces.append(shapely.make_valid(geom))
    return shapely.union_all(pieces).buffer(1.5 * max(dx, dy))


def _window_around(bounds, margin: float, info: FieldInfo) -> tuple[int, int, int, int]:
    """Integer src px window of ``bounds`` (minx, miny, maxx, maxy) grown by ``margin``,
    clipped to the raster."""
    c0 = max(0, math.floor(bounds[0] - margin))
    r0 = max(0, math.floor(bounds[1] - margin))
    c1 = min(info.width, math.ceil(bounds[2] + margin))
    r1 = min(info.height, math.ceil(bounds[3] + margin))
    return c0, r0, c1 - c0, r1 - r0


def find_blocks(info: FieldInfo, config: Config = DEFAULT, spacing: RowSpacing | None = None) -> list[FieldPart]:
    """Split a raster into its separate blocks of rows, in a stable order (by the top, then
    the left edge of each block), ``field_id`` ``<name>-1``, ``<name>-2``, ...

    spacing: the raster's row spacing (src px; default: estimated; --row-spacing wins). One block (or none big
    enough) gives ``[whole_raster(info)]``. Raises InputError for an unreadable raster.
    """
    import cv2

    from ..field.raster import read_mask
    from .scale import field_spacing

    spacing = field_spacing(info, config, spacing)[0]  # --row-spacing wins
    s = spacing.spacing_px
    d = max(1.0, s / BLOCK_SAMPLE_SPACING_PX, max(info.width, info.height) / BLOCK_SAMPLE_MAX_SIDE)
    shape = (max(1, round(info.height / d)), max(1, round(info.width / d)))
    dx, dy = info.width / shape[1], info.height / shape[0]
    occ, valid = read_mask(info, out_shape=shape)
    mask = (occ & valid).astype(np.uint8)
    kernel = _oriented_kernel(spacing.angle, config.block_gap_along_spacings * s / d,
                              config.block_gap_across_spacings * s / d)
    pad = kernel.shape[0]
    closed = cv2.morphologyEx(np.pad(mask, pad), cv2.MORPH_CLOSE, kernel)[pad:-pad, pad:-pad]
    n, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
    (ex, ey), (nx, ny) = info.ground_jacobian
    m2_per_sample = abs(ex * ny - ey * nx) * dx * dy
    big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] * m2_per_sample >= config.block_min_area_m2]

    def box(i: int) -> tuple[int, ...]:
        """Component i's bounding box (x, y, width, height) in samples."""
        return tuple(int(stats[i, j]) for j in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                cv2.CC_STAT_HEIGHT))
    if len(big) == 1 and info.width * info.height > CROP_MIN_PX:
        # one block in a large raster: planned in its window (a small field in an 8,000 px
        # raster was refused as a 69 M px field; the same raster with two blocks was cropped)
        x0, y0, w, h = box(big[0])
        bounds = (x0 * dx, y0 * dy, (x0 + w) * dx, (y0 + h) * dy)
        window = _window_around(bounds, config.block_margin_spacings * s, info)
        if window[2] * window[3] <= CROP_MAX_SHARE * info.width * info.height:
            return [FieldPart(info.name, window, None, spacing=spacing)]
    if len(big) <= 1:
        return [whole_raster(info, spacing)]
    big.sort(key=lambda i: (stats[i, cv2.CC_STAT_TOP], stats[i, cv2.CC_STAT_LEFT]))
    parts = []
    for k, i in enumerate(big):
        x0, y0, w, h = box(i)
        crop = (labels[y0 : y0 + h, x0 : x0 + w] == i).astype(np.uint8)
        poly = _component_polygon(crop, x0, y0, dx, dy)
        window = _window_around(poly.bounds, config.block_margin_spacings * s, info)
        parts.append(FieldPart(f"{info.name}-{k + 1}", window, poly))
    return parts


def part_row_spacing(info: FieldInfo, part: FieldPart) -> RowSpacing | None:
    """Row spacing (src px) of a part: ``part.spacing``, else measured on a full-resolution
    square of at most PART_SPACING_PX a side around a point inside its polygon. None when
    the part holds too few rows to measure (the caller falls back to the whole raster's)."""
    from .spacing import estimate_row_spacing

    if part.spacing is not None:
        return part.spacing
    c0, r0, w, h = part.window
    side_w, side_h = min(w, PART_SPACING_PX), min(h, PART_SPACING_PX)
    if part.polygon is not None:
        p = part.polygon.point_on_surface()
        cx, cy = p.x, p.y
    else:
        cx, cy = c0 + w / 2, r0 + h / 2
    wc = int(min(max(c0, cx - side_w / 2), c0 + w - side_w))
    wr = int(min(max(r0, cy - side_h / 2), r0 + h - side_h))
    sub = FieldPart(part.field_id, (wc, wr, side_w, side_h), part.polygon)
    mask = read_part(info, sub, (side_h, side_w))
    if not mask.any():
        return None
    try:
        return estimate_row_spacing(mask, max_px=PART_SPACING_PX)
    except InputError:
        return None


OVERLAP_WARN_M2 = 1.0  # parcels sharing this much ground or more are named in a warning


def parcel_parts(info: FieldInfo, parcels, config: Config = DEFAULT) -> list[FieldPart]:
    """One part per parcel that overlaps the raster, in the layer's order. field_id: the
    parcel's id (else name, else ``<raster>-<row number>``), made unique with ``-2``, ``-3`` (``unique_ids``).

    parcels: a GeoDataFrame from ``read_parcels`` (any CRS). The window is the parcel's
    bounds inside the raster plus ``block_margin_spacings`` row spacings (estimated on the
    raster, so the path can turn at the row ends). Raises InputError when no parcel overlaps
    the raster.
    """
    import shapely
    from shapely.geometry import box

    local = parcels.to_crs(info.crs.to_wkt())
    extent = box(0, 0, info.width, info.height)
    columns = [c for c in local.columns if c != local.geometry.name]
    records = local[columns].to_dict("records")
    spacing = None
    parts = []
    outside = []
    for i, geom in enumerate(local.geometry):
        src = shapely.transform(geom, lambda xy: georef.crs_to_src(xy, info.transform))
        src = src.buffer(0).intersection(extent)
        if src.is_empty or src.area <= 0:
            outside.append(_parcel_id(parcel_attrs(records[i], columns), f"row {i + 1}"))
            continue
        if spacing is None:
            from .scale import field_spacing

            spacing = field_spacing(info, config)[0]  # --row-spacing wins
        attrs = parcel_attrs(records[i], columns)
        fid = _parcel_id(attrs, f"{info.name}-{i + 1}")
        window = _window_around(src.bounds, config.block_margin_spacings * spacing.spacing_px, info)
        parts.append(FieldPart(fid, window, src, attrs))
    if not parts:
        raise InputError(f"{parcels.attrs.get('source', 'parcels')}: no parcel overlaps the raster {info.path} (check the CRSs: "
                         f"the parcels are in {parcels.crs.to_string()}, the raster in {info.crs_name})")
    ids = unique_ids([p.field_id for p in parts])
    parts = [replace(p, field_id=f) for p, f in zip(parts, ids)]
    warnings = []
    if outside:  # (a parcel of the layer left out without a word was a field silently not planned)
        shown = ", ".join(outside[:5]) + (f" and {len(outside) - 5} more" if len(outside) > 5 else "")
        warnings.append(f"{info.name}: {len(outside)} parcel(s) of the layer do not overlap "
                        f"the raster and are not planned: {shown}")
    # parcels that overlap: the lanes they share are planned, and driven, in both fields
    (ex, ey), (nx, ny) = info.ground_jacobian
    m2_per_px = abs(ex * ny - ey * nx)
    shared = []
    for a in range(len(parts)):
        for b in range(a + 1, len(parts)):
            both = parts[a].polygon.intersection(parts[b].polygon).area * m2_per_px
            if both >= OVERLAP_WARN_M2:
                shared.append(f"{parts[a].field_id} and {parts[b].field_id} ({both:.0f} m2)")
    if shared:
        shown = ", ".join(shared[:5]) + (f" and {len(shared) - 5} more" if len(shared) > 5 else "")
        warnings.append(f"{info.name}: parcels overlap, and the lanes they share are planned in each: {shown}")
    if warnings:
        parts[0] = replace(parts[0], warnings=tuple(warnings))
    return parts


def unique_ids(ids: list[str]) -> list[str]:
    """The ids, each repeat given the first free ``-2``, ``-3``, ... that is no other id of
    the list (A, A, A-2 -> A, A-3, A-2): the same ids whatever the order work finishes in."""
    taken = set(ids)
    out, used = [], set()
    for fid in ids:
        new, k = fid, 2
        while new in used or (new != fid and new in taken):
            new, k = f"{fid}-{k}", k + 1
        used.add(new)
        out.append(new)
    return out
