"""The QGIS plugin: install/uninstall, the runner, and (when Debian's QGIS is installed) the
styled outputs in PyQGIS and the Processing algorithms through ``qgis_process.bin``.

PyQGIS belongs to the system Python (/usr/bin/python3), not to deepway's environment, so QGIS
checks run as subprocesses. Without QGIS those tests are skipped with the reason.
"""

from __future__ import annotations

from rowfields import SAMPLE_LEFT_OUT, SAMPLE_PLANNED

import json
import os
import shutil
import subprocess
import sys
import textwrap
from functools import cache
from pathlib import Path

import pytest
from typer.testing import CliRunner

import deepway_gis
from deepway_gis.cli.app import app
from deepway_gis.qgis_install import PLUGIN_SOURCE, set_ini_value
from deepway_gis.export.styles import WAYPOINT_CATEGORY
from deepway_gis.qgis_plugin import runner
from test_styles import GROUPS, N_WAYPOINTS, sample_lane_ends, write_sample_layers

REPO = Path(__file__).resolve().parents[1]
SYSTEM_PYTHON = "/usr/bin/python3"
QGIS_PROCESS = "qgis_process.bin"
DEEPWAY = str(Path(sys.executable).with_name("deepway"))
QGIS_TIMEOUT_S = 120


@cache
def _has_pyqgis() -> bool:
    if not Path(SYSTEM_PYTHON).is_file():
        return False
    probe = subprocess.run([SYSTEM_PYTHON, "-c", "import qgis.core"], check=False, capture_output=True,
                           env=_clean_env())
    return probe.returncode == 0


