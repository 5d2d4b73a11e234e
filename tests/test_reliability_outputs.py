"""Issue 18, data loss by overwriting and late checks: --report, two options naming one file,
Shapefile sidecars, output folders checked before planning, stale temporary files.

Each test is the command line a user types, its exit status and message, and the files
present afterwards. The tiny model of test_plan_cli plans every field "incomplete" (exit 1)
in a fraction of a second.
"""

from __future__ import annotations

import os
import time

import pytest
from hostile import deepway, files, one_line, read_only, small_field, snapshot
from test_plan_cli import tiny_model  # skips this module without onnx


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return tiny_model(tmp_path_factory.mktemp("model") / "tiny.onnx")


def test_report_does_not_replace_a_file_without_overwrite(tmp_path, model):
    field = small_field(tmp_path)
    notes = tmp_path / "notes.json"
    notes.write_text("a user's file")
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model, "--report", notes)
    one_line(res, 2, str(notes), "exists", "--overwrite")
    assert notes.read_text() == "a user's file"
    assert not (tmp_path / "p.gpkg").exists()


@pytest.mark.parametrize("which", ["input", "output"])
def test_report_never_replaces_the_input_or_an_output(tmp_path, model, which):
    field = small_field(tmp_path)
    out = tmp_path / "p.gpkg"
    target = field if which == "input" else out
    out.write_bytes(b"an earlier plan")
    before = snapshot(tmp_path)
    time.sleep(0.01)
    res = deepway("plan", field, "-o", out, "--model", model, "--report", target, "--overwrite")
    one_line(res, 2, "--report", str(target))
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("first, second", [("-o", "--mavlink"), ("--waypoints", "--preview"), ("-o", "--qgc"),
                                           ("--mavlink", "--nav2")])
def test_two_options_naming_one_file_are_refused_before_any_work(tmp_path, model, first, second):
    field = small_field(tmp_path)
    same = tmp_path / "out.geojson"
    args = {"-o": tmp_path / "p.gpkg", first: same, second: same}
    flat = [str(x) for kv in args.items() for x in kv]
    res = deepway("plan", field, "--model", model, *flat)
    one_line(res, 2, first, second, str(same))
    assert files(tmp_path) == ["vineyard.tif"]


def test_preview_onto_the_input_with_overwrite_is_refused(tmp_path, model):
    field = small_field(tmp_path)
    before = snapshot(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model, "--preview", field, "--overwrite")
    one_line(res, 2, "--preview", str(field), "input")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("option", ["-o", "--mavlink", "--waypoints"])
def test_an_output_onto_the_input_is_refused(tmp_path, model, option):
    field = small_field(tmp_path)
    before = snapshot(tmp_path)
    args = ["-o", tmp_path / "p.gpkg"] if option != "-o" else []
    res = deepway("plan", field, "--model", model, *args, option, field, "--overwrite")
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("sidecar", [".qml", ".dbf", ".prj", ".cpg", ".shx"])
def test_a_shapefile_output_keeps_an_existing_sidecar(tmp_path, model, sidecar):
    field = small_field(tmp_path)
    mine = tmp_path / f"p{sidecar}"
    mine.write_text("a user's style")
    res = deepway("plan", field, "-o", tmp_path / "p.shp", "--model", model)
    one_line(res, 2, str(mine), "exists", "--overwrite")
    assert mine.read_text() == "a user's style"
    assert not (tmp_path / "p.shp").exists()


EXT = {"--report": ".json", "--mavlink": ".waypoints", "--preview": ".png", "--waypoints": ".geojson"}


@pytest.mark.parametrize("option", list(EXT))
def test_every_output_folder_is_checked_before_planning(tmp_path, model, option):
    """A missing folder of any output: exit 2 before any work (with several rasters the
    per-field names go into the -o folder, so there only --report has a folder of its own)."""
    field = small_field(tmp_path)
    other = small_field(tmp_path, "other.tif")
    missing = tmp_path / "nowhere" / f"x{EXT[option]}"
    runs = [([field], tmp_path / "p.gpkg")] + ([([field, other], tmp_path / "out")] if option == "--report" else [])
    for inputs, out in runs:
        res = deepway("plan", *inputs, "-o", out, "--model", model, option, missing)
        one_line(res, 2, str(missing.parent), "does not exist")
        assert not out.exists() or files(out) == []
    assert not (tmp_path / "p.gpkg").exists()


