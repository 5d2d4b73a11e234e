"""The same fields in several georeferencings, planned by ``deepway plan`` (issue 15: any CRS).

    python benchmarks/georef_variants.py DATASET_DIR OUT_DIR [--limit N] [--clearance C] [--variants a,b]

Each public mask (rows black) is written as GeoTIFFs of the same ground (0.243 m/px, the public
sets' resolution) in these variants, then each variant's folder is planned as one batch
(``deepway plan DIR/*.tif -o ... --report R.json``) and compared with ``utm``:

- ``utm``: UTM 32N, north up (the reference);
- ``wgs84``: EPSG:4326, degrees sized so the px are square on the ground at latitude 45;
- ``merc60``: EPSG:3857 at latitude 60 (nominal px twice the ground's);
- ``ncft``: a US-foot state plane (EPSG:2264);
- ``rot30``: UTM with a geotransform rotated 30 degrees (the same px);
- ``southup``: UTM, rows of px stored south to north (positive y step; the image flipped);
- ``nodata``: UTM with a 40 px border of nodata (255) round the mask;
- ``up4``, ``up8``: UTM at 0.06 and 0.03 m/px (each px 4 x 4, 8 x 8: a drone's resolution);
- ``w4326``, ``w3857``, ``wutm33``, ``w3035``: the ``utm`` rasters warped (nearest, as
  ``gdalwarp`` does by default) to EPSG:4326 (square degrees: px 0.21 x 0.30 m), 3857, UTM 33N
  and the European LAEA.

Prints, per variant, the lanes planned and found in all, and the fields whose lanes, status,
row spacing (over 1 %) or path length (over 2 %) differ from ``utm``. The rasters go in OUT_DIR
(outside the work tree: nothing from ../shared/datasets is committed).

With ``--labels`` (the dataset's ``waypoints.csv``, or another annotation CSV of it), each
variant is planned to GeoPackages and its waypoints layer (what a user gets: the lanes
driven, and the detected ends of those left out) is matched to the labels on the ground,
one to one within 0.97 and 1.94 m (4 and 8 px of the public sets): the mean waypoint F1 of
the fields, and the lanes driven over the lanes labelled (their waypoints // 2), issues 15 and
16's "waypoint F1" and "lanes driven".
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import rasterio
from pyproj import Geod, Transformer
from rasterio.transform import Affine
from rasterio.warp import Resampling, calculate_default_transform, reproject

M = 0.243
VARIANTS = ("utm", "wgs84", "merc60", "ncft", "rot30", "southup", "nodata", "up4", "up8", "w4326", "w3857", "wutm33", "w3035")
WARPS = {"w4326": "EPSG:4326", "w3857": "EPSG:3857", "wutm33": "EPSG:32633", "w3035": "EPSG:3035"}


def _write(path: Path, rows: np.ndarray, crs: str, transform: Affine, nodata=None) -> None:
    profile = dict(driver="GTiff", width=rows.shape[1], height=rows.shape[0], count=1, dtype="uint8", crs=crs, compress="deflate",
                   transform=transform)
    if nodata is not None:
        profile["nodata"] = nodata
    with rasterio.open(path, "w", **profile) as dst:
        dst.write(rows.astype(np.uint8), 1)


def _variants(rows: np.ndarray) -> dict:
    h, w = rows.shape
    out = {"utm": (rows, "EPSG:32632", Affine(M, 0, 500000, 0, -M, 5000000), None)}
    geod = Geod(ellps="WGS84")
    lat = 45.0
    lon2, _, _ = geod.fwd(9.0, lat, 90, 1000.0)
    _, lat2, _ = geod.fwd(9.0, lat, 0, 1000.0)
    dlon, dlat = (lon2 - 9.0) / 1000 * M, (lat2 - lat) / 1000 * M
    out["wgs84"] = (rows, "EPSG:4326", Affine(dlon, 0, 9.0, 0, -dlat, lat + h * dlat / 2), None)
    k = 1 / math.cos(math.radians(60))
    x0, y0 = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True).transform(10.0, 60.0)
    out["merc60"] = (rows, "EPSG:3857", Affine(M * k, 0, x0, 0, -M * k, y0), None)
    ft = 1200 / 3937
    out["ncft"] = (rows, "EPSG:2264", Affine(M / ft, 0, 2000000, 0, -M / ft, 700000), None)
    a = math.radians(30)
    out["rot30"] = (rows, "EPSG:32632", Affine(M * math.cos(a), -M * math.sin(a), 500000,
                                               -M * math.sin(a), -M * math.cos(a), 5000000), None)
    out["southup"] = (rows[::-1], "EPSG:32632", Affine(M, 0, 500000, 0, M, 5000000 - h * M), None)
    framed = np.full((h + 80, w + 80), 255, np.uint8)
    framed[40:-40, 40:-40] = rows
    out["nodata"] = (framed, "EPSG:32632", Affine(M, 0, 500000 - 40 * M, 0, -M, 5000000 + 40 * M), 255)
    for k in (4, 8):
        out[f"up{k}"] = (np.repeat(np.repeat(rows, k, 0), k, 1), "EPSG:32632", Affine(M / k, 0, 500000, 0, -M / k, 5000000),
                         None)
    return out


def _warp(src: Path, dst: Path, crs: str) -> None:
    with rasterio.open(src) as s:
        tr, w, h = calculate_default_transform(s.crs, crs, s.width, s.height, *s.bounds)
        data = np.zeros((h, w), np.uint8)
        reproject(rasterio.band(s, 1), data, src_transform=s.transform, src_crs=s.crs, dst_transform=tr, dst_crs=crs,
                  resampling=Resampling.nearest, dst_nodata=255)
    _write(dst, data, crs, tr, nodata=255)


def _spacing(field: dict) -> float | None:
    for note in field["notes"]:
        m = re.match(r"row spacing ([\d.]+) m", note)
        if m:
            return float(m.group(1))
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--clearance", type=float, default=None)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--labels", type=Path, default=None, help="the annotation CSV: score the waypoints layer")
    args = ap.parse_args(argv)
    names = [v for v in args.variants.split(",") if v]
    if "utm" not in names:
        names.insert(0, "utm")
    pngs = sorted(args.dataset.glob("img*.png"))[: args.limit or None]
    if not pngs:
        raise SystemExit(f"no img*.png in {args.dataset}")
    for png in pngs:
        rows = (cv2.imread(str(png), cv2.IMREAD_GRAYSCALE) < 128).astype(np.uint8)
        for v, (data, crs, tr, nodata) in _variants(rows).items():
            if v in names:
                (args.out / v).mkdir(parents=True, exist_ok=True)
                _write(args.out / v / f"{png.stem}.tif", data, crs, tr, nodata)
        for v, crs in WARPS.items():
            if v in names:
                (args.out / v).mkdir(parents=True, exist_ok=True)
                _warp(args.out / "utm" / f"{png.stem}.tif", args.out / v / f"{png.stem}.tif", crs)
    reports = {}
    extra = [] if args.clearance is None else ["--clearance", str(args.clearance)]
    fmt = "gpkg" if args.labels else "geojson"
    for v in names:
        report = args.out / f"report_{v}.json"
        cmd = ["deepway", "plan", *sorted(str(p) for p in (args.out / v).glob("*.tif")), "-o", str(args.out / f"out_{v}"),
               "--format", fmt, "--report", str(report), "-q", "--overwrite", *extra]
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        reports[v] = {f["field_id"]: f for f in json.loads(report.read_text())["fields"]}
    base = reports["utm"]
    for v in names:
        rep, diffs = reports[v], []
        for k, b in base.items():
            f = rep.get(k)
            if f is None:
                diffs.append(f"{k} missing")
                continue
            if (f["lanes_total"], f["lanes_planned"], f["status"]) != (b["lanes_total"], b["lanes_planned"], b["status"]):
                diffs.append(f"{k} {b['lanes_planned']}/{b['lanes_total']} -> {f['lanes_planned']}/{f['lanes_total']}")
            s0, s1 = _spacing(b), _spacing(f)
            if s0 and s1 and abs(s1 / s0 - 1) > 0.01:
                diffs.append(f"{k} spacing {s0} -> {s1} m")
            if abs(f["length_m"] / max(b["length_m"], 1.0) - 1) > 0.02:
                diffs.append(f"{k} length {b['length_m']:.0f} -> {f['length_m']:.0f} m")
        planned = sum(f["lanes_planned"] for f in rep.values())
        total = sum(f["lanes_total"] for f in rep.values())
        print(f"{v:<8} {planned} of {total} lanes; " + ("; ".join(diffs) or "the same as utm"))
    if args.labels:
        _score(args.labels, pngs, names, args.out, reports)
    return 0


RADII_M = (4 * M, 8 * M)
OWN_GROUND = ("wgs84", "merc60", "ncft", "rot30")  # the others lie on utm's ground


def _score(labels: Path, pngs: list[Path], names: list[str], out: Path, reports: dict) -> None:
    """Each variant's waypoints layers against the labels on the ground (see the docstring)."""
    import pyogrio

    from deepway_gis.learn.dataset import read_waypoints_csv
    from deepway_gis.learn.metrics import f1_score, match_points

    xy_by, _ = read_waypoints_csv(labels)
    print(f"waypoints layer against {labels.name}: mean F1 at {RADII_M[0]:.2f} / {RADII_M[1]:.2f} m; lanes driven / labelled")
    for v in names:
        f1s, driven, labelled = {r: [] for r in RADII_M}, 0, 0
        for png in pngs:
            gt = xy_by.get(png.stem, np.zeros((0, 2)))
            rows = (cv2.imread(str(png), cv2.IMREAD_GRAYSCALE) < 128).astype(np.uint8)
            _, crs, tr, _ = _variants(rows)[v if v in OWN_GROUND else "utm"]
            to_ll = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
            gx, gy = tr * (gt[:, 0], gt[:, 1])  # continuous px (index + 0.5) -> the CRS
            gll = np.column_stack(to_ll.transform(np.asarray(gx), np.asarray(gy)))
            gpkg = out / f"out_{v}" / f"{png.stem}.gpkg"
            pll = np.zeros((0, 2))
            if gpkg.exists():
                df = pyogrio.read_dataframe(gpkg, layer="waypoints")
                pll = np.column_stack([df.geometry.x.to_numpy(), df.geometry.y.to_numpy()])
            c = gll.mean(axis=0) if len(gll) else np.zeros(2)
            local = Transformer.from_crs("EPSG:4326", f"+proj=aeqd +lat_0={c[1]} +lon_0={c[0]} +datum=WGS84",
                                         always_xy=True)
            g = np.column_stack(local.transform(gll[:, 0], gll[:, 1])) if len(gll) else np.zeros((0, 2))
            p = np.column_stack(local.transform(pll[:, 0], pll[:, 1])) if len(pll) else np.zeros((0, 2))
            for r in RADII_M:
                f1s[r].append(f1_score(*match_points(p, g, r)))
            field = reports[v].get(png.stem)  # (lanes the labels do not hold make up for none left out)
            driven += 0 if field is None else min(field["lanes_planned"], len(gt) // 2)
            labelled += len(gt) // 2
        print(f"{v:<8} F1 {np.mean(f1s[RADII_M[0]]):.4f} / {np.mean(f1s[RADII_M[1]]):.4f}; "
              f"lanes driven {driven} of {labelled} labelled ({driven / max(labelled, 1):.3f})")


if __name__ == "__main__":
    sys.exit(main())
