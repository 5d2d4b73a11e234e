"""Issue 18, numeric and mission options: every value of every option gets exit 0, 1 or 2,
never 3 and never a traceback; a bad value is refused in under a second, before any work,
with one line that names the option.

The bad values are given with the shipped model and the sample field (planning it takes
several seconds here), so an answer within a second shows that no planning happened.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hostile import a_line, deepway, files, one_line, path_geojson, small_field
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_plan_cli import tiny_model  # skips this module without onnx

SAMPLE = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"

BAD_PLAN = [
    ("--row-spacing", "nan"), ("--row-spacing", "inf"), ("--row-spacing", "-inf"), ("--row-spacing", "0"),
    ("--clearance", "nan"), ("--clearance", "inf"), ("--clearance", "-1"),
    ("--tolerance", "nan"), ("--tolerance", "-5"), ("--tolerance", "inf"),
    ("--astar-weight", "nan"), ("--astar-weight", "inf"), ("--astar-weight", "-1"), ("--astar-weight", "0"),
    ("--conf-threshold", "nan"), ("--conf-threshold", "1.5"),
    ("--altitude", "nan"), ("--altitude", "inf"),
    ("--speed", "0"), ("--speed", "-1"), ("--speed", "nan"), ("--speed", "inf"),
    ("--vehicle", "boat"),
    # finite but absurd: --tolerance 1e300 was refused as "simplify" after the planning,
    # --turning-radius 1e6 grew to 7 GB (1e300: exit 3), --max-gap 40000 was exit 3 (1e30 a segfault)
    ("--tolerance", "1e300"), ("--turning-radius", "1e6"), ("--turning-radius", "1e300"),
    ("--max-gap", "40000"), ("--max-gap", "1e30"), ("--robot-width", "23244361"), ("--margin", "1e6"),
]


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return tiny_model(tmp_path_factory.mktemp("model") / "tiny.onnx")


@pytest.fixture(scope="module", autouse=True)
def warm():
    """Import the CLI's modules once, so the timings below measure the command only."""
    deepway("plan", SAMPLE, "-o", "/nonexistent/x.gpkg", "--speed", "0")


@pytest.mark.parametrize("option, value", BAD_PLAN, ids=[f"{o}={v}" for o, v in BAD_PLAN])
def test_a_bad_plan_option_is_refused_at_once(tmp_path, option, value):
    out = tmp_path / "out"
    out.mkdir()
    t0 = time.perf_counter()
    res = deepway("plan", SAMPLE, "-o", out / "p.gpkg", "--mavlink", out / "m.waypoints", option, value)
    seconds = time.perf_counter() - t0
    one_line(res, 2, option)
    assert seconds < 1.0, f"refused after {seconds:.1f} s: validated after some work"
    assert files(out) == []


@pytest.mark.parametrize("args", [["--turn-speed", "1"], ["--speed", "1", "--turn-speed", "nan"],
                                  ["--speed", "1", "--turn-speed", "0"], ["--speed", "1", "--turn-speed", "1e9"]],
                         ids=["no-speed", "nan", "zero", "huge"])
def test_a_bad_turn_speed_is_refused_before_planning(tmp_path, args):
    """--turn-speed was checked only when the mission was written, after the planning."""
    t0 = time.perf_counter()
    res = deepway("plan", SAMPLE, "-o", tmp_path / "p.gpkg", "--mavlink", tmp_path / "m.waypoints", *args)
    assert time.perf_counter() - t0 < 1.0
    one_line(res, 2, "--turn-speed")
    assert files(tmp_path) == []


def test_a_copter_without_altitude_is_refused_before_planning(tmp_path):
    t0 = time.perf_counter()
    res = deepway("plan", SAMPLE, "-o", tmp_path / "p.gpkg", "--mavlink", tmp_path / "m.waypoints",
                  "--vehicle", "copter")
    assert time.perf_counter() - t0 < 1.0
    one_line(res, 2, "--altitude")
    assert not (tmp_path / "p.gpkg").exists()


@pytest.mark.parametrize("option, value", [("--simplify", "nan"), ("--simplify", "-5"), ("--altitude", "nan"),
                                           ("--speed", "0"), ("--speed", "nan"), ("--vehicle", "boat")])
def test_a_bad_export_option_is_refused(tmp_path, option, value):
    path = path_geojson(tmp_path / "p.geojson", [a_line()])
    res = deepway("export", path, "--mavlink", tmp_path / "m.waypoints", option, value)
    one_line(res, 2, option)
    assert files(tmp_path) == ["p.geojson"]


