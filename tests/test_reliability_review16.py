"""What session 16's QA review of the missions and exports found (each test names the fault)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hostile import deepway, one_line

from deepway_gis.export.mission import EXPORT_REMEDY, headings, write_missions
from deepway_gis.types import FieldLine


def test_export_refuses_a_shapefile_path_planned_with_reverse(tmp_path):
    """A Shapefile cuts ``reverse_legs`` to ``reverse_le``: export did not see it and wrote the
    reverse legs of the turns as forward driving."""
    import geopandas as gpd
    from shapely.geometry import LineString

    from deepway_gis.export.vector import SHP_NAMES

    assert len(SHP_NAMES["reverse_legs"]) <= 10
    path = tmp_path / "p.shp"
    gpd.GeoDataFrame({"field_id": ["f"], SHP_NAMES["reverse_legs"]: [2]},
                     geometry=[LineString([(9.0, 45.0), (9.0001, 45.0), (9.0001, 45.0001)])],
                     crs="EPSG:4326").to_file(path)
    one_line(deepway("export", path, "--mavlink", tmp_path / "m.waypoints"), 2, "legs in reverse")
    assert not (tmp_path / "m.waypoints").exists()


def test_a_copter_mission_is_split(tmp_path):
    """The split counted its leading items at altitude 0, which a copter mission refuses."""
    n = 60
    lonlat = np.column_stack([9.0 + 1e-4 * (np.arange(n) // 2), 45.0 + 5e-4 * ((np.arange(n) + 1) // 2 % 2)])
    out = write_missions(lonlat, np.arange(n), mavlink=tmp_path / "m.waypoints", altitude=4.0, vehicle="copter",
                         max_items=20, split=True, simplify_m=0.0)
    assert len(out.parts) > 1
    for f in out.files:
        lines = f.read_text().splitlines()[1:]
        assert len(lines) <= 20
        assert lines[1].split("\t")[3] == "22"  # each part takes off first


def test_a_repeated_vertex_keeps_its_legs_heading():
    """arctan2(0, 0) = 0 faced a Nav2 waypoint east in the middle of a northbound lane."""
    lonlat = np.array([[9.0, 45.0], [9.0, 45.0001], [9.0, 45.0001], [9.0, 45.0002], [9.0001, 45.0002]])
    yaw = np.degrees(headings(lonlat))
    assert yaw == pytest.approx([90, 90, 90, 0, 0], abs=0.01)
    start = np.degrees(headings(np.array([[9.0, 45.0], [9.0, 45.0], [9.0001, 45.0]])))
    assert start == pytest.approx([0, 0, 0], abs=0.01)  # a repeat at the start takes the first leg's


def test_export_over_the_item_limit_advises_its_own_options(tmp_path):
    """export's refusal told the user to use --tolerance, --max-items and --split, which
    export does not have."""
    n = 65_600
    coords = np.column_stack([np.linspace(9.0, 9.01, n), 45.0 + 1e-5 * (np.arange(n) % 2)]).tolist()
    path = tmp_path / "big.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "LineString", "coordinates": coords}}]}))
    res = deepway("export", path, "--mavlink", tmp_path / "m.waypoints")
    one_line(res, 2, "more than 65535", "--simplify")
    assert "--max-items" not in res.stderr.split("deepway plan")[0] and "--tolerance" not in res.stderr
    with pytest.raises(Exception, match="raise the tolerance|--split"):
        write_missions(np.array(coords[:30]), None, mavlink=tmp_path / "x.waypoints", max_items=10, simplify_m=0.0)
    assert "--simplify" in EXPORT_REMEDY


def test_guidance_lanes_are_named_by_their_lane_id():
    """Guidance named lanes by route order: "lane 5" was not the plan's (closed) lane 5."""
    from deepway_gis.export.guidance import field_guidance

    line = np.array([[9.0, 45.0], [9.0, 45.001]])
    lanes = [FieldLine(line + [1e-4 * k, 0], {"lane_id": lid, "order": k, "width_m": 2.5})
             for k, lid in enumerate([3, 6, 7])]
    g = field_guidance("f", [], lanes)
    assert [ln.name for ln in g.lanes] == ["lane 3 (1 of 3)", "lane 6 (2 of 3)", "lane 7 (3 of 3)"]


