"""What session 19's QA review of the command line found (each test names the fault)."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
import rasterio
from hostile import child_env, cli, deepway, deepway_exe, files, one_line
from rasterio.transform import Affine
from test_plan_cli import tiny_model  # skips this module without onnx

SAMPLE = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"


def _one_line(res: subprocess.CompletedProcess, status: int, *fragments: str) -> None:
    assert res.returncode == status, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith("deepway: error: "), res.stderr
    for f in fragments:
        assert f in res.stderr, (f, res.stderr)


@pytest.mark.parametrize("args", [["plan", str(SAMPLE), "-o", ""], ["plan", "", "-o", "p.gpkg"],
                                  ["export", "p.geojson", "--isoxml", ""], ["plan", str(SAMPLE), "--out="]])
def test_an_empty_argument_is_refused(tmp_path, args):
    """An empty path is "." to Typer: ``plan f.tif -o ""`` wrote ./f.gpkg, and ``export
    --isoxml ""`` its files into the current folder."""
    res = cli(*args, cwd=tmp_path, env=child_env(), timeout=60)
    _one_line(res, 2, "empty")
    assert files(tmp_path) == []


def test_output_to_a_full_device_is_one_line(tmp_path):
    """``deepway info f.tif > /dev/full`` (or --help) printed a traceback ending in OSError, and
    ``export`` (whose line is echoed inside the command's body) said "internal error"."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    path = tmp_path / "p.geojson"
    res = deepway("plan", SAMPLE, "-o", path, "-q")
    assert res.exit_code in (0, 1), res.output
    for args in (["info", str(SAMPLE)], ["plan", "--help"],  # (export echoes inside the command's body)
                 ["export", str(path), "--mavlink", str(tmp_path / "m.waypoints")]):
        _full_device(args)


def _full_device(args):
    with open("/dev/full", "w") as full:
        res = subprocess.run([deepway_exe(), *args], stdout=full, stderr=subprocess.PIPE, text=True, timeout=60,
                             env=child_env(), check=False)
    _one_line(res, 2, "cannot write the output")


@pytest.mark.parametrize("m_per_px", [1e-6, 1e-4])
def test_a_georeference_of_a_few_micrometres_per_px_is_refused_before_any_work(tmp_path, m_per_px):
    """A pixel size of 1e-6 m: 0.3 m of clearance became 300,000 px, a MemoryError of 5.7 TiB
    (exit 3); 1e-4 m ran for minutes."""
    with rasterio.open(SAMPLE) as src:
        profile, data, t = src.profile, src.read(), src.transform
    profile.update(transform=Affine(m_per_px, 0, t.c, 0, -m_per_px, t.f))
    field = tmp_path / "tiny.tif"
    with rasterio.open(field, "w", **profile) as dst:
        dst.write(data)
    t0 = time.perf_counter()
    res = deepway("plan", field, "-o", tmp_path / "p.geojson")
    one_line(res, 2, "m apart by its georeference", "is the georeference right?")
    assert time.perf_counter() - t0 < 30
    assert files(tmp_path) == ["tiny.tif"]


def test_a_folder_that_refuses_the_temporary_file_is_an_output_error(tmp_path):
    """os.access lets /sys pass, mkdtemp then fails: "internal error: PermissionError", exit 3."""
    if not Path("/sys/kernel").is_dir():
        pytest.skip("no /sys")
    path = tmp_path / "p.geojson"
    res = deepway("plan", SAMPLE, "-o", path, "-q")
    assert res.exit_code in (0, 1), res.output
    res = deepway("export", path, "--mavlink", "/sys/m.waypoints")
    one_line(res, 2, "cannot write /sys/m.waypoints", "choose a folder you can write to")


def test_a_batch_with_a_model_that_does_not_load_is_refused_before_any_field(tmp_path):
    """Each field failed alone, and with -q only "3 of 3 fields failed" was said; the -o
    folder it made stayed behind."""
    junk = tmp_path / "junk.onnx"
    junk.write_text("junk\n")
    fields = [tmp_path / f"{k}.tif" for k in "ab"]
    for f in fields:
        f.write_bytes(SAMPLE.read_bytes())
    res = deepway("plan", *fields, "-o", tmp_path / "out", "--model", junk, "-q")
    one_line(res, 2, "cannot load model", "junk.onnx")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_sighup_cleans_up_like_sigterm(tmp_path):
    """The terminal or ssh session closed (SIGHUP): the run left its temporary folder, with no
    word. Now as SIGTERM: one line, exit 129, nothing left. (As test_plan_cli's Ctrl-C test: a
    slow model on several tiles, the signal once the first tile is done.)"""
    from test_plan_cli import _field

    slow = tiny_model(tmp_path / "slow.onnx", slow_layers=3)
    field = _field(tmp_path, h=1200, w=1200)
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen([deepway_exe(), "plan", str(field), "-o", str(out / "p.gpkg"), "--model", str(slow),
                             "--preview", str(out / "p.png")], stderr=subprocess.PIPE, text=True,
                            env=dict(child_env(), COLUMNS="200"),
                            # (a test run under nohup passes SIGHUP on ignored, and ignored it stays)
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL))
    first = proc.stderr.readline()  # the first tile is done: the run is in the middle of detection
    assert first.startswith("detect"), first
    proc.send_signal(signal.SIGHUP)
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 129, err
    assert "Traceback" not in err and err.strip().endswith("terminated (SIGHUP); no partial outputs were left"), err
    assert files(out) == []


