"""QGIS styles for deepway's layers: QML documents and the GeoPackage ``layer_styles`` table.

Four layer kinds are styled:

- ``path``: the coverage path, a line with filled arrowheads every few millimetres along it
  (a marker line whose markers turn with the line), so the driving direction shows;
- ``waypoints``: points coloured by ``group`` (A = one end of the rows, B = the other) with a
  categorised renderer, and labelled with their ``order`` in the path;
- ``rows``: the row centre lines, thin green (issue 19);
- ``lanes``: the lane centre lines, dashed blue, labelled along the line with their ``order``
  in the route.

``qml_for(kind)`` returns a QML document (QGIS 3.22 reads it; later versions too), written by
the exporter as a ``<base>.qml`` sidecar, which QGIS applies when it opens ``<base>.shp`` or
``<base>.geojson``. ``write_gpkg_styles(gpkg)`` stores the same styles in the GeoPackage's
``layer_styles`` table (the table QGIS itself writes with "Save as default"), marked
``useAsDefault`` so QGIS applies them on load.
"""

from __future__ import annotations

import sqlite3
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Literal

from ..errors import OutputError

LayerKind = Literal["path", "waypoints", "rows", "lanes", "left_out"]
LAYER_KINDS: tuple[LayerKind, ...] = ("path", "waypoints", "rows", "lanes", "left_out")

STYLE_NAME = "deepway"
QGIS_VERSION = "3.22.0"  # the oldest QGIS the styles are tested with (Debian bookworm)

PATH_COLOR = "215,25,28,255"  # red, readable over imagery and over a white background
GROUP_COLORS = {"A": "31,120,180,255", "B": "255,127,0,255"}  # blue / orange (ColorBrewer Paired)
GROUP_LABELS = {"A": "A: one end of the rows", "B": "B: other end of the rows"}
ROW_COLOR = "51,160,44,255"  # green (ColorBrewer Paired), thin: the crop rows
LANE_COLOR = "31,120,180,255"  # blue, dashed: the lanes, labelled with their order in the route
LEFT_OUT_COLOR = "227,26,28,255"  # red, dashed and wide: the lanes the vehicle cannot drive
LEFT_OUT_WIDTH_MM = 0.8
ROW_WIDTH_MM = 0.3
LANE_WIDTH_MM = 0.5
ARROW_INTERVAL_MM = 12.0
ARROW_SIZE_MM = 2.6
WAYPOINT_SIZE_MM = 3.0
LABEL_SIZE_PT = 8.0


def _options(parent: ET.Element, props: Mapping[str, str]) -> None:
    """Symbol-layer properties as QGIS 3.22 writes them: a map of string options."""
    root = ET.SubElement(parent, "Option", type="Map")
    for name, value in props.items():
        ET.SubElement(root, "Option", name=name, value=str(value), type="QString")


def _symbol(parent: ET.Element, kind: str, name: str) -> ET.Element:
    return ET.SubElement(
        parent, "symbol", type=kind, name=name, alpha="1", clip_to_extent="1", force_rhr="0"
    )


def _symbol_layer(symbol: ET.Element, cls: str, props: Mapping[str, str]) -> ET.Element:
    layer = ET.SubElement(symbol, "layer", {"class": cls, "enabled": "1", "locked": "0", "pass": "0"})
    _options(layer, props)
    return layer


def _marker(parent: ET.Element, name: str, shape: str, color: str, size_mm: float,
            outline: str = "255,255,255,255") -> ET.Element:
    symbol = _symbol(parent, "marker", name)
    _symbol_layer(symbol, "SimpleMarker", {
        "name": shape,
        "color": color,
        "size": f"{size_mm:g}",
        "size_unit": "MM",
        "angle": "0",
        "outline_color": outline,
        "outline_style": "solid",
        "outline_width": "0.2",
        "outline_width_unit": "MM",
        "joinstyle": "miter",
        "scale_method": "diameter",
        "vertical_anchor_point": "1",
        "horizontal_anchor_point": "1",
    })
    return symbol


