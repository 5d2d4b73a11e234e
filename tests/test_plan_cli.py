"""``deepway plan`` end to end: every bad input is one stderr line and exit status 2, with no
output written and existing outputs untouched; an incomplete plan writes its outputs and
exits 1; Ctrl-C exits 130 and leaves nothing behind.

The model is a tiny ONNX network built here (no waypoint is ever found, so every plan that
gets through its input checks is "incomplete"); its metadata puts the network's row spacing
at ``TARGET_PX``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_field import BAD_INPUTS, rows, write_tif
from typer.testing import CliRunner

from deepway_gis.cli.app import app

TARGET_PX = 12.0


def tiny_model(path: Path, slow_layers: int = 0) -> Path:
    """An ONNX model with deepway's metadata whose P(u) is sigmoid(-10) everywhere.

    slow_layers: 3 x 3 convolutions of 8 channels at full resolution before the output, to
    make inference take a while (0.1-0.2 s per layer and 800 px tile here).
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, weights, x, c_in = [], [], "x", 1
    for i in range(slow_layers):
        weights.append(numpy_helper.from_array(np.full((8, c_in, 3, 3), 0.01, np.float32), f"w{i}"))
        nodes.append(helper.make_node("Conv", [x, f"w{i}"], [f"h{i}"], pads=[1, 1, 1, 1]))
        x, c_in = f"h{i}", 8
    weights.append(numpy_helper.from_array(np.zeros((3, c_in, 8, 8), np.float32), "wo"))
    weights.append(numpy_helper.from_array(np.array([-10.0, 0.0, 0.0], np.float32), "bo"))
    nodes.append(helper.make_node("Conv", [x, "wo", "bo"], ["logits"], strides=[8, 8]))
    nodes.append(helper.make_node("Sigmoid", ["logits"], ["y"]))
    graph = helper.make_graph(
        nodes, "tiny", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 1, "H", "W"])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, "h", "w"])], weights,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    helper.set_model_props(model, {"deepway.k": "8", "deepway.row_spacing_px_median": str(TARGET_PX),
                                   "deepway.target_spacing_px": str(TARGET_PX)})
    onnx.save(model, path)
    return path


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return tiny_model(tmp_path_factory.mktemp("model") / "tiny.onnx")


def deepway(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _field(tmp_path, name="vineyard.tif", spacing=12, h=200, w=240, width=2):
    return write_tif(tmp_path / name, rows(h, w, spacing=spacing, width=width))


def _one_line(res, status: int, message: str) -> None:
    assert res.exit_code == status, res.output
    assert "Traceback" not in res.output
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("deepway: error: "), res.stderr
    assert message in res.stderr, res.stderr


def _snapshot(folder: Path) -> dict:
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.iterdir())}


OUTPUTS = ("plan.gpkg", "mission.waypoints", "preview.png")  # -o, --mavlink, --preview


def _refused(tmp_path, model, args, message):
    """Run ``deepway plan ARGS`` into a fresh folder, then over existing outputs with
    --overwrite: both refused with ``message``, nothing written, nothing touched."""
    out = tmp_path / "out"
    out.mkdir()
    opts = ["-o", out / OUTPUTS[0], "--mavlink", out / OUTPUTS[1], "--preview", out / OUTPUTS[2]]
    _one_line(deepway("plan", "--model", model, *args, *opts), 2, message)
    assert list(out.iterdir()) == []
    for name in OUTPUTS:
        (out / name).write_bytes(b"an earlier result: " + name.encode())
    before = _snapshot(out)
    time.sleep(0.01)
    _one_line(deepway("plan", "--model", model, *args, *opts, "--overwrite"), 2, message)
    assert _snapshot(out) == before


@pytest.mark.parametrize("maker, message", [b[1:] for b in BAD_INPUTS], ids=[b[0] for b in BAD_INPUTS])
def test_bad_input(tmp_path, model, maker, message):
    path, invert = maker(tmp_path)
    _refused(tmp_path, model, [path, *(["--invert"] if invert else [])], message)


def test_rows_far_coarser_than_the_network_are_refused(tmp_path, model):
    path = _field(tmp_path, spacing=400, h=2000, w=2000, width=4)
    _refused(tmp_path, model, [path], "much coarser than the network's 12 px; refusing to downsample")


def test_row_spacing_far_finer_than_the_network_is_refused(tmp_path, model):
    _refused(tmp_path, model, [_field(tmp_path), "--row-spacing", "0.05"],
             "rows are 0.2 px apart, much finer than the network's 12 px; refusing to upsample 60x")


@pytest.mark.slow
def test_field_too_large_to_plan_whole_is_refused(tmp_path, model):
    """Rows 3 px apart are upsampled 4x: 1300 x 1300 src px are 27 M net px."""
    _refused(tmp_path, model, [_field(tmp_path, spacing=3, width=1, h=1300, w=1300)],
             "at the network's scale the field is 27 M px; planning it whole would need about 1.8 GB")


@pytest.mark.parametrize("spacing, width, note", [(3, 1, "rescaled by 4.000"), (30, 3, "rescaled by 0.400")])
def test_rows_finer_or_coarser_are_rescaled_and_said_so(tmp_path, model, spacing, width, note):
    out = tmp_path / "plan.geojson"
    res = deepway("plan", "--model", model, _field(tmp_path, spacing=spacing, width=width), "-o", out)
    assert res.exit_code == 1, res.output
    assert f"{note} so rows are 12.0 px apart" in " ".join(res.stderr.split())
    assert out.exists()


