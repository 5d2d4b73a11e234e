"""Issue 18, memory: a 2000 x 2000 JPEG-compressed mask (grey levels, noisy edges) is planned
in under 1.5 GB of peak resident memory (the child's ru_maxrss, what /usr/bin/time -v reports
as "Maximum resident set size"), exit 0, 1 or 2, never 3."""

from __future__ import annotations

import subprocess
import sys
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio
from hostile import child_env, deepway_exe

from deepway_gis.learn.synth_files import geotiff_transform

SHIPPED = Path(str(resources.files("deepway_gis.models") / "deepway.onnx"))
PEAK_LIMIT_MB = 1536
# Runs the command given as its arguments and prints the peak RSS of it (its child) last on
# stderr; a fresh process, so no earlier child of the test session counts.
MEASURE = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:]); "
           "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr); sys.exit(r.returncode)")


def noisy_jpeg_mask(path: Path, side: int = 2000, seed: int = 0) -> Path:
    """Rows 14 px apart whose edges are ragged with 3 px blobs, grey speckle, JPEG-compressed
    (quality 75) in a GeoTIFF: the network finds about 1,800 waypoints, 800 A and 850 B ends
    unpaired (before issue 18 their chords were sampled all at once: tens of GB)."""
    rng = np.random.default_rng(seed)
    m = np.zeros((side, side), np.uint8)
    for y in range(40, side - 40, 14):
        cv2.line(m, (40, y), (side - 40, y + int(rng.integers(-6, 7))), 255, 3)
    blobs = cv2.resize((rng.random((side // 3, side // 3)) < 0.3).astype(np.uint8), (side, side),
                       interpolation=cv2.INTER_NEAREST)
    edges = cv2.dilate(m, np.ones((9, 9), np.uint8)) > 0
    m = np.where(edges & (blobs > 0), 255, m)
    m = np.where(rng.random(m.shape) < 0.02, 128, m).astype(np.uint8)
    affine, _ = geotiff_transform("EPSG:32632", 0.2, side, side)
    with rasterio.open(path, "w", driver="GTiff", width=side, height=side, count=1, dtype="uint8",
                       crs="EPSG:32632", transform=affine, compress="JPEG", jpeg_quality=75,
                       tiled=True, blockxsize=256, blockysize=256) as ds:
        ds.write(m[None])
    return path


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED.is_file(), reason="needs the shipped model models/deepway.onnx")
def test_a_noisy_jpeg_mask_is_planned_in_bounded_memory(tmp_path):
    field = noisy_jpeg_mask(tmp_path / "noisy.tif")
    res = subprocess.run([sys.executable, "-c", MEASURE, deepway_exe(), "plan", str(field), "-o",
                          str(tmp_path / "p.gpkg"), "-q"], capture_output=True, text=True, timeout=900, env=child_env())
    *err, peak_kib = res.stderr.strip().splitlines()
    status, peak_mb = res.returncode, int(peak_kib) / 1024  # ru_maxrss is in KiB on Linux
    assert status in (0, 1, 2), err
    assert not any("Traceback" in e or "internal error" in e for e in err), err
    assert peak_mb < PEAK_LIMIT_MB, f"peak {peak_mb:.0f} MB"


def _eager_model(path: Path) -> Path:
    """An ONNX model with deepway's metadata whose P(u) is sigmoid(10) everywhere: a waypoint
    in every cell of the network's grid, as on a mask of pure noise."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    weights = [numpy_helper.from_array(np.zeros((3, 1, 8, 8), np.float32), "wo"),
               numpy_helper.from_array(np.array([10.0, 0.0, 0.0], np.float32), "bo")]
    nodes = [helper.make_node("Conv", ["x", "wo", "bo"], ["logits"], strides=[8, 8]),
             helper.make_node("Sigmoid", ["logits"], ["y"])]
    graph = helper.make_graph(
        nodes, "eager", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 1, "H", "W"])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, "h", "w"])], weights)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    helper.set_model_props(model, {"deepway.k": "8", "deepway.row_spacing_px_median": "12"})
    onnx.save(model, path)
    return path


def test_too_many_detections_are_capped_with_a_warning(tmp_path):
    pytest.importorskip("onnx")
    from hostile import deepway, report, small_field

    field = small_field(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", _eager_model(tmp_path / "eager.onnx"), "-q",
                  "--report", tmp_path / "r.json")
    assert res.exit_code in (0, 1), res.output
    assert "deepway: warning: vineyard: the network found" in res.stderr and "most confident" in res.stderr
    (entry,) = report(tmp_path / "r.json").values()
    assert any("most confident" in w for w in entry["warnings"])