def _path_renderer(root: ET.Element) -> None:
    renderer = ET.SubElement(root, "renderer-v2", type="singleSymbol", symbollevels="0",
                             enableorderby="0", forceraster="0")
    symbols = ET.SubElement(renderer, "symbols")
    line = _symbol(symbols, "line", "0")
    _symbol_layer(line, "SimpleLine", {
        "line_color": PATH_COLOR,
        "line_width": "0.6",
        "line_width_unit": "MM",
        "line_style": "solid",
        "capstyle": "round",
        "joinstyle": "round",
    })
    arrows = _symbol_layer(line, "MarkerLine", {
        "placement": "interval",
        "interval": f"{ARROW_INTERVAL_MM:g}",
        "interval_unit": "MM",
        "offset_along_line": f"{ARROW_INTERVAL_MM / 2:g}",
        "offset_along_line_unit": "MM",
        "rotate": "1",
    })
    _marker(arrows, "@0@1", "filled_arrowhead", PATH_COLOR, ARROW_SIZE_MM, outline=PATH_COLOR)


def _line_renderer(root: ET.Element, color: str, width_mm: float, style: str) -> None:
    renderer = ET.SubElement(root, "renderer-v2", type="singleSymbol", symbollevels="0",
                             enableorderby="0", forceraster="0")
    line = _symbol(ET.SubElement(renderer, "symbols"), "line", "0")
    _symbol_layer(line, "SimpleLine", {
        "line_color": color,
        "line_width": f"{width_mm:g}",
        "line_width_unit": "MM",
        "line_style": style,
        "capstyle": "round" if style == "solid" else "flat",
        "joinstyle": "round",
    })


# The waypoints' category: their group, or "left out" for the ends of a lane left out (no
# ``order``; its ``driven``, a boolean, reads back as text from a Shapefile in GDAL < 3.7)
WAYPOINT_CATEGORY = 'if("order" IS NULL, \'left out\', "group")'
LEFT_OUT_WAYPOINT_COLOR = "150,150,150,255"  # grey: an end of a lane the vehicle does not drive


def _waypoints_renderer(root: ET.Element) -> None:
    renderer = ET.SubElement(root, "renderer-v2", type="categorizedSymbol", attr=WAYPOINT_CATEGORY,
                             symbollevels="0", enableorderby="0", forceraster="0")
    categories = ET.SubElement(renderer, "categories")
    symbols = ET.SubElement(renderer, "symbols")
    kinds = [*GROUP_COLORS.items(), ("left out", LEFT_OUT_WAYPOINT_COLOR)]
    for i, (group, color) in enumerate(kinds):
        ET.SubElement(categories, "category", render="true", symbol=str(i), value=group,
                      label=GROUP_LABELS.get(group, "an end of a lane left out"))
        _marker(symbols, str(i), "circle", color, WAYPOINT_SIZE_MM)


def _order_labels(root: ET.Element, along_line: bool = False, expression: str | None = None) -> None:
    """Labels of the waypoints' route order, or of ``expression`` (a QGIS expression: the
    lanes' "lane 5", their id as every message and the left_out layer name them; their route
    order, 0-based, named a lane one corridor away from the left-out lane of that number in
    the messages; a QA review)."""
    labeling = ET.SubElement(root, "labeling", type="simple")
    settings = ET.SubElement(labeling, "settings", calloutType="simple")
    style = ET.SubElement(settings, "text-style", {
        "fieldName": expression or "order",
        "isExpression": "1" if expression else "0",
        "fontSize": f"{LABEL_SIZE_PT:g}",
        "fontSizeUnit": "Point",
        "textColor": "0,0,0,255",
        "textOpacity": "1",
        "fontWeight": "75",
        "namedStyle": "Bold",
    })
    ET.SubElement(style, "text-buffer", {
        "bufferDraw": "1",
        "bufferSize": "0.8",
        "bufferSizeUnits": "MM",
        "bufferColor": "255,255,255,255",
        "bufferOpacity": "1",
        "bufferNoFill": "1",
        "bufferJoinStyle": "128",
    })
    if along_line:  # placement 2 = "parallel" (QgsPalLayerSettings::Line), above or on the line
        ET.SubElement(settings, "placement", placement="2", placementFlags="10", dist="0.6", distUnits="MM")
    else:  # placement 6 = "around point, ordered positions" (QgsPalLayerSettings::OrderedPositionsAroundPoint)
        ET.SubElement(settings, "placement", placement="6", dist="0.6", distUnits="MM",
                      predefinedPositionOrder="TR,TL,BR,BL,R,L,TSR,BSR")
    ET.SubElement(settings, "rendering", obstacle="1", drawLabels="1", displayAll="0",
                  labelPerPart="0", upsidedownLabels="0")