def test_an_unwritable_report_folder_is_found_before_planning(tmp_path, model, monkeypatch):
    field = small_field(tmp_path)
    locked = tmp_path / "locked"
    locked.mkdir()
    read_only(locked, monkeypatch)
    try:
        res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model, "--report", locked / "r.json")
        one_line(res, 2, str(locked), "not writable")
        assert not (tmp_path / "p.gpkg").exists()
    finally:
        locked.chmod(0o700)


KILLED_WHILE_WRITING = """
import os, signal, sys
from deepway_gis.atomic import atomic_path
with atomic_path(sys.argv[1]) as tmp:
    tmp.write_bytes(b"half a GeoPackage")
    os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_stale_temporary_of_a_killed_run_is_removed_by_the_next_run(tmp_path, model):
    """A run killed (SIGKILL: no cleanup) while writing left its hidden temporary folder."""
    import subprocess
    import sys

    field = small_field(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    killed = subprocess.run([sys.executable, "-c", KILLED_WHILE_WRITING, str(out / "p.gpkg")])
    assert killed.returncode == -9
    assert [n for n in files(out) if n.startswith(".p.gpkg.")], files(out)
    res = deepway("plan", field, "-o", out / "p.gpkg", "--model", model)
    assert res.exit_code == 1, res.output
    assert files(out) == ["p.gpkg"]


def test_a_temporary_of_a_running_process_is_kept(tmp_path, model):
    """Another run writing into the same folder right now: its temporary stays."""
    from deepway_gis.atomic import atomic_path

    field = small_field(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with atomic_path(out / "q.gpkg") as live:
        live.write_bytes(b"being written")
        res = deepway("plan", field, "-o", out / "p.gpkg", "--model", model)
        assert res.exit_code == 1, res.output
        assert live.exists()


def _parcels(tmp_path, field):
    from test_blocks import _parcels_geojson

    from deepway_gis.field.raster import open_field

    return _parcels_geojson(tmp_path, open_field(field), [(0, 0, 240, 200)], [{"id": "A"}])


@pytest.mark.parametrize("option", ["-o", "--waypoints", "--report"])
def test_an_output_onto_the_parcels_file_is_refused(tmp_path, model, option):
    """-o parcels.geojson --fields parcels.geojson --overwrite used to replace the user's
    field boundaries with the plan."""
    field = small_field(tmp_path)
    parcels = _parcels(tmp_path, field)
    before = snapshot(tmp_path)
    args = {"-o": tmp_path / "p.gpkg", option: parcels}
    res = deepway("plan", field, "--fields", parcels, "--model", model, *[str(x) for kv in args.items() for x in kv],
                  "--overwrite")
    one_line(res, 2, option, str(parcels), "is the input")
    assert snapshot(tmp_path) == before


def test_an_output_onto_the_model_or_the_robot_file_is_refused(tmp_path, model):
    field = small_field(tmp_path)
    mine = tmp_path / "model.onnx"
    mine.write_bytes(model.read_bytes())
    robot = tmp_path / "robot.toml"
    robot.write_text("width_m = 0.5\n")
    before = snapshot(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", mine, "--mavlink", mine, "--overwrite")
    one_line(res, 2, "--mavlink", str(mine), "is the input")
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", mine, "--robot", robot, "--nav2", robot,
                  "--overwrite")
    one_line(res, 2, "--nav2", str(robot), "is the input")
    assert snapshot(tmp_path) == before


def test_an_output_onto_the_shipped_model_is_refused(tmp_path, monkeypatch):
    """No --model: the default model is an input too (it was replaced by a mission)."""
    from deepway_gis.detect import onnx

    shipped = tmp_path / "shipped.onnx"
    shipped.write_bytes(b"the shipped model")
    monkeypatch.setattr(onnx, "default_model_path", lambda: shipped)
    field = small_field(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--preview", shipped, "--overwrite")
    one_line(res, 2, "--preview", str(shipped), "is the input")
    assert shipped.read_bytes() == b"the shipped model"


def test_parcels_in_a_file_of_several_layers(tmp_path, model):
    """A GeoPackage of the parcels and other layers (lines, points): its one polygon layer is
    read, without pyogrio's "More than one layer found" warning; two polygon layers: exit 2."""
    import geopandas as gpd

    field = small_field(tmp_path)
    g = gpd.read_file(_parcels(tmp_path, field))
    both = tmp_path / "farm.gpkg"
    g.boundary.to_frame("geometry").to_file(both, layer="fences")
    g.to_file(both, layer="parcels")
    import warnings

    with warnings.catch_warnings(record=True) as caught:  # in this process they reach no stderr
        warnings.simplefilter("always")
        res = deepway("plan", field, "--fields", both, "-o", tmp_path / "p.gpkg", "--model", model, "-q")
    assert res.exit_code == 1 and "Traceback" not in res.output, res.output
    assert not [w for w in caught if "layer" in str(w.message)], [str(w.message) for w in caught]
    g.to_file(both, layer="more")
    res = deepway("plan", field, "--fields", both, "-o", tmp_path / "q.gpkg", "--model", model)
    one_line(res, 2, str(both), "several polygon layers", "parcels", "more")
    assert not (tmp_path / "q.gpkg").exists()


