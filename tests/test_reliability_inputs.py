"""Issue 18, "a GDAL user's expectations": any name GDAL opens is an input (a path with spaces
and accents, a VRT, a COG, /vsigzip/ and /vsizip/ names, a CRS in US feet); a raster deepway
cannot plan (three bands, 1 x 1 px, no CRS, a .tif.gz given as is) is exit 2 with one line
naming the file and the fix, and no output file.

The tiny model of test_plan_cli plans every field "incomplete" (exit 1) in a fraction of a
second, and still writes the path file: an accepted input is exit 1 with its outputs there.
"""

from __future__ import annotations

import gzip
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import rasterio
from hostile import deepway, files, one_line, small_field
from rasterio.transform import from_origin
from test_field import UTM, rows, write_tif
from test_plan_cli import tiny_model  # skips this module without onnx

US_FOOT = 0.3048006096012192  # m per US survey foot (EPSG:2229, California zone 5, ftUS)


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return tiny_model(tmp_path_factory.mktemp("model") / "tiny.onnx")


def _plan(field, out: Path, model, *extra):
    return deepway("plan", field, "-o", out / "p.gpkg", "--mavlink", out / "m.waypoints", "--model", model, *extra)


def _accepted(res, out: Path) -> None:
    assert res.exit_code == 1, res.output  # planned (the tiny model finds no lanes)
    assert "Traceback" not in res.output
    assert files(out) == ["p.gpkg"], files(out)  # no mission: no path to fly


def _vrt(path: Path, source: Path) -> Path:
    with rasterio.open(source) as ds:
        h, w, t = ds.height, ds.width, ds.transform
    path.write_text(f"""<VRTDataset rasterXSize="{w}" rasterYSize="{h}"><SRS>{UTM}</SRS>
<GeoTransform>{t.c}, {t.a}, 0, {t.f}, 0, {t.e}</GeoTransform>
<VRTRasterBand dataType="Byte" band="1"><SimpleSource><SourceFilename relativeToVRT="1">{source.name}</SourceFilename>
<SourceBand>1</SourceBand></SimpleSource></VRTRasterBand></VRTDataset>""")
    return path


def _cog(path: Path, source: Path) -> Path:
    with rasterio.open(source) as ds:
        profile, data = ds.profile, ds.read()
    for k in ("blockxsize", "blockysize", "tiled", "interleave"):
        profile.pop(k, None)
    with rasterio.open(path, "w", **{**profile, "driver": "COG"}) as out:
        out.write(data)
    return path


def _gz(path: Path, source: Path) -> Path:
    with open(source, "rb") as f, gzip.open(path, "wb") as g:
        shutil.copyfileobj(f, g)
    return path


@pytest.mark.parametrize("kind", ["spaces-unicode", "vrt", "cog", "vsigzip", "vsizip", "vsigzip-absolute",
                                  "us-feet"])
def test_any_name_gdal_opens_is_an_input(tmp_path, model, kind, monkeypatch):
    folder = tmp_path / "my fields é"
    folder.mkdir()
    src = small_field(folder, "vigna 1 è.tif")
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.chdir(tmp_path)
    if kind == "spaces-unicode":
        field = src
    elif kind == "vrt":
        field = _vrt(folder / "v.vrt", src)
    elif kind == "cog":
        field = _cog(folder / "cog.tif", src)
    elif kind == "vsigzip":
        _gz(tmp_path / "f.tif.gz", src)
        field = "/vsigzip/f.tif.gz"  # relative to the working folder, as GDAL reads it
    elif kind == "vsigzip-absolute":
        field = f"/vsigzip/{_gz(tmp_path / 'f.tif.gz', src)}"  # /vsigzip//tmp/...: Path drops a slash
    elif kind == "vsizip":
        with zipfile.ZipFile(tmp_path / "a.zip", "w") as z:
            z.write(src, "inner/f.tif")
        field = "/vsizip/a.zip/inner/f.tif"
    else:
        t = from_origin(6_000_000.0, 2_000_000.0, 0.25 / US_FOOT, 0.25 / US_FOOT)  # 0.25 m pixels
        field = write_tif(folder / "feet.tif", rows(200, 240, spacing=12), crs="EPSG:2229", transform=t)
    res = _plan(field, out, model)
    _accepted(res, out)
    if kind == "us-feet":  # the spacing in metres, as for the same mask in UTM (12 px of 0.25 m)
        (tmp_path / "m").mkdir()
        note = [ln for ln in _plan(src, tmp_path / "m", model).stderr.splitlines() if "row spacing" in ln]
        assert note and note[0].split(":", 1)[1] in res.stderr, (note, res.stderr)


def _refused(tmp_path, res, *fragments) -> None:
    one_line(res, 2, *fragments)
    assert files(tmp_path / "out") == []