def qml_for(layer: LayerKind) -> str:
    """The QML style document for a deepway layer kind (one of ``LAYER_KINDS``)."""
    if layer not in LAYER_KINDS:
        raise ValueError(f"no style for layer kind {layer!r}; expected one of {LAYER_KINDS}")
    root = ET.Element("qgis", version=QGIS_VERSION, styleCategories="Symbology|Labeling",
                      labelsEnabled="1" if layer in ("waypoints", "lanes") else "0")
    if layer == "path":
        _path_renderer(root)
    elif layer == "rows":
        _line_renderer(root, ROW_COLOR, ROW_WIDTH_MM, "solid")
    elif layer == "lanes":
        _line_renderer(root, LANE_COLOR, LANE_WIDTH_MM, "dash")
        _order_labels(root, along_line=True, expression="'lane ' || \"lane_id\"")
    elif layer == "left_out":
        _line_renderer(root, LEFT_OUT_COLOR, LEFT_OUT_WIDTH_MM, "dash")
    else:
        _waypoints_renderer(root)
        _order_labels(root)
    ET.indent(root)
    return "<!DOCTYPE qgis PUBLIC 'http://mrcc.com/qgis.dtd' 'SYSTEM'>\n" + ET.tostring(
        root, encoding="unicode") + "\n"


# The table as QGIS creates it (QgsOgrProviderUtils, "Save as default" on a GeoPackage layer).
_LAYER_STYLES_DDL = """
CREATE TABLE IF NOT EXISTS layer_styles (
    id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
    f_table_catalog TEXT(256),
    f_table_schema TEXT(256),
    f_table_name TEXT(256),
    f_geometry_column TEXT(256),
    styleName TEXT(30),
    styleQML TEXT,
    styleSLD TEXT,
    useAsDefault BOOLEAN,
    description TEXT,
    owner TEXT(30),
    ui TEXT(30),
    update_time DATETIME DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ','now'))
)
"""


def write_gpkg_styles(gpkg_path: Path | str,
                      layers: Mapping[str, LayerKind] | None = None) -> list[str]:
    """Store deepway's default styles in a GeoPackage's ``layer_styles`` table, in place.

    ``layers`` maps a feature table name to its kind; by default every table named after a
    kind (``path``, ``waypoints``, ``rows``, ``lanes``) is styled. The table is registered in
    ``gpkg_contents`` (data type ``attributes``) so the GeoPackage stays valid. Running it again replaces deepway's rows
    (idempotent) and keeps styles that others saved. Returns the names of the styled tables.
    """
    gpkg_path = Path(gpkg_path)
    if not gpkg_path.is_file():
        raise OutputError(f"cannot style {gpkg_path}: no such GeoPackage")
    try:
        con = sqlite3.connect(gpkg_path)
    except sqlite3.Error as exc:
        raise OutputError(f"cannot open GeoPackage {gpkg_path}: {exc}") from None
    try:
        with con:
            try:
                geometry_columns = dict(con.execute(
                    "SELECT table_name, column_name FROM gpkg_geometry_columns").fetchall())
            except sqlite3.DatabaseError as exc:
                raise OutputError(f"{gpkg_path} is not a GeoPackage: {exc}") from None
            wanted = dict(layers) if layers is not None else {
                name: name for name in geometry_columns if name in LAYER_KINDS}
            missing = sorted(set(wanted) - set(geometry_columns))
            if missing:
                raise OutputError(f"{gpkg_path} has no feature table {', '.join(missing)}")
            con.execute(_LAYER_STYLES_DDL)
            now = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
            for table, kind in wanted.items():
                con.execute("DELETE FROM layer_styles WHERE f_table_name = ? AND styleName = ?",
                            (table, STYLE_NAME))
                con.execute(
                    "INSERT INTO layer_styles (f_table_catalog, f_table_schema, f_table_name, "
                    "f_geometry_column, styleName, styleQML, styleSLD, useAsDefault, description, "
                    "owner, ui, update_time) VALUES ('', '', ?, ?, ?, ?, '', 1, ?, '', NULL, ?)",
                    (table, geometry_columns[table], STYLE_NAME, qml_for(kind),
                     f"deepway {kind} style", now))
            con.execute(
                "INSERT OR REPLACE INTO gpkg_contents (table_name, data_type, identifier, "
                "description, last_change) VALUES ('layer_styles', 'attributes', 'layer_styles', "
                "'QGIS layer styles', ?)", (now,))
    finally:
        con.close()
    return sorted(wanted)
