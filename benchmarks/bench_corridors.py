"""Benchmark of ``order.corridors`` (issue 16) on a dataset in the public format.

    python benchmarks/bench_corridors.py DATASET_DIR [--limit N] [--preview DIR]

For each field: the corridors found against the true lanes (waypoints.csv lists each lane as
an A line then a B line; a lane is found when one corridor has its two ends within
MATCH_SPACINGS row spacings of the lane's two labels, summed), the ground-truth waypoints'
matching (ends inferred, detections spurious) and the CPU seconds of corridors + matching +
route (what a loaded machine does not inflate). ``--preview`` draws each field's corridors
onto its mask (centre lines coloured, end_a red, end_b blue, hollow where inferred; labels
as crosses; true lanes no corridor found as thin orange lines). A benchmark, not a test: it
reads /work/shared-style datasets.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from deepway_gis.learn.dataset import read_dataset
from deepway_gis.order.corridors import find_corridors, match_detections, route
from deepway_gis.types import Detections

MATCH_SPACINGS = 1.5  # two ends' summed distance to a lane's labels, in row spacings


def _found(a: np.ndarray, b: np.ndarray, ends: np.ndarray, tol: float) -> np.ndarray:
    """(lanes,) bool: some corridor's ends lie within tol (summed) of the lane's A and B."""
    if len(ends) == 0:
        return np.zeros(len(a), bool)
    ea, eb = ends[:, 0], ends[:, 1]
    d = np.minimum(
        np.linalg.norm(a[:, None] - ea[None], axis=2) + np.linalg.norm(b[:, None] - eb[None], axis=2),
        np.linalg.norm(a[:, None] - eb[None], axis=2) + np.linalg.norm(b[:, None] - ea[None], axis=2),
    )
    return d.min(axis=1) < tol


def _preview(path: Path, mask, cs, le, a, b, found) -> None:
    img = cv2.cvtColor(np.where(mask, 110, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    rng = np.random.default_rng(0)
    for c in cs.corridors:
        colour = tuple(int(v) for v in rng.integers(0, 190, 3))
        cv2.polylines(img, [np.round(c.xy - 0.5).astype(np.int32)], False, colour, 2)
    for k in range(len(cs)):
        for side, colour in ((0, (0, 0, 255)), (1, (255, 0, 0))):
            centre = tuple(int(v) for v in np.round(le.xy[k, side] - 0.5))
            cv2.circle(img, centre, 3, colour, 1 if le.inferred[k, side] else -1)
    for p in np.concatenate([a, b]):
        cv2.drawMarker(img, tuple(int(v) for v in p), (0, 150, 0), cv2.MARKER_CROSS, 7, 1)
    for p, q in zip(a[~found], b[~found]):
        cv2.line(img, tuple(int(v) for v in p), tuple(int(v) for v in q), (0, 160, 255), 1)
    cv2.imwrite(str(path), img)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--preview", type=Path, default=None, help="folder for one PNG per field")
    args = ap.parse_args(argv)
    if args.preview:
        args.preview.mkdir(parents=True, exist_ok=True)
    warm = np.zeros((80, 80), bool)
    warm[[20, 32, 44, 56], 10:70] = True  # four rows: every compiled function runs once, outside the timings
    route(find_corridors(warm))
    totals = np.zeros(3, int)
    seconds = []
    for rec in read_dataset(args.dataset, limit=args.limit):
        a, b = rec.xy[0::2], rec.xy[1::2]
        t = time.process_time()
        cs = find_corridors(rec.mask)
        le = match_detections(cs, Detections(rec.xy, np.ones(len(rec.xy))))
        route(cs, le.xy)
        seconds.append(time.process_time() - t)
        found = _found(a, b, cs.ends().reshape(-1, 2, 2), MATCH_SPACINGS * max(cs.spacing_px, 1.0))
        totals += (len(a), len(cs), int(found.sum()))
        print(f"{rec.name}: {len(a)} lanes, {len(cs)} corridors, {found.sum()} lanes found; ends inferred "
              f"{le.inferred.sum()}, labels spurious {le.n_spurious}; {seconds[-1] * 1000:.0f} ms CPU")
        if args.preview:
            _preview(args.preview / f"{rec.name}.png", rec.mask, cs, le, a, b, found)
    print(f"total: {totals[0]} lanes, {totals[1]} corridors, {totals[2]} lanes found; CPU per field "
          f"median {np.median(seconds) * 1000:.0f} ms, max {np.max(seconds) * 1000:.0f} ms")


if __name__ == "__main__":
    main()