def _clean_env() -> dict[str, str]:
    """This environment without deepway's virtual environment, for QGIS's Python.

    Besides the variables, a virtual environment's bin folder must leave PATH: QGIS's
    embedded Python finds ``python3`` there, reads the ``pyvenv.cfg`` beside it and takes
    that environment's standard library, where SIP does not load (seen in CI, where the venv
    is activated)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if p and not (Path(p).parent / "pyvenv.cfg").exists())
    return env


needs_pyqgis = pytest.mark.skipif(not _has_pyqgis(),
                                  reason="PyQGIS is not installed (apt-get install python3-qgis)")
needs_qgis_process = pytest.mark.skipif(
    not (_has_pyqgis() and shutil.which(QGIS_PROCESS)),
    reason="qgis_process.bin is not installed (apt-get install qgis)")


# --- install / uninstall (no QGIS needed) -------------------------------------------------

def test_install_and_uninstall(tmp_path):
    qgis_dir = tmp_path / "QGIS3"
    ini = qgis_dir / "profiles" / "work" / "QGIS" / "QGIS3.ini"
    ini.parent.mkdir(parents=True)
    ini.write_text("[General]\nlocale=it\n\n[PythonPlugins]\nprocessing=true\n\n[Processing]\n"
                   "Configuration\\DEEPWAY_EXECUTABLE=/old/deepway\n")  # saved by QGIS's options
    cli = CliRunner()

    for _ in range(2):  # installing again replaces the copy
        done = cli.invoke(app, ["qgis", "install", "--profile", "work", "--qgis-dir",
                                str(qgis_dir), "--executable", DEEPWAY])
        assert done.exit_code == 0, done.output
    plugin = qgis_dir / "profiles" / "work" / "python" / "plugins" / "deepway"
    assert (plugin / "metadata.txt").is_file() and (plugin / "__init__.py").is_file()
    assert not (plugin / "__pycache__").exists()
    assert json.loads((plugin / "config.json").read_text()) == {"executable": DEEPWAY}
    assert runner.installed_executable(plugin) == DEEPWAY
    # the recorded command wins (the [Processing] section left empty is removed)
    assert ini.read_text() == "[General]\nlocale=it\n\n[PythonPlugins]\ndeepway=true\nprocessing=true\n"
    assert sorted(p.name for p in plugin.parent.iterdir()) == ["deepway"]  # no staging left

    done = cli.invoke(app, ["qgis", "uninstall", "--profile", "work", "--qgis-dir", str(qgis_dir)])
    assert done.exit_code == 0 and "removed" in done.output
    assert not plugin.exists()
    assert ini.read_text() == "[General]\nlocale=it\n\n[PythonPlugins]\nprocessing=true\n"
    done = cli.invoke(app, ["qgis", "uninstall", "--profile", "work", "--qgis-dir", str(qgis_dir)])
    assert done.exit_code == 0 and "not installed" in done.output
    # the plugin folder removed by hand: uninstall still drops its key, and an empty section
    ini.write_text("[General]\nlocale=it\n\n[PythonPlugins]\ndeepway=true\n")
    done = cli.invoke(app, ["qgis", "uninstall", "--profile", "work", "--qgis-dir", str(qgis_dir)])
    assert done.exit_code == 0 and ini.read_text() == "[General]\nlocale=it\n"


def test_install_refuses_bad_profile_and_executable(tmp_path):
    cli = CliRunner()
    bad = cli.invoke(app, ["qgis", "install", "--profile", "../x", "--qgis-dir", str(tmp_path)])
    assert bad.exit_code == 2 and "bad QGIS profile name" in bad.output
    missing = cli.invoke(app, ["qgis", "install", "--qgis-dir", str(tmp_path),
                               "--executable", str(tmp_path / "nope")])
    assert missing.exit_code == 2 and "does not exist" in missing.output
    unknown = cli.invoke(app, ["qgis", "install", "--profile", "wrok", "--qgis-dir", str(tmp_path)])
    assert unknown.exit_code == 2 and "no QGIS profile 'wrok'" in unknown.output
    # any executable was recorded, /bin/true included, and the plugin failed in QGIS (a QA review)
    other = _script(tmp_path / "other", "print('something else 1.0')")
    wrong = cli.invoke(app, ["qgis", "install", "--qgis-dir", str(tmp_path), "--executable", other])
    assert wrong.exit_code == 2 and "is not a deepway command" in wrong.output, wrong.output
    assert not (tmp_path / "profiles").exists()


def test_install_into_a_settings_folder_without_profiles_warns(tmp_path):
    """A mistyped --qgis-dir was created and installed into without a word (a QA review)."""
    cli = CliRunner()
    done = cli.invoke(app, ["qgis", "install", "--qgis-dir", str(tmp_path / "QGIS4"), "--executable", DEEPWAY])
    assert done.exit_code == 0, done.output
    assert "held no QGIS profiles" in done.output and (tmp_path / "QGIS4" / "profiles" / "default").is_dir()
    again = cli.invoke(app, ["qgis", "install", "--qgis-dir", str(tmp_path / "QGIS4"), "--executable", DEEPWAY])
    assert again.exit_code == 0 and "held no QGIS profiles" not in again.output


def test_ini_edits():
    assert set_ini_value("", "PythonPlugins", "deepway", "true") == "[PythonPlugins]\ndeepway=true\n"
    assert set_ini_value("[A]\nb=1", "B", "c", "2") == "[A]\nb=1\n\n[B]\nc=2\n"
    assert set_ini_value("[A]\nb=1\nc=2\n[B]\nb=3\n", "A", "b", None) == "[A]\nc=2\n[B]\nb=3\n"


def test_plugin_metadata_matches_package():
    meta = (PLUGIN_SOURCE / "metadata.txt").read_text()
    assert f"\nversion={deepway_gis.__version__}\n" in meta
    assert "\nhasProcessingProvider=yes\n" in meta
    assert (PLUGIN_SOURCE / "icon.svg").is_file()


# What plugins.qgis.org requires of metadata.txt: PLUGIN_REQUIRED_METADATA in its validator
# (github.com/qgis/QGIS-Django, qgis-app/plugins/validator.py); the PyQGIS cookbook's table
# (docs.qgis.org, pyqgis_developer_cookbook/plugins/plugins.html) marks the same but tracker.
QGIS_REPOSITORY_REQUIRED = ("name", "description", "version", "qgisMinimumVersion", "author", "email", "about",
                            "tracker", "repository")
NOT_KNOWN_YET = ("email", "tracker", "repository")  # the project has no public address yet


def _metadata() -> dict[str, str]:
    import configparser

    parser = configparser.ConfigParser(interpolation=None)
    parser.optionxform = str  # keys keep their case (qgisMinimumVersion)
    parser.read(PLUGIN_SOURCE / "metadata.txt", encoding="utf-8")
    return dict(parser.items("general"))


def test_plugin_metadata_has_what_the_plugin_repository_requires():
    meta = _metadata()
    for key in QGIS_REPOSITORY_REQUIRED:
        if key not in NOT_KNOWN_YET:
            assert meta.get(key, "").strip(), key
    assert meta["qgisMinimumVersion"] == "3.22"
    assert "<" not in meta["description"] + meta["about"]  # no HTML allowed
    assert meta["experimental"] in ("True", "False") and (PLUGIN_SOURCE / meta["icon"]).is_file()


@pytest.mark.xfail(strict=True, reason="metadata.txt has no email, tracker or repository: the project has no "
                   "public repository or contact address yet; plugins.qgis.org refuses an upload without them")
def test_plugin_metadata_has_a_contact_and_repository():
    meta = _metadata()
    assert all(meta.get(key, "").startswith(("http", "mailto")) or "@" in meta.get(key, "") for key in NOT_KNOWN_YET)


# --- the runner (plain Python, the same code QGIS runs) ------------------------------------

def test_command_lines():
    assert runner.plan_args("f.tif", "o.gpkg", mavlink="m.waypoints", row_spacing=2.5,
                            conf_threshold=0.8, invert=True) == [
        "plan", "f.tif", "-o", "o.gpkg", "--invert", "--mavlink", "m.waypoints", "--row-spacing", "2.5",
        "--conf-threshold", "0.8", "--overwrite"]
    assert runner.plan_args("f.tif", "o.gpkg", robot="r.toml", robot_width=1.0, margin=0.1, clearance=0.6,
                            turning_radius=1.5, reverse=True, headland=2.0, tolerance=0.1,
                            planner="vehicle") == [
        "plan", "f.tif", "-o", "o.gpkg", "--reverse", "--clearance", "0.6", "--robot", "r.toml",
        "--robot-width", "1.0", "--margin", "0.1", "--turning-radius", "1.5", "--headland", "2.0",
        "--tolerance", "0.1", "--planner", "vehicle", "--overwrite"]
    assert runner.plan_args("f.tif", "o.gpkg", reverse=False)[4] == "--no-reverse"
    assert "--reverse" not in runner.plan_args("f.tif", "o.gpkg", reverse=None)
    assert runner.export_args("p.gpkg", nav2="w.yaml", altitude=2.0, speed=None) == [
        "export", "p.gpkg", "--nav2", "w.yaml", "--altitude", "2.0", "--overwrite"]


def test_progress_and_error_lines():
    assert runner.progress_of("detect ━━━━ 42% 0:00:01") == 42.0
    assert runner.progress_of("detect: tile 3/4") == 75.0
    assert runner.progress_of("read /data/2024/05/field.tif, 0/0 lanes") is None
    failed = runner.RunResult(2, ("planning", "deepway: error: f.tif is not a mask"))
    assert runner.error_message(failed) == "f.tif is not a mask"
    assert runner.error_message(runner.RunResult(3, ("Segmentation fault",))) == (
        "deepway exited with status 3: Segmentation fault")


def test_progress_bar_shown_once_per_stage():
    progress = runner.ProgressFilter()
    seen = [progress(line) for line in (
        "detect \u2501\u2501\u2501\u2578  40% 0:00:02", "detect \u2501\u2501\u2501\u2501\u2501  80% 0:00:01",
        "detect: tile 3/4", "detect: tile 4/4", "row spacing 2.97 m", "plan \u2501 10%")]
    assert seen == [(40.0, "detect 40% 0:00:02"), (80.0, None), (75.0, "detect: tile 3/4"),
                    (100.0, None), (None, "row spacing 2.97 m"), (10.0, "plan 10%")]
    assert "FORCE_COLOR" in runner.child_env() and runner.child_env()["NO_COLOR"] == "1"


def _script(path: Path, body: str) -> str:
    path.write_text(f"#!{sys.executable}\n" + textwrap.dedent(body))
    path.chmod(0o755)
    return str(path)


def test_run_streams_lines_and_returns_status(tmp_path):
    exe = _script(tmp_path / "fake", """
        import sys, time
        for p in (10, 60):
            print(f"\\x1b[?25l\\r\\x1b[2Kwork \\u2501\\u2501 {p}%", end="", flush=True)
            time.sleep(0.05)
        print()
        print("deepway: error: bad field", file=sys.stderr)
        sys.exit(2)
    """)
    seen = []
    result = runner.run_deepway(exe, [], seen.append)
    assert seen == ["work \u2501\u2501 10%", "work \u2501\u2501 60%", "deepway: error: bad field"]
    assert result.returncode == 2 and runner.error_message(result) == "bad field"


def test_run_cancel_interrupts(tmp_path):
    exe = _script(tmp_path / "slow", """
        import time
        print("started", flush=True)
        try:
            time.sleep(30)
        except KeyboardInterrupt:
            print("interrupted", flush=True)
    """)
    seen = []
    with pytest.raises(runner.DeepwayFailed, match="cancelled"):
        runner.run_deepway(exe, [], seen.append, is_canceled=lambda: bool(seen))


def test_find_executable_order(tmp_path, monkeypatch):
    exe = _script(tmp_path / "deepway", "print('hi')\n")
    monkeypatch.setenv(runner.ENV_EXECUTABLE, exe)
    assert runner.find_executable("/somewhere/else") == exe
    monkeypatch.delenv(runner.ENV_EXECUTABLE)
    assert runner.find_executable(exe) == exe
    with pytest.raises(runner.DeepwayFailed, match="not executable"):
        runner.find_executable(str(tmp_path / "missing"))
    monkeypatch.setenv("PATH", str(tmp_path))
    assert runner.find_executable("") == exe
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    with pytest.raises(runner.DeepwayFailed, match="cannot find the deepway command"):
        runner.find_executable("")


def test_child_env_drops_qgis_paths(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", "/usr/share/qgis/python")
    monkeypatch.setenv("PROJ_LIB", "/usr/share/proj")
    env = runner.child_env()
    assert "PYTHONPATH" not in env and "PROJ_LIB" not in env
    assert env["PYTHONUNBUFFERED"] == "1"


# --- PyQGIS --------------------------------------------------------------------------------

_PYQGIS_PRELUDE = """
import json, sys
from qgis.core import QgsApplication, QgsVectorLayer

