"""Rows and lanes layers of the vector exporter (issue 19), without the network: GeoPackage
layers and KML folders beside the path, --rows / --lanes files in any format, read back by
OGR and by ``read_lines``; the path readers still see only the path."""

from __future__ import annotations

import numpy as np
import pytest

from deepway_gis.export.vector import LANE_LAYER, ROW_LAYER, read_lines, read_paths, write_plans
from deepway_gis.types import FieldLine, FieldPlan


def _plan() -> FieldPlan:
    lon = np.linspace(8.05, 8.051, 5)
    rows = [FieldLine(np.column_stack([lon, np.full(5, 44.7 + k * 2.5e-5)]),
                      {"row_id": k + 1, "block": 1, "length_m": 79.1, "gaps": k}) for k in range(3)]  # fmt: skip
    lanes = [FieldLine(np.column_stack([lon, np.full(5, 44.7 + (k + 0.5) * 2.5e-5)])[:: 1 if k == 0 else -1],
                       {"lane_id": k, "order": k, "direction": "AB" if k == 0 else "BA", "length_m": 79.1,
                        "width_m": 2.78, "block": 1}) for k in range(2)]  # fmt: skip
    path = np.concatenate([lanes[0].lonlat, lanes[1].lonlat])
    return FieldPlan(name="f", field_id="f1", path_lonlat=path, wp_lonlat=path[[0, 4, 5, 9]],
                     wp_order=np.arange(4), wp_group=np.array(["A", "B", "B", "A"]), wp_lane=np.array([0, 0, 1, 1]),
                     wp_conf=np.full(4, 0.9), length_m=160.0, lanes_total=2, lanes_planned=2, rows=rows, lanes=lanes)


@pytest.mark.parametrize("ext", ["gpkg", "kml"])
def test_multi_layer_files_hold_rows_and_lanes(tmp_path, ext):
    import pyogrio

    plan = _plan()
    out = tmp_path / f"plan.{ext}"
    write_plans([plan], out)
    layers = {str(n) for n, g in pyogrio.list_layers(out) if g is not None}
    assert {"path", "waypoints", ROW_LAYER, LANE_LAYER} <= layers
    rows, lanes = read_lines(out, ROW_LAYER)["f1"], read_lines(out, LANE_LAYER)["f1"]
    assert [r.attrs["row_id"] for r in rows] == [1, 2, 3] and [r.attrs["gaps"] for r in rows] == [0, 1, 2]
    assert [ln.attrs["direction"] for ln in lanes] == ["AB", "BA"]
    assert lanes[1].attrs["width_m"] == pytest.approx(2.78)
    for got, want in zip(rows + lanes, plan.rows + plan.lanes):
        assert np.abs(got.lonlat[:, :2] - want.lonlat).max() < 1e-7
    assert len(read_paths(out)) == 1  # rows and lanes are lines, but not paths


@pytest.mark.parametrize("ext", ["geojson", "shp", "gpkg"])
def test_rows_and_lanes_files(tmp_path, ext):
    import pyogrio

    plan = _plan()
    written = write_plans([plan], tmp_path / "p.geojson", rows_out=tmp_path / f"rows.{ext}",
                          lanes_out=tmp_path / f"lanes.{ext}")  # fmt: skip
    assert len(written) == 3

    def read(name):  # a GeoPackage also holds layer_styles: name the layer
        return pyogrio.read_dataframe(tmp_path / f"{name}.{ext}", layer=name if ext == "gpkg" else None)

    rows, lanes = read(ROW_LAYER), read(LANE_LAYER)
    assert list(rows["row_id"]) == [1, 2, 3] and list(lanes["order"]) == [0, 1]
    assert np.abs(np.asarray(lanes.geometry[1].coords) - plan.lanes[1].lonlat).max() < 1e-7
    if ext == "shp":
        assert (tmp_path / "rows.qml").is_file() and (tmp_path / "lanes.qml").is_file()
    # a single-layer path file stays one LineString layer
    assert [str(n) for n, _ in pyogrio.list_layers(tmp_path / "p.geojson")] == ["p"]


def test_plans_without_rows_write_no_empty_layers(tmp_path):
    import pyogrio
    from dataclasses import replace

    write_plans([replace(_plan(), rows=[], lanes=[])], tmp_path / "p.gpkg")
    assert {str(n) for n, g in pyogrio.list_layers(tmp_path / "p.gpkg") if g is not None} == {"path", "waypoints"}
    assert read_lines(tmp_path / "p.gpkg", LANE_LAYER) == {}


@pytest.mark.parametrize("ext", ["gpkg", "kml"])
def test_lanes_left_out_layer(tmp_path, ext):
    """The lanes the vehicle cannot drive (issue 17): a ``left_out`` layer of lines with the
    lane and the reason, styled in a GeoPackage; none when every lane was driven."""
    import sqlite3
    from dataclasses import replace

    import pyogrio

    plan = _plan()
    lon = np.linspace(8.05, 8.051, 2)
    missed = [FieldLine(np.column_stack([lon, np.full(2, 44.7 + 2.5 * 2.5e-5)]),
                        {"lane_id": 2, "reason": "no centre line keeps the clearance"})]
    out = tmp_path / f"plan.{ext}"
    write_plans([replace(plan, lanes_total=3, left_out=["lane 2: no centre line keeps the clearance"],
                         left_out_lanes=missed)], out)
    df = pyogrio.read_dataframe(out, layer="left_out")
    assert list(df["lane_id"].astype(int)) == [2] and list(df["reason"]) == ["no centre line keeps the clearance"]
    assert list(df["field_id"]) == ["f1"]
    assert np.abs(np.asarray(df.geometry[0].coords)[:, :2] - missed[0].lonlat).max() < 1e-7
    assert len(read_paths(out)) == 1  # not a path
    if ext == "gpkg":
        with sqlite3.connect(out) as con:
            styled = {r[0] for r in con.execute("SELECT f_table_name FROM layer_styles")}
        assert "left_out" in styled
    write_plans([plan], tmp_path / f"done.{ext}")
    assert "left_out" not in {str(n) for n, _ in pyogrio.list_layers(tmp_path / f"done.{ext}")}
