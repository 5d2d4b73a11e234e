"""The row spacing at which the network is most accurate: AP against the net row spacing.

    python benchmarks/target_spacing.py DATASET_DIR ... [--targets 8 10 12 ...] [--limit N]

Each mask of our own generated fields (``deepway synth DIR --n 60 --seed 9xx``: never the
public test sets) is resampled (``rows.scale.resample_mask``, as ``deepway plan`` does) so its
measured row spacing (``rows.spacing.estimate_row_spacing``) is T net px, detected on tiles
(``detect.tiles.detect_tiled``, raw detections above t_c = 0.1) and scored in net px with
radii proportional to T (RELATIVE_RADII row spacings: the same ground tolerance whatever T;
at T = 16 they are the paper's r_c = 2, 4, 8 px), suppression at d_c = 8 net px as deepway
plan. Prints, for every T, the paper's AP at each relative radius per dataset and over all.
A benchmark, not a test: it reads datasets outside the project.
"""

from __future__ import annotations

import argparse


from deepway_gis.config import DEFAULT
from deepway_gis.detect.onnx import Detector
from deepway_gis.detect.tiles import detect_tiled
from deepway_gis.errors import InputError
from deepway_gis.learn.dataset import read_dataset
from deepway_gis.learn.evaluate import RAW_CONF
from deepway_gis.learn.metrics import APAccumulator
from deepway_gis.rows.scale import resample_mask
from deepway_gis.rows.spacing import estimate_row_spacing

RELATIVE_RADII = (0.125, 0.25, 0.5)  # row spacings: 2, 4 and 8 px at 16 px


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("datasets", nargs="+")
    ap.add_argument("--targets", nargs="+", type=float, default=[8, 10, 12, 14, 16, 20, 24])
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args()
    det = Detector()
    raw = DEFAULT.with_(conf_threshold=RAW_CONF, suppression_px=0.0)
    acc = {(d, t): APAccumulator(radii=[r * t for r in RELATIVE_RADII], suppression_px=DEFAULT.suppression_px)
           for d in args.datasets + ["all"] for t in args.targets}
    for d in args.datasets:
        for rec in read_dataset(d, None, args.limit):
            try:
                spacing = estimate_row_spacing(rec.mask).spacing_px
            except InputError:
                continue
            for t in args.targets:
                f = t / spacing
                found = detect_tiled(det, resample_mask(rec.mask, f), raw)
                for key in ((d, t), ("all", t)):
                    acc[key].add(found.xy, found.conf, rec.xy * f)
    head = " ".join(f"AP@{r:g}sp" for r in RELATIVE_RADII)
    for d in args.datasets + ["all"]:
        print(f"{d}: T (net px)  {head}")
        for t in args.targets:
            res = acc[(d, t)].result()
            print(f"  {t:5.1f}  " + "  ".join(f"{res.ap[r * t]:.4f}" for r in RELATIVE_RADII))


if __name__ == "__main__":
    main()
