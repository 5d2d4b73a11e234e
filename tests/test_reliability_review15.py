"""Findings of session 15's QA review, each the command line a user typed: outputs naming the
file a GDAL virtual name or a VRT reads, ``evaluate --json`` naming a file of the dataset, an
export stopped half way, a small field in a large raster (``info`` and ``plan``), a mask with
no lanes, unreadable vehicle files and out-of-range generator and evaluation options, and the
advice of the inverted-mask warning."""

from __future__ import annotations

import gzip
import zipfile
from pathlib import Path

import numpy as np
import pytest
import rasterio
from hostile import deepway, files, one_line, report, small_field
from rasterio.transform import from_origin
from rasterio.windows import Window

from deepway_gis.detect.onnx import default_model_path

SAMPLE = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"
needs_model = pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")


def _vrt(path: Path, source: Path) -> Path:
    with rasterio.open(source) as src:
        w, h = src.width, src.height
    path.write_text(f"""<VRTDataset rasterXSize="{w}" rasterYSize="{h}">
  <VRTRasterBand dataType="Byte" band="1"><SimpleSource>
    <SourceFilename relativeToVRT="1">{source.name}</SourceFilename><SourceBand>1</SourceBand>
  </SimpleSource></VRTRasterBand>
</VRTDataset>
""")
    return path


@pytest.mark.parametrize("kind", ["zip", "gzip", "vrt"])
def test_no_output_names_the_file_a_virtual_input_reads(tmp_path, monkeypatch, kind):
    """--report f.zip --overwrite replaced the archive /vsizip/f.zip/s.tif was read from."""
    field = small_field(tmp_path, "s.tif")
    monkeypatch.chdir(tmp_path)
    if kind == "zip":
        with zipfile.ZipFile("f.zip", "w") as z:
            z.write("s.tif")
        source, held = "/vsizip/f.zip/s.tif", "f.zip"
    elif kind == "gzip":
        Path("s.tif.gz").write_bytes(gzip.compress(field.read_bytes()))
        source, held = "/vsigzip/s.tif.gz", "s.tif.gz"
    else:
        source, held = str(_vrt(tmp_path / "s.vrt", field)), "s.tif"
    before = Path(held).read_bytes()
    for option in ("--report", "--preview", "-o"):
        args = ["-o", "p.geojson"] if option != "-o" else []
        res = deepway("plan", source, *args, option, held, "--overwrite")
        one_line(res, 2, f"{option} {held} is the input")
        assert Path(held).read_bytes() == before


def test_evaluate_json_never_names_a_file_of_the_dataset(tmp_path):
    ds = tmp_path / "syn"
    assert deepway("synth", ds, "--n", "1", "--size", "128", "-q").exit_code == 0
    csv = (ds / "waypoints.csv").read_bytes()
    for name in ("waypoints.csv", "img0.png"):
        res = deepway("evaluate", ds, "--json", ds / name, "--overwrite", "--no-plan", "-q")
        one_line(res, 2, "is a file of the dataset")
    assert (ds / "waypoints.csv").read_bytes() == csv


@pytest.mark.parametrize("args, option", [
    (["--scale", "network", "--target-spacing", "-5"], "--target-spacing"),
    (["--scale", "network", "--target-spacing", "nan"], "--target-spacing"),
    (["--scale", "network", "--target-spacing", "0"], "--target-spacing"),
    (["--max-gap-spacings", "-1"], "--max-gap-spacings"),
])
def test_evaluate_options_in_range(tmp_path, args, option):
    ds = tmp_path / "syn"
    assert deepway("synth", ds, "--n", "1", "--size", "128", "-q").exit_code == 0
    one_line(deepway("evaluate", ds, *args, "-q"), 2, option)


