"""Rows and lanes layers in the vector outputs of ``deepway plan`` (issue 19), on the sample
fields with the shipped model, and the guidance formats ``deepway export`` writes from them."""

from __future__ import annotations

from rowfields import SAMPLE_LEFT_OUT, SAMPLE_PLANNED

import csv
import re
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from deepway_gis.cli.app import app
from deepway_gis.detect.onnx import default_model_path

pytestmark = pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")

SAMPLES = Path(__file__).resolve().parent.parent / "sample_fields"


def drawn_rows(name: str) -> int:
    """Rows the generator drew: its ground truth has two waypoints per lane, rows = lanes + 1."""
    with open(SAMPLES / f"{name}_waypoints.csv") as f:
        return len(list(csv.DictReader(f))) // 2 + 1


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("rows")
    res = CliRunner().invoke(app, ["plan", str(SAMPLES / "straight_utm32n.tif"), "-o", str(out / "p.gpkg"),
                                   "--rows", str(out / "rows.geojson"), "--lanes", str(out / "lanes.shp"),
                                   "--left-out", str(out / "left_out.geojson"),
                                   "--report", str(out / "report.json"), "-q"])  # fmt: skip
    # the narrow lanes (rowfields.SAMPLE_LEFT_OUT) narrow to under the 0.6 m robot (0.3 m from the centre line to the source
    # rows' pixel edges on both sides): closed there, left out and reported (exit 1), the rest
    # written (the vehicle planner, exact on 0.03 m sub-cells, leaves out as many)
    assert res.exit_code == 1 and f"{SAMPLE_PLANNED} of 35 lanes" in res.output, res.output
    assert re.search(r"lane 5 at \([^)]*\): closed; its only collision-free path runs along another lane", res.output)
    return out


def test_left_out_file_holds_the_left_out_layer(planned, tmp_path):
    """``--left-out FILE`` (issue 16) writes the left_out layer in any format: the same lanes
    and reasons as the .gpkg's; empty (no feature) for a complete plan; one field only."""
    import pyogrio

    got = pyogrio.read_dataframe(planned / "left_out.geojson")
    want = pyogrio.read_dataframe(planned / "p.gpkg", layer="left_out")
    assert sorted(got["lane_id"]) == sorted(want["lane_id"]) and len(got) == SAMPLE_LEFT_OUT
    assert sorted(got["reason"]) == sorted(want["reason"])
    res = CliRunner().invoke(app, ["plan", str(SAMPLES / "drone_utm32n.tif"), "-o", str(tmp_path / "d.geojson"),
                                   "--left-out", str(tmp_path / "none.geojson"), "-q"])
    assert res.exit_code == 0, res.output
    assert len(pyogrio.read_dataframe(tmp_path / "none.geojson")) == 0
    res = CliRunner().invoke(app, ["plan", str(SAMPLES / "drone_utm32n.tif"), str(SAMPLES / "curved_wgs84.tif"),
                                   "-o", str(tmp_path / "out"), "--left-out", str(tmp_path / "lo.geojson")])
    assert res.exit_code == 2 and "--left-out take one field" in res.output


def test_sample_field_rows_and_lanes_layers(planned):
    import pyogrio

    layers = sorted(str(n) for n, g in pyogrio.list_layers(planned / "p.gpkg") if g is not None)
    assert layers == ["lanes", "left_out", "path", "rows", "waypoints"]
    left = pyogrio.read_dataframe(planned / "p.gpkg", layer="left_out")  # the grid planner's lanes left out
    # (where a lane narrows under the vehicle's width, the reason says where, in the CRS and lon/lat)
    assert all(why.startswith("closed; its only collision-free path runs along another lane") for why in left["reason"])
    assert len(left) == SAMPLE_LEFT_OUT and all("net" not in why for why in left["reason"])
    assert any("it narrows to 0.5" in why and "EPSG:32632; lon " in why for why in left["reason"])
    rows = pyogrio.read_dataframe(planned / "p.gpkg", layer="rows")
    lanes = pyogrio.read_dataframe(planned / "p.gpkg", layer="lanes")
    report = json.loads((planned / "report.json").read_text())
    assert len(rows) == drawn_rows("straight_utm32n") == 36
    assert len(lanes) == report["fields"][0]["lanes_planned"] == SAMPLE_PLANNED
    assert list(lanes["order"]) == list(range(SAMPLE_PLANNED))
    assert set(lanes["direction"]) == {"AB", "BA"}
    # rows 2.9 m apart on average (sample_fields/README.md), each jittered by the generator
    # (more without the narrow lanes, which are left out)
    assert lanes["width_m"].mean() == pytest.approx(3.0, abs=0.15) and lanes["width_m"].between(1.8, 4.0).all()
    assert rows["length_m"].max() == pytest.approx(130, abs=6)  # 520 px at 0.25 m
    # the separate files hold the same features; the GeoPackage styles them
    assert len(pyogrio.read_dataframe(planned / "rows.geojson")) == 36
    assert len(pyogrio.read_dataframe(planned / "lanes.shp")) == SAMPLE_PLANNED
    assert (planned / "lanes.qml").is_file()
    import sqlite3

    with sqlite3.connect(planned / "p.gpkg") as con:
        styled = {r[0] for r in con.execute("SELECT f_table_name FROM layer_styles")}
    assert {"rows", "lanes", "path", "waypoints"} <= styled


