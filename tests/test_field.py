"""Stage ``field``: opening GeoTIFF masks, encodings, ground resolution, windowed reads, and
every bad input (message and exception). ``BAD_INPUTS`` is reused by test_info_cli.py."""

from __future__ import annotations

import math
import warnings

import cv2
import numpy as np
import pytest
import rasterio
from affine import Affine
from pyproj import Geod
from rasterio.crs import CRS as RioCRS
from rasterio.errors import NotGeoreferencedWarning
from rasterio.transform import from_origin
from rasterio.windows import Window

from deepway_gis.field import raster as field
from deepway_gis.errors import InputError

UTM = "EPSG:32632"
UTM_TR = from_origin(500000.0, 5000000.0, 0.25, 0.25)


def write_tif(path, data, crs=UTM, transform=UTM_TR, nodata=None, **profile):
    """A GeoTIFF of ``data`` (H, W) or (bands, H, W)."""
    data = np.asarray(data)
    bands = data[None] if data.ndim == 2 else data
    with warnings.catch_warnings():  # some tests write rasters without georeference on purpose
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(
            path, "w", driver="GTiff", width=bands.shape[2], height=bands.shape[1], count=bands.shape[0],
            dtype=bands.dtype, crs=crs, transform=transform, nodata=nodata, **profile,
        ) as ds:
            ds.write(bands)
    return path


def rows(h=120, w=160, spacing=10, width=2):
    """Horizontal rows of ``width`` px every ``spacing`` px, inside a margin of 10 px: uint8 0/1."""
    m = np.zeros((h, w), np.uint8)
    for y in range(10, h - 10, spacing):
        m[y : y + width, 10 : w - 10] = 1
    return m


# --- bad inputs: (id, maker(tmp_path) -> (path, invert), message fragment) -------------------


def _missing(tmp):
    return tmp / "nope.tif", False


def _directory(tmp):
    (tmp / "adir.tif").mkdir()
    return tmp / "adir.tif", False


def _text(tmp):
    p = tmp / "notes.tif"
    p.write_text("this is not a raster\n" * 20)
    return p, False


def _empty_file(tmp):
    p = tmp / "empty.tif"
    p.write_bytes(b"")
    return p, False


