"""`deepway plan` with a vehicle (issue 17): the sample field planned for a 1 m wide car of
1.5 m turning radius, driven by the kinematic car; bad vehicle options are one line, exit 2."""

from __future__ import annotations

from rowfields import SAMPLE_PLANNED

from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
from kinematic import drive, row_edge_distance
from typer.testing import CliRunner

from deepway_gis import georef
from deepway_gis.cli.app import app
from deepway_gis.detect.onnx import default_model_path
from deepway_gis.field.raster import open_field, read_mask

SAMPLE = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"


def _plan(*args):
    return CliRunner().invoke(app, ["plan", str(SAMPLE), *map(str, args)])


def _wpl(path: Path):
    rows = [line.split("\t") for line in path.read_text().splitlines()[2:]]  # after the header, home
    nav = np.array([[float(r[9]), float(r[8])] for r in rows if r[3] == "16"])  # lon, lat
    return rows, nav


@pytest.mark.slow
@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")
def test_sample_field_for_a_car(tmp_path):
    r = _plan("-o", tmp_path / "p.gpkg", "--mavlink", tmp_path / "m.waypoints", "--robot-width", "1.0",
              "--turning-radius", "1.5", "--implement", "relay:0")  # fmt: skip
    # some lanes leave less than 0.5 m between the car's centre line and a row's pixel edge
    # of the source raster (measured at 0.25 m/px: lanes 2, 7, 16, 19, 23 and 28 are under
    # 1 m wide over a fifth of their length or more; 12, 14, 21, 25 and 27 are cut off near
    # a row's tip: their drivable sub-cells at the clearance do not connect the two ends):
    # they are left out and reported (exit 1), never driven closer
    assert r.exit_code == 1, r.output
    assert "no centre line keeps the clearance" in r.output
    left = _left_out(tmp_path / "p.gpkg")  # the lanes left out, with their reasons
    rows, nav = _wpl(tmp_path / "m.waypoints")
    relays = [r for r in rows if r[3] == "181"]
    lanes = len(relays) // 2
    # 14 before the clearance was measured on the source raster, 22 on sub-cells of 0.05 m, 24 of
    # 0.03 m; 21 since a line along another lane, or outside the field, is not the lane's (lane 0's
    # ran beyond the outer row, lane 5's and another's along their neighbours)
    assert lanes >= 21 and len(relays) == 2 * lanes
    assert len(left) == 35 - lanes and all(left.values())
    assert len(rows) + 1 <= 300  # mission items, home included (issue 17's acceptance)
    # waypoints per lane, turns included (a straight lane has 2; 9.0 measured with the items on the
    # turns' arcs, 10.0 since they lie on the arcs' tangent polygon with the turns' straights and
    # arcs kept apart, where arcs of R fit the corners)
    assert len(nav) <= 11 * lanes
    # arcs of R tangent to each two legs fit the corners (on the arcs' own points none did, by
    # about 3 %); 4 of 238 measured do not, at kinks of the planned path itself
    from deepway_gis.export.mission import to_en
    from deepway_gis.vehicle.simplify import leg_fit

    fit = leg_fit(to_en(nav), 1.5)
    assert np.mean(fit > 1.01) < 0.05, np.sort(fit)[-10:]
    info = open_field(SAMPLE)
    occ, _ = read_mask(info)
    xy = georef.lonlat_to_src(nav, info.transform, info.crs)  # src px: 0.25 m
    car = drive(xy, 1.5 / 0.25)
    assert car.max_tracking_error < 0.5 / 0.25
    assert row_edge_distance(car.xy, occ).min() >= 0.5 / 0.25 - car.max_tracking_error


@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")
def test_clearance_too_large_leaves_every_lane_out(tmp_path):
    r = _plan("-o", tmp_path / "p.gpkg", "--clearance", "2.0", "--report", tmp_path / "r.json")
    assert r.exit_code == 1, r.output
    assert "0 of 35 lanes" in r.output and "keeps the clearance" in r.output
    # every lane in the left_out layer, from one end to the other, with its reason, and in the report
    left = _left_out(tmp_path / "p.gpkg")
    assert len(left) == 35
    # each reason says how wide the lane is against the 4 m the clearance needs (lanes of 2.9 m
    # spacing, 0.75-2.25 m wide)
    for why in left.values():
        head, _, width = why.partition(": about ")
        assert head == "no centre line keeps the clearance", why
        assert 0.5 < float(width.split(" m wide")[0]) < 2.5 and "than the 4.00 m the vehicle needs" in why
    import json

    report = json.loads((tmp_path / "r.json").read_text())["fields"][0]["left_out"]
    # (the report's notes place each lane: "lane 3 at (E, N EPSG:32632; lon, lat): ...")
    import re

    assert all(re.match(r"lane \d+ at \([0-9.]+, [0-9.]+ EPSG:32632; lon [0-9.]+, lat [0-9.]+\): ", r) for r in report)
    unplaced = [re.sub(r"^lane (\d+) at \([^)]*\): ", r"lane \1: ", r) for r in report]
    assert sorted(unplaced) == sorted(f"lane {lane}: {why}" for lane, why in left.items())


