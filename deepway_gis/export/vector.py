"""Stage ``export``: planned fields to vector files, and paths read back from them.

Every coordinate array here is ``lonlat`` (WGS84, longitude first). Formats, by extension:

- ``.geojson``: RFC 7946 FeatureCollection (WGS84, no ``crs`` member), written with json;
- ``.kml``: KML 2.2, a Folder ``path`` of LineString Placemarks and a Folder ``waypoints`` of
  Point Placemarks (two layers in QGIS, a clean tree in Google Earth), attributes as typed
  ExtendedData/SchemaData, altitudeMode clampToGround; written with xml.etree;
- ``.shp``: ESRI Shapefile (one geometry type per file: the path goes to ``path_out``, the
  waypoints to ``waypoints_out``); field names over 10 characters are shortened (``SHP_NAMES``);
- ``.gpkg``: GeoPackage 1.2 (opens without warnings in Debian's QGIS 3.22 / GDAL 3.6),
  layers ``path`` and ``waypoints`` in one file.

A ``.kml`` or ``.gpkg`` also holds the ``rows`` and ``lanes`` layers (folders in KML) when
the plans carry them (issue 19): row centre lines (field_id, row_id, block, length_m, gaps)
and lane centre lines (field_id, lane_id, order, direction, length_m, width_m, block).
It also holds the ``left_out`` layer when lanes were left out (issue 17): each lane the
vehicle cannot drive, from one of its ends to the other (field_id, lane_id, reason).
A ``.kml`` or ``.gpkg`` ``path_out`` always holds the path and waypoints layers;
``waypoints_out`` (any format) gets the waypoints alone. Coordinates are written with 9 decimals (0.1 mm) in text formats.
Path features: field, field_id, length_m, lanes, lanes_planned, lanes_left_out, status
(complete or incomplete, as the table and the report say), then the
plan's ``attrs`` (one that repeats one of these, in any case, is carried as
``parcel_<key>``). Waypoint features: field_id, order, group (A/B), lane, confidence, driven (false: the end of a lane
left out, with no order), inferred (no detection: placed where the lane's corridor ends). A path with fewer than two points has no LineString
and is left out of the path layer (its waypoints are still written).
"""

from __future__ import annotations

import json
import math
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import atomic
from ..errors import InputError, OutputError
from ..types import FieldLine, FieldPlan
from .formats import VECTOR_FORMATS

FORMATS = {f.extension: f.driver for f in VECTOR_FORMATS.values()}  # extension -> OGR driver
MULTI_LAYER = tuple(f.extension for f in VECTOR_FORMATS.values() if f.multi_layer)
PATH_LAYER = "path"
WAYPOINT_LAYER = "waypoints"
ROW_LAYER = "rows"
LANE_LAYER = "lanes"
LEFT_OUT_LAYER = "left_out"
DECIMALS = 9
GPKG_VERSION = "1.2"  # QGIS 3.22 (GDAL 3.6) warns on the 1.4 files newer GDAL writes by default
SHP_NAMES = {"lanes_planned": "lanes_plan", "lanes_left_out": "lanes_left", "reverse_legs": "reverse_le"}
KML_NS = "http://www.opengis.net/kml/2.2"
# Columns GDAL's LIBKML driver adds to every layer; not attributes of ours.
_KML_COLUMNS = {
    "id", "Name", "description", "timestamp", "begin", "end", "altitudeMode", "tessellate",
    "extrude", "visibility", "drawOrder", "icon", "snippet",
}  # fmt: skip


@dataclass(frozen=True)
class _Layer:
    """Features of one geometry type: rows of attributes and their lonlat geometries."""

    name: str
    geometry: str  # "LineString" or "Point"
    rows: list[dict]
    coords: list[np.ndarray]  # LineString: (M, 2) lonlat each; Point: (2,) lonlat each

    @property
    def fields(self) -> list[str]:
        names: dict[str, None] = {}
        for r in self.rows:
            names.update(dict.fromkeys(r))
        return list(names)