def describe(uri):
    layer = QgsVectorLayer(uri, "layer", "ogr")
    info = {"valid": layer.isValid(), "crs": layer.crs().authid(), "count": layer.featureCount()}
    if not layer.isValid():
        return info
    renderer = layer.renderer()
    info["renderer"] = renderer.type()
    info["labels"] = layer.fields().lookupField("order") >= 0 and layer.labelsEnabled() and (
        layer.labeling().settings().fieldName)
    if renderer.type() == "categorizedSymbol":
        info["attr"] = renderer.classAttribute()
        info["categories"] = [c.value() for c in renderer.categories()]
        # each feature's category as QGIS evaluates the renderer's expression
        from qgis.core import QgsExpression, QgsExpressionContext, QgsExpressionContextUtils
        expr = QgsExpression(renderer.classAttribute())
        ctx = QgsExpressionContext(QgsExpressionContextUtils.globalProjectLayerScopes(layer))
        counts = {}
        for feature in layer.getFeatures():
            ctx.setFeature(feature)
            value = str(expr.evaluate(ctx))
            counts[value] = counts.get(value, 0) + 1
        info["category_counts"] = counts
    if renderer.type() == "singleSymbol":
        symbol = renderer.symbol()
        info["symbol_layers"] = [
            symbol.symbolLayer(i).layerType() + (
                ":" + symbol.symbolLayer(i).subSymbol().symbolLayer(0).properties()["name"]
                if symbol.symbolLayer(i).subSymbol() else "")
            for i in range(symbol.symbolLayerCount())]
        info["line_style"] = symbol.symbolLayer(0).properties().get("line_style")
        info["color"] = symbol.symbolLayer(0).properties().get("line_color")
    return info

