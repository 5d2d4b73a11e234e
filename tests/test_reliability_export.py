"""Issue 18, ``deepway export`` on hostile path files: coordinates out of range, one-vertex
lines, a bad path after good ones. Exit 2 with one line naming the file; no mission file
of any path is written (all or nothing)."""

from __future__ import annotations

import json

import pytest
from hostile import a_line, deepway, files, one_line, path_geojson
from test_guidance import field  # noqa: F401 (a fixture)

MISSIONS = ["--mavlink", "m.waypoints", "--qgc", "m.plan", "--nav2", "m.yaml"]


def _export(tmp_path, path, *extra):
    args = [tmp_path / a if not a.startswith("--") else a for a in MISSIONS]
    return deepway("export", path, *args, *extra)


@pytest.mark.parametrize("lat", [95.0, -91.0])
def test_latitude_out_of_range_is_refused_and_nothing_written(tmp_path, lat):
    path = path_geojson(tmp_path / "p.geojson", [[(9.0, lat), (9.001, lat), (9.002, lat)]])
    one_line(_export(tmp_path, path), 2, str(path), "latitude")
    assert files(tmp_path) == ["p.geojson"]


def test_longitude_out_of_range_is_refused(tmp_path):
    path = path_geojson(tmp_path / "p.geojson", [[(181.0, 45.0), (181.001, 45.0)]])
    one_line(_export(tmp_path, path), 2, str(path), "longitude")
    assert files(tmp_path) == ["p.geojson"]


def test_a_one_vertex_line_is_refused(tmp_path):
    path = path_geojson(tmp_path / "p.geojson", [[(9.0, 45.0)]])
    one_line(_export(tmp_path, path), 2, str(path))
    assert files(tmp_path) == ["p.geojson"]


def test_a_bad_path_after_good_ones_leaves_no_mission(tmp_path):
    path = path_geojson(tmp_path / "p.geojson", [a_line(), a_line(9.01), [(9.02, 95.0), (9.03, 95.0)]],
                        ["a", "b", "c"])
    one_line(_export(tmp_path, path), 2, str(path), "c")
    assert files(tmp_path) == ["p.geojson"]


def test_a_projected_path_with_absurd_coordinates_is_refused(tmp_path):
    """A path in UTM whose numbers are far outside the zone: no CRSError, no inf in a mission."""
    doc = {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:32632"}},
           "features": [{"type": "Feature", "properties": {"field_id": "a"},
                         "geometry": {"type": "LineString", "coordinates": [[1e12, 5e12], [1e12 + 5, 5e12]]}}]}
    path = tmp_path / "p.geojson"
    path.write_text(json.dumps(doc))
    res = _export(tmp_path, path)
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert files(tmp_path) == ["p.geojson"]


def test_good_paths_still_export(tmp_path):
    path = path_geojson(tmp_path / "p.geojson", [a_line(), a_line(9.01)], ["a", "b"])
    res = _export(tmp_path, path)
    assert res.exit_code == 0, res.output
    assert files(tmp_path) == ["m_a.plan", "m_a.waypoints", "m_a.yaml", "m_b.plan", "m_b.waypoints", "m_b.yaml",
                               "p.geojson"]


@pytest.mark.parametrize("option", ["--mavlink", "--qgc", "--nav2", "--nav2-rows", "--waypoints"])
def test_an_export_onto_its_input_is_refused(tmp_path, option):
    """deepway export p.geojson --mavlink p.geojson --overwrite replaced the path with a mission, exit 0."""
    path = path_geojson(tmp_path / "p.geojson", [a_line()])
    wps = path_geojson(tmp_path / "w.geojson", [a_line()])
    before = {p: p.read_bytes() for p in (path, wps)}
    args = ["--waypoints", wps, "--mavlink", wps] if option == "--waypoints" else [option, path]
    res = deepway("export", path, *args, "--overwrite")
    one_line(res, 2, "is the input")
    assert {p: p.read_bytes() for p in (path, wps)} == before and files(tmp_path) == ["p.geojson", "w.geojson"]


def test_a_bad_mission_option_is_refused_before_the_guidance_is_written(tmp_path):
    path = path_geojson(tmp_path / "p.geojson", [a_line()])
    res = deepway("export", path, "--isoxml", tmp_path / "iso", "--mavlink", tmp_path / "m.waypoints", "--speed", "0")
    one_line(res, 2, "--speed")
    assert files(tmp_path) == ["p.geojson"]


@pytest.mark.parametrize("writer", ["isoxml", "agopengps"])
@pytest.mark.parametrize("where", ["read-only", "missing"])
def test_a_guidance_folder_in_a_bad_place_is_an_output_error(tmp_path, field, monkeypatch, writer, where):  # noqa: F811
    """deepway export plan.gpkg --isoxml ro/iso (a read-only folder) was exit 3: OSError from mkdir."""
    from hostile import read_only

    from deepway_gis.errors import OutputError
    from deepway_gis.export import guidance

    parent = tmp_path / "parent"
    if where == "read-only":
        parent.mkdir()
        read_only(parent, monkeypatch)
    write = guidance.write_isoxml if writer == "isoxml" else guidance.write_agopengps
    with pytest.raises(OutputError, match="not writable" if where == "read-only" else "does not exist"):
        write(parent / "out", field, 0.1)
    assert not (parent / "out").exists()


def test_a_gzipped_path_file_via_vsigzip_is_exported(tmp_path, monkeypatch):
    import gzip

    path = path_geojson(tmp_path / "p.geojson", [a_line()])
    (tmp_path / "p.geojson.gz").write_bytes(gzip.compress(path.read_bytes()))
    path.unlink()
    monkeypatch.chdir(tmp_path)
    res = deepway("export", "/vsigzip/p.geojson.gz", "--mavlink", tmp_path / "m.waypoints")
    assert res.exit_code == 0, res.output
    assert files(tmp_path) == ["m.waypoints", "p.geojson.gz"]