def test_reverse_with_a_copter_mission_is_warned_about(tmp_path):
    """DO_SET_REVERSE is a Rover command: a copter's mission held it without a word."""
    res = deepway("plan", tmp_path / "none.tif", "-o", tmp_path / "p.gpkg", "--mavlink", tmp_path / "m.waypoints",
                  "--vehicle", "copter", "--altitude", "3", "--reverse")
    assert res.exit_code == 2
    assert "DO_SET_REVERSE" in res.stderr and "copter" in res.stderr


def test_info_bearing_is_not_mirrored_in_a_projected_crs():
    """The nominal scale's y step was read northward: the sample's rows, which run from
    north-north-west to south-south-east (169.6 deg on the grid), were given 10.4 deg."""
    sample = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"
    got = json.loads(deepway("info", sample, "--json").stdout)[0]
    # north-up: a px direction at angle t (clockwise from +x, y down) bears 90 + t on the grid;
    # UTM 32N's grid north is 0.67 deg east of true north at 8.05 E, 44.7 N
    assert (got["row_bearing_deg"] - (90 + got["row_angle_deg"]) + 0.67) % 180 == pytest.approx(0, abs=0.1)


def test_a_field_across_the_antimeridian(tmp_path):
    """An EPSG:4326 raster past 180 deg (a Pacific-centred warp) wrote longitudes over 180
    into the GeoJSON and the missions (autopilots refuse them), and guidance lines from a field
    across 180 deg put AgOpenGPS's origin 17,700 km away, with exit 0."""
    import rasterio
    from hostile import small_field
    from rasterio.transform import from_origin

    src = small_field(tmp_path)
    with rasterio.open(src) as ds:
        a, profile = ds.read(1), ds.profile
    w = a.shape[1]
    profile.update(crs="EPSG:4326", transform=from_origin(180.0 - 0.5 * w * 2.35e-6, -16.8, 2.35e-6, 2.26e-6))
    field = tmp_path / "pacific.tif"
    with rasterio.open(field, "w", **profile) as ds:
        ds.write(a, 1)
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--mavlink", tmp_path / "m.waypoints", "--rows",
                  tmp_path / "rows.geojson", "-q")
    assert res.exit_code in (0, 1), res.output
    assert "crosses the antimeridian" in res.stderr
    lons = [float(line.split("\t")[9]) for line in (tmp_path / "m.waypoints").read_text().splitlines()[1:]]
    assert -180 <= min(lons) and max(lons) < 180 and max(lons) - min(lons) > 359  # both sides, wrapped
    rows = json.loads((tmp_path / "rows.geojson").read_text())
    assert all(-180 <= x < 180 for f in rows["features"] for x, _ in f["geometry"]["coordinates"])
    one_line(deepway("export", tmp_path / "p.gpkg", "--agopengps", tmp_path / "aog"), 2, "antimeridian")
    assert not (tmp_path / "aog").exists()


def test_a_sheared_raster_is_warned_about(tmp_path):
    """A sheared geotransform's px are parallelograms on the ground: the plan kept 0.25 m for
    a 0.30 m clearance without a word."""
    import math

    import rasterio
    from affine import Affine
    from hostile import small_field

    src = small_field(tmp_path)
    with rasterio.open(src) as ds:
        a, profile = ds.read(1), ds.profile
    t = profile["transform"]
    profile["transform"] = Affine(t.a, t.a * math.tan(math.radians(20)), t.c, 0.0, t.e, t.f)
    field = tmp_path / "sheared.tif"
    with rasterio.open(field, "w", **profile) as ds:
        ds.write(a, 1)
    res = deepway("plan", field, "-o", tmp_path / "p.geojson", "-q")
    assert "pixel axes are 70.0 deg apart on the ground" in res.stderr and "% short" in res.stderr
    assert "pixel axes" not in deepway("plan", src, "-o", tmp_path / "q.geojson", "-q").stderr