def _left_out(path: Path) -> dict[int, str]:
    """lane_id -> reason of the ``left_out`` layer (a LineString per lane)."""
    import pyogrio

    df = pyogrio.read_dataframe(path, layer="left_out")
    assert (df.geometry.geom_type == "LineString").all() and all(len(g.coords) >= 2 for g in df.geometry)
    return dict(zip(df["lane_id"].astype(int), df["reason"]))


@pytest.mark.parametrize("args, match", [
    (["--robot-width", "0"], "--robot-width must be above 0"),
    (["--turning-radius", "-1"], "--turning-radius must be 0 m or more"),
    (["--implement", "pump"], "--implement must be"),
    (["--tolerance", "0"], "--tolerance must be above 0"),
    (["--max-items", "0"], "--max-items must be at least 1"),
    (["--headland", "-1"], "--headland must be at least 0"),
    (["--headland", "nan"], "--headland must be"),
])
def test_bad_vehicle_options(tmp_path, args, match):
    r = _plan("-o", tmp_path / "p.gpkg", *args)
    assert r.exit_code == 2 and match in r.output and "Traceback" not in r.output


def test_robot_file(tmp_path):
    bad = tmp_path / "robot.toml"
    bad.write_text("width_m = 1.0\nwheels = 4\n")
    r = _plan("-o", tmp_path / "p.gpkg", "--robot", bad)
    assert r.exit_code == 2 and "unknown key 'wheels'" in r.output


@pytest.mark.slow
@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")
def test_split_missions(tmp_path):
    """Over --max-items: refused (one line, exit 2, nothing written), or with --split one
    mission per part, named m_1, m_2, ..., each in the limit and each a mission pymavlink reads."""
    mavwp = pytest.importorskip("pymavlink.mavwp")
    out = ["-o", tmp_path / "p.gpkg", "--mavlink", tmp_path / "m.waypoints", "--qgc", tmp_path / "m.plan",
           "--max-items", "100", "--implement", "relay:0", "--planner", "grid"]
    r = _plan(*out)
    assert r.exit_code == 2 and "more than --max-items 100" in r.output and "--split" in r.output
    assert "Traceback" not in r.output and not list(tmp_path.iterdir())
    r = _plan(*out, "--split")
    assert r.exit_code == 1 and f"{SAMPLE_PLANNED} of 35 lanes" in r.output, r.output  # the narrow lanes closed at 0.3 m
    parts = sorted(tmp_path.glob("m_*.waypoints"), key=lambda p: int(p.stem[2:]))
    assert len(parts) >= 2 and len(list(tmp_path.glob("m_*.plan"))) == len(parts)
    assert not (tmp_path / "m.waypoints").exists() and not (tmp_path / "m.plan").exists()
    on = 0
    for part in parts:
        loader = mavwp.MAVWPLoader()
        assert 2 <= loader.load(str(part)) <= 100
        relays = [int(loader.wp(i).param2) for i in range(loader.count()) if loader.wp(i).command == 181]
        on += relays.count(1)
    assert on == SAMPLE_PLANNED  # every lane planned switched on once, in one of the parts