def _py(v):
    """A numpy scalar as a plain Python value (json and OGR friendly); NaN and inf as None."""
    v = v.item() if isinstance(v, np.generic) else v
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _path_layer(plans: list[FieldPlan]) -> _Layer:
    rows, coords = [], []
    for p in plans:
        lonlat = np.asarray(p.path_lonlat, float).reshape(-1, 2)
        if len(lonlat) < 2:
            continue
        row = {
            "field": p.name,
            "field_id": str(p.field_id),
            "length_m": _py(float(p.length_m)),
            "lanes": int(p.lanes_total),
            "lanes_planned": int(p.lanes_planned),
            "lanes_left_out": int(p.lanes_total) - int(p.lanes_planned),
            # (as the table and the report say it: in QGIS the incomplete fields of a batch were
            # found only by comparing two columns; a QA review)
            "status": p.status,
        }
        row.update(_carried(p.attrs, row))
        rows.append(row)
        coords.append(lonlat)
    return _Layer(PATH_LAYER, "LineString", rows, coords)


def _carried(attrs: dict, ours: dict) -> dict:
    """A plan's attributes (a parcel's columns) beside our columns ``ours``. Column names
    are compared without case (GeoPackage and Shapefile columns are case-insensitive): one
    that meets ours is carried as ``parcel_<name>``; one that still meets a column is left out."""
    taken = {k.lower() for k in ours}
    out = {}
    for k, v in attrs.items():
        name = str(k)
        if name.lower() in taken:
            name = f"parcel_{name}"
        if name.lower() not in taken:
            taken.add(name.lower())
            out[name] = _py(v)
    return out


def _waypoint_layer(plans: list[FieldPlan]) -> _Layer:
    """The waypoints of every plan: those of the lanes driven, in route order (``order`` from 0,
    ``driven`` true), then those of the lanes left out (no ``order``, ``driven`` false): a
    field's lane ends whether or not this vehicle can drive them. ``inferred``: no detection
    (confidence 0), an end the planner placed where the lane's corridor ends."""
    rows, coords = [], []
    for p in plans:
        for lonlat, order, group, lane, conf in (
                (p.wp_lonlat, p.wp_order, p.wp_group, p.wp_lane, p.wp_conf),
                (p.left_out_wp_lonlat, None, p.left_out_wp_group, p.left_out_wp_lane, p.left_out_wp_conf)):
            lonlat = np.asarray(lonlat, float).reshape(-1, 2)
            for i in range(len(lonlat)):
                rows.append({"field_id": str(p.field_id), "order": None if order is None else int(order[i]),
                             "group": str(group[i]), "lane": int(lane[i]), "confidence": _py(float(conf[i])),
                             "driven": order is not None, "inferred": not float(conf[i]) > 0})
                coords.append(lonlat[i])
    return _Layer(WAYPOINT_LAYER, "Point", rows, coords)


def _line_layer(plans: list[FieldPlan], name: str) -> _Layer:
    """The ``rows`` or ``lanes`` centre lines of the plans (``FieldPlan.rows`` / ``.lanes``),
    or the lanes left out (``left_out``: ``FieldPlan.left_out_lanes``)."""
    rows, coords = [], []
    for p in plans:
        for line in {ROW_LAYER: p.rows, LANE_LAYER: p.lanes, LEFT_OUT_LAYER: p.left_out_lanes}[name]:
            rows.append({"field_id": str(p.field_id)} | {k: _py(v) for k, v in line.attrs.items()})
            coords.append(np.asarray(line.lonlat, float).reshape(-1, 2))
    return _Layer(name, "LineString", rows, coords)


def output_format(path: Path | str) -> str:
    """The format's extension (".geojson", ...) of an output name, or OutputError."""
    ext = Path(path).suffix.lower()
    if not ext:  # (-o newdir/ of one raster: "unknown output format '(no extension)'")
        raise OutputError(f"{path} has no extension: name a {', '.join(FORMATS)} file")
    if ext not in FORMATS:
        raise OutputError(
            f"unknown output format {ext or '(no extension)'!r} for {path}; "
            f"use one of {', '.join(FORMATS)}"
        )
    return ext


def _round(a: np.ndarray) -> list:
    return np.round(np.asarray(a, float), DECIMALS).tolist()


def _write_geojson(target: Path, layers: list[_Layer], overwrite: bool) -> None:
    (layer,) = layers
    feats = [
        {
            "type": "Feature",
            "properties": row,
            "geometry": {"type": layer.geometry, "coordinates": _round(c)},
        }
        for row, c in zip(layer.rows, layer.coords)
    ]
    doc = {"type": "FeatureCollection", "features": feats}
    atomic.write_text(target, json.dumps(doc, allow_nan=False) + "\n", overwrite)