@pytest.mark.parametrize("invert", [False, True])
def test_a_nodata_equal_to_a_mask_value_is_named(tmp_path, invert):
    """0 / 1 with nodata 0 (gdal_translate -a_nodata 0): "use --invert" and "try without
    --invert" sent the user back and forth without naming the nodata."""
    import rasterio
    from hostile import small_field

    src = small_field(tmp_path)
    with rasterio.open(src) as ds:
        a, profile = ds.read(1), ds.profile
    profile["nodata"] = 0
    field = tmp_path / "nodata0.tif"
    with rasterio.open(field, "w", **profile) as ds:
        ds.write(a, 1)
    res = deepway("plan", field, "-o", tmp_path / "p.geojson", *(["--invert"] if invert else []))
    one_line(res, 2, "declares nodata 0", "gdal_edit.py -unsetnodata")


def test_a_raster_georeferenced_by_control_points_is_told_to_be_warped(tmp_path):
    """It was told it "has no georeference", with gdal_edit.py -a_ullr, which drops the GCPs."""
    import warnings

    import rasterio
    from hostile import small_field
    from rasterio.control import GroundControlPoint
    from rasterio.crs import CRS

    src = small_field(tmp_path)
    with rasterio.open(src) as ds:
        a, profile = ds.read(1), ds.profile
    profile.pop("transform")
    profile.pop("crs")
    field = tmp_path / "gcps.tif"
    h, w = a.shape
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(field, "w", **profile) as ds:
            ds.write(a, 1)
            ds.gcps = ([GroundControlPoint(0, 0, 500000, 5000000), GroundControlPoint(0, w, 500060, 5000000),
                        GroundControlPoint(h, 0, 500000, 4999950)], CRS.from_epsg(32632))
    one_line(deepway("plan", field, "-o", tmp_path / "p.geojson"), 2, "3 ground control points", "gdalwarp")


def test_positions_in_a_crs_without_an_epsg_code_are_short_and_precise(tmp_path):
    """A CRS without an EPSG code was named by its whole WKT in each position (a 3,900
    character line), and positions in km were given to 100 m."""
    import rasterio
    from hostile import small_field

    from deepway_gis.field.raster import crs_decimals, crs_label, open_field

    src = small_field(tmp_path)
    with rasterio.open(src) as ds:
        a, profile = ds.read(1), ds.profile
    t = profile["transform"]
    profile.update(crs="+proj=utm +zone=32 +datum=WGS84 +units=km +no_defs",
                   transform=rasterio.Affine(t.a / 1000, 0, t.c / 1000, 0, t.e / 1000, t.f / 1000))
    field = tmp_path / "km.tif"
    with rasterio.open(field, "w", **profile) as ds:
        ds.write(a, 1)
    info = open_field(field)
    assert len(crs_label(info)) <= 120 and "PROJCS" not in crs_label(info)
    assert crs_decimals(info) == 4 and crs_decimals(open_field(src)) == 1


def test_a_raster_too_coarse_for_its_rows_is_warned_about(tmp_path):
    """The sample at 1 m/px (rows 2.9 px apart) was planned as 185 "lanes" for its 35 without a word."""
    import cv2
    import rasterio

    sample = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"
    with rasterio.open(sample) as ds:
        a, profile = ds.read(1), ds.profile
    small = (cv2.resize(a.astype(np.float32), (176, 176), interpolation=cv2.INTER_AREA) >= 0.5).astype(np.uint8)
    t = profile["transform"]
    profile.update(width=176, height=176, transform=rasterio.Affine(1.0, 0, t.c, 0, -1.0, t.f), blockxsize=16,
                   blockysize=16)
    field = tmp_path / "coarse.tif"
    with rasterio.open(field, "w", **profile) as ds:
        ds.write(small, 1)
    res = deepway("plan", field, "-o", tmp_path / "p.geojson", "-q")
    assert "px apart in the raster" in res.stderr and "too coarse" in res.stderr, res.stderr
    assert "too coarse" not in deepway("plan", sample, "-o", tmp_path / "q.geojson", "-q").stderr


