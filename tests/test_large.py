"""Large rasters (issue 7): ``deepway plan`` on a 20,000 x 20,000 px farm GeoTIFF stays under
2 GB of memory and its time grows about linearly with the area.

Not part of the default run (marker ``large``, deselected in pyproject's addopts): it takes
about 20 minutes on 2 cores. Run it with ``pytest -m large tests/test_large.py``; it needs a
trained model (the shipped one, or DEEPWAY_MODEL). The rasters are made in
~/.cache/deepway/large (about 6 MB for 20,000 px) and kept for the next run; set
DEEPWAY_LARGE_SIDE for another side than 20,000.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_large  # noqa: E402  (benchmarks/ is not installed)
from deepway_gis.detect.onnx import default_model_path

pytestmark = [
    pytest.mark.large,
    pytest.mark.skipif(not default_model_path().is_file(), reason="no trained model (models/deepway.onnx or DEEPWAY_MODEL)"),
]

SIDE = int(os.environ.get("DEEPWAY_LARGE_SIDE", "20000"))
MAX_RSS_MB = 2048


@pytest.fixture(scope="module")
def folder():
    path = Path.home() / ".cache" / "deepway" / "large"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _run(folder: Path, side: int) -> dict:
    raster = folder / f"farm_{side}.tif"
    if not raster.exists():
        bench_large.write_farm(raster, side)
    return bench_large.measure(raster, folder / f"plan_{side}.gpkg")


def test_large_raster_memory_and_linear_time(folder):
    small = _run(folder, SIDE // 4)
    large = _run(folder, SIDE)
    for r in (small, large):
        assert r["status"] in (0, 1), r["message"]  # planned (some fields may be incomplete)
        assert r["tree_mb"] < MAX_RSS_MB, r
    per_px_small = small["wall_s"] / (SIDE // 4) ** 2
    per_px_large = large["wall_s"] / SIDE**2
    assert per_px_large < 2.0 * per_px_small, (small, large)
