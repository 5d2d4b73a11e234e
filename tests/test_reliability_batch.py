"""Issue 18, batches that hide failures or lose files: a rerun that forgets the first run's
status, output names that collide, GeoPackage columns that clash with ours, a full disk or
a read-only folder, an inverted mask that looks like success.

The tiny model of test_plan_cli plans every field "incomplete" (exit 1), quickly; the
per-field file that it still writes for every field is the --preview picture.
"""

from __future__ import annotations

import errno
import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hostile import deepway, files, one_line, read_only, report, small_field
from test_blocks import _parcels_geojson, three_blocks
from test_field import rows, write_tif
from test_plan_cli import tiny_model  # skips this module without onnx

from deepway_gis.field.raster import open_field

SHIPPED = Path(str(resources.files("deepway_gis.models") / "deepway.onnx"))


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return tiny_model(tmp_path_factory.mktemp("model") / "tiny.onnx")


@pytest.mark.slow
def test_a_rerun_keeps_the_first_runs_status_and_exit(tmp_path, model):
    a, b = small_field(tmp_path, "a.tif"), small_field(tmp_path, "b.tif")
    out, rep = tmp_path / "out", tmp_path / "report.json"
    first = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1", "--report", rep)
    assert first.exit_code == 1, first.output
    assert {f["status"] for f in report(rep).values()} == {"incomplete"}
    again = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1", "--report", rep, "--overwrite")
    assert again.exit_code == 1
    # the rerun without --overwrite skips both rasters, but says how they ended the first time
    res = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1", "--report", tmp_path / "r2.json")
    assert res.exit_code == 1, res.output
    fields = report(tmp_path / "r2.json")
    assert [(k, f["status"]) for k, f in fields.items()] == [("a", "incomplete"), ("b", "incomplete")]
    assert all(f.get("skipped") for f in fields.values()), fields
    assert all(f["lanes_left_out"] == first_f["lanes_left_out"]
               for f, first_f in zip(fields.values(), report(rep).values()))
    # the same command again: the first report is kept, and the message says how to go on
    res = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1", "--report", rep)
    one_line(res, 2, f"--report {rep} exists", "name another report file", "plans every field again")


def test_a_rerun_with_other_options_or_outputs_is_refused_not_skipped(tmp_path, model):
    """A rerun into the same folder with another clearance (or another mission asked for)
    reported every field "ok (earlier run)" and kept the old plans (a QA review): it is
    refused, naming --overwrite; the same command again still resumes."""
    a, b = small_field(tmp_path, "a.tif"), small_field(tmp_path, "b.tif")
    out = tmp_path / "out"
    first = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    same = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1")
    assert same.exit_code == first.exit_code and "earlier run" in same.output
    for extra in (["--clearance", "0.4"], ["--mavlink", "m.waypoints"]):
        res = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1", *extra)
        one_line(res, 2, "planned by an earlier run with other options or outputs", "--overwrite")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.slow
def test_block_names_and_an_input_of_the_same_name_write_different_files(tmp_path, model):
    """x.tif splits into blocks x-1, x-2, x-3; an input x-1.tif is one field x-1."""
    write_tif(tmp_path / "x.tif", three_blocks())
    small_field(tmp_path, "x-1.tif")
    out = tmp_path / "out"
    res = deepway("plan", tmp_path / "x.tif", tmp_path / "x-1.tif", "-o", out, "--model", model,
                  "--workers", "1", "--preview", "p.png", "--report", tmp_path / "r.json")
    assert res.exit_code == 1, res.output
    pngs = [f for f in files(out) if f.endswith(".png")]
    assert len(pngs) == 4, pngs
    fields = json.loads((tmp_path / "r.json").read_text())["fields"]
    written = [w for f in fields for w in f["written"] if w.endswith(".png")]
    assert len(set(written)) == 4, written
    assert "Traceback" not in res.output


