"""The same field in other georeferencings plans the same (issue 15: any CRS, any shape).

A nodata border is not a row: the ordering once took it for one, made a lane of the headland
along it and split the field's corridors (19 of 19 lanes planned became 3 of 15 on a dev
field). Pixels that are not square on the ground (EPSG:4326's square degrees) are read on a
virtual grid of square ones: the spacing in metres and the plan match the UTM field's.
"""

import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio
from rasterio.transform import Affine, from_origin
from rasterio.windows import Window

from deepway_gis import georef
from deepway_gis.config import DEFAULT
from deepway_gis.detect.onnx import default_model_path
from deepway_gis.field.raster import open_field, read_mask
from deepway_gis.learn.synth import generate_field
from deepway_gis.rows.spacing import estimate_field_row_spacing, row_spacing_m

pytestmark = pytest.mark.skipif(not default_model_path().is_file(), reason="no shipped model")

GSD = 0.5  # the generated rows are 8 px apart: 4 m, lanes wide enough for the 0.6 m vehicle


@pytest.fixture(scope="module")
def mask():
    return generate_field(seed=5, index=0, height=400, width=400).mask  # rows at 50 deg: diagonal


def _write(path, data, crs, transform, nodata=None):
    profile = dict(driver="GTiff", height=data.shape[0], width=data.shape[1], count=1, dtype="uint8", crs=crs,
                   transform=transform)
    if nodata is not None:
        profile["nodata"] = nodata
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(data.astype(np.uint8)[None])
    return path


def _plan(path):
    from deepway_gis.pipeline import plan_field

    return plan_field(path, DEFAULT)


def test_a_nodata_border_plans_as_the_field_without_it(tmp_path, mask):
    base = _write(tmp_path / "base.tif", mask, "EPSG:32632", from_origin(500_000, 5_000_000, GSD, GSD))
    pad = 30
    framed = np.full((mask.shape[0] + 2 * pad, mask.shape[1] + 2 * pad), 255, np.uint8)
    framed[pad:-pad, pad:-pad] = mask
    bordered = _write(tmp_path / "nodata.tif", framed, "EPSG:32632",
                      from_origin(500_000 - pad * GSD, 5_000_000 + pad * GSD, GSD, GSD), nodata=255)
    a, b = _plan(base), _plan(bordered)
    assert a.planned.lanes_total > 5 and a.planned.lanes_planned == a.planned.lanes_total
    assert (b.planned.lanes_total, b.planned.lanes_planned) == (a.planned.lanes_total, a.planned.lanes_planned)
    assert len(b.detections) == len(a.detections)
    # the path stays on mapped ground
    info = b.info
    src = georef.lonlat_to_src(b.plan.path_lonlat, info.transform, info.crs)
    _, valid = read_mask(info)
    col = np.clip(np.floor(src[:, 0]).astype(int), 0, info.width - 1)
    row = np.clip(np.floor(src[:, 1]).astype(int), 0, info.height - 1)
    assert valid[row, col].all()


def _square_degrees(mask, lat):
    """The mask's ground (GSD m px) in EPSG:4326 with square-degree px, as gdalwarp makes it:
    the columns are cos(lat) as wide on the ground, so there are 1 / cos(lat) times as many."""
    k = 1.0 / math.cos(math.radians(lat))
    wide = cv2.resize(mask.astype(np.uint8), (round(mask.shape[1] * k), mask.shape[0]), interpolation=cv2.INTER_NEAREST)
    deg = GSD / 111_132.0  # degrees per metre of latitude, about
    return wide, Affine(deg, 0, 9.0, 0, -deg, lat + mask.shape[0] * deg / 2)


