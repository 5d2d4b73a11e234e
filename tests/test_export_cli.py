"""`deepway export`: missions from a path file, one line and exit 2 on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_export import serpentine_plan
from typer.testing import CliRunner

from deepway_gis.export import vector as export
from deepway_gis.export import mission
from deepway_gis.cli.app import app


def _run(*args):
    return CliRunner().invoke(app, ["export", *map(str, args)])


@pytest.fixture
def plans():
    return [serpentine_plan("f1"), serpentine_plan("f/2", "other", lon0=11.351)]


def _qgc_lonlat(file):
    items = json.loads(file.read_text())["mission"]["items"]
    return np.array([it["params"][4:6][::-1] for it in items if it["command"] == 16])


def test_one_field_gpkg_to_all_missions(plans, tmp_path):
    export.write_plans(plans[:1], tmp_path / "p.gpkg")
    out = tmp_path / "m"
    r = _run(tmp_path / "p.gpkg", "--mavlink", f"{out}.waypoints", "--qgc", f"{out}.plan",
             "--nav2", f"{out}.yaml", "--speed", "1.5", "--simplify", "0.1")  # fmt: skip
    assert r.exit_code == 0, r.output
    assert {p.name for p in tmp_path.iterdir()} == {"p.gpkg", "m.waypoints", "m.plan", "m.yaml"}
    got = _qgc_lonlat(tmp_path / "m.plan")
    for wp in plans[0].wp_lonlat:  # every lane end is a mission waypoint
        assert np.abs(got - wp).max(axis=1).min() < 1e-9
    assert len(got) < len(plans[0].path_lonlat) / 5
    assert (tmp_path / "m.waypoints").read_text().startswith("QGC WPL 110\n")


def test_several_fields_get_one_mission_each(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.kml")
    r = _run(tmp_path / "p.kml", "--qgc", tmp_path / "m.plan")
    assert r.exit_code == 0, r.output
    assert {p.name for p in tmp_path.iterdir()} == {"p.kml", "m_f1.plan", "m_f_2.plan"}
    np.testing.assert_allclose(_qgc_lonlat(tmp_path / "m_f1.plan")[0], plans[0].path_lonlat[0], atol=1e-9)
    np.testing.assert_allclose(_qgc_lonlat(tmp_path / "m_f_2.plan")[0], plans[1].path_lonlat[0], atol=1e-9)


def test_waypoints_file_gives_the_lane_ends(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.shp", tmp_path / "w.geojson")
    r = _run(tmp_path / "p.shp", "--waypoints", tmp_path / "w.geojson", "--mavlink",
             tmp_path / "m.waypoints", "--simplify", "5")  # fmt: skip
    assert r.exit_code == 0, r.output
    rows = (tmp_path / "m_f1.waypoints").read_text().splitlines()[2:]
    got = np.array([[float(r.split("\t")[9]), float(r.split("\t")[8])] for r in rows])
    for wp in plans[0].wp_lonlat:
        assert np.abs(got - wp).max(axis=1).min() < 1e-8


def test_no_mission_output_is_a_usage_error(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.gpkg")
    r = _run(tmp_path / "p.gpkg")
    assert r.exit_code == 2
    assert "--mavlink" in r.output


def test_file_without_path(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.gpkg", tmp_path / "w.geojson")
    r = _run(tmp_path / "w.geojson", "--qgc", tmp_path / "m.plan", "--nav2", tmp_path / "m.yaml")
    assert r.exit_code == 2
    assert r.stderr.strip().splitlines() == [f"deepway: error: no path in {tmp_path / 'w.geojson'}: it has no LineString feature"]
    assert not (tmp_path / "m.plan").exists() and not (tmp_path / "m.yaml").exists()


def test_missing_and_unreadable_input(tmp_path):
    r = _run(tmp_path / "nope.gpkg", "--qgc", tmp_path / "m.plan")
    assert r.exit_code == 2 and "not found" in r.stderr
    (tmp_path / "bad.geojson").write_text("{not json")
    r = _run(tmp_path / "bad.geojson", "--qgc", tmp_path / "m.plan")
    assert r.exit_code == 2 and "cannot read" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "m.plan").exists()


def test_existing_output_untouched_without_overwrite(plans, tmp_path):
    export.write_plans(plans[:1], tmp_path / "p.gpkg")
    (tmp_path / "m.yaml").write_text("keep")
    r = _run(tmp_path / "p.gpkg", "--nav2", tmp_path / "m.yaml", "--qgc", tmp_path / "m.plan")
    assert r.exit_code == 2 and "--overwrite" in r.stderr
    assert (tmp_path / "m.yaml").read_text() == "keep" and not (tmp_path / "m.plan").exists()
    r = _run(tmp_path / "p.gpkg", "--nav2", tmp_path / "m.yaml", "--overwrite")
    assert r.exit_code == 0 and (tmp_path / "m.yaml").read_text().startswith("waypoints:\n")


def test_per_field_outputs_checked_before_any_write(plans, tmp_path):
    export.write_plans(plans, tmp_path / "p.gpkg")
    (tmp_path / "m_f_2.plan").write_text("keep")
    r = _run(tmp_path / "p.gpkg", "--qgc", tmp_path / "m.plan")
    assert r.exit_code == 2 and "m_f_2.plan exists" in r.stderr
    assert not (tmp_path / "m_f1.plan").exists()


@pytest.mark.slow
def test_missing_output_folder_and_bad_options(plans, tmp_path):
    export.write_plans(plans[:1], tmp_path / "p.gpkg")
    r = _run(tmp_path / "p.gpkg", "--qgc", tmp_path / "no" / "m.plan")
    assert r.exit_code == 2 and "does not exist" in r.stderr
    r = _run(tmp_path / "p.gpkg", "--qgc", tmp_path / "m.plan", "--vehicle", "boat")
    assert r.exit_code == 2
    r = _run(tmp_path / "p.gpkg", "--qgc", tmp_path / "m.plan", "--vehicle", "copter")
    assert r.exit_code == 2 and "altitude" in r.stderr
    r = _run(tmp_path / "p.gpkg", "--qgc", tmp_path / "m.plan", "--vehicle", "copter", "--altitude", "3")
    assert r.exit_code == 0
    assert json.loads((tmp_path / "m.plan").read_text())["mission"]["vehicleType"] == 2


def test_mission_names():
    outs = {"qgc": Path("a/m.plan")}
    assert mission.mission_names(outs, ["x"]) == [outs]
    assert mission.mission_names(outs, ["f1", "f2"]) == [{"qgc": Path("a/m_f1.plan")}, {"qgc": Path("a/m_f2.plan")}]
    assert mission.mission_names(outs, ["", ""]) == [{"qgc": Path("a/m_1_field.plan")}, {"qgc": Path("a/m_2_field.plan")}]
    from deepway_gis import options

    assert options.VEHICLES == mission.VEHICLES  # the CLI checks the vehicle before any work


def test_export_keeps_the_planned_vertices_unless_told_and_then_warns(plans, tmp_path):
    """The planned path keeps its clearance between its vertices; simplifying it again moved
    it up to 0.1 m nearer the rows by default (a QA review measured 0.24 m from the rows for
    a 0.3 m clearance). By default every vertex is a mission item; --simplify S warns."""
    export.write_plans(plans[:1], tmp_path / "p.gpkg")
    r = _run(tmp_path / "p.gpkg", "--qgc", tmp_path / "m.plan")
    assert r.exit_code == 0, r.output
    got = _qgc_lonlat(tmp_path / "m.plan")
    assert len(got) == len(plans[0].path_lonlat)
    np.testing.assert_allclose(got, plans[0].path_lonlat, atol=1e-9)
    assert "warning" not in r.output
    r = _run(tmp_path / "p.gpkg", "--qgc", tmp_path / "s.plan", "--simplify", "0.1")
    assert r.exit_code == 0, r.output
    assert "may pass up to 0.1 m closer to the rows" in r.output


def test_simplifying_without_the_lane_ends_says_so(plans, tmp_path):
    """A GeoJSON path holds no waypoints: simplified, its lane ends could vanish unannounced
    (a QA review); the warning names the missing waypoints and --waypoints."""
    export.write_plans(plans[:1], tmp_path / "p.geojson")
    r = _run(tmp_path / "p.geojson", "--qgc", tmp_path / "m.plan", "--simplify", "0.5")
    assert r.exit_code == 0, r.output
    assert "holds no waypoints for f1" in r.output and "--waypoints" in r.output
    r = _run(tmp_path / "p.geojson", "--qgc", tmp_path / "n.plan")
    assert r.exit_code == 0 and "warning" not in r.output
