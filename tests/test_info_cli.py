"""``deepway info``: facts of good fields; one stderr line and exit status 2 for every bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rasterio.transform import from_origin
from test_field import BAD_INPUTS, rows, write_tif
from typer.testing import CliRunner

from deepway_gis.cli.app import app


def invoke(*args):
    return CliRunner().invoke(app, ["info", *map(str, args)])


def _field(tmp_path, name="vineyard.tif", **kw):
    return write_tif(tmp_path / name, rows(200, 240, spacing=11, width=2), **kw)


def test_info_prints_the_facts(tmp_path):
    res = invoke(_field(tmp_path))
    assert res.exit_code == 0, res.output
    out = res.stdout
    assert "240 x 200 px, 1 band, uint8" in out
    assert "WGS 84 / UTM zone 32N (EPSG:32632)" in out
    assert "0.25 x 0.25 m/px" in out
    assert "nodata      none declared" in out
    assert "non-zero = occupied" in out
    assert "row spacing 11.0" in out and "= 2.75 m" in out
    assert res.stderr == ""


def test_info_json(tmp_path):
    res = invoke("--json", _field(tmp_path, nodata=None))
    assert res.exit_code == 0
    (d,) = json.loads(res.stdout)
    assert d["epsg"] == 32632 and d["width"] == 240 and d["height"] == 200
    assert d["row_spacing_px"] == pytest.approx(11.0, rel=0.05)
    assert d["row_spacing_m"] == pytest.approx(2.75, rel=0.05)
    assert abs(d["row_angle_deg"]) < 1.0
    assert 0 < d["occupied_fraction"] < 0.5


def test_info_web_mercator_note(tmp_path):
    res = invoke(_field(tmp_path, crs="EPSG:3857", transform=from_origin(1.2e6, 5.6e6, 0.3, 0.3)))
    assert res.exit_code == 0
    assert "Web Mercator exaggerates lengths" in res.stdout


def test_info_warns_when_the_mask_looks_inverted(tmp_path):
    path = write_tif(tmp_path / "inv.tif", (1 - rows(200, 240, spacing=11)) * 255)
    res = invoke(path)
    assert res.exit_code == 0
    assert "deepway: warning: inv: " in res.stderr and "looks inverted" in res.stderr and "--invert" in res.stderr
    res = invoke("--invert", path)
    assert res.exit_code == 0 and res.stderr == ""
    assert "zero = occupied" in res.stdout


@pytest.mark.parametrize("maker, message", [b[1:] for b in BAD_INPUTS], ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_is_one_line_and_exit_2(tmp_path, maker, message):
    path, invert = maker(tmp_path)
    res = invoke(*(["--invert"] if invert else []), path)
    assert res.exit_code == 2
    assert res.stderr.startswith("deepway: error: ")
    assert message in res.stderr
    assert res.stderr.count("\n") == 1
    assert "Traceback" not in res.output


def test_several_files_report_each_and_exit_1_if_some_failed(tmp_path):
    """As a batch of deepway plan (README, exit status): 1 when some files were described,
    2 when none was; every failure's line names its file, and the JSON entry says why."""
    good = _field(tmp_path)
    res = invoke(good, tmp_path / "missing.tif", good)
    assert res.exit_code == 1
    assert res.stdout.count("row spacing") == 2
    lines = res.stderr.strip().splitlines()
    assert lines == ["deepway: error: " + str(tmp_path / "missing.tif") + ": no such file",
                     "deepway: error: 1 of 3 fields could not be described"]
    one = write_tif(tmp_path / "one.tif", rows(200, 240, spacing=200, width=2))  # a single row
    res = invoke(one, tmp_path / "missing.tif")
    assert res.exit_code == 2
    assert res.stderr.splitlines()[0].startswith(f"deepway: error: {one}: cannot estimate the row spacing")
    res = invoke(good, one, "--json")
    assert res.exit_code == 1
    entries = json.loads(res.stdout)
    assert entries[1]["file"] == str(one) and "fewer than two parallel rows" in entries[1]["error"]


def test_nodata_is_reported(tmp_path):
    m = rows(200, 240, spacing=11).astype(np.float32)
    m[:, :20] = -9999.0
    res = invoke(write_tif(tmp_path / "nd.tif", m, nodata=-9999.0))
    assert res.exit_code == 0
    assert "nodata      -9999; valid 91.7% of the pixels" in res.stdout