@needs_model
def test_an_export_of_a_plan_stopped_half_way_leaves_none_of_its_files(tmp_path, monkeypatch):
    """The guidance files were written as each was done: a Ctrl-C (or a full disk) while the
    missions were written left them, with "no partial outputs were left"; and an output
    folder the run created is removed again."""
    import deepway_gis.export.mission as mission

    plan = tmp_path / "p.gpkg"
    assert deepway("plan", SAMPLE, "-o", plan, "-q").exit_code == 1
    out = tmp_path / "out"
    out.mkdir()

    def stop(*_args, **_kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(mission, "export_missions", stop)
    res = deepway("export", plan, "--mavlink", out / "m.waypoints", "--isoxml", out / "iso", "--agopengps",
                  out / "aog", "--guidance", out / "g.shp.zip", "--nav2-rows", out / "f.gml")
    one_line(res, 130, "interrupted", "no partial outputs")
    assert files(out) == []


def _sparse(path: Path, side: int, at: list[tuple[int, int]]) -> Path:
    """The sample field pasted at ``at`` (col, row) into an empty ``side`` px raster."""
    with rasterio.open(SAMPLE) as src:
        a = src.read(1)
    profile = {"driver": "GTiff", "width": side, "height": side, "count": 1, "dtype": "uint8", "crs": "EPSG:32632",
               "tiled": True, "compress": "deflate", "sparse_ok": True,
               "transform": from_origin(400000, 5000000, 0.25, 0.25)}
    with rasterio.open(path, "w", **profile) as dst:
        for c, r in at:
            dst.write(a, 1, window=Window(c, r, a.shape[1], a.shape[0]))
    return path


def test_info_rows_of_small_fields_in_a_large_raster(tmp_path):
    """8,000 px: 33 rows 3.14 m apart for the sample's 36 at 2.87 m (the raster read whole at
    16 M px); two copies: 66 rows, where plan maps 36 + 36."""
    import json

    one = _sparse(tmp_path / "one.tif", 8000, [(4000, 4000)])
    two = _sparse(tmp_path / "two.tif", 8000, [(1000, 1000), (6000, 6000)])
    for raster, rows in ((one, 36), (two, 72)):
        res = deepway("info", raster, "--json")
        assert res.exit_code == 0, res.output
        d = json.loads(res.stdout)[0]
        assert d["rows"] == rows and abs(d["row_spacing_mean_m"] - 2.87) < 0.05, d


@needs_model
def test_a_small_field_in_a_large_raster_is_planned_in_its_window(tmp_path):
    """It was refused: "at the network's scale the field is 69 M px ... 4.0 GB"."""
    raster = _sparse(tmp_path / "one.tif", 8000, [(4000, 4000)])
    res = deepway("plan", raster, "-o", tmp_path / "p.geojson", "--report", tmp_path / "r.json", "-q")
    assert res.exit_code == 1, res.output  # the sample's own 33 of 35 lanes
    field = report(tmp_path / "r.json")["one"]
    assert field["lanes_total"] == 35 and field["lanes_planned"] >= 32


@needs_model
def test_an_inverted_mask_has_no_lanes_and_its_detections_are_ignored(tmp_path):
    with rasterio.open(SAMPLE) as src:
        a, profile = src.read(1), src.profile
    inv = tmp_path / "inv.tif"
    with rasterio.open(inv, "w", **profile) as dst:
        dst.write((a == 0).astype(np.uint8), 1)
    res = deepway("plan", inv, "-o", tmp_path / "p.geojson", "--report", tmp_path / "r.json", "-q")
    assert res.exit_code == 1 and "no lanes found" in res.stderr and "detections ignored" in res.stderr
    assert "try with --invert" in res.stderr  # (the warning, even with -q)
    field = report(tmp_path / "r.json")["inv"]
    assert field["lanes_total"] == 0 and field["ignored"] and not any("pair with" in n for n in field["left_out"])


def test_a_vehicle_file_that_is_not_text(tmp_path):
    robot = tmp_path / "r.toml"
    robot.write_bytes(b"\xff\xfe")
    one_line(deepway("plan", small_field(tmp_path), "-o", tmp_path / "p.geojson", "--robot", robot), 2,
             "not a TOML vehicle file (not UTF-8 text)")


@pytest.mark.parametrize("args, fragment", [
    (["--seed", "-1"], "--seed must be 0 or more"),
    (["--n", "0"], "--n must be at least 1"),
    (["--size", "100000"], "--size must be 64 to 8192 px"),
    (["--size", "10"], "--size must be 64 to 8192 px"),
])
def test_synth_options_in_range(tmp_path, args, fragment):
    one_line(deepway("synth", tmp_path / "syn", *args, "-q"), 2, fragment)
    assert not (tmp_path / "syn").exists()


def test_inverted_mask_advice_follows_how_the_values_are_read():
    res = deepway("info", SAMPLE, "--rows-value", "0")
    assert "try another --rows-value" in res.stderr and "--invert" not in res.stderr
    one_line(deepway("info", SAMPLE, "--threshold", "5"), 2, "every valid pixel is below 5")


def test_synth_gsd_is_the_ground_resolution_in_web_mercator(tmp_path):
    """--crs EPSG:3857 --gsd 0.25 wrote px of 0.25 Mercator units, 0.178 m on the ground at 44.7 deg."""
    import json

    ds = tmp_path / "syn"
    assert deepway("synth", ds, "--n", "1", "--size", "128", "--geotiff", "--crs", "EPSG:3857", "-q").exit_code == 0
    d = json.loads(deepway("info", ds / "img0.tif", "--json").stdout)[0]
    assert abs(d["gsd_x_m"] - 0.25) < 0.0025 and abs(d["gsd_y_m"] - 0.25) < 0.0025, d


def test_a_model_folder_is_said(tmp_path):
    field = small_field(tmp_path)
    one_line(deepway("plan", field, "-o", tmp_path / "p.geojson", "--model", tmp_path), 2, "is a folder")


@needs_model
def test_an_unused_dask_address_is_said(tmp_path):
    res = deepway("plan", SAMPLE, "-o", tmp_path / "p.geojson", "--dask", "tcp://nowhere:1", "-q")
    assert res.exit_code == 1 and "--dask tcp://nowhere:1 is not used" in res.stderr


@pytest.mark.parametrize("args, fragment", [
    (["plan", str(SAMPLE)], "Missing option '--out' / '-o' (deepway plan -h for help)"),
    (["plan", str(SAMPLE), "-o", "x.geojson", "--robot-width", "abc"], "Invalid value for '--robot-width'"),
    (["plann"], "No such command 'plann'"),
])
def test_usage_errors_are_one_line(tmp_path, args, fragment):
    """The console script: Typer drew usage errors as a boxed panel of five lines."""
    from hostile import cli

    res = cli(*args, cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith("deepway: error: ") and fragment in res.stderr, res.stderr


def test_info_gives_the_rows_bearing_on_the_ground(tmp_path):
    """A raster rotated by 30 deg in its geotransform had the same row angle as the original
    (in its px frame): the bearing from north turns with the ground."""
    import json

    from affine import Affine

    with rasterio.open(SAMPLE) as src:
        a, profile = src.read(1), src.profile
    profile["transform"] = profile["transform"] * Affine.rotation(30)
    rot = tmp_path / "rot.tif"
    with rasterio.open(rot, "w", **profile) as dst:
        dst.write(a, 1)
    plain, turned = (json.loads(deepway("info", p, "--json").stdout)[0] for p in (SAMPLE, rot))
    assert plain["row_angle_deg"] == pytest.approx(turned["row_angle_deg"], abs=0.5)
    # (the affine's rotation turns the px frame's +x 30 deg clockwise on the ground: the rows'
    # bearing grows by 30; this test read 30 deg less while both bearings were mirrored)
    assert (turned["row_bearing_deg"] - plain["row_bearing_deg"]) % 180 == pytest.approx(30, abs=0.5)


def test_an_interrupted_batch_removes_the_folder_it_made(tmp_path, monkeypatch):
    import deepway_gis.batch as batch

    a, b = small_field(tmp_path, "a.tif"), small_field(tmp_path, "b.tif")

    def stop(*_args, **_kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(batch, "run_batch", stop)
    res = deepway("plan", a, b, "-o", tmp_path / "out", "-q")
    one_line(res, 130, "interrupted")
    assert not (tmp_path / "out").exists()


def _ns_rows(path: Path) -> Path:
    """14 north-south rows 0.5 m wide, 2 m apart, 50 m long, at 0.1 m/px in UTM 32N."""
    a = np.zeros((600, 320), np.uint8)
    for i in range(14):
        a[50:550, 20 + 20 * i:25 + 20 * i] = 1
    with rasterio.open(path, "w", driver="GTiff", height=600, width=320, count=1, dtype="uint8", crs="EPSG:32632",
                       transform=from_origin(500000, 5000000, 0.1, 0.1)) as dst:
        dst.write(a, 1)
    return path


@needs_model
@pytest.mark.parametrize("planner", ["grid", "vehicle"])
def test_parcels_that_split_a_block_never_drive_over_each_others_rows(tmp_path, planner):
    """Two parcels, the north and the south half of one block: each field's headland turns
    crossed the other's rows for about 4 m (the rows outside a parcel were read as free
    ground), both "ok"."""
    import geopandas as gpd
    from kinematic import row_edge_distance
    from shapely.geometry import box

    from deepway_gis import georef
    from deepway_gis.field.raster import open_field, read_mask

    raster = _ns_rows(tmp_path / "block.tif")
    parcels = tmp_path / "p.gpkg"
    gpd.GeoDataFrame({"name": ["north", "south"]}, geometry=[box(500000.5, 4999970, 500031.5, 4999998),
                     box(500000.5, 4999942, 500031.5, 4999970)], crs="EPSG:32632").to_file(parcels)
    out = tmp_path / "plan.gpkg"
    res = deepway("plan", raster, "--fields", parcels, "-o", out, "--planner", planner, "-q")
    assert res.exit_code in (0, 1), res.output
    info = open_field(raster)
    occ, _ = read_mask(info)
    paths = gpd.read_file(out, layer="path")
    assert len(paths) == 2
    for geom in paths.geometry:
        xy = georef.lonlat_to_src(np.asarray(geom.coords)[:, :2], info.transform, info.crs)
        legs = np.vstack([np.linspace(a, b, max(2, int(np.hypot(*(b - a)) * 2))) for a, b in zip(xy[:-1], xy[1:])])
        # 0.3 m from every row's pixel edges, the other parcel's rows included (tolerance: a
        # grid vertex on the net px grid and the vehicle planner's mission tolerance)
        assert row_edge_distance(legs, occ).min() >= 0.3 / 0.1 - 0.6


def test_a_parcel_file_with_projected_coordinates_and_no_crs(tmp_path):
    """A GeoJSON without a "crs" member is read as WGS84: latitude 4999942 was an internal error."""
    import json

    field = small_field(tmp_path)
    parcels = tmp_path / "p.geojson"
    ring = [[500000.5, 4999942.0], [500031.5, 4999942.0], [500031.5, 4999998.0], [500000.5, 4999998.0],
            [500000.5, 4999942.0]]
    parcels.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": 1}, "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    one_line(deepway("plan", field, "--fields", parcels, "-o", tmp_path / "p.gpkg"), 2,
             "coordinates out of range for EPSG:4326", "without its CRS")


def test_nav2_yaw_faces_back_along_a_reverse_leg():
    import yaml

    from deepway_gis.export.mission import nav2_yaml_text

    lonlat = np.array([[9.0, 45.0], [9.0001, 45.0], [9.0002, 45.0], [9.0003, 45.0]])  # due east
    reverse = np.array([False, False, True, False])  # the leg 1 -> 2 is driven in reverse
    yaw = [p["yaw"] for p in yaml.safe_load(nav2_yaml_text(lonlat, reverse))["waypoints"]]
    assert yaw[0] == pytest.approx(0, abs=1e-6) and yaw[2] == pytest.approx(0, abs=1e-6)
    assert abs(abs(yaw[1]) - np.pi) < 1e-6  # it faces west while it backs east


@needs_model
def test_export_refuses_a_path_planned_with_reverse(tmp_path):
    plan = tmp_path / "r.gpkg"
    res = deepway("plan", SAMPLE, "-o", plan, "--turning-radius", "2.5", "--reverse", "-q")
    assert res.exit_code == 1, res.output
    import geopandas as gpd

    assert int(gpd.read_file(plan, layer="path")["reverse_legs"][0]) > 0
    one_line(deepway("export", plan, "--mavlink", tmp_path / "m.waypoints"), 2, "legs in reverse",
             "use the missions deepway plan wrote")
    assert not (tmp_path / "m.waypoints").exists()


def test_overlapping_parcels_are_named_in_a_warning(tmp_path):
    import geopandas as gpd
    from shapely.geometry import box

    from deepway_gis.field.raster import open_field
    from deepway_gis.rows.blocks import parcel_parts

    raster = _ns_rows(tmp_path / "block.tif")
    info = open_field(raster)

    def parts(boxes):
        return parcel_parts(info, gpd.GeoDataFrame({"name": ["A", "B"]}, geometry=boxes, crs="EPSG:32632"))

    over = parts([box(500000.5, 4999942, 500020, 4999998), box(500010, 4999942, 500031.5, 4999998)])
    assert any("parcels overlap" in w and "A and B" in w for w in over[0].warnings), over[0].warnings
    touch = parts([box(500000.5, 4999942, 500014, 4999998), box(500014, 4999942, 500031.5, 4999998)])
    assert not touch[0].warnings


def test_mission_option_messages(tmp_path):
    field = small_field(tmp_path)
    out = tmp_path / "p.geojson"
    one_line(deepway("plan", field, "-o", out, "--max-items", "70000"), 2, "--max-items must be", "at most 65535")
    one_line(deepway("plan", field, "-o", out, "--implement", "servo:0:1:2"), 2, "channel 1 or more", "PWM 0-65535")


@needs_model
def test_guidance_from_a_plan_with_no_lane(tmp_path):
    """It said "has no lanes layer: write the plan as .gpkg" of a .gpkg whose layer was empty."""
    a = np.zeros((400, 400), np.uint8)
    for i in range(12):
        a[60 + 20 * i:77 + 20 * i, 40:360] = 1  # lanes 0.3 m wide for a 0.6 m robot
    tif = tmp_path / "tight.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=400, height=400, count=1, dtype="uint8", crs="EPSG:32632",
                       transform=from_origin(500000, 5000000, 0.1, 0.1)) as dst:
        dst.write(a, 1)
    plan = tmp_path / "t.gpkg"
    assert deepway("plan", tif, "-o", plan, "-q").exit_code == 1
    one_line(deepway("export", plan, "--isoxml", tmp_path / "iso"), 2, "no lane was planned")


def test_format_with_one_output_file_is_a_warning(tmp_path):
    """--format kml with -o p.geojson was ignored without a word."""
    field = small_field(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "p.geojson", "--format", "kml", "-q")
    assert "--format kml is not used" in res.stderr