def test_incomplete_plan_writes_its_outputs_and_exits_1(tmp_path, model):
    out, preview = tmp_path / "plan.geojson", tmp_path / "preview.png"
    res = deepway("plan", "--model", model, _field(tmp_path), "-o", out, "--preview", preview)
    assert res.exit_code == 1, res.output
    assert "Traceback" not in res.output
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("deepway: error: ") and "no lanes found" in last
    assert "the rest was written" in last
    assert out.exists() and preview.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    # a mission from that file: there is no path in it
    mission = tmp_path / "m.waypoints"
    _one_line(deepway("export", out, "--mavlink", mission), 2, f"no path in {out}")
    assert not mission.exists()
    # --verbose lists the lanes; an incomplete plan is an outcome, not a failure: no traceback
    res = deepway("plan", "--model", model, _field(tmp_path), "-o", out, "--overwrite", "--verbose")
    assert res.exit_code == 1 and "Traceback" not in res.output, res.output


def test_output_folder_missing_or_a_file(tmp_path, model):
    field = _field(tmp_path)
    _one_line(deepway("plan", "--model", model, field, "-o", tmp_path / "nowhere" / "p.gpkg"), 2,
              f"output folder {tmp_path / 'nowhere'} does not exist")
    (tmp_path / "notes.txt").write_text("a file, not a folder")
    _one_line(deepway("plan", "--model", model, field, "-o", tmp_path / "notes.txt" / "p.gpkg"), 2,
              f"output folder {tmp_path / 'notes.txt'} is a file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "vineyard.tif"]


def test_unknown_output_extension(tmp_path, model):
    _one_line(deepway("plan", "--model", model, _field(tmp_path), "-o", tmp_path / "p.xyz"), 2,
              "unknown output format '.xyz'")
    assert not (tmp_path / "p.xyz").exists()


def test_existing_output_needs_overwrite(tmp_path, model):
    field, out = _field(tmp_path), tmp_path / "p.geojson"
    out.write_text("an earlier result")
    before = _snapshot(tmp_path)
    _one_line(deepway("plan", "--model", model, field, "-o", out), 2,
              f"output {out} exists; pass --overwrite to replace it")
    assert _snapshot(tmp_path) == before
    assert deepway("plan", "--model", model, field, "-o", out, "--overwrite").exit_code == 1
    assert out.read_text() != "an earlier result"


def test_interrupted_writing_leaves_nothing(tmp_path, model, monkeypatch):
    """A Ctrl-C while an output is being written: exit 130, no output, no temporary file."""
    from deepway_gis.export import preview

    def interrupted(path, image, overwrite=False):
        from deepway_gis.atomic import atomic_path

        with atomic_path(path, overwrite) as tmp:
            tmp.write_bytes(b"half a PNG")
            raise KeyboardInterrupt

    monkeypatch.setattr(preview, "save_png", interrupted)
    out = tmp_path / "out"
    out.mkdir()
    res = deepway("plan", "--model", model, _field(tmp_path), "-o", out / "p.gpkg", "--preview", out / "p.png")
    _one_line(res, 130, "interrupted")
    assert list(out.iterdir()) == []


@pytest.mark.slow
def test_ctrl_c_stops_cleanly(tmp_path):
    """SIGINT to a running ``deepway plan`` (a slow model on several tiles): exit 130, one
    line on stderr, no output and no temporary file in the target folder."""
    slow = tiny_model(tmp_path / "slow.onnx", slow_layers=3)
    field = _field(tmp_path, h=1200, w=1200)
    out = tmp_path / "out"
    out.mkdir()
    exe = Path(sys.executable).with_name("deepway")
    cmd = [str(exe), "plan", str(field), "--model", str(slow), "-o", str(out / "p.gpkg"),
           "--preview", str(out / "p.png")]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=dict(os.environ, COLUMNS="200"))
    first = proc.stderr.readline()  # the first tile is done: the run is in the middle of detection
    assert first.startswith("detect"), first
    proc.send_signal(signal.SIGINT)
    rest = proc.stderr.read()
    assert proc.wait(timeout=60) == 130, rest
    lines = [ln for ln in rest.splitlines() if not ln.startswith("detect")]
    assert lines == ["deepway: error: interrupted; no partial outputs were left"], rest
    assert list(out.iterdir()) == []


def test_positions_in_messages_are_in_the_rasters_crs_and_lonlat():
    """Issue 16: a note's position is given in the raster's CRS and in lon/lat, never in net px."""
    from affine import Affine

    from deepway_gis.georef import NetGrid
    from deepway_gis.pipeline import place_positions
    from deepway_gis.types import net_position

    class Info:  # what place_positions reads of a FieldInfo
        transform = Affine(0.25, 0.0, 500_000.0, 0.0, -0.25, 5_000_000.0)
        import rasterio.crs

        crs = rasterio.crs.CRS.from_epsg(32632)
        epsg, crs_name = 32632, "WGS 84 / UTM zone 32N"

    text = f"2 lane(s) between {net_position((10.0, 20.0))} and {net_position((30.0, 20.0))} have no waypoints"
    out = place_positions(text, Info, NetGrid(scale=0.5))  # net = src * 0.5: net (10, 20) is src (20, 40)
    assert "[net" not in out and "EPSG:32632" in out and "lon 9." in out and "lat 45." in out
    assert "(500005.0, 4999990.0 EPSG:32632;" in out
