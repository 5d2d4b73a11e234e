"""``deepway info`` reports the row map (issue 19): row count, total row length, the spacing
between neighbouring rows and the block areas, in text and in --json."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from deepway_gis.cli.app import app

SAMPLES = Path(__file__).resolve().parent.parent / "sample_fields"


@pytest.mark.parametrize("name, spacing_m", [("straight_utm32n", 2.9), ("curved_wgs84", 2.6)])
def test_info_counts_the_rows_of_the_sample_fields(name, spacing_m):
    with open(SAMPLES / f"{name}_waypoints.csv") as f:
        drawn = len(list(csv.DictReader(f))) // 2 + 1  # two waypoints per lane, rows = lanes + 1
    res = CliRunner().invoke(app, ["info", str(SAMPLES / f"{name}.tif"), "--json"])
    assert res.exit_code == 0, res.output
    (d,) = json.loads(res.output)
    assert d["rows"] == drawn
    assert d["row_spacing_mean_m"] == pytest.approx(spacing_m, abs=0.2)  # sample_fields/README.md
    assert 0 < d["row_spacing_std_m"] < 0.7  # the generator jitters each row
    assert d["row_length_m"] > drawn * 50
    (area,) = d["block_areas_m2"]
    assert area == pytest.approx(d["row_length_m"] * d["row_spacing_mean_m"], rel=0.25)  # one block of rows
    text = CliRunner().invoke(app, ["info", str(SAMPLES / f"{name}.tif")]).output
    assert f"{drawn} rows" in text and " ha" in text
