"""End-to-end speed of ``deepway plan``'s stages on a dataset in the public format (issue 20).

    python benchmarks/bench_e2e.py DATASET_DIR [--limit N] [--m-per-px M] [--model PATH] [--json OUT]

Each field's PNG mask (rows black, as the public sets give them) is written once as a
GeoTIFF (rows 255, EPSG:32632, M m/px: what a user brings) in a temporary folder, then planned
in this one process with ``pipeline.plan_field``, as ``deepway plan`` does for each field of a
batch: read, bridge gaps, detect, order + plan, row map, georeference. Writing the outputs is
not timed (it is the same for every planner; ``deepway plan`` adds it). The first field also
loads the model (and, in a fresh environment, numba's compiled code): it is reported apart and
left out of the medians.

Prints, per stage, the median and maximum seconds per field (wall clock), the end-to-end
median and maximum (read + detect + order + plan, the issue's figure), and fields per second.
A benchmark, not a test: it reads ``../shared/datasets``-style folders.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import rasterio
from rasterio.transform import from_origin

from deepway_gis.config import DEFAULT, PUBLIC_SET_M_PER_PX
from deepway_gis.detect.onnx import get_detector
from deepway_gis.pipeline import plan_field

E2E = ("read", "bridge", "detect", "plan")  # the "read, detect, order, plan"


def write_geotiff(png: Path, out: Path, m_per_px: float) -> Path:
    img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SystemExit(f"cannot read {png}")
    rows = np.where(img < 128, 255, 0).astype(np.uint8)
    transform = from_origin(500_000.0, 5_000_000.0, m_per_px, m_per_px)
    with rasterio.open(out, "w", driver="GTiff", width=rows.shape[1], height=rows.shape[0], count=1,
                       dtype="uint8", crs="EPSG:32632", transform=transform) as ds:
        ds.write(rows[None])
    return out


def stats(values) -> tuple[float, float]:
    a = np.asarray(values, float)
    return (float(np.median(a)), float(a.max())) if len(a) else (float("nan"), float("nan"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--limit", type=int, default=0, help="first N fields only (0: all)")
    ap.add_argument("--m-per-px", type=float, default=PUBLIC_SET_M_PER_PX)
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None, help="write the per-field seconds here")
    args = ap.parse_args(argv)

    pngs = sorted(args.dataset.glob("img*.png"), key=lambda p: int(p.stem[3:]) if p.stem[3:].isdigit() else 0)
    if args.limit:
        pngs = pngs[: args.limit]
    if not pngs:
        raise SystemExit(f"no img*.png in {args.dataset}")
    per_field = {}
    with tempfile.TemporaryDirectory() as tmp:
        tifs = [write_geotiff(p, Path(tmp) / f"{p.stem}.tif", args.m_per_px) for p in pngs]
        t0 = time.perf_counter()
        get_detector(args.model)
        load_s = time.perf_counter() - t0
        t_all = time.perf_counter()
        for tif in tifs:
            t0 = time.perf_counter()
            res = plan_field(tif, DEFAULT, model_path=args.model)
            total = time.perf_counter() - t0
            per_field[tif.stem] = dict(res.seconds, total=total, e2e=sum(res.seconds.get(k, 0.0) for k in E2E),
                                       lanes=res.planned.lanes_planned, lanes_total=res.planned.lanes_total)
        wall = time.perf_counter() - t_all

    names = list(per_field)
    first, rest = names[0], names[1:] or names
    stages = [k for k in per_field[first] if k not in ("lanes", "lanes_total")]
    print(f"{args.dataset.name}: {len(names)} fields at {args.m_per_px} m/px; model load {load_s:.3f} s; "
          f"first field {per_field[first]['total']:.3f} s (left out of the medians)")
    print(f"{'stage':<8} {'median s':>9} {'max s':>8}")
    for k in stages:
        med, mx = stats([per_field[n][k] for n in rest])
        print(f"{k:<8} {med:>9.4f} {mx:>8.4f}")
    worst = max(rest, key=lambda n: per_field[n]["e2e"])
    print(f"end to end (read+bridge+detect+plan): median {stats([per_field[n]['e2e'] for n in rest])[0]:.4f} s, "
          f"max {per_field[worst]['e2e']:.4f} s ({worst}); {len(names) / wall:.1f} fields/s in one process")
    if args.json:
        args.json.write_text(json.dumps(per_field, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
