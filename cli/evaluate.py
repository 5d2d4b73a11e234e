"""Measure waypoint AP (r_c = 2, 3, 4, 6, 8 px) and coverage score on a dataset folder.

DATASET_DIR holds imgN.png masks (rows black) and waypoints.csv (N_img,x_wp,y_wp[,class]).
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from .common import Overwrite, Quiet, Verbose, run


def evaluate(
    dataset_dir: Annotated[Path, typer.Argument(help="Dataset folder (imgN.png + waypoints.csv).")],
    annotation: Annotated[
        str | None,
        typer.Option("--annotation", help="Waypoint CSV: a name in the folder or a path (default: waypoints.csv)."),
    ] = None,
    placement: Annotated[
        str | None,
        typer.Option(
            "--placement",
            help="The annotation's waypoint placement, paper or followup "
            "(default: paper for *_deepway_paper.csv, else followup).",
        ),
    ] = None,
    model: Annotated[Path | None, typer.Option("--model", help="ONNX model (default: the shipped one, or $DEEPWAY_MODEL).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the results as JSON.")] = None,
    limit: Annotated[int | None, typer.Option("--limit", min=1, help="Only the first N images.")] = None,
    gt_as_prediction: Annotated[
        bool, typer.Option("--gt-as-prediction", help="Score the ground truth itself (evaluator check; no model).")
    ] = False,
    no_plan: Annotated[bool, typer.Option("--no-plan", help="AP only: skip planning and the coverage score.")] = False,
    conf_threshold: Annotated[float | None, typer.Option("--conf-threshold", help="t_c for planning "
                                                         "and the coverage score (default: the model's "
                                                         "metadata, else the paper's 0.9).")] = None,
    scale: Annotated[str, typer.Option("--scale", help="auto: as `deepway plan`, resample every mask so its rows "
                                       "are the model's target spacing apart; native: detect on the masks as "
                                       "they are; network: resample each mask to --target-spacing (default the "
                                       "model's median training row spacing); results mapped back to the "
                                       "mask's px.")
                     ] = "auto",
    resample: Annotated[float, typer.Option("--resample", help="Resample every mask by this factor first "
                                            "(> 1 finer: nearest; < 1 coarser: area, then threshold 0.5), labels "
                                            "scaled, as if the fields had been drawn at another ground resolution; "
                                            "AP and CS stay in the dataset's own px.")] = 1.0,
    max_gap: Annotated[float | None, typer.Option("--max-gap-spacings", help="Bridge gaps along the rows "
                                                  "shorter than this many row spacings before detection, as "
                                                  "`deepway plan` (default: its default; 0: none).")] = None,
    target_spacing: Annotated[float | None, typer.Option("--target-spacing", help="With --scale network: the "
                                                         "row spacing (px) to resample every mask to (default: "
                                                         "the model's target).")] = None,
    overwrite: Overwrite = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    def body():
        from deepway_gis.atomic import check_writable, write_text
        from deepway_gis.config import DEFAULT
        from deepway_gis.learn.evaluate import count_images, evaluate_dataset

        if json_out is not None:
            check_writable([json_out], overwrite)
        if scale not in SCALES:
            from deepway_gis.errors import InputError

            raise InputError(f"--scale must be one of {', '.join(SCALES)}, got {scale}")
        detector, scaler, model_placement, model_tc = _detector(model, scale, gt_as_prediction, target_spacing)
        scale_used = None if gt_as_prediction else scale
        planner = None if no_plan else _planner()
        total = count_images(dataset_dir, limit)
        with _progress(quiet, total) as advance:
            res = evaluate_dataset(
                dataset_dir,
                detector,
                annotation=annotation,
                placement=placement,
                planner=planner,
                limit=limit,
                progress=advance,
                model_placement=model_placement,
                config=DEFAULT.with_(conf_threshold=conf_threshold if conf_threshold is not None else model_tc),
                resample=resample,
                scaler=scaler,
                max_gap_spacings=DEFAULT.max_gap_spacings if max_gap is None else max_gap,
            )
        if not quiet:
            _print_table(res, scale_used)
        if json_out is not None:
            import json

            doc = dict(res.to_json(), scale=scale_used)
            write_text(json_out, json.dumps(doc, indent=2) + "\n", overwrite)

    run(body, verbose)


SCALES = ("auto", "native", "network")


def _detector(model: Path | None, scale: str, gt_as_prediction: bool, target_spacing: float | None = None):
    """(detector callable, scaler, the model's placement, its t_c). The detector gives raw
    detections above the lowest t_c, not suppressed (the AP protocol suppresses at d_c
    itself), on tiles as ``deepway plan`` (``detect.tiles.detect_tiled``); the scaler is the rule
    of ``--scale`` (row spacing px -> net px per px). Ground truth as prediction: no
    detector, and the scale rule of the shipped model's metadata is not needed (native)."""
    if gt_as_prediction:
        return None, None, None, None
    from deepway_gis.config import DEFAULT
    from deepway_gis.detect.onnx import Detector
    from deepway_gis.learn.evaluate import RAW_CONF
    from deepway_gis.detect.tiles import detect_tiled

    det = Detector(model_path=model)
    raw = DEFAULT.with_(conf_threshold=RAW_CONF, suppression_px=0.0)

    def detect(mask):
        return detect_tiled(det, mask, raw)

    if scale == "network":
        target = target_spacing or det.row_spacing_px
        return detect, (lambda spacing: target / spacing), det.placement, det.conf_threshold
    if scale == "auto":
        from deepway_gis.rows.scale import scale_rule

        return detect, (lambda spacing: scale_rule(spacing, det)), det.placement, det.conf_threshold
    return detect, None, det.placement, det.conf_threshold


def _planner():
    from deepway_gis.plan.astar import plan_path

    return plan_path


@contextmanager
def _progress(quiet: bool, total: int):
    """A rich progress bar (none when quiet), shown from the first image on (an error before
    it leaves the terminal clean); yields the callback evaluate_dataset calls."""
    if quiet:
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    bar = Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        transient=True,
    )
    task = bar.add_task("evaluating", total=total)

    def advance(done: int, _total: int) -> None:
        if not bar.live.is_started:
            bar.start()
        bar.update(task, completed=done)

    try:
        yield advance
    finally:
        if bar.live.is_started:
            bar.stop()