def test_directions_and_areas_read_cleanly():
    """Bearings in [0, 180), angles in (-90, 90], no -0.0, small blocks in m2 (a QA review:
    north-south rows read "bearing 180.0" at the UTM central meridian and "0.0" 70 m east,
    and a 30 m2 block "0.00 ha")."""
    from deepway_gis.cli.info import _angle_deg, _area, _shown

    assert _shown(179.97, 0.0) == 0.0 and _shown(-1e-12, 0.0) == 0.0 and _shown(90.04, 0.0) == 90.0
    assert _shown(-90.0, -90.0) == 90.0 and _shown(-0.01, -90.0) == 0.0 and _shown(-45.0, -90.0) == -45.0
    assert _angle_deg(-np.pi / 2) == 90.0 and f"{_shown(_angle_deg(-1e-18), -90.0):.1f}" == "0.0"
    assert _area(30.0) == "30 m2" and _area(2362.0) == "0.24 ha"


@pytest.mark.parametrize("crs, kind", [("EPSG:4978", "geocentric CRS (EPSG:4978)")])
def test_a_raster_in_a_crs_not_of_the_ground_is_refused(tmp_path, crs, kind):
    """A geocentric raster's X and Y were read as map coordinates and described in nonsense
    (0.0016 m spacing, pixels 0.06 x 0.41 m; a QA review)."""
    from rasterio.transform import from_origin as origin

    path = write_tif(tmp_path / "ecef.tif", rows(200, 240, spacing=11), crs=crs,
                     transform=origin(4_400_000.0, 700_000.0, 0.25, 0.25))
    res = invoke(path)
    assert res.exit_code == 2
    assert res.stderr.strip() == (f"deepway: error: {path}: has a {kind}; deepway needs a projected or geographic "
                                  "CRS of the ground (assign the right one, e.g. gdal_edit.py -a_srs EPSG:32632)")


def test_info_warns_of_what_plan_warns_and_writes_valid_json(tmp_path):
    """A sheared and a too coarse raster were described without the warnings deepway plan
    gives, and a float raster's NaN nodata made --json invalid JSON (a QA review)."""
    from rasterio.transform import Affine

    sheared = write_tif(tmp_path / "shear.tif", rows(200, 240, spacing=11),
                        transform=Affine(0.25, 0.09, 500_000.0, 0.0, -0.25, 5_000_000.0))
    res = invoke(sheared)
    assert res.exit_code == 0 and "pixel axes are" in res.stderr and "deg apart on the ground" in res.stderr
    coarse = write_tif(tmp_path / "coarse.tif", rows(200, 240, spacing=4, width=1))
    res = invoke(coarse)
    assert res.exit_code == 0 and "too coarse to tell rows from lanes" in res.stderr, res.output
    m = rows(200, 240, spacing=11).astype(np.float32)
    m[:, :10] = np.nan
    res = invoke(write_tif(tmp_path / "nan.tif", m, nodata=float("nan")), "--json")
    assert res.exit_code == 0 and json.loads(res.stdout)[0]["nodata"] == "nan"


def test_a_vrt_whose_source_is_gone_names_it(tmp_path):
    """It said only "cannot be read (truncated or corrupt?): Read failed. See previous
    exception for details" (a QA review)."""
    src = write_tif(tmp_path / "src.tif", rows(200, 240, spacing=11))
    vrt = tmp_path / "field.vrt"
    vrt.write_text(f"""<VRTDataset rasterXSize="240" rasterYSize="200">
  <SRS>EPSG:32632</SRS><GeoTransform>500000, 0.25, 0, 5000000, 0, -0.25</GeoTransform>
  <VRTRasterBand dataType="Byte" band="1"><SimpleSource>
    <SourceFilename relativeToVRT="1">src.tif</SourceFilename><SourceBand>1</SourceBand>
  </SimpleSource></VRTRasterBand>
</VRTDataset>""")
    assert invoke(vrt).exit_code == 0
    src.unlink()
    res = invoke(vrt)
    assert res.exit_code == 2
    assert res.stderr.strip() == f"deepway: error: {vrt}: reads 1 source file that does not exist: {src}"
