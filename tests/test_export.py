"""Stage export: vector files read back by geopandas/pyogrio (and GDAL 3.6 / QGIS 3.22 when present)."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import geopandas as gpd
import numpy as np
import pyogrio
import pytest
from pyproj import Transformer

from deepway_gis.export import vector as export
from deepway_gis.errors import InputError, OutputError
from deepway_gis.types import FieldPlan

LON0, LAT0 = 11.3500, 44.5000  # a vineyard near Bologna
FORMATS = [".geojson", ".kml", ".shp", ".gpkg"]


def serpentine_plan(
    field_id: str = "f1", name: str = "vigna", lon0: float = LON0, lat0: float = LAT0,
    lanes: int = 4, spacing: float = 2.5, length: float = 30.0, step: float = 0.5,
) -> FieldPlan:  # fmt: skip
    """A hand-made planned field: lanes along north, driven A-B-B-A with arcs in the headland.

    The path is built in metres east/north around (lon0, lat0), then mapped to lonlat.
    """
    to_lonlat = Transformer.from_crs(
        f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84", "EPSG:4326", always_xy=True
    )
    pieces, ends, groups = [], [], []
    for i in range(lanes):
        ys = np.arange(0.0, length + 1e-9, step)
        lane = np.column_stack([np.full(len(ys), i * spacing), ys if i % 2 == 0 else ys[::-1]])
        if pieces:  # a headland arc from the previous lane end to this lane's start
            a, b = pieces[-1][-1], lane[0]
            t = np.linspace(0.0, 1.0, 7)[1:-1]
            bulge = 1.5 if i % 2 else -1.5
            pieces.append(np.column_stack([a[0] + (b[0] - a[0]) * t, a[1] + bulge * np.sin(np.pi * t)]))
        pieces.append(lane)
        ends += [lane[0], lane[-1]]
        groups += ["A", "B"] if i % 2 == 0 else ["B", "A"]
    en, wen = np.vstack(pieces), np.array(ends)
    path = np.column_stack(to_lonlat.transform(en[:, 0], en[:, 1]))
    wp = np.column_stack(to_lonlat.transform(wen[:, 0], wen[:, 1]))
    n = len(wp)
    return FieldPlan(
        name=name, field_id=field_id, path_lonlat=path, wp_lonlat=wp, wp_order=np.arange(n),
        wp_group=np.array(groups), wp_lane=np.repeat(np.arange(lanes), 2),
        wp_conf=np.linspace(0.9, 1.0, n), length_m=float(np.linalg.norm(np.diff(en, axis=0), axis=1).sum()),
        lanes_total=lanes + 1, lanes_planned=lanes, left_out=["lane 5: blocked"], attrs={"parcel": "P-12"},
    )  # fmt: skip


@pytest.fixture
def plans():
    return [serpentine_plan("f1"), serpentine_plan("f2", "other", lon0=LON0 + 0.001)]


def _write_all(plans, folder: Path) -> dict[str, tuple[Path, Path]]:
    """Every format: (file holding the path, file holding the waypoints)."""
    out = {}
    for ext in FORMATS:
        p = folder / f"path{ext}"
        w = None if ext in export.MULTI_LAYER else folder / f"wp{ext}"
        export.write_plans(plans, p, w)
        out[ext] = (p, w or p)
    return out


def _layer(file: Path, geom: str) -> gpd.GeoDataFrame:
    for name, _ in pyogrio.list_layers(file):
        df = gpd.read_file(file, layer=name)
        if len(df) and (df.geom_type == geom).all():
            return df
    raise AssertionError(f"no {geom} layer in {file}")


def test_every_format_reads_back_in_wgs84_with_the_right_counts(plans, tmp_path):
    files = _write_all(plans, tmp_path)
    for ext, (pfile, wfile) in files.items():
        paths, wps = _layer(pfile, "LineString"), _layer(wfile, "Point")
        assert paths.crs.to_epsg() == 4326, ext
        assert wps.crs.to_epsg() == 4326, ext
        assert len(paths) == 2, ext
        assert len(wps) == sum(len(p.wp_lonlat) for p in plans), ext
        assert list(paths["field_id"]) == ["f1", "f2"], ext
        assert set(wps["group"]) == {"A", "B"}, ext


def test_coordinates_agree_across_all_outputs(plans, tmp_path):
    files = _write_all(plans, tmp_path)
    want_path = np.vstack([p.path_lonlat for p in plans])
    want_wp = np.vstack([p.wp_lonlat for p in plans])
    for ext, (pfile, wfile) in files.items():
        paths, wps = _layer(pfile, "LineString"), _layer(wfile, "Point")
        got_path = np.vstack([np.asarray(g.coords)[:, :2] for g in paths.geometry])
        got_wp = np.column_stack([wps.geometry.x, wps.geometry.y])
        np.testing.assert_allclose(got_path, want_path, rtol=0, atol=1e-7, err_msg=ext)
        np.testing.assert_allclose(got_wp, want_wp, rtol=0, atol=1e-7, err_msg=ext)
        # and our own reader agrees
        ours = np.vstack([c for c, _ in export.read_paths(pfile)])
        np.testing.assert_allclose(ours, want_path, rtol=0, atol=1e-7, err_msg=ext)


def test_path_attributes(plans, tmp_path):
    for ext in FORMATS:
        target = tmp_path / f"p{ext}"
        export.write_plans(plans, target)
        (_, attrs), _ = export.read_paths(target)
        assert attrs["field"] == "vigna", ext
        assert attrs["field_id"] == "f1", ext
        assert attrs["lanes"] == 5 and attrs["lanes_planned"] == 4 and attrs["lanes_left_out"] == 1, ext
        assert attrs["status"] == "incomplete", ext  # as the table and the report say
        assert attrs["length_m"] == pytest.approx(plans[0].length_m), ext
        assert attrs["parcel"] == "P-12", ext


def test_waypoint_attributes_and_order(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.gpkg")
    wps = gpd.read_file(tmp_path / "p.gpkg", layer="waypoints")
    assert list(wps.columns[:-1]) == ["field_id", "order", "group", "lane", "confidence", "driven", "inferred"]
    assert not wps["inferred"].any()  # every one detected (confidence > 0)
    assert wps["driven"].all()  # no lane left out has waypoints here
    f1 = wps[wps.field_id == "f1"]
    assert list(f1["order"]) == list(range(8))
    assert list(f1["group"]) == ["A", "B", "B", "A", "A", "B", "B", "A"]
    np.testing.assert_allclose(f1["confidence"], plans[0].wp_conf)
    got = export.read_waypoints(tmp_path / "p.gpkg")
    np.testing.assert_allclose(got["f2"], plans[1].wp_lonlat, atol=1e-9)


def test_waypoints_of_lanes_left_out(plans, tmp_path):
    """The ends of a lane left out are in the waypoints layer, driven false and with no order
    (a field's waypoints do not depend on the vehicle); missions keep only the path's."""
    p = plans[0]
    off = np.array([[LON0 + 0.0003, 44.70], [LON0 + 0.0003, 44.7004]])
    p = FieldPlan(**{**p.__dict__, "left_out_wp_lonlat": off, "left_out_wp_group": np.array(["A", "B"]),
                     "left_out_wp_lane": np.array([5, 5]), "left_out_wp_conf": np.array([0.8, 0.0])})
    for ext in FORMATS:
        target = tmp_path / f"w{ext}"
        export.write_plans([p], tmp_path / f"p{ext}", None if ext in export.MULTI_LAYER else target)
        wfile = tmp_path / f"p{ext}" if ext in export.MULTI_LAYER else target
        wps = _layer(wfile, "Point")
        assert len(wps) == len(p.wp_lonlat) + 2, ext
        driven = wps["driven"].astype(str).str.lower().isin(["true", "1"]).to_numpy()
        assert driven.tolist() == [True] * len(p.wp_lonlat) + [False, False], ext
        assert wps["order"][~driven].isna().all() and list(wps["order"][driven]) == list(range(len(p.wp_lonlat))), ext
        assert list(wps["lane"][~driven]) == [5, 5] and list(wps["group"][~driven]) == ["A", "B"], ext
        inferred = wps["inferred"].astype(str).str.lower().isin(["true", "1"]).to_numpy()
        assert inferred.tolist() == [False] * (len(p.wp_lonlat) + 1) + [True], ext  # its confidence 0
        if ext != ".kml":  # (OGR's KML reader types SimpleData from the schema: the order stays an integer)
            assert pyogrio.read_info(wfile, layer="waypoints" if ext in export.MULTI_LAYER else None)["dtypes"][
                1].startswith("int"), ext
        got = export.read_waypoints(wfile)  # what deepway export keeps as lane ends: the path's
        np.testing.assert_allclose(got["f1"], p.wp_lonlat, atol=1e-9, err_msg=ext)


def test_order_stays_an_integer_with_no_lane_driven(plans, tmp_path):
    """No lane driven: every waypoint is a left-out end with no order, and the field is still
    an integer (a schema that does not depend on how the plan went; a QA review)."""
    p = plans[0]
    none = FieldPlan(**{**p.__dict__, "wp_lonlat": np.zeros((0, 2)), "wp_order": np.zeros(0, int),
                        "wp_group": np.zeros(0, str), "wp_lane": np.zeros(0, int), "wp_conf": np.zeros(0),
                        "left_out_wp_lonlat": p.wp_lonlat[:2], "left_out_wp_group": np.array(["A", "B"]),
                        "left_out_wp_lane": np.array([0, 0]), "left_out_wp_conf": np.array([0.9, 0.8])})
    for ext in (".gpkg", ".shp", ".kml"):
        out = tmp_path / f"n{ext}"
        export.write_plans([none], tmp_path / f"p{ext}", None if ext in export.MULTI_LAYER else out)
        wfile = tmp_path / f"p{ext}" if ext in export.MULTI_LAYER else out
        info = pyogrio.read_info(wfile, layer="waypoints" if ext in export.MULTI_LAYER else None)
        assert info["dtypes"][list(info["fields"]).index("order")].startswith("int"), ext


def test_a_shapefiles_logical_false_read_as_text_is_false():
    """GDAL before 3.7 reads a Shapefile's logical field as "T" / "F": a left-out end read so is
    no lane end of the mission (a QA review: 22 points kept, the mission's items reordered)."""
    from deepway_gis.export.vector import _false

    assert all(_false(v) for v in ("F", "f", "false", "0", "N", False, 0))
    assert not any(_false(v) for v in ("T", "true", "1", True, 1, None, float("nan")))


def test_geojson_is_rfc7946(plans, tmp_path):
    target = tmp_path / "p.geojson"
    export.write_plans(plans, target)
    doc = json.loads(target.read_text())
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    coords = np.array(doc["features"][0]["geometry"]["coordinates"])
    assert np.allclose(coords[0], [LON0, LAT0], atol=1e-6)  # longitude first
    assert np.abs(coords - plans[0].path_lonlat).max() < 1e-8  # >= 8 decimals kept
    assert doc["features"][0]["geometry"]["type"] == "LineString"


def test_kml_structure(plans, tmp_path):
    target = tmp_path / "p.kml"
    export.write_plans(plans, target)
    ns = {"k": export.KML_NS}
    root = ET.parse(target).getroot()
    assert root.tag == f"{{{export.KML_NS}}}kml"
    doc = root.find("k:Document", ns)
    folders = doc.findall("k:Folder", ns)
    assert [f.find("k:name", ns).text for f in folders] == ["path", "waypoints"]
    assert len(folders[0].findall("k:Placemark/k:LineString", ns)) == 2
    assert len(folders[1].findall("k:Placemark/k:Point", ns)) == 16
    geoms = root.findall(".//k:LineString", ns) + root.findall(".//k:Point", ns)
    assert all(g.find("k:altitudeMode", ns).text == "clampToGround" for g in geoms)
    # KML 2.2 schema order in Document: name, Style, Schema, then the Folders
    tags = [c.tag.split("}")[1] for c in doc]
    assert tags == ["name", "Style", "Style", "Style", "Style", "Schema", "Schema", "Folder", "Folder"]
    assert [str(n) for n, _ in pyogrio.list_layers(target)] == ["path", "waypoints"]


def test_gpkg_is_version_1_2_with_two_layers(plans, tmp_path):
    target = tmp_path / "p.gpkg"
    export.write_plans(plans, target)
    with sqlite3.connect(target) as db:
        assert db.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47  # "GPKG"
        assert db.execute("PRAGMA user_version").fetchone()[0] == 10200
        names = {r[0] for r in db.execute("SELECT table_name FROM gpkg_contents WHERE data_type = 'features'")}
        styled = {r[0] for r in db.execute("SELECT f_table_name FROM layer_styles WHERE useAsDefault")}
    assert names == {"path", "waypoints"}
    assert styled == {"path", "waypoints"}  # QGIS applies these default styles on load


def test_shapefile_gets_a_qml_sidecar(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.shp", tmp_path / "w.shp")
    assert "<qgis" in (tmp_path / "p.qml").read_text()
    assert (tmp_path / "w.qml").is_file()


def test_styled_gpkg_reads_back_without_the_style_table(plans, tmp_path):
    target = tmp_path / "p.gpkg"
    export.write_plans(plans, target)
    assert len(export.read_paths(target)) == len(plans)


OGRINFO = "/usr/bin/ogrinfo"  # the system GDAL, the one Debian's QGIS 3.22 uses


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists(OGRINFO), reason="no system ogrinfo")
def test_system_gdal_opens_every_output_without_warnings(plans, tmp_path):
    files = _write_all(plans, tmp_path)
    for pfile, wfile in files.values():
        for f in {pfile, wfile}:
            r = subprocess.run([OGRINFO, "-so", "-al", str(f)], capture_output=True, text=True, timeout=60)
            assert r.returncode == 0, r.stderr
            assert "Warning" not in r.stdout + r.stderr, (f, r.stderr)


_QGIS_SCRIPT = """
import os, sys
os.environ["QT_QPA_PLATFORM"] = "offscreen"
from qgis.core import QgsApplication, QgsVectorLayer
app = QgsApplication([], False)
app.initQgis()
msgs = []
QgsApplication.messageLog().messageReceived.connect(lambda m, tag, level: msgs.append(m))
for uri in sys.argv[1:]:
    layer = QgsVectorLayer(uri, "x", "ogr")
    print(uri, layer.isValid(), layer.featureCount(), layer.crs().authid())
app.processEvents()
print("MESSAGES", len(msgs), msgs)
"""


def _system_qgis() -> bool:
    if not os.path.exists("/usr/bin/python3"):
        return False
    r = subprocess.run(["/usr/bin/python3", "-c", "import qgis.core"], capture_output=True, timeout=60)
    return r.returncode == 0


@pytest.mark.slow
@pytest.mark.qgis
def test_qgis_opens_gpkg_and_kml_as_two_layers(plans, tmp_path):
    if not _system_qgis():
        pytest.skip("Debian's QGIS (python3-qgis) is not installed")
    export.write_plans(plans, tmp_path / "p.gpkg")
    export.write_plans(plans, tmp_path / "p.kml")
    uris = [f"{tmp_path}/p.{ext}|layername={layer}" for ext in ("gpkg", "kml") for layer in ("path", "waypoints")]
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    r = subprocess.run(
        ["/usr/bin/python3", "-c", _QGIS_SCRIPT, *uris], capture_output=True, text=True, timeout=120, env=env
    )
    lines = r.stdout.splitlines()
    assert r.returncode == 0, r.stderr
    for uri, count in zip(uris, [2, 16, 2, 16]):
        assert f"{uri} True {count} EPSG:4326" in lines, r.stdout
    assert "MESSAGES 0 []" in lines, r.stdout


def test_shapefile_sidecars_and_short_field_names(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.shp", tmp_path / "w.shp")
    for stem in ("p", "w"):
        for ext in (".shp", ".shx", ".dbf", ".prj", ".cpg"):
            assert (tmp_path / f"{stem}{ext}").exists()
    df = gpd.read_file(tmp_path / "p.shp")
    assert {"lanes_plan", "lanes_left"} <= set(df.columns)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_existing_output_is_untouched_without_overwrite(plans, tmp_path):
    for ext in FORMATS:
        target = tmp_path / f"p{ext}"
        target.write_bytes(b"keep me")
        with pytest.raises(OutputError, match="exists"):
            export.write_plans(plans, target)
        assert target.read_bytes() == b"keep me"
        export.write_plans(plans, target, overwrite=True)
        assert len(export.read_paths(target)) == 2


def test_existing_waypoints_output_stops_before_any_write(plans, tmp_path):
    (tmp_path / "w.geojson").write_text("keep")
    with pytest.raises(OutputError, match="exists"):
        export.write_plans(plans, tmp_path / "p.geojson", tmp_path / "w.geojson")
    assert not (tmp_path / "p.geojson").exists()
    assert (tmp_path / "w.geojson").read_text() == "keep"


def test_failing_write_leaves_no_file_and_no_temporary(plans, tmp_path, monkeypatch):
    real = pyogrio.write_dataframe
    calls = []

    def second_layer_fails(df, path, **kw):
        calls.append(kw.get("layer"))
        real(df, path, **kw)
        if len(calls) == 2:
            raise OSError("disk full")

    monkeypatch.setattr(pyogrio, "write_dataframe", second_layer_fails)
    from deepway_gis.errors import OutputError

    with pytest.raises(OutputError, match=f"cannot write {tmp_path / 'p.gpkg'} in folder .*: disk full"):
        export.write_plans(plans, tmp_path / "p.gpkg")
    assert calls == ["path", "waypoints"]
    assert list(tmp_path.iterdir()) == []


def test_interrupted_text_write_leaves_nothing(plans, tmp_path, monkeypatch):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(ET, "indent", interrupted)
    with pytest.raises(KeyboardInterrupt):
        export.write_plans(plans, tmp_path / "p.kml")
    assert list(tmp_path.iterdir()) == []


def test_unknown_extension_names_the_supported_ones(plans, tmp_path):
    with pytest.raises(OutputError, match=r"\.geojson, \.kml, \.shp, \.gpkg"):
        export.write_plans(plans, tmp_path / "p.csv")
    with pytest.raises(OutputError, match="unknown output format"):
        export.write_plans(plans, tmp_path / "p.gpkg", tmp_path / "w.txt")
    assert list(tmp_path.iterdir()) == []


def test_single_layer_format_cannot_hold_the_waypoints_too(plans, tmp_path):
    with pytest.raises(OutputError, match="another file"):
        export.write_plans(plans, tmp_path / "p.shp", tmp_path / "p.shp")


def test_missing_output_folder(plans, tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        export.write_plans(plans, tmp_path / "nope" / "p.geojson")


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores folder permissions")
def test_unwritable_output_folder(plans, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(OutputError, match="not writable"):
            export.write_plans(plans, folder / "p.gpkg")
    finally:
        folder.chmod(0o700)


def test_read_paths_reprojects(plans, tmp_path):
    src = tmp_path / "p.gpkg"
    export.write_plans(plans, src)
    utm = gpd.read_file(src, layer="path").to_crs("EPSG:32632")
    utm.to_file(tmp_path / "utm.gpkg", layer="path")
    got = export.read_paths(tmp_path / "utm.gpkg")
    assert len(got) == 2
    np.testing.assert_allclose(got[1][0], plans[1].path_lonlat, rtol=0, atol=1e-7)


def test_read_paths_errors(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.gpkg", tmp_path / "w.geojson")
    with pytest.raises(InputError, match="no path in"):
        export.read_paths(tmp_path / "w.geojson")
    with pytest.raises(InputError, match="not found"):
        export.read_paths(tmp_path / "missing.gpkg")
    (tmp_path / "junk.gpkg").write_text("not a geopackage")
    with pytest.raises(InputError, match="cannot read"):
        export.read_paths(tmp_path / "junk.gpkg")
    assert export.read_waypoints(tmp_path / "w.geojson").keys() == {"f1", "f2"}


def test_short_path_is_left_out_but_waypoints_kept(tmp_path):
    p = serpentine_plan()
    empty = FieldPlan(**{**p.__dict__, "field_id": "f0", "path_lonlat": np.zeros((0, 2))})
    export.write_plans([empty, p], tmp_path / "p.gpkg")
    assert [a["field_id"] for _, a in export.read_paths(tmp_path / "p.gpkg")] == ["f1"]
    assert export.read_waypoints(tmp_path / "p.gpkg").keys() == {"f0", "f1"}


def test_no_temporaries_after_success(plans, tmp_path):
    _write_all(plans, tmp_path)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_non_finite_values_are_written_as_missing(tmp_path):
    p = serpentine_plan()
    conf = p.wp_conf.copy()
    conf[0] = np.nan
    odd = FieldPlan(**{**p.__dict__, "wp_conf": conf, "length_m": float("nan")})
    for ext in FORMATS:
        w = None if ext in export.MULTI_LAYER else tmp_path / f"w{ext}"
        export.write_plans([odd], tmp_path / f"p{ext}", w)
        assert export.read_paths(tmp_path / f"p{ext}")[0][1]["length_m"] is None, ext
    doc = json.loads((tmp_path / "w.geojson").read_text())
    assert doc["features"][0]["properties"]["confidence"] is None
