"""Batch planning (``deepway plan`` on many rasters, blocks and parcels): fields planned on
their own, failures isolated, reruns resumed, the same outputs locally and on Dask.

The machinery tests use the tiny ONNX model of ``test_plan_cli`` (it never finds a waypoint,
so every planned field is "incomplete" with empty layers); the tests that need planned lanes
use the shipped model and are skipped while ``models/deepway.onnx`` is absent.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from test_blocks import _parcels_geojson, three_blocks
from test_field import rows, write_tif
from test_plan_cli import tiny_model  # skips this module without onnx
from typer.testing import CliRunner

from deepway_gis.batch import RasterJob, Settings, Task, exit_status, report_json, run_batch, run_task
from deepway_gis.field.parcels import read_parcels
from deepway_gis.rows.blocks import split_field
from deepway_gis.cli.app import app
from deepway_gis.field.raster import open_field
from deepway_gis.pipeline import FieldReport, Outputs

SHIPPED = Path(str(resources.files("deepway_gis.models") / "deepway.onnx"))
needs_model = pytest.mark.skipif(not SHIPPED.is_file(), reason="needs a trained model: models/deepway.onnx "
                                 "is not committed yet (the lead engineer is training it)")


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return tiny_model(tmp_path_factory.mktemp("model") / "tiny.onnx")


def deepway(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _report(path: Path) -> dict:
    doc = json.loads(path.read_text())
    return {f["field_id"]: f for f in doc["fields"]}


def _layers(path: Path) -> dict:
    """{layer: sorted rows of (attributes..., rounded coordinates)} of the path and waypoints
    layers of a GeoPackage (its styles table holds times of writing)."""
    import pyogrio

    out = {}
    for name in ("path", "waypoints"):
        df = pyogrio.read_dataframe(path, layer=name)
        geoms = [np.round(np.asarray(g.coords), 9).tobytes() for g in df.geometry]
        attrs = df.drop(columns="geometry").itertuples(index=False)
        out[name] = sorted(tuple(str(v) for v in r) + (g,) for r, g in zip(attrs, geoms))
    return out


@pytest.mark.slow
def test_three_blocks_give_three_fields_in_one_file(tmp_path, model):
    farm = write_tif(tmp_path / "farm.tif", three_blocks())
    out, rep = tmp_path / "plan.gpkg", tmp_path / "report.json"
    res = deepway("plan", farm, "-o", out, "--preview", tmp_path / "p.png", "--model", model,
                  "--workers", "1", "--report", rep)
    assert res.exit_code == 1, res.output  # the tiny model finds no lane: incomplete
    assert "Traceback" not in res.output
    fields = _report(rep)
    assert list(fields) == ["farm-1", "farm-2", "farm-3"]
    assert {f["status"] for f in fields.values()} == {"incomplete"}
    assert out.exists()
    assert sorted(p.name for p in tmp_path.glob("p_*.png")) == ["p_farm-1.png", "p_farm-2.png", "p_farm-3.png"]
    # the vector file is the raster's: every field lists it among its outputs
    assert all(str(out) in f["written"] for f in fields.values())
    # one line per field in the table
    assert all(fid in res.stderr for fid in fields)


@pytest.mark.slow
def test_a_raster_that_is_one_block_keeps_its_name(tmp_path, model):
    field = write_tif(tmp_path / "vineyard.tif", rows(200, 240, spacing=12))
    rep = tmp_path / "r.json"
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model, "--report", rep)
    assert res.exit_code == 1 and "no lanes found" in res.stderr
    assert list(_report(rep)) == ["vineyard"]


@pytest.mark.slow
@needs_model
def test_three_blocks_are_planned_with_the_shipped_model(tmp_path):
    """Three blocks in one raster: three fields in one GeoPackage, each path feature with
    its block's field_id. (The interim model misses lanes on some blocks, so only the blocks
    it planned are required in the path layer.)"""
    from deepway_gis.export.vector import read_paths

    farm = write_tif(tmp_path / "farm.tif", three_blocks())
    out = tmp_path / "plan.gpkg"
    res = deepway("plan", farm, "-o", out, "--workers", "1", "--report", tmp_path / "r.json")
    assert res.exit_code in (0, 1), res.output
    fields = _report(tmp_path / "r.json")
    assert list(fields) == ["farm-1", "farm-2", "farm-3"]
    assert {f["status"] for f in fields.values()} <= {"ok", "incomplete"}
    planned = sorted(k for k, f in fields.items() if f["lanes_planned"] > 0)
    assert planned and sorted(a["field_id"] for _, a in read_paths(out)) == planned


@pytest.mark.slow
def test_parcels_in_wgs84_give_one_plan_per_parcel_with_its_attributes(tmp_path, model):
    farm = write_tif(tmp_path / "farm.tif", three_blocks())
    info = open_field(farm)
    boxes = [(375, -5, 625, 245), (-5, 15, 245, 265)]
    parcels = _parcels_geojson(tmp_path, info, boxes, [{"id": "P7", "name": "north", "crop": "vine"},
                                                       {"id": "P9", "name": "west", "crop": "vine"}])
    rep = tmp_path / "r.json"
    res = deepway("plan", farm, "--fields", parcels, "-o", tmp_path / "p.gpkg", "--model", model,
                  "--workers", "1", "--report", rep)
    assert res.exit_code == 1, res.output
    assert list(_report(rep)) == ["P7", "P9"]
    # each worker's plan carries the parcel's attributes into the outputs
    _, parts = split_field(farm, parcels=read_parcels(parcels))
    job = RasterJob(str(farm), tmp_path / "q.gpkg", None, parts=tuple(parts))
    done = run_task(Task(0, 1, job, Settings(model_path=str(model)), parts[1], True))
    assert done.plan.field_id == "P9" and done.plan.attrs == {"id": "P9", "name": "west"}
    assert (done.report.field_id, done.report.status) == ("P9", "incomplete")


def test_bad_parcel_file_is_one_line(tmp_path, model):
    farm = write_tif(tmp_path / "farm.tif", three_blocks())
    (tmp_path / "junk.geojson").write_text("{not json")
    res = deepway("plan", farm, "--fields", tmp_path / "junk.geojson", "-o", tmp_path / "p.gpkg", "--model", model)
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert "cannot be read as a parcel layer" in res.stderr


def _batch(tmp_path) -> Path:
    folder = tmp_path / "fields"
    folder.mkdir()
    write_tif(folder / "a.tif", rows(200, 240, spacing=12))
    write_tif(folder / "b.tif", three_blocks())
    good = write_tif(tmp_path / "full.tif", rows(200, 200, spacing=12))
    (folder / "c.tif").write_bytes(good.read_bytes()[: good.stat().st_size // 2])  # truncated
    return folder


@pytest.mark.slow
def test_a_corrupt_input_fails_alone_and_a_rerun_resumes(tmp_path, model):
    folder = _batch(tmp_path)
    out, rep = tmp_path / "out", tmp_path / "report.json"
    inputs = sorted(folder.glob("*.tif"))
    res = deepway("plan", *inputs, "-o", out, "--model", model, "--workers", "2", "--report", rep)
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    fields = _report(rep)
    assert list(fields) == ["a", "b-1", "b-2", "b-3", "c"]
    assert fields["c"]["status"] == "failed" and "truncated or corrupt" in fields["c"]["message"]
    assert all(fields[f]["status"] == "incomplete" for f in ("a", "b-1", "b-2", "b-3"))
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["a.gpkg", "b.gpkg"]
    summary = json.loads(rep.read_text())["summary"]
    assert (summary["incomplete"], summary["failed"], summary["fields"]) == (4, 1, 5)
    # the lane totals are the fields' own, added up
    assert summary["lanes_total"] == sum(f["lanes_total"] for f in fields.values())
    assert summary["lanes_planned"] == sum(f["lanes_planned"] for f in fields.values())
    assert summary["lanes_left_out"] == sum(f["lanes_left_out"] for f in fields.values())
    # a rerun skips the complete rasters, keeping their first status, and tries the failed one again
    stamp = (out / "b.gpkg").stat().st_mtime_ns
    rep2 = tmp_path / "report2.json"
    res = deepway("plan", *inputs, "-o", out, "--model", model, "--workers", "1", "--report", rep2)
    assert res.exit_code == 1, res.output
    fields = _report(rep2)
    assert [(k, f["status"], f["skipped"]) for k, f in fields.items()] == [
        ("a", "incomplete", True), ("b-1", "incomplete", True), ("b-2", "incomplete", True),
        ("b-3", "incomplete", True), ("c", "failed", False)]
    assert (out / "b.gpkg").stat().st_mtime_ns == stamp
    # without the corrupt input, the rerun still exits as the first run of a and b did
    assert deepway("plan", *inputs[:2], "-o", out, "--model", model, "--workers", "1").exit_code == 1
    # --overwrite plans everything again
    res = deepway("plan", *inputs[:2], "-o", out, "--model", model, "--workers", "1", "--overwrite",
                  "--report", rep)
    assert res.exit_code == 1 and "skipped" not in {f["status"] for f in _report(rep).values()}


@pytest.mark.slow
def test_dask_cluster_gives_the_same_outputs_as_the_local_run(tmp_path, model):
    """Same reports, same files (paths and waypoints to 1e-9 degrees, same previews); with the
    shipped model when it is there, so that the layers hold planned paths."""
    distributed = pytest.importorskip("distributed")
    folder = _batch(tmp_path)
    inputs = sorted(folder.glob("*.tif"))
    args = ["--model", SHIPPED if SHIPPED.is_file() else model, "--preview", "p.png"]
    local = deepway("plan", *inputs, "-o", tmp_path / "local", *args, "--workers", "1",
                    "--report", tmp_path / "local.json")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = deepway("plan", *inputs, "-o", tmp_path / "dask", *args, "--dask", cluster.scheduler_address,
                         "--report", tmp_path / "dask.json")
    assert local.exit_code == remote.exit_code == 1, remote.output  # c.tif failed

    def summary(name):
        return [(k, f["status"], f["lanes_planned"], f["lanes_total"], f["message"])
                for k, f in _report(tmp_path / f"{name}.json").items()]

    assert summary("local") == summary("dask")
    names = sorted(p.name for p in (tmp_path / "local").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "dask").iterdir())
    assert "b-2_p.png" in names
    if SHIPPED.is_file():
        assert _layers(tmp_path / "dask" / "b.gpkg")["path"], "the shipped model planned no block of b.tif"
    for name in names:
        a, b = tmp_path / "local" / name, tmp_path / "dask" / name
        if name.endswith(".deepway.json"):  # manifests: the same fields, their own paths and times
            assert [f["field_id"] for f in json.loads(a.read_text())["fields"]] == \
                [f["field_id"] for f in json.loads(b.read_text())["fields"]]
        elif name.endswith(".gpkg"):
            assert _layers(a) == _layers(b)
        else:
            assert a.read_bytes() == b.read_bytes()


def test_run_batch_reports_in_job_order_and_never_raises_for_a_field(tmp_path, model):
    good = write_tif(tmp_path / "a.tif", rows(200, 240, spacing=12))
    jobs = [RasterJob(str(tmp_path / "missing.tif"), tmp_path / "m.gpkg", None),
            RasterJob(str(good), tmp_path / "a.gpkg", None)]
    seen = []
    reports = run_batch(jobs, Settings(model_path=str(model)), workers=1, on_field=seen.append)
    assert [(r.field_id, r.status) for r in reports] == [("missing", "failed"), ("a", "incomplete")]
    assert "no such file" in reports[0].message and len(seen) == 2
    assert exit_status(reports) == 1
    assert exit_status([FieldReport("x", "x", "ok"), FieldReport("y", "y", "skipped")]) == 0
    assert exit_status(reports[:1]) == 2  # every field failed: nothing planned (bad input)
    doc = json.loads(report_json(reports, 2.0))
    assert doc["summary"]["failed"] == 1 and doc["fields"][1]["lanes_left_out"] == 0


def test_field_outputs_are_named_per_field(tmp_path):
    names = Outputs(None, None, tmp_path / "m.waypoints", None, None, tmp_path / "p.png")
    one = RasterJob("farm.tif", tmp_path / "x.gpkg", None, names)
    assert one.field_outputs("farm", several=False).mavlink == tmp_path / "m.waypoints"
    assert one.field_outputs("P 7/a", several=True).preview == tmp_path / "p_P_7_a.png"
    folder = RasterJob("farm.tif", tmp_path / "out" / "farm.gpkg", None, names, folder=tmp_path / "out")
    assert folder.field_outputs("farm-2", several=True).mavlink == tmp_path / "out" / "farm-2_m.waypoints"


@pytest.mark.slow
def test_parcels_over_several_rasters(tmp_path, model):
    """--fields with several rasters: each raster is planned inside the parcels over it."""
    folder = tmp_path / "fields"
    folder.mkdir()
    farm = write_tif(folder / "farm.tif", three_blocks())
    write_tif(folder / "plain.tif", rows(200, 240, spacing=12))  # same place: the parcels cover it too
    info = open_field(farm)
    parcels = _parcels_geojson(tmp_path, info, [(375, -5, 625, 245), (-5, 15, 245, 265)],
                               [{"name": "north"}, {"name": "west"}])
    rep = tmp_path / "r.json"
    res = deepway("plan", *sorted(folder.glob("*.tif")), "--fields", parcels, "-o", tmp_path / "out",
                  "--model", model, "--workers", "1", "--report", rep)
    assert res.exit_code == 1, res.output
    got = [(Path(f["input"]).name, f["field_id"]) for f in json.loads(rep.read_text())["fields"]]
    assert got == [("farm.tif", "north"), ("farm.tif", "west"), ("plain.tif", "west")], got


def test_bad_worker_count_is_a_usage_error(tmp_path, model):
    field = write_tif(tmp_path / "a.tif", rows(200, 240, spacing=12))
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model, "--workers", "0")
    assert res.exit_code == 2 and "--workers must be at least 1" in res.stderr


def test_interrupt_removes_staged_files_of_unfinished_rasters(tmp_path):
    from deepway_gis.atomic import atomic_path, staged
    from deepway_gis.batch import Done, discard_unfinished
    from deepway_gis.pipeline import FieldReport

    def stage(name):
        with staged() as pending, atomic_path(tmp_path / name) as tmp:
            tmp.write_text("x")
        return tuple(pending)

    kept, dropped = stage("a_1.waypoints"), stage("b_1.png")
    results = {0: [Done(0, 0, FieldReport("a.tif", "a-1", "ok"), staged=kept)],
               1: [Done(1, 0, FieldReport("b.tif", "b-1", "ok"), staged=dropped)]}
    discard_unfinished(results, finished={0: [results[0][0].report]})
    assert kept[0][0].exists() and not dropped[0][0].exists()
    assert not (tmp_path / "a_1.waypoints").exists() and not (tmp_path / "b_1.png").exists()


def test_console_lists_a_few_lanes_left_out_and_the_report_all():
    """One line per field (issue 16): the message names three lanes left out and counts the
    rest; the report JSON keeps every one."""
    from deepway_gis.batch import report_json
    from deepway_gis.pipeline import listing

    reasons = [f"lane {i}: no collision-free path reaches it" for i in range(40)]
    short = listing(reasons)
    assert short.count("lane ") == 3 and "and 37 more" in short
    assert listing(reasons[:2]) == "; ".join(reasons[:2])
    doc = json.loads(report_json([FieldReport("f.tif", "f", "incomplete", 40, 0, message=short,
                                              left_out=tuple(reasons))], 1.0))
    assert doc["fields"][0]["left_out"] == reasons


def test_a_signal_between_staging_and_renames_leaves_no_temporary_folder(tmp_path, monkeypatch):
    """A SIGTERM after a raster's vector files were staged in the parent, before they were
    renamed into place, left their temporary folder, named with the parent's id, which no
    sweep removes (one CI run in a few of tests/test_reliability_signals.py). They now go."""
    from deepway_gis import batch
    from deepway_gis.atomic import atomic_path
    from deepway_gis.batch import Done, _write_raster
    from deepway_gis.export import vector

    def write_plans(plans, path, waypoints, overwrite=False):
        with atomic_path(path, overwrite) as tmp:
            tmp.write_text("a plan")
        return [path]

    def interrupted(*args, **kwargs):  # the signal, as the reports are completed
        raise KeyboardInterrupt

    monkeypatch.setattr(vector, "write_plans", write_plans)
    monkeypatch.setattr(batch, "replace", interrupted)
    job = RasterJob(str(tmp_path / "a.tif"), tmp_path / "a.gpkg", None)
    done = [Done(0, 0, FieldReport("a.tif", "a", "ok"), plan=object())]
    with pytest.raises(KeyboardInterrupt):
        _write_raster(job, done, overwrite=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == []
