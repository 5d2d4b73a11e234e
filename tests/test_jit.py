"""The shipped compiled kernels (``deepway_gis/_jit``, issue 20) are those of the kernels'
current source: planning the sample fields as the CLI does compiles nothing. When this fails,
a kernel's module changed: rebuild the cache with ``python -m deepway_gis.learn.jit_cache``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from deepway_gis.detect.onnx import default_model_path

FIELDS = sorted((Path(__file__).resolve().parents[1] / "sample_fields").glob("*.tif"))

PROBE = """
import json, sys
from deepway_gis.jit import use_shipped_target
use_shipped_target()  # as the CLI does, before numba is imported
from deepway_gis.config import DEFAULT
from deepway_gis.learn.jit_cache import compiled_here
from deepway_gis.pipeline import plan_field
from deepway_gis.robot import Robot
turning = DEFAULT.with_(planner="vehicle", robot=Robot(width_m=1.0, turning_radius_m=1.5))
for path in sys.argv[1:]:
    for config in (DEFAULT, DEFAULT.with_(planner="vehicle"), turning):
        plan_field(path, config)
print(json.dumps(compiled_here()))
"""


@pytest.mark.slow
@pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")
def test_the_shipped_kernels_load_without_compiling(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    out = subprocess.run([sys.executable, "-c", PROBE, *map(str, FIELDS)], capture_output=True, text=True,
                         timeout=600, cwd=tmp_path, env=env)
    lines = out.stdout.strip().splitlines()
    assert lines, out.stderr
    compiled = json.loads(lines[-1])
    assert compiled == {}, (f"compiled at run time: {compiled}; rebuild the shipped cache with "
                            "`python -m deepway_gis.learn.jit_cache`")


def test_the_cli_selects_the_shipped_target_and_a_users_choice_wins(monkeypatch):
    from deepway_gis import jit

    monkeypatch.delenv("NUMBA_CPU_NAME", raising=False)
    jit.use_shipped_target()
    assert os.environ["NUMBA_CPU_NAME"] == jit.TARGET_CPU
    monkeypatch.setenv("NUMBA_CPU_NAME", "skylake")
    jit.use_shipped_target()
    assert os.environ["NUMBA_CPU_NAME"] == "skylake"