def _kml_type(values: list, name: str = "") -> str:
    vals = [v for v in values if v is not None]
    if not vals and name in INTEGER_FIELDS:
        return "int"
    if vals and all(isinstance(v, bool) for v in vals):
        return "bool"
    if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return "int"
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return "double"
    return "string"


def _kml_value(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    return repr(v) if isinstance(v, float) else str(v)


def _kml_coords(c: np.ndarray) -> str:
    c = np.asarray(c, float).reshape(-1, 2)
    return " ".join(f"{lon:.{DECIMALS}f},{lat:.{DECIMALS}f}" for lon, lat in c)


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib) -> ET.Element:
    el = ET.SubElement(parent, tag, attrib)
    if text is not None:
        el.text = text
    return el


def _write_kml(target: Path, layers: list[_Layer], overwrite: bool) -> None:
    kml = ET.Element("kml", xmlns=KML_NS)
    doc = _sub(kml, "Document")
    _sub(doc, "name", target.stem)
    style = _sub(doc, "Style", id="path")
    line = _sub(style, "LineStyle")
    _sub(line, "color", "ff00aaff")  # aabbggrr: opaque orange
    _sub(line, "width", "3")
    present = {layer.name for layer in layers}
    for name, colour, width in ((ROW_LAYER, "ff2ca033", "1"), (LANE_LAYER, "ffb4781f", "2"),
                                (LEFT_OUT_LAYER, "ff0000e0", "3")):  # green, blue, red
        if name not in present:
            continue
        line = _sub(_sub(doc, "Style", id=name), "LineStyle")
        _sub(line, "color", colour)
        _sub(line, "width", width)
    for group, colour in (("A", "ff00ff00"), ("B", "ff0000ff"), ("LeftOut", "ff969696")):  # green A, red B, grey
        icon = _sub(_sub(doc, "Style", id=f"wp{group}"), "IconStyle")
        _sub(icon, "color", colour)
        _sub(icon, "scale", "0.6")
    # KML 2.2 order inside Document: Feature elements (name, Style), then Schema, then Features.
    for layer in layers:
        schema = _sub(doc, "Schema", name=layer.name, id=layer.name)
        for f in layer.fields:
            _sub(schema, "SimpleField", name=f, type=_kml_type([r.get(f) for r in layer.rows], f))
    for layer in layers:
        folder = _sub(doc, "Folder")
        _sub(folder, "name", layer.name)
        for row, c in zip(layer.rows, layer.coords):
            pm = _sub(folder, "Placemark")
            if layer.name == ROW_LAYER:
                _sub(pm, "name", f"row {row['row_id']}")
                _sub(pm, "styleUrl", "#rows")
            elif layer.name == LANE_LAYER:
                # (its id, as the messages and the left-out lanes name it: the route order named
                # a driven lane "4" beside the left-out "lane 4"; a QA review)
                _sub(pm, "name", f"lane {row['lane_id']}")
                _sub(pm, "styleUrl", "#lanes")
            elif layer.name == LEFT_OUT_LAYER:
                _sub(pm, "name", f"lane {row['lane_id']} left out")
                _sub(pm, "styleUrl", f"#{LEFT_OUT_LAYER}")
            elif layer.geometry == "LineString":
                _sub(pm, "name", str(row["field"]))
                _sub(pm, "styleUrl", "#path")
            elif row.get("order") is None:  # a lane left out: its end, with no place in the route
                _sub(pm, "name", f"lane {row['lane']} {row['group']} (left out)")
                _sub(pm, "styleUrl", "#wpLeftOut")
            else:
                _sub(pm, "name", f"{row['order']} {row['group']}")
                _sub(pm, "styleUrl", f"#wp{row['group']}")
            data = _sub(_sub(pm, "ExtendedData"), "SchemaData", schemaUrl=f"#{layer.name}")
            for f in layer.fields:
                if row.get(f) is not None:  # a missing value has no SimpleData
                    _sub(data, "SimpleData", _kml_value(row[f]), name=f)
            geom = _sub(pm, layer.geometry)
            if layer.geometry == "LineString":
                _sub(geom, "tessellate", "1")
            _sub(geom, "altitudeMode", "clampToGround")
            _sub(geom, "coordinates", _kml_coords(c))
    ET.indent(kml)
    data = ET.tostring(kml, encoding="UTF-8", xml_declaration=True)
    atomic.write_bytes(target, data + b"\n", overwrite)