def test_simplify_nan_is_not_a_mission_of_lane_ends(tmp_path):
    """The issue's case: --simplify nan used to cut the mission to its lane ends, exit 0."""
    path = path_geojson(tmp_path / "p.geojson", [a_line(n=40)])
    res = deepway("export", path, "--mavlink", tmp_path / "m.waypoints", "--simplify", "nan")
    assert res.exit_code == 2 and not (tmp_path / "m.waypoints").exists()


NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "-nan", "inf", "-inf", "1e309", "-0", "0", "1e-320", "1e300", "-1e300"]),
    st.integers(-10**30, 10**30).map(str),
)
PLAN_OPTIONS = ["--row-spacing", "--clearance", "--conf-threshold", "--astar-weight", "--altitude", "--speed",
                "--tolerance", "--workers", "--max-gap", "--headland", "--threshold", "--rows-value", "--max-items",
                "--robot-width", "--margin", "--turning-radius", "--turn-speed"]
EXPORT_OPTIONS = ["--altitude", "--speed", "--simplify"]


def _property(res, seconds: float) -> None:
    assert res.exit_code in (0, 1, 2), (res.exit_code, res.output)
    assert "Traceback" not in res.output and "internal error" not in res.output, res.output
    if res.exit_code == 2:
        assert seconds < 1.0, f"exit 2 after {seconds:.1f} s"


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(PLAN_OPTIONS), value=NUMBERS)
def test_every_plan_option_value_is_exit_0_1_or_2(tmp_path_factory, model, option, value):
    folder = tmp_path_factory.mktemp("prop")
    field = small_field(folder)
    t0 = time.perf_counter()
    speed = ["--speed", "1"] if option == "--turn-speed" else []
    res = deepway("plan", field, "-o", folder / "p.gpkg", "--mavlink", folder / "m.waypoints", "--model", model,
                  "--workers", "1", *speed, option, value) if option != "--workers" else \
        deepway("plan", field, "-o", folder / "p.gpkg", "--model", model, option, value)
    _property(res, time.perf_counter() - t0)


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(EXPORT_OPTIONS), value=NUMBERS, copter=st.booleans())
def test_every_export_option_value_is_exit_0_1_or_2(tmp_path_factory, option, value, copter):
    folder = tmp_path_factory.mktemp("prop")
    path = path_geojson(folder / "p.geojson", [a_line()])
    vehicle = ["--vehicle", "copter", "--altitude", "5"] if copter and option != "--altitude" else []
    t0 = time.perf_counter()
    res = deepway("export", path, "--mavlink", folder / "m.waypoints", "--qgc", folder / "m.plan",
                  "--nav2", folder / "m.yaml", *vehicle, option, value)
    _property(res, time.perf_counter() - t0)


@pytest.mark.parametrize("option, value", [("--gsd", "nan"), ("--gsd", "-1"), ("--gsd", "inf"), ("--workers", "0")])
def test_a_bad_synth_option_is_refused_before_any_field(tmp_path, option, value):
    """--gsd nan used to write GeoTIFFs with a NaN transform, exit 0; --gsd -1 failed after
    a hundred fields."""
    res = deepway("synth", tmp_path / "set", "--n", "2", "--geotiff", "-q", option, value)
    one_line(res, 2, option)
    assert not (tmp_path / "set").exists()


def test_a_missing_model_is_refused_before_any_field(tmp_path):
    """In a batch it used to fail every field, one after the other, exit 1."""
    a, b = small_field(tmp_path, "a.tif"), small_field(tmp_path, "b.tif")
    t0 = time.perf_counter()
    res = deepway("plan", a, b, "-o", tmp_path / "out", "--model", tmp_path / "nope.onnx")
    assert time.perf_counter() - t0 < 1.0
    one_line(res, 2, str(tmp_path / "nope.onnx"), "not found")
    assert not (tmp_path / "out").exists()


NO_PIPELINE = """
import sys
from typer.testing import CliRunner
from deepway_gis.cli.app import app
res = CliRunner().invoke(app, sys.argv[1:])
heavy = [m for m in ("deepway_gis.pipeline", "deepway_gis.batch", "numba", "shapely") if m in sys.modules]
print(res.exit_code, heavy)
"""


