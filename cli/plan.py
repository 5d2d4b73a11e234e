"""Plan coverage paths: waypoints, order and a collision-free path, as vector files and missions."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from deepway_gis.export.formats import VECTOR_FORMATS

from .common import (EXIT_HELP, ConfThreshold, Model, Overwrite, Quiet, RowSpacing, RowsValue, Threshold, Verbose,
                     Workers,
                     check_numbers, error_line, run, warn)

FORMATS = tuple(VECTOR_FORMATS)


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
    rows: Annotated[Path | None, typer.Option("--rows", help="Row centre lines (.geojson .kml .shp .gpkg; a "
                                              ".gpkg/.kml path output holds them already).")] = None,
    lanes: Annotated[Path | None, typer.Option("--lanes", help="Lane centre lines in route order (.geojson "
                                               ".kml .shp .gpkg; a .gpkg/.kml path output holds them).")] = None,
    left_out: Annotated[Path | None, typer.Option("--left-out", help="The lanes left out, each a line along its "
                                                  "corridor with its reason (.geojson .kml .shp .gpkg; a .gpkg/.kml "
                                                  "path output holds them; empty when none is).")] = None,
    fmt: Annotated[str | None, typer.Option("--format", help="Vector format of each field's files when -o is a "
                                     f"folder: {', '.join(FORMATS)} (default gpkg).")] = None,
    row_spacing: RowSpacing = None,
    robot_width: Annotated[float | None, typer.Option("--robot-width", help="Vehicle width, m (default 0.6).")] = None,
    margin: Annotated[float | None, typer.Option("--margin", help="Added to half the width for the default "
                                                 "clearance, m (default 0).")] = None,
    clearance: Annotated[float | None, typer.Option("--clearance", help="Distance kept from the vehicle's centre "
                                                    "line to a row pixel's edge, m (default: width / 2 + "
                                                    "margin). A lane or turn that cannot keep it is left out "
                                                    "(exit 1), never driven closer.")] = None,
    turning_radius: Annotated[float | None, typer.Option("--turning-radius", help="Vehicle turning radius, m "
                                                         "(default 0: pivot turns).")] = None,
    reverse: Annotated[bool | None, typer.Option("--reverse/--no-reverse", help="May the vehicle reverse in the "
                                                 "headland (three-point turns; default no).")] = None,
    headland: Annotated[float | None, typer.Option("--headland", help="Ground within M metres of the rows "
                                                   "that is nodata or off the raster may be driven (a "
                                                   "headland the mask does not map; default 0: only mapped "
                                                   "ground).")] = None,
    robot: Annotated[Path | None, typer.Option("--robot", help="Vehicle file (TOML: width_m, margin_m, "
                                               "clearance_m, turning_radius_m, reverse); the options above "
                                               "override it.")] = None,
    tolerance: Annotated[float | None, typer.Option("--tolerance", help="Missions' lateral tolerance, m "
                                                    "(default 0.05).")] = None,
    implement: Annotated[str | None, typer.Option("--implement", help="Switch an implement on at each lane's "
                                                  "entry and off at its exit: servo:CH:PWM_ON:PWM_OFF "
                                                  "(DO_SET_SERVO) or relay:N (DO_SET_RELAY).")] = None,
    turn_speed: Annotated[float | None, typer.Option("--turn-speed", help="Speed in headland turns, m/s "
                                                     "(DO_CHANGE_SPEED; needs --speed).")] = None,
    max_items: Annotated[int | None, typer.Option("--max-items", help="Refuse a mission of more items, home "
                                                  "included (default 65535, MAVLink's limit).")] = None,
    split: Annotated[bool, typer.Option("--split", help="Split a mission over --max-items into several, "
                                        "cut at lane exits: m.waypoints gives m_1.waypoints, m_2.waypoints, "
                                        "... (each starts where the last one stopped, with its own home).")] = False,
    planner: Annotated[str | None, typer.Option("--planner", help="grid: the A* path on the rows grown by "
                                                "the clearance, straightened (the default); vehicle: the drivable "
                                                "path of the vehicle (smooth lanes, turns of its radius), the "
                                                "default whenever --robot, --robot-width, --margin, --clearance, "
                                                "--turning-radius, --reverse or --headland is given (the mission "
                                                "options do not switch it; --tolerance shapes the vehicle "
                                                "planner's lanes only).")] = None,
    conf_threshold: ConfThreshold = None,
    astar_weight: Annotated[float | None, typer.Option("--astar-weight", help="A* heuristic weight w.")] = None,
    invert: Annotated[bool, typer.Option("--invert", help="Occupied = zero pixels.")] = False,
    threshold: Threshold = None,
    rows_value: RowsValue = None,
    max_gap: Annotated[float | None, typer.Option("--max-gap", help="Gaps along a row shorter than this many "
                                                  "metres (missing plants) are not row ends (default: 1.5 row "
                                                  "spacings); 0: every gap is a row end.")] = None,
    model: Model = None,
    altitude: Annotated[float, typer.Option(help="Mission altitude, m above home.")] = 0.0,
    speed: Annotated[float | None, typer.Option(help="Mission speed, m/s.")] = None,
    vehicle: Annotated[str, typer.Option(help="Mission vehicle: rover or copter.")] = "rover",
    parcels: Annotated[Path | None, typer.Option("--fields", help="Field boundary polygons (.gpkg .shp "
                                                 ".geojson, any CRS): plan inside each parcel, carrying its "
                                                 "id/name into the outputs. Default: each separate block of "
                                                 "rows of a raster is planned on its own.")] = None,
    workers: Workers = None,
    dask: Annotated[str | None, typer.Option("--dask", help="Run on an existing Dask distributed cluster at "
                                             "this scheduler address (e.g. tcp://scheduler:8786).")] = None,
    report: Annotated[Path | None, typer.Option("--report", help="JSON report of every field (status, lanes, "
                                                "time); an existing one is replaced only with --overwrite.")] = None,
    overwrite: Overwrite = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    def body():
        # the options are checked before the pipeline is imported (numba, shapely, ...: about a
        # second), so a bad value is refused at once
        from deepway_gis.config import DEFAULT
        from deepway_gis.errors import InputError
        from deepway_gis.export.mission import parse_implement
        from deepway_gis.options import check_mission, check_raster_exists, check_turn_speed, check_value_options

        check_numbers(row_spacing=row_spacing, clearance=clearance, conf_threshold=conf_threshold,
                      astar_weight=astar_weight, workers=workers, tolerance=tolerance, max_items=max_items,
                      max_gap=max_gap, threshold=threshold, rows_value=rows_value, headland=headland)
        check_mission(vehicle, altitude, speed, None)
        check_turn_speed(turn_speed, speed)
        check_value_options(threshold, rows_value, invert)
        vehicle_robot = _robot(robot, robot_width, margin, clearance, turning_radius, reverse)
        if planner not in (None, "grid", "vehicle"):
            raise InputError(f"--planner must be grid or vehicle, got {planner}")
        vehicle_given = any(v is not None for v in (robot, robot_width, margin, clearance, turning_radius, reverse,
                                                    headland))
        if planner == "grid" and (vehicle_robot.turning_radius_m > 0 or vehicle_robot.reverse or headland):
            raise InputError("--planner grid drives pivot turns on the mapped ground only: "
                             "--turning-radius, --reverse and --headland need --planner vehicle")
        implement_switch = parse_implement(implement) if implement else None
        if vehicle == "copter" and vehicle_robot.reverse and (mavlink or qgc):
            # (DO_SET_REVERSE is ArduPilot Rover's: a copter skips it and flies the leg nose first)
            warn("--reverse with --vehicle copter: the missions' DO_SET_REVERSE items are Rover commands, "
                 "which a copter ignores")
        if len(fields) == 1 and not out.is_dir():  # (a batch, -o a folder, reports it failed: --report)
            check_raster_exists(fields[0])

        from deepway_gis.batch import PlanRequest, Settings, exit_status, plan_rasters
        from deepway_gis.pipeline import MissionSettings, Outputs, raise_if_incomplete

        config = DEFAULT.with_(planner=planner or ("vehicle" if vehicle_given else "grid"),
                               row_spacing_m=row_spacing, robot=vehicle_robot, mission_tolerance_m=tolerance,
                               mission_max_items=max_items, conf_threshold=conf_threshold,
                               astar_weight=astar_weight, mask_threshold=threshold, rows_value=rows_value,
                               max_gap_m=max_gap, headland_m=headland)
        missions = MissionSettings(altitude, speed, config.mission_tolerance_m, vehicle,
                                   implement_switch, turn_speed,
                                   config.mission_max_items, split)
        if fmt in VECTOR_FORMATS and len(fields) == 1 and out.suffix and not out.is_dir():
            # (it was ignored without a word: -o's extension gives one raster's format)
            warn(f"--format {fmt} is not used: -o {out} names one file, whose extension gives its format")
        request = PlanRequest(tuple(fields), out, Settings(config, missions, invert, str(model) if model else None,
                                                          overwrite),
                              waypoints, Outputs(None, None, mavlink, qgc, nav2, preview, rows, lanes, left_out), fmt or "gpkg",
                              parcels, workers,
                              dask, report, (robot,) if robot is not None else ())
        with _Progress(quiet) as progress:
            reports = plan_rasters(request, progress)
        _print_reports(reports, quiet, verbose)
        if len(reports) == 1 and not reports[0].skipped:
            raise_if_incomplete(reports[0])  # one field: the message names its lanes
        status = exit_status(reports)
        if status:
            bad = [r for r in reports if r.status in ("failed", "incomplete")]
            where = "without -q the table lists them" if quiet else "see the table"
            error_line(f"{len(bad)} of {len(reports)} fields failed or are incomplete ({where}"
                       f"{'' if report else '; --report FILE keeps every reason'})")
            raise typer.Exit(status)

    run(body, verbose)


plan.__doc__ = __doc__ + "\n\n" + EXIT_HELP


def _robot(path, width, margin, clearance, turning_radius, reverse):
    """The vehicle: its file (``--robot``), then the options given on the command line."""
    from deepway_gis.robot import Robot, load_robot

    base = load_robot(path) if path is not None else Robot()
    given = {"width_m": width, "margin_m": margin, "clearance_m": clearance,
             "turning_radius_m": turning_radius, "reverse": reverse}
    return replace(base, **{k: v for k, v in given.items() if v is not None})


class _Progress:
    """``batch.PlanProgress`` on the terminal: tile lines for a single field, and one rich
    progress bar over the fields (and one over the tiles of a field planned in this process)
    once several fields are planned. Nothing when quiet."""

    def __init__(self, quiet: bool):
        self.quiet, self.bar = quiet, None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()

    def stage(self, name: str, done: int, total: int) -> None:
        if not self.quiet and total > 1:
            print(f"{name}: tile {done}/{total}", file=sys.stderr, flush=True)

    def batch(self, n_fields: int) -> None:
        if self.quiet:
            return
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        self.bar = Progress(*columns, console=Console(stderr=True), transient=True)
        self.fields = self.bar.add_task("fields", total=n_fields)
        self.tiles = self.bar.add_task("tiles", total=None, visible=False)
        self.bar.start()

    def field(self, _report) -> None:
        if self.bar is not None:
            self.bar.advance(self.fields)
            self.bar.update(self.tiles, visible=False)

    def total(self, extra: int) -> None:
        if self.bar is not None:
            self.bar.update(self.fields, total=self.bar.tasks[self.fields].total + extra)

    def tile(self, stage: str, done: int, total: int) -> None:
        if self.bar is not None and total > 1:
            self.bar.update(self.tiles, description=f"{stage} tiles", completed=done, total=total, visible=True)


def _print_reports(reports, quiet: bool, verbose: bool = False) -> None:
    """Warnings always (a mask that looks inverted plans a wrong path that exits 0), even for
    fields an earlier run planned; notes and the table unless ``quiet``: one row per field,
    naming its first lane left out (``verbose``: every lane left out and detection ignored,
    one line each, as the report has them)."""
    import re

    from deepway_gis.pipeline import listing

    shown = set()
    for r in reports:
        for w in r.warnings:
            if w not in shown:  # (the blocks of one raster share its warnings: once each)
                warn(w)  # names the raster already
                shown.add(w)
    if quiet:
        return
    from rich.console import Console
    from rich.table import Table

    console = Console(stderr=True)
    for r in reports:
        for note in r.notes:
            console.print(f"[dim]{r.field_id}: {note}[/dim]")
        for line in (r.left_out + tuple(f"ignored {i}" for i in r.ignored)) if verbose else ():
            console.print(f"[dim]{r.field_id}: {line}[/dim]", highlight=False)
    table = Table(title="deepway plan")
    for col in ("field", "status", "lanes", "length (m)", "time (s)", "note"):
        table.add_column(col)
    rows = []
    for r in reports:
        # (the lane's position is in the error line and the report: the table's narrow note
        # showed "lane 2 at (4…" and nothing of why)
        message = listing([re.sub(r"^lane (\d+) at \([^)]*\): ", r"lane \1: ", n) for n in r.left_out], 1) \
            if r.left_out else r.message
        # (the field's own outcome first: a parcel warning of the raster hid why lanes were left out)
        note = "; ".join([*([message] if message else []), *(f"warning: {w}" for w in r.warnings)])
        status = f"{r.status} (earlier run)" if r.skipped and r.status != "skipped" else r.status
        rows.append([r.field_id, status, f"{r.lanes_planned}/{r.lanes_total}", f"{r.length_m:.1f}",
                     f"{r.seconds:.2f}", note])
    # one line per field: a long note is cut to the width the other columns leave, ending in
    # an ellipsis (the warnings and the error line around the table, the report and --verbose
    # give it whole)
    heads = ("field", "status", "lanes", "length (m)", "time (s)")
    used = sum(max(len(h), *(len(row[i]) for row in rows)) + 3 for i, h in enumerate(heads)) + 4
    room = max(len("note"), console.width - used)
    for row in rows:
        if len(row[-1]) > room:
            row[-1] = row[-1][:room - 1].rstrip() + "…"
        table.add_row(*row)
    console.print(table)
