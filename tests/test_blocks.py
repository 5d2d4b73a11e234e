"""Stage ``blocks``: a raster split into its blocks of rows, parcels placed on a raster, and
one part planned on its own window. Fields are drawn here (``rowfields.straight_field``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from rowfields import straight_field
from test_field import rows, write_tif

from deepway_gis import georef
from deepway_gis.field.parcels import FieldPart, polygon_mask, read_parcels, read_part, whole_raster
from deepway_gis.rows.blocks import find_blocks, parcel_parts, split_field
from deepway_gis.errors import InputError
from deepway_gis.field.raster import open_field

# Top-left corners (row, col) of three 240 x 240 px blocks of rows, far apart.
CORNERS = ((0, 380), (20, 0), (300, 200))
ANGLES = (0.0, 30.0, -60.0)


def three_blocks(h=560, w=640) -> np.ndarray:
    """(H, W) uint8 mask of three blocks of 8 rows 12 px apart at different angles."""
    big = np.zeros((h, w), np.uint8)
    for (r, c), a in zip(CORNERS, ANGLES):
        m, _, _ = straight_field(n_rows=8, spacing=12.0, length=150.0, angle_deg=a, size=240)
        big[r : r + 240, c : c + 240] |= m
    return big


def _cover(parts, shape) -> list[np.ndarray]:
    h, w = shape
    return [polygon_mask(p.polygon, (0, 0, w, h), shape) for p in parts]


def test_three_blocks_are_three_parts_in_a_stable_order(tmp_path):
    mask = three_blocks()
    mask[540:545, 600:606] = 1  # a speck: far below the minimum block area
    info = open_field(write_tif(tmp_path / "farm.tif", mask))
    parts = find_blocks(info)
    assert [p.field_id for p in parts] == ["farm-1", "farm-2", "farm-3"]
    tops = [p.polygon.bounds[1] for p in parts]  # sorted by the top edge of each block
    assert tops == sorted(tops)
    covers = _cover(parts, mask.shape)
    occupied = mask.astype(bool)
    speck = np.zeros_like(occupied)
    speck[540:545, 600:606] = True
    # every row pixel belongs to exactly one block (the speck to none)
    count = np.sum(covers, axis=0)
    assert np.all(count[occupied & ~speck] == 1)
    assert not np.any(count[speck])
    for p in parts:
        c0, r0, w, h = p.window
        b = p.polygon.bounds
        assert c0 <= b[0] and r0 <= b[1] and c0 + w >= min(b[2], 640) and r0 + h >= min(b[3], 560)
    assert find_blocks(info) == parts


def test_one_block_is_the_whole_raster(tmp_path):
    info = open_field(write_tif(tmp_path / "one.tif", rows(200, 240, spacing=12)))
    (part,) = find_blocks(info)
    assert part.field_id == "one" and part.window == (0, 0, 240, 200) and part.polygon is None
    assert part.spacing is not None and part.spacing.spacing_px == pytest.approx(12, rel=0.05)


def test_a_missing_row_and_holes_do_not_split_a_block(tmp_path):
    m = rows(300, 300, spacing=12)
    m[130:134] = 0  # one row missing: a gap of two spacings
    m[:, 150:160] = 0  # a hole of 10 px across every row (less than 1.5 spacings)
    info = open_field(write_tif(tmp_path / "holes.tif", m))
    (part,) = find_blocks(info)
    assert part.polygon is None


def test_split_field_checks_the_raster_first(tmp_path):
    with pytest.raises(InputError, match="has no occupied pixels"):
        split_field(write_tif(tmp_path / "empty.tif", np.zeros((64, 64), np.uint8)))


def test_read_part_is_background_outside_the_polygon(tmp_path):
    mask = three_blocks()
    info = open_field(write_tif(tmp_path / "farm.tif", mask))
    parts = find_blocks(info)
    p = parts[2]
    c0, r0, w, h = p.window
    got = read_part(info, p, (h, w))
    want = mask[r0 : r0 + h, c0 : c0 + w].astype(bool) & polygon_mask(p.polygon, p.window, (h, w))
    np.testing.assert_array_equal(got, want)
    assert got.any()
    whole = read_part(info, whole_raster(info), mask.shape)
    np.testing.assert_array_equal(whole, mask.astype(bool))


def _parcels_geojson(tmp_path, info, boxes, props, name="parcels.geojson"):
    """WGS84 polygons around src px boxes (c0, r0, c1, r1) of the raster."""
    feats = []
    for (c0, r0, c1, r1), pr in zip(boxes, props):
        ring = np.array([[c0, r0], [c1, r0], [c1, r1], [c0, r1], [c0, r0]], float)
        ll = georef.src_to_lonlat(ring, info.transform, info.crs)
        feats.append({"type": "Feature", "properties": pr,
                      "geometry": {"type": "Polygon", "coordinates": [ll.tolist()]}})
    path = tmp_path / name
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def test_parcels_in_wgs84_over_a_utm_raster(tmp_path):
    mask = three_blocks()
    info = open_field(write_tif(tmp_path / "farm.tif", mask))
    assert info.epsg == 32632
    boxes = [(375, -5, 625, 245), (-5, 15, 245, 265), (10_000, 10_000, 10_100, 10_100)]
    props = [{"id": "P7", "name": "north", "crop": "vine"}, {"id": "P9", "name": "west", "crop": "vine"},
             {"id": "far", "name": "away", "crop": "olive"}]
    layer = read_parcels(_parcels_geojson(tmp_path, info, boxes, props))
    parts = parcel_parts(info, layer)
    assert [p.field_id for p in parts] == ["P7", "P9"]  # the third is outside the raster
    # ... and said so, with the first parcel's report (it was dropped without a word)
    assert parts[0].warnings == ("farm: 1 parcel(s) of the layer do not overlap the raster and are not planned: far",)
    assert parts[1].warnings == ()
    assert parts[0].attrs == {"id": "P7", "name": "north"}
    covers = _cover(parts, mask.shape)
    for cover, (r, c) in zip(covers, (CORNERS[0], CORNERS[1])):
        block = np.zeros(mask.shape, bool)
        block[r : r + 240, c : c + 240] = mask[r : r + 240, c : c + 240] > 0
        assert np.all(cover[block])
    # the window holds the parcel plus a margin, clipped to the raster
    c0, r0, w, _ = parts[0].window
    assert r0 == 0 and c0 < 375 and c0 + w == 640


def test_parcel_attributes_without_id_or_name_are_all_scalar_columns(tmp_path):
    info = open_field(write_tif(tmp_path / "farm.tif", three_blocks()))
    layer = read_parcels(_parcels_geojson(tmp_path, info, [(375, -5, 625, 245), (375, -5, 625, 245)],
                                          [{"block": 4, "area_ha": 1.5}, {"block": 4, "area_ha": 1.5}]))
    a, b = parcel_parts(info, layer)
    assert a.attrs == {"block": 4, "area_ha": 1.5}
    assert (a.field_id, b.field_id) == ("farm-1", "farm-2")


def test_duplicate_parcel_ids_are_made_unique(tmp_path):
    info = open_field(write_tif(tmp_path / "farm.tif", three_blocks()))
    layer = read_parcels(_parcels_geojson(tmp_path, info, [(375, -5, 625, 245), (-5, 15, 245, 265)],
                                          [{"name": "A"}, {"name": "A"}]))
    assert [p.field_id for p in parcel_parts(info, layer)] == ["A", "A-2"]


def test_bad_parcel_files(tmp_path):
    info = open_field(write_tif(tmp_path / "farm.tif", three_blocks()))
    with pytest.raises(InputError, match="no such parcel file"):
        read_parcels(tmp_path / "nope.gpkg")
    (tmp_path / "junk.gpkg").write_text("not a geopackage")
    with pytest.raises(InputError, match="cannot be read as a parcel layer"):
        read_parcels(tmp_path / "junk.gpkg")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="must be a"):
        read_parcels(tmp_path / "notes.txt")
    points = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": 1}, "geometry": {"type": "Point", "coordinates": [9.0, 45.0]}}]}
    (tmp_path / "points.geojson").write_text(json.dumps(points))
    with pytest.raises(InputError, match="holds no polygons"):
        read_parcels(tmp_path / "points.geojson")
    far = read_parcels(_parcels_geojson(tmp_path, info, [(10_000, 10_000, 10_100, 10_100)], [{"id": 1}],
                                        name="far.geojson"))
    with pytest.raises(InputError, match="no parcel overlaps the raster"):
        parcel_parts(info, far)


@pytest.mark.filterwarnings("ignore:'crs' was not provided")
def test_shapefile_without_prj_has_no_crs(tmp_path):
    import geopandas as gpd
    from shapely.geometry import box

    gpd.GeoDataFrame({"id": [1]}, geometry=[box(0, 0, 1, 1)], crs=None).to_file(tmp_path / "p.shp")
    with pytest.raises(InputError, match="has no CRS"):
        read_parcels(tmp_path / "p.shp")


def test_part_carries_its_window_and_attrs_into_the_plan(tmp_path):
    pytest.importorskip("onnx")
    from test_plan_cli import tiny_model

    from deepway_gis.pipeline import plan_field

    model = tiny_model(tmp_path / "tiny.onnx")
    path = write_tif(tmp_path / "farm.tif", three_blocks())
    info = open_field(path)
    part = FieldPart("B", (380, 0, 240, 240), None, {"id": "B", "owner": "x"})
    res = plan_field(path, model_path=model, part=part)
    assert res.plan.field_id == "B" and res.plan.attrs == {"id": "B", "owner": "x"}
    assert (res.grid.col_off, res.grid.row_off) == (380.0, 0.0)
    assert abs(res.mask.shape[0] - 240) <= 5  # rows 12 px apart: about the network's scale
    whole = plan_field(path, model_path=model)
    as_part = plan_field(path, model_path=model, part=whole_raster(info))
    np.testing.assert_array_equal(whole.mask, as_part.mask)
    assert whole.grid == as_part.grid and whole.plan.field_id == as_part.plan.field_id == "farm"
