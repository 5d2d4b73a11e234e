"""Plan coverage paths: waypoints, order and a collision-free path, as vector files and missions."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from .common import EXIT_HELP, Overwrite, Quiet, Verbose, error_line, run, warn

FORMATS = ("gpkg", "geojson", "kml", "shp")


def plan(
    fields: Annotated[list[Path], typer.Argument(help="GeoTIFF occupancy masks (rows non-zero).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Path output (.geojson .kml .shp .gpkg; one "
                                      "feature set per field or block); a folder when several rasters "
                                      "are given.")],
    waypoints: Annotated[Path | None, typer.Option("--waypoints", help="Ordered waypoints output "
                                                   "(a .gpkg/.kml path output holds them already).")] = None,
    mavlink: Annotated[Path | None, typer.Option("--mavlink", help="QGC WPL 110 mission (.waypoints).")] = None,
    qgc: Annotated[Path | None, typer.Option("--qgc", help="QGroundControl mission (.plan).")] = None,
    nav2: Annotated[Path | None, typer.Option("--nav2", help="ROS 2 Nav2 GPS waypoints (.yaml).")] = None,
    preview: Annotated[Path | None, typer.Option("--preview", help="PNG picture of the planned field.")] = None,
    fmt: Annotated[str, typer.Option("--format", help="Vector format of each field's files when -o is a "
                                     "folder: gpkg, geojson, kml or shp.")] = "gpkg",
    row_spacing: Annotated[float | None, typer.Option("--row-spacing", help="Row spacing in metres "
                                                      "(default: estimated from the mask).")] = None,
    clearance: Annotated[float | None, typer.Option("--clearance", help="Clearance from rows in metres "
                                                    "(default 0.3: half a typical robot width).")] = None,
    conf_threshold: Annotated[float | None, typer.Option("--conf-threshold", help="Waypoint confidence "
                                                         "threshold t_c (default: the model's metadata, else the paper's 0.9).")] = None,
    astar_weight: Annotated[float | None, typer.Option("--astar-weight", help="A* heuristic weight w.")] = None,
    invert: Annotated[bool, typer.Option("--invert", help="Occupied = zero pixels.")] = False,
    threshold: Annotated[float | None, typer.Option("--threshold", help="Soft mask (probabilities, grey "
                                                    "levels): rows are the values >= T (default: half way "
                                                    "between the smallest and largest value).")] = None,
    rows_value: Annotated[float | None, typer.Option("--rows-value", help="Classed mask (e.g. 0/1/2): "
                                                     "rows are the pixels of this value.")] = None,
    max_gap: Annotated[float | None, typer.Option("--max-gap", help="Gaps along a row shorter than this many "
                                                  "metres (missing plants) are not row ends (default: 1.5 row "
                                                  "spacings); 0: every gap is a row end.")] = None,
    model: Annotated[Path | None, typer.Option("--model", help="ONNX model (default: the shipped one).")] = None,
    altitude: Annotated[float, typer.Option(help="Mission altitude, m above home.")] = 0.0,
    speed: Annotated[float | None, typer.Option(help="Mission speed, m/s.")] = None,
    simplify: Annotated[float | None, typer.Option(help="Mission simplification tolerance, m (0.1).")] = None,
    vehicle: Annotated[str, typer.Option(help="Mission vehicle: rover or copter.")] = "rover",
    parcels: Annotated[Path | None, typer.Option("--fields", help="Field boundary polygons (.gpkg .shp "
                                                 ".geojson, any CRS): plan inside each parcel, carrying its "
                                                 "id/name into the outputs. Default: each separate block of "
                                                 "rows of a raster is planned on its own.")] = None,
    workers: Annotated[int | None, typer.Option("--workers", help="Local worker processes (default: all "
                                                "cores; 1 plans in this process).")] = None,
    dask: Annotated[str | None, typer.Option("--dask", help="Run on an existing Dask distributed cluster at "
                                             "this scheduler address (e.g. tcp://scheduler:8786).")] = None,
    report: Annotated[Path | None, typer.Option("--report", help="JSON report of every field (status, lanes, "
                                                "time); replaced on every run.")] = None,
    overwrite: Overwrite = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    def body():
        import time

        from deepway_gis.batch import RasterJob, Settings, exit_status, folder_job, write_report
        from deepway_gis.config import DEFAULT
        from deepway_gis.errors import InputError, OutputError
        from deepway_gis.pipeline import MissionSettings, Outputs, check_outputs, raise_if_incomplete, run_field

        t0 = time.perf_counter()
        config = DEFAULT.with_(row_spacing_m=row_spacing, clearance_m=clearance,
                               conf_threshold=conf_threshold, astar_weight=astar_weight,
                               mask_threshold=threshold, rows_value=rows_value, max_gap_m=max_gap)
        if row_spacing is not None and row_spacing <= 0:
            raise InputError(f"--row-spacing must be positive, got {row_spacing}")
        if max_gap is not None and max_gap < 0:
            raise InputError(f"--max-gap must not be negative, got {max_gap}")
        if config.clearance_m < 0:
            raise InputError(f"--clearance must not be negative, got {config.clearance_m}")
        if config.conf_threshold is not None and not 0 < config.conf_threshold < 1:
            raise InputError(f"--conf-threshold must be between 0 and 1, got {config.conf_threshold}")
        if workers is not None and workers < 1:
            raise InputError(f"--workers must be at least 1, got {workers}")
        missions = MissionSettings(altitude, speed, DEFAULT.mission_simplify_m if simplify is None else simplify,
                                   vehicle)
        settings = Settings(config, missions, invert, str(model) if model else None, overwrite)
        names = Outputs(None, None, mavlink, qgc, nav2, preview)
        layer = None
        if parcels is not None:
            from deepway_gis.field.parcels import read_parcels

            layer = read_parcels(parcels)
        if len(fields) == 1 and not (out.exists() and out.is_dir()):
            from deepway_gis.rows.blocks import split_field

            outputs = Outputs(out, waypoints, mavlink, qgc, nav2, preview)
            check_outputs(outputs, overwrite)
            _, parts = split_field(fields[0], config, invert, layer)
            if len(parts) == 1:
                one = run_field(fields[0], outputs, config, missions, invert, model, overwrite,
                                progress=None if quiet else _stage_printer(), part=parts[0])
                _print_reports([one], quiet)
                if report:
                    write_report(report, [one], time.perf_counter() - t0)
                raise_if_incomplete(one)
                return
            jobs = [RasterJob(str(fields[0]), out, waypoints, names, parts=tuple(parts))]
        else:
            if fmt not in FORMATS:
                raise OutputError(f"--format must be one of {', '.join(FORMATS)}, got {fmt}")
            if out.exists() and not out.is_dir():
                raise OutputError(f"with several fields, -o must name a folder; {out} is a file")
            stems = [Path(f).stem for f in fields]
            twice = sorted({s for s in stems if stems.count(s) > 1})
            if twice:
                raise InputError(f"several inputs are named {', '.join(twice)}; their outputs in {out} would "
                                 "collide (rename them or run them separately)")
            out.mkdir(parents=True, exist_ok=True)
            jobs = [folder_job(f, out, fmt, waypoints, names, layer) for f in fields]
        reports = _run_with_progress(jobs, settings, workers, dask, quiet)
        _print_reports(reports, quiet)
        if report:
            write_report(report, reports, time.perf_counter() - t0)
        status = exit_status(reports)
        if status:
            bad = [r for r in reports if r.status in ("failed", "incomplete")]
            error_line(f"{len(bad)} of {len(reports)} fields failed or are incomplete (see the table)")
            raise typer.Exit(status)

    run(body, verbose)


plan.__doc__ = __doc__ + "\n\n" + EXIT_HELP


def _run_with_progress(jobs, settings, workers, dask, quiet):
    """``batch.run_batch`` with one rich progress bar over the fields (and one over the tiles
    of a field planned in this process)."""
    from deepway_gis.batch import run_batch

    if quiet:
        return run_batch(jobs, settings, workers, dask)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        fields = bar.add_task("fields", total=len(jobs))
        tiles = bar.add_task("tiles", total=None, visible=False)

        def on_field(_report) -> None:
            bar.advance(fields)
            bar.update(tiles, visible=False)

        def on_total(extra: int) -> None:
            bar.update(fields, total=bar.tasks[fields].total + extra)

        def on_tile(stage: str, done: int, total: int) -> None:
            if total > 1:
                bar.update(tiles, description=f"{stage} tiles", completed=done, total=total, visible=True)

        return run_batch(jobs, settings, workers, dask, on_field, on_total, on_tile)


def _stage_printer():
    def show(stage: str, done: int, total: int) -> None:
        if total > 1:
            print(f"{stage}: tile {done}/{total}", file=sys.stderr, flush=True)

    return show


def _print_reports(reports, quiet: bool) -> None:
    """Warnings (notes marked ``pipeline.WARNING``) always; the other notes and the table
    unless quiet."""
    from rich.console import Console
    from rich.table import Table

    from deepway_gis.pipeline import WARNING

    console = Console(stderr=True)
    for r in reports:
        for note in r.notes:
            if note.startswith(WARNING):
                warn(note[len(WARNING):])
            elif not quiet:
                console.print(f"[dim]{r.field_id}: {note}[/dim]")
    if quiet:
        return
    table = Table(title="deepway plan")
    for col in ("field", "status", "lanes", "length (m)", "time (s)", "note"):
        table.add_column(col)
    for r in reports:
        table.add_row(r.field_id, r.status, f"{r.lanes_planned}/{r.lanes_total}", f"{r.length_m:.1f}",
                      f"{r.seconds:.2f}", r.message)
    console.print(table)
