"""Stage ``georef``: every coordinate conversion of deepway, and nothing else.

Frames (all points are (N, 2) float arrays, x first):

- ``net px``: the grid the network sees, after rescaling and tiling; continuous coordinates.
- ``src px``: the raster's pixels, continuous: the centre of pixel (col i, row j) is
  (i + 0.5, j + 0.5), its top-left corner (i, j) (rasterio's convention for ``transform``).
- ``crs``: the raster CRS's own units, in rasterio's axis order (x = easting or longitude).
- ``lonlat``: WGS84 (EPSG:4326) longitude, latitude in degrees, as GeoJSON wants.

``net`` -> ``src`` is ``src = net / scale + (col_off, row_off)`` (``NetGrid``);
``src`` -> ``crs`` is the raster's affine transform; ``crs`` -> ``lonlat`` is pyproj with
``always_xy=True``. Each has its inverse.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from affine import Affine
from pyproj import CRS, Geod, Transformer

WGS84 = CRS.from_epsg(4326)
_GEOD = Geod(ellps="WGS84")


@dataclass(frozen=True)
class NetGrid:
    """How a network grid sits on the raster: ``src = net / scale + (col_off, row_off)``.

    scale: net px per src px (``scale.resample_mask``'s factor); col_off, row_off: src px of
    the net grid's top-left corner (a tile's or window's offset).
    """

    scale: float = 1.0
    col_off: float = 0.0
    row_off: float = 0.0


def _points(xy) -> np.ndarray:
    a = np.asarray(xy, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"expected an (N, 2) array of points, got shape {a.shape}")
    return a


def net_to_src(xy_net, grid: NetGrid) -> np.ndarray:
    """(N, 2) net px -> (N, 2) src px."""
    return _points(xy_net) / grid.scale + np.array([grid.col_off, grid.row_off])


def src_to_net(xy_src, grid: NetGrid) -> np.ndarray:
    """(N, 2) src px -> (N, 2) net px."""
    return (_points(xy_src) - np.array([grid.col_off, grid.row_off])) * grid.scale


def src_to_crs(xy_src, transform: Affine) -> np.ndarray:
    """(N, 2) src px (continuous) -> (N, 2) crs, with the raster's affine transform."""
    p = _points(xy_src)
    t = transform
    return np.stack([t.a * p[:, 0] + t.b * p[:, 1] + t.c, t.d * p[:, 0] + t.e * p[:, 1] + t.f], axis=1)


def crs_to_src(xy_crs, transform: Affine) -> np.ndarray:
    """(N, 2) crs -> (N, 2) src px (continuous)."""
    return src_to_crs(xy_crs, ~transform)


@lru_cache(maxsize=64)
def _transformer(src_wkt: str, dst_wkt: str) -> Transformer:
    return Transformer.from_crs(CRS.from_wkt(src_wkt), CRS.from_wkt(dst_wkt), always_xy=True)


@lru_cache(maxsize=64)
def _wkt_cached(crs) -> str:
    return CRS.from_user_input(crs).to_wkt()


def _wkt(crs) -> str:
    """WKT of anything pyproj understands: a rasterio or pyproj CRS, "EPSG:32632", 32632
    (remembered: a field's lines are transformed one by one, and parsing a CRS costs more
    than transforming a line)."""
    try:
        return _wkt_cached(crs)
    except TypeError:  # not hashable
        return CRS.from_user_input(crs).to_wkt()


_WGS84_WKT = WGS84.to_wkt()


def crs_to_lonlat(xy_crs, crs) -> np.ndarray:
    """(N, 2) crs -> (N, 2) lonlat (WGS84 longitude, latitude in degrees)."""
    p = _points(xy_crs)
    lon, lat = _transformer(_wkt(crs), _WGS84_WKT).transform(p[:, 0], p[:, 1], errcheck=True)
    return np.stack([lon, lat], axis=1)


def lonlat_to_crs(xy_lonlat, crs) -> np.ndarray:
    """(N, 2) lonlat (WGS84 longitude, latitude) -> (N, 2) crs."""
    p = _points(xy_lonlat)
    x, y = _transformer(_WGS84_WKT, _wkt(crs)).transform(p[:, 0], p[:, 1], errcheck=True)
    return np.stack([x, y], axis=1)


def src_to_lonlat(xy_src, transform: Affine, crs) -> np.ndarray:
    """(N, 2) src px -> (N, 2) lonlat."""
    return crs_to_lonlat(src_to_crs(xy_src, transform), crs)


def lonlat_to_src(xy_lonlat, transform: Affine, crs) -> np.ndarray:
    """(N, 2) lonlat -> (N, 2) src px."""
    return crs_to_src(lonlat_to_crs(xy_lonlat, crs), transform)


def wrap_lon(lonlat: np.ndarray) -> np.ndarray:
    """lonlat (N, 2) with longitudes in [-180, 180) (an EPSG:4326 raster of a Pacific-centred
    warp runs past 180, which an autopilot's range check refuses)."""
    out = np.array(lonlat, float).reshape(-1, 2)
    off = (out[:, 0] < -180.0) | (out[:, 0] >= 180.0)  # (the others unchanged to the last bit)
    out[off, 0] = np.mod(out[off, 0] + 180.0, 360.0) - 180.0
    return out


def crosses_antimeridian(lonlat: np.ndarray) -> bool:
    """Whether a polyline (N, 2) of wrapped longitudes jumps across 180 degrees."""
    lon = np.asarray(lonlat, float).reshape(-1, 2)[:, 0]
    return bool(len(lon) > 1 and np.any(np.abs(np.diff(lon)) > 180.0))


def net_to_lonlat(xy_net, grid: NetGrid, transform: Affine, crs) -> np.ndarray:
    """(N, 2) net px -> (N, 2) lonlat: the whole chain net -> src -> crs -> lonlat, longitudes
    in [-180, 180) (``wrap_lon``): what every output is written in."""
    return wrap_lon(src_to_lonlat(net_to_src(xy_net, grid), transform, crs))


def lonlat_to_net(xy_lonlat, grid: NetGrid, transform: Affine, crs) -> np.ndarray:
    """(N, 2) lonlat -> (N, 2) net px."""
    return src_to_net(lonlat_to_src(xy_lonlat, transform, crs), grid)


def geodesic_length_m(xy_lonlat) -> float:
    """Length in metres on the WGS84 ellipsoid of a polyline given as (N, 2) lonlat."""
    p = _points(xy_lonlat)
    if len(p) < 2:
        return 0.0
    return float(_GEOD.line_length(p[:, 0], p[:, 1]))


def geodesic_steps(lonlat_from, lonlat_to) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth (degrees clockwise from north) and distance (m) of each (N, 2) lonlat step."""
    a, b = _points(lonlat_from), _points(lonlat_to)
    az, _, dist = _GEOD.inv(a[:, 0], a[:, 1], b[:, 0], b[:, 1])
    return np.asarray(az, float), np.asarray(dist, float)
