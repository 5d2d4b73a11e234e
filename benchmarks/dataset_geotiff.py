"""A public dataset mask as a GeoTIFF that ``deepway plan`` reads (rows = 1), to look at a plan
as a user would: ``python benchmarks/dataset_geotiff.py ../shared/datasets/satellite_curved_dev/img124.png
/tmp/img124.tif`` then ``deepway plan /tmp/img124.tif -o p.gpkg --preview p.png``.

The public masks have no georeference: the GeoTIFF puts them in UTM 32N at ``--m-per-px``
(default 0.243, the satellite sets' resolution, as ``deepway evaluate`` assumes). The output
goes outside the work tree: nothing from ../shared/datasets is committed.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
import rasterio
from rasterio.transform import from_origin


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("png")
    ap.add_argument("tif")
    ap.add_argument("--m-per-px", type=float, default=0.243)
    args = ap.parse_args()
    img = cv2.imread(args.png, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SystemExit(f"cannot read {args.png}")
    rows = (img < 128).astype(np.uint8)  # the public format: rows 0 (black), background 255
    profile = {"driver": "GTiff", "width": rows.shape[1], "height": rows.shape[0], "count": 1, "dtype": "uint8",
               "crs": "EPSG:32632", "transform": from_origin(500000.0, 5000000.0, args.m_per_px, args.m_per_px)}
    with rasterio.open(args.tif, "w", **profile) as dst:
        dst.write(rows, 1)
    print(args.tif)


if __name__ == "__main__":
    main()