def _dataset(folder: Path, names=("img0", "img1")) -> Path:
    """A two-image dataset in the public format (rows dark)."""
    import cv2

    folder.mkdir()
    lines = ["N_img,x_wp,y_wp,class"]
    for name in names:
        img = np.full((64, 64), 255, np.uint8)
        img[10:54:8, 8:56] = 0
        cv2.imwrite(str(folder / f"{name}.png"), img)
        lines += [f"{name},6,14,0", f"{name},58,14,1"]
    (folder / "waypoints.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_evaluate_json_never_names_the_annotation_or_the_model(tmp_path):
    """Outside the dataset, --annotation and --model were replaced by the results with --overwrite."""
    data = _dataset(tmp_path / "d")
    ann = tmp_path / "ann.csv"
    ann.write_text((data / "waypoints.csv").read_text())
    one_line(deepway("evaluate", data, "--annotation", ann, "--json", ann, "--overwrite", "--no-plan", "-q"), 2,
             "is the --annotation file")
    model = tmp_path / "m.onnx"
    model.write_bytes(b"x")
    one_line(deepway("evaluate", data, "--model", model, "--json", model, "--overwrite", "--no-plan", "-q"), 2,
             "is the --model file")
    one_line(deepway("evaluate", data, "--json", data / "img9.png", "--no-plan", "-q"), 2, "name a .json file")
    assert model.read_bytes() == b"x" and ann.read_text() == (data / "waypoints.csv").read_text()


@pytest.mark.parametrize("row, fragment", [("img0,nan,14,0", "must be finite"), ("img0,inf,14,0", "must be finite"),
                                           ("img0,6,14,7", "class must be 0 or 1")])
def test_annotation_values_are_checked(tmp_path, row, fragment):
    data = _dataset(tmp_path / "d")
    lines = (data / "waypoints.csv").read_text().splitlines()
    lines[2] = row
    (data / "waypoints.csv").write_text("\n".join(lines) + "\n")
    one_line(deepway("evaluate", data, "--no-plan", "-q"), 2, "line 3", fragment)


def test_an_annotation_naming_none_of_the_images_is_refused(tmp_path):
    """It scored AP 0 with CS 1.0 and exit 0."""
    data = _dataset(tmp_path / "d")
    (data / "waypoints.csv").write_text((data / "waypoints.csv").read_text().replace("\nimg", "\nIMG"))
    one_line(deepway("evaluate", data, "--no-plan", "-q"), 2, "names none of the images")


def test_a_model_file_replaced_is_loaded_again(tmp_path):
    """The session cache was keyed by the path string: a file replaced by another model (or a
    relative path from another folder) was served the first model's session."""
    import os
    import shutil

    from deepway_gis.detect.onnx import default_model_path, get_detector

    model = tmp_path / "m.onnx"
    shutil.copy(default_model_path(), model)
    first = get_detector(model)
    assert get_detector(model) is first
    os.utime(model, ns=(1, 1))  # the same path, another file as far as anyone can tell
    assert get_detector(model) is not first


def test_a_config_with_an_unknown_planner_or_ordering_is_refused():
    """A library caller's planner="bogus" ran the grid planner, ordering="bogus" the clusters."""
    from deepway_gis.config import DEFAULT
    from deepway_gis.errors import InputError

    with pytest.raises(InputError, match="planner must be one of grid, vehicle"):
        DEFAULT.with_(planner="bogus")
    with pytest.raises(InputError, match="ordering must be one of corridors, clusters"):
        DEFAULT.with_(ordering="bogus")
    assert DEFAULT.with_(planner="vehicle", ordering="clusters").planner == "vehicle"


def test_plan_rasters_takes_str_paths(tmp_path):
    """A library caller's PlanRequest(fields=("a.tif",), out="o/c.gpkg") failed with
    "'str' object has no attribute 'exists'"."""
    from hostile import small_field

    from deepway_gis.batch import PlanRequest
    from deepway_gis.pipeline import Outputs

    req = PlanRequest(fields=(str(small_field(tmp_path)),), out=str(tmp_path / "c.gpkg"),
                      names=Outputs(mavlink=str(tmp_path / "m.waypoints")), report=str(tmp_path / "r.json"))
    assert isinstance(req.fields[0], Path) and isinstance(req.out, Path) and isinstance(req.report, Path)
    assert isinstance(req.names.mavlink, Path) and req.names.qgc is None


def test_a_rover_plan_file_cruises_at_a_rovers_speed():
    """QGroundControl's own 15 m/s cruise speed showed a 4 km vineyard done in 4.5 minutes."""
    from deepway_gis.export.mission import qgc_plan

    lonlat = np.array([[9.0, 45.0], [9.0001, 45.0]])
    assert qgc_plan(lonlat)["mission"]["cruiseSpeed"] == 2.0
    assert qgc_plan(lonlat, speed=1.2)["mission"]["cruiseSpeed"] == 1.2
