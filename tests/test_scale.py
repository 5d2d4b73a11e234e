"""Stage ``scale``: row-spacing estimate on drawn fields, max-rule resampling, tiles, seams."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest
from rowfields import curved_field, straight_field
from test_field import write_tif

from deepway_gis.field import raster as field
from deepway_gis.detect import tiles as dtiles
from deepway_gis.rows import scale as rscale
from deepway_gis.rows import spacing as scale
from deepway_gis.errors import InputError
from deepway_gis.types import Detections, TileWindow


def straight_rows(size, spacing, angle_deg, thickness=1, holes=0.0, seed=0):
    """A square field of rows ``spacing`` px apart at ``angle_deg`` (rowfields.straight_field),
    rows filling most of a ``size`` px image; ``holes``: share of the area cut out in gaps."""
    n_rows = int(0.7 * size / spacing) + 1
    m, _, _ = straight_field(n_rows, spacing, 0.7 * size, angle_deg, size, thickness=thickness)
    if holes:
        m = m.astype(np.uint8)
        rng = np.random.default_rng(seed)
        for x, y in rng.integers(0, size, size=(int(holes * size * size / 40), 2)):
            cv2.circle(m, (int(x), int(y)), 4, 0, -1)
    return m.astype(bool)


def angle_error_deg(a, b):
    return abs((math.degrees(a - b) + 90.0) % 180.0 - 90.0)


@pytest.mark.parametrize("spacing", [6.0, 10.7, 17.0, 31.0])
@pytest.mark.parametrize("angle", [0.0, 17.0, 45.0, 73.0, 90.0, -30.0])
def test_spacing_and_angle_of_straight_rows(spacing, angle):
    est = scale.estimate_row_spacing(straight_rows(400, spacing, angle))
    assert est.spacing_px == pytest.approx(spacing, rel=0.05)
    assert angle_error_deg(est.angle, math.radians(angle)) < 1.0
    assert est.quality > 0.5
    assert -math.pi / 2 <= est.angle < math.pi / 2


@pytest.mark.parametrize("thickness", [3, 5])  # rows of radius 1 and 2 px
def test_thick_rows(thickness):
    est = scale.estimate_row_spacing(straight_rows(400, 14.0, 25.0, thickness=thickness))
    assert est.spacing_px == pytest.approx(14.0, rel=0.05)


def test_rows_with_holes():
    est = scale.estimate_row_spacing(straight_rows(400, 12.0, 60.0, holes=0.3))
    assert est.spacing_px == pytest.approx(12.0, rel=0.05)


@pytest.mark.parametrize("spacing", [9.0, 16.0])
def test_curved_rows(spacing):
    m, _, _ = curved_field(n_rows=int(140 / spacing), spacing=spacing, r0=110.0, size=300)
    est = scale.estimate_row_spacing(m)
    assert est.spacing_px == pytest.approx(spacing, rel=0.05)


def test_small_field_in_a_large_image():
    m = np.zeros((1500, 1500), bool)
    m[1200:1400, 300:500] = straight_rows(200, 11.0, 35.0)
    est = scale.estimate_row_spacing(m)
    assert est.spacing_px == pytest.approx(11.0, rel=0.05)
    assert angle_error_deg(est.angle, math.radians(35.0)) < 1.5


def test_mask_larger_than_the_window_is_analysed_where_rows_are():
    m = np.zeros((900, 1400), bool)
    m[100:790, 700:1390] = straight_rows(690, 13.0, -10.0)
    est = scale.estimate_row_spacing(m, max_px=400)
    assert est.spacing_px == pytest.approx(13.0, rel=0.05)


def test_empty_or_featureless_masks_raise():
    with pytest.raises(InputError, match="no occupied pixels"):
        scale.estimate_row_spacing(np.zeros((100, 100), bool))
    blob = np.zeros((100, 100), bool)
    blob[40:60, 40:60] = True
    with pytest.raises(InputError, match="fewer than"):
        scale.estimate_row_spacing(blob)


def test_resample_factor():
    assert rscale.resample_factor(20.0, 10.0) == 0.5
    with pytest.raises(ValueError):
        rscale.resample_factor(0.0, 10.0)


@pytest.mark.parametrize("factor", [0.5, 0.3, 0.137])
def test_downsampling_keeps_one_pixel_rows(factor):
    spacing = 1.0 / factor * 3.3  # rows stay >3 net px apart
    m = straight_rows(600, spacing, 0.0)
    n_rows = m[:, 300].sum()
    out = rscale.resample_mask(m, factor)
    assert out.shape == (math.floor((600 - 0.5) * factor) + 1,) * 2
    runs = np.count_nonzero(np.diff(out[:, out.shape[1] // 2].astype(int)) == 1) + int(out[0, out.shape[1] // 2])
    assert runs == n_rows


def test_diagonal_one_pixel_rows_stay_connected_after_shrinking():
    m = straight_rows(400, 20.0, 37.0)
    out = rscale.resample_mask(m, 0.25)
    n_src = cv2.connectedComponents(m.astype(np.uint8), connectivity=8)[0]
    n_out = cv2.connectedComponents(out.astype(np.uint8), connectivity=8)[0]
    assert n_out == n_src


def test_resample_maps_continuous_coordinates_exactly():
    m = np.zeros((100, 100), bool)
    m[63, 21] = True  # centre (21.5, 63.5) src px
    for factor in (0.37, 2.6):
        out = rscale.resample_mask(m, factor)
        ys, xs = np.nonzero(out)
        # the net pixels that hold the point src * factor
        assert int(21.5 * factor) in xs and int(63.5 * factor) in ys
        if factor > 1:  # nearest neighbour: exactly the net pixels whose centres fall in the src pixel
            assert xs.min() >= math.ceil(21 * factor - 0.5) and xs.max() < math.ceil(22 * factor - 0.5)


def test_upsampling_is_nearest():
    m = np.array([[1, 0], [0, 1]], bool)
    np.testing.assert_array_equal(rscale.resample_mask(m, 2.0), np.kron(m, np.ones((2, 2), bool)))


@pytest.mark.parametrize("h, w, tile, overlap", [(800, 800, 800, 96), (1000, 2500, 800, 96), (801, 3000, 512, 100), (300, 5000, 800, 96)])
def test_tile_windows_cover_the_grid_with_overlap(h, w, tile, overlap):
    tiles = dtiles.tile_windows(h, w, tile, overlap)
    cover = np.zeros((h, w), int)
    for t in tiles:
        assert t.col_off >= 0 and t.row_off >= 0 and t.col_off + t.width <= w and t.row_off + t.height <= h
        assert t.width == min(tile, w) and t.height == min(tile, h)
        cover[t.row_off : t.row_off + t.height, t.col_off : t.col_off + t.width] += 1
    assert cover.min() >= 1
    cols = sorted({t.col_off for t in tiles})
    for a, b in itertools.pairwise(cols):
        assert a + min(tile, w) - b >= overlap


def _tile_detections(points, conf, tiles):
    """What a perfect detector returns on each tile: the points inside it, in tile px."""
    out = []
    for t in tiles:
        inside = (points[:, 0] >= t.col_off) & (points[:, 0] < t.col_off + t.width)
        inside &= (points[:, 1] >= t.row_off) & (points[:, 1] < t.row_off + t.height)
        out.append((Detections(points[inside] - [t.col_off, t.row_off], conf[inside]), t))
    return out


def test_merge_gives_each_point_once():
    rng = np.random.default_rng(1)
    points = rng.uniform(0, [2000, 1300], size=(400, 2))
    points = points[np.argsort(points[:, 0])]
    keep = np.ones(len(points), bool)
    for i in range(len(points)):  # make them >= 10 px apart
        if keep[i]:
            close = np.linalg.norm(points - points[i], axis=1) < 10
            close[i] = False
            keep &= ~close
    points = points[keep]
    tiles = dtiles.tile_windows(1300, 2000, 800, 200)
    merged = dtiles.merge_tile_detections(_tile_detections(points, np.full(len(points), 0.95), tiles), 8.0)
    assert len(merged) == len(points)
    got = merged.xy[np.lexsort(merged.xy.T[::-1])]
    np.testing.assert_allclose(got, points[np.lexsort(points.T[::-1])])


def test_merge_prefers_the_tile_that_sees_a_point_from_its_centre():
    tiles = [TileWindow(0, 0, 800, 800), TileWindow(600, 0, 800, 800)]
    # the same waypoint seen near the right edge of tile 0 (shifted by 3 px) and well inside tile 1
    dets = [
        (Detections(np.array([[795.0, 400.0]]), np.array([0.99])), tiles[0]),
        (Detections(np.array([[192.0, 400.0]]), np.array([0.91])), tiles[1]),
    ]
    merged = dtiles.merge_tile_detections(dets, 8.0)
    assert len(merged) == 1
    np.testing.assert_allclose(merged.xy, [[792.0, 400.0]])
    assert merged.conf[0] == pytest.approx(0.91)


def test_merge_suppresses_across_seams():
    tiles = [TileWindow(0, 0, 800, 800), TileWindow(600, 0, 800, 800)]
    # two detections of one waypoint 4 px apart, each kept by its own tile (seam at x = 700)
    dets = [
        (Detections(np.array([[698.0, 400.0]]), np.array([0.95])), tiles[0]),
        (Detections(np.array([[102.0, 400.0]]), np.array([0.97])), tiles[1]),
    ]
    merged = dtiles.merge_tile_detections(dets, 8.0)
    assert len(merged) == 1
    np.testing.assert_allclose(merged.xy, [[702.0, 400.0]])
    assert len(dtiles.merge_tile_detections([], 8.0)) == 0


@pytest.mark.parametrize("h, w", [(1200, 300), (900, 1300)])
def test_field_spacing_of_a_raster_larger_than_the_window(tmp_path, h, w):
    m = np.zeros((h, w), bool)
    side = min(h, w) - 40
    m[20 : 20 + side, 20 : 20 + side] = straight_rows(side, 12.0, 80.0)
    info = field.open_field(write_tif(tmp_path / "big.tif", m.astype(np.uint8)))
    est = scale.estimate_field_row_spacing(info, max_px=256)
    assert est.spacing_px == pytest.approx(12.0, rel=0.05)
    assert scale.row_spacing_m(info, est) == pytest.approx(12.0 * 0.25, rel=0.05)


def test_field_spacing_of_very_coarse_rows_falls_back_to_the_decimated_read(tmp_path):
    m = straight_rows(1600, 150.0, 0.0, thickness=3)
    info = field.open_field(write_tif(tmp_path / "coarse.tif", m.astype(np.uint8)))
    est = scale.estimate_field_row_spacing(info, max_px=256)
    assert est.spacing_px == pytest.approx(150.0, rel=0.05)
