"""Row shapes of datasets side by side (issue 16): curvature, spacing variation, row length, end
depth, measured the same way on real sets and on generated ones.

    python benchmarks/shape_stats.py ../shared/datasets/satellite_curved_dev data/shapes1 \
        data/curved6 --limit 200

Per field, from the mask and its labels only (no generator internals), then the median and the
10th-90th percentiles over the fields of each set:

- turn per spacing: the angle (degrees) between the local row direction at a row pixel and one
  row spacing further along the rows (structure tensor over a window of one spacing); the
  field's 90th percentile. A row of radius R spacings turns 57 / R degrees per spacing.
- total turn: how far the row direction swings across the whole field (degrees, 5th to 95th
  percentile of the directions around their mean).
- lane width CV: the coefficient of variation of the free lane width between rows (twice the
  free space's distance to the rows along its ridge, inside the field): fans and converging
  rows vary, parallel rows do not.
- row length CV: the coefficient of variation of the lengths of the field's rows (connected row
  pieces over two spacings, length = pixels / row width): an irregular boundary varies.
- end step: the step along the rows between neighbouring lanes' ends on one side (the labels of
  one class, each to its nearest label of the same class), in spacings, the field's median and
  90th percentile: level ends 0, ragged or irregular boundaries more.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from deepway_gis.detect.tiles import row_width_px
from deepway_gis.learn.dataset import read_dataset
from deepway_gis.rows.direction import row_directions, tensor_integrals
from deepway_gis.rows.spacing import measured_spacing_px

SAMPLES = 4000


def _angles(d: np.ndarray) -> np.ndarray:
    return np.arctan2(d[:, 1], d[:, 0])


def _axial_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between two axial directions (mod 180 degrees), radians in [0, pi / 2]."""
    d = np.abs((a - b + np.pi / 2) % np.pi - np.pi / 2)
    return d


def field_stats(mask: np.ndarray, xy: np.ndarray, classes: np.ndarray, rng) -> dict | None:
    s = measured_spacing_px(mask)
    if s is None or not mask.any():
        return None
    ii = tensor_integrals(mask)
    ys, xs = np.nonzero(mask)
    pick = rng.choice(len(xs), size=min(SAMPLES, len(xs)), replace=False)
    p = np.stack([xs[pick] + 0.5, ys[pick] + 0.5], axis=1)
    d = row_directions(ii, p, s)
    q = p + s * d
    h, w = mask.shape
    ok = (q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)
    q_on_rows = ok.copy()
    q_on_rows[ok] = mask[q[ok, 1].astype(int), q[ok, 0].astype(int)]  # still on a row one spacing on
    dq = row_directions(ii, q[q_on_rows], s)
    turn = np.degrees(_axial_diff(_angles(d[q_on_rows]), _angles(dq)))
    a2 = 2 * _angles(d)
    mean = np.arctan2(np.sin(a2).mean(), np.cos(a2).mean())
    dev = np.degrees(((a2 - mean + np.pi) % (2 * np.pi) - np.pi) / 2)
    total = float(np.percentile(dev, 95) - np.percentile(dev, 5))

    m8 = mask.astype(np.uint8)
    row_width = max(row_width_px(mask), 1.0)  # the runtime's measure (detection widens thin rows with it)
    k = max(3, round(s) | 1)
    field = cv2.morphologyEx(m8, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))
    free = ((field > 0) & ~mask).astype(np.uint8)
    dt = cv2.distanceTransform(free, cv2.DIST_L2, 5)
    ridge = (dt >= cv2.dilate(dt, np.ones((3, 3))) - 1e-6) & (free > 0) & (dt >= 1)
    widths = 2 * dt[ridge]
    lane_cv = float(np.std(widths) / np.mean(widths)) if len(widths) > 20 else np.nan

    joined = cv2.dilate(m8, np.ones((3, 3), np.uint8))  # holes of a pixel or two stay one row
    n, labels, _, _ = cv2.connectedComponentsWithStats(joined, connectivity=8)
    area = np.bincount(labels[mask], minlength=n)[1:]
    lengths = area / row_width
    lengths = lengths[lengths > 2 * s]
    row_cv = float(np.std(lengths) / np.mean(lengths)) if len(lengths) >= 3 else np.nan

    steps = []
    for c in (0, 1):
        pts = xy[classes == c]
        if len(pts) < 2:
            continue
        dd = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        np.fill_diagonal(dd, np.inf)
        j = dd.argmin(axis=1)
        u = row_directions(ii, pts, s)
        steps.append(np.abs(np.einsum("nk,nk->n", pts[j] - pts, u)) / s)
    steps = np.concatenate(steps) if steps else np.array([np.nan])
    return {"spacing px": s, "turn/spacing p90 (deg)": float(np.percentile(turn, 90)) if len(turn) else np.nan,
            "total turn (deg)": total, "lane width CV": lane_cv, "row length CV": row_cv,
            "end step median (sp)": float(np.nanmedian(steps)), "end step p90 (sp)": float(np.nanpercentile(steps, 90))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--limit", type=int, default=200)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    table = {}
    for ds in args.datasets:
        rows = []
        for rec in read_dataset(ds, None, args.limit):
            st = field_stats(rec.mask, rec.xy, rec.classes, rng)
            if st is not None:
                rows.append(st)
        table[Path(ds).name] = rows
    keys = list(next(iter(table.values()))[0])
    print("| measure | " + " | ".join(f"{k} ({len(v)} fields)" for k, v in table.items()) + " |")
    print("| --- |" + " --- |" * len(table))
    for key in keys:
        cells = []
        for rows in table.values():
            v = np.array([r[key] for r in rows], float)
            v = v[np.isfinite(v)]
            cells.append(f"{np.median(v):.2f} ({np.percentile(v, 10):.2f}-{np.percentile(v, 90):.2f})" if len(v) else "-")
        print(f"| {key} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
