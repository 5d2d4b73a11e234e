"""Row spacing in metres against the mask's resolution (issue 15): the same field resampled.

    python benchmarks/spacing_resolution.py DATASET_DIR [--factors 1 3 8] [--limit N] [--single-pass]

Each mask is resampled by F (``learn.evaluate.resample_dataset_mask``: nearest up, area then
0.5 down, as ``deepway evaluate --resample``) and its row spacing estimated
(``rows.spacing.estimate_row_spacing``; ``--single-pass``: ``measure_row_spacing`` alone, the
estimator before issue 15); the spacing in the dataset's px (spacing / F, proportional to
metres) is compared with F = the first factor's. Prints, for every F, the median and largest
absolute difference and how many fields differ by more than 2 % and 5 %.
A benchmark, not a test: it reads datasets outside the project.
"""

from __future__ import annotations

import argparse

import numpy as np

from deepway_gis.errors import InputError
from deepway_gis.learn.dataset import read_dataset
from deepway_gis.learn.evaluate import resample_dataset_mask
from deepway_gis.rows.spacing import estimate_row_spacing, measure_row_spacing


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("--factors", nargs="+", type=float, default=[1, 3, 8])
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--single-pass", action="store_true")
    args = ap.parse_args()
    estimate = measure_row_spacing if args.single_pass else estimate_row_spacing
    rows = []
    for rec in read_dataset(args.dataset, None, args.limit):
        found = []
        for f in args.factors:
            mask, fxy = resample_dataset_mask(rec.mask, f)
            try:
                found.append(estimate(mask).spacing_px / float(fxy.mean()))
            except InputError:
                found.append(np.nan)
        rows.append(found)
    s = np.array(rows)
    for i, f in enumerate(args.factors[1:], 1):
        d = np.abs(s[:, i] / s[:, 0] - 1)
        print(f"F = {f:g} vs {args.factors[0]:g}: median {np.nanmedian(d):.2%}, max {np.nanmax(d):.2%}, "
              f"> 2 %: {int(np.sum(d > 0.02))}, > 5 %: {int(np.sum(d > 0.05))} of {len(d)}")


if __name__ == "__main__":
    main()