def _frame(layer: _Layer, rename: dict[str, str] | None = None):
    import geopandas as gpd
    import shapely

    if layer.geometry == "LineString":
        geoms = [shapely.LineString(c) for c in layer.coords]
    else:
        geoms = list(shapely.points(np.asarray(layer.coords, float).reshape(-1, 2)))
    columns = {f: _column(f, [r.get(f) for r in layer.rows]) for f in layer.fields}
    if not layer.rows:  # an empty layer still gets its columns, typed
        columns = {f: [] for f in _EMPTY_FIELDS[layer.name]}
    df = gpd.GeoDataFrame(columns, geometry=geoms, crs="EPSG:4326")
    return df.rename(columns=rename or {})


# Columns that are integers even where every value is missing (no lane driven: no waypoint has
# an ``order``), so that a file's schema does not depend on how the plan went
INTEGER_FIELDS = frozenset({"order"})


def _column(name: str, values: list):
    """A column's values; integers with gaps (None) as pandas' nullable Int64, so that the
    file's field stays an integer (a waypoint's ``order``, none for a lane left out)."""
    import pandas as pd

    present = [v for v in values if v is not None]
    ints = all(isinstance(v, int) and not isinstance(v, bool) for v in present)
    if len(present) < len(values) and ints and (present or name in INTEGER_FIELDS):
        return pd.array(values, dtype="Int64")
    return values


_EMPTY_FIELDS = {
    PATH_LAYER: ["field", "field_id", "length_m", "lanes", "lanes_planned", "lanes_left_out", "status"],
    WAYPOINT_LAYER: ["field_id", "order", "group", "lane", "confidence", "driven", "inferred"],
    ROW_LAYER: ["field_id", "row_id", "block", "length_m", "gaps"],
    LANE_LAYER: ["field_id", "lane_id", "order", "direction", "length_m", "width_m", "block"],
    LEFT_OUT_LAYER: ["field_id", "lane_id", "reason"],
}


def _write_shp(target: Path, layers: list[_Layer], overwrite: bool) -> None:
    import pyogrio

    (layer,) = layers
    df = _frame(layer, SHP_NAMES)
    with atomic.atomic_path(target, overwrite) as tmp:
        pyogrio.write_dataframe(
            df, tmp, driver="ESRI Shapefile", layer=target.stem, geometry_type=layer.geometry,
            layer_options={"ENCODING": "UTF-8"},
        )  # fmt: skip
        from .styles import qml_for

        tmp.with_suffix(".qml").write_text(qml_for(layer.name), encoding="utf-8")


def _write_gpkg(target: Path, layers: list[_Layer], overwrite: bool) -> None:
    import pyogrio

    with atomic.atomic_path(target, overwrite) as tmp:
        for i, layer in enumerate(layers):
            pyogrio.write_dataframe(
                _frame(layer), tmp, driver="GPKG", layer=layer.name, geometry_type=layer.geometry,
                dataset_options={"VERSION": GPKG_VERSION} if i == 0 else None,
            )  # fmt: skip
        from .styles import write_gpkg_styles

        write_gpkg_styles(tmp)


_WRITERS = {VECTOR_FORMATS[name].extension: writer for name, writer in (
    ("geojson", _write_geojson), ("kml", _write_kml), ("shp", _write_shp), ("gpkg", _write_gpkg))}