@pytest.mark.slow
@pytest.mark.parametrize("ids", [["12/3", "12_3"], ["A", "A", "A-2"]], ids=["slash", "dup"])
def test_parcel_ids_that_collide_write_different_files(tmp_path, model, ids):
    field = write_tif(tmp_path / "farm.tif", rows(600, 600, spacing=12))
    info = open_field(field)
    boxes = [(10 + 190 * i, 10, 190 + 190 * i, 590) for i in range(len(ids))]
    parcels = _parcels_geojson(tmp_path, info, boxes, [{"id": i} for i in ids])
    rep = tmp_path / "r.json"
    res = deepway("plan", field, "--fields", parcels, "-o", tmp_path / "p.gpkg", "--model", model,
                  "--workers", "1", "--preview", tmp_path / "m.png", "--report", rep)
    assert res.exit_code == 1, res.output
    doc = json.loads(rep.read_text())["fields"]
    assert len({f["field_id"] for f in doc}) == len(ids), doc
    pngs = [f for f in files(tmp_path) if f.startswith("m_")]
    assert len(pngs) == len(ids), pngs
    # with --overwrite too: no mission is lost
    res = deepway("plan", field, "--fields", parcels, "-o", tmp_path / "p.gpkg", "--model", model,
                  "--workers", "1", "--preview", tmp_path / "m.png", "--overwrite")
    assert len([f for f in files(tmp_path) if f.startswith("m_")]) == len(ids)


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED.is_file(), reason="needs the shipped model (planned paths carry the attributes)")
@pytest.mark.parametrize("column", ["FIELD_ID", "Lanes", "Field", "LENGTH_M"])
def test_parcel_columns_that_clash_with_ours_in_any_case(tmp_path, column):
    """GeoPackage column names are case-insensitive: a parcel column FIELD_ID beside our
    field_id used to fail every write after planning."""
    field = write_tif(tmp_path / "farm.tif", rows(400, 400, spacing=12))
    info = open_field(field)
    parcels = _parcels_geojson(tmp_path, info, [(0, 0, 200, 400), (200, 0, 400, 400)],
                               [{column: "theirs", "crop": "vine"}, {column: "x", "crop": "vine"}])
    out = tmp_path / "p.gpkg"
    res = deepway("plan", field, "--fields", parcels, "-o", out, "--workers", "1", "--report", tmp_path / "r.json")
    assert res.exit_code in (0, 1), res.output
    assert all(f["status"] != "failed" for f in report(tmp_path / "r.json").values()), res.output
    import pyogrio

    df = pyogrio.read_dataframe(out, layer="path")
    assert len(df) == 2 and {"field_id", "lanes", "field", "length_m", "crop"} <= set(df.columns)
    assert list(df[f"parcel_{column}"]) == ["theirs", "x"]  # theirs kept, renamed


def _disk_full(monkeypatch):
    """Every vector or text write fails as on a full disk."""
    from deepway_gis import atomic

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", full)


def test_a_full_disk_in_a_single_run_is_exit_2_naming_the_folder(tmp_path, model, monkeypatch):
    field = small_field(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    _disk_full(monkeypatch)
    res = deepway("plan", field, "-o", out / "p.gpkg", "--model", model)
    one_line(res, 2, str(out), "No space left on device")
    assert files(out) == []


def test_a_full_disk_in_a_batch_reports_every_field_failed(tmp_path, model, monkeypatch):
    a, b = small_field(tmp_path, "a.tif"), small_field(tmp_path, "b.tif")
    out = tmp_path / "out"
    rep_dir = tmp_path / "rep"
    rep_dir.mkdir()
    from deepway_gis import atomic

    real = atomic.os.replace

    def full_in_out(src, dst):
        if Path(dst).parent == out:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", full_in_out)
    res = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1", "--report", rep_dir / "r.json")
    assert res.exit_code in (1, 2), res.output
    assert "internal error" not in res.output and "Traceback" not in res.output
    fields = report(rep_dir / "r.json")
    assert [f["status"] for f in fields.values()] == ["failed", "failed"]
    assert all(str(out) in f["message"] and "No space left" in f["message"] for f in fields.values())
    assert files(out) == []


def test_a_gpkg_write_failing_inside_sqlite_names_the_folder(tmp_path, model, monkeypatch):
    """GDAL reports a full disk inside a GeoPackage as "no such table: gpkg..."."""
    import pyogrio

    def broken(*_a, **_k):
        raise pyogrio.errors.DataSourceError("sqlite3_exec(CREATE TABLE ...) failed: no such table: gpkg_contents")

    monkeypatch.setattr(pyogrio, "write_dataframe", broken)
    field = small_field(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model)
    one_line(res, 2, str(tmp_path / "p.gpkg"))
    assert files(tmp_path) == ["vineyard.tif"]


def test_a_read_only_output_folder_is_exit_2_before_planning(tmp_path, model, monkeypatch):
    a, b = small_field(tmp_path, "a.tif"), small_field(tmp_path, "b.tif")
    out = tmp_path / "out"
    out.mkdir()
    read_only(out, monkeypatch)
    try:
        res = deepway("plan", a, b, "-o", out, "--model", model, "--workers", "1")
        one_line(res, 2, str(out), "not writable")
    finally:
        out.chmod(0o700)


def _inverted(tmp_path) -> Path:
    m = 255 - 255 * rows(200, 240, spacing=12)
    return write_tif(tmp_path / "inverted.tif", m.astype(np.uint8))


def test_an_inverted_mask_is_warned_about_even_with_quiet(tmp_path, model):
    res = deepway("plan", _inverted(tmp_path), "-o", tmp_path / "p.gpkg", "--model", model, "-q")
    assert "mask looks inverted" in res.stderr and "--invert" in res.stderr, res.stderr


def test_an_inverted_mask_in_a_batch_is_reported(tmp_path, model):
    small_field(tmp_path, "good.tif")
    _inverted(tmp_path)
    rep = tmp_path / "r.json"
    res = deepway("plan", tmp_path / "good.tif", tmp_path / "inverted.tif", "-o", tmp_path / "out", "--model",
                  model, "--workers", "1", "-q", "--report", rep)
    assert "inverted" in res.stderr and "mask looks inverted" in res.stderr
    fields = report(rep)
    assert any("inverted" in w for w in fields["inverted"]["warnings"])
    assert not fields["good"]["warnings"]
