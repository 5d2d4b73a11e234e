"""Describe field rasters: size, CRS, ground resolution, nodata, occupancy, row spacing, and the
row map: row count, total row length, spacing between neighbouring rows, block areas."""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path
from typing import Annotated

import typer

from .common import RowsValue, Threshold, Verbose, check_numbers, error_line, run, warn


def _occupied_means(info) -> str:
    """What counts as a row px, as the field's value rule reads it (``FieldInfo``)."""
    if info.rows_value is not None:
        return f"value {info.rows_value:g}"
    if info.threshold is not None:
        return f"values {'<' if info.invert else '>='} {info.threshold:g}"
    return "zero" if info.invert else "non-zero"


def _bearing(info, angle: float) -> float:
    """The rows' direction on the ground: degrees clockwise from north, 0-180 (a row has no
    head), from its direction ``angle`` in src px (a rotated or mirrored raster's px frame is
    not the ground's)."""
    import math

    (ex, ey), (nx, ny) = info.ground_jacobian
    dx, dy = math.cos(angle), math.sin(angle)
    east, north = ex * dx + ey * dy, nx * dx + ny * dy
    return math.degrees(math.atan2(east, north)) % 180.0


def _describe(path: Path, invert: bool, threshold: float | None = None, rows_value: float | None = None) -> dict:
    import math

    from deepway_gis.field import raster as field
    from deepway_gis.rows import spacing as scale
    from deepway_gis.rows.rowmap import describe_rows

    from deepway_gis.options import check_value_options

    check_numbers(threshold=threshold, rows_value=rows_value)
    check_value_options(threshold, rows_value, invert)
    info = field.open_field(path, invert=invert, threshold=threshold, rows_value=rows_value)
    occ = field.check_occupancy(info)
    rs = scale.estimate_field_row_spacing(info)
    from deepway_gis.rows.blocks import find_blocks

    # each block of rows in its own window, as deepway plan reads it (a large raster read whole
    # was read too coarse for its rows)
    stats = describe_rows(info, rs.spacing_px, windows=[p.window for p in find_blocks(info, spacing=rs)])
    return {
        "file": str(path),
        # the raster's own size and pixels (``FieldInfo.stretch``: pixels not square on the ground
        # are read on a virtual grid of square ones, whose px the row spacing is given in)
        "width": info.width if info.raster_shape is None else info.raster_shape[1],
        "height": info.height if info.raster_shape is None else info.raster_shape[0],
        "bands": info.count,
        "dtype": info.dtype,
        "crs": info.crs_name,
        "epsg": info.epsg,
        "gsd_x_m": info.gsd_x,
        "gsd_y_m": info.gsd_y,
        "gsd_note": info.gsd_note,
        # a mirrored raster (south-up) is read with its rows in reverse (``FieldInfo.flip_rows``)
        "rows_read_in_reverse": info.flip_rows,
        "centre_lonlat": list(info.centre_lonlat),
        "nodata": info.nodata,
        "valid_fraction": occ.valid_fraction,
        "occupied_fraction": occ.occupied_fraction,
        "fractions_sampled": occ.sampled,
        "occupied_means": _occupied_means(info),
        "row_spacing_px": rs.spacing_px,
        "row_spacing_px_square_grid": info.raster_shape is not None,  # px of the virtual grid
        "row_spacing_m": scale.row_spacing_m(info, rs),
        "row_angle_deg": math.degrees(rs.angle),
        "row_bearing_deg": _bearing(info, rs.angle),
        "row_spacing_quality": rs.quality,
        "rows": stats.rows,
        "row_length_m": stats.row_length_m,
        "row_spacing_mean_m": stats.spacing_mean_m,
        "row_spacing_std_m": stats.spacing_std_m,
        "block_areas_m2": stats.block_areas_m2,
        "warnings": occ.warnings + ([info.values_note] if info.values_note else []),
    }


def _print(d: dict) -> None:
    nodata = "none declared" if d["nodata"] is None else f"{d['nodata']:g}"
    sampled = " (sampled)" if d["fractions_sampled"] else ""
    epsg = f" (EPSG:{d['epsg']})" if d["epsg"] else ""
    lines = [
        f"{d['file']}",
        f"  size        {d['width']} x {d['height']} px, {d['bands']} band, {d['dtype']}",
        f"  crs         {d['crs']}{epsg}",
        (
            f"  resolution  {d['gsd_x_m']:.4g} x {d['gsd_y_m']:.4g} m/px (x, y) at "
            f"{d['centre_lonlat'][1]:.6f}, {d['centre_lonlat'][0]:.6f} (lat, lon)"
        ),
    ]
    if d["gsd_note"]:
        lines.append(f"              {d['gsd_note']}")
    if d["rows_read_in_reverse"]:
        lines.append("              mirrored on the ground (south-up): its rows are read in reverse, as seen from above")
    lines += [
        f"  nodata      {nodata}; valid {d['valid_fraction']:.1%} of the pixels{sampled}",
        f"  occupied    {d['occupied_fraction']:.1%} of the valid pixels ({d['occupied_means']} = occupied)",
        (
            f"  row spacing {d['row_spacing_px']:.2f} px{' (square px, as read)' if d['row_spacing_px_square_grid'] else ''}"
            f" = {d['row_spacing_m']:.3g} m, rows at "
            f"{d['row_angle_deg']:.1f} deg from the raster's +x (clockwise), bearing "
            f"{d['row_bearing_deg']:.1f} deg on the ground (from north), regularity {d['row_spacing_quality']:.2f}"
        ),
    ]
    spread = ("" if d["row_spacing_mean_m"] is None else
              f"; centre to centre {d['row_spacing_mean_m']:.2f} m +- {d['row_spacing_std_m']:.2f} (mean, sd)")
    blocks = ", ".join(f"{i}: {a / 10_000:.2f} ha" for i, a in enumerate(d["block_areas_m2"], start=1))
    lines += [
        f"  rows        {d['rows']} rows, {d['row_length_m']:.0f} m in all{spread}",
        f"  blocks      {len(d['block_areas_m2'])}" + (f" ({blocks})" if blocks else ""),
    ]
    typer.echo("\n".join(lines))


def info(
    fields: Annotated[list[Path], typer.Argument(help="GeoTIFF occupancy masks.")],
    invert: Annotated[bool, typer.Option("--invert", help="Occupied = zero pixels.")] = False,
    threshold: Threshold = None,
    rows_value: RowsValue = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON list instead of text.")] = False,
    verbose: Verbose = False,
) -> None:
    """Describe field rasters: size, CRS, ground resolution, nodata, occupancy, row spacing, rows
    (count, total length, spacing mean and spread) and block areas."""
    results, failed = [], 0
    for path in fields:
        try:
            d = run(partial(_describe, path, invert, threshold, rows_value), verbose)
        except typer.Exit as exc:
            if len(fields) == 1:
                raise
            failed = max(failed, exc.exit_code)
            results.append({"file": str(path), "error": True})
            continue
        results.append(d)
        if not as_json:
            _print(d)
        for w in d["warnings"]:
            warn(w)
    if as_json:
        typer.echo(json.dumps(results, indent=2))
    if failed:
        if len(fields) > 1:
            n_bad = sum("error" in r for r in results)
            error_line(f"{n_bad} of {len(fields)} fields could not be described")
        raise typer.Exit(failed)