def write_plans(
    plans: list[FieldPlan],
    path_out: Path | str,
    waypoints_out: Path | str | None = None,
    overwrite: bool = False,
    rows_out: Path | str | None = None,
    lanes_out: Path | str | None = None,
    left_out_out: Path | str | None = None,
) -> list[Path]:
    """Write the paths (and waypoints) of planned fields; the format follows each extension.

    ``path_out`` gets one LineString feature per field (a .kml or .gpkg also gets the
    waypoints layer, and the ``rows`` and ``lanes`` layers when the plans have them);
    ``waypoints_out``, if given, the waypoints as Point features; ``rows_out`` and
    ``lanes_out`` the row and lane centre lines (issue 19), ``left_out_out`` the lanes left out
    (issue 16's ``--left-out``; a file with no feature when none is), in any format. Every
    output is checked before anything is written and each is written atomically: an existing
    file is kept unless ``overwrite``; a failing write leaves neither file nor temporary.
    Returns the files written.
    """
    path_out = Path(path_out)
    ext = output_format(path_out)
    outputs = [path_out]
    wp_ext = None
    if waypoints_out is not None:
        waypoints_out = Path(waypoints_out)
        wp_ext = output_format(waypoints_out)
        if waypoints_out.resolve() == path_out.resolve():
            if ext not in MULTI_LAYER:
                raise OutputError(
                    f"a {ext} file holds one geometry type: give the waypoints another file"
                )
            waypoints_out = None
        else:
            outputs.append(waypoints_out)
    lines = {}
    for name, out in ((ROW_LAYER, rows_out), (LANE_LAYER, lanes_out), (LEFT_OUT_LAYER, left_out_out)):
        if out is not None:
            out = Path(out)
            lines[name] = (out, output_format(out))
            outputs.append(out)
    atomic.check_writable(outputs, overwrite)
    paths, wps = _path_layer(plans), _waypoint_layer(plans)
    rows, lanes = _line_layer(plans, ROW_LAYER), _line_layer(plans, LANE_LAYER)
    missed = _line_layer(plans, LEFT_OUT_LAYER)
    layers = [paths, wps] + ([rows, lanes] if rows.rows or lanes.rows else []) + ([missed] if missed.rows else [])
    _WRITERS[ext](path_out, layers if ext in MULTI_LAYER else [paths], overwrite)
    if waypoints_out is not None:
        _WRITERS[wp_ext](waypoints_out, [wps], overwrite)
    for layer in (rows, lanes, missed):
        if layer.name in lines:
            out, fmt = lines[layer.name]
            _WRITERS[fmt](out, [layer], overwrite)
    return outputs


def _read_layers(file: Path):
    """(layer name, GeoDataFrame in EPSG:4326) for every layer of a vector file."""
    import pyogrio
    from pyogrio.errors import DataSourceError
    from shapely.errors import ShapelyError

    from ..field.raster import gdal_name, is_gdal_virtual

    file = Path(file)
    virtual = is_gdal_virtual(file)  # /vsigzip/path.geojson.gz, /vsizip/plan.zip/path.shp: GDAL opens it
    if not virtual and not file.exists():
        raise InputError(f"{file} not found")
    if not virtual and file.is_dir():
        raise InputError(f"{file} is a directory, not a vector file")
    name = gdal_name(file)
    try:
        names = [str(n) for n, g in pyogrio.list_layers(name) if g is not None]
        with warnings.catch_warnings():  # (shapely warns of NaN coordinates, which are refused below)
            warnings.simplefilter("ignore", RuntimeWarning)
            frames = [(n, pyogrio.read_dataframe(name, layer=n)) for n in names]
    except (DataSourceError, OSError, ValueError) as exc:
        raise InputError(f"cannot read {file} as a vector file: {exc}") from None
    except ShapelyError as exc:  # e.g. a LineString of one vertex
        raise InputError(f"{file} holds an invalid geometry ({exc}); fix or remove it (ogr2ogr -makevalid, "
                         "or QGIS Fix geometries)") from None
    out = []
    for name, df in frames:
        if df.crs is None:
            raise InputError(f"layer {name!r} of {file} has no CRS")
        if not df.crs.equals("EPSG:4326"):
            df = df.to_crs("EPSG:4326")
        out.append((name, df))
    return out


def _attrs(row: dict, kml: bool) -> dict:
    back = {v: k for k, v in SHP_NAMES.items()}
    out = {}
    for k, v in row.items():
        if k == "geometry" or (kml and k in _KML_COLUMNS):
            continue
        out[back.get(k, k)] = _py(v)
    return out


def read_paths(file: Path | str) -> list[tuple[np.ndarray, dict]]:
    """The paths in a vector file (any of FORMATS, any CRS): [(lonlat (M, 2), attributes)].

    Every LineString (each part of a MultiLineString) is one path, in file order (only those
    of the ``path`` layer when the file has one: rows and lanes are lines too); attribute
    names shortened in a Shapefile get their full names back. InputError when there is none.
    """
    import shapely

    file = Path(file)
    kml = file.suffix.lower() == ".kml"
    out = []
    layers = _read_layers(file)
    if any(name == PATH_LAYER for name, _ in layers):  # rows and lanes are lines too
        layers = [(name, df) for name, df in layers if name == PATH_LAYER]
    for _, df in layers:
        for row, geom in zip(df.drop(columns="geometry").to_dict("records"), df.geometry):
            if geom is None or geom.geom_type not in ("LineString", "MultiLineString"):
                continue
            for part in shapely.get_parts(geom):
                coords = shapely.get_coordinates(part)
                if len(coords) >= 2:
                    out.append((coords, _attrs(row, kml)))
    if not out:
        raise InputError(f"no path in {file}: it has no LineString feature")
    for i, (lonlat, attrs) in enumerate(out):
        _check_lonlat(file, lonlat, attrs.get("field_id") or f"number {i + 1}")
    return out