def test_square_degree_pixels_are_read_as_square_ground_pixels(tmp_path, mask):
    wide, transform = _square_degrees(mask, 50.0)
    path = _write(tmp_path / "deg.tif", wide, "EPSG:4326", transform)
    info = open_field(path)
    assert info.raster_shape == wide.shape
    assert info.gsd_x == pytest.approx(info.gsd_y * math.cos(math.radians(50.0)), rel=0.01)  # the raster's own
    assert info.metres_per_px(0.0) == pytest.approx(info.metres_per_px(math.pi / 2), rel=1e-9)
    assert "not square" in info.gsd_note
    occ, valid = read_mask(info)
    assert occ.shape == (info.height, info.width) and valid.all()
    from deepway_gis.field.raster import check_occupancy

    # the fractions count the raster's own px (a virtual grid's total made them 0.64 once)
    occupancy = check_occupancy(info)
    assert occupancy.valid_fraction == 1.0
    assert occupancy.occupied_fraction == pytest.approx(wide.mean(), rel=1e-9)
    # nearest neighbour: every src px is the raster px under its centre
    sx, sy = info.stretch
    # (the grid is rounded up: its last px may reach past the raster, and reads its last px)
    rows = np.minimum(np.floor((np.arange(info.height) + 0.5) * sy).astype(int), wide.shape[0] - 1)
    cols = np.minimum(np.floor((np.arange(info.width) + 0.5) * sx).astype(int), wide.shape[1] - 1)
    assert len(np.unique(rows)) == wide.shape[0] and len(np.unique(cols)) == wide.shape[1]  # none skipped
    np.testing.assert_array_equal(occ, wide[rows][:, cols] > 0)
    # the rows the grid planner keeps its clearance from cover the raster's row px, on a grid
    # ANISOTROPY_CLEARANCE_REFINE times finer than the src px
    from deepway_gis.field.raster import ANISOTROPY_CLEARANCE_REFINE as m
    from deepway_gis.pipeline import grid_source_rows

    net = np.zeros((info.height // 2, info.width // 2), bool)
    clear = grid_source_rows(info, None, 2.0, net, net, None)
    assert clear.src.shape == (info.height * m, info.width * m) and clear.ratio == 2.0 * m
    fine_rows = np.minimum(np.floor((np.arange(info.height * m) + 0.5) / m * sy).astype(int), wide.shape[0] - 1)
    fine_cols = np.minimum(np.floor((np.arange(info.width * m) + 0.5) / m * sx).astype(int), wide.shape[1] - 1)
    assert (clear.src >= (wide[fine_rows][:, fine_cols] > 0)).all()  # every raster row px covered


def test_square_degree_pixels_give_the_utm_spacing_and_plan(tmp_path, mask):
    utm = _write(tmp_path / "utm.tif", mask, "EPSG:32632", from_origin(500_000, 5_000_000, GSD, GSD))
    wide, transform = _square_degrees(mask, 50.0)
    deg = _write(tmp_path / "deg.tif", wide, "EPSG:4326", transform)
    spacing = []
    for path in (utm, deg):
        info = open_field(path)
        spacing.append(row_spacing_m(info, estimate_field_row_spacing(info)))
    # issue 15's 3 %, which the estimator itself needs here: it gives 4.10 m on the UTM mask and
    # 4.19 m on it upsampled 2x; read with the stretched px as they were, 11 % long
    assert spacing[1] == pytest.approx(spacing[0], rel=0.03)
    a, b = _plan(utm), _plan(deg)
    assert a.planned.lanes_planned == a.planned.lanes_total > 5
    # the columns' nearest-neighbour resampling leaves one more short corridor, which is
    # reported left out
    assert b.planned.lanes_planned == a.planned.lanes_planned
    assert a.planned.lanes_total <= b.planned.lanes_total <= a.planned.lanes_total + 1
    assert b.plan.length_m == pytest.approx(a.plan.length_m, rel=0.05)
    # the clearance holds to the raster's own px (rectangles on the ground), measured apart
    assert _clearance_m(deg, b.plan.path_lonlat) >= DEFAULT.robot.clearance - 1e-6


def _clearance_m(path, lonlat) -> float:
    """The least ground distance (m) from the path (lon, lat vertices, sampled finely) to a row
    px's rectangle of the raster at ``path``, with the px's own size along x and y (by
    ``benchmarks/check_clearance.py``'s brute force, which knows nothing of deepway)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from check_clearance import distances_m, metres_per_px  # (benchmarks/ is not installed)

    with rasterio.open(path) as ds:
        rows, transform, res = ds.read(1) > 0, ds.transform, metres_per_px(ds)
    px = np.column_stack(~transform * (lonlat[:, 0], lonlat[:, 1]))
    seg = np.diff(px, axis=0)
    n = np.maximum(1, np.ceil(np.abs(seg).max(axis=1) * 10).astype(int))
    pts = np.concatenate([px[i] + np.outer(np.arange(k) / k, seg[i]) for i, k in enumerate(n)] + [px[-1:]])
    return float(distances_m(rows, pts, res, 1.0).min())


@pytest.mark.parametrize("ratio", [0.3, 0.5, 1.0, 1.7])
def test_the_vehicle_cover_of_stretched_px_covers_the_raster_px_once(tmp_path, ratio):
    """``read_mask_cover`` of a raster whose px are not square: each output px is a row where
    any raster px its square overlaps is (brute force over the raster px), valid where all are
    (a covering of the raster's own px, not of the virtual grid's, which would widen twice)."""
    from deepway_gis.field.raster import read_mask_cover

    rng = np.random.default_rng(3)
    data = (rng.random((37, 29)) < 0.2).astype(np.uint8)
    data[rng.random(data.shape) < 0.05] = 255  # nodata
    path = _write(tmp_path / "r.tif", data, "EPSG:32632", Affine(0.3, 0, 500_000, 0, -0.47, 5_000_000), nodata=255)
    info = open_field(path)
    sx, sy = info.stretch
    assert info.raster_shape == (37, 29) and sx != sy
    window = Window(3, 5, info.width - 7, info.height - 9)
    shape = (math.ceil(window.height / ratio) + 1, math.ceil(window.width / ratio) + 1)
    rows, valid = read_mask_cover(info, window, shape, ratio)
    occ, val = data == 1, data != 255
    for r in range(shape[0]):
        for c in range(shape[1]):
            y0, y1 = (window.row_off + r * ratio) * sy, (window.row_off + (r + 1) * ratio) * sy
            x0, x1 = (window.col_off + c * ratio) * sx, (window.col_off + (c + 1) * ratio) * sx
            if r * ratio >= window.height or c * ratio >= window.width:  # past the window: nothing
                assert not rows[r, c] and not valid[r, c]
                continue
            if any(abs(v - round(v)) < 1e-9 for v in (y0, y1, x0, x1)):
                continue  # touching a raster px's edge only: in or out, by rounding
            ys = slice(math.floor(y0), min(37, math.ceil(y1)))
            xs = slice(math.floor(x0), min(29, math.ceil(x1)))
            assert rows[r, c] == (occ[ys, xs] & val[ys, xs]).any(), (r, c)
            assert valid[r, c] == val[ys, xs].all(), (r, c)


def test_a_grey_band_with_an_alpha_band_plans_as_nodata(tmp_path, mask):
    """``gdalwarp -dstalpha`` writes the mask with an alpha band: the alpha says which px are
    mapped (2 bands were refused as "not a single-band mask"), and the values under alpha 0 are
    not the mask's (a fill of 255 there made it "3 distinct values")."""
    pad = 30
    framed = np.full((mask.shape[0] + 2 * pad, mask.shape[1] + 2 * pad), 255, np.uint8)
    framed[pad:-pad, pad:-pad] = mask
    alpha = np.zeros_like(framed)
    alpha[pad:-pad, pad:-pad] = 255
    transform = from_origin(500_000 - pad * GSD, 5_000_000 + pad * GSD, GSD, GSD)
    path = tmp_path / "alpha.tif"
    with rasterio.open(path, "w", driver="GTiff", height=framed.shape[0], width=framed.shape[1], count=2,
                       dtype="uint8", crs="EPSG:32632", transform=transform, photometric="MINISBLACK",
                       alpha="YES") as dst:
        dst.write(np.stack([framed, alpha]))
    with rasterio.open(path) as ds:
        assert ds.count == 2 and ds.colorinterp[1] == rasterio.enums.ColorInterp.alpha
    info = open_field(path)
    _, valid = read_mask(info)
    assert valid.sum() == mask.size
    with_nodata = np.where(alpha > 0, framed, 255).astype(np.uint8)
    nodata = _write(tmp_path / "nodata.tif", with_nodata, "EPSG:32632", transform, nodata=255)
    a, b = _plan(nodata), _plan(path)
    assert a.planned.lanes_planned > 5
    assert (b.planned.lanes_total, b.planned.lanes_planned) == (a.planned.lanes_total, a.planned.lanes_planned)
    np.testing.assert_array_equal(b.planned.xy, a.planned.xy)


def test_two_bands_without_alpha_are_still_refused(tmp_path, mask):
    from deepway_gis.errors import InputError

    path = tmp_path / "two.tif"
    with rasterio.open(path, "w", driver="GTiff", height=mask.shape[0], width=mask.shape[1], count=2, dtype="uint8",
                       crs="EPSG:32632", transform=from_origin(500_000, 5_000_000, GSD, GSD)) as dst:
        dst.write(np.stack([mask, mask]).astype(np.uint8))
    with pytest.raises(InputError, match="single-band occupancy mask; two.tif has 2 bands"):
        open_field(path)


def _south_up(data, transform):
    """The same ground in a raster whose rows run north (positive N-S pixel size): the rows
    in reverse, the geotransform mirrored to match."""
    return data[::-1], transform @ Affine(1, 0, 0, 0, -1, data.shape[0])


def test_a_south_up_raster_plans_as_the_north_up_one(tmp_path, mask):
    """The network is not mirror-symmetric (a south-up copy of the dev set planned 6 lanes
    fewer): a mirrored raster is read with its rows in reverse, and plans the same path."""
    north = from_origin(500_000, 5_000_000, GSD, GSD)
    utm = _write(tmp_path / "north.tif", mask, "EPSG:32632", north)
    flipped, south = _south_up(mask, north)
    assert south.e > 0
    up = _write(tmp_path / "south.tif", flipped, "EPSG:32632", south)
    info = open_field(up)
    assert info.flip_rows and not open_field(utm).flip_rows
    np.testing.assert_allclose(tuple(info.transform), tuple(north), atol=1e-6)
    occ, _ = read_mask(info)
    np.testing.assert_array_equal(occ, mask > 0)
    a, b = _plan(utm), _plan(up)
    assert a.planned.lanes_planned == a.planned.lanes_total > 5
    assert (b.planned.lanes_total, b.planned.lanes_planned) == (a.planned.lanes_total, a.planned.lanes_planned)
    np.testing.assert_allclose(b.plan.path_lonlat, a.plan.path_lonlat, atol=1e-9)


@pytest.mark.parametrize("cached", [True, False])
def test_a_south_up_raster_reads_the_north_up_windows(tmp_path, mask, monkeypatch, cached):
    """Windows, shrinking reads and the covers of a mirrored raster, from the whole-raster
    cache or from the file, are those of the north-up raster; also with square-degree px."""
    from deepway_gis.field import raster

    if not cached:
        monkeypatch.setattr(raster, "FULL_CACHE_PX", 0)
    wide, deg = _square_degrees(mask, 50.0)
    for name, data, crs, transform in (("utm", mask, "EPSG:32632", from_origin(500_000, 5_000_000, GSD, GSD)),
                                       ("deg", wide, "EPSG:4326", deg)):
        raster._FULL.clear()
        north = open_field(_write(tmp_path / f"{name}_n.tif", data, crs, transform))
        flipped, mirrored = _south_up(data, transform)
        south = open_field(_write(tmp_path / f"{name}_s.tif", flipped, crs, mirrored))
        assert south.flip_rows and (south.width, south.height) == (north.width, north.height)
        for window, ratio in ((None, None), (Window(37, 51, 120, 90), None), (None, 2.6), (Window(10, 200, 150, 99), 1.7)):
            for a, b in zip(read_mask(north, window, ratio=ratio), read_mask(south, window, ratio=ratio)):
                np.testing.assert_array_equal(a, b)
        shape = (north.height // 3, north.width // 3)
        for a, b in zip(raster.read_mask_cover(north, None, shape, 3.0), raster.read_mask_cover(south, None, shape, 3.0)):
            np.testing.assert_array_equal(a, b)