def test_terminated_names_its_signal():
    from deepway_gis.errors import EXIT_TERMINATED, Terminated

    assert Terminated().exit_code == EXIT_TERMINATED and Terminated().signame == "SIGTERM"
    assert Terminated("SIGHUP", 129).exit_code == 129
    assert isinstance(Terminated(), KeyboardInterrupt)


def test_a_path_of_no_length_is_refused_by_export(tmp_path):
    """Two vertices at one place exported a mission of three items at one spot, exit 0."""
    import json

    path = tmp_path / "dup.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "LineString",
                                                           "coordinates": [[8.05, 44.7], [8.05, 44.7]]}}]}))
    one_line(deepway("export", path, "--mavlink", tmp_path / "m.waypoints"), 2, "has no length")
    assert files(tmp_path) == ["dup.geojson"]


def test_held_signals_wait_for_the_outermost_block_and_the_handlers_stay_in_charge():
    """``atomic.signals_held``: a Ctrl-C in nested blocks raises as the outermost ends; a
    handler set after the dispatcher took over (the CLI's SIGTERM one) is the one that runs; an
    ignored signal stays ignored. (Swapping the handlers at each block left one recording for
    good when a signal came mid-swap: a review's storm of SIGINTs.)"""
    import os

    from deepway_gis.atomic import signals_held

    class Custom(Exception):
        pass

    def custom(signum, frame):
        raise Custom(signum)

    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        steps = []
        with pytest.raises(KeyboardInterrupt):
            with signals_held():
                with signals_held():
                    os.kill(os.getpid(), signal.SIGINT)
                    time.sleep(0.01)
                    steps.append("inner")
                steps.append("outer")
        assert steps == ["inner", "outer"]
        signal.signal(signal.SIGTERM, custom)  # set after the dispatcher took SIGTERM over
        with pytest.raises(Custom):
            with signals_held():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.01)
                steps.append("held")
        assert steps[-1] == "held"
        with pytest.raises(Custom):  # outside a block: at once
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        with signals_held():
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.01)
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


@pytest.mark.slow
def test_a_run_under_nohup_survives_sighup(tmp_path):
    """SIGHUP now cleans up as SIGTERM; a run that ignores it (nohup) must keep ignoring it."""
    from test_plan_cli import _field

    slow = tiny_model(tmp_path / "slow.onnx", slow_layers=3)
    field = _field(tmp_path, h=1200, w=1200)
    proc = subprocess.Popen([deepway_exe(), "plan", str(field), "-o", str(tmp_path / "p.gpkg"), "--model", str(slow)],
                            stderr=subprocess.PIPE, text=True, env=dict(child_env(), COLUMNS="200"),
                            preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN))
    first = proc.stderr.readline()
    assert first.startswith("detect"), first
    proc.send_signal(signal.SIGHUP)
    err = proc.stderr.read()
    assert proc.wait(timeout=120) in (0, 1), err
    assert (tmp_path / "p.gpkg").exists()