def has_layer(file: Path | str, layer: str) -> bool:
    """Whether the vector file holds a layer (or a KML folder) named ``layer``, empty or not."""
    return any(name == layer for name, _ in _read_layers(Path(file)))


def read_lines(file: Path | str, layer: str) -> dict[str, list[FieldLine]]:
    """The ``rows`` or ``lanes`` layer of a vector file as FieldLines by field_id, in row_id
    / route order; {} when the file has no such layer (only .gpkg and .kml hold them)."""
    import shapely

    key = "row_id" if layer == ROW_LAYER else "order"
    file = Path(file)
    out: dict[str, list[FieldLine]] = {}
    for name, df in _read_layers(file):
        if name != layer:
            continue
        records = df.drop(columns="geometry").to_dict("records")
        for row, geom in zip(records, df.geometry):
            if geom is None or geom.geom_type != "LineString":
                continue
            attrs = _attrs(row, file.suffix.lower() == ".kml")
            out.setdefault(str(attrs.get("field_id", "")), []).append(FieldLine(shapely.get_coordinates(geom), attrs))
    for lines in out.values():
        lines.sort(key=lambda ln: float(ln.attrs.get(key) or 0))
    return out


def _check_lonlat(file: Path, lonlat: np.ndarray, name: str) -> None:
    """InputError unless every vertex (lonlat) is a finite WGS84 position."""
    lon, lat = lonlat[:, 0], lonlat[:, 1]
    if not np.isfinite(lonlat).all():
        raise InputError(f"{file}: path {name} has coordinates that are not finite in WGS84 (is its CRS right?)")
    if (np.abs(lat) > 90).any():
        raise InputError(f"{file}: path {name} has a latitude of {lat[np.argmax(np.abs(lat))]:g}, outside -90 to 90 "
                         "(are longitude and latitude swapped, or is its CRS wrong?)")
    if (np.abs(lon) > 180).any():
        raise InputError(f"{file}: path {name} has a longitude of {lon[np.argmax(np.abs(lon))]:g}, outside -180 to "
                         "180 (is its CRS right?)")
    if len(lonlat) and (lonlat == lonlat[0]).all():
        # (two vertices at one place exported a mission of three items at one spot, exit 0: a QA review)
        raise InputError(f"{file}: path {name} has no length (all its {len(lonlat)} vertices at one place)")


def _false(v) -> bool:
    """Whether an attribute read back says false: a bool, 0, or text ("0" / "false" from a KML,
    "F" from a Shapefile's logical field, which GDAL before 3.7 reads as text)."""
    if isinstance(v, str):
        return v.strip().lower() in ("0", "f", "false", "n", "no")
    return v is not None and v == v and not bool(v)


def read_waypoints(file: Path | str) -> dict[str, np.ndarray]:
    """The Point features of a vector file, by field_id: {field_id: lonlat (N, 2)}.

    Points are sorted by their ``order`` attribute when they have one; a file without
    points gives {} (a .geojson or .shp path file carries none).
    """
    file = Path(file)
    groups: dict[str, list[tuple[float, np.ndarray]]] = {}
    for _, df in _read_layers(file):
        pts = df[df.geometry.geom_type == "Point"] if len(df) else df
        if not len(pts):
            continue
        if "driven" in pts:  # the ends of lanes left out are on no path
            pts = pts[[not _false(v) for v in pts["driven"]]]
        fid = pts["field_id"].astype(str) if "field_id" in pts else ["" for _ in range(len(pts))]
        order = pts["order"].to_numpy(float) if "order" in pts else np.arange(len(pts), dtype=float)
        xy = np.column_stack([pts.geometry.x.to_numpy(), pts.geometry.y.to_numpy()])
        for f, o, p in zip(fid, order, xy):
            groups.setdefault(str(f), []).append((o, p))
    return {
        f: np.array([p for _, p in sorted(items, key=lambda t: t[0])]).reshape(-1, 2)
        for f, items in groups.items()
    }
