"""Parcels and parts of a raster: a window and a polygon of it planned as one field.

Frames: ``FieldPart.window`` is src px (col_off, row_off, width, height), integers;
``FieldPart.polygon`` is a shapely geometry in continuous src px (pixel centre at index
+ 0.5); parcel files are in any CRS and are reprojected to the raster's ``crs``, then to src
px with the raster's affine transform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rasterio.windows import Window

from ..errors import InputError
from ..types import FieldInfo, RowSpacing

PARCEL_FILE_TYPES = (".gpkg", ".shp", ".geojson", ".json")


ATTR_KEYS = ("id", "name")  # parcel columns carried into the outputs when present


@dataclass(frozen=True)
class FieldPart:
    """One field of a raster, planned on its own.

    window: src px (col_off, row_off, width, height) that holds the part (with a margin).
    polygon: shapely geometry in src px; pixels whose centre is outside it are background.
    None: the whole window is the field. attrs: attributes carried into the outputs.
    spacing: the part's row spacing (src px) when already measured, else None. warnings:
    what the user must hear about the raster's split, given with this part's report (the
    first parcel's: the parcels that do not overlap the raster).
    """

    field_id: str
    window: tuple[int, int, int, int]
    polygon: object | None = None
    attrs: dict = field(default_factory=dict)
    spacing: RowSpacing | None = None
    warnings: tuple[str, ...] = ()

    def rio_window(self) -> Window:
        return Window(*self.window)


def whole_raster(info: FieldInfo, spacing: RowSpacing | None = None) -> FieldPart:
    """The part that is the whole raster (a raster that is one block); planning it is
    planning the raster. spacing: the raster's row spacing, if measured already."""
    return FieldPart(info.name, (0, 0, info.width, info.height), spacing=spacing)


def polygon_mask(polygon, window: tuple[int, int, int, int], out_shape: tuple[int, int],
                 ratio: float | None = None) -> np.ndarray:
    """(rows, cols) bool: True where the centre of a pixel of the grid that resamples the src
    px ``window`` to ``out_shape`` (``ratio`` src px per pixel on both axes, if given) lies
    inside ``polygon`` (src px)."""
    from affine import Affine
    from rasterio.features import rasterize

    c0, r0, w, h = window
    rx, ry = (ratio, ratio) if ratio else (w / out_shape[1], h / out_shape[0])
    to_src = Affine(rx, 0.0, c0, 0.0, ry, r0)
    return rasterize([polygon], out_shape=out_shape, transform=to_src, fill=0, default_value=1,
                     dtype=np.uint8).astype(bool)


def read_part(info: FieldInfo, part: FieldPart, out_shape: tuple[int, int], ratio: float | None = None) -> np.ndarray:
    """The occupied pixels of a part: its window resampled to ``out_shape`` (max rule, see
    ``field.read_mask``; with ``ratio``, src px per output px on both axes, the shape it
    gives), background outside its polygon. (rows, cols) bool."""
    return read_part_valid(info, part, out_shape, ratio)[0]


def read_part_valid(info: FieldInfo, part: FieldPart, out_shape: tuple[int, int],
                    ratio: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``read_part`` and the part's drivable pixels (mapped, not nodata, and not a row outside
    the part's polygon), both (rows, cols) bool."""
    from .raster import read_mask

    occ, valid = read_mask(info, window=part.rio_window(), out_shape=None if ratio else out_shape, ratio=ratio)
    mask = occ & valid
    if part.polygon is not None:
        inside = polygon_mask(part.polygon, part.window, mask.shape, ratio)
        # the rows outside the polygon (a neighbouring parcel's or block's) are no lanes of this
        # field, but they are still rows: not drivable, kept clear of like nodata (they were
        # free ground, and the headland turns of two parcels splitting one block crossed each
        # other's rows for about 4 m; found by a QA review)
        valid = valid & ~(mask & ~inside)
        mask &= inside
    return mask, valid


def read_parcels(path) -> object:
    """The polygons of a parcel file (.gpkg, .shp, .geojson; any CRS) as a GeoDataFrame of
    Polygon/MultiPolygon rows. Raises InputError (one line) for a missing or unreadable
    file, one without CRS, or one without polygons."""
    import geopandas as gpd

    from .raster import gdal_name, is_gdal_virtual

    path = Path(path)
    virtual = is_gdal_virtual(path)  # /vsizip/parcels.zip (a zipped Shapefile), ...: GDAL opens it
    if not virtual and not path.exists():
        raise InputError(f"{path}: no such parcel file")
    if not virtual and (path.is_dir() or path.suffix.lower() not in PARCEL_FILE_TYPES):
        raise InputError(f"{path}: parcels must be a {', '.join(PARCEL_FILE_TYPES)} file of polygons")
    try:
        name = gdal_name(path)
        gdf = gpd.read_file(name, layer=_polygon_layer(name))
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 (pyogrio raises DataSourceError, DataLayerError, ...)
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: cannot be read as a parcel layer: {detail}") from None
    if "geometry" not in gdf or gdf.geometry is None:
        raise InputError(f"{path}: holds no geometries (expected field boundary polygons)")
    keep = np.array([g is not None for g in gdf.geometry], bool) & ~gdf.geometry.is_empty  # (notna() warns)
    keep &= gdf.geometry.geom_type.isin(["Polygon", "MultiPolygon"])
    if not keep.any():
        raise InputError(f"{path}: holds no polygons (expected field boundary polygons)")
    if gdf.crs is None:
        raise InputError(f"{path}: has no CRS (a Shapefile without its .prj?); deepway needs one to "
                         "place the parcels on the raster")
    gdf = gdf[keep].reset_index(drop=True)
    if gdf.crs.is_geographic:
        x0, y0, x1, y1 = gdf.total_bounds
        if not (-360.0 <= x0 and x1 <= 360.0 and -90.0 <= y0 and y1 <= 90.0):
            # (a GeoJSON without a "crs" member is read as WGS84; geopandas writes projected
            # coordinates that way when the data has no CRS: latitude 4999942 was an internal error)
            raise InputError(f"{path}: coordinates out of range for {gdf.crs.to_string()} (x {x0:.6g} to {x1:.6g}, "
                             f"y {y0:.6g} to {y1:.6g}): a projected file without its CRS? Write it with its CRS")
    gdf.attrs["source"] = str(path)
    return gdf


def _polygon_layer(path: str) -> str | None:
    """The layer of a parcel file to read: None for a file of one layer, else its one layer of
    polygons (a .gpkg plan of deepway's own holds path, waypoints, rows, ... and no polygons);
    InputError when there is none or more than one (which of them would be a guess)."""
    import pyogrio

    layers = [(str(name), str(kind or "")) for name, kind in pyogrio.list_layers(path)]
    if len(layers) <= 1:
        return None
    polygons = [name for name, kind in layers if "polygon" in kind.lower() or kind.lower() in ("unknown", "geometry")]
    if len(polygons) == 1:
        return polygons[0]
    names = ", ".join(name for name, _ in layers)
    if not polygons:
        raise InputError(f"{path}: holds no polygons (expected field boundary polygons; its layers: {names})")
    raise InputError(f"{path}: holds several polygon layers ({', '.join(polygons)}); keep the parcels' layer "
                     f"alone in a file (ogr2ogr parcels.gpkg {path} LAYER) and pass that")


def _scalar(v):
    """A plain Python scalar for attributes (numpy scalars unwrapped), or None for others."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v if isinstance(v, (str, int, float, bool)) else None


def parcel_attrs(row: dict, columns: list[str]) -> dict:
    """The attributes a parcel carries: its ``id``/``name`` columns (any case) when present,
    else every scalar column."""
    named = [c for c in columns if c.lower() in ATTR_KEYS]
    chosen = named or columns
    out = {c: _scalar(row[c]) for c in chosen}
    return {k: v for k, v in out.items() if v is not None}


def _parcel_id(attrs: dict, fallback: str) -> str:
    for key in ATTR_KEYS:
        for k, v in attrs.items():
            if k.lower() == key and str(v).strip():
                return str(v).strip()
    return fallback
