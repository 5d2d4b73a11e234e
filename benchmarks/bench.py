"""Benchmark of the ``order`` and ``plan`` stages on a dataset in the public format.

    python benchmarks/bench.py DATASET_DIR [--limit N] [--perturb] [--seed S] [--m-per-px M]

Feeds each field's ground-truth waypoints (net px = the PNG's pixels) to the stages as
detections, optionally perturbed the way a network errs (``--perturb``: Gaussian jitter of
JITTER_PX, DROP_FRACTION of the points dropped, DUPLICATE_FRACTION duplicated a few px
away), and reports the median and maximum seconds per field of refinement + ordering and of
planning (wall clock), of both together in CPU time (what a loaded machine does not
inflate), the mean coverage score CS (against the ground truth's number of rows) and the
fields planned incompletely. A benchmark, not a test: it reads /work/shared-style datasets.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from deepway_gis.config import DEFAULT, PUBLIC_SET_M_PER_PX
from deepway_gis.rows.scale import FieldScale
from deepway_gis.learn.dataset import read_dataset
from deepway_gis.learn.metrics import coverage_score, rows_between_lanes
from deepway_gis.order.lanes import order_field
from deepway_gis.plan.astar import plan_ordered
from deepway_gis.types import Detections

JITTER_PX = 1.5  # sigma of the position noise (a network at AP@2 ~ 0.6)
DROP_FRACTION = 0.03  # missed waypoints
DUPLICATE_FRACTION = 0.03  # waypoints detected twice
DUPLICATE_PX = (4.0, 9.0)  # distance of a duplicate from its original


def perturb(xy: np.ndarray, rng: np.random.Generator) -> Detections:
    """Detections from ground truth xy (N, 2) px: jittered, some dropped, some duplicated."""
    n = len(xy)
    keep = rng.random(n) >= DROP_FRACTION
    pts = xy[keep] + rng.normal(0.0, JITTER_PX, (int(keep.sum()), 2))
    conf = rng.uniform(0.9, 1.0, len(pts))
    dup = rng.random(len(pts)) < DUPLICATE_FRACTION
    ang = rng.uniform(0, 2 * np.pi, int(dup.sum()))
    dist = rng.uniform(*DUPLICATE_PX, int(dup.sum()))
    extra = pts[dup] + dist[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return Detections(np.concatenate([pts, extra]), np.concatenate([conf, rng.uniform(0.9, 1.0, len(extra))]))


def run(directory: str, limit: int | None, do_perturb: bool, seed: int, m_per_px: float = PUBLIC_SET_M_PER_PX) -> dict:
    """Time and score every field, planned with ``deepway plan``'s clearance in metres (converted
    at ``m_per_px``, as ``deepway evaluate`` does); returns the summary printed by ``main``."""
    clearance_px = FieldScale(m_per_px).px(DEFAULT.robot.clearance)
    rng = np.random.default_rng(seed)
    t_order, t_plan, cpu, scores, incomplete = [], [], [], [], []
    warm = True
    for rec in read_dataset(directory, limit=limit):
        det = perturb(rec.xy, rng) if do_perturb else Detections(rec.xy, np.ones(len(rec.xy)))
        if warm:  # the first call compiles the A* (numba, cached on disk afterwards)
            wps, lanes = order_field(rec.mask, det, DEFAULT)
            plan_ordered(rec.mask, wps, DEFAULT, clearance_px, lanes)
            warm = False
        c0, t0 = time.process_time(), time.perf_counter()
        wps, lanes = order_field(rec.mask, det, DEFAULT)
        t1 = time.perf_counter()
        path = plan_ordered(rec.mask, wps, DEFAULT, clearance_px, lanes)
        t2, c2 = time.perf_counter(), time.process_time()
        cpu.append(c2 - c0)
        cs = coverage_score(rec.mask, path.xy, wps.xy, wps.group, n_rows=rows_between_lanes(len(rec.xy)))
        t_order.append(t1 - t0)
        t_plan.append(t2 - t1)
        scores.append(cs.score)
        if path.left_out:
            incomplete.append((rec.name, cs.score, path.left_out))
    order_s, plan_s, total_s = np.array(t_order), np.array(t_plan), np.array(t_order) + np.array(t_plan)
    worst = sorted(zip(scores, range(len(scores))))[:5]
    return {
        "fields": len(scores),
        "order_median_s": float(np.median(order_s)),
        "order_max_s": float(order_s.max()),
        "plan_median_s": float(np.median(plan_s)),
        "plan_max_s": float(plan_s.max()),
        "total_median_s": float(np.median(total_s)),
        "total_max_s": float(total_s.max()),
        "cpu_median_s": float(np.median(cpu)),
        "cpu_max_s": float(np.max(cpu)),
        "cs_mean": float(np.mean(scores)),
        "cs_worst": [(round(s, 3), i) for s, i in worst],
        "incomplete": incomplete,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python benchmarks/bench.py", description=__doc__.splitlines()[0])
    ap.add_argument("dataset", help="folder with imgN.png and waypoints.csv")
    ap.add_argument("--limit", type=int, default=None, help="first N fields only")
    ap.add_argument("--perturb", action="store_true", help="jitter, drop and duplicate the ground truth")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--m-per-px", type=float, default=PUBLIC_SET_M_PER_PX,
                    help="ground metres per px of the masks (the clearance in metres is converted with it)")
    args = ap.parse_args(argv)
    r = run(args.dataset, args.limit, args.perturb, args.seed, args.m_per_px)
    print(f"{args.dataset}: {r['fields']} fields, {'perturbed' if args.perturb else 'exact'} ground truth")
    print(f"refine+order  median {r['order_median_s'] * 1e3:7.1f} ms   max {r['order_max_s'] * 1e3:7.1f} ms")
    print(f"plan          median {r['plan_median_s'] * 1e3:7.1f} ms   max {r['plan_max_s'] * 1e3:7.1f} ms")
    print(f"total         median {r['total_median_s'] * 1e3:7.1f} ms   max {r['total_max_s'] * 1e3:7.1f} ms")
    print(f"total CPU     median {r['cpu_median_s'] * 1e3:7.1f} ms   max {r['cpu_max_s'] * 1e3:7.1f} ms")
    print(f"mean CS {r['cs_mean']:.4f}; worst (CS, field index): {r['cs_worst']}")
    print(f"fields with left_out notes: {len(r['incomplete'])}")
    for name, score, notes in r["incomplete"][:10]:
        print(f"  {name} CS {score:.3f}: {'; '.join(notes[:3])}")


if __name__ == "__main__":
    main()
