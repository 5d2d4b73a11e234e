"""Measure waypoint AP (r_c = 2, 3, 4, 6, 8 px) and coverage score on a dataset folder.

DATASET_DIR holds imgN.png masks (rows black) and waypoints.csv (N_img,x_wp,y_wp[,class]).
"""

from __future__ import annotations

from dataclasses import replace

from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from .common import Clearance, ConfThreshold, Model, Overwrite, Quiet, Verbose, check_numbers, run, warn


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
    model: Model = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the results as JSON.")] = None,
    limit: Annotated[int | None, typer.Option("--limit", min=1, help="Only the first N images.")] = None,
    gt_as_prediction: Annotated[
        bool, typer.Option("--gt-as-prediction", help="Score the ground truth itself (evaluator check; no model).")
    ] = False,
    no_plan: Annotated[bool, typer.Option("--no-plan", help="AP only: skip planning and the coverage score.")] = False,
    conf_threshold: ConfThreshold = None,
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
    m_per_px: Annotated[float, typer.Option("--m-per-px", help="Ground metres per px of the masks, which "
                                            "have no georeference: the clearance in metres is converted "
                                            "with it, as `deepway plan` does (default: the satellite set's "
                                            "mean, 0.243).")] = 0.243,
    clearance: Clearance = None,
    planner_name: Annotated[str, typer.Option("--planner", help="grid: the A* path on the rows grown by the "
                                              "clearance (the default, as `deepway plan`); vehicle: the "
                                              "vehicle planner, its clearance measured against the masks' "
                                              "pixels as `deepway plan` measures it against the raster's "
                                              "(--clearance does not choose it here).")] = "grid",
    overwrite: Overwrite = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    def body():
        from deepway_gis.atomic import check_writable, write_text
        from deepway_gis.config import DEFAULT
        from deepway_gis.errors import InputError
        from deepway_gis.learn.evaluate import (check_not_in_dataset, count_images, evaluate_dataset,
                                                model_detector, pipeline_planner)

        if json_out is not None:
            check_not_in_dataset(json_out, dataset_dir)
            for what, given in (("--annotation", annotation), ("--model", model)):
                # (both may lie outside the dataset: --overwrite replaced them with the results)
                if given is not None and Path(given).exists() and Path(given).resolve() == Path(json_out).resolve():
                    raise InputError(f"--json {json_out} is the {what} file; name another file")
            check_writable([json_out], overwrite)
        check_numbers(conf_threshold=conf_threshold, clearance=clearance, m_per_px=m_per_px,
                      target_spacing=target_spacing, max_gap_spacings=max_gap)
        if planner_name not in ("grid", "vehicle"):
            raise InputError(f"--planner must be grid or vehicle, got {planner_name}")
        robot = replace(DEFAULT.robot, clearance_m=clearance) if clearance is not None else None
        config = DEFAULT.with_(conf_threshold=conf_threshold, robot=robot, planner=planner_name)
        model_det = None if gt_as_prediction else model_detector(model, scale, target_spacing)
        scale_used = None if gt_as_prediction else scale
        planner = None if no_plan else pipeline_planner(config)
        total = count_images(dataset_dir, limit)
        with _progress(quiet, total) as advance:
            res = evaluate_dataset(
                dataset_dir,
                None if model_det is None else model_det.detect,
                annotation=annotation,
                placement=placement,
                planner=planner,
                limit=limit,
                progress=advance,
                model_placement=None if model_det is None else model_det.placement,
                config=config,
                model_thresholds=(None, None) if model_det is None else model_det.thresholds,
                resample=resample,
                scaler=None if model_det is None else model_det.scaler,
                max_gap_spacings=DEFAULT.max_gap_spacings if max_gap is None else max_gap,
                m_per_px=m_per_px,
            )
        if res.inverted:  # shown with -q too, as deepway plan's
            names = ", ".join(res.inverted[:5]) + (f" and {len(res.inverted) - 5} more" if len(res.inverted) > 5 else "")
            warn(f"{len(res.inverted)} of {res.n_images} masks look inverted (rows cover more than "
                 f"{DEFAULT.inverted_warn_fraction:.0%} of the image; the public format draws rows black on "
                 f"white): {names}")
        if not quiet:
            _print_table(res, scale_used)
        if json_out is not None:
            import json

            from deepway_gis import __version__

            # what was measured with what: a results file read months later says so itself
            doc = dict(res.to_json(), scale=scale_used, m_per_px=m_per_px, clearance_m=config.robot.clearance,
                       planner=config.planner, dataset=str(Path(dataset_dir).resolve()),
                       model=None if model_det is None else model_det.path,
                       model_sha256=None if model_det is None else _sha256(model_det.path),
                       max_gap_spacings=DEFAULT.max_gap_spacings if max_gap is None else max_gap,
                       deepway_version=__version__)
            write_text(json_out, json.dumps(doc, indent=2) + "\n", overwrite)

    run(body, verbose)


def _sha256(path: str | None) -> str | None:
    import hashlib

    if path is None:
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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

    from deepway_gis.learn.evaluate import PLAN_RADII_PX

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
        f1 = ", ".join(f"@{r:g} {res.plan_f1(r):.4f}" for r in PLAN_RADII_PX)
        console.print(f"the plan's waypoints (the lanes driven, and the detected ends of those left out) against the labels, "
                      f"mean F1 {f1}; lanes driven {res.lanes_driven_share():.4f} of those labelled")
    stages = ", ".join(
        f"{k} {res.stage_seconds[k] * 1000:.1f} / {res.stage_seconds_median[k] * 1000:.1f}"
        f" / {res.stage_seconds_max.get(k, 0.0) * 1000:.1f}" for k in res.stage_seconds
    )
    console.print(
        f"seconds per image (spacing + bridge + detect + placement + plan): mean {res.seconds_per_image:.4f}, "
        f"median {res.seconds_per_image_median:.4f}; per stage, mean / median / max ms: {stages}"
    )