def test_sample_field_lanes_lie_mid_way_between_their_rows(planned):
    """Issue 19 on the sample field: lane k runs mid-way between rows k + 1 and k + 2 (row ids
    from 1 across the field), within 0.1 m wherever both stand beside it. Lanes 2, 7, 14 and
    30 once lay in their neighbours' corridors, joined around a row's tip."""
    import pyogrio
    import shapely

    rows = pyogrio.read_dataframe(planned / "p.gpkg", layer="rows").to_crs("EPSG:32632")
    lanes = pyogrio.read_dataframe(planned / "p.gpkg", layer="lanes").to_crs("EPSG:32632")
    by_id = dict(zip(rows["row_id"], rows.geometry))
    for lane_id, width, geom in zip(lanes["lane_id"], lanes["width_m"], lanes.geometry):
        inner = shapely.points(np.asarray(geom.coords)[1:-1])  # the ends run out past the row tips
        da, db = shapely.distance(inner, by_id[lane_id + 1]), shapely.distance(inner, by_id[lane_id + 2])
        beside = (da < width) & (db < width)
        assert beside.sum() >= 0.5 * len(inner), lane_id
        assert np.abs(da - db)[beside].max() / 2 < 0.1, lane_id


def _lanes_follow_their_waypoints_and_rows(gpkg: Path) -> None:
    """Each lane of a plan passes within a quarter of its width of its two waypoints (the lane
    the plan drives), turns by less than 30 degrees at each vertex, and wherever two rows stand
    beside it runs mid-way between the nearest two, within 0.1 m."""
    import pyogrio
    import shapely

    lanes = pyogrio.read_dataframe(gpkg, layer="lanes")
    crs = lanes.estimate_utm_crs()
    lanes = lanes.to_crs(crs)
    rows = pyogrio.read_dataframe(gpkg, layer="rows").to_crs(crs).geometry.values
    wps = pyogrio.read_dataframe(gpkg, layer="waypoints").to_crs(crs)
    for lane_id, width, geom in zip(lanes["lane_id"], lanes["width_m"], lanes.geometry):
        ends = wps[wps["lane"] == lane_id].geometry
        assert len(ends) == 2 and max(geom.distance(p) for p in ends) < 0.25 * width, lane_id
        xy = np.asarray(geom.coords)
        heading = np.unwrap(np.arctan2(*np.diff(xy, axis=0).T[::-1]))
        assert np.degrees(np.abs(np.diff(heading))).max(initial=0) < 30, lane_id
        inner = shapely.points(xy[1:-1])
        near = np.sort(np.stack([shapely.distance(inner, row) for row in rows], axis=1), axis=1)[:, :2]
        beside = near[:, 1] < width
        assert beside.mean() > 0.5 and (np.diff(near[beside], axis=1) / 2).max() < 0.1, lane_id


def test_sample_field_lanes_follow_their_waypoints(planned):
    _lanes_follow_their_waypoints_and_rows(planned / "p.gpkg")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["curved_wgs84", "drone_utm32n"])
def test_other_sample_fields_lanes_follow_their_waypoints_and_rows(name, tmp_path):
    """The curved field's lane 10 lay in its neighbour's corridor, and the drone field's lane 4
    ended with a 4 m kick sideways, before each lane followed its own corridor from its entry."""
    res = CliRunner().invoke(app, ["plan", str(SAMPLES / f"{name}.tif"), "-o", str(tmp_path / "p.gpkg"), "-q"])
    assert res.exit_code in (0, 1), res.output
    _lanes_follow_their_waypoints_and_rows(tmp_path / "p.gpkg")