app = QgsApplication([], False)
app.initQgis()
result = check(*sys.argv[1:])
print("RESULT " + json.dumps(result), flush=True)
app.exitQgis()
"""


def _qgis_env(home: Path, **extra: str) -> dict[str, str]:
    run_dir = home / "run"
    run_dir.mkdir(parents=True, exist_ok=True)
    run_dir.chmod(0o700)
    env = _clean_env()
    env.update(QT_QPA_PLATFORM="offscreen", HOME=str(home), XDG_RUNTIME_DIR=str(run_dir),
               XDG_DATA_HOME=str(home / ".local" / "share"), **extra)
    return env


def _pyqgis(tmp_path: Path, check: str, *args: str, env: dict[str, str] | None = None):
    """Run ``check(*args)`` (a function's source) in QGIS's Python; return what it returned.

    ``check`` keeps its layers local, so they are gone before ``exitQgis()``."""
    script = tmp_path / "pyqgis_check.py"
    script.write_text(textwrap.dedent(check) + _PYQGIS_PRELUDE)
    done = subprocess.run([SYSTEM_PYTHON, str(script), *args], check=False, capture_output=True, text=True,
                          env=env or _qgis_env(tmp_path / "home"), timeout=QGIS_TIMEOUT_S)
    lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    assert done.returncode == 0 and lines, done.stdout + done.stderr
    return json.loads(lines[-1][len("RESULT "):])


_DESCRIBE_ALL = """
def check(*uris):
    return [describe(uri) for uri in uris]
"""


def _assert_styled(path_info: dict, waypoint_info: dict, n_waypoints: int) -> None:
    assert path_info["valid"] and waypoint_info["valid"]
    assert path_info["crs"] == waypoint_info["crs"] == "EPSG:4326"
    assert path_info["count"] >= 1 and waypoint_info["count"] == n_waypoints
    assert path_info["symbol_layers"] == ["SimpleLine", "MarkerLine:filled_arrowhead"]
    assert waypoint_info["renderer"] == "categorizedSymbol"
    assert waypoint_info["attr"] == WAYPOINT_CATEGORY and waypoint_info["categories"] == ["A", "B", "left out"]
    counts = waypoint_info["category_counts"]
    assert set(counts) <= {"A", "B", "left out"} and sum(counts.values()) == n_waypoints, counts
    if n_waypoints == N_WAYPOINTS + 2:  # ``_sample_plan``'s: two ends of a lane left out
        assert counts["left out"] == 2, counts
    assert waypoint_info["labels"] == "order"


@needs_pyqgis
@pytest.mark.qgis
@pytest.mark.filterwarnings("ignore:Column names longer", "ignore:Normalized/laundered")
def test_styled_layers_open_styled_in_qgis(tmp_path):
    uris = []
    for fmt in ("gpkg", "geojson", "shp"):
        sample = write_sample_layers(tmp_path / f"field_{fmt}", fmt)
        uris += [sample["path"], sample["waypoints"]]
    infos = _pyqgis(tmp_path, _DESCRIBE_ALL, *uris)
    for i in range(0, len(infos), 2):
        _assert_styled(infos[i], infos[i + 1], N_WAYPOINTS)


def _render(tmp_path: Path, layers: list[str], *options: str):
    """Run render.py in QGIS's Python; returns (its stdout, the PNG as a BGR array)."""
    import cv2

    out = tmp_path / "render.png"
    done = subprocess.run([SYSTEM_PYTHON, str(PLUGIN_SOURCE / "render.py"), *options, str(out),
                           *layers], check=False, capture_output=True, text=True,
                          env=_qgis_env(tmp_path / "home"), timeout=QGIS_TIMEOUT_S)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout, cv2.imread(str(out))


@needs_pyqgis
@pytest.mark.qgis
def test_render_png(tmp_path):
    sample = write_sample_layers(tmp_path / "field")
    said, image = _render(tmp_path, [sample["waypoints"], sample["path"]])
    assert "renderer=categorizedSymbol" in said
    assert image.shape == (900, 1200, 3)
    b, g, r = (image[..., i].astype(int) for i in range(3))
    assert ((r > 180) & (g < 80) & (b < 80)).sum() > 500  # the red path and its arrows


@needs_pyqgis
@pytest.mark.qgis
def test_render_dialog(tmp_path):
    _, image = _render(tmp_path, [_tiny_raster(tmp_path / "field.tif")], "--dialog", "plan")
    assert image.shape == (660, 1200, 3)


# --- the Processing provider in qgis_process -----------------------------------------------

def _fake_deepway(path: Path, error: str = "", lines: bool = False) -> str:
    """A stand-in for deepway: records its arguments, prints progress, writes sample outputs
    (``lines``: with deepway's own writer, the rows, lanes and left_out layers too)."""
    return _script(path, f"""
        import json, sys
        from pathlib import Path
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_styles import write_sample_layers
        args = sys.argv[1:]
        if args == ["--version"]:  # what deepway qgis install asks of the command it records
            print("deepway 0.0-fake")
            sys.exit(0)
        Path({str(path)!r} + ".args.json").write_text(json.dumps(args))
        import time
        from rich.progress import Progress
        with Progress(transient=True) as bar:  # as deepway draws its progress
            task = bar.add_task("planning", total=2)
            bar.advance(task)
            time.sleep(0.4)
            bar.advance(task)
        if {error!r}:
            print("deepway: error: " + {error!r}, file=sys.stderr)
            sys.exit(2)
        if args[0] == "plan" and {lines!r}:
            from deepway_gis.export.vector import write_plans
            from test_styles import sample_plan
            write_plans([sample_plan()], args[args.index("-o") + 1], overwrite=True)
        elif args[0] == "plan":
            write_sample_layers(Path(args[args.index("-o") + 1]).with_suffix(""))
        for flag in ("--mavlink", "--qgc", "--nav2"):
            if flag in args:
                Path(args[args.index(flag) + 1]).write_text("mission\\n")
    """)


@pytest.fixture(scope="module")
def qgis_profile(tmp_path_factory):
    """A QGIS home with the plugin installed by ``deepway qgis install`` (recording a fake
    deepway) and enabled with ``qgis_process.bin plugins enable``."""
    home = tmp_path_factory.mktemp("qgis_home")
    qgis_dir = home / ".local" / "share" / "QGIS" / "QGIS3"
    fake = _fake_deepway(home / "fake_deepway")
    subprocess.run([DEEPWAY, "qgis", "install", "--qgis-dir", str(qgis_dir), "--executable",
                    fake], check=True, capture_output=True)
    env = _qgis_env(home, QGIS_PLUGINPATH=str(qgis_dir / "profiles" / "default" / "python"
                                              / "plugins"))
    enabled = subprocess.run([QGIS_PROCESS, "plugins", "enable", "deepway"], check=False, capture_output=True,
                             text=True, env=env, timeout=QGIS_TIMEOUT_S)
    assert "deepway" in enabled.stdout + enabled.stderr
    return env, fake


def _qgis_process(env, *args):
    return subprocess.run([QGIS_PROCESS, "run", *args], check=False, capture_output=True, text=True, env=env,
                          timeout=QGIS_TIMEOUT_S)


def _tiny_raster(path: Path) -> str:
    import numpy as np
    import rasterio
    from affine import Affine

    mask = np.full((32, 32), 255, np.uint8)
    mask[:, ::8] = 0
    with rasterio.open(path, "w", driver="GTiff", width=32, height=32, count=1, dtype="uint8",
                       crs="EPSG:32632", transform=Affine(0.1, 0, 650_000, 0, -0.1, 5_000_000)) as dst:
        dst.write(mask, 1)
    return str(path)


@needs_qgis_process
@pytest.mark.qgis
def test_qgis_process_plan_runs_the_installed_deepway(qgis_profile, tmp_path):
    env, fake = qgis_profile
    raster = _tiny_raster(tmp_path / "field.tif")
    path, waypoints, wpl = tmp_path / "path.shp", tmp_path / "waypoints.gpkg", tmp_path / "mission.waypoints"
    done = _qgis_process(env, "deepway:plan", f"--INPUT={raster}", f"--PATH={path}", f"--WAYPOINTS={waypoints}",
                         "--ROW_SPACING=2.5", f"--MAVLINK={wpl}", "--INVERT=true")
    assert done.returncode == 0, done.stdout + done.stderr
    args = json.loads(Path(fake + ".args.json").read_text())
    assert args[:3] == ["plan", raster, "-o"] and args[3].endswith(".gpkg")  # a temporary GeoPackage
    assert args[4:] == ["--invert", "--mavlink", str(wpl), "--row-spacing", "2.5", "--overwrite"]
    assert "planning 0%" in done.stdout  # the rich bar, shown once
    assert f"PATH:\t{path}" in done.stdout and f"WAYPOINTS:\t{waypoints}" in done.stdout
    assert wpl.read_text() == "mission\n"
    # any format Processing offers: the layers are copied there (a Shapefile, a GeoPackage)
    path_info, wp_info = _pyqgis(tmp_path, _DESCRIBE_ALL, str(path), str(waypoints))
    assert path_info["valid"] and wp_info["valid"]
    assert (path_info["count"], wp_info["count"]) == (1, N_WAYPOINTS)
    assert path_info["crs"] == wp_info["crs"] == "EPSG:4326"


@needs_qgis_process
@pytest.mark.qgis
def test_qgis_process_export_reports_deepway_errors(qgis_profile, tmp_path):
    env, _ = qgis_profile
    path_layer = write_sample_layers(tmp_path / "planned", "geojson")
    nav2 = tmp_path / "mission.yaml"
    failing = _fake_deepway(tmp_path / "failing", error="planned.geojson holds no path")
    done = _qgis_process({**env, runner.ENV_EXECUTABLE: failing}, "deepway:export",
                         f"--INPUT={path_layer['path']}", f"--WAYPOINTS={path_layer['waypoints']}",
                         f"--NAV2={nav2}", "--ALTITUDE=1.5")
    assert done.returncode != 0
    assert "planned.geojson holds no path" in done.stdout + done.stderr
    assert json.loads(Path(failing + ".args.json").read_text()) == [
        "export", path_layer["path"], "--nav2", str(nav2), "--waypoints", path_layer["waypoints"],
        "--altitude", "1.5", "--overwrite"]


@needs_qgis_process
@pytest.mark.qgis
def test_qgis_process_export_runs_the_real_deepway(qgis_profile, tmp_path):
    env, _ = qgis_profile
    sample = write_sample_layers(tmp_path / "planned", "geojson")
    wpl, plan = tmp_path / "mission.waypoints", tmp_path / "mission.plan"
    done = _qgis_process({**env, runner.ENV_EXECUTABLE: DEEPWAY}, "deepway:export",
                         f"--INPUT={sample['path']}", f"--WAYPOINTS={sample['waypoints']}",
                         f"--MAVLINK={wpl}", f"--QGC={plan}", "--ALTITUDE=1.5", "--SPEED=1.2")
    if "being written" in done.stdout + done.stderr:
        pytest.skip("deepway export is not implemented yet")
    assert done.returncode == 0, done.stdout + done.stderr
    assert wpl.read_text().startswith("QGC WPL 110\n")
    assert json.loads(plan.read_text())["fileType"] == "Plan"


_LOAD_RESULTS = """
def check(plugins, raster, out):
    sys.path[:0] = [plugins, "/usr/share/qgis/python/plugins"]
    from processing.core.Processing import Processing
    Processing.initialize()
    import processing
    from qgis.core import QgsProject
    import deepway
    plugin = deepway.classFactory(None)
    plugin.initProcessing()
    processing.runAndLoadResults("deepway:plan", {"INPUT": raster, "PATH": out, "WAYPOINTS": "memory:"})
    layers = sorted(QgsProject.instance().mapLayers().values(), key=lambda l: l.name())
    found = {l.name(): (l.renderer().type(), l.providerType()) for l in layers}
    del layers
    QgsProject.instance().removeAllMapLayers()
    plugin.unload()
    return found
"""


@needs_qgis_process
@pytest.mark.qgis
def test_processing_loads_outputs_with_their_style(qgis_profile, tmp_path):
    env, _ = qgis_profile
    raster = _tiny_raster(tmp_path / "field.tif")
    found = _pyqgis(tmp_path, _LOAD_RESULTS, env["QGIS_PLUGINPATH"], raster,
                    str(tmp_path / "path.shp"), env=env)
    # a Shapefile and a temporary (memory) layer, each with deepway's style
    assert found == {"Coverage path": ["singleSymbol", "ogr"], "Waypoints": ["categorizedSymbol", "memory"]}


@needs_qgis_process
@pytest.mark.qgis
@pytest.mark.slow
def test_qgis_process_plan_passes_the_vehicle(qgis_profile, tmp_path):
    """Issue 19: the algorithm exposes the vehicle options of issue 17, as deepway plan's."""
    env, fake = qgis_profile
    raster = _tiny_raster(tmp_path / "field.tif")
    robot = tmp_path / "robot.toml"
    robot.write_text("width_m = 1.0\n")
    done = _qgis_process(env, "deepway:plan", f"--INPUT={raster}", f"--PATH={tmp_path / 'path.gpkg'}",
                         "--WAYPOINTS=TEMPORARY_OUTPUT", f"--ROBOT={robot}", "--ROBOT_WIDTH=1.2", "--MARGIN=0.1",
                         "--CLEARANCE=0.7", "--TURNING_RADIUS=1.5", "--REVERSE=1", "--HEADLAND=2",
                         "--TOLERANCE=0.08", "--PLANNER=1")
    assert done.returncode == 0, done.stdout + done.stderr
    args = json.loads(Path(fake + ".args.json").read_text())
    assert args[4:] == ["--reverse", "--clearance", "0.7", "--robot", str(robot), "--robot-width", "1.2",
                        "--margin", "0.1", "--turning-radius", "1.5", "--headland", "2.0", "--tolerance", "0.08",
                        "--planner", "vehicle", "--overwrite"]
    done = _qgis_process(env, "deepway:plan", f"--INPUT={raster}", f"--PATH={tmp_path / 'path2.gpkg'}",
                         "--WAYPOINTS=TEMPORARY_OUTPUT", "--REVERSE=2")
    assert done.returncode == 0, done.stdout + done.stderr
    assert json.loads(Path(fake + ".args.json").read_text())[4:] == ["--no-reverse", "--overwrite"]


_LOAD_LINES = """
def check(plugins, raster, lanes_shp):
    sys.path[:0] = [plugins, "/usr/share/qgis/python/plugins"]
    from processing.core.Processing import Processing
    Processing.initialize()
    import processing
    from qgis.core import QgsProject
    import deepway
    plugin = deepway.classFactory(None)
    plugin.initProcessing()
    processing.runAndLoadResults("deepway:plan", {"INPUT": raster, "PATH": "TEMPORARY_OUTPUT",
        "WAYPOINTS": "TEMPORARY_OUTPUT", "ROWS": "memory:", "LANES": lanes_shp,
        "LEFT_OUT": "TEMPORARY_OUTPUT"})
    found = {}
    for layer in QgsProject.instance().mapLayers().values():
        symbol = layer.renderer().symbol() if layer.renderer().type() == "singleSymbol" else None
        props = symbol.symbolLayer(0).properties() if symbol else {}
        found[layer.name()] = {
            "valid": layer.isValid(), "provider": layer.providerType(), "count": layer.featureCount(),
            "crs": layer.crs().authid(), "renderer": layer.renderer().type(),
            "color": props.get("line_color"), "line_style": props.get("line_style"),
            "width": props.get("line_width"),
            "labels": bool(layer.labelsEnabled()) and layer.labeling().settings().fieldName}
    QgsProject.instance().removeAllMapLayers()
    plugin.unload()
    return found
"""


@needs_qgis_process
@pytest.mark.qgis
@pytest.mark.slow
def test_processing_loads_rows_lanes_and_left_out_styled(qgis_profile, tmp_path):
    """Issue 19: the rows, lanes and left-out layers, as temporary layers and as a Shapefile,
    load valid and styled: rows thin green, lanes dashed with their order, left out red."""
    env, _ = qgis_profile
    fake = _fake_deepway(tmp_path / "fake_lines", lines=True)
    found = _pyqgis(tmp_path, _LOAD_LINES, env["QGIS_PLUGINPATH"], _tiny_raster(tmp_path / "field.tif"),
                    str(tmp_path / "lanes.shp"), env={**env, runner.ENV_EXECUTABLE: fake})
    rows, lanes = found["Rows (centre lines)"], found["Lanes (centre lines, in route order)"]
    left_out = found["Lanes left out (the vehicle cannot drive them)"]
    assert (tmp_path / "lanes.shp").is_file() and lanes["provider"] == "ogr"
    # temporary layers: a memory layer, and Processing's "temporary layer" (a file in its temporary folder)
    assert rows["provider"] == "memory" and left_out["provider"] == "ogr"
    for info, count in ((rows, 2), (lanes, 1), (left_out, 1)):
        assert info["valid"] and info["crs"] == "EPSG:4326" and info["count"] == count
        assert info["renderer"] == "singleSymbol"
    assert rows["color"].startswith("51,160,44") and rows["line_style"] == "solid" and not rows["labels"]
    assert float(rows["width"]) < float(lanes["width"])  # thin
    assert lanes["line_style"] == "dash" and lanes["labels"] == "'lane ' || \"lane_id\""
    assert left_out["color"].startswith("227,26,28") and left_out["line_style"] == "dash"


def _sample_plan():
    """A FieldPlan (the exporter's input) through the sample lane ends."""
    import numpy as np

    from deepway_gis.types import FieldPlan

    ends = sample_lane_ends()
    # and the two detected ends of a fourth lane, left out (grey, no order)
    off = ends[-2:] + [0.0001, 0.0]
    return FieldPlan(name="sample", field_id="sample", path_lonlat=ends, wp_lonlat=ends,
                     wp_order=np.arange(N_WAYPOINTS), wp_group=np.array(GROUPS),
                     wp_lane=np.arange(N_WAYPOINTS) // 2, wp_conf=np.full(N_WAYPOINTS, 0.95),
                     length_m=100.0, lanes_total=4, lanes_planned=3, left_out=["lane 3: closed"],
                     left_out_wp_lonlat=off, left_out_wp_group=np.array(["A", "B"]),
                     left_out_wp_lane=np.array([3, 3]), left_out_wp_conf=np.array([0.9, 0.8]))


def _open_every_format(tmp_path: Path, write) -> None:
    """``write(path_file, waypoints_file or None)`` for each vector format, then QGIS loads
    both layers of each: valid, EPSG:4326, the same counts, and the deepway style applied
    (a GeoPackage always has it; other formats when a .qml sidecar was written)."""
    layers = []
    for ext in ("gpkg", "geojson", "shp", "kml"):
        plan, waypoints = tmp_path / f"plan_{ext}.{ext}", tmp_path / f"waypoints_{ext}.{ext}"
        write(plan, waypoints if ext in ("geojson", "shp") else None)
        uris = _layer_uris(plan, waypoints)
        assert set(uris) == {"path", "waypoints"}, ext
        layers.append((ext, plan, uris))
    infos = _pyqgis(tmp_path, _DESCRIBE_ALL,
                    *[uris[kind] for _, _, uris in layers for kind in ("path", "waypoints")])
    n_waypoints = infos[1]["count"]
    for (ext, plan, _), path_info, wp_info in zip(layers, infos[::2], infos[1::2]):
        assert path_info["valid"] and wp_info["valid"], ext
        assert path_info["crs"] == wp_info["crs"] == "EPSG:4326", ext
        assert path_info["count"] == 1 and wp_info["count"] == n_waypoints >= 2, ext
        if ext == "gpkg" or plan.with_suffix(".qml").exists():
            _assert_styled(path_info, wp_info, n_waypoints)


@needs_pyqgis
@pytest.mark.qgis
def test_every_exported_format_opens_in_qgis(tmp_path):
    """deepway's own writers (deepway_gis.export), with the styles, in every format."""
    from deepway_gis.export.vector import write_plans
    from deepway_gis.export.styles import qml_for, write_gpkg_styles

    def write(plan: Path, waypoints: Path | None) -> None:
        write_plans([_sample_plan()], plan, waypoints)
        if plan.suffix == ".gpkg":
            write_gpkg_styles(plan)
        elif waypoints is not None:
            for file, kind in ((plan, "path"), (waypoints, "waypoints")):
                if not file.with_suffix(".qml").exists():
                    file.with_suffix(".qml").write_text(qml_for(kind))

    _open_every_format(tmp_path, write)


# --- the real deepway plan, when it is there ----------------------------------------------

def _sample_field() -> Path:
    fields = sorted((REPO / "sample_fields").glob("*.tif"))
    if not fields:
        pytest.skip("no sample field in sample_fields/")
    return fields[0]


def _layer_uris(*files: Path) -> dict[str, str]:
    """{"path": uri, "waypoints": uri} from the layers in ``files``, by name (a KML's layers
    have no declared geometry type) or else by geometry type."""
    import pyogrio

    uris = {}
    for file in files:
        if not file.exists():
            continue
        for name, _ in pyogrio.list_layers(file):
            geometry = pyogrio.read_info(file, layer=name)["geometry_type"] or ""
            kind = name if name in ("path", "waypoints") else (
                "path" if "LineString" in geometry else "waypoints" if "Point" in geometry else "")
            if kind:
                uris.setdefault(kind, f"{file}|layername={name}")
    return uris


@needs_qgis_process
@pytest.mark.qgis
def test_qgis_process_plans_a_sample_field(qgis_profile, tmp_path):
    """The acceptance run: the installed plugin, the real deepway plan on a sample field, and
    the GeoPackage opened in PyQGIS with its default style. (Every vector format of the same
    writers is checked in test_every_exported_format_opens_in_qgis.)"""
    env, _ = qgis_profile
    field = REPO / "sample_fields" / "straight_utm32n.tif"  # its narrow lanes are left out (test_rows_layers.py)
    if not field.is_file():
        field = _sample_field()
    # a copy: QGIS writes its statistics beside a raster it reads (f.tif.aux.xml)
    field = Path(shutil.copy(field, tmp_path / field.name))
    out = tmp_path / "planned.gpkg"
    layers = [f"--{key}=ogr:dbname='{out}' table=\"{key.lower()}\" (geom)" for key in ("PATH", "WAYPOINTS")]
    rows, lanes, left_out = tmp_path / "rows.shp", tmp_path / "lanes.geojson", tmp_path / "left_out.shp"
    done = _qgis_process({**env, runner.ENV_EXECUTABLE: DEEPWAY}, "deepway:plan",
                         f"--INPUT={field}", *layers, f"--ROWS={rows}", f"--LANES={lanes}", f"--LEFT_OUT={left_out}")
    said = done.stdout + done.stderr
    if "being written" in said or ("model" in said and "not found" in said):
        pytest.skip("deepway plan cannot run here yet (not implemented, or no model)")
    assert done.returncode == 0, said
    path_info, wp_info, row_info, lane_info = _pyqgis(
        tmp_path, _DESCRIBE_ALL, f"{out}|layername=path", f"{out}|layername=waypoints", str(rows), str(lanes))
    assert path_info["valid"] and path_info["count"] == 1 and wp_info["count"] >= 2
    assert row_info["valid"] and lane_info["valid"] and row_info["count"] > lane_info["count"] > 0
    if field.name == "straight_utm32n.tif":  # the narrow lanes left out: reported in the log, and its layer written
        assert f"planning incomplete ({SAMPLE_PLANNED} of 35 lanes)" in said
        (left_info,) = _pyqgis(tmp_path, _DESCRIBE_ALL, str(left_out))
        assert left_info["valid"] and left_info["count"] == SAMPLE_LEFT_OUT


@needs_pyqgis
@pytest.mark.qgis
def test_rows_and_lanes_layers_open_valid_and_styled(tmp_path):
    """Issue 19: the rows (thin green) and lanes (dashed, labelled by order) layers of a
    GeoPackage, and their Shapefiles with .qml sidecars, load valid and styled in QGIS."""
    from dataclasses import replace

    from deepway_gis.export.vector import write_plans
    from deepway_gis.types import FieldLine

    ends = sample_lane_ends()
    rows = [FieldLine(ends[[0, 1]] + [0, d], {"row_id": k, "block": 1, "length_m": 30.0, "gaps": 0})
            for k, d in enumerate((-1e-5, 1e-5), start=1)]
    lanes = [FieldLine(ends[[0, 1]], {"lane_id": 0, "order": 0, "direction": "AB", "length_m": 30.0,
                                      "width_m": 2.5, "block": 1})]
    plan = replace(_sample_plan(), rows=rows, lanes=lanes)
    write_plans([plan], tmp_path / "p.gpkg")
    write_plans([plan], tmp_path / "p.geojson", rows_out=tmp_path / "rows.shp", lanes_out=tmp_path / "lanes.shp")
    infos = _pyqgis(tmp_path, _DESCRIBE_ALL, f"{tmp_path / 'p.gpkg'}|layername=rows",
                    f"{tmp_path / 'p.gpkg'}|layername=lanes", str(tmp_path / "rows.shp"), str(tmp_path / "lanes.shp"))
    for row_info, lane_info in (infos[:2], infos[2:]):
        assert row_info["valid"] and lane_info["valid"]
        assert row_info["crs"] == lane_info["crs"] == "EPSG:4326"
        assert (row_info["count"], lane_info["count"]) == (2, 1)
        assert row_info["symbol_layers"] == lane_info["symbol_layers"] == ["SimpleLine"]
        assert row_info["line_style"] == "solid" and row_info["color"].startswith("51,160,44")
        assert lane_info["line_style"] == "dash" and lane_info["labels"] == "'lane ' || \"lane_id\""
        assert not row_info["labels"]