@pytest.mark.parametrize("args", [["plan", str(SAMPLE), "-o", "p.gpkg", "--speed", "nan"],
                                  ["plan", str(SAMPLE), "-o", "p.gpkg", "--robot-width", "-1"],
                                  ["plan", str(SAMPLE), "-o", "p.gpkg", "--turn-speed", "1"],
                                  ["export", "p.geojson", "--mavlink", "m.waypoints", "--simplify", "nan"],
                                  ["plan", "missing.tif", "-o", "p.gpkg"]],
                         ids=["plan-speed", "plan-robot-width", "plan-turn-speed", "export-simplify", "plan-missing"])
def test_a_bad_option_is_refused_before_the_pipeline_is_imported(tmp_path, args):
    """A fresh ``deepway`` process refuses a bad value without importing the pipeline (numba,
    shapely, ...: about a second before any check ran), so the real command answers at once."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", NO_PIPELINE, *args], capture_output=True, text=True, cwd=tmp_path,
                         timeout=60, check=False)
    assert res.stdout.split(None, 1) == ["2", "[]\n"], (res.stdout, res.stderr)


def test_a_robot_file_with_an_absurd_turning_radius_is_refused(tmp_path):
    robot = tmp_path / "robot.toml"
    robot.write_text("turning_radius_m = 1e9\n")
    res = deepway("plan", SAMPLE, "-o", tmp_path / "p.gpkg", "--robot", robot)
    one_line(res, 2, str(robot), "turning_radius_m", "at most 50 m")
    assert files(tmp_path) == ["robot.toml"]


def test_bridging_a_gap_longer_than_the_mask_is_bounded():
    """The library's bridge_gaps, given any length, closes with a line no longer than the mask's
    diagonal (OpenCV allocated 27 GB for 40,000 px, and crashed beyond)."""
    import numpy as np

    from deepway_gis.rows.gaps import bridge_gaps

    m = np.zeros((60, 80), bool)
    m[20:22, 5:30] = m[20:22, 40:75] = True
    t0 = time.perf_counter()
    out = bridge_gaps(m, 1e30, 12.0)
    assert time.perf_counter() - t0 < 2.0
    assert out.shape == m.shape and (out >= m).all()


def test_a_clearance_beyond_the_kernels_radius_leaves_the_lanes_out():
    """drivable_areas with a clearance far beyond clearance.MAX_RADIUS (a library caller's
    robot, not bounded by the CLI) measures the distance itself: nothing is drivable, no
    IndexError from the kernel's float32 thresholds."""
    import numpy as np

    from deepway_gis.vehicle.turns import drivable_areas

    rows = np.zeros((50, 60), bool)
    rows[10:12, :] = True
    huge, small = drivable_areas(rows, [1e7, 1.0], factor=2)
    assert not huge.fine.any() and small.fine.any()


def test_synth_into_a_folder_that_cannot_be_created_is_exit_2(tmp_path):
    """deepway synth ro/set (a read-only folder, or a file's name as the parent) was exit 3."""
    (tmp_path / "file").write_text("not a folder")
    res = deepway("synth", tmp_path / "file" / "set", "--n", "2", "-q")
    one_line(res, 2, str(tmp_path / "file" / "set"), "cannot create")


def test_a_row_spacing_beyond_the_resampling_is_refused_once_for_the_raster(tmp_path):
    """--row-spacing 0.3 on a field of several blocks gave one error a block (23 on the sample
    field) and exit 1 (a QA review): it is one error for the raster, exit 2, before any block."""
    from hostile import deepway, one_line

    field = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"
    res = deepway("plan", field, "-o", tmp_path / "o.geojson", "--row-spacing", "0.3")
    one_line(res, 2, "--row-spacing 0.3", "refusing to upsample")
    assert not (tmp_path / "o.geojson").exists()


@pytest.mark.parametrize("args", [("--help",), ("evaluate", "--help"), ("plan", "--help")])
def test_output_into_a_closed_pipe_is_no_traceback(args):
    """``deepway evaluate --help | head -1`` printed two tracebacks: Typer's broken-pipe exit
    met our ``except click.Abort``, a name its own click no longer has (AttributeError)."""
    import subprocess

    from hostile import deepway_exe

    proc = subprocess.Popen([deepway_exe(), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.read(1)
    proc.stdout.close()  # the reader went away, as head does
    err = proc.stderr.read().decode()
    proc.wait(timeout=60)
    assert "Traceback" not in err and "Error" not in err, err
    assert proc.returncode in (0, 1)