def _print_table(res, scale: str | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    tc = res.conf_threshold
    ap = res.ap
    table = Table(title=f"{res.n_images} images, annotation {res.annotation}")
    table.add_column("r_c (px)", justify="right")
    table.add_column("AP (paper)", justify="right")
    table.add_column("AP (VOC)", justify="right")
    table.add_column(f"recall @ t_c={tc}", justify="right")
    table.add_column(f"precision @ t_c={tc}", justify="right")
    for r in ap.radii:
        p, rec = ap.at(r, tc)
        table.add_row(f"{r:g}", f"{ap.ap[r]:.4f}", f"{ap.ap_voc[r]:.4f}", f"{rec:.4f}", f"{p:.4f}")
    console = Console()
    console.print(table)
    if res.detector == "model":
        conv = "converted to the annotation's" if res.converted else "same as the annotation's"
        console.print(f"placement: model {res.model_placement or 'unknown'} ({conv}), annotation {res.annotation_placement}; "
                      f"scale: {scale}; masks resampled by {res.resample:g} first")
    else:
        console.print(f"placement: ground truth as prediction, annotation {res.annotation_placement}")
    if res.coverage is None:
        console.print("coverage score: not computed (no planning)")
    else:
        console.print(
            f"coverage score CS: {res.coverage:.4f} (original code's lenient rule: {res.coverage_lenient:.4f}); "
            f"planning failed on {len(res.plan_failures)} images and left lanes out on {len(res.plan_incomplete)}"
        )
    stages = ", ".join(
        f"{k} {res.stage_seconds[k] * 1000:.1f} / {res.stage_seconds_median[k] * 1000:.1f}"
        f" / {res.stage_seconds_max.get(k, 0.0) * 1000:.1f}" for k in res.stage_seconds
    )
    console.print(
        f"seconds per image (spacing + bridge + detect + placement + plan): mean {res.seconds_per_image:.4f}, "
        f"median {res.seconds_per_image_median:.4f}; per stage, mean / median / max ms: {stages}"
    )