def test_export_reads_only_the_path_layer(planned, tmp_path):
    res = CliRunner().invoke(app, ["export", str(planned / "p.gpkg"), "--nav2", str(tmp_path / "m.yaml")])
    assert res.exit_code == 0, res.output
    assert res.output.count("points") == 1  # one path, not the rows and lanes


def test_export_guidance_formats_from_the_plan(planned, tmp_path):
    import pyogrio

    res = CliRunner().invoke(app, ["export", str(planned / "p.gpkg"), "--isoxml", str(tmp_path / "TASKDATA"),
                                   "--agopengps", str(tmp_path / "aog"), "--guidance", str(tmp_path / "g.shp.zip"),
                                   "--nav2-rows", str(tmp_path / "field.gml")])  # fmt: skip
    assert res.exit_code == 0, res.output
    from test_guidance import check_isoxml

    root = ET.parse(tmp_path / "TASKDATA" / "TASKDATA.XML").getroot()
    check_isoxml(root)  # ISO 11783-10's element definitions
    assert len(root.findall("PFD/GGP/GPN")) == SAMPLE_PLANNED
    lanes = pyogrio.read_dataframe(planned / "p.gpkg", layer="lanes")
    zipped = pyogrio.read_dataframe(tmp_path / "g.shp.zip", layer="guidance")
    assert len(zipped) == SAMPLE_PLANNED
    for a, b in zip(lanes.geometry, zipped.geometry):
        assert np.abs(np.asarray(a.coords) - np.asarray(b.coords)).max() < 1e-7
    assert len(ET.parse(tmp_path / "field.gml").getroot().findall("Row")) == 36
    tracks = (tmp_path / "aog" / "TrackLines.txt").read_text().splitlines()
    # named by lane_id, as the plan's messages and layers name it, and its place in the route
    assert tracks[0] == "$TrackLines" and tracks[1] == f"lane {int(lanes['lane_id'][0])} (1 of {SAMPLE_PLANNED})"
    # the boundary encloses every lane
    import shapely

    (boundary,) = pyogrio.read_dataframe(tmp_path / "g.shp.zip", layer="boundary").geometry
    assert all(boundary.buffer(1e-6).contains(shapely.LineString(np.asarray(g.coords))) for g in lanes.geometry)


def test_export_guidance_needs_lanes(tmp_path):
    geo = tmp_path / "p.geojson"
    geo.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
                   "geometry": {"type": "LineString", "coordinates": [[8.0, 44.0], [8.001, 44.0]]}}]}))  # fmt: skip
    res = CliRunner().invoke(app, ["export", str(geo), "--isoxml", str(tmp_path / "T")])
    assert res.exit_code == 2
    assert "no lanes layer" in res.output


def test_the_row_map_is_traced_only_for_outputs_that_hold_it(tmp_path):
    """Issue 20: the rows' and lanes' centre lines (a third of a field's time) only when an
    output holds them: --rows, --lanes, or a GeoPackage / KML path file."""
    from deepway_gis.pipeline import Outputs, needs_lines, run_field

    assert not needs_lines(tmp_path / "p.geojson") and not needs_lines(tmp_path / "p.shp") and not needs_lines(None)
    assert needs_lines(tmp_path / "p.gpkg") and needs_lines(tmp_path / "p.KML")
    assert needs_lines(tmp_path / "p.geojson", rows=tmp_path / "r.geojson")
    assert needs_lines(None, lanes=tmp_path / "l.geojson")
    sample = SAMPLES / "straight_utm32n.tif"
    light = run_field(sample, Outputs(tmp_path / "p.geojson"))
    assert light.plan.rows == [] and light.plan.lanes == []
    full = run_field(sample, Outputs(tmp_path / "p.gpkg"))
    assert full.plan.rows and full.plan.lanes
    assert full.lanes_planned == light.lanes_planned and full.length_m == light.length_m