@pytest.mark.slow
@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")
def test_headland_off_the_raster(tmp_path):
    """Rows that run to 0.5 m of the raster's sides: a car of 1 m radius turns only with
    --headland, on ground off the raster; the mission is within the band."""
    from rasterio.transform import from_origin
    from test_field import UTM, write_tif

    from deepway_gis.export.vector import read_paths

    m = np.zeros((160, 400), np.uint8)
    for y in range(12, 148, 10):  # 2.5 m apart, 0.5 m wide
        m[y : y + 2, 2:398] = 1
    tif = write_tif(tmp_path / "edge.tif", m, crs=UTM, transform=from_origin(500000, 5000000, 0.25, 0.25))
    args = ["plan", str(tif), "-o", str(tmp_path / "p.gpkg"), "--robot-width", "0.8", "--turning-radius", "1.0"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 1 and "no turn at the turning radius reaches it" in r.output, r.output
    r = CliRunner().invoke(app, [*args, "--headland", "3", "--overwrite"])
    assert r.exit_code == 0, r.output
    (lonlat, attrs), = read_paths(tmp_path / "p.gpkg")
    assert attrs["lanes_planned"] == attrs["lanes"] == 13
    info = open_field(tif)
    x = georef.lonlat_to_src(lonlat, info.transform, info.crs)[:, 0]  # src px
    assert x.min() < 0 and x.max() > 400  # turned off the raster, on both sides
    assert x.min() > -3 / 0.25 - 1 and x.max() < 400 + 3 / 0.25 + 1  # within the band


@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")
def test_lanes_narrower_than_the_robot(tmp_path):
    """12 rows 1.7 m thick with 0.3 m between them, for a 0.6 m robot: every lane is left out
    with its width in metres against the 0.6 m needed, and the missions asked for are not
    written, which a warning says, naming a mission file an earlier run left there."""
    import json

    import rasterio
    from rasterio.transform import from_origin

    mask = np.zeros((400, 400), np.uint8)
    for i in range(12):
        mask[60 + 20 * i:77 + 20 * i, 40:360] = 1
    tif = tmp_path / "tight.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=400, height=400, count=1, dtype="uint8",
                       crs="EPSG:32632", transform=from_origin(500000, 5000000, 0.1, 0.1)) as dst:
        dst.write(mask, 1)
    old = tmp_path / "m.waypoints"
    old.write_text("an earlier mission\n")
    r = CliRunner().invoke(app, ["plan", str(tif), "-o", str(tmp_path / "p.gpkg"), "--mavlink", str(old),
                                 "--qgc", str(tmp_path / "m.plan"), "--report", str(tmp_path / "r.json"), "-q",
                                 "--overwrite"])
    assert r.exit_code == 1, r.output
    report = json.loads((tmp_path / "r.json").read_text())["fields"][0]
    assert report["lanes_planned"] == 0 and report["lanes_total"] >= 8
    for why in report["left_out"]:
        assert "about 0.3" in why and "m wide, narrower than the 0.60 m the vehicle needs" in why, why
    assert any("no mission written" in w and "m.waypoints is from an earlier run" in w for w in report["warnings"])
    assert "no mission written" in r.output
    assert old.read_text() == "an earlier mission\n" and not (tmp_path / "m.plan").exists()
    # the lanes' ends are still the field's waypoints: in the layer, driven false, with no order
    wps = gpd.read_file(tmp_path / "p.gpkg", layer="waypoints")
    assert len(wps) >= 2 * report["lanes_total"] - 2 and not wps["driven"].any() and wps["order"].isna().all()


@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")
def test_a_lane_a_little_wider_than_the_robot_is_driven(tmp_path):
    """The sample's lane 2 is 0.58 m wide at its narrowest: for a 0.5 m robot the grid
    planner's corridor search refused every move through it (each cell's one vertex lay on
    either edge of the strip that keeps 0.25 m), and the lane was left out. Its points are
    now chosen anew there (``plan.astar._rescue``); the path keeps the clearance exactly."""
    import json

    out = tmp_path / "p.geojson"
    r = _plan("-o", out, "--planner", "grid", "--robot-width", "0.5", "--report", tmp_path / "r.json")
    assert r.exit_code == 1, r.output
    field = json.loads((tmp_path / "r.json").read_text())["fields"][0]
    assert field["lanes_planned"] == 34 and [n.split(" at ")[0] for n in field["left_out"]] == ["lane 5"]
    lonlat = np.array(json.loads(out.read_text())["features"][0]["geometry"]["coordinates"])
    info = open_field(SAMPLE)
    occ, _ = read_mask(info)
    xy = georef.lonlat_to_src(lonlat, info.transform, info.crs)  # src px: 0.25 m
    legs = np.vstack([np.linspace(a, b, max(2, int(np.hypot(*(b - a)) * 4))) for a, b in zip(xy[:-1], xy[1:])])
    assert row_edge_distance(legs, occ).min() >= 0.25 / 0.25 - 1e-3
