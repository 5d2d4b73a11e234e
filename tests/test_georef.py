"""Stage ``georef``: every conversion and its inverse; property tests of the whole chain."""

from __future__ import annotations

import numpy as np
import pytest
from affine import Affine
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod
from rasterio.crs import CRS as RioCRS

from deepway_gis import georef
from deepway_gis.georef import NetGrid


def test_net_src_round_trip_and_definition():
    g = NetGrid(scale=0.4, col_off=1200.0, row_off=-35.0)
    net = np.array([[0.0, 0.0], [10.5, 3.25], [799.5, 799.5]])
    src = georef.net_to_src(net, g)
    np.testing.assert_allclose(src, net / 0.4 + [1200.0, -35.0])
    np.testing.assert_allclose(georef.src_to_net(src, g), net)


def test_src_crs_uses_pixel_centres_at_half():
    t = Affine(0.25, 0.0, 500000.0, 0.0, -0.25, 5000000.0)
    centre_of_first_pixel = georef.src_to_crs([[0.5, 0.5]], t)
    np.testing.assert_allclose(centre_of_first_pixel, [[500000.125, 4999999.875]])
    np.testing.assert_allclose(georef.crs_to_src(centre_of_first_pixel, t), [[0.5, 0.5]])


def test_crs_lonlat_is_lon_first_for_every_kind_of_crs_argument():
    xy = np.array([[500000.0, 5000000.0]])  # UTM 32N central meridian = 9 E
    for crs in ("EPSG:32632", 32632, RioCRS.from_epsg(32632)):
        ll = georef.crs_to_lonlat(xy, crs)
        assert ll[0, 0] == pytest.approx(9.0)
        assert 45.0 < ll[0, 1] < 45.2
    np.testing.assert_allclose(georef.lonlat_to_crs(ll, "EPSG:32632"), xy, atol=1e-6)


def test_geographic_crs_keeps_lon_first():
    ll = georef.crs_to_lonlat([[11.0, 45.0]], "EPSG:4326")
    np.testing.assert_allclose(ll, [[11.0, 45.0]])


def test_geodesic_length():
    geod = Geod(ellps="WGS84")
    line = np.array([[11.0, 45.0], [11.001, 45.0], [11.001, 45.001]])
    expect = geod.inv(11.0, 45.0, 11.001, 45.0)[2] + geod.inv(11.001, 45.0, 11.001, 45.001)[2]
    assert georef.geodesic_length_m(line) == pytest.approx(expect)
    assert georef.geodesic_length_m(line[:1]) == 0.0


def test_bad_point_arrays_are_refused():
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        georef.src_to_crs(np.zeros(3), Affine.identity())


def test_whole_chain_net_to_lonlat_and_back():
    t = Affine(0.1, 0.0, 300000.0, 0.0, -0.1, 6000000.0)
    g = NetGrid(0.8, 400.0, 250.0)
    net = np.array([[12.5, 700.25], [0.5, 0.5]])
    ll = georef.net_to_lonlat(net, g, t, "EPSG:32755")
    assert np.all(ll[:, 1] < 0)  # southern hemisphere
    np.testing.assert_allclose(georef.lonlat_to_net(ll, g, t, "EPSG:32755"), net, atol=1e-6)


# CRSs with a plausible origin (x0, y0 in CRS units) and pixel size range for each.
CRS_CASES = {
    "EPSG:32632": ((300000.0, 700000.0), (4.0e6, 5.5e6), (0.02, 1.0)),  # UTM 32N, metres
    "EPSG:32755": ((300000.0, 700000.0), (5.5e6, 7.5e6), (0.02, 1.0)),  # UTM 55S, metres
    "EPSG:3857": ((-1.5e7, 1.5e7), (-8.0e6, 8.0e6), (0.02, 1.0)),  # Web Mercator, metres
    "EPSG:2227": ((5.8e6, 6.3e6), (1.9e6, 2.3e6), (0.05, 3.0)),  # California 3, US feet
    "EPSG:4326": ((-170.0, 170.0), (-70.0, 70.0), (2e-7, 1e-5)),  # geographic, degrees
}


@st.composite
def raster_frames(draw):
    code = draw(st.sampled_from(sorted(CRS_CASES)))
    (x_lo, x_hi), (y_lo, y_hi), (p_lo, p_hi) = CRS_CASES[code]
    x0 = draw(st.floats(x_lo, x_hi))
    y0 = draw(st.floats(y_lo, y_hi))
    px = draw(st.floats(p_lo, p_hi))
    py = px * draw(st.floats(0.5, 2.0))
    angle = draw(st.floats(-180.0, 180.0))
    shear = draw(st.floats(-20.0, 20.0))
    t = Affine.translation(x0, y0) @ Affine.rotation(angle) @ Affine.shear(shear, 0.0) @ Affine.scale(px, -py)
    pts = draw(st.lists(st.tuples(st.floats(0.0, 20000.0), st.floats(0.0, 20000.0)), min_size=1, max_size=20))
    return code, t, np.array(pts, float)


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(raster_frames())
def test_pixel_crs_lonlat_round_trip_within_1e6_px(frame):
    code, t, src = frame
    ll = georef.src_to_lonlat(src, t, code)
    assert np.all(np.isfinite(ll)) and np.all(np.abs(ll[:, 1]) <= 90.0)
    back = georef.lonlat_to_src(ll, t, code)
    np.testing.assert_allclose(back, src, rtol=0, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(raster_frames(), st.floats(0.05, 8.0), st.floats(0.0, 19000.0), st.floats(0.0, 19000.0))
def test_net_to_lonlat_round_trip_within_1e6_px(frame, scale, col_off, row_off):
    code, t, src = frame
    g = NetGrid(scale, col_off, row_off)
    net = georef.src_to_net(src, g)
    back = georef.lonlat_to_net(georef.net_to_lonlat(net, g, t, code), g, t, code)
    np.testing.assert_allclose(back, net, rtol=0, atol=1e-6 * max(1.0, scale))