def test_a_tif_gz_given_as_is_names_the_vsigzip_name(tmp_path, model):
    gz = _gz(tmp_path / "f.tif.gz", small_field(tmp_path))
    (tmp_path / "out").mkdir()
    _refused(tmp_path, _plan(gz, tmp_path / "out", model), str(gz), f"/vsigzip/{gz}")


def test_a_missing_virtual_file_is_exit_2(tmp_path, model):
    (tmp_path / "out").mkdir()
    _refused(tmp_path, _plan("/vsigzip/nowhere/f.tif.gz", tmp_path / "out", model), "/vsigzip/nowhere/f.tif.gz",
             "no such file")


@pytest.mark.parametrize("kind, fragment", [("3-bands", "3 bands"), ("1x1", "1 x 1 px"), ("no-crs", "no CRS"),
                                            ("empty", "empty"), ("a-folder", "is a directory")])
def test_a_raster_deepway_cannot_plan_is_one_line(tmp_path, model, kind, fragment):
    (tmp_path / "out").mkdir()
    m = rows(200, 240, spacing=12)
    if kind == "3-bands":
        field = write_tif(tmp_path / "rgb.tif", np.stack([m * 255] * 3).astype(np.uint8))
    elif kind == "1x1":
        field = write_tif(tmp_path / "one.tif", np.ones((1, 1), np.uint8))
    elif kind == "no-crs":
        field = write_tif(tmp_path / "nocrs.tif", m, crs=None)
    elif kind == "empty":
        field = tmp_path / "empty.tif"
        field.write_bytes(b"")
    else:
        field = tmp_path / "folder.tif"
        field.mkdir()
    _refused(tmp_path, _plan(field, tmp_path / "out", model), str(field), fragment)


@pytest.mark.parametrize("option", ["--mavlink", "--preview", "--report", "--waypoints"])
def test_an_output_that_is_a_folder_is_refused_before_planning(tmp_path, model, option):
    field = small_field(tmp_path)
    folder = tmp_path / "adir"
    folder.mkdir()
    res = deepway("plan", field, "-o", tmp_path / "p.gpkg", "--model", model, option, folder)
    one_line(res, 2, str(folder), "has no extension" if option == "--waypoints" else "is a directory")
    assert not (tmp_path / "p.gpkg").exists() and os.listdir(folder) == []


def test_an_output_in_a_missing_folder_is_refused_before_planning(tmp_path, model):
    field = small_field(tmp_path)
    res = deepway("plan", field, "-o", tmp_path / "nowhere" / "p.gpkg", "--model", model)
    one_line(res, 2, str(tmp_path / "nowhere"), "does not exist")
    assert files(tmp_path) == ["vineyard.tif"]


def test_parcels_in_a_zipped_shapefile_via_vsizip(tmp_path, model):
    """Parcels as farm portals hand them out: a zipped Shapefile, opened as /vsizip/parcels.zip."""
    import geopandas as gpd
    from test_blocks import _parcels_geojson

    from deepway_gis.field.raster import open_field

    field = small_field(tmp_path)
    g = gpd.read_file(_parcels_geojson(tmp_path, open_field(field), [(0, 0, 240, 200)], [{"id": "A"}]))
    (tmp_path / "shp").mkdir()
    g.to_file(tmp_path / "shp" / "parcels.shp")
    shutil.make_archive(str(tmp_path / "parcels"), "zip", tmp_path / "shp")
    (tmp_path / "out").mkdir()
    res = _plan(field, tmp_path / "out", model, "--fields", f"/vsizip/{tmp_path / 'parcels.zip'}")
    _accepted(res, tmp_path / "out")


def test_parcels_with_an_empty_polygon_plan_the_others_without_a_warning(tmp_path, model):
    """geopandas warned over many lines (GeoSeries.notna) for a parcel file with an empty polygon."""
    import geopandas as gpd
    from shapely.geometry import Polygon
    from test_blocks import _parcels_geojson

    from deepway_gis.field.raster import open_field

    field = small_field(tmp_path)
    g = gpd.read_file(_parcels_geojson(tmp_path, open_field(field), [(0, 0, 240, 200)], [{"id": "A"}]))
    both = gpd.GeoDataFrame({"id": ["empty", "A"]}, geometry=[Polygon(), g.geometry[0]], crs=g.crs)
    both.to_file(tmp_path / "parcels.gpkg")
    (tmp_path / "out").mkdir()
    import warnings

    with warnings.catch_warnings(record=True) as caught:  # in this process they reach no stderr
        warnings.simplefilter("always")
        res = _plan(field, tmp_path / "out", model, "--fields", tmp_path / "parcels.gpkg", "-q")
    _accepted(res, tmp_path / "out")
    assert not [w for w in caught if issubclass(w.category, UserWarning)], [str(w.message) for w in caught]