def _truncated(tmp):
    p = write_tif(tmp / "full.tif", rows(200, 200) * 255)
    data = p.read_bytes()
    q = tmp / "truncated.tif"
    q.write_bytes(data[: len(data) // 2])
    return q, False


def _png(tmp):
    p = tmp / "mask.png"
    cv2.imwrite(str(p), rows() * 255)
    return p, False


def _jpeg(tmp):
    p = tmp / "mask.jpg"
    cv2.imwrite(str(p), rows() * 255)
    return p, False


def _rgb(tmp):
    m = rows() * 255
    return write_tif(tmp / "ortho.tif", np.stack([m, m, m])), False


def _no_crs(tmp):
    return write_tif(tmp / "nocrs.tif", rows(), crs=None), False


def _identity_transform(tmp):
    return write_tif(tmp / "identity.tif", rows(), transform=Affine.identity()), False


def _zero_pixel(tmp):
    return write_tif(tmp / "zeropx.tif", rows(), transform=Affine(0.25, 0.0, 500000.0, 0.0, 0.0, 5000000.0)), False


def _local_crs(tmp):
    local = 'LOCAL_CS["site grid",UNIT["metre",1],AXIS["Easting",EAST],AXIS["Northing",NORTH]]'
    return write_tif(tmp / "local.tif", rows(), crs=RioCRS.from_wkt(local)), False


def _pole(tmp):
    return write_tif(tmp / "pole.tif", rows(), crs="EPSG:4326", transform=from_origin(10.0, 88.0, 1e-5, 1e-5)), False


def _one_px(tmp):
    return write_tif(tmp / "onepx.tif", np.ones((1, 1), np.uint8)), False


def _all_zero(tmp):
    return write_tif(tmp / "zeros.tif", np.zeros((64, 64), np.uint8)), False


def _all_occupied(tmp):
    return write_tif(tmp / "ones.tif", np.full((64, 64), 255, np.uint8)), False


def _all_occupied_inverted(tmp):
    return write_tif(tmp / "zeros_inv.tif", np.zeros((64, 64), np.uint8)), True


def _all_nan(tmp):
    return write_tif(tmp / "nan.tif", np.full((64, 64), np.nan, np.float32)), False


def _all_nodata(tmp):
    return write_tif(tmp / "nodata.tif", np.full((64, 64), 7, np.uint8), nodata=7), False


BAD_INPUTS = [
    ("missing", _missing, "nope.tif: no such file"),
    ("directory", _directory, "adir.tif: is a directory, not a GeoTIFF"),
    ("text", _text, "notes.tif: is not a raster deepway can read"),
    ("empty-file", _empty_file, "empty.tif: is empty (0 bytes)"),
    ("truncated", _truncated, "truncated.tif: cannot be read (truncated or corrupt?)"),
    ("png", _png, "mask.png: has no georeference"),
    ("jpeg", _jpeg, "mask.jpg: has no georeference"),
    ("rgb", _rgb, "deepway needs a single-band occupancy mask; ortho.tif has 3 bands (an RGB image?)"),
    ("no-crs", _no_crs, "nocrs.tif: has no CRS"),
    ("identity-transform", _identity_transform, "identity.tif: has a degenerate geotransform"),
    ("zero-pixel", _zero_pixel, "zeropx.tif: has a degenerate geotransform"),
    ("local-crs", _local_crs, "local.tif: has an engineering CRS (site grid); deepway needs a projected or geographic"),
    ("pole", _pole, "pole.tif: is near a pole (latitude 88.00 deg)"),
    ("one-px", _one_px, "onepx.tif: is only 1 x 1 px"),
    ("all-zero", _all_zero, "zeros.tif: has no occupied pixels"),
    ("all-occupied", _all_occupied, "ones.tif: every valid pixel is occupied"),
    ("all-occupied-inverted", _all_occupied_inverted, "zeros_inv.tif: every valid pixel is occupied (zero)"),
    ("all-nan", _all_nan, "nan.tif: has no valid pixels"),
    ("all-nodata", _all_nodata, "nodata.tif: has no valid pixels"),
]


@pytest.mark.parametrize("maker, message", [b[1:] for b in BAD_INPUTS], ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_raises_one_line_input_error(tmp_path, maker, message):
    path, invert = maker(tmp_path)
    with pytest.raises(InputError) as exc:
        info = field.open_field(path, invert=invert)
        field.check_occupancy(info)
    text = str(exc.value)
    assert message in text
    assert "\n" not in text


# --- encodings ----------------------------------------------------------------------------


def _encodings(m):
    m = m.astype(np.int64)
    outside = np.zeros_like(m, bool)
    outside[:, :5] = True
    f = m.astype(np.float32)
    nan_out = np.where(outside, np.nan, f).astype(np.float32)
    nd_out = np.where(outside, -9999.0, f).astype(np.float32)
    u8_nd = np.where(outside, 200, m * 255).astype(np.uint8)
    return outside, [
        ("u8-01", m.astype(np.uint8), None),
        ("u8-0255", (m * 255).astype(np.uint8), None),
        ("u16", (m * 1000).astype(np.uint16), None),
        ("i16", (m * -3).astype(np.int16), None),
        ("f32-nan", nan_out, None),
        ("f32-nodata", nd_out, -9999.0),
        ("u8-nodata", u8_nd, 200),
    ]


@pytest.mark.parametrize("case", range(7))
def test_encodings_give_the_same_mask(tmp_path, case):
    m = rows()
    m[:, :5] = 1  # under the "outside" part of the nodata encodings
    outside, encs = _encodings(m)
    name, data, nodata = encs[case]
    info = field.open_field(write_tif(tmp_path / f"{name}.tif", data, nodata=nodata))
    occ, valid = field.read_mask(info)
    has_outside = name in ("f32-nan", "f32-nodata", "u8-nodata")
    expect_valid = ~outside if has_outside else np.ones_like(outside)
    np.testing.assert_array_equal(valid, expect_valid)
    np.testing.assert_array_equal(occ, (m > 0) & expect_valid)
    frac = field.check_occupancy(info).occupied_fraction
    assert frac == pytest.approx(((m > 0) & expect_valid).sum() / expect_valid.sum())


def test_invert_flips_occupancy_and_keeps_nodata_out(tmp_path):
    m = rows()
    data = np.where(m > 0, 0, 255).astype(np.uint8)  # rows black, like the public PNGs
    data[:, :5] = 9
    info = field.open_field(write_tif(tmp_path / "inv.tif", data, nodata=9), invert=True)
    occ, valid = field.read_mask(info)
    assert not valid[:, :5].any()
    np.testing.assert_array_equal(occ[:, 5:], m[:, 5:] > 0)


def test_inverted_looking_mask_warns(tmp_path):
    data = 1 - rows()
    info = field.open_field(write_tif(tmp_path / "looks_inv.tif", data))
    occ = field.check_occupancy(info)
    assert occ.occupied_fraction > 0.8
    assert len(occ.warnings) == 1 and "looks inverted" in occ.warnings[0] and "--invert" in occ.warnings[0]
    info = field.open_field(tmp_path / "looks_inv.tif", invert=True)
    assert field.check_occupancy(info).warnings == []


# --- ground sample distance ------------------------------------------------------------------


def _info(tmp_path, crs, transform, name="g.tif"):
    return field.open_field(write_tif(tmp_path / name, rows(), crs=crs, transform=transform))


def test_gsd_metre_crs(tmp_path):
    info = _info(tmp_path, "EPSG:32755", from_origin(300000.0, 6000000.0, 0.08, 0.1))
    assert (info.gsd_x, info.gsd_y) == pytest.approx((0.08, 0.1))
    assert info.epsg == 32755 and "UTM zone 55S" in info.crs_name
    # px not square on the ground: read as 0.08 m squares (the finer axis's)
    assert "not square" in info.gsd_note and "read as 0.08 m squares" in info.gsd_note
    assert info.stretch == pytest.approx((1.0, 0.8)) and info.raster_shape == (120, 160)
    assert (info.width, info.height) == (160, 150)
    square = _info(tmp_path, "EPSG:32755", from_origin(300000.0, 6000000.0, 0.1, 0.1), "sq.tif")
    assert square.gsd_note is None and square.raster_shape is None and square.stretch == (1.0, 1.0)


def test_gsd_us_foot_crs(tmp_path):
    info = _info(tmp_path, "EPSG:2227", from_origin(6000000.0, 2100000.0, 1.0, 1.0))
    assert info.gsd_x == pytest.approx(1200 / 3937, rel=1e-9)  # one US survey foot
    assert info.gsd_y == pytest.approx(1200 / 3937, rel=1e-9)


def test_gsd_degree_crs_is_geodesic(tmp_path):
    lon0, lat0, step = 11.0, 45.0, 1e-5
    info = _info(tmp_path, "EPSG:4326", from_origin(lon0, lat0, step, step))
    geod = Geod(ellps="WGS84")
    clon, clat = lon0 + 80 * step, lat0 - 60 * step
    expect_x = geod.inv(clon, clat, clon + step, clat)[2]
    expect_y = geod.inv(clon, clat, clon, clat - step)[2]
    assert info.gsd_x == pytest.approx(expect_x, rel=1e-6)
    assert info.gsd_y == pytest.approx(expect_y, rel=1e-6)
    assert info.gsd_x == pytest.approx(0.7885, rel=2e-3)  # ~111.3 km * cos 45 deg per degree


def test_gsd_web_mercator_is_nominal_times_cos_lat(tmp_path):
    info = _info(tmp_path, "EPSG:3857", from_origin(1.2e6, 5.6e6, 0.3, 0.3))
    lat = info.centre_lonlat[1]
    assert info.gsd_x == pytest.approx(0.3 * math.cos(math.radians(lat)), rel=5e-3)
    assert info.gsd_y == pytest.approx(0.3 * math.cos(math.radians(lat)), rel=5e-3)
    assert "Web Mercator" in info.gsd_note and "nominal 0.3" in info.gsd_note


def test_gsd_rotated_and_sheared_transforms(tmp_path):
    rot = Affine.translation(500000.0, 5000000.0) @ Affine.rotation(30.0) @ Affine.scale(0.2, -0.3)
    info = _info(tmp_path, UTM, rot, "rot.tif")
    assert (info.gsd_x, info.gsd_y) == pytest.approx((0.2, 0.3))
    # read on square px of 0.2 m (the finer axis's), along the rotated column vector too
    assert info.metres_per_px(0.0) == pytest.approx(0.2)
    assert info.metres_per_px(math.pi / 2) == pytest.approx(0.2)
    shear = Affine(0.2, 0.1, 500000.0, 0.0, -0.3, 5000000.0)
    info = _info(tmp_path, UTM, shear, "shear.tif")
    assert (info.gsd_x, info.gsd_y) == pytest.approx((0.2, math.hypot(0.1, 0.3)))


def test_metres_per_px_along_a_diagonal(tmp_path):
    info = _info(tmp_path, UTM, from_origin(500000.0, 5000000.0, 0.3, 0.3))
    assert info.metres_per_px(math.atan2(1, 1)) == pytest.approx(0.3)
    # px not square: the virtual grid's are, 0.3 m along every direction
    info = _info(tmp_path, UTM, from_origin(500000.0, 5000000.0, 0.3, 0.4), "b.tif")
    for angle in (0.0, math.atan2(1, 1), math.pi / 2, 1.0):
        assert info.metres_per_px(angle) == pytest.approx(0.3)


# --- windowed and resampled reads ------------------------------------------------------------


def test_window_read_matches_the_array(tmp_path):
    m = rows(100, 140, spacing=7, width=1)
    m[::13, ::11] = 1
    info = field.open_field(write_tif(tmp_path / "w.tif", m))
    occ, valid = field.read_mask(info, window=Window(17, 9, 60, 41))
    np.testing.assert_array_equal(occ, m[9:50, 17:77] > 0)
    assert valid.all()


def test_downsampled_read_keeps_one_pixel_rows(tmp_path):
    m = rows(160, 160, spacing=13, width=1)
    info = field.open_field(write_tif(tmp_path / "thin.tif", m))
    occ, _ = field.read_mask(info, out_shape=(40, 40))
    n_rows = len(range(10, 150, 13))
    assert occ.shape == (40, 40)
    assert occ[:, 20].sum() == n_rows  # every row survives a 4x shrink, none is merged
    # nearest neighbour (every 4th src row) would lose most of them
    assert (m[2::4, 80] > 0).sum() < n_rows


def test_downsampled_inverted_read_uses_occupancy_not_raw_max(tmp_path):
    m = rows(160, 160, spacing=13, width=1)
    info = field.open_field(write_tif(tmp_path / "thin_inv.tif", (1 - m) * 255), invert=True)
    occ, _ = field.read_mask(info, out_shape=(40, 40))
    assert occ[:, 20].sum() == len(range(10, 150, 13))


def test_strips_assemble_like_a_whole_read(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    m = (rng.random((300, 257)) < 0.05).astype(np.uint8)
    path = write_tif(tmp_path / "tiled.tif", m, tiled=True, blockxsize=64, blockysize=64, compress="deflate")
    info = field.open_field(path)
    whole, _ = field.read_mask(info, out_shape=(70, 61))
    monkeypatch.setattr(field, "STRIP_PIXELS", 257 * 7)
    strips, _ = field.read_mask(info, out_shape=(70, 61))
    np.testing.assert_array_equal(whole, strips)
    full, _ = field.read_mask(info)
    np.testing.assert_array_equal(full, m > 0)


def test_large_rasters_measure_occupancy_on_a_sample(tmp_path, monkeypatch):
    rng = np.random.default_rng(5)
    m = (rng.random((400, 400)) < 0.2).astype(np.uint8)
    info = field.open_field(write_tif(tmp_path / "big.tif", m))
    monkeypatch.setattr(field, "SAMPLE_MAX_SIDE", 100)
    occ = field.check_occupancy(info)
    assert occ.sampled
    assert occ.occupied_fraction == pytest.approx(m.mean(), abs=0.03)


def test_resample_axis_maps_continuous_coordinates():
    a = np.zeros((1, 50), bool)
    a[0, 37] = True  # centre at x = 37.5
    down = field.resample_axis(a, 1, 50 / 13)
    assert np.flatnonzero(down[0]).tolist() == [int(37.5 / (50 / 13))]
    up = field.resample_axis(a, 1, 0.25)
    assert np.flatnonzero(up[0]).tolist() == [148, 149, 150, 151]  # [37, 38) * 4


def test_max_rule_shrink_is_an_or_of_each_segment():
    """The shrink ORs 8 px at a time (uint64) along rows, and transposes to shrink along
    columns; it must equal the plain OR of each segment on any shape, offset and stride
    (views of a larger mask included)."""
    rng = np.random.default_rng(3)
    for trial in range(80):
        a = rng.random(tuple(rng.integers(1, 400, 2))) < rng.random()
        if trial % 3 == 0:
            a = a[:, 1:]  # rows not starting on an 8-byte boundary
        if trial % 4 == 0:
            a = a[::2]
        ratio = float(rng.uniform(1.01, 9.0))
        for axis in (0, 1):
            n = a.shape[axis]
            starts = field._shrink_starts(n, ratio, field.resampled_length(n, ratio))
            if len(starts) == 0:
                continue
            ends = np.maximum(np.append(starts[1:], n), starts + 1)
            expect = np.stack([np.take(a, np.arange(s, e), axis=axis).any(axis=axis) for s, e in zip(starts, ends)],
                              axis=axis)
            assert np.array_equal(field._or_segments(a, axis, starts), expect), (trial, axis)


def test_enlarged_and_mixed_reads(tmp_path):
    rng = np.random.default_rng(8)
    m = rng.random((40, 30)) < 0.3
    info = field.open_field(write_tif(tmp_path / "small.tif", m.astype(np.uint8)))
    up, valid = field.read_mask(info, out_shape=(80, 60))
    np.testing.assert_array_equal(up, np.kron(m, np.ones((2, 2), bool)))
    assert valid.all()
    mixed, _ = field.read_mask(info, out_shape=(20, 60))
    expect = np.repeat(m[0::2] | m[1::2], 2, axis=1)
    np.testing.assert_array_equal(mixed, expect)


def test_a_small_raster_is_read_once_and_reread_when_it_changes(tmp_path):
    """The reads of one field slice one classified copy of a small raster; a new version of the
    file (a rerun after the user fixed the mask) is read again, never served stale."""
    import os

    path = write_tif(tmp_path / "f.tif", rows())
    info = field.open_field(path)
    occ, _ = field.read_mask(info)
    assert (occ == (rows() != 0)).all()
    sub, _ = field.read_mask(info, window=Window(10, 20, 50, 40))
    assert (sub == occ[20:60, 10:60]).all()
    flipped = np.where(rows() != 0, 0, 255).astype(np.uint8)
    write_tif(path, flipped)
    os.utime(path, ns=(1, 1))  # even with an old timestamp: the key is size and mtime
    occ2, _ = field.read_mask(field.open_field(path))
    assert (occ2 == (flipped != 0)).all()


@pytest.mark.parametrize("ratio", [800 / 554 * 1.0002, 1 / 0.6923394606663064, 0.37, 2.5])
def test_a_read_at_a_ratio_bins_both_axes_by_it(tmp_path, ratio):
    # net = src / ratio on both axes (georef.NetGrid), as scale.resample_mask: a read whose
    # rows were binned at height / out_h instead moved them by up to a fifth of a src px
    from deepway_gis.rows.scale import resample_mask

    rng = np.random.default_rng(11)
    m = rng.random((800, 120)) < 0.2
    info = field.open_field(write_tif(tmp_path / "r.tif", m.astype(np.uint8)))
    occ, valid = field.read_mask(info, ratio=ratio)
    np.testing.assert_array_equal(occ, resample_mask(m, 1 / ratio))
    assert valid.all()


@pytest.mark.parametrize("ratio", [0.125, 0.3, 1.0, 1.7])
def test_mask_cover_is_read_mask_cover_of_an_array(tmp_path, ratio, monkeypatch):
    rng = np.random.default_rng(4)
    m = (rng.random((90, 70)) < 0.1).astype(np.uint8)
    m[:5, :9] = 255  # nodata
    info = field.open_field(write_tif(tmp_path / "c.tif", m, nodata=255))
    shape = (int(np.ceil(90 / ratio)) + 3, int(np.ceil(70 / ratio)) + 2)  # past the edge too
    monkeypatch.setattr(field, "STRIP_PIXELS", 70 * 9)  # several strips
    rows_a, valid_a = field.read_mask_cover(info, None, shape, ratio)
    rows_b, valid_b = field.mask_cover(m == 1, m != 255, shape, ratio)
    np.testing.assert_array_equal(rows_a, rows_b)
    np.testing.assert_array_equal(valid_a, valid_b)
    assert rows_b.any() and not valid_b.all()
    rows_c, valid_c = field.mask_cover(m == 1, None, shape, ratio)  # every src px mapped
    np.testing.assert_array_equal(rows_c, rows_b)
    assert valid_c.sum() > valid_b.sum()
