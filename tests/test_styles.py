"""QML styles and the GeoPackage ``layer_styles`` table (QGIS-free checks; QGIS loads them in
test_qgis.py)."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from deepway_gis.errors import OutputError
from deepway_gis.export.styles import STYLE_NAME, qml_for, write_gpkg_styles

N_WAYPOINTS = 6


GROUPS = ["A", "B", "B", "A", "A", "B"]


def sample_lane_ends():
    """(N_WAYPOINTS, 2) lonlat: the ends of three lanes 20 m long, 2.5 m apart, near 45 N,
    in driving order (groups GROUPS)."""
    import numpy as np

    lon0, lat0, dlon, dlat = 11.0, 45.0, 2.5 / 78_700, 20 / 111_000  # 1e-5 deg lon ~ 0.79 m
    lane = np.arange(N_WAYPOINTS) // 2
    north = np.array([0, 1, 1, 0, 0, 1])  # A at the south end, B at the north end
    return np.column_stack([lon0 + lane * dlon, lat0 + north * dlat])


def write_sample_layers(base: Path, fmt: str = "gpkg") -> dict[str, str]:
    """A hand-made path and its waypoints in EPSG:4326, written the way deepway's exporter
    lays them out: a GeoPackage (version 1.2) with layers ``path`` and ``waypoints``, or two
    files ``<base>.<ext>`` and ``<base>_waypoints.<ext>``. Returns {kind: OGR URI}."""
    import geopandas as gpd
    from shapely.geometry import LineString, Point

    ends = [tuple(p) for p in sample_lane_ends()]
    path = gpd.GeoDataFrame(
        {"field": ["sample"], "field_id": [0], "length_m": [100.0], "lanes": [3],
         "lanes_planned": [3], "lanes_left_out": [0]},
        geometry=[LineString(ends)], crs="EPSG:4326")
    waypoints = gpd.GeoDataFrame(
        {"field_id": [0] * N_WAYPOINTS, "order": list(range(N_WAYPOINTS)),
         "group": GROUPS, "lane": [i // 2 for i in range(N_WAYPOINTS)],
         "confidence": [0.97] * N_WAYPOINTS},
        geometry=[Point(p) for p in ends], crs="EPSG:4326")
    if fmt == "gpkg":
        gpkg = base.with_suffix(".gpkg")
        for name, frame in (("path", path), ("waypoints", waypoints)):
            frame.to_file(gpkg, layer=name, driver="GPKG", engine="pyogrio",
                          dataset_options={"VERSION": "1.2"})
        write_gpkg_styles(gpkg)
        return {kind: f"{gpkg}|layername={kind}" for kind in ("path", "waypoints")}
    driver = {"geojson": "GeoJSON", "shp": "ESRI Shapefile"}[fmt]
    uris = {}
    for kind, frame, stem in (("path", path, base.name), ("waypoints", waypoints,
                                                           f"{base.name}_waypoints")):
        target = base.with_name(f"{stem}.{fmt}")
        frame.to_file(target, driver=driver, engine="pyogrio")
        target.with_suffix(".qml").write_text(qml_for(kind), encoding="utf-8")
        uris[kind] = str(target)
    return uris


def sample_plan():
    """A FieldPlan (the exporters' input) through the sample lane ends, with its rows (two
    lines either side of the first lane), the first lane and the last lane left out."""
    import numpy as np

    from deepway_gis.types import FieldLine, FieldPlan

    ends = sample_lane_ends()
    rows = [FieldLine(ends[[0, 1]] + [d, 0], {"row_id": k, "block": 1, "length_m": 20.0, "gaps": 0})
            for k, d in enumerate((-1.6e-5, 1.6e-5), start=1)]
    lanes = [FieldLine(ends[[0, 1]], {"lane_id": 0, "order": 0, "direction": "AB", "length_m": 20.0,
                                      "width_m": 2.5, "block": 1})]
    left_out = [FieldLine(ends[[4, 5]], {"lane_id": 2, "reason": "no centre line keeps the clearance"})]
    return FieldPlan(name="sample", field_id="sample", path_lonlat=ends, wp_lonlat=ends,
                     wp_order=np.arange(N_WAYPOINTS), wp_group=np.array(GROUPS),
                     wp_lane=np.arange(N_WAYPOINTS) // 2, wp_conf=np.full(N_WAYPOINTS, 0.95),
                     length_m=100.0, lanes_total=3, lanes_planned=2, rows=rows, lanes=lanes,
                     left_out_lanes=left_out)


def _layers_by_class(root: ET.Element) -> list[str]:
    return [layer.get("class") for layer in root.iter("layer")]


def _options(layer: ET.Element) -> dict[str, str]:
    return {o.get("name"): o.get("value") for o in layer.find("Option")}


def test_path_style_is_a_line_with_arrows():
    root = ET.fromstring(qml_for("path").split("\n", 1)[1])
    renderer = root.find("renderer-v2")
    assert renderer.get("type") == "singleSymbol"
    assert _layers_by_class(root) == ["SimpleLine", "MarkerLine", "SimpleMarker"]
    marker_line = next(l for l in root.iter("layer") if l.get("class") == "MarkerLine")
    assert _options(marker_line)["placement"] == "interval"
    assert _options(marker_line)["rotate"] == "1"
    arrow = marker_line.find("symbol/layer")
    assert _options(arrow)["name"] == "filled_arrowhead"


def test_waypoint_style_is_categorised_by_group_and_labelled_by_order():
    root = ET.fromstring(qml_for("waypoints").split("\n", 1)[1])
    renderer = root.find("renderer-v2")
    # by group, and the ends of lanes left out (no order) grey
    assert (renderer.get("type"), renderer.get("attr")) == ("categorizedSymbol", 'if("order" IS NULL, \'left out\', "group")')
    assert [c.get("value") for c in renderer.iter("category")] == ["A", "B", "left out"]
    colours = {_options(l)["color"] for l in renderer.iter("layer")}
    assert len(colours) == 3
    assert root.get("labelsEnabled") == "1"
    assert root.find("labeling/settings/text-style").get("fieldName") == "order"


def test_unknown_layer_kind():
    with pytest.raises(ValueError, match="no style"):
        qml_for("parcels")  # type: ignore[arg-type]


def test_rows_thin_green_and_lanes_dashed_with_lane_id_labels():
    rows = ET.fromstring(qml_for("rows").split("\n", 1)[1])
    props = {o.get("name"): o.get("value") for o in rows.iter("Option") if o.get("name")}
    assert props["line_color"].startswith("51,160,44") and float(props["line_width"]) <= 0.3
    assert props["line_style"] == "solid" and rows.get("labelsEnabled") == "0"
    lanes = ET.fromstring(qml_for("lanes").split("\n", 1)[1])
    props = {o.get("name"): o.get("value") for o in lanes.iter("Option") if o.get("name")}
    assert props["line_style"] == "dash"
    assert lanes.get("labelsEnabled") == "1"
    style = lanes.find("labeling/settings/text-style")  # "lane 5": the id every message names
    assert style.get("fieldName") == "'lane ' || \"lane_id\"" and style.get("isExpression") == "1"
    assert lanes.find("labeling/settings/placement").get("placement") == "2"  # along the line


def test_gpkg_styles_table_is_registered_and_idempotent(tmp_path):
    uris = write_sample_layers(tmp_path / "field")
    gpkg = uris["path"].split("|")[0]
    con = sqlite3.connect(gpkg)
    con.execute("INSERT INTO layer_styles (f_table_catalog, f_table_schema, f_table_name, "
                "f_geometry_column, styleName, styleQML, useAsDefault) "
                "VALUES ('', '', 'path', 'geom', 'mine', '<qgis/>', 0)")
    con.commit()
    con.close()
    assert write_gpkg_styles(gpkg) == ["path", "waypoints"]  # again: replaces deepway's rows

    con = sqlite3.connect(gpkg)
    rows = con.execute("SELECT f_table_name, f_geometry_column, styleName, useAsDefault, "
                       "f_table_schema FROM layer_styles ORDER BY f_table_name, styleName").fetchall()
    geom = dict(con.execute("SELECT table_name, column_name FROM gpkg_geometry_columns"))
    contents = con.execute("SELECT data_type, identifier FROM gpkg_contents "
                           "WHERE table_name = 'layer_styles'").fetchall()
    version = con.execute("PRAGMA user_version").fetchone()[0]
    integrity = con.execute("PRAGMA integrity_check").fetchone()[0]
    con.close()
    assert rows == [("path", geom["path"], STYLE_NAME, 1, ""), ("path", "geom", "mine", 0, ""),
                    ("waypoints", geom["waypoints"], STYLE_NAME, 1, "")]
    assert contents == [("attributes", "layer_styles")]
    assert version == 10200 and integrity == "ok"


def test_gpkg_still_reads_back(tmp_path):
    import pyogrio

    gpkg = write_sample_layers(tmp_path / "field")["path"].split("|")[0]
    layers = {name: geom for name, geom in pyogrio.list_layers(gpkg)}
    assert layers["path"] == "LineString" and layers["waypoints"] == "Point"
    info = pyogrio.read_info(gpkg, layer="waypoints")
    assert info["crs"] == "EPSG:4326" and info["features"] == N_WAYPOINTS


def test_gpkg_styles_errors(tmp_path):
    with pytest.raises(OutputError, match="no such GeoPackage"):
        write_gpkg_styles(tmp_path / "missing.gpkg")
    not_gpkg = tmp_path / "text.gpkg"
    not_gpkg.write_text("hello")
    with pytest.raises(OutputError, match="not a GeoPackage"):
        write_gpkg_styles(not_gpkg)
    gpkg = write_sample_layers(tmp_path / "field")["path"].split("|")[0]
    with pytest.raises(OutputError, match="no feature table rows"):
        write_gpkg_styles(gpkg, {"rows": "path"})


GDAL_VALIDATOR = Path("/usr/lib/python3/dist-packages/osgeo_utils/samples/validate_gpkg.py")


@pytest.mark.skipif(not GDAL_VALIDATOR.is_file(),
                    reason="GDAL's validate_gpkg.py is not installed (apt-get install python3-gdal)")
def test_styled_gpkg_passes_gdal_validator(tmp_path):
    gpkg = write_sample_layers(tmp_path / "field")["path"].split("|")[0]
    done = subprocess.run(["/usr/bin/python3", str(GDAL_VALIDATOR), gpkg], check=False, capture_output=True,
                          text=True, env={"PATH": os.environ.get("PATH", "")})
    assert done.returncode == 0 and not done.stdout.strip(), done.stdout + done.stderr
