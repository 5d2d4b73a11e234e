"""The clearance a planned path keeps from a mask's rows, measured by brute force.

    python benchmarks/check_clearance.py FIELD.tif PLAN.gpkg [LAYER] [--clearance 0.3]

Every line of the layer (default: the GeoPackage's ``path``, or the file's only layer) is
sampled every 1/20 of a source pixel; each sample's distance to the nearest occupied pixel's
*rectangle* (its edges, not its centre; px need not be square on the ground) is computed exactly
over the pixels around it. Prints the
minimum in metres and the share of samples closer than the clearance. Independent of the
planner's own checks (no numba, no deepway import), so it can judge them.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pyogrio
import rasterio
from pyproj import Geod


def metres_per_px(ds) -> tuple[float, float]:
    """Ground metres of one px step along x and along y (at the raster's centre in a
    geographic CRS: a square-degree px is narrower than it is tall)."""
    if ds.crs is not None and ds.crs.is_geographic:
        lon, lat = ds.transform * (ds.width / 2, ds.height / 2)
        geod = Geod(ellps="WGS84")
        return geod.inv(lon, lat, lon + abs(ds.res[0]), lat)[2], geod.inv(lon, lat, lon, lat + abs(ds.res[1]))[2]
    return float(ds.res[0]), float(ds.res[1])


def distances_m(rows: np.ndarray, p: np.ndarray, res: tuple[float, float], within_m: float) -> np.ndarray:
    """(N,) ground metres from each point p (N, 2) (x, y raster px, continuous) to the nearest
    True pixel's rectangle of ``rows`` (res: metres per px along x and y), exactly where one
    lies within ``within_m`` (inf where none does)."""
    mx, my = res
    reach = int(math.ceil(within_m / min(res))) + 2
    best = np.full(len(p), np.inf)
    cx, cy = np.floor(p[:, 0]).astype(int), np.floor(p[:, 1]).astype(int)
    for oy in range(-reach, reach + 1):
        for ox in range(-reach, reach + 1):
            ix, iy = cx + ox, cy + oy
            inside = (ix >= 0) & (iy >= 0) & (ix < rows.shape[1]) & (iy < rows.shape[0])
            hit = np.zeros(len(p), bool)
            hit[inside] = rows[iy[inside], ix[inside]]
            dx = np.maximum(np.maximum(ix - p[:, 0], p[:, 0] - ix - 1), 0)
            dy = np.maximum(np.maximum(iy - p[:, 1], p[:, 1] - iy - 1), 0)
            best = np.where(hit, np.minimum(best, np.hypot(dx * mx, dy * my)), best)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("field")
    ap.add_argument("plan")
    ap.add_argument("layer", nargs="?", default=None)
    ap.add_argument("--clearance", type=float, default=0.3, help="metres (default 0.3)")
    args = ap.parse_args(argv)
    with rasterio.open(args.field) as ds:
        rows = ds.read(1) != 0
        if ds.nodata is not None:
            rows &= ds.read(1) != ds.nodata
        inv, crs, res = ~ds.transform, ds.crs, metres_per_px(ds)
        step = min(abs(ds.res[0]), abs(ds.res[1])) / 20
    layer = args.layer
    if layer is None and args.plan.endswith(".gpkg"):
        layer = "path"
    df = pyogrio.read_dataframe(args.plan, layer=layer).to_crs(crs)
    pts = []
    for geom in df.geometry:
        for line in [geom] if geom.geom_type == "LineString" else list(geom.geoms):
            xy = np.asarray(line.segmentize(step).coords)[:, :2]
            c, r = inv * (xy[:, 0], xy[:, 1])
            pts.append(np.stack([c, r], axis=1))
    p = np.concatenate(pts)
    d = distances_m(rows, p, res, args.clearance)
    print(f"{args.plan}: minimum distance to the rows' pixel edges {d.min():.4f} m over {len(p)} samples; "
          f"closer than {args.clearance} m: {np.mean(d < args.clearance):.5f} of them")
    return 0 if d.min() >= args.clearance else 1


if __name__ == "__main__":
    raise SystemExit(main())
