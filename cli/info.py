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
    bearing = math.degrees(math.atan2(east, north)) % 180.0
    return 0.0 if bearing >= 180.0 - 1e-9 else bearing + 0.0  # [0, 180), no -0.0 (atan2(-1e-17, 1) read 180.0)


def _angle_deg(angle: float) -> float:
    """A row direction in the raster's px frame, degrees in (-90, 90] (-90 and 90 are one
    direction: the estimator's range is [-90, 90)), no -0.0."""
    import math

    deg = math.degrees(angle)
    return (deg + 180.0 if deg <= -90.0 + 1e-9 else deg) + 0.0


def _shown(deg: float, low: float) -> float:
    """A direction rounded to 0.1 deg for the text, in (low, low + 180] for an angle
    (low -90) or [0, 180) for a bearing (low 0): 179.97 deg is 0.0, -0.01 deg is 0.0."""
    r = round(deg, 1)
    if low < 0:
        r = r + 180.0 if r <= low else r
    elif r >= 180.0:
        r -= 180.0
    return 0.0 if r == 0 else r


def _area(m2: float) -> str:
    """A block's area: hectares, or m2 below 0.1 ha (a 30 m2 block read "0.00 ha")."""
    return f"{m2 / 10_000:.2f} ha" if m2 >= 1000 else f"{m2:.0f} m2"


def _describe(path: Path, invert: bool, threshold: float | None = None, rows_value: float | None = None) -> dict:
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
        "row_angle_deg": _angle_deg(rs.angle),
        "row_bearing_deg": _bearing(info, rs.angle),
        "row_spacing_quality": rs.quality,
        "rows": stats.rows,
        "row_length_m": stats.row_length_m,
        "row_spacing_mean_m": stats.spacing_mean_m,
        "row_spacing_std_m": stats.spacing_std_m,
        "block_areas_m2": stats.block_areas_m2,
        "warnings": occ.warnings + ([info.values_note] if info.values_note else []) + _warnings(info, rs),
    }


def _warnings(info, rs) -> list[str]:
    """What ``deepway plan`` warns of the raster itself, said by ``info`` too (a QA review:
    a sheared, a too coarse and an antimeridian raster were described without a word)."""
    import numpy as np

    from deepway_gis import georef
    from deepway_gis.field.raster import shear_warning
    from deepway_gis.rows import spacing as scale
    from deepway_gis.rows.scale import coarse_warning

    out = [w for w in (shear_warning(info), coarse_warning(rs.spacing_px, scale.row_spacing_m(info, rs))) if w]
    edge = np.array([[0, 0], [info.width, 0], [info.width, info.height], [0, info.height], [0, 0]], float)
    ll = georef.wrap_lon(georef.src_to_lonlat(edge, info.transform, info.crs))
    if georef.crosses_antimeridian(ll):
        out.append("the field crosses the antimeridian (180 deg longitude): its plan's lines in the WGS84 outputs "
                   "jump between +180 and -180")
    return [f"{info.name}: {w}" for w in out]


MAX_BLOCKS_SHOWN = 12  # block areas listed in the text


def _print(d: dict) -> None:
    nodata = "none declared" if d["nodata"] is None else f"{d['nodata']:g}"
    sampled = " (sampled)" if d["fractions_sampled"] else ""
    epsg = f" (EPSG:{d['epsg']})" if d["epsg"] else ""
    lines = [
        f"{d['file']}",
        f"  size        {d['width']} x {d['height']} px, {d['bands']} band{'s' if d['bands'] != 1 else ''}, {d['dtype']}",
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
            f"{_shown(d['row_angle_deg'], -90.0):.1f} deg from the raster's +x (clockwise), bearing "
            f"{_shown(d['row_bearing_deg'], 0.0):.1f} deg on the ground (from north), regularity {d['row_spacing_quality']:.2f}"
        ),
    ]
    spread = ("" if d["row_spacing_mean_m"] is None else
              f"; centre to centre {d['row_spacing_mean_m']:.2f} m +- {d['row_spacing_std_m']:.2f} (mean, sd)")
    areas = d["block_areas_m2"]
    blocks = ", ".join(f"{i}: {_area(a)}" for i, a in enumerate(areas[:MAX_BLOCKS_SHOWN], start=1))
    if len(areas) > MAX_BLOCKS_SHOWN:  # (a noisy mask printed 17,418 of them on one line; --json has all)
        blocks += f", and {len(areas) - MAX_BLOCKS_SHOWN} more (--json lists them all)"
    lines += [
        f"  rows        {d['rows']} row{'s' if d['rows'] != 1 else ''}, {d['row_length_m']:.0f} m in all{spread}",
        f"  blocks      {len(d['block_areas_m2'])}" + (f" ({blocks})" if blocks else ""),
    ]
    typer.echo("\n".join(lines))


def _json_safe(value):
    """``value`` with every non-finite float as a string ("nan", "inf", "-inf")."""
    import math

    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def _describe_named(path: Path, errors: list, *args) -> dict:
    """``_describe``, its errors naming the file (a failure among several files did not say
    which; a QA review) and kept in ``errors`` for the JSON."""
    from deepway_gis.errors import DeepwayError

    try:
        return _describe(path, *args)
    except DeepwayError as exc:
        msg = str(exc)
        if str(path) not in msg:
            exc = type(exc)(f"{path}: {msg}")
        errors.append(str(exc))
        raise exc from None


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
    from deepway_gis.errors import EXIT_INCOMPLETE

    results, failed = [], 0
    for path in fields:
        errors: list = []
        try:
            d = run(partial(_describe_named, path, errors, invert, threshold, rows_value), verbose)
        except typer.Exit as exc:
            if len(fields) == 1 or exc.exit_code >= 128:  # 128 + a signal: Ctrl-C, SIGTERM, SIGHUP
                raise  # (a Ctrl-C went on to the next file)
            failed = max(failed, exc.exit_code)
            results.append({"file": str(path), "error": errors[0] if errors else True})
            continue
        results.append(d)
        if not as_json:
            _print(d)
        for w in d["warnings"]:
            warn(w)
    if as_json:  # (NaN, a float raster's nodata, is no JSON: written "nan" as gdalinfo -json does)
        typer.echo(json.dumps(_json_safe(results), indent=2, allow_nan=False))
    if failed:
        n_bad = sum("error" in r for r in results)
        if len(fields) > 1:
            error_line(f"{n_bad} of {len(fields)} fields could not be described")
        # as a batch of deepway plan: 1 when some fields were described, the error's own
        # status (2 for bad input) when none was
        raise typer.Exit(EXIT_INCOMPLETE if n_bad < len(fields) else failed)