@pytest.mark.parametrize("option", ["-o", "--mavlink", "--report"])
def test_an_output_that_is_a_pipe_is_not_replaced(tmp_path, model, option):
    """--mavlink /dev/null --overwrite (as root) would rename a file onto /dev/null; a named
    pipe stands for it here."""
    field = small_field(tmp_path)
    pipe = tmp_path / "pipe.geojson"
    os.mkfifo(pipe)
    args = {"-o": tmp_path / "p.gpkg", option: pipe}
    res = deepway("plan", field, "--model", model, *[str(x) for kv in args.items() for x in kv], "--overwrite")
    one_line(res, 2, str(pipe), "not a regular file")
    assert not pipe.is_file() and pipe.exists() and not (tmp_path / "p.gpkg").exists()


@pytest.mark.parametrize("option, name, ext", [("--preview", "p.jpg", ".png"), ("--qgc", "m.waypoints", ".plan"),
                                               ("--mavlink", "m.plan", ".waypoints"), ("--nav2", "m.json", ".yaml")])
def test_an_output_named_for_another_format_is_refused_before_planning(tmp_path, model, option, name, ext):
    """A PNG written as p.jpg, or QGroundControl's JSON as m.waypoints, opens as neither
    (a QA review); so is a --format no vector format has, with one raster too."""
    field = small_field(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model, option, tmp_path / name)
    one_line(res, 2, option, name, ext)
    assert files(tmp_path) == ["vineyard.tif"]


def test_an_unknown_format_and_a_vector_file_for_several_rasters_are_refused(tmp_path, model):
    field = small_field(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model, "--format", "xyz")
    one_line(res, 2, "--format", "xyz")
    res = deepway("plan", field, field, "-o", tmp_path / "one.geojson", "--model", model)
    one_line(res, 2, "-o must name a folder", "one.geojson")
    assert files(tmp_path) == ["vineyard.tif"]


HELD_SIGNAL = """
import os, signal, sys, tempfile, time
from pathlib import Path
import numpy  # its OpenBLAS threads: a signal may go to one of them
from deepway_gis import atomic

d = Path(sys.argv[1])
where = sys.argv[2]
calls = []
if where == "renames":
    orig = atomic._replace
    def replace_then_signal(tmp, target, overwrite):
        orig(tmp, target, overwrite)
        calls.append(target.name)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C as the first rename is done
            time.sleep(0.05)
    atomic._replace = replace_then_signal
else:
    orig = tempfile.mkdtemp
    def mkdtemp_then_signal(*a, **k):
        out = orig(*a, **k)
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C as the temporary folder is made
        time.sleep(0.05)
        return out
    atomic.tempfile.mkdtemp = mkdtemp_then_signal
try:
    with atomic.all_or_nothing():
        for n in ("a.txt", "b.txt", "c.txt"):
            atomic.write_text(d / n, n)
    print("no interrupt")
except KeyboardInterrupt:
    print("interrupted")
print(" ".join(sorted(p.name for p in d.iterdir())))
"""


@pytest.mark.parametrize("where", ["renames", "mkdtemp"])
def test_a_signal_held_while_outputs_are_renamed_waits_for_the_block(tmp_path, where):
    """Signals were "held" by blocking them in the main thread only: the kernel gave a Ctrl-C
    to another thread (numpy's OpenBLAS), and Python raised it in the main thread mid-block:
    after the first of three renames one output stood alone, and a Ctrl-C as a temporary folder
    was made left the folder (a review). Held now by a handler that records the signal and
    raises it as the block ends: all three outputs, or none, and no temporary folder."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", HELD_SIGNAL, str(tmp_path), where], capture_output=True, text=True,
                         timeout=120, check=False)
    lines = res.stdout.splitlines()
    assert lines[0] == "interrupted", (res.stdout, res.stderr)
    expected = "a.txt b.txt c.txt" if where == "renames" else ""
    assert (lines[1] if len(lines) > 1 else "") == expected, res.stdout
