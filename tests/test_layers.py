"""The runtime stays free of training and evaluation code: planning a field imports neither
``deepway_gis.learn`` nor scikit-learn, SciPy or PyTorch (issue 14; the import contract in
pyproject.toml checks the source, this checks what a real run loads)."""

from __future__ import annotations

import pytest

import json
import subprocess
import sys
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[1] / "sample_fields" / "straight_utm32n.tif"

# Numba itself tries ``import scipy`` (a version check) when SciPy is installed, as it is in
# the test environment; the probe makes the forbidden packages unimportable, so a run that
# needs one of them fails, and then checks that none was loaded.
PROBE = """
import importlib.abc, json, sys
FORBIDDEN = ("sklearn", "scipy", "torch")

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in FORBIDDEN or name == "deepway_gis.learn" or name.startswith("deepway_gis.learn."):
            raise ImportError(f"{name} is not for the runtime")
        return None

sys.meta_path.insert(0, Block())
from deepway_gis.cli.app import main
sys.argv = ["deepway", "plan", sys.argv[1], "-o", sys.argv[2], "--mavlink", sys.argv[3], "-q"]
try:
    main()
except SystemExit as exc:
    code = exc.code
loaded = [m for m in sys.modules if m.split(".")[0] in FORBIDDEN
          or m == "deepway_gis.learn" or m.startswith("deepway_gis.learn.")]
print(json.dumps({"code": code, "loaded": loaded}))
"""


@pytest.mark.slow
def test_deepway_plan_loads_no_training_code(tmp_path):
    out = subprocess.run([sys.executable, "-c", PROBE, str(SAMPLE), str(tmp_path / "p.geojson"),
                          str(tmp_path / "m.waypoints")], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path)  # not the checkout: its deepway_gis/ would shadow the install
    lines = out.stdout.strip().splitlines()
    assert lines, out.stderr
    result = json.loads(lines[-1])
    # 1: planned, some lanes left out (the sample field's 3 lanes without a centre line at the
    # default clearance to the rows' pixel edges, issue 17)
    assert result["code"] in (0, 1, None), out.stderr
    assert (tmp_path / "p.geojson").exists()
    assert result["loaded"] == [], result["loaded"]