@pytest.fixture(scope="module")
def planned_kml(tmp_path_factory):
    """The sample field planned to a KML, with its rows and lanes as GeoJSON, and every guidance
    format exported from the KML (as a Google Earth user would pass it on)."""
    out = tmp_path_factory.mktemp("rows_kml")
    res = CliRunner().invoke(app, ["plan", str(SAMPLES / "straight_utm32n.tif"), "-o", str(out / "p.kml"),
                                   "--rows", str(out / "rows.geojson"), "--lanes", str(out / "lanes.geojson"), "-q"])
    assert res.exit_code == 1 and f"{SAMPLE_PLANNED} of 35 lanes" in res.output, res.output
    res = CliRunner().invoke(app, ["export", str(out / "p.kml"), "--isoxml", str(out / "TASKDATA"),
                                   "--agopengps", str(out / "aog"), "--guidance", str(out / "g.shp.zip"),
                                   "--nav2-rows", str(out / "field.gml")])  # fmt: skip
    assert res.exit_code == 0 and f"{SAMPLE_PLANNED} lanes, 36 rows" in res.output, res.output
    return out


@pytest.mark.slow
def test_every_format_agrees_with_the_geojson(planned, planned_kml):
    """Issue 19: the coordinates of every vector and guidance format agree with the GeoJSON
    within 1e-7 degrees (about 1 cm), each read by its own reader."""
    import pyogrio
    from test_guidance import _f2c_field, _opennav_rows, read_agopengps

    tol = 1e-7
    out = planned_kml

    def lines(file, layer=None):
        df = pyogrio.read_dataframe(file, layer=layer)
        return [np.asarray(g.coords)[:, :2] for g in df.geometry]

    def agree(got, want, what):
        assert len(got) == len(want), what
        for a, b in zip(got, want):
            a, b = np.asarray(a, float), np.asarray(b, float)
            assert a.shape == b.shape and np.abs(a - b).max() < tol, what

    rows, lanes = lines(out / "rows.geojson"), lines(out / "lanes.geojson")
    assert (len(rows), len(lanes)) == (36, SAMPLE_PLANNED)
    # the vector outputs: KML folders; the GeoPackage layers and Shapefile of another run of the same plan
    agree(lines(out / "p.kml", "rows"), rows, "KML rows")
    agree(lines(out / "p.kml", "lanes"), lanes, "KML lanes")
    agree(lines(planned / "p.gpkg", "rows"), rows, "GeoPackage rows")
    agree(lines(planned / "p.gpkg", "lanes"), lanes, "GeoPackage lanes")
    agree(lines(planned / "lanes.shp"), lanes, "Shapefile lanes")
    agree(lines(planned / "rows.geojson"), rows, "GeoJSON rows of the other run")
    # the guidance formats: lanes (AB lines hold only their ends) and rows
    agree(lines(out / "g.shp.zip", "guidance"), lanes, "zipped Shapefile")
    root = ET.parse(out / "TASKDATA" / "TASKDATA.XML").getroot()
    gpns = root.findall("PFD/GGP/GPN")
    isoxml = [[[float(p.get("D")), float(p.get("C"))] for p in g.find("LSG").findall("PNT")] for g in gpns]
    agree(isoxml, [ln if g.get("C") == "3" else ln[[0, -1]] for g, ln in zip(gpns, lanes)], "ISOXML")
    tracks = read_agopengps(out / "aog")["tracks"]
    agree([t["lonlat"] for t in tracks], [ln if t["mode"] == 4 else ln[[0, -1]] for t, ln in zip(tracks, lanes)],
          "AgOpenGPS")
    agree([np.asarray(r.coords) for r in _opennav_rows(out / "field.gml")], rows, "Nav2 row coverage GML")
    agree(lines(out / "field.gml", "Row"), rows, "the GML in OGR")
    # one boundary in each format
    ring = np.asarray(pyogrio.read_dataframe(out / "g.shp.zip", layer="boundary").geometry[0].exterior.coords)
    isoxml_ring = np.array([[float(p.get("D")), float(p.get("C"))] for p in root.findall("PFD/PLN/LSG/PNT")])
    gml_ring = np.asarray(_f2c_field(out / "field.gml").exterior.coords)
    aog_ring = read_agopengps(out / "aog")["boundary"]
    agree([isoxml_ring], [gml_ring], "ISOXML and GML boundaries")
    agree([aog_ring], [gml_ring[:-1]], "AgOpenGPS and GML boundaries")
    # the Shapefile's ring runs clockwise (OGR's rule for outer rings): the same vertices
    assert len(ring) == len(gml_ring)
    assert np.abs(ring[:, None, :] - gml_ring[None, :, :]).max(axis=2).min(axis=1).max() < tol
